"""Emulators of the mean response (issue 25, item 1): per family, speed and model output, a
Gaussian process in the family's scaled parameters, fitted to the design points' steady means
with each point's own steady SEM as its noise (scikit-learn's ``GaussianProcessRegressor`` with
a per-point ``alpha``). Its predicted variance is the posterior variance of the MEAN response,
the quantity a minutes-long measurement is compared with; it is not the scatter of one run.

Positive outputs are emulated in log(output) (friction power falls tenfold from V = 0 to 0.4;
in log it is smooth), their SEM carried over as SEM / value. The prior is a smooth function
(squared-exponential, one length scale per parameter) plus a linear trend (a dot-product
kernel: Bayesian linear regression, so the trend's own uncertainty is in the variance), around
the points' weighted mean; its hyperparameters are the marginal-likelihood optimum (Rasmussen &
Williams 2006, ch. 5). Stochastic simulators emulated this way: Baker et al. (2022),
Binois, Gramacy & Ludkovski (2018), docs/loop.md ('Emulators')."""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence

import numpy as np
from scipy.linalg import solve_triangular

from .memo import Memo, freeze

#: Bounds of a length scale on the [0, 1] axis of a parameter: from a fifth of the design span
#: (a response cannot wiggle faster than the levels resolve) to far beyond it (a straight line).
LENGTH_SCALE_BOUNDS = (0.2, 100.0)
#: Floor of a point's noise sd in the emulated units (log units for a positive output: 0.1 %),
#: so that a point with a vanishing SEM does not make the kernel matrix singular.
NOISE_FLOOR = 1e-3
#: Prior variance of the emulator's constant and linear trend, in units of the larger of the
#: targets' variance and the largest point's noise variance: vague, so the data fix them.
VAGUE = 100.0


class Emulator:
    """Gaussian-process emulator of one model output's mean at one speed, fitted to design
    points ``x`` (scaled parameters, rows), steady means ``y`` and their SEMs ``sem`` (same
    unit as ``y``). Points with a non-finite mean are left out; with none left the emulator
    predicts NaN."""

    def __init__(self, x: np.ndarray, y: np.ndarray, sem: np.ndarray):
        from sklearn.gaussian_process import GaussianProcessRegressor
        from sklearn.gaussian_process.kernels import RBF, ConstantKernel, DotProduct, WhiteKernel

        x = np.atleast_2d(np.asarray(x, dtype=float))
        y = np.asarray(y, dtype=float)
        sem = np.asarray(sem, dtype=float)
        keep = np.isfinite(y)
        x, y, sem = x[keep], y[keep], sem[keep]
        self.d = x.shape[1]
        self.n = len(y)
        self.positive = bool(self.n and np.all(y > 0))
        if self.n == 0:
            self.x = np.zeros((0, self.d))
            self.mean, self.c_rbf, self.c_lin, self.c_const = math.nan, 0.0, 0.0, 0.0
            self.length = np.ones(self.d)
            self.excess_sd = 0.0
            self.weights = np.zeros(0)
            self.l_inv = np.zeros((0, 0))
            return
        if self.positive:
            target = np.log(y)
            noise = sem / y
        else:
            target = y
            noise = sem
        scale = float(np.max(np.abs(target))) if not self.positive else 1.0
        noise = np.where(np.isfinite(noise), noise, np.nanmax(np.r_[noise[np.isfinite(noise)], 0.1 * scale]))
        noise = np.maximum(noise, NOISE_FLOOR * max(scale, 1e-12))
        w = 1.0 / noise**2
        self.mean = float(np.sum(w * target) / np.sum(w))
        centred = target - self.mean
        amp = max(float(np.var(centred)), float(np.median(noise)) ** 2, 1e-12)
        # A constant and a linear trend with vague fixed priors (the limit of a flat prior: their
        # own uncertainty stays in the variance, so a noisy surface cannot claim to know its level),
        # a smooth departure from them whose size and length scales the data fit, the points' own
        # SEMs as the noise (alpha), and a white term that learns any scatter of the runs beyond
        # them (chaotic runs whose SEMs are too small); the white term is left out of the
        # prediction, which is of the mean response.
        vague = VAGUE * max(amp, float(np.max(noise)) ** 2)
        kernel = (ConstantKernel(vague, "fixed") + ConstantKernel(vague, "fixed") * DotProduct(0.0, "fixed")
                  + ConstantKernel(amp, (amp * 1e-4, amp * 1e3)) * RBF(np.ones(self.d), LENGTH_SCALE_BOUNDS)
                  + WhiteKernel(1e-3 * amp, (1e-6 * amp, amp)))
        gp = GaussianProcessRegressor(kernel, alpha=noise**2, normalize_y=False, n_restarts_optimizer=0, random_state=0)
        with warnings.catch_warnings():
            # A hyperparameter on its bound (few points) is a warning in scikit-learn, not a failure.
            warnings.simplefilter("ignore")
            gp.fit(x, centred)
        trend, smooth = gp.kernel_.k1.k1, gp.kernel_.k1.k2
        self.c_const = float(trend.k1.constant_value)
        self.c_lin = float(trend.k2.k1.constant_value)
        self.c_rbf = float(smooth.k1.constant_value)
        self.length = np.atleast_1d(np.asarray(smooth.k2.length_scale, dtype=float)) * np.ones(self.d)
        #: Scatter of the runs beyond their own SEMs, in the emulated units (the white term's sd).
        self.excess_sd = math.sqrt(float(gp.kernel_.k2.noise_level))
        self.x = x
        self.weights = np.asarray(gp.alpha_, dtype=float).ravel()
        # L^-1 of the kernel matrix's Cholesky factor: the variance as prior - |L^-1 k|^2, the
        # form scikit-learn computes too (a quadratic form in K^-1 loses digits to the vague prior).
        self.l_inv = solve_triangular(gp.L_, np.eye(self.n), lower=True)
        self.gp = gp

    def __call__(self, x: np.ndarray) -> tuple[float, float]:
        """Mean response and its sd at the scaled parameters ``x`` (one point)."""
        y, sd = EmulatorStack([self])(x)
        return float(y[0]), float(sd[0])


#: Emulators by their training data (``fitted``).
FITTED = Memo(4096)


def fitted(x: np.ndarray, y: np.ndarray, sem: np.ndarray) -> Emulator:
    """``Emulator(x, y, sem)``, or the one already fitted to the same points in this process
    (the same object: the same numbers, and ``Family.stack`` keeps its stacks). A family's
    surfaces are fitted again after every wave and extension, most of them on points that did
    not change, and a store's rerun fits every one of them on the same points again."""
    x, y, sem = (np.asarray(a, dtype=float) for a in (x, y, sem))
    return FITTED.get((freeze(x), freeze(y), freeze(sem)), lambda: Emulator(x, y, sem))


class EmulatorStack:
    """Several emulators of one family evaluated at once (what a fit's residuals need at every
    step), the same numbers as each emulator's Gaussian-process prediction: the emulators'
    training points are padded to one length with zero weights, so one array expression
    serves them all."""

    def __init__(self, emulators: Sequence[Emulator]):
        self.surfaces = tuple(emulators)
        s = len(emulators)
        d = emulators[0].d
        m = max(1, max(e.n for e in emulators))
        self.x = np.zeros((s, m, d))
        self.weights = np.zeros((s, m))
        self.l_inv = np.zeros((s, m, m))
        self.mask = np.zeros((s, m))
        for i, e in enumerate(emulators):
            self.x[i, : e.n] = e.x
            self.weights[i, : e.n] = e.weights
            self.l_inv[i, : e.n, : e.n] = e.l_inv
            self.mask[i, : e.n] = 1.0
        self.mean = np.array([e.mean for e in emulators])
        self.c_rbf = np.array([e.c_rbf for e in emulators])
        self.c_lin = np.array([e.c_lin for e in emulators])
        self.c_const = np.array([e.c_const for e in emulators])
        self.length = np.stack([e.length for e in emulators])
        self.positive = np.array([e.positive for e in emulators])

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean responses and their sds of every emulator at ``x`` (one point), or (rows,
        emulators) arrays for the rows of a 2-D ``x``."""
        x = np.asarray(x, dtype=float)
        rows = np.atleast_2d(x)
        diff = (rows[:, None, None, :] - self.x[None]) / self.length[None, :, None, :]
        k_rbf = self.c_rbf[None, :, None] * np.exp(-0.5 * np.sum(diff**2, axis=-1))
        k_lin = self.c_const[None, :, None] + self.c_lin[None, :, None] * np.einsum("pd,smd->psm", rows, self.x)
        k = (k_rbf + k_lin) * self.mask[None]
        value = self.mean[None] + np.einsum("psm,sm->ps", k, self.weights)
        prior = self.c_rbf[None] + self.c_const[None] + self.c_lin[None] * np.sum(rows**2, axis=1)[:, None]
        v = np.einsum("snm,psm->psn", self.l_inv, k)
        var = prior - np.sum(v**2, axis=-1)
        sd = np.sqrt(np.maximum(var, 0.0))
        y = np.where(self.positive, np.exp(np.minimum(value, 700.0)), value)
        sd = np.where(self.positive, y * sd, sd)
        return (y[0], sd[0]) if x.ndim == 1 else (y, sd)
