"""Fits on the surfaces: a model (a family, with drive-train loss terms on top and some
parameters pinned or tied), its weighted least squares, profile-likelihood intervals, and its
fitted and leave-one-speed-out errors."""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import optimize, stats

from ..config import MillConfig
from ..measured import Measured
from .defaults import UNRESOLVED_FRACTION
from .design import Family
from .effects import DRIVE_BOUND_W, DRIVE_TERMS, DRIVE_TRAIN, DRIVE_UNITS, KERNEL_EFFECTS
from .error_model import DEFAULT_ERRORS, Errors, _sigma
from .memo import Memo, freeze
from .observables import DIAGNOSTICS, SUMMARY_OF


@dataclass
class Fit:
    """A fitted candidate. ``x`` are the scaled parameters of its model; ``ci95`` profile-
    likelihood intervals (unscaled), inside the range the surfaces cover."""

    effect: str
    names: list[str]
    units: list[str]
    values: np.ndarray
    sd: np.ndarray
    chi2: float
    n: int
    k: int
    predicted: dict[str, np.ndarray]
    predicted_sd: dict[str, np.ndarray]
    drive_terms: tuple[str, ...] = ()
    x: np.ndarray = field(default_factory=lambda: np.zeros(0))
    ci95: list[tuple[float, float]] = field(default_factory=list)
    effects: tuple[str, ...] = ()
    #: Data points where the emulator's sd at the fit exceeds ``UNRESOLVED_FRACTION`` of the
    #: measurement's: {speed_rpm, observable, emulator_sd, measurement_sd}.
    unresolved: list[dict[str, Any]] = field(default_factory=list)
    #: Covariance of the scaled parameters ``x`` (Jacobian, Birge-inflated).
    cov: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    @property
    def aicc(self) -> float:
        if self.n - self.k - 1 <= 0:
            return math.inf
        return self.chi2 + 2 * self.k + 2 * self.k * (self.k + 1) / (self.n - self.k - 1)


class Model:
    """Predictions of one family, with a choice of drive-train loss terms on top of it and some
    of its kernel parameters pinned (``pinned``: name -> value, e.g. an effect held 'off' to
    make the nested model it is tested against on the same surfaces)."""

    def __init__(self, family: Family, drive_terms: Sequence[str] = (), pinned: dict[str, float] | None = None,
                 order: Sequence[str] | None = None, tied: dict[str, str] | None = None):
        self.family = family
        self.drive_terms = tuple(drive_terms)
        self.n_ref = 500.0
        self.pinned = dict(pinned or {})
        names = [p.name for p in family.params]
        # tied: name -> name of the free parameter whose value it takes (the liner's 'off').
        self.tied_names = dict(tied or {})
        self.tied = {names.index(a): names.index(b) for a, b in self.tied_names.items()}
        self.free_index = [i for i, p in enumerate(family.params) if p.name not in self.pinned and i not in self.tied]
        self.pinned_x = {i: float(p.to_unit(self.pinned[p.name])) for i, p in enumerate(family.params) if p.name in self.pinned}
        kernel = [(family.params[i].name, family.params[i].unit, family.params[i].bounds) for i in self.free_index]
        drive = [(t, DRIVE_UNITS[t], (0.0, DRIVE_BOUND_W)) for t in self.drive_terms]
        self.names = [n for n, _, _ in kernel + drive]
        self.units = [u for _, u, _ in kernel + drive]
        self.bounds = [b for _, _, b in kernel + drive]
        self.n_kernel = len(kernel)
        # The family's kernel effects that act (none of their parameters pinned or tied).
        self.kernel_effects = tuple(e for e in family.kernel_effects if not any(
            p.name in self.pinned or names.index(p.name) in self.tied for p in KERNEL_EFFECTS[e]))
        effects = list(self.kernel_effects) + ([DRIVE_TRAIN.name] if self.drive_terms else [])
        self.effects = tuple(order) if order is not None else tuple(effects)

    @property
    def effect(self) -> str:
        return self.effects[0] if self.effects else "none"

    def kernel_x(self, x: np.ndarray) -> np.ndarray:
        """Scaled values of all the family's parameters, the pinned ones included."""
        full = np.empty(len(self.family.params))
        full[self.free_index] = x[: self.n_kernel]
        for i, v in self.pinned_x.items():
            full[i] = v
        params = self.family.params
        for i, j in self.tied.items():
            full[i] = float(params[i].to_unit(params[j].from_unit(full[j])))
        return full

    def kernel_values(self, x: np.ndarray) -> np.ndarray:
        """The family's parameters (unscaled), for a config."""
        full = self.kernel_x(x)
        return np.array([float(p.from_unit(v)) for p, v in zip(self.family.params, full)])

    def predict(self, x: np.ndarray, speed: float, out: str) -> tuple[float, float]:
        """Model output at scaled parameters ``x`` (free kernel parameters in [0, 1], drive-train
        terms in W at the reference speed)."""
        y, sd = self.predict_many(x, [(speed, out)])
        return float(y[0]), float(sd[0])

    def predict_many(self, x: np.ndarray, keys: Sequence[tuple[float, str]]) -> tuple[np.ndarray, np.ndarray]:
        """``predict`` at every (speed, output) of ``keys`` at once, as arrays; for the rows of
        a 2-D ``x`` (several parameter sets), arrays of (rows, keys)."""
        rows = np.atleast_2d(x)
        y, sd = self.family.stack(keys)(np.array([self.kernel_x(r) for r in rows]))
        if self.drive_terms:
            for k, (speed, out) in enumerate(keys):
                if out == "power_w":
                    y[:, k] += [self.loss(r, speed) for r in rows]
        return (y[0], sd[0]) if np.ndim(x) == 1 else (y, sd)

    def loss(self, x: np.ndarray, speed: float) -> float:
        return float(sum(x[self.n_kernel + j] * (speed / self.n_ref) ** DRIVE_TERMS[t] for j, t in enumerate(self.drive_terms)))

    def unscale(self, x: np.ndarray) -> np.ndarray:
        out = np.empty(len(x))
        for j, i in enumerate(self.free_index):
            out[j] = float(self.family.params[i].from_unit(x[j]))
        for j, t in enumerate(self.drive_terms):
            out[self.n_kernel + j] = x[self.n_kernel + j] / self.n_ref ** DRIVE_TERMS[t]
        return out

    def unscale_sd(self, sd: np.ndarray, x: np.ndarray) -> np.ndarray:
        """sd on the parameters' own scale, through the local slope of the axis at ``x``."""
        h = 1e-6
        return np.abs(self.unscale(x + h) - self.unscale(x - h)) / (2 * h) * sd

    def scaled_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo = [0.0] * self.n_kernel + [0.0] * len(self.drive_terms)
        hi = [1.0] * self.n_kernel + [hi for _, hi in self.bounds[self.n_kernel :]]
        return np.array(lo), np.array(hi)

    def off(self, effect: str | None = None) -> Model | None:
        """The nested model with ``effect`` (default: the last acting kernel effect of the
        family) held at its 'off' value, on the same surfaces (None where there is none)."""
        if effect is None:
            if not self.kernel_effects:
                return None
            effect = self.kernel_effects[-1]
        params = KERNEL_EFFECTS.get(effect, ())
        order = [e for e in self.effects if e != effect]
        names = [p.name for p in self.family.params]
        if not params:
            return None
        # An 'off' on a design level is pinned there; one tied to the base model's own value
        # (the liner: the balls' friction and damping ratio) takes the base parameter's value
        # where it is free, else the base config's.
        base = self.family.base or MillConfig()
        pinned, tied = dict(self.pinned), dict(self.tied_names)
        for p in params:
            if p.off is not None:
                pinned[p.name] = float(p.off)
                continue
            source = next((n for n in p.off_tied if n in names), None)
            if source:
                tied[p.name] = source
            elif p.off_field:
                pinned[p.name] = float(getattr(base, p.off_field))
            else:
                return None
        return Model(self.family, self.drive_terms, pinned, order=order, tied=tied)


def _residual_index(data: Measured) -> list[tuple[int, str]]:
    """(speed index, observable) of each residual, in the order ``_residuals`` returns them."""
    return [(i, out) for i in range(len(data.speeds)) for out in data.observables]


def _sigma_vector(data: Measured, err: Errors) -> np.ndarray:
    """The likelihood's sd of each residual (measurement and model error in quadrature)."""
    return np.array([_sigma(data, out, i, err.assumed_sd, err.model_error) for i, out in _residual_index(data)])


def _measured_vector(data: Measured) -> tuple[list[tuple[float, str]], np.ndarray]:
    """The emulators' (speed, summary key) of each residual and the measured values, in the
    order ``_residuals`` returns them."""
    index = _residual_index(data)
    keys = [(float(data.speeds[i]), SUMMARY_OF[out]) for i, out in index]
    return keys, np.array([float(data.columns[out][i]) for i, out in index])


def _residuals(model: Model, data: Measured, err: Errors, emulator_sd: np.ndarray | None = None) -> Callable[[np.ndarray], np.ndarray]:
    """Weighted residuals of every speed and observable at scaled parameters ``x``; for the rows
    of a 2-D ``x``, one row of residuals each (how ``_forward_jacobian`` takes its steps).
    ``emulator_sd`` (one per residual, speeds outer, observables inner) is added to sigma in
    quadrature, held fixed: what the intervals carry (``fit_model``)."""
    keys, measured = _measured_vector(data)
    sig = _sigma_vector(data, err)
    if emulator_sd is not None:
        sig = np.sqrt(sig**2 + np.asarray(emulator_sd, dtype=float) ** 2)

    def residuals(x: np.ndarray) -> np.ndarray:
        # One footing (issue 25, item 4): the emulator's own uncertainty is not in the
        # denominator. There it rewarded a fit for going where the emulator knows least (the base
        # fit ran to V = 0, the noisiest corner, with every speed low); it is a reason to run
        # there, and ``unresolved`` says where it is too large to trust the comparison.
        y, _ = model.predict_many(x, keys)
        return (measured - y) / sig

    return residuals


def _forward_jacobian(residuals: Callable[[np.ndarray], np.ndarray], lo: np.ndarray, hi: np.ndarray) -> Callable[..., np.ndarray]:
    """The Jacobian that least_squares' default '2-point' scheme takes (a forward step of
    sqrt(eps) x max(1, |x|), backward where it would leave the bounds), with every step
    evaluated in one call of the row-wise ``residuals``."""
    root_eps = math.sqrt(np.finfo(float).eps)

    def jac(x: np.ndarray) -> np.ndarray:
        h = root_eps * np.where(x >= 0, 1.0, -1.0) * np.maximum(1.0, np.abs(x))
        h = np.where((x + h > hi) | (x + h < lo), -h, h)
        steps = x + np.diag(h)
        r = residuals(np.vstack([x, steps]))
        return ((r[1:] - r[0]) / (np.diag(steps) - x)[:, None]).T

    return jac


def _least_squares(residuals: Callable[[np.ndarray], np.ndarray], lo: np.ndarray, hi: np.ndarray, starts: Sequence[np.ndarray]) -> Any:
    best = None
    jac = _forward_jacobian(residuals, lo, hi)
    for x0 in starts:
        res = optimize.least_squares(residuals, np.clip(x0, lo, hi), jac=jac, bounds=(lo, hi), method="trf", x_scale="jac")
        if best is None or res.cost < best.cost:
            best = res
    return best


def parameter_sd(model: Model, fit: Fit, speed: float, out: str) -> float:
    """sd of the prediction of ``out`` at ``speed`` from the uncertainty of the fitted
    parameters alone (their covariance through the prediction's gradient, central differences)."""
    if not fit.cov.size:
        return 0.0
    h = 1e-4 * np.maximum(1.0, np.abs(fit.x))
    steps = np.vstack([fit.x + np.diag(h), fit.x - np.diag(h)])
    lo, hi = model.scaled_bounds()
    steps = np.clip(steps, lo, hi)
    y, _ = model.predict_many(steps, [(speed, out)])
    k = len(fit.x)
    width = steps[np.arange(k), np.arange(k)] - steps[k + np.arange(k), np.arange(k)]
    grad = np.where(width > 0, (y[:k, 0] - y[k:, 0]) / np.where(width > 0, width, 1.0), 0.0)
    return float(math.sqrt(max(0.0, float(grad @ fit.cov @ grad))))


def refit_chi2(model: Model, data: Measured, err: Errors, start: np.ndarray) -> float:
    """The minimum chi^2 of ``model`` on ``data``, from ``start`` and from the middle of the
    bounds (and for loss terms a tenth of the median power): the bootstrap's refits, which need
    the minimum only, near a fit already found."""
    residuals = _residuals(model, data, err)
    lo, hi = model.scaled_bounds()
    middle = np.r_[np.full(model.n_kernel, 0.5), np.full(len(model.drive_terms), 0.1 * float(np.median(data.columns["power_w"])))]
    return float(2 * _least_squares(residuals, lo, hi, [start, np.clip(middle, lo, hi)]).cost)


#: Fits by everything they are computed from (``model_key``, the data, the errors, the start).
FITS = Memo(4096)


def model_key(model: Model) -> Any:
    """What a fit of ``model`` depends on: its family's parameters (levels, bounds, axes) and
    fitted surfaces (by identity: ``emulators.fitted`` gives the same object for the same design
    points), and the model's loss terms, pinned and tied parameters and effect order."""
    fam = model.family
    return (freeze(list(fam.params)), tuple((k, fam.surfaces[k]) for k in sorted(fam.surfaces)), model.drive_terms,
            freeze(model.pinned), freeze(model.tied_names), model.effects, freeze(model.n_ref))


def fit_model(model: Model, data: Measured, err: Errors = DEFAULT_ERRORS, start: np.ndarray | None = None, profile: bool = True) -> Fit:
    """Weighted least squares of ``model`` on ``data`` (all observables present), from several
    starting points; sd from the Jacobian and 95 % intervals from the profile likelihood, both
    inflated by the reduced chi^2 when the fit is worse than its errors say. A fit already made
    in this process from the same inputs is not made again (``FITS``; a copy of it is returned)."""
    key = (model_key(model), freeze(data), freeze(err), freeze(start), bool(profile))
    return copy.deepcopy(FITS.get(key, lambda: _fit_model(model, data, err, start, profile)))


def _fit_model(model: Model, data: Measured, err: Errors, start: np.ndarray | None, profile: bool) -> Fit:
    k = len(model.names)
    n = len(data.speeds) * len(data.observables)
    residuals = _residuals(model, data, err)
    lo, hi = model.scaled_bounds()
    # Kernel parameters start across their design range, loss terms across the measured power.
    span = np.r_[np.ones(model.n_kernel), np.full(len(model.drive_terms), float(np.median(data.columns["power_w"])))]
    starts = [lo + f * span for f in (0.05, 0.3, 0.6, 0.95)]
    if model.drive_terms:
        starts += [np.r_[lo[: model.n_kernel] + f * span[: model.n_kernel], lo[model.n_kernel :] + g * span[model.n_kernel :]]
                   for f in (0.3, 0.6) for g in (0.05, 0.6)]
    if start is not None:
        starts = [start] + starts
    best = _least_squares(residuals, lo, hi, starts)
    chi2 = float(2 * best.cost)
    at_best = {o: [model.predict(best.x, float(s), o) for s in data.speeds] for o in DIAGNOSTICS}
    predicted = {o: np.array([y for y, _ in v]) for o, v in at_best.items()}
    predicted_sd = {o: np.array([sd for _, sd in v]) for o, v in at_best.items()}
    # The intervals are the data's AND the emulators': a fit read off emulators of finite
    # precision is known no better than they are (Kennedy & O'Hagan 2001). The emulators' sd
    # at the fit joins sigma in quadrature for the sd and the profile intervals, held at the
    # fit's value, so that it widens the interval without drawing the fit (or the rules, which
    # use chi2 above) toward where the emulators know least.
    emulator_sd = np.array([predicted_sd[SUMMARY_OF[o]][i] for i, o in _residual_index(data)])
    interval_residuals = _residuals(model, data, err, emulator_sd)
    chi2_interval = float(np.sum(interval_residuals(best.x) ** 2))
    # The Birge ratio stays the data's own (chi2 without the emulators): a misfit the stated
    # errors do not explain widens the interval whatever its source, so the emulators' sd can
    # only widen an interval, never narrow it (in the linear limit the wider sigma flattens the
    # profile under the same threshold).
    birge = chi2 / (n - k) if n > k and chi2 / (n - k) > 1 else 1.0
    sig = _sigma_vector(data, err)
    jac = best.jac * (sig / np.sqrt(sig**2 + emulator_sd**2))[:, None]
    cov = np.linalg.pinv(jac.T @ jac) * birge
    sd_scaled = np.sqrt(np.clip(np.diag(cov), 0, None))
    values = model.unscale(best.x)
    unresolved = []
    for o in data.observables:
        for i, s in enumerate(data.speeds):
            meas = _sigma(data, o, i, err.assumed_sd, 0.0)
            emu = float(predicted_sd[SUMMARY_OF[o]][i])
            if not emu <= UNRESOLVED_FRACTION * meas:
                unresolved.append({"speed_rpm": float(s), "observable": o, "emulator_sd": emu, "measurement_sd": meas})
    ci = [profile_interval(interval_residuals, best.x, chi2_interval, i, lo, hi, birge, model) for i in range(k)] if profile else []
    return Fit(
        effect=model.effect,
        names=model.names,
        units=model.units,
        values=values,
        sd=model.unscale_sd(sd_scaled, best.x),
        chi2=chi2,
        n=n,
        k=k,
        predicted=predicted,
        predicted_sd=predicted_sd,
        drive_terms=model.drive_terms,
        x=best.x,
        ci95=ci,
        effects=model.effects,
        unresolved=unresolved,
        cov=cov,
    )


def profile_interval(
    residuals: Callable[[np.ndarray], np.ndarray],
    x_best: np.ndarray,
    chi2_min: float,
    index: int,
    lo: np.ndarray,
    hi: np.ndarray,
    birge: float,
    model: Model,
) -> tuple[float, float]:
    """95 % profile-likelihood interval of parameter ``index`` (Venzon & Moolgavkar 1988): where
    the chi^2 minimised over the others rises by 3.84 x birge, searched inside the fit's bounds
    (the physical range, or the design's where that is narrower); an interval that reaches a
    bound ends there."""
    others = [j for j in range(len(x_best)) if j != index]
    threshold = stats.chi2.ppf(0.95, 1) * birge

    def excess(v: float) -> float:
        if not others:
            x = x_best.copy()
            x[index] = v
            r = residuals(x)
            return float(r @ r) - chi2_min - threshold

        def reduced(z: np.ndarray) -> np.ndarray:
            x = np.empty(len(x_best))
            x[others] = z
            x[index] = v
            return residuals(x)

        res = optimize.least_squares(reduced, x_best[others], bounds=(lo[others], hi[others]), method="trf", x_scale="jac")
        return float(2 * res.cost) - chi2_min - threshold

    ends = []
    for bound in (lo[index], hi[index]):
        if abs(bound - x_best[index]) < 1e-12 or excess(bound) < 0:
            ends.append(bound)
        else:
            ends.append(optimize.brentq(excess, x_best[index], bound, xtol=1e-6 * max(1.0, abs(bound))) if excess(x_best[index]) < 0 else x_best[index])
    a = np.array(x_best, dtype=float)
    b = np.array(x_best, dtype=float)
    a[index], b[index] = ends
    return float(model.unscale(a)[index]), float(model.unscale(b)[index])


def relative_errors(fit: Fit, data: Measured) -> np.ndarray:
    """|model - measured| / measured at each speed, averaged over the observables present."""
    errs = [np.abs(fit.predicted[SUMMARY_OF[o]] - data.columns[o]) / data.columns[o] for o in data.observables]
    return np.mean(errs, axis=0)


def loo_errors(model: Model, data: Measured, err: Errors, full: Fit) -> np.ndarray:
    """Leave-one-speed-out: refit without each speed (starting from the full fit) and predict
    every observable there; relative errors per speed, averaged over the observables."""
    errors = []
    for i, s in enumerate(data.speeds):
        fit = fit_model(model, data.without(i), err, start=full.x, profile=False)
        e = []
        for o in data.observables:
            y, _ = model.predict(fit.x, float(s), SUMMARY_OF[o])
            e.append(abs(y - data.columns[o][i]) / data.columns[o][i])
        errors.append(float(np.mean(e)))
    return np.array(errors)
