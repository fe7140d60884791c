"""History matching (issue 25, item 2): which parameters of a family the data have not yet ruled
out, and whether the emulators know the response well enough there to judge it.

For parameters x of a family (scaled to its design box) and each measured value z_i, the
implausibility is

    I_i(x) = |z_i - E[f_i(x)]| / sqrt(Var_emulator_i(x) + sigma_i^2),

sigma_i the likelihood's sd (measurement and model error in quadrature), and I(x) = max_i I_i(x)
(Craig, Goldstein, Seheult & Smith 1997; Vernon, Goldstein & Bower 2010,
../shared/LOOP-REFERENCES.md). Parameters with I >= ``IMPLAUSIBILITY_CUTOFF`` (3: Pukelsheim's
three-sigma rule holds for any unimodal distribution) are ruled out; the rest is the region not
yet ruled out (NROY). Here, unlike in the likelihood, the emulator's variance belongs in the
denominator: an emulator that knows little cannot rule anything out, so its ignorance keeps a
region open and asks for runs there, instead of rewarding a fit for going there.

A model with a drive-train loss (``drive_terms``) is read on its family's kernel parameters
only: at each sample the loss terms take the values that make it most plausible (the smallest
I over the loss's box, a small linear program, as the loss adds linearly to the power), so a
kernel point is ruled out only if no loss makes it plausible. The loss's region is then the part
of the base family's box it leaves open, and a wave's points there are base-family points.

The region is *resolved* where the emulators' sd is below ``UNRESOLVED_FRACTION`` (1/3) of each
measurement's sd everywhere in it (the same test as a fit's ``unresolved``). A wave puts design
points where it is not (``wave_points``): the least resolved sample of the region first, then
the samples farthest from those chosen, so one wave spreads over the region.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.stats import qmc

from ..measured import Measured
from .defaults import UNRESOLVED_FRACTION
from .effects import DRIVE_TERMS
from .error_model import Errors
from .fits import Model, _measured_vector, _sigma_vector

#: Implausibility at and above which parameters are ruled out (Pukelsheim 1994's 3 sigma).
IMPLAUSIBILITY_CUTOFF = 3.0
#: Scrambled Sobol samples of a family's design box the region is read on (a power of 2).
REGION_SAMPLES = 256


@dataclass
class Region:
    """A family's parameter box read against the data: ``samples`` (scaled, one row each), their
    ``implausibility`` I(x), and ``resolution`` = max_i emulator sd_i / measurement sd_i there."""

    effect: str
    names: list[str]
    samples: np.ndarray
    implausibility: np.ndarray
    resolution: np.ndarray

    @property
    def not_ruled_out(self) -> np.ndarray:
        return self.implausibility < IMPLAUSIBILITY_CUTOFF

    @property
    def unresolved(self) -> np.ndarray:
        """Samples not ruled out where the emulators know too little to judge the data."""
        return self.not_ruled_out & ~(self.resolution <= UNRESOLVED_FRACTION)

    @property
    def resolved(self) -> bool:
        return not bool(self.unresolved.any())

    def row(self, model: Model) -> dict[str, Any]:
        """The region for the JSON: its share of the box, whether it is resolved, the worst
        resolution in it, and the range of each parameter over it (unscaled)."""
        keep = self.not_ruled_out
        ranges = {}
        if keep.any():
            values = np.array([model.kernel_values(x) for x in self.samples[keep]])
            by_name = {p.name: j for j, p in enumerate(model.family.params)}
            for name in self.names:
                col = values[:, by_name[name]]
                ranges[name] = [float(col.min()), float(col.max())]
        return {
            "effect": self.effect,
            "not_ruled_out_fraction": float(keep.mean()),
            "ruled_out_everywhere": not bool(keep.any()),
            "resolved": self.resolved,
            "unresolved_fraction": float(self.unresolved.mean()),
            "worst_resolution": float(self.resolution[keep].max()) if keep.any() else None,
            "smallest_implausibility": float(self.implausibility.min()),
            "ranges": ranges,
        }


def implausibility(model: Model, data: Measured, err: Errors, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """I(x) and the resolution max_i sd_emulator_i / sd_measurement_i for each row of ``x``
    (the model's free kernel parameters, scaled; a drive-train loss is profiled, see above)."""
    keys, measured = _measured_vector(data)
    sigma = _sigma_vector(data, err)
    measurement_sd = _sigma_vector(data, Errors(err.assumed_sd, 0.0))
    rows = np.atleast_2d(x)
    if model.drive_terms:  # the emulators' outputs without the loss: every loss term at 0
        rows = np.hstack([rows[:, : model.n_kernel], np.zeros((len(rows), len(model.drive_terms)))])
    y, sd = model.predict_many(rows, keys)
    y, sd = np.atleast_2d(y), np.atleast_2d(sd)
    scale = np.sqrt(sd**2 + sigma**2)
    i_each = np.abs(measured - y) / scale
    if model.drive_terms:
        power = np.array([out == "power_w" for _, out in keys])
        if power.any():
            # Loss terms' slopes on each power residual: loss = sum_j c_j (speed / n_ref)^p_j.
            slopes = np.array([[(speed / model.n_ref) ** DRIVE_TERMS[t] for t in model.drive_terms] for speed, _ in
                               np.array(keys, dtype=object)[power]])
            hi = model.scaled_bounds()[1][model.n_kernel :]
            i_power = np.array([_least_implausible_loss(measured[power] - y[r, power], scale[r, power], slopes, hi)
                                for r in range(len(y))])
            i_each = np.column_stack([i_each[:, ~power], i_power]) if (~power).any() else i_power[:, None]
    return i_each.max(axis=1), (sd / measurement_sd).max(axis=1)


def _least_implausible_loss(residual: np.ndarray, scale: np.ndarray, slopes: np.ndarray, upper: np.ndarray) -> float:
    """min over loss terms c in [0, upper] of max_i |residual_i - slopes_i . c| / scale_i: the
    Chebyshev fit of the loss to the power residuals, as the linear program
    min t subject to -t <= (residual_i - slopes_i . c) / scale_i <= t."""
    from scipy.optimize import linprog

    k = slopes.shape[1]
    a = slopes / scale[:, None]
    b = residual / scale
    ones = np.ones((len(b), 1))
    a_ub = np.vstack([np.hstack([-a, -ones]), np.hstack([a, -ones])])
    b_ub = np.concatenate([-b, b])
    cost = np.r_[np.zeros(k), 1.0]
    res = linprog(cost, A_ub=a_ub, b_ub=b_ub, bounds=[(0.0, float(u)) for u in upper] + [(0.0, None)], method="highs")
    return float(res.x[-1]) if res.success else float(np.max(np.abs(b)))


def screen(model: Model, data: Measured, err: Errors, samples: int = REGION_SAMPLES, seed: int = 0) -> Region:
    """The family of ``model`` read on ``samples`` scrambled Sobol points of its box (its kernel
    parameters; a loss is profiled at each, ``implausibility``)."""
    k = len(model.free_index)
    x = qmc.Sobol(k, scramble=True, seed=seed).random(samples)
    imp, res = implausibility(model, data, err, x)
    return Region(model.effect, [model.family.params[i].name for i in model.free_index], x, imp, res)


def wave_points(region: Region, count: int) -> list[np.ndarray]:
    """Up to ``count`` samples of the unresolved part of the region: the least resolved first,
    then each the farthest (scaled distance) from those already chosen."""
    idx = np.flatnonzero(region.unresolved)
    if idx.size == 0 or count <= 0:
        return []
    pts = region.samples[idx]
    chosen = [int(np.argmax(region.resolution[idx]))]
    while len(chosen) < min(count, idx.size):
        d = np.min(np.linalg.norm(pts[:, None, :] - pts[chosen][None, :, :], axis=2), axis=1)
        chosen.append(int(np.argmax(d)))
    return [pts[c] for c in chosen]
