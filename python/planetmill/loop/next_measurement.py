"""The next measurement: the one that separates rivals the data cannot tell apart."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..config import MillConfig
from ..measured import Measured
from .defaults import MILL_SPEED_RANGE, VIDEO_SD
from .design import DesignPoint, _run_points
from .error_model import Errors
from .fits import parameter_sd
from .observables import MEASURABLE
from .selection import Candidate


def _model_config(cand: Candidate, base: MillConfig, speed: float) -> MillConfig:
    model = cand.model
    assert model is not None
    return model.family.config(base, speed, model.kernel_values(cand.fit.x))


def next_measurement(
    rivals: Sequence[Candidate],
    data: Measured,
    base: MillConfig,
    seconds: float,
    err: Errors,
    sweep_kw: dict[str, Any],
    replicas: int = 2,
) -> dict[str, Any] | None:
    """The single measurement that separates the rivals best (Box & Hill 1967: where their
    predictions differ most in units of the combined uncertainty): motor power at a speed of
    the mill's range that was not measured, power with twice the balls at the top measured
    speed, or a kinetic energy from high-speed video at a measured speed. Each rival's fitted
    model is run at the new conditions (stored, ``replicas`` seeds); separation_sigma =
    |difference| / sqrt(measurement sd^2 + both predictions' sd^2), each prediction's sd its
    runs' (or emulator's) and its fitted parameters' in quadrature."""
    if len(rivals) < 2:
        return None
    power_rel = (float(np.median(data.power_sd / data.columns["power_w"])) if data.power_sd is not None else err.assumed_sd)
    lo, hi = MILL_SPEED_RANGE
    new_speeds = sorted({s for s in (lo, hi, 0.5 * (float(data.speeds.min()) + lo)) if s not in set(data.speeds.tolist())})
    top = float(data.speeds.max())
    conditions: list[tuple[str, str, dict[str, Any]]] = [("power_w", f"{s:g} r/min", {"speed_rpm": s}) for s in new_speeds]
    conditions.append(("power_w", f"{top:g} r/min with {2 * base.n_balls} balls", {"speed_rpm": top, "n_balls": 2 * base.n_balls}))
    points: list[tuple[int, int, DesignPoint]] = []
    for ci, (_, _, change) in enumerate(conditions):
        for ri, cand in enumerate(rivals):
            cfg = _model_config(cand, base, change["speed_rpm"]).with_(**{k: v for k, v in change.items() if k != "speed_rpm"})
            pt = DesignPoint(change["speed_rpm"], (), [cfg.with_(seed=cfg.seed + r) for r in range(replicas)])
            points.append((ci, ri, pt))
    _run_points([pt for _, _, pt in points], seconds, sweep_kw, "next measurement")
    options = []
    for ci, (quantity, condition, change) in enumerate(conditions):
        preds = []
        for ri, cand in enumerate(rivals):
            pt = next(p for c, r, p in points if c == ci and r == ri)
            y, e = pt.value("power_w")
            assert cand.model is not None
            y += cand.model.loss(cand.fit.x, change["speed_rpm"])
            # The fitted parameters' own uncertainty (issue 25), carried over as a relative sd
            # from the nearest measured speed, where the emulators know the model.
            near = int(np.argmin(np.abs(data.speeds - change["speed_rpm"])))
            at = float(cand.fit.predicted["power_w"][near])
            rel = parameter_sd(cand.model, cand.fit, float(data.speeds[near]), "power_w") / abs(at) if at else 0.0
            preds.append((y, math.hypot(e, rel * y)))
        options.append((quantity, condition, preds, power_rel))
    for out in ("kinetic_per_ball_j", "kinetic_rel_per_ball_j"):
        if out in data.columns:
            continue
        for i, s in enumerate(data.speeds):
            preds = [(float(c.fit.predicted[out][i]),
                      math.hypot(float(c.fit.predicted_sd[out][i]), parameter_sd(c.model, c.fit, float(s), out) if c.model else 0.0))
                     for c in rivals]
            options.append((out, f"{s:g} r/min", preds, VIDEO_SD))
    best = None
    for quantity, condition, preds, rel in options:
        (ya, ea), (yb, eb) = preds[0], preds[1]
        scale = max(abs(ya), abs(yb))
        sigma = math.sqrt((rel * scale) ** 2 + ea**2 + eb**2)
        z = abs(ya - yb) / sigma if sigma > 0 else 0.0
        if best is None or z > best[0]:
            best = (z, quantity, condition, preds, rel)
    assert best is not None
    z, quantity, condition, preds, rel = best
    return {
        "quantity": quantity,
        "what": MEASURABLE.get(quantity, quantity),
        "condition": condition,
        "predicted": {"+".join(c.fit.effects) or "none": {"value": p[0], "sd": p[1]} for c, p in zip(rivals, preds)},
        "measurement_sd_pct": 100 * rel,
        "separation_sigma": z,
        "between": ["+".join(c.fit.effects) or "none" for c in rivals],
    }
