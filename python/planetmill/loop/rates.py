"""How often the acceptance rules err (issue 25, item 5), measured on a closed-form stand-in for
the simulator, so that thousands of data sets cost no runs: the balls' power is
P(n, V) = ``P_REF`` (n / 500 r/min)^``EXPONENT`` / (1 + ``DAMPING_SLOPE`` V) at every design
point of the base family (V at its design levels), with a stated relative SEM; the emulators are
fitted to those points exactly as to design runs. 'Measured' data are the law at V = ``V_TRUE``,
with or without a drive-train loss c0, plus Gaussian noise of the likelihood's own sd, and the
loop's rules (``judge``) decide on the drive-train candidate against the base model.
benches/loop_rule_rates.py makes the table of docs/loop.md ('How often the rules err') with it."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..measured import Measured
from .defaults import AICC_MARGIN, ALPHA
from .design import DesignPoint, Family
from .effects import BASE_PARAMS
from .error_model import Errors
from .fits import Model
from .observables import DIAGNOSTICS
from .selection import _drive_best, judge, score

P_REF = 60.0  #: W at 500 r/min and V = 0
EXPONENT = 2.5
DAMPING_SLOPE = 0.8
V_TRUE = 0.3


def law(speed_rpm: Any, viscous: Any) -> Any:
    """The stand-in's power of the balls [W]."""
    return P_REF * (np.asarray(speed_rpm, float) / 500.0) ** EXPONENT / (1.0 + DAMPING_SLOPE * np.asarray(viscous, float))


def analytic_family(speeds: Sequence[float], design_sem: float = 0.01, seed: int = 0) -> Family:
    """The base family (V free, its design levels) with the law's power at every design point,
    scattered by ``design_sem`` (relative) and carrying that SEM, as design runs would."""
    rng = np.random.default_rng(seed)
    param = BASE_PARAMS["viscous"]
    fam = Family("none", [param])
    for s in speeds:
        for v in param.levels:
            y = float(law(s, v)) * (1 + design_sem * rng.standard_normal())
            observed = {out: (math.nan, math.nan) for out in DIAGNOSTICS}
            observed["power_w"] = (y, design_sem * y)
            fam.points.append(DesignPoint(float(s), (v,), [], [observed]))
    fam.fit_surfaces([float(s) for s in speeds])
    return fam


def draw(speeds: Sequence[float], c0_w: float, rng: np.random.Generator, err: Errors, measured_sd: float = 0.03) -> Measured:
    """Data from the law at V = ``V_TRUE`` plus a loss ``c0_w`` [W], with a stated power sd of
    ``measured_sd`` (relative) and noise of the likelihood's sd (stated sd and model error in
    quadrature): the model error the likelihood allows is real here."""
    s = np.asarray(speeds, float)
    truth = law(s, V_TRUE) + c0_w
    total = np.hypot(measured_sd, err.model_error) * truth
    y = truth + total * rng.standard_normal(len(s))
    return Measured("rates (closed-form stand-in)", s, {"power_w": y}, measured_sd * truth)


@dataclass
class Decision:
    accepted: bool
    accepted_by_aicc_rule: bool
    lr_p_value: float
    bootstrap_p_value: float
    loo_before: float
    loo_after: float


def decide(fam: Family, data: Measured, err: Errors) -> Decision:
    """The rules of ``judge`` on the drive-train candidate against the base model; beside it,
    issue 12's rule (the same likelihood ratio and leave-one-out rules, the AICc margin in
    place of the bootstrap) for the comparison."""
    # No profile intervals: they enter no rule.
    base = score(Model(fam), data, err, profile=False)
    cand = _drive_best(fam, data, err, 1, profile=False)
    assert cand is not None
    judge(cand, base, data, err)
    loo_ok = not any("leave-one-out" in w for w in cand.why_not)
    old = cand.lr_p_value < ALPHA and loo_ok and math.isfinite(cand.fit.aicc) and cand.fit.aicc < base.fit.aicc - AICC_MARGIN
    return Decision(cand.supported, old, cand.lr_p_value, cand.lr_bootstrap_p_value, float(base.loo.mean()), float(cand.loo.mean()))


def error_rates(n_speeds: int, c0_w: float, sets: int, *, seed: int = 0, err: Errors | None = None,
                lo_rpm: float = 200.0, hi_rpm: float = 500.0) -> dict[str, Any]:
    """Share of ``sets`` data sets at ``n_speeds`` speeds (evenly ``lo_rpm``..``hi_rpm``) with a
    loss ``c0_w`` where the rules accept the drive train (false-positive rate at c0 = 0, power
    otherwise), for the rules and for issue 12's AICc rule."""
    err = err or Errors()
    speeds = np.linspace(lo_rpm, hi_rpm, n_speeds).tolist()
    fam = analytic_family(speeds, seed=seed)
    rng = np.random.default_rng(seed + 1000 * n_speeds + int(c0_w))
    ds = [decide(fam, draw(speeds, c0_w, rng, err), err) for _ in range(sets)]
    k = sum(d.accepted for d in ds)
    k_old = sum(d.accepted_by_aicc_rule for d in ds)
    return {"n_speeds": n_speeds, "c0_w": c0_w, "sets": sets, "accepted": k, "rate": k / sets,
            "rate_se": math.sqrt(max(k, 1) * max(sets - k, 1)) / sets ** 1.5,
            "accepted_aicc_rule": k_old, "rate_aicc_rule": k_old / sets}

