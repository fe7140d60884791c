"""The paper's analyses of finished runs: fits against speed, the split of the input power,
and time series as the paper plots them.

* ``power_law_fit(x, y)``: y = a x^b by least squares on logarithms, with R^2 (Fig. 11).
* ``linear_fit(x, y)``: y = slope x + intercept with R^2 (Fig. 6).
* ``power_split(summary)``: where the wall power goes: friction, normal and shear dashpots,
  local damping, the optional sinks, the change of stored energy and the balance residual [W].
* ``running_power(series, key)``: cumulative energy / elapsed time [W], as the paper's
  "accumulated energy over accumulated time" (Figs. 7, 12).
* ``block_powers(series, key, blocks)``: the power of successive blocks of time [W].

All inputs are SI: speeds in r/min, energies in J, powers in W.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .fitting import weighted_least_squares
from .simulate import SINKS


@dataclass(frozen=True)
class PowerLawFit:
    """y = a x^b. ``r2`` is computed on log y (the convention of spreadsheet power trend lines,
    which the paper's R^2 = 0.98 most likely is); ``r2_linear`` on y itself. ``b_err`` is the
    standard error of the exponent from the log-log regression (nan with two points)."""

    a: float
    b: float
    r2: float
    r2_linear: float
    b_err: float
    n: int

    def __call__(self, x: Any) -> Any:
        return self.a * np.asarray(x, dtype=float) ** self.b


@dataclass(frozen=True)
class LinearFit:
    """y = slope x + intercept, ordinary least squares, with R^2."""

    slope: float
    intercept: float
    r2: float
    n: int

    def __call__(self, x: Any) -> Any:
        return self.slope * np.asarray(x, dtype=float) + self.intercept


def _r2(y: np.ndarray, fitted: np.ndarray) -> float:
    ss_res = float(np.sum((y - fitted) ** 2))
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    if ss_tot == 0.0:
        return 1.0 if ss_res == 0.0 else float("nan")
    return 1.0 - ss_res / ss_tot


def _xy(x: Sequence[float], y: Sequence[float], positive: bool) -> tuple[np.ndarray, np.ndarray]:
    xa = np.asarray(x, dtype=float)
    ya = np.asarray(y, dtype=float)
    if xa.shape != ya.shape or xa.ndim != 1:
        raise ValueError(f"x and y must be 1-D of the same length, got shapes {xa.shape} and {ya.shape}")
    if len(xa) < 2:
        raise ValueError(f"a fit needs at least 2 points, got {len(xa)}")
    if not (np.all(np.isfinite(xa)) and np.all(np.isfinite(ya))):
        raise ValueError("x and y must be finite")
    if positive and not (np.all(xa > 0) and np.all(ya > 0)):
        raise ValueError("a power-law fit needs x > 0 and y > 0")
    if np.ptp(xa) == 0:
        raise ValueError("a fit needs at least two distinct x values")
    return xa, ya


def power_law_fit(x: Sequence[float], y: Sequence[float]) -> PowerLawFit:
    """Fit y = a x^b by linear least squares on (log x, log y).

    >>> f = power_law_fit([1, 2, 4], [3, 12, 48])
    >>> round(f.b, 6), round(f.a, 6), round(f.r2, 6)
    (2.0, 3.0, 1.0)
    """
    xa, ya = _xy(x, y, positive=True)
    lx, ly = np.log(xa), np.log(ya)
    coef, cov = _polyfit_cov(lx, ly)
    b, log_a = coef
    fitted_log = log_a + b * lx
    a = float(np.exp(log_a))
    return PowerLawFit(
        a=a,
        b=float(b),
        r2=_r2(ly, fitted_log),
        r2_linear=_r2(ya, a * xa**b),
        b_err=float(np.sqrt(cov[0, 0])) if np.isfinite(cov[0, 0]) else float("nan"),
        n=len(xa),
    )


def _polyfit_cov(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Straight-line least squares with the usual covariance (residual variance, n-2 dof)."""
    fit = weighted_least_squares(np.vstack([x, np.ones_like(x)]).T, y)
    if fit.dof <= 0:
        return fit.coef, np.full((2, 2), np.nan)
    return fit.coef, fit.residual_variance * fit.cov


def linear_fit(x: Sequence[float], y: Sequence[float]) -> LinearFit:
    """Fit y = slope x + intercept by least squares.

    >>> f = linear_fit([200, 300, 400], [80, 110, 140])
    >>> round(f.slope, 6), round(f.intercept, 6), f.r2
    (0.3, 20.0, 1.0)
    """
    xa, ya = _xy(x, y, positive=False)
    coef, _ = _polyfit_cov(xa, ya)
    fit = LinearFit(slope=float(coef[0]), intercept=float(coef[1]), r2=0.0, n=len(xa))
    return LinearFit(fit.slope, fit.intercept, _r2(ya, fit(xa)), len(xa))


#: Sinks of ``power_split``, in the order a report lists them, with their summary keys.
SPLIT_TERMS = tuple((name, f"{name}_power_w") for name in SINKS)


def power_split(summary: Mapping[str, Any]) -> dict[str, float]:
    """Where the input power of a run goes [W], from its summary.

    Returns ``input_w`` (wall power, Eq. 6 over milled time), ``gravity_w`` (work of gravity per
    time, near zero in a steady state), one ``<sink>_w`` per dissipation term (friction,
    viscous_normal, viscous_shear, local_damping, rolling, air_drag, charge_damping, and
    shear_stiffness, the signed release of Hertz–Mindlin's changing k_t),
    ``residual_w`` (energy-balance residual / time) and ``stored_w``, the rest: the change of
    kinetic plus strain energy per time. By construction
    input + gravity = sum(sinks) + stored + residual. ``<sink>_fraction`` divides by the input.
    """
    seconds = float(summary["seconds"])
    p_in = float(summary["power_w"])
    p_g = float(summary.get("gravity_power_w", 0.0))
    res = float(summary.get("energy_residual_j", 0.0)) / seconds if seconds > 0 else float("nan")
    out: dict[str, float] = {"input_w": p_in, "gravity_w": p_g}
    total = 0.0
    for name, key in SPLIT_TERMS:
        v = float(summary.get(key, 0.0))
        out[f"{name}_w"] = v
        total += v
    out["residual_w"] = res
    out["stored_w"] = p_in + p_g - total - res
    for name, _ in SPLIT_TERMS:
        out[f"{name}_fraction"] = out[f"{name}_w"] / p_in if p_in else float("nan")
    out["stored_fraction"] = out["stored_w"] / p_in if p_in else float("nan")
    return out


def running_power(series: Mapping[str, np.ndarray], key: str = "wall_work") -> tuple[np.ndarray, np.ndarray]:
    """(time [s], cumulative ``key`` [J] / time [W]) for time > 0: the paper's power over time."""
    t = np.asarray(series["time"], dtype=float)
    e = np.asarray(series[key], dtype=float)
    keep = t > 0
    return t[keep], e[keep] / t[keep]


def block_powers(series: Mapping[str, np.ndarray], key: str = "wall_work", blocks: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """(block mid-times [s], mean power of each block [W]) over ``blocks`` equal blocks."""
    t = np.asarray(series["time"], dtype=float)
    e = np.asarray(series[key], dtype=float)
    if len(t) < blocks + 1:
        blocks = max(1, len(t) - 1)
    edges = np.linspace(0, len(t) - 1, blocks + 1).round().astype(int)
    dt = np.diff(t[edges])
    return 0.5 * (t[edges][1:] + t[edges][:-1]), np.diff(e[edges]) / np.where(dt > 0, dt, np.nan)


__all__ = [
    "SPLIT_TERMS",
    "LinearFit",
    "PowerLawFit",
    "block_powers",
    "linear_fit",
    "power_law_fit",
    "power_split",
    "running_power",
]
