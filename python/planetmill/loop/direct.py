"""Direct runs at the verdict (issue 25, item 3, its cheapest honest part): the base model and the
final model are run at their best fits at every measured speed, replicated until each steady
value's SEM is below ``precision`` x the measurement's sd (or ``max_replicas`` is reached), and
scored with their simulation error in quadrature, so the verdict the emulators gave can be read
against the simulator itself."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..config import MillConfig
from ..measured import Measured
from .defaults import ALPHA, DIRECT_SEED_OFFSET
from .design import DesignPoint, bring_to_precision
from .error_model import Errors, _sigma
from .observables import SUMMARY_OF
from .selection import Candidate, chi_bar_square_sf


def direct_scores(
    cands: Sequence[Candidate],
    data: Measured,
    base: MillConfig,
    seconds: float,
    err: Errors,
    targets: dict[float, dict[str, float]],
    max_replicas: int,
    sweep_kw: dict[str, Any],
) -> list[dict[str, Any]]:
    """Each candidate's model run at its best fit at every measured speed (stored sweeps): per
    candidate {effects, chi2, error_pct, predicted, sem, sem_short (speeds whose SEM missed its
    target)}, chi^2 with sigma^2 = measurement sd^2 + (model error x measured)^2 + SEM^2."""
    rows = []
    all_points: list[tuple[Candidate, list[DesignPoint]]] = []
    for cand in cands:
        model = cand.model
        assert model is not None
        values = model.kernel_values(cand.fit.x)
        # Seeds of their own: a direct run that shared a design run's seed (a wave's point at the
        # same fit) would be that run again, and confirm the emulator with its own noise.
        pts = [DesignPoint(float(s), (), [model.family.config(base, float(s), values).with_(seed=base.seed + DIRECT_SEED_OFFSET)])
               for s in data.speeds]
        all_points.append((cand, pts))
    bring_to_precision([p for _, pts in all_points for p in pts], targets, seconds, max_replicas, sweep_kw, desc="direct runs at the fits")
    for cand, pts in all_points:
        model = cand.model
        assert model is not None
        chi2, errors, predicted, sems, short = 0.0, [], {}, {}, []
        for o in data.observables:
            out = SUMMARY_OF[o]
            ys, es = [], []
            for i, pt in enumerate(pts):
                y, e = pt.value(out)
                if o == "power_w":
                    y += model.loss(cand.fit.x, float(data.speeds[i]))
                m = float(data.columns[o][i])
                sig = math.hypot(_sigma(data, o, i, err.assumed_sd, err.model_error), e if math.isfinite(e) else 0.0)
                chi2 += ((m - y) / sig) ** 2
                errors.append(abs(y - m) / abs(m))
                ys.append(y)
                es.append(e)
                target = targets[float(data.speeds[i])].get(out)
                if target is not None and not (math.isfinite(e) and abs(y) > 0 and e / abs(y) <= target):
                    short.append({"speed_rpm": float(data.speeds[i]), "observable": o, "sem_pct": 100 * e / abs(y) if y else math.nan,
                                  "target_pct": 100 * target})
            predicted[o], sems[o] = ys, es
        rows.append({
            "effects": list(cand.fit.effects), "chi2": chi2, "error_pct": 100 * float(np.mean(errors)),
            "emulator_chi2": cand.fit.chi2, "emulator_error_pct": 100 * float(cand.errors.mean()),
            "predicted": predicted, "sem": sems, "replicas": [len(p.observed) for p in pts], "sem_short": short,
        })
    return rows


def direct_verdict(base_row: dict[str, Any], final_row: dict[str, Any], boundary: int, interior: int) -> dict[str, Any]:
    """The likelihood ratio of the final model against the base on the direct runs, with the
    chi-bar-square reference of the emulators' test, and whether it still rejects 'off'."""
    lr = max(0.0, base_row["chi2"] - final_row["chi2"])
    p = chi_bar_square_sf(lr, boundary, interior)
    return {"lr_statistic": lr, "lr_p_value": p, "confirmed": bool(p < ALPHA)}
