"""Fit the viscous damping V = V_dn = V_ds to measured power draw, as the paper did (§2.3, §3.1.3),
with the local damping held (L_d = 0.4 by default).

How (docs/reproduce.md):

1. One parallel sweep runs every speed at a small grid of V (``DEFAULT_VISCOUS_GRID``).
2. Each run gives its steady power (``steady_power``, ``planetmill.steady``): the start-up,
   when the charge is still picking up kinetic energy, is cut off where the series shows it
   ends (Chodera 2016), and the error comes from the series' statistical inefficiency.
3. Per speed, a smooth curve P(V) is fitted to those points by weighted least squares (weights
   1 / SEM^2): a low-order polynomial in u = 1 / (1 + V / V0) (cubic with 5 or more points,
   else quadratic or lower), V0 the one of ``CURVE_SCALES`` with the smallest chi^2,
   constrained to be monotone in V (``PowerCurve``: Bernstein coefficients in order), so
   that the noise of short runs cannot make a hump the root finder would read as a V. The power
   falls steeply between V = 0 and 0.2 and is nearly flat beyond; this basis follows that shape
   with few parameters where a polynomial in V needs many more (measured at 200-500 r/min:
   chi^2 per degree of freedom ~0.3-3 against ~10-20 for a quadratic in V). When chi^2/dof > 1
   the covariance is scaled by it (Birge ratio), because block-average errors of short runs
   underestimate the noise.
4. ``calibrate_speed`` finds V with P(V) = target by ``scipy.optimize.brentq`` on a bracket
   where the curve crosses the target; its uncertainty is
   sigma_V = sqrt(sigma_P(V)^2 + sigma_target^2) / |dP/dV|, sigma_P from the fit covariance.
   If the target is outside what the curve reaches on the grid's range, there is no root: the
   result says so (``status`` "above_range" or "below_range") and gives the closest V (by
   ``scipy.optimize.minimize_scalar``, bounded) with its power and the remaining error.
5. ``calibrate_global`` finds one V for all speeds minimising the sum of squared relative
   errors (bounded minimiser), with sigma_V propagated from the curves' errors.

``mechanical_loss``: the target is measured x (1 - loss). The paper says it removed 10 % for
drive-train losses (``planetmill.paper.MECHANICAL_LOSS``), yet its relative errors match the raw
values; a report gives both (0 and 0.10).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import brentq, minimize_scalar

from .config import MillConfig
from .exceptions import ConfigError, DataError
from .fitting import weighted_least_squares
from .paper import MeasuredPower
from .steady import steady_observables

#: V grid of a calibration sweep: dense where the power changes fastest. The upper end is the
#: paper's largest value (1.2): the power only falls further beyond it, and dt shrinks with V.
DEFAULT_VISCOUS_GRID = (0.0, 0.05, 0.1, 0.2, 0.3, 0.6, 1.2)
#: Candidate scales V0 of the curve's basis u = 1 / (1 + V / V0); the fit takes the best.
CURVE_SCALES = (0.05, 0.1, 0.2, 0.4)
#: Points of the dense scan that brackets roots and seeds the bounded minimiser.
SCAN_POINTS = 401


def steady_power(series: dict[str, np.ndarray], summary: dict[str, Any] | None = None) -> tuple[float, float]:
    """Steady power of a run [W] and its standard error [W] (``planetmill.steady``: start-up
    cut off where detected, error from the statistical inefficiency), from the series; a run
    too short for that falls back to the summary's ``power_steady_w`` and ``power_steady_sem_w``.
    """
    est = steady_observables(series, 1)["power"] if "time" in series else None
    if (est is None or not math.isfinite(est.mean)) and summary is not None:
        return float(summary.get("power_steady_w", float("nan"))), float(summary.get("power_steady_sem_w", float("nan")))
    return (est.mean, est.sem) if est is not None else (float("nan"), float("nan"))


def _t_of(v: Any, scale: float, v_max: float) -> np.ndarray:
    """t in [0, 1] over V in [0, v_max]: t = (u - u_min) / (1 - u_min), u = 1 / (1 + V / scale)."""
    u = 1.0 / (1.0 + np.asarray(v, dtype=float) / scale)
    u_min = 1.0 / (1.0 + v_max / scale)
    return (u - u_min) / (1.0 - u_min)


def _dt_dv(v: Any, scale: float, v_max: float) -> np.ndarray:
    u = 1.0 / (1.0 + np.asarray(v, dtype=float) / scale)
    u_min = 1.0 / (1.0 + v_max / scale)
    return -(u**2) / scale / (1.0 - u_min)


def _bernstein(t: np.ndarray, degree: int) -> np.ndarray:
    t = np.asarray(t, dtype=float)
    return np.stack([math.comb(degree, j) * t**j * (1.0 - t) ** (degree - j) for j in range(degree + 1)], axis=-1)


def _basis(v: Any, degree: int, scale: float, v_max: float) -> np.ndarray:
    """Rows of the curve's design in its coefficients theta: P = sum_j b_j B_j(t) with
    b_j = theta_0 + theta_1 + ... + theta_j (Bernstein coefficients, cumulative)."""
    return _bernstein(_t_of(v, scale, v_max), degree) @ np.tril(np.ones((degree + 1, degree + 1)))


def _dbasis(v: Any, degree: int, scale: float, v_max: float) -> np.ndarray:
    """d/dV of ``_basis``: dP/dt = degree sum_j theta_(j+1) B_(j, degree-1)(t)."""
    va = np.asarray(v, dtype=float)
    rows = np.zeros(va.shape + (degree + 1,))
    if degree > 0:
        rows[..., 1:] = degree * _bernstein(_t_of(va, scale, v_max), degree - 1)
    return rows * _dt_dv(va, scale, v_max)[..., None]


@dataclass(frozen=True)
class PowerCurve:
    """A smooth, monotone estimate of the steady power P(V) [W] at one speed, fitted to simulated
    points.

    ``viscous``, ``power_w``, ``power_sem_w``: the points (V, P, SEM of P). The curve is a
    polynomial of ``degree`` in u = 1/(1 + V/scale), written in the Bernstein basis of u over the
    points' V range with coefficients b_0 <= b_1 <= ... (or >= for a rising curve): a sufficient
    condition for P to be monotone in V, in the direction (``monotone``) of the points' weighted
    trend. The noise of short runs cannot then make a hump that a root finder reads as a second
    V of the same power (issue 12 item 6). ``coef`` (theta: b_0 and its increments) and ``cov``
    (scaled by ``birge`` = max(1, chi^2/dof) when there are spare points) come from the shared
    bounded weighted least squares (``planetmill.fitting``); an increment held at 0 by the
    constraint has no variance of its own.
    """

    speed_rpm: float
    viscous: np.ndarray
    power_w: np.ndarray
    power_sem_w: np.ndarray
    coef: np.ndarray
    cov: np.ndarray
    degree: int
    scale: float
    chi2_dof: float
    birge: float
    monotone: str = "decreasing"

    @classmethod
    def fit(
        cls,
        speed_rpm: float,
        viscous: Sequence[float] | np.ndarray,
        power_w: Sequence[float] | np.ndarray,
        power_sem_w: Sequence[float] | np.ndarray,
        degree: int | None = None,
        scales: Sequence[float] = CURVE_SCALES,
    ) -> PowerCurve:
        """Fit the curve to points (V, P, SEM). ``degree`` None: 3 with 5 or more distinct V,
        else (number of distinct V) - 1, at most 2. Missing or zero SEMs take the largest
        finite one (or 1 % of the mean power when none is finite)."""
        v = np.asarray(viscous, dtype=float)
        p = np.asarray(power_w, dtype=float)
        s = np.asarray(power_sem_w, dtype=float).copy()
        if not (v.shape == p.shape == s.shape) or v.ndim != 1:
            raise ValueError("viscous, power_w and power_sem_w must be 1-D of the same length")
        if not (np.all(np.isfinite(v)) and np.all(np.isfinite(p))):
            raise ValueError(f"power curve at {speed_rpm:g} r/min: non-finite V or power")
        if len(np.unique(v)) < 2:
            raise ValueError(f"power curve at {speed_rpm:g} r/min needs at least 2 distinct V values, got {len(np.unique(v))}")
        good = np.isfinite(s) & (s > 0)
        fill = s[good].max() if good.any() else 0.01 * abs(p.mean()) or 1.0
        s[~good] = fill
        distinct = len(np.unique(v))
        if degree is None:
            degree = 3 if distinct >= 5 else min(2, distinct - 1)
        degree = int(min(degree, distinct - 1))
        v_max = float(v.max())
        trend = weighted_least_squares(np.stack([np.ones_like(v), v], axis=1), p, s).coef[1]
        direction = "decreasing" if trend <= 0 else "increasing"
        # t grows as V falls: a curve falling in V has non-negative increments.
        lower = np.r_[-np.inf, np.zeros(degree)] if direction == "decreasing" else None
        upper = None if direction == "decreasing" else np.r_[np.inf, np.zeros(degree)]
        best = None
        for scale in scales:
            fit = weighted_least_squares(_basis(v, degree, scale, v_max), p, s, lower, upper)
            if best is None or fit.chi2 < best[0].chi2 - 1e-12:
                best = (fit, scale)
        assert best is not None
        fit, scale = best
        dof = len(v) - (degree + 1)
        chi2_dof = fit.chi2 / dof if dof > 0 else float("nan")
        birge = max(1.0, chi2_dof) if dof > 0 else 1.0
        return cls(float(speed_rpm), v, p, s, fit.coef, fit.cov * birge, degree, float(scale), chi2_dof, birge, direction)

    def _rows(self, v: Any) -> np.ndarray:
        return _basis(v, self.degree, self.scale, float(self.viscous.max()))

    @property
    def bounds(self) -> tuple[float, float]:
        """The V range the points cover; the curve is not used outside it."""
        return float(self.viscous.min()), float(self.viscous.max())

    def __call__(self, v: Any) -> Any:
        """P(V) [W]."""
        out = self._rows(v) @ self.coef
        return float(out) if np.ndim(out) == 0 else out

    def derivative(self, v: Any) -> Any:
        """dP/dV [W]."""
        out = _dbasis(v, self.degree, self.scale, float(self.viscous.max())) @ self.coef
        return float(out) if np.ndim(out) == 0 else out

    def sigma(self, v: Any) -> Any:
        """Standard error of P(V) from the fit covariance [W]."""
        B = self._rows(v)
        out = np.sqrt(np.einsum("...i,ij,...j->...", B, self.cov, B))
        return float(out) if np.ndim(out) == 0 else out


@dataclass(frozen=True)
class Calibration:
    """The calibrated V at one speed.

    ``status``: "root" (the curve reaches the target: ``viscous`` solves P(V) = target,
    ``viscous_err`` its standard error), "above_range" (the target is above every power the
    V range gives) or "below_range" (below): then ``viscous`` is the closest V on the range's
    bound and ``viscous_err`` is nan. ``power_w``/``power_err_w``: the curve at ``viscous``;
    ``relative_error_pct`` = 100 (P - target) / target, signed.
    """

    speed_rpm: float
    measured_w: float
    mechanical_loss: float
    target_w: float
    viscous: float
    viscous_err: float
    status: str
    power_w: float
    power_err_w: float
    relative_error_pct: float
    bounds: tuple[float, float]

    @property
    def reachable(self) -> bool:
        return self.status == "root"

    def as_dict(self) -> dict[str, Any]:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d["bounds"] = list(self.bounds)
        d["reachable"] = self.reachable
        return d


def _check_loss(mechanical_loss: float) -> float:
    loss = float(mechanical_loss)
    if not (math.isfinite(loss) and 0.0 <= loss < 1.0):
        raise ConfigError(f"invalid option: mechanical_loss = {mechanical_loss}: a fraction 0 <= loss < 1")
    return loss


def calibrate_speed(
    curve: PowerCurve, measured_w: float, mechanical_loss: float = 0.0, target_sd_w: float | None = None
) -> Calibration:
    """Solve P(V) = measured x (1 - mechanical_loss) on the curve's V range (see module doc).

    ``target_sd_w``: the measurement's own standard error [W], added in quadrature to the
    curve's when given (None: the simulated power's error alone).
    """
    loss = _check_loss(mechanical_loss)
    if not (math.isfinite(measured_w) and measured_w > 0):
        raise DataError(f"measured power at {curve.speed_rpm:g} r/min = {measured_w}: a finite number > 0 [W]")
    target = measured_w * (1.0 - loss)
    lo, hi = curve.bounds
    vs = np.linspace(lo, hi, SCAN_POINTS)
    gap = np.asarray(curve(vs)) - target
    crossings = np.nonzero(np.sign(gap[:-1]) * np.sign(gap[1:]) <= 0)[0]
    if len(crossings):
        # NOTE: the curve may cross more than once within its noise; the smallest V is taken.
        i = int(crossings[0])
        a, b = float(vs[i]), float(vs[i + 1])
        v = a if gap[i] == 0 else (b if gap[i + 1] == 0 else float(brentq(lambda x: curve(x) - target, a, b, xtol=1e-10)))
        slope = curve.derivative(v)
        sd_t = float(target_sd_w) * (1.0 - loss) if target_sd_w else 0.0
        err = math.hypot(curve.sigma(v), sd_t) / abs(slope) if slope != 0 else float("inf")
        status = "root"
    else:
        j = int(np.argmin(np.abs(gap)))
        a, b = float(vs[max(j - 1, 0)]), float(vs[min(j + 1, len(vs) - 1)])
        res = minimize_scalar(lambda x: (curve(x) - target) ** 2, bounds=(a, b), method="bounded", options={"xatol": 1e-9})
        v = float(res.x) if res.fun <= gap[j] ** 2 else float(vs[j])
        err = float("nan")
        status = "above_range" if gap[j] < 0 else "below_range"
    p = curve(v)
    return Calibration(
        speed_rpm=curve.speed_rpm,
        measured_w=float(measured_w),
        mechanical_loss=loss,
        target_w=target,
        viscous=v,
        viscous_err=float(err),
        status=status,
        power_w=p,
        power_err_w=curve.sigma(v),
        relative_error_pct=100.0 * (p - target) / target,
        bounds=(lo, hi),
    )


@dataclass(frozen=True)
class GlobalCalibration:
    """One V for all speeds: the minimiser of sum over speeds of ((P_n(V) - t_n) / t_n)^2 on
    the common V range. ``viscous_err`` is propagated from the curves' errors (nan on a bound).
    ``per_speed``: for each speed, the curve's power at that V and the signed relative error."""

    viscous: float
    viscous_err: float
    mechanical_loss: float
    on_bound: bool
    per_speed: list[dict[str, float]] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return {
            "viscous": self.viscous,
            "viscous_err": self.viscous_err,
            "mechanical_loss": self.mechanical_loss,
            "on_bound": self.on_bound,
            "per_speed": self.per_speed,
        }


def calibrate_global(curves: Sequence[PowerCurve], measured_w: Sequence[float], mechanical_loss: float = 0.0) -> GlobalCalibration:
    """Fit one V for all speeds (see ``GlobalCalibration``)."""
    loss = _check_loss(mechanical_loss)
    if len(curves) != len(measured_w) or not curves:
        raise ValueError("calibrate_global needs one measured power per curve")
    targets = np.array([m * (1.0 - loss) for m in measured_w], dtype=float)
    lo = max(c.bounds[0] for c in curves)
    hi = min(c.bounds[1] for c in curves)
    if not lo < hi:
        raise ValueError("the curves' V ranges do not overlap")

    def cost(v: float) -> float:
        return float(sum(((c(v) - t) / t) ** 2 for c, t in zip(curves, targets)))

    vs = np.linspace(lo, hi, SCAN_POINTS)
    j = int(np.argmin([cost(x) for x in vs]))
    a, b = float(vs[max(j - 1, 0)]), float(vs[min(j + 1, len(vs) - 1)])
    res = minimize_scalar(cost, bounds=(a, b), method="bounded", options={"xatol": 1e-9})
    v = float(res.x) if res.fun <= cost(float(vs[j])) else float(vs[j])
    span = hi - lo
    on_bound = v - lo < 1e-6 * span or hi - v < 1e-6 * span
    if on_bound:
        err = float("nan")
    else:
        # dS/dV = 0 at the optimum; a shift d_n of curve n moves it by
        # dV = -(2 w_n P_n') d_n / S'', w_n = 1 / t_n^2 (implicit function theorem).
        h = 1e-5 * max(span, 1e-3)
        s2 = (cost(v + h) - 2 * cost(v) + cost(v - h)) / h**2
        num = math.sqrt(sum((2 * c.derivative(v) * c.sigma(v) / t**2) ** 2 for c, t in zip(curves, targets)))
        err = num / s2 if s2 > 0 else float("inf")
    per = []
    for c, t, m in zip(curves, targets, measured_w):
        p = c(v)
        per.append(
            {
                "speed_rpm": c.speed_rpm,
                "measured_w": float(m),
                "target_w": float(t),
                "power_w": p,
                "power_err_w": c.sigma(v),
                "relative_error_pct": 100.0 * (p - t) / t,
            }
        )
    return GlobalCalibration(viscous=v, viscous_err=err, mechanical_loss=loss, on_bound=on_bound, per_speed=per)


def grid_configs(base: MillConfig, speeds: Sequence[float], viscous_grid: Sequence[float] = DEFAULT_VISCOUS_GRID) -> list[MillConfig]:
    """The calibration sweep: ``base`` at each speed x each V (V_dn = V_ds = V), speed-major."""
    grid = [float(v) for v in viscous_grid]
    if len(set(grid)) < 2 or any(not (math.isfinite(v) and v >= 0) for v in grid):
        raise ConfigError(f"invalid option: viscous grid {grid}: at least 2 distinct finite values >= 0")
    return [base.with_(speed_rpm=float(n), viscous_normal=v, viscous_shear=v) for n in speeds for v in grid]


def curves_from_records(records: Sequence[Any]) -> dict[float, PowerCurve]:
    """One PowerCurve per speed from sweep records (RunRecord: ``config``, ``series``,
    ``summary``) whose V_dn = V_ds; records are grouped by ``config.speed_rpm``."""
    groups: dict[float, list[tuple[float, float, float]]] = {}
    for r in records:
        if r.config.viscous_normal != r.config.viscous_shear:
            raise ValueError(f"calibration run at {r.config.speed_rpm:g} r/min has V_dn != V_ds")
        p, sem = steady_power(r.series, r.summary)
        groups.setdefault(float(r.config.speed_rpm), []).append((float(r.config.viscous_normal), p, sem))
    out = {}
    for n, pts in sorted(groups.items()):
        pts.sort()
        vs, ps, ss = (np.array(x) for x in zip(*pts))
        out[n] = PowerCurve.fit(n, vs, ps, ss)
    return out


@dataclass
class CalibrationResult:
    """A whole calibration: the curves, the per-speed and the global fits for each mechanical
    loss asked for, and the sweep's records."""

    curves: dict[float, PowerCurve]
    per_speed: dict[float, dict[float, Calibration]]  # loss -> speed -> Calibration
    global_fit: dict[float, GlobalCalibration]  # loss -> fit
    records: list[Any]


def calibrate(
    measured: Sequence[MeasuredPower],
    base: MillConfig | None = None,
    *,
    seconds: float = 3.0,
    viscous_grid: Sequence[float] = DEFAULT_VISCOUS_GRID,
    mechanical_losses: Sequence[float] = (0.0,),
    use_measured_sd: bool = False,
    **sweep_kw: Any,
) -> CalibrationResult:
    """Run the calibration sweep (every measured speed x ``viscous_grid``, ``seconds`` of milling
    each, keyword arguments to ``planetmill.sweep.run_sweep``: store, workers, scheduler, ...)
    and fit V per speed and globally for each of ``mechanical_losses``.

    ``base`` (default ``MillConfig()``, L_d = 0.4) gives every other setting.
    ``use_measured_sd``: add each measurement's ``power_sd_w`` to the uncertainty of V.
    """
    from .sweep import run_sweep

    if not measured:
        raise DataError("no measured powers to calibrate to")
    base = base or MillConfig()
    speeds = [m.speed_rpm for m in measured]
    sweep_kw.setdefault("desc", "calibration")
    records = run_sweep(grid_configs(base, speeds, viscous_grid), seconds, **sweep_kw)
    curves = curves_from_records(records)
    per: dict[float, dict[float, Calibration]] = {}
    glob: dict[float, GlobalCalibration] = {}
    for loss in mechanical_losses:
        per[float(loss)] = {
            m.speed_rpm: calibrate_speed(curves[m.speed_rpm], m.power_w, loss, m.power_sd_w if use_measured_sd else None)
            for m in measured
        }
        glob[float(loss)] = calibrate_global([curves[m.speed_rpm] for m in measured], [m.power_w for m in measured], loss)
    return CalibrationResult(curves=curves, per_speed=per, global_fit=glob, records=records)


@dataclass(frozen=True)
class SensitivityPoint:
    """The steady power [W] ± SEM [W] of one run at V_dn = V_ds = ``viscous`` (paper Fig. 7)."""

    viscous: float
    power_w: float
    power_sem_w: float
    record: Any = field(repr=False, compare=False)


def sensitivity(
    base: MillConfig | None = None,
    speed_rpm: float = 400.0,
    viscous: Sequence[float] = (0.0, 0.3, 0.6),
    seconds: float = 3.0,
    **sweep_kw: Any,
) -> list[SensitivityPoint]:
    """The paper's Fig. 7: the power at one speed for several V (L_d from ``base``, default 0.4),
    one parallel sweep (keyword arguments to ``run_sweep``); in the order of ``viscous``."""
    from .sweep import run_sweep

    base = base or MillConfig()
    sweep_kw.setdefault("desc", f"sensitivity {speed_rpm:g} r/min")
    cfgs = grid_configs(base, [speed_rpm], viscous) if len(set(viscous)) > 1 else [
        base.with_(speed_rpm=float(speed_rpm), viscous_normal=float(v), viscous_shear=float(v)) for v in viscous]
    out = []
    for v, rec in zip(viscous, run_sweep(cfgs, seconds, **sweep_kw)):
        p, sem = steady_power(rec.series, rec.summary)
        out.append(SensitivityPoint(float(v), p, sem, rec))
    return out


__all__ = [
    "DEFAULT_VISCOUS_GRID",
    "Calibration",
    "CalibrationResult",
    "GlobalCalibration",
    "PowerCurve",
    "SensitivityPoint",
    "calibrate",
    "calibrate_global",
    "calibrate_speed",
    "curves_from_records",
    "grid_configs",
    "sensitivity",
    "steady_power",
]
