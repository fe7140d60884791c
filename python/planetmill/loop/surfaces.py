"""Response surfaces: per family, speed and model output, a smooth function of the family's
scaled parameters fitted to its design points, with the uncertainty of its prediction."""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np

from ..fitting import weighted_least_squares
from .defaults import SURFACE_FLOOR


class Surface:
    """Response surface of one model output at one speed: a weighted polynomial in the
    parameters scaled to [0, 1] by their design bounds, fitted to log(output) so that the steep,
    multiplicative responses (friction falls tenfold as V goes from 0 to 0.4) stay smooth.
    A parameter with L design levels gets terms up to degree min(L - 1, 3); pairs get a
    bilinear term."""

    def __init__(self, x: np.ndarray, y: np.ndarray, sd: np.ndarray, degrees: Sequence[int]):
        self.degrees = list(degrees)
        self.positive = bool(np.all(y > 0))
        a = _features(np.atleast_2d(x), self.degrees)
        if self.positive:
            target = np.log(y)
            sd_target = np.maximum(sd / y, SURFACE_FLOOR)
        else:
            target = y
            sd_target = np.maximum(sd, SURFACE_FLOOR * np.maximum(np.abs(y).max(), 1e-12))
        fit = weighted_least_squares(a, target, sd_target)
        self.coef = fit.coef
        self.cov = fit.cov * fit.birge
        # Scatter of design points about the surface beyond their own errors (chaotic dynamics
        # make each run one realisation; so is every 'measured' point the surface is compared with).
        raw = a @ fit.coef - target
        self.scatter = float(np.sqrt(raw @ raw / fit.dof)) if fit.dof > 0 else 0.0

    def __call__(self, x: np.ndarray) -> tuple[float, float]:
        """Value and error at the scaled parameters ``x`` (through a stack of one surface: the
        formula is written once, in ``SurfaceStack``)."""
        y, sd = SurfaceStack([self])(x)
        return float(y[0]), float(sd[0])


def _features(x: np.ndarray, degrees: Sequence[int]) -> np.ndarray:
    """The surfaces' polynomial terms of the rows of ``x`` (scaled parameters): 1, each
    parameter's powers up to its degree, and every pair's product."""
    cols = [np.ones(len(x))]
    for i, degree in enumerate(degrees):
        for power in range(1, degree + 1):
            cols.append(x[:, i] ** power)
    for i, j in itertools.combinations(range(len(degrees)), 2):
        cols.append(x[:, i] * x[:, j])
    return np.stack(cols, axis=1)


class SurfaceStack:
    """Several surfaces of one family (same parameters, same degrees) evaluated at one point
    at once: what a fit's residuals need at every step, for every speed and observable. The
    terms are built once and the surfaces' coefficients and covariances applied as one matrix
    product, the same numbers as calling each ``Surface`` (to rounding)."""

    def __init__(self, surfaces: Sequence[Surface]):
        self.surfaces = tuple(surfaces)
        self.degrees = surfaces[0].degrees
        if any(s.degrees != self.degrees for s in surfaces):
            raise ValueError("a SurfaceStack needs surfaces of the same degrees")
        self.coef = np.stack([s.coef for s in surfaces], axis=1)
        self.cov = np.stack([s.cov for s in surfaces])
        self.scatter2 = np.array([s.scatter**2 for s in surfaces])
        self.positive = np.array([s.positive for s in surfaces])

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Values and errors of every surface at ``x`` (one point), or (rows, surfaces) arrays
        for the rows of a 2-D ``x``."""
        x = np.asarray(x, dtype=float)
        f = _features(np.atleast_2d(x), self.degrees)
        value = f @ self.coef
        var = np.einsum("pm,smn,pn->ps", f, self.cov, f)
        sd = np.sqrt(np.maximum(0.0, var) + self.scatter2)
        y = np.where(self.positive, np.exp(np.minimum(value, 700.0)), value)
        sd = np.where(self.positive, y * np.maximum(sd, SURFACE_FLOOR), np.maximum(sd, SURFACE_FLOOR * np.abs(value)))
        return (y[0], sd[0]) if x.ndim == 1 else (y, sd)
