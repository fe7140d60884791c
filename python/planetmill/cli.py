"""The ``planetmill`` command line: ``simulate``, ``sweep``, ``reproduce``, ``loop``, ``study``.

Option names and JSON keys are a contract other tools call: keep them. Bad input exits 2 with
one line naming the option or setting, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import re
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from .config import ACCURATE_DT, MillConfig, check_run_time, default, run_settings
from .exceptions import ConfigError, InstabilityError, PlanetmillError
from .simulate import (
    DEFAULT_SECONDS,
    SimulationResult,
    result_of,
    simulate,
)

#: The most time steps (settle + milling) one run may take: ~1 day at 1e6 steps/s. Anything
#: beyond is a typo (``--settle 1e30``, ``--dt 1e-30``) that would otherwise hang silently.
MAX_STEPS = 1e11

#: Negative numbers in every spelling float() reads, so ``--dt -1e-7`` reaches the option's own
#: check (argparse's default pattern knows only ``-1`` and ``-1.5`` and calls the rest options).
NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|infinity|nan)$", re.IGNORECASE)


class Parser(argparse.ArgumentParser):
    """argparse that reads ``-1e-7``, ``-3e2`` and ``-inf`` as values, not as options (its
    subcommand parsers are of this class too)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = NEGATIVE_NUMBER

    def _get_values(self, action: argparse.Action, arg_strings: list[str]) -> Any:
        # argparse drops a lone "--" given as an option's value (`--checkpoint-every=--`) and
        # hands the option an empty list; read it as the value it is, which the type refuses.
        if action.option_strings and action.nargs is None and arg_strings == ["--"]:
            return self._get_value(action, "--")
        return super()._get_values(action, arg_strings)


_NUMBER_WITH_SUFFIX = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(\S+)\s*$")


def number(unit: str = "") -> Callable[[str], float]:
    """An argparse type: a plain number, read in ``unit``; ``400rpm`` is refused saying that
    the unit is implied."""

    def parse(text: str) -> float:
        try:
            return float(text)
        except ValueError:
            pass
        m = _NUMBER_WITH_SUFFIX.match(text)
        if m and unit:
            raise argparse.ArgumentTypeError(f"{text!r}: a plain number; the unit ({unit}) is implied: write {m.group(1)}")
        raise argparse.ArgumentTypeError(f"{text!r} is not a number" + (f" [{unit}]" if unit else ""))

    return parse

#: The subcommands other modules add, by name, and the module of each (it has
#: ``add_subcommand(subparsers, add_model_options)``, which adds that name). Only the module of
#: the command being run is imported: the loop's, the report's and the study's pull in scipy
#: and matplotlib (~1.4 s), which ``simulate`` would otherwise pay before its first step.
SUBCOMMANDS: dict[str, str] = {
    "sweep": "planetmill.sweep",
    "reproduce": "planetmill.report",
    "study": "planetmill.study",
    "loop": "planetmill.loop",
    "config-reference": "planetmill.config_doc",
}


def add_model_options(p: argparse.ArgumentParser, seconds: bool = True, speed: bool = True) -> None:
    """The model options shared by ``simulate``, ``sweep``, ``loop`` and ``study``."""
    g = p.add_argument_group("model options")
    g.add_argument("--config", metavar="FILE.toml", help="settings file: name = value lines, SI units, at the top or in a [mill] "
                   "table (as examples/my_mill.toml); optional [run] table with seconds and sample_interval")
    if speed:
        g.add_argument("--speed", type=number("r/min"), metavar="RPM", help=f"disc speed [r/min] (default {default('speed_rpm'):g})")
    g.add_argument("--local-damping", type=number(), metavar="A", help=f"PFC local damping L_d, 0 <= A < 1 (default {default('local_damping'):g})")
    g.add_argument("--viscous", type=number(), metavar="B", help=f"V_dn = V_ds, critical-damping ratio (default {default('viscous_normal'):g})")
    g.add_argument("--viscous-normal", type=number(), metavar="B", help="V_dn alone")
    g.add_argument("--viscous-shear", type=number(), metavar="B", help="V_ds alone")
    g.add_argument("--dashpot-mode", type=int, choices=[0, 1, 2, 3], help=f"PFC dp_mode (default {default('dashpot_mode')})")
    g.add_argument("--kinematics", choices=["paper", "disc-relative"], help=f"reading of the speed ratio (default {default('kinematics')})")
    g.add_argument("--settle", type=number("s"), metavar="S", help=f"settle time at rest before milling [s] (default {default('settle_seconds'):g})")
    if seconds:
        g.add_argument("--seconds", type=number("s"), metavar="S", help=f"milled time [s] (default {DEFAULT_SECONDS})")
    g.add_argument("--dt", type=number("s"), metavar="DT", help=f"time step [s] (default: recommended, at most {ACCURATE_DT:g})")
    g.add_argument("--balls", type=int, metavar="N", help=f"number of balls (default {default('n_balls')})")
    g.add_argument("--seed", type=int, metavar="K", help=f"seed of the ball placement (default {default('seed')})")
    g.add_argument("--json", action="store_true", help="print one JSON object")
    g.add_argument("--no-progress", action="store_true", help="no progress bar (one is shown on stderr when that is a terminal)")


def _finite(name: str, value: float | None) -> None:
    if value is not None and not math.isfinite(value):
        raise ConfigError(f"invalid option: {name} = {value}: a finite number")


def config_from_args(args: argparse.Namespace, resolve: bool = True) -> tuple[MillConfig, float]:
    """The config and milled time the model options describe: defaults, then the config file,
    then each option given, checked by the core. ``resolve`` False keeps ``dt`` unset where
    neither the file nor ``--dt`` set it (the loop: each design run takes its own recommended
    step)."""
    cfg = MillConfig.from_toml(args.config) if args.config else MillConfig()
    run = run_settings(args.config) if args.config else {}
    changes: dict[str, Any] = {}
    mapping = [
        ("speed", "speed_rpm", "--speed"),
        ("local_damping", "local_damping", "--local-damping"),
        ("viscous", "viscous_normal", "--viscous"),
        ("viscous", "viscous_shear", "--viscous"),
        ("viscous_normal", "viscous_normal", "--viscous-normal"),
        ("viscous_shear", "viscous_shear", "--viscous-shear"),
        ("dashpot_mode", "dashpot_mode", "--dashpot-mode"),
        ("kinematics", "kinematics", "--kinematics"),
        ("settle", "settle_seconds", "--settle"),
        ("dt", "dt", "--dt"),
        ("balls", "n_balls", "--balls"),
        ("seed", "seed", "--seed"),
    ]
    for attr, key, flag in mapping:
        value = getattr(args, attr, None)
        if value is None:
            continue
        if isinstance(value, float):
            _finite(flag, value)
        changes[key] = value
    try:
        given = cfg.with_(**changes)
        cfg = given.resolved()
    except ConfigError as e:
        raise ConfigError(f"{e} (check the matching option or config setting)") from None
    seconds = getattr(args, "seconds", None)
    if seconds is None:
        seconds = run.get("seconds", DEFAULT_SECONDS)
    else:
        seconds = check_run_time(seconds, "--seconds")
    check_step_count(cfg, float(seconds))
    return (cfg if resolve else given), float(seconds)


def check_step_count(cfg: MillConfig, seconds: float, default: MillConfig | None = None) -> None:
    """Refuse a run of more than MAX_STEPS time steps, naming the setting that makes it so
    long: of settle time, milled time and dt, the one whose default value shortens the run most."""
    dt = cfg.step_s  # resolved
    steps = (cfg.settle_seconds + seconds) / dt
    if steps <= MAX_STEPS:
        return
    d = (default or MillConfig()).resolved()
    options = {
        "--settle": (cfg.settle_seconds, (d.settle_seconds + seconds) / dt),
        "--seconds": (seconds, (cfg.settle_seconds + DEFAULT_SECONDS) / dt),
        "--dt": (dt, (cfg.settle_seconds + seconds) / d.step_s),
    }
    name = min(options, key=lambda k: options[k][1])
    raise ConfigError(
        f"invalid option: {name} = {options[name][0]:g}: the run would take {steps:.2g} time steps "
        f"(settle {cfg.settle_seconds:g} s + milled {seconds:g} s at dt = {dt:.3g} s), more than the {MAX_STEPS:.0e} allowed"
    )


# -- output paths: checked before any work, and a failed write never loses a finished run -------

#: Options naming something a command writes: attribute, option, "file" or "dir".
OUTPUT_OPTIONS = [
    ("checkpoint", "--checkpoint", "file"),
    ("store", "--store", "file"),
    ("out", "--out", "dir"),
    ("vtk", "--vtk", "dir"),
]


def _writable_dir(option: str, path: Path, d: Path) -> None:
    try:
        with tempfile.TemporaryFile(dir=d):
            pass
    except OSError as e:
        raise ConfigError(f"invalid option: {option} {path}: cannot write in {d} ({e.strerror or e})") from None


def check_output_path(option: str, path: str | Path, kind: str) -> None:
    """ConfigError naming ``option`` unless ``path`` can be written: a file whose directory
    exists and is writable, or a directory that exists (or whose nearest existing parent is a
    directory) and is writable. Nothing is created."""
    p = Path(path)
    if str(path) == "":
        raise ConfigError(f"invalid option: {option}: an empty path")
    if kind == "file":
        if p.is_dir():
            raise ConfigError(f"invalid option: {option} {p}: is a directory; give a file name")
        parent = p.parent if str(p.parent) else Path(".")
        if not parent.exists():
            raise ConfigError(f"invalid option: {option} {p}: directory {parent} does not exist")
        if not parent.is_dir():
            raise ConfigError(f"invalid option: {option} {p}: {parent} is not a directory")
        if p.exists() and not os.access(p, os.R_OK | os.W_OK):
            raise ConfigError(f"invalid option: {option} {p}: not readable and writable")
        _writable_dir(option, p, parent)
        return
    if p.exists():
        if not p.is_dir():
            raise ConfigError(f"invalid option: {option} {p}: is a file, not a directory")
        _writable_dir(option, p, p)
        return
    ancestor = p.absolute().parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise ConfigError(f"invalid option: {option} {p}: {ancestor} is a file, not a directory")
    _writable_dir(option, p, ancestor)


def check_output_paths(args: argparse.Namespace) -> None:
    """Check every output option the command was given (see OUTPUT_OPTIONS)."""
    for attr, option, kind in OUTPUT_OPTIONS:
        value = getattr(args, attr, None)
        if isinstance(value, (str, Path)):
            check_output_path(option, value, kind)


def save_beside(obj: Any, name: str, near: Path | None = None) -> Path | None:
    """Write ``obj`` as JSON to ``near/name``, or if that fails to the temporary directory;
    the path written, or None if neither could be."""
    places = ([near] if near is not None else []) + [Path.cwd(), Path(tempfile.gettempdir())]
    for d in places:
        target = d / name
        try:
            target.write_text(json.dumps(json_safe(obj), indent=1) + "\n", encoding="utf-8")
            return target
        except OSError:
            continue
    return None


def report_lost_write(command: str, what: str, error: Any, saved: Path | None) -> None:
    """One line on stderr: the run finished, ``what`` could not be written, and where its
    result went instead."""
    where = f"its summary is printed above and saved to {saved}" if saved else "its summary is printed above"
    print(f"planetmill {command}: error: {what} could not be written ({error}); the run finished and {where}", file=sys.stderr)


SUMMARY_ROWS = [
    ("speed_rpm", "disc speed", "r/min", "{:.0f}"),
    ("kinematics", "kinematics reading", "", "{}"),
    ("seconds", "milled time", "s", "{:.3f}"),
    ("dt", "time step", "s", "{:.3e}"),
    ("steps", "steps", "", "{:d}"),
    # power_w is the mean (the paper's definition); compare a measured power with the steady one.
    ("power_w", "mean power (wall work / time)", "W", "{:.2f}"),
    ("power_sem_w", "  its standard error", "W", "{:.2f}"),
    ("power_steady_w", "steady power (start-up cut off)", "W", "{:.2f}"),
    ("power_steady_sem_w", "  its standard error", "W", "{:.2f}"),
    ("steady_start_s", "  steady from", "s", "{:.3f}"),
    ("kinetic_per_ball_j", "kinetic energy per ball, lab", "J", "{:.4g}"),
    ("kinetic_rel_per_ball_j", "kinetic energy per ball, bowl", "J", "{:.4g}"),
    ("friction_power_w", "friction", "W", "{:.2f}"),
    ("viscous_power_w", "viscous dashpots", "W", "{:.2f}"),
    ("local_damping_power_w", "local damping", "W", "{:.2f}"),
    ("friction_fraction", "friction share of power", "", "{:.3f}"),
    ("energy_residual", "energy balance residual / wall work", "", "{:.2e}"),
    ("wall_seconds", "wall time", "s", "{:.2f}"),
    ("steps_per_second", "steps per second", "1/s", "{:.3e}"),
]


def format_summary(summary: dict[str, Any]) -> str:
    """A readable table of a run's summary."""
    lines = []
    for key, label, unit, fmt in SUMMARY_ROWS:
        value = summary.get(key)
        if value is None:
            continue
        text = fmt.format(value) if not (isinstance(value, float) and math.isnan(value)) else "n/a"
        lines.append(f"  {label:<38} {text:>12} {unit}")
    return "\n".join(lines)


def json_safe(obj: Any) -> Any:
    """Replace NaN and infinities (not valid JSON) with None, recursively."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if hasattr(obj, "item") and callable(obj.item):
        return json_safe(obj.item())
    return obj


def print_json(obj: Any) -> None:
    """Print one JSON object on stdout."""
    print(json.dumps(json_safe(obj), indent=None, sort_keys=False))


class Progress:
    """A tqdm bar of milled seconds with the time left, on stderr; ``enabled=None`` shows it
    only when stderr is a terminal (tqdm's rule), False never."""

    def __init__(self, seconds: float, settle_seconds: float, enabled: bool | None):
        from tqdm import tqdm

        self.bar = tqdm(
            total=round(seconds, 9), unit="s milled", desc=f"settling {settle_seconds:g} s", file=sys.stderr,
            disable=None if enabled is None else not enabled, dynamic_ncols=True, leave=False,
            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.3g}/{total:.3g} s [{elapsed}<{remaining}]",
        )

    def __call__(self, milled_seconds: float) -> None:
        if self.bar.disable:
            return
        self.bar.set_description_str("milling", refresh=False)
        self.bar.update(max(0.0, round(milled_seconds, 9) - self.bar.n))

    def close(self) -> None:
        self.bar.close()


def cmd_simulate(args: argparse.Namespace) -> int:
    cfg, seconds = config_from_args(args)
    _finite("--checkpoint-every", args.checkpoint_every)
    if args.vtk is not None:
        if args.checkpoint:
            raise ConfigError("invalid options: --vtk and --checkpoint together: the checkpoint does not keep the ball paths")
        _finite("--vtk-every", args.vtk_every)
        if not args.vtk_every > 0:
            raise ConfigError(f"invalid option: --vtk-every = {args.vtk_every:g}: a number > 0 [s]")
        from .vtk import _meshio

        _meshio()  # refused before the run if meshio is missing
    progress = Progress(seconds, cfg.settle_seconds, False if args.no_progress else None)
    lost: tuple[str, Any, Path | None] | None = None
    try:
        if args.checkpoint:
            from .checkpoint import CheckpointWriteError, run_with_checkpoints

            try:
                mill, series, resumed = run_with_checkpoints(
                    cfg, seconds, args.checkpoint, every_wall_seconds=args.checkpoint_every, on_progress=progress
                )
            except CheckpointWriteError as e:
                mill, series, resumed = e.mill, e.series, False
                lost = (f"--checkpoint {args.checkpoint}", str(e), Path(args.checkpoint).parent)
            result = result_of(cfg.resolved(), mill, series=series)
            result.summary["resumed"] = resumed
        else:
            result = simulate(cfg, seconds, record_balls=args.vtk is not None, on_progress=progress)
    finally:
        progress.close()
    # The result goes to stdout before anything else is written, so a failed write loses nothing.
    if args.json:
        print_json(result.summary)
    else:
        print(f"planetmill simulate: {cfg.n_balls} balls, {cfg.speed_rpm:g} r/min, {seconds:g} s milled")
        print(format_summary(result.summary))
    sys.stdout.flush()
    if args.vtk is not None and lost is None:
        try:
            pvd = write_vtk(result, args.vtk, args.vtk_every)
            if not args.json:
                print(f"  ParaView series: {pvd}")
        except OSError as e:
            lost = (f"--vtk {args.vtk}", e.strerror or str(e), None)
    if lost is not None:
        what, error, near = lost
        stamp = time.strftime("%Y%m%dT%H%M%S")
        saved = save_beside(result.summary, f"planetmill-simulate-{stamp}.json", near if near and near.is_dir() else None)
        report_lost_write("simulate", what, error, saved)
        return 1
    return 0


def write_vtk(result: SimulationResult, out_dir: str | Path, every_seconds: float) -> Path:
    """The run's ball paths as a ParaView series (``vtk.write_result``), one frame every
    ``every_seconds`` [s] of the recorded samples, from the first (t = 0) to the last."""
    from types import SimpleNamespace

    from .vtk import write_result

    t = np.asarray(result.series["time"], float)
    step = max(1, round(every_seconds / float(np.median(np.diff(t))))) if len(t) > 1 else 1
    keep = list(range(0, len(t), step))
    if keep[-1] != len(t) - 1:  # the final state always; it replaces a frame less than half a step before
        if t[-1] - t[keep[-1]] < 0.5 * every_seconds and len(keep) > 1:
            keep[-1] = len(t) - 1
        else:
            keep.append(len(t) - 1)
    series = {k: np.asarray(result.series[k])[keep] for k in ("time", "positions_bowl", "velocities", "spins") if k in result.series}
    return write_result(SimpleNamespace(series=series, config=result.config), out_dir)


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The whole command line, or, when ``argv`` names a command, a parser whose only other
    module imported is that command's (the same options and the same behaviour for it)."""
    parser = Parser(
        prog="planetmill", description="Discrete-element simulation of a planetary ball mill (PFC linear model)."
    )
    from . import __version__

    parser.add_argument("--version", action="version", version=f"planetmill {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    p = sub.add_parser("simulate", help="run one simulation and print its summary")
    add_model_options(p)
    p.add_argument("--checkpoint", metavar="FILE", help="checkpoint file: resume from it if it holds this run, save to it as the run goes")
    p.add_argument("--checkpoint-every", type=number("s"), default=60.0, metavar="S", help="wall seconds between checkpoints (default 60)")
    p.add_argument("--vtk", metavar="DIR", help="write the run as a ParaView series here (.vtu frames + planetmill.pvd)")
    p.add_argument("--vtk-every", type=number("s"), default=0.01, metavar="S", help="milled seconds between VTK frames (default 0.01)")
    p.set_defaults(func=cmd_simulate)
    command = next((a for a in (argv or []) if not a.startswith("-")), None)
    if command in SUBCOMMANDS:
        modules = [SUBCOMMANDS[command]]
    elif command == "simulate":
        modules = []
    else:  # help, no command, or a typo: every command, so that the message lists them all
        modules = list(SUBCOMMANDS.values())
    for name in modules:
        importlib.import_module(name).add_subcommand(sub, add_model_options)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        check_output_paths(args)
        return func(args)
    except InstabilityError as e:
        print(f"planetmill {args.command}: unstable: {e}", file=sys.stderr)
        return 3
    except (PlanetmillError, ValueError) as e:
        print(f"planetmill {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        # A run that could keep its work says where (`simulate --checkpoint`: CheckpointInterrupted).
        print(f"planetmill {args.command}: interrupted" + (f"; {e}" if str(e) else ""), file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader of stdout went away (`--json | head -c 300`): stop quietly, as a shell tool
        # killed by SIGPIPE does; stdout goes to /dev/null so the exit flush cannot fail again.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141


def run() -> NoReturn:
    """The ``planetmill`` command: ``main()``, then exit with its code.

    When ``main`` returns, whatever the command could store is stored. A Ctrl-C during the
    interpreter's shutdown that follows (multiprocessing's exit handlers, module teardown) then
    ends the process by the signal's default action, quietly, as one during Python's own
    finalization does, instead of printing a KeyboardInterrupt traceback from an exit handler.
    A SIGINT the caller set to be ignored stays ignored."""
    code = main()
    if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, signal.SIG_DFL)
    sys.exit(code)


if __name__ == "__main__":
    run()
