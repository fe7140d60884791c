"""One weighted linear least-squares fit with its covariance, for every fit of the package that is
linear in its coefficients (the loop's response surfaces, the calibration's power curves, the
analysis' straight lines).

``weighted_least_squares(A, y, sd, lower, upper)`` minimises sum(((A c - y) / sd)^2), optionally
with bounds on the coefficients (``scipy.optimize.lsq_linear``, bounded-variable least squares;
without bounds ``scipy.linalg.lstsq``). The covariance is (A_w^T A_w)^+ over the coefficients
off their bounds (those on a bound are held there, the usual active-set covariance), unscaled:
multiply by ``birge`` (max(1, chi^2 / dof)) where the stated errors may be too small, or by
``residual_variance`` for an unweighted fit whose scatter is its only error estimate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import linalg, optimize


@dataclass(frozen=True)
class LinearFit:
    """``coef``, ``cov`` (unscaled, see the module doc), ``chi2`` = sum of squared weighted
    residuals, ``dof`` = points - free coefficients, ``active``: coefficients held on a bound."""

    coef: np.ndarray
    cov: np.ndarray
    chi2: float
    dof: int
    active: np.ndarray

    @property
    def birge(self) -> float:
        """max(1, chi^2 / dof), 1 without spare points."""
        return max(1.0, self.chi2 / self.dof) if self.dof > 0 else 1.0

    @property
    def residual_variance(self) -> float:
        """chi^2 / dof (nan without spare points)."""
        return self.chi2 / self.dof if self.dof > 0 else math.nan


def weighted_least_squares(
    A: np.ndarray,
    y: np.ndarray,
    sd: np.ndarray | None = None,
    lower: np.ndarray | None = None,
    upper: np.ndarray | None = None,
) -> LinearFit:
    """Fit y ~ A c with weights 1 / sd^2 (sd None: all 1) and optional bounds on c."""
    A = np.asarray(A, dtype=float)
    y = np.asarray(y, dtype=float)
    w = np.ones(len(y)) if sd is None else 1.0 / np.asarray(sd, dtype=float)
    Aw, yw = A * w[:, None], y * w
    k = A.shape[1]
    if lower is None and upper is None:
        coef = linalg.lstsq(Aw, yw)[0]
        active = np.zeros(k, dtype=bool)
    else:
        lo = np.full(k, -np.inf) if lower is None else np.asarray(lower, dtype=float)
        hi = np.full(k, np.inf) if upper is None else np.asarray(upper, dtype=float)
        res = optimize.lsq_linear(Aw, yw, bounds=(lo, hi), method="bvls", tol=1e-12)
        coef = res.x
        scale = np.maximum(1.0, np.abs(coef))
        active = (np.abs(coef - lo) <= 1e-9 * scale) | (np.abs(coef - hi) <= 1e-9 * scale)
    free = ~active
    cov = np.zeros((k, k))
    if free.any():
        af = Aw[:, free]
        cov[np.ix_(free, free)] = np.linalg.pinv(af.T @ af)
    r = Aw @ coef - yw
    return LinearFit(coef=coef, cov=cov, chi2=float(r @ r), dof=len(y) - int(free.sum()), active=active)


__all__ = ["LinearFit", "weighted_least_squares"]
