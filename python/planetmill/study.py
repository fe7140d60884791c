"""Design studies: vary one factor of the paper's mill, the rest fixed, and see what the power,
the kinetic energy relative to the bowl, the impacts and the motion regime do.

``planetmill study PARAM VALUES... [--speeds RPM ...] [--seconds S] [--out DIR] [--json]``

PARAM (docs/studies.md): ``speed`` [r/min], ``speed-ratio`` [-], ``ball-diameter-mass`` [mm]
(same filling mass: the number of balls scales as d^-3, rounded), ``ball-diameter-number`` [mm]
(same number of balls), ``balls`` [-], ``bowl-diameter`` [mm], ``bowl-height`` [mm],
(lengths also with a unit suffix, parsed: ``15mm``, ``1.5cm``, ``0.015m``; a bare number is mm)
``friction`` [-] (ball and wall alike), ``restitution`` [-] (mapped to V_dn = V_ds = beta with
e = exp(-pi beta / sqrt(1 - beta^2)), the dp_mode 0 binary restitution). A changed ball
diameter scales the ball stiffness per the paper's Eq. 5, k = 4 r E.

The runs go to all cores at once from one call (the kernel steps with the GIL released, no
Python per step); each records the ball paths for the regime.
"""

from __future__ import annotations

import argparse
import json
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .config import MillConfig, check_run_time
from .exceptions import ConfigError
from .impacts import impact_summary, with_restitution
from .motion import classify
from .simulate import DEFAULT_SAMPLE_INTERVAL, SimulationResult, simulate_many

#: Young's modulus behind the paper's per-entity stiffness k = 4 r E (Eq. 5) [Pa].
YOUNG_MODULUS = 70e9


@dataclass(frozen=True)
class Factor:
    """One design factor: its unit, a check of each value, and how it changes a config."""

    name: str
    unit: str
    help: str
    check: Callable[[float], str | None]
    apply: Callable[[MillConfig, float, MillConfig], MillConfig]


def _positive(v: float) -> str | None:
    return None if v > 0 else "a number > 0"


def _non_negative(v: float) -> str | None:
    return None if v >= 0 else "a number >= 0"


def _whole(v: float) -> str | None:
    return None if v >= 1 and float(v).is_integer() else "a whole number >= 1"


def _restitution(v: float) -> str | None:
    return None if 0 < v <= 1 else "a number in (0, 1]"


def _with_ball_diameter(cfg: MillConfig, d_mm: float, base: MillConfig, same_mass: bool) -> MillConfig:
    r = d_mm / 2000.0
    changes: dict[str, Any] = {
        "ball_radius": r,
        # Eq. 5 of the paper: per-entity stiffness 4 r E; scale the base's values with r.
        "ball_kn": base.ball_kn * r / base.ball_radius,
        "ball_ks": base.ball_ks * r / base.ball_radius,
    }
    if same_mass:
        changes["n_balls"] = max(1, round(base.n_balls * (base.ball_radius / r) ** 3))
    return cfg.with_(**changes)


FACTORS: dict[str, Factor] = {
    f.name: f
    for f in [
        Factor("speed", "r/min", "disc speed", _non_negative, lambda c, v, b: c.with_(speed_rpm=v)),
        Factor("speed-ratio", "", "bowl to disc speed ratio (read as --kinematics says)", _non_negative, lambda c, v, b: c.with_(speed_ratio=v)),
        Factor(
            "ball-diameter-mass", "mm", "ball diameter, same filling mass (balls ~ d^-3, rounded)", _positive,
            lambda c, v, b: _with_ball_diameter(c, v, b, True),
        ),
        Factor(
            "ball-diameter-number", "mm", "ball diameter, same number of balls", _positive,
            lambda c, v, b: _with_ball_diameter(c, v, b, False),
        ),
        Factor("balls", "", "number of balls", _whole, lambda c, v, b: c.with_(n_balls=int(v))),
        Factor("bowl-diameter", "mm", "bowl inner diameter", _positive, lambda c, v, b: c.with_(bowl_radius=v / 2000.0)),
        Factor("bowl-height", "mm", "bowl inner height", _positive, lambda c, v, b: c.with_(bowl_height=v / 1000.0)),
        Factor(
            "friction", "", "friction coefficient, ball-ball and ball-wall", _non_negative,
            lambda c, v, b: c.with_(ball_friction=v, wall_friction=v),
        ),
        Factor(
            "restitution", "", "normal restitution e: V_dn = V_ds = beta(e) (linear law), every impact's e (hertz_mindlin)",
            _restitution, lambda c, v, b: with_restitution(c, v),
        ),
    ]
}

#: Quantities of a study row drawn against the factor: key, label, unit, file name.
PLOTS = [
    ("power_w", "mean power (wall work / milled time)", "W", "power.png"),
    ("power_steady_w", "steady power (start-up cut off)", "W", "power_steady.png"),
    ("kinetic_rel_per_ball_j", "kinetic energy per ball, relative to the bowl", "J", "kinetic_rel.png"),
    ("collision_frequency_hz", "collisions per second (all contacts)", "1/s", "collision_frequency.png"),
    ("mean_impact_energy_j", "mean impact energy 0.5 m_c v_n^2", "J", "mean_impact_energy.png"),
    ("specific_power_w_per_kg", "specific power (power / ball mass)", "W/kg", "specific_power.png"),
]


def factor(name: str) -> Factor:
    """The factor called ``name`` (``_`` and ``-`` alike); ConfigError naming the choices."""
    key = name.strip().lower().replace("_", "-")
    if key not in FACTORS:
        raise ConfigError(f"invalid PARAM {name!r}: one of {', '.join(FACTORS)}")
    return FACTORS[key]


#: Length units a study value may carry, in metres each.
LENGTH_UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "um": 1e-6, "µm": 1e-6}
_WITH_UNIT = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([a-zµ]+)\s*$", re.IGNORECASE)


def parse_value(f: Factor, v: str | float) -> float:
    """One study value in the factor's unit: a number (read in that unit) or, for a length, a
    number with a unit suffix (``15mm``, ``1.5cm``, ``0.015m``); ConfigError naming it."""
    if isinstance(v, str) and (m := _WITH_UNIT.match(v)):
        unit = m.group(2).lower()
        if f.unit not in LENGTH_UNITS:
            raise ConfigError(f"invalid VALUE {v!r} for {f.name}: a plain number" + (f" [{f.unit}]" if f.unit else ""))
        if unit not in LENGTH_UNITS:
            raise ConfigError(f"invalid VALUE {v!r} for {f.name}: a length, with a unit of {', '.join(LENGTH_UNITS)}")
        return float(m.group(1)) * LENGTH_UNITS[unit] / LENGTH_UNITS[f.unit]
    try:
        return float(v)
    except (TypeError, ValueError):
        raise ConfigError(f"invalid VALUE {v!r} for {f.name}: a number" + (f" [{f.unit}] or with a unit, e.g. 15mm" if f.unit in LENGTH_UNITS else "")) from None


def parse_values(f: Factor, values: Sequence[str | float]) -> list[float]:
    """The study values as numbers in the factor's unit, each checked; ConfigError naming the
    first bad one."""
    if not values:
        raise ConfigError(f"invalid VALUES for {f.name}: give at least one")
    out = []
    for v in values:
        x = parse_value(f, v)
        if not math.isfinite(x):
            raise ConfigError(f"invalid VALUE {v!r} for {f.name}: a finite number")
        why = f.check(x)
        if why:
            raise ConfigError(f"invalid VALUE {v!r} for {f.name}: {why}")
        out.append(x)
    return out


def study_configs(base: MillConfig, param: str, values: Sequence[float | str], speeds: Sequence[float] | None = None) -> list[tuple[float, float, MillConfig]]:
    """(speed, value, config) for every speed and value, each config checked by the core."""
    f = factor(param)
    vals = parse_values(f, values)
    if speeds is not None and f.name == "speed":
        raise ConfigError("invalid option: --speeds (or --speed) cannot be given when PARAM is speed")
    speeds = [base.speed_rpm] if not speeds or f.name == "speed" else list(speeds)
    out = []
    for s in speeds:
        if not (math.isfinite(s) and s >= 0):
            raise ConfigError(f"invalid option: --speeds {s}: each a number >= 0 [r/min]")
        for v in vals:
            # With base.dt = None each value picks its own recommended step (stiffness, mass
            # and damping change with some factors).
            try:
                cfg = f.apply(base.with_(speed_rpm=float(s)), v, base).resolved()
            except ConfigError as e:
                unit = f" {f.unit}" if f.unit else ""
                hint = f"; a bare number is {f.unit}, write {v:g}m for metres" if f.unit == "mm" and v < 1 else ""
                raise ConfigError(f"{e} (study {f.name} = {v:g}{unit}{hint})") from None
            out.append((cfg.speed_rpm, v, cfg))
    return out


def run_recorded(
    configs: Sequence[MillConfig], seconds: float, sample_interval: float = DEFAULT_SAMPLE_INTERVAL, threads: int = 0
) -> list[SimulationResult]:
    """``simulate_many`` with the ball paths recorded (the regime classification reads them):
    the runs step in the kernel on ``threads`` cores with the GIL released, and runs that differ
    only in speed settle once. A run that fails raises after all runs end."""
    return simulate_many(configs, seconds, sample_interval, threads, record_balls=True)


def row_of(param: str, value: float, res: SimulationResult) -> dict[str, Any]:
    """One study row: the factor's value and what the run gave."""
    s = res.summary
    imp = impact_summary(res.impacts, s["seconds"], res.config, s["power_w"])
    reg = classify(res)
    cfg = res.config
    return {
        "param": param,
        "value": value,
        "speed_rpm": cfg.speed_rpm,
        "n_balls": cfg.n_balls,
        "ball_diameter_mm": 2000.0 * cfg.ball_radius,
        "viscous_normal": cfg.viscous_normal,
        "dt": cfg.dt,
        "power_w": s["power_w"],
        "power_sem_w": s["power_sem_w"],
        "power_mean_w": s["power_mean_w"],
        "power_steady_w": s["power_steady_w"],
        "power_steady_sem_w": s["power_steady_sem_w"],
        "kinetic_rel_per_ball_j": s["kinetic_rel_per_ball_j"],
        "collision_frequency_hz": imp["collision_frequency_hz"],
        "collision_frequency_per_ball_hz": imp["collision_frequency_per_ball_hz"],
        "mean_impact_energy_j": imp["mean_impact_energy_j"],
        "mean_ball_wall_impact_energy_j": imp["ball_wall"]["mean_impact_energy_j"],
        "specific_power_w_per_kg": imp["specific_power_w_per_kg"],
        "dissipation_share_ball_ball": imp["dissipation_share_ball_ball"],
        "friction_fraction": s["friction_fraction"],
        "energy_residual": s["energy_residual"],
        "regime": reg.regime,
        "flight_share": reg.flight_share,
        "wall_carry": reg.carry,
    }


@dataclass
class Study:
    """A finished study: the factor, its rows (one per speed and value) and the run settings."""

    param: str
    unit: str
    seconds: float
    rows: list[dict[str, Any]] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return {"param": self.param, "unit": self.unit, "seconds": self.seconds, "rows": self.rows}


def run_study(
    base: MillConfig,
    param: str,
    values: Sequence[float | str],
    speeds: Sequence[float] | None = None,
    seconds: float = 2.0,
    sample_interval: float = DEFAULT_SAMPLE_INTERVAL,
    threads: int = 0,
) -> Study:
    """Run the study: every value of ``param`` at every speed [r/min], ``seconds`` [s] milled
    each after the config's settle phase."""
    f = factor(param)
    seconds = check_run_time(seconds, "--seconds")
    plan = study_configs(base, f.name, values, speeds)
    results = run_recorded([c for _, _, c in plan], seconds, sample_interval, threads)
    rows = [row_of(f.name, v, r) for (_, v, _), r in zip(plan, results)]
    return Study(param=f.name, unit=f.unit, seconds=seconds, rows=rows)


COLUMNS = [
    ("speed_rpm", "r/min", "{:.0f}"),
    ("value", "", "{:g}"),
    ("n_balls", "balls", "{:d}"),
    ("power_w", "P mean W", "{:.3g}"),
    ("power_steady_w", "P steady W", "{:.3g}"),
    ("kinetic_rel_per_ball_j", "Ek_rel/ball J", "{:.3g}"),
    ("collision_frequency_hz", "coll 1/s", "{:.3g}"),
    ("mean_impact_energy_j", "E_imp J", "{:.3g}"),
    ("specific_power_w_per_kg", "P/m W/kg", "{:.3g}"),
    ("dissipation_share_ball_ball", "bb share", "{:.2f}"),
    ("regime", "regime", "{}"),
]


def format_table(study: Study) -> str:
    """The study as a plain-text table (a study of the number of balls shows it once)."""
    columns = [c for c in COLUMNS if not (study.param == "balls" and c[0] == "n_balls")]
    head = [label if key != "value" else f"{study.param}" + (f" [{study.unit}]" if study.unit else "") for key, label, _ in columns]
    body = []
    for r in study.rows:
        cells = []
        for key, _, fmt in columns:
            v = r.get(key)
            cells.append("n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else fmt.format(v))
        body.append(cells)
    widths = [max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(head)]
    line = lambda cells: "  ".join(c.rjust(w) for c, w in zip(cells, widths))
    return "\n".join([line(head), line(["-" * w for w in widths]), *map(line, body)])


def plot_study(study: Study, out_dir: str | Path) -> list[Path]:
    """PNG plots of each quantity in ``PLOTS`` against the factor, one line per speed, the
    motion regime marked at each point. Returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    markers = {"cascading": "o", "cataracting": "^", "rolling with the wall": "s", "at rest": "x"}
    speeds = sorted({r["speed_rpm"] for r in study.rows})
    xkey = "speed_rpm" if study.param == "speed" else "value"
    written = []
    for key, label, unit, name in PLOTS:
        fig, ax = plt.subplots(figsize=(6, 4))
        groups = [study.rows] if study.param == "speed" else [[r for r in study.rows if r["speed_rpm"] == s] for s in speeds]
        for g in groups:
            g = sorted(g, key=lambda r: r[xkey])
            x = [r[xkey] for r in g]
            y = [r[key] for r in g]
            line = ax.plot(x, y, "-", label=None if study.param == "speed" else f"{g[0]['speed_rpm']:.0f} r/min")[0]
            for xi, yi, r in zip(x, y, g):
                ax.plot([xi], [yi], markers.get(r["regime"], "o"), color=line.get_color())
        for regime, m in markers.items():
            if any(r["regime"] == regime for r in study.rows):
                ax.plot([], [], m, color="gray", label=regime)
        ax.set_xlabel(f"{study.param}" + (f" [{study.unit}]" if study.unit else ""))
        ax.set_ylabel(f"{label} [{unit}]")
        ax.legend(fontsize=8)
        ax.set_title(f"{label} vs {study.param}", fontsize=10)
        fig.tight_layout()
        path = out / name
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


def cmd_study(args: argparse.Namespace) -> int:
    from .cli import config_from_args, json_safe, print_json

    f = factor(args.param)
    speeds = args.speeds
    base, seconds = config_from_args(args)
    if args.dt is None:
        base = base.with_(dt=None)
    if args.workers is not None and args.workers < 0:
        raise ConfigError(f"invalid option: --workers = {args.workers}: a whole number >= 1 (0: all cores)")
    study = run_study(base, f.name, args.values, speeds, seconds, threads=args.workers or 0)
    if args.out:
        out = Path(args.out)
        plot_study(study, out)
        (out / "study.json").write_text(json.dumps(json_safe(study.as_dict()), indent=1))
        (out / "study.txt").write_text(format_table(study) + "\n")
    if args.json:
        print_json(study.as_dict())
    else:
        print(f"planetmill study: {f.name} ({f.help}), {seconds:g} s milled per run")
        print(format_table(study))
        if args.out:
            print(f"plots and tables in {args.out}")
    return 0


def add_subcommand(subparsers: Any, add_model_options: Callable[..., None]) -> None:
    """Register ``planetmill study``."""
    names = "; ".join(f"{f.name}" + (f" [{f.unit}]" if f.unit else "") + f": {f.help}" for f in FACTORS.values())
    p = subparsers.add_parser(
        "study",
        help="vary one design factor with the rest of the paper's mill fixed",
        description=f"Vary one design factor, the rest of the mill fixed. PARAM is one of: {names}.",
    )
    p.add_argument("param", metavar="PARAM", help="the factor to vary (see above)")
    p.add_argument("values", nargs="+", metavar="VALUE", help="its values, in the unit given above (lengths also as 15mm, 1.5cm, 0.015m)")
    add_model_options(p, speed=False)
    # --speeds and --workers as in sweep and reproduce; --speed and --threads are the older spellings.
    from .cli import number

    p.add_argument("--speeds", "--speed", dest="speeds", type=number("r/min"), nargs="+", metavar="RPM",
                   help="disc speed(s) [r/min] to run the study at (default 400); --speed is the same")
    p.add_argument("--out", metavar="DIR", help="write PNG plots, study.json and study.txt here")
    p.add_argument("--workers", "--threads", dest="workers", type=int, metavar="N",
                   help="runs at once (default: all cores); --threads is the same")
    p.set_defaults(func=cmd_study)


__all__ = ["FACTORS", "Factor", "Study", "add_subcommand", "factor", "format_table", "parse_values", "plot_study", "run_recorded", "run_study", "study_configs"]
