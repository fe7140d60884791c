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
    """I(x) and the resolution max_i sd_emulator_i / sd_measurement_i for each row of ``x``."""
    keys, measured = _measured_vector(data)
    sigma = _sigma_vector(data, err)
    measurement_sd = _sigma_vector(data, Errors(err.assumed_sd, 0.0))
    y, sd = model.predict_many(np.atleast_2d(x), keys)
    y, sd = np.atleast_2d(y), np.atleast_2d(sd)
    i_each = np.abs(measured - y) / np.sqrt(sd**2 + sigma**2)
    return i_each.max(axis=1), (sd / measurement_sd).max(axis=1)


def screen(model: Model, data: Measured, err: Errors, samples: int = REGION_SAMPLES, seed: int = 0) -> Region:
    """The family of ``model`` read on ``samples`` scrambled Sobol points of its box."""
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
