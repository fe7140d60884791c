"""The ``planetmill`` command line: ``simulate``, ``sweep``, ``reproduce``, ``loop``, ``study``.

Option names and JSON keys are a contract other tools call: keep them. Bad input exits 2 with
one line naming the option or setting, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import sys
from typing import Any, Callable

from .config import ACCURATE_DT, MillConfig, check_run_time, default, run_settings
from .exceptions import ConfigError, InstabilityError, PlanetmillError
from .simulate import DEFAULT_SECONDS, simulate

#: Modules that add a subcommand: each has ``add_subcommand(subparsers, add_model_options)``.
SUBCOMMAND_MODULES: list[str] = ["planetmill.sweep", "planetmill.report", "planetmill.study", "planetmill.loop"]


def add_model_options(p: argparse.ArgumentParser, seconds: bool = True, speed: bool = True) -> None:
    """The model options shared by ``simulate``, ``sweep``, ``loop`` and ``study``."""
    g = p.add_argument_group("model options")
    g.add_argument("--config", metavar="FILE.toml", help="settings file (flat name = value; optional [run] table)")
    if speed:
        g.add_argument("--speed", type=float, metavar="RPM", help=f"disc speed [r/min] (default {default('speed_rpm'):g})")
    g.add_argument("--local-damping", type=float, metavar="A", help=f"PFC local damping L_d, 0 <= A < 1 (default {default('local_damping'):g})")
    g.add_argument("--viscous", type=float, metavar="B", help=f"V_dn = V_ds, critical-damping ratio (default {default('viscous_normal'):g})")
    g.add_argument("--viscous-normal", type=float, metavar="B", help="V_dn alone")
    g.add_argument("--viscous-shear", type=float, metavar="B", help="V_ds alone")
    g.add_argument("--dashpot-mode", type=int, choices=[0, 1, 2, 3], help=f"PFC dp_mode (default {default('dashpot_mode')})")
    g.add_argument("--kinematics", choices=["paper", "disc-relative"], help=f"reading of the speed ratio (default {default('kinematics')})")
    g.add_argument("--settle", type=float, metavar="S", help=f"settle time at rest before milling [s] (default {default('settle_seconds'):g})")
    if seconds:
        g.add_argument("--seconds", type=float, metavar="S", help=f"milled time [s] (default {DEFAULT_SECONDS})")
    g.add_argument("--dt", type=float, metavar="DT", help=f"time step [s] (default: recommended, at most {ACCURATE_DT:g})")
    g.add_argument("--balls", type=int, metavar="N", help=f"number of balls (default {default('n_balls')})")
    g.add_argument("--seed", type=int, metavar="K", help=f"seed of the ball placement (default {default('seed')})")
    g.add_argument("--json", action="store_true", help="print one JSON object")


def _finite(name: str, value: float | None) -> None:
    if value is not None and not math.isfinite(value):
        raise ConfigError(f"invalid option: {name} = {value}: a finite number")


def config_from_args(args: argparse.Namespace) -> tuple[MillConfig, float]:
    """The config and milled time the model options describe: defaults, then the config file,
    then each option given."""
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
    cfg = cfg.with_(**changes)
    try:
        cfg = cfg.resolved()
    except ConfigError as e:
        raise ConfigError(f"{e} (check the matching option or config setting)") from None
    seconds = getattr(args, "seconds", None)
    if seconds is None:
        return cfg, run.get("seconds", DEFAULT_SECONDS)
    return cfg, check_run_time(seconds, "--seconds")


SUMMARY_ROWS = [
    ("speed_rpm", "disc speed", "r/min", "{:.0f}"),
    ("kinematics", "kinematics reading", "", "{}"),
    ("seconds", "milled time", "s", "{:.3f}"),
    ("dt", "time step", "s", "{:.3e}"),
    ("steps", "steps", "", "{:d}"),
    ("power_w", "power (wall work / time)", "W", "{:.2f}"),
    ("power_steady_w", "power, 2nd half slope", "W", "{:.2f}"),
    ("power_sem_w", "  its block-average error", "W", "{:.2f}"),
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


def cmd_simulate(args: argparse.Namespace) -> int:
    cfg, seconds = config_from_args(args)
    if args.checkpoint:
        from .checkpoint import run_with_checkpoints
        from .simulate import result_of

        _finite("--checkpoint-every", args.checkpoint_every)
        mill, series, resumed = run_with_checkpoints(cfg, seconds, args.checkpoint, every_wall_seconds=args.checkpoint_every)
        result = result_of(cfg, mill, series=series)
        result.summary["resumed"] = resumed
    else:
        result = simulate(cfg, seconds=seconds)
    if args.json:
        print_json(result.summary)
    else:
        print(f"planetmill simulate: {cfg.n_balls} balls, {cfg.speed_rpm:g} r/min, {seconds:g} s milled")
        print(format_summary(result.summary))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="planetmill", description="Discrete-element simulation of a planetary ball mill (PFC linear model)."
    )
    from . import __version__

    parser.add_argument("--version", action="version", version=f"planetmill {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    p = sub.add_parser("simulate", help="run one simulation and print its summary")
    add_model_options(p)
    p.add_argument("--checkpoint", metavar="FILE", help="checkpoint file: resume from it if it holds this run, save to it as the run goes")
    p.add_argument("--checkpoint-every", type=float, default=60.0, metavar="S", help="wall seconds between checkpoints (default 60)")
    p.set_defaults(func=cmd_simulate)
    for name in SUBCOMMAND_MODULES:
        module = importlib.import_module(name)
        module.add_subcommand(sub, add_model_options)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        return func(args)
    except InstabilityError as e:
        print(f"planetmill {args.command}: unstable: {e}", file=sys.stderr)
        return 3
    except (PlanetmillError, ValueError) as e:
        print(f"planetmill {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"planetmill {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
