"""The numbers the report's sections and summary.json share (one definition each)."""

from __future__ import annotations

import math
import weakref
from dataclasses import asdict
from typing import Any

from .. import analysis, paper
from ..calibrate import steady_power
from ..config import MillConfig
from .study import Study

#: Each run's steady power, worked out once: the report's sections, figures, summary.json and
#: runs.csv each ask for it, ~8 times a run (35 s of the tiny report's 39 s of writing). Keyed by
#: the record's id, with a weak reference that tells a new record at a reused id.
_STEADY_POWER: dict[int, tuple[weakref.ref[Any], tuple[float, float]]] = {}


def run_power(rec: Any) -> tuple[float, float]:
    """Steady power [W] and its standard error [W] of a run (``calibrate.steady_power``, the
    estimator of the summary's ``power_steady_w``): what the report compares with a measurement."""
    hit = _STEADY_POWER.get(id(rec))
    if hit is not None and hit[0]() is rec:
        return hit[1]
    value = steady_power(rec.series, rec.summary)
    _STEADY_POWER[id(rec)] = (weakref.ref(rec), value)
    return value


#: The settings in which the report's runs differ, beside the speed, the balls and V: the loop's
#: effect parameters, L_d, the dashpot mode (the loop's model forms), the placement seed, and
#: where the run started (``premilled_s``: the milled time of the charge it continued, 0 from rest).
RUN_SETTINGS = ("local_damping", "viscous_normal", "viscous_shear", "rolling_friction", "air_drag_cd", "charge_damping",
                "liner_friction", "liner_viscous", "dashpot_mode", "seed", "premilled_s")


def run_settings(r: Any) -> dict[str, Any]:
    """``RUN_SETTINGS`` of one run (a RunRecord): what tells two runs apart that the speed,
    the balls and V do not."""
    c = r.config
    start = getattr(r, "start", None)
    return {**{k: getattr(c, k) for k in RUN_SETTINGS[:-1]}, "premilled_s": float(start.seconds) if start is not None else 0.0}


def run_effects(r: Any) -> str:
    """The settings of ``run_settings`` that are not the paper's defaults, in words (the
    'Every run' table's column): ``seed 2, charge_damping 25, milled start 0.5 s``."""
    d = MillConfig()
    s = run_settings(r)
    parts = [f"{k} {s[k]:g}" for k in RUN_SETTINGS[3:8] if s[k] is not None and s[k] != getattr(d, k)]
    if s["local_damping"] != d.local_damping:
        parts.insert(0, f"L_d {s['local_damping']:g}")
    if s["viscous_shear"] != s["viscous_normal"]:
        parts.insert(0, f"V_ds {s['viscous_shear']:g}")
    if s["dashpot_mode"] != d.dashpot_mode:
        parts.append(f"dashpot mode {s['dashpot_mode']}")
    if s["seed"] != d.seed:
        parts.append(f"seed {s['seed']}")
    if s["premilled_s"]:
        parts.append(f"milled start {s['premilled_s']:g} s")
    return ", ".join(parts) or "-"


def powers(rec: Any) -> dict[str, float]:
    """Both powers of a run under the one vocabulary (docs/model.md, 'Power'): ``power_w`` =
    ``power_mean_w`` (wall work / milled time, start-up included, the paper's definition) with
    ``power_sem_w`` = ``power_mean_sem_w``, and ``power_steady_w`` with ``power_steady_sem_w``
    and ``steady_start_s`` (where the steady state was found to start)."""
    s = rec.summary
    p, sem = run_power(rec)
    return {
        "power_w": s["power_w"],
        "power_sem_w": s.get("power_sem_w", float("nan")),
        "power_mean_w": s.get("power_mean_w", s["power_w"]),
        "power_mean_sem_w": s.get("power_mean_sem_w", s.get("power_sem_w", float("nan"))),
        "power_steady_w": p,
        "power_steady_sem_w": sem,
        "steady_start_s": s.get("steady_start_s", float("nan")),
    }


def kinetic_fit(study: Study) -> analysis.PowerLawFit:
    """E_k per ball (lab) against speed at the calibrated V."""
    speeds = sorted(study.calibrated)
    return analysis.power_law_fit(speeds, [study.calibrated[n].summary["kinetic_per_ball_j"] for n in speeds])


def bowl_translation_ke(config: MillConfig) -> float:
    """Kinetic energy of one ball moving with the bowl centre, 1/2 m (R w)^2 [J]: the floor of
    the lab-frame figure, and most of it."""
    m = 4.0 / 3.0 * math.pi * config.ball_radius**3 * config.ball_density
    return 0.5 * m * (config.disc_radius * 2 * math.pi * config.speed_rpm / 60.0) ** 2


def _pct(a: float, b: float) -> float:
    return 100.0 * (a - b) / b if b else float("nan")


def build_summary(study: Study) -> dict[str, Any]:
    """The content of summary.json (see docs/reproduce.md)."""
    out: dict[str, Any] = {}
    cal0 = study.calibration.per_speed[0.0]
    cal10 = study.calibration.per_speed[paper.MECHANICAL_LOSS]
    for m in study.measured:
        n = m.speed_rpm
        rec = study.calibrated[n]
        p, _sem = run_power(rec)
        row = study.model_row(n)
        c0, c10 = cal0[n], cal10[n]
        split = analysis.power_split(rec.summary)
        out[f"{n:g}"] = {
            "calibrated_viscous": c0.viscous,
            "calibrated_viscous_err": c0.viscous_err,
            "calibration_status": c0.status,
            **powers(rec),
            "measured_power_w": m.power_w,
            "relative_error_pct": _pct(p, m.power_w),
            "curve_power_w": c0.power_w,
            "curve_power_err_w": c0.power_err_w,
            "kinetic_per_ball_j": rec.summary["kinetic_per_ball_j"],
            "kinetic_rel_per_ball_j": rec.summary["kinetic_rel_per_ball_j"],
            "bowl_translation_ke_j": bowl_translation_ke(rec.config),
            "friction_power_w": rec.summary["friction_power_w"],
            "friction_fraction": rec.summary["friction_fraction"],
            "power_split_w": {k: v for k, v in split.items() if k.endswith("_w")},
            "energy_residual": rec.summary["energy_residual"],
            "dt": rec.summary["dt"],
            "seconds": rec.seconds,
            "mechanical_loss_10pct": {
                "target_w": c10.target_w,
                "calibrated_viscous": c10.viscous,
                "calibrated_viscous_err": c10.viscous_err,
                "calibration_status": c10.status,
                "curve_power_w": c10.power_w,
                "relative_error_pct": c10.relative_error_pct,
            },
            "global_viscous_power_w": study.global_runs[n].summary["power_w"],
            "global_viscous_power_steady_w": run_power(study.global_runs[n])[0],
            "paper": None if row is None else asdict(row),
        }
    kf = kinetic_fit(study)
    out["power_law_kinetic"] = {"exponent": kf.b, "r2": kf.r2, "a": kf.a, "exponent_err": kf.b_err, "r2_linear": kf.r2_linear}
    speeds = [m.speed_rpm for m in study.measured]
    sim_p = [run_power(study.calibrated[n])[0] for n in speeds]
    lin = analysis.linear_fit(speeds, sim_p)
    mlin = analysis.linear_fit(speeds, [m.power_w for m in study.measured])
    out["power_linear"] = {"slope_w_per_rpm": lin.slope, "intercept_w": lin.intercept, "r2": lin.r2}
    out["measured_power_linear"] = {"slope_w_per_rpm": mlin.slope, "intercept_w": mlin.intercept, "r2": mlin.r2}
    v0 = [study.grid_record(n, min(study.settings.viscous_grid)) for n in speeds]
    if all(r is not None for r in v0):
        pl = analysis.power_law_fit(speeds, [run_power(r)[0] for r in v0])
        out["power_law_power_undamped"] = {"exponent": pl.b, "r2": pl.r2}
    out["power_law_power_measured"] = {"exponent": analysis.power_law_fit(speeds, [m.power_w for m in study.measured]).b}
    out["global_viscous"] = {f"{loss:g}": g.as_dict() for loss, g in study.calibration.global_fit.items()}
    out["calibration"] = {
        f"{loss:g}": {f"{n:g}": c.as_dict() for n, c in per.items()} for loss, per in study.calibration.per_speed.items()
    }
    out["curves"] = {
        f"{n:g}": {"viscous": c.viscous.tolist(), "power_w": c.power_w.tolist(), "power_sem_w": c.power_sem_w.tolist(),
                   "degree": c.degree, "scale": c.scale, "chi2_dof": c.chi2_dof, "birge": c.birge}
        for n, c in study.calibration.curves.items()
    }
    out["sensitivity_400"] = _sensitivity(study)
    out["settings"] = asdict(study.settings)
    out["runs"] = [
        {"purpose": purpose, "key": r.key, "speed_rpm": r.config.speed_rpm, "kinematics": r.config.kinematics,
         "n_balls": r.config.n_balls, "viscous": r.config.viscous_normal, **run_settings(r), "dt": r.summary["dt"],
         "seconds": r.seconds, **powers(r), "energy_residual": r.summary["energy_residual"], "reused": bool(r.reused)}
        for purpose, r in study.runs
    ]
    out["n_runs"] = study.n_runs
    out["max_energy_residual"] = max_residual(study)
    out["runs_csv"] = RUNS_CSV
    out["wall_seconds"] = study.wall_seconds
    from ..store import CODE_VERSION

    out["code_version"] = CODE_VERSION
    return out


#: Every run of the study, one line each, beside the report.
RUNS_CSV = "runs.csv"


def max_residual(study: Study) -> float:
    """The largest energy-balance residual of any run of the study, the picture included."""
    return max([r.summary["energy_residual"] for _, r in study.runs] + [study.picture.summary["energy_residual"]])


def _sensitivity(study: Study) -> dict[str, Any]:
    speed = 400.0 if 400.0 in study.calibration.curves else max(study.calibration.curves)
    out = {}
    for v in (0.0, 0.3, 0.6):
        r = study.grid_record(speed, v)
        if r is not None:
            out[f"{v:g}"] = {**powers(r), "speed_rpm": speed}
    return out
