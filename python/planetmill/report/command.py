"""``planetmill reproduce``: options, writing the report's files."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from ..config import MillConfig
from ..exceptions import ConfigError
from .figures import make_figures
from .sections import SECTIONS
from .study import PRESETS, Settings, Study, run_study
from .summary import RUN_SETTINGS, RUNS_CSV, build_summary, powers, run_settings
from .webpage import markdown_to_html


def write_report(study: Study, out: str | Path) -> dict[str, Path]:
    """Write the figures, report.md, report.html and summary.json into ``out``."""
    from ..cli import json_safe

    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    make_figures(study, d)  # the loop's figures too (figures.loop_figures)
    md = "\n\n".join(sec(study) for sec in SECTIONS) + "\n"
    paths = {"md": d / "report.md", "html": d / "report.html", "json": d / "summary.json"}
    paths["md"].write_text(md, encoding="utf-8")
    paths["html"].write_text(markdown_to_html(md), encoding="utf-8")
    summary = build_summary(study)
    if study.loop is not None:
        summary["loop"] = study.loop.to_json()
    paths["json"].write_text(json.dumps(json_safe(summary), indent=1) + "\n", encoding="utf-8")
    paths["csv"] = write_runs_csv(study, d / RUNS_CSV)
    return paths


#: The columns of runs.csv: what the run was for, the settings that differ between runs, both
#: powers with their errors [W], the energy-balance residual, whether the store had it.
CSV_COLUMNS = ["purpose", "key", "speed_rpm", "kinematics", "n_balls", *RUN_SETTINGS, "dt", "settle_seconds", "seconds", "power_mean_w", "power_mean_sem_w", "power_steady_w", "power_steady_sem_w",
               "steady_start_s", "energy_residual", "reused"]


def write_runs_csv(study: Study, path: Path) -> Path:
    """Every run of the study, the ball picture last, one line each (``CSV_COLUMNS``)."""
    import csv

    def line(purpose: str, key: str, cfg: Any, seconds: float, pw: dict[str, float], residual: float, reused: bool,
             start: Any = None) -> list[Any]:
        values = {"purpose": purpose, "key": key, "speed_rpm": cfg.speed_rpm, "kinematics": cfg.kinematics,
                  "n_balls": cfg.n_balls, **run_settings(SimpleNamespace(config=cfg, start=start)), "dt": cfg.dt,
                  "settle_seconds": cfg.settle_seconds, "seconds": seconds, **pw, "energy_residual": residual, "reused": int(reused)}
        return [_csv_value(values.get(c)) for c in CSV_COLUMNS]

    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(CSV_COLUMNS)
        for purpose, r in study.runs:
            w.writerow(line(purpose, r.key, r.config, r.seconds, powers(r), r.summary["energy_residual"], bool(r.reused), r.start))
        ps = study.picture.summary
        pic = {"power_mean_w": ps["power_w"], "power_mean_sem_w": ps.get("power_sem_w"), "power_steady_w": None,
               "power_steady_sem_w": None, "steady_start_s": None}
        w.writerow(line("ball picture", "", study.picture.config, ps["seconds"], pic, ps["energy_residual"], False))
    return path


def _csv_value(v: Any) -> Any:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    return repr(v) if isinstance(v, float) else v


def settings_from_args(args: argparse.Namespace) -> Settings:
    """The preset the options name, with ``--seconds`` overriding the milled time of each run."""
    if args.quick and args.tiny:
        raise ConfigError("invalid options: --quick and --tiny together; choose one")
    s = PRESETS["tiny" if args.tiny else "quick" if args.quick else "full"]
    if args.seconds is not None:
        if not (math.isfinite(args.seconds) and args.seconds > 0):
            raise ConfigError(f"invalid option: --seconds = {args.seconds}: a finite number > 0")
        from dataclasses import replace

        s = replace(s, seconds=args.seconds, long_seconds=max(args.seconds, s.long_seconds))
    if args.speeds is not None:
        from dataclasses import replace

        seen: set[float] = set()
        for x in args.speeds:
            if not (math.isfinite(x) and x > 0):
                raise ConfigError(f"invalid option: --speeds {x:g}: each speed a finite number > 0 [r/min], one of the measured speeds")
            if x in seen:
                raise ConfigError(f"invalid option: --speeds {x:g} given twice")
            seen.add(x)
        s = replace(s, speeds=tuple(float(x) for x in args.speeds))
    return s


def cmd_reproduce(args: argparse.Namespace) -> int:
    started = time.perf_counter()
    settings = settings_from_args(args)
    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"invalid option: --workers = {args.workers}: a whole number >= 1")
    base = MillConfig.from_toml(args.config) if args.config else MillConfig()
    from ..cli import check_step_count

    # The longest run at the smallest dt (the largest V of the grid) must be a sane number of steps.
    v = max(settings.viscous_grid)
    slowest = base.with_(settle_seconds=settings.settle_seconds, viscous_normal=v, viscous_shear=v).resolved()
    check_step_count(slowest, max(settings.seconds, settings.long_seconds))
    if args.store is not None:
        from ..store import ResultStore

        ResultStore(args.store).close()
    study = run_study(settings, base, store=args.store, workers=args.workers, scheduler=args.scheduler,
                      progress=not args.no_progress)
    try:
        paths = write_report(study, args.out)
    except OSError as e:
        # The study is done: write it elsewhere rather than lose it.
        import tempfile

        fallback = Path(tempfile.mkdtemp(prefix="planetmill-report-"))
        paths = write_report(study, fallback)
        print(f"planetmill reproduce: error: --out {args.out} could not be written ({e.strerror or e}); the report "
              f"of the finished study is in {fallback}", file=sys.stderr)
        return 1
    total = time.perf_counter() - started
    print(f"planetmill reproduce ({settings.name}): {study.n_runs} runs, {total:.0f} s in all (the runs "
          f"{study.wall_seconds:.0f} s, writing the report {total - study.wall_seconds:.0f} s); wrote "
          f"{paths['md']}, {paths['html'].name}, {paths['json'].name}, {paths['csv'].name} and {len(study.figures)} figures")
    return 0


def add_subcommand(subparsers: Any, add_model_options: Callable[..., None]) -> None:
    """Register ``planetmill reproduce``."""
    from ..cli import number

    p = subparsers.add_parser(
        "reproduce",
        help="rerun the seed paper's study and write a report with figures",
        description="Calibrate the viscous damping to the paper's measured power at 200-500 r/min, run the "
        "calibrated mill, and write report.md, report.html, summary.json and the paper's figures to --out. "
        "See docs/reproduce.md.",
    )
    p.add_argument("--out", default="reproduce-report", metavar="DIR", help="output directory (default reproduce-report)")
    p.add_argument("--quick", action="store_true", help="short runs: the same report in a couple of minutes")
    p.add_argument("--tiny", action="store_true", help="smoke test: runs of a few hundredths of a second (numbers meaningless)")
    p.add_argument("--seconds", type=number("s"), metavar="S", help="milled time of each calibration run [s] (overrides the preset)")
    p.add_argument("--speeds", type=number("r/min"), nargs="+", metavar="RPM", help="measured speeds to use (default all: 200 300 400 500)")
    p.add_argument("--config", metavar="FILE.toml", help="base settings (default: the paper's mill); V is calibrated")
    p.add_argument("--store", metavar="FILE", help="SQLite results store: reuse finished runs, keep new ones")
    p.add_argument("--workers", type=int, metavar="N", help="local worker processes (default: all cores)")
    p.add_argument("--scheduler", metavar="ADDR", help="Dask scheduler address, e.g. tcp://127.0.0.1:8786")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_reproduce)
