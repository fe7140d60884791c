"""A test whose error rate holds at the n a user has (issue 25, item 5): the parametric
bootstrap of the likelihood ratio under the fitted null model (Davison & Hinkley 1997, ch. 4;
McLachlan 1987). Data are drawn from the null model at its fit with the likelihood's own error
model, both models are refitted on the emulators (no new runs), and the p-value is the share of
drawn ratios at least the observed one. Drawing stops as soon as the answer at ``alpha`` is
certain (Besag & Clifford 1991's sequential p-value)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..measured import Measured
from .error_model import Errors, _sigma
from .fits import Fit, Model, refit_chi2
from .observables import SUMMARY_OF

#: Bootstrap draws of the likelihood ratio (at most; fewer where the answer is certain sooner).
BOOTSTRAP_DRAWS = 199
#: A first stage: if none of the first EARLY_DRAWS drawn ratios reaches the observed one, the
#: answer is p = 1 / (EARLY_DRAWS + 1) = 0.025 and drawing stops. A Monte-Carlo test of 39
#: draws is exact at its own level (Besag & Clifford 1989); with the full 199-draw test behind
#: it, a true null is rejected with probability 9/200 + sum_{e=9}^{199} C(160, e) / C(199, e) / 200
#: = 0.0482, under 0.05 (exchangeability of the observed ratio among the draws). A strongly
#: supported effect, the common case, then costs 39 draws instead of 199.
EARLY_DRAWS = 39


def null_draws(fit: Fit, data: Measured, err: Errors, rng: np.random.Generator, n: int) -> list[Measured]:
    """``n`` data sets drawn from the model of ``fit`` at its best fit: its prediction at every
    speed and observable plus Gaussian noise of the likelihood's sd (measurement and model
    error in quadrature), the data's speeds and stated sds kept."""
    out = []
    sig = {o: np.array([_sigma(data, o, i, err.assumed_sd, err.model_error) for i in range(len(data.speeds))])
           for o in data.observables}
    for _ in range(n):
        cols = {o: fit.predicted[SUMMARY_OF[o]] + sig[o] * rng.standard_normal(len(data.speeds)) for o in data.observables}
        # A draw below zero is no measurement: keep it a small positive value (rare at a 3 % sd).
        cols = {o: np.maximum(v, 1e-3 * np.abs(fit.predicted[SUMMARY_OF[o]])) for o, v in cols.items()}
        out.append(dataclasses.replace(data, columns=cols, source=f"{data.source} (bootstrap draw)"))
    return out


def bootstrap_lr_p(
    lr: float,
    null: Fit,
    null_models: Sequence[tuple[Model, Fit]],
    alternative: tuple[Model, Fit],
    data: Measured,
    err: Errors,
    *,
    alpha: float = 0.05,
    draws: int = BOOTSTRAP_DRAWS,
    seed: int = 0,
) -> dict[str, Any]:
    """P(LR* >= lr) under the fitted null ``null`` (the data drawn from it), where on each draw
    LR* = min over the ``null_models`` of their refitted chi^2, minus the refitted chi^2 of the
    ``alternative`` (the same statistic as the observed one). Each model is refitted from its
    fit on the real data and from the middle of its bounds (``refit_chi2``). Returns {p_value, draws,
    exceed}; p = (exceed + 1) / (draws + 1), stopped early once the count of exceedances
    already decides p against ``alpha`` either way, or after ``EARLY_DRAWS`` draws none of
    which reached ``lr``."""
    rng = np.random.default_rng(seed)
    limit = math.floor(alpha * (draws + 1))  # p < alpha needs fewer exceedances than this
    exceed = 0
    done = 0
    for sample in null_draws(null, data, err, rng, draws):
        chi0 = min(refit_chi2(m, sample, err, f.x) for m, f in null_models)
        model, fit = alternative
        chi1 = refit_chi2(model, sample, err, fit.x)
        done += 1
        if max(0.0, chi0 - chi1) >= lr:
            exceed += 1
        if exceed >= limit:
            break  # p >= alpha whatever the remaining draws give
        if done == EARLY_DRAWS and exceed == 0 and 1.0 / (EARLY_DRAWS + 1) < alpha:
            break  # the first stage's exact test rejects already
    return {"p_value": (exceed + 1) / (done + 1), "draws": done, "exceed": exceed}
