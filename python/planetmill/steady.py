"""Steady-state means of a run's series and their honest standard errors.

A run starts with the disc at full speed on a charge at rest, so every series begins with a
start-up transient (the first ~0.05 s at 500 r/min: power 2-3x its later level). What a
measurement sees (a watt-hour meter over minutes, a camera over many cycles) is the steady
state. This module finds where the steady state starts and what its mean and error are:

* **Truncation** (``detect_start``): J. D. Chodera (2016), J. Chem. Theory Comput. 12(4),
  1799-1805, as implemented by ``pymbar.timeseries.detect_equilibration``: the start t0 that
  maximises the effective number of samples left, (N - t0) / g(t0). A transient raises both the
  variance and the correlation of the kept part, so it is cut off; noise alone is not (the
  effective size would fall). Candidate starts are every ``N // MAX_ORIGINS``-th sample.
* **Error of a correlated mean** (``statistical_inefficiency``): g = 1 + 2 sum_t C(t)(1 - t/N),
  summed until the normalised autocorrelation C(t) first drops to zero after ``MIN_LAG`` lags
  (``pymbar.timeseries.statistical_inefficiency``, the estimator of Chodera et al. 2007,
  J. Chem. Theory Comput. 3(1), 26); SEM = sqrt(g var / N), effective sample size N / g.
  This is the autocorrelation form of Flyvbjerg & Petersen (1989) blocking.

pymbar is used for these two functions only (it needs numpy, scipy and numexpr; docs/
dependencies.md). Its import logs a note about JAX, silenced here.

``steady_observables(series, n_balls)``: the steady power, kinetic energies and friction power of
one run's series, one common start for all (the mill is steady when every observable is).
"""

from __future__ import annotations

import logging
import math
import sys
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

for _name in ("pymbar", "pymbar.timeseries", "pymbar.mbar_solvers"):
    logging.getLogger(_name).setLevel(logging.ERROR)


def _timeseries() -> Any:
    """pymbar's timeseries module, imported on first use: pymbar (with scipy.stats) is ~85 % of
    the package's import time, which every command would pay before its first step."""
    from pymbar import timeseries

    return timeseries


_preloading: threading.Thread | None = None


def preload() -> None:
    """Start importing pymbar in a background thread (once a process), so that the summary of a
    run does not wait ~1 s for it after the last step: the kernel releases the GIL while it steps,
    so the import runs beside it. A later ``_timeseries()`` waits on the import's own lock."""
    global _preloading
    if _preloading is None and "pymbar.timeseries" not in sys.modules:
        _preloading = threading.Thread(target=_timeseries, name="planetmill-preload-pymbar", daemon=True)
        _preloading.start()

#: At most this many candidate starts are tried (every N // MAX_ORIGINS-th sample).
MAX_ORIGINS = 100
#: The autocorrelation is summed at least this many lags before its first zero ends the sum.
MIN_LAG = 3
#: Fewer samples than this give no steady estimate (nan).
MIN_SAMPLES = 12
#: The start is looked for in the first half of the series at most, so that at least half is kept.
MAX_START_FRACTION = 0.5


@dataclass(frozen=True)
class SteadyEstimate:
    """A steady-state mean: ``mean`` and its standard error ``sem`` (same unit as the series),
    the first sample kept ``start`` (index) and ``start_s`` (time [s] from the series' start),
    ``g`` the statistical inefficiency [samples] and ``ess`` = kept / g the effective size."""

    mean: float
    sem: float
    start: int
    start_s: float
    g: float
    ess: float
    kept: int

    @staticmethod
    def nan() -> SteadyEstimate:
        return SteadyEstimate(math.nan, math.nan, 0, math.nan, math.nan, math.nan, 0)


def statistical_inefficiency(x: np.ndarray) -> float:
    """g >= 1 of a series (1 for uncorrelated samples); see the module doc."""
    x = np.asarray(x, dtype=float)
    if len(x) < 2 or float(np.std(x)) == 0.0:
        return 1.0
    return float(_timeseries().statistical_inefficiency(x, mintime=MIN_LAG))


def detect_start(x: np.ndarray) -> int:
    """Index of the first steady sample (Chodera 2016), searched in the first
    ``MAX_START_FRACTION`` of the series."""
    x = np.asarray(x, dtype=float)
    n = len(x)
    if n < MIN_SAMPLES or float(np.std(x)) == 0.0:
        return 0
    last = int(n * MAX_START_FRACTION)
    step = max(1, n // MAX_ORIGINS)
    best, best_ess = 0, -1.0
    for t0 in range(0, last + 1, step):
        tail = x[t0:]
        if float(np.std(tail)) == 0.0:
            return t0
        # fast=True: lags grow as they go; enough to rank the starts (the error uses the exact sum).
        g = float(_timeseries().statistical_inefficiency(tail, fast=True, mintime=MIN_LAG))
        ess = len(tail) / g
        if ess > best_ess:
            best, best_ess = t0, ess
    return best


def steady_mean(x: np.ndarray, sample_interval_s: float = 1.0, start: int | None = None) -> SteadyEstimate:
    """Steady mean of ``x`` from ``start`` (None: detected) with its error (module doc)."""
    x = np.asarray(x, dtype=float)
    if len(x) < MIN_SAMPLES or not np.all(np.isfinite(x)):
        return SteadyEstimate.nan()
    t0 = detect_start(x) if start is None else int(start)
    tail = x[t0:]
    g = statistical_inefficiency(tail)
    var = float(np.var(tail, ddof=1)) if len(tail) > 1 else math.nan
    return SteadyEstimate(
        mean=float(tail.mean()),
        sem=math.sqrt(g * var / len(tail)),
        start=t0,
        start_s=t0 * sample_interval_s,
        g=g,
        ess=len(tail) / g,
        kept=len(tail),
    )


def whole_mean_sem(x: np.ndarray) -> float:
    """Standard error of the plain mean of the whole series (start-up included), sqrt(g var / N)
    with g of the whole series: the error of a run's time average such as ``power_w``."""
    x = np.asarray(x, dtype=float)
    if len(x) < MIN_SAMPLES or not np.all(np.isfinite(x)):
        return math.nan
    return math.sqrt(statistical_inefficiency(x) * float(np.var(x, ddof=1)) / len(x))


#: The steady observables of a run: name -> (series, kind, scale). 'rate': the series is
#: cumulative [J] and the observable its rate [W]; 'level': the series itself, per ball.
OBSERVED_SERIES = {
    "power": ("wall_work", "rate"),
    "friction_power": ("friction", "rate"),
    "kinetic_per_ball": ("kinetic", "level"),
    "kinetic_rel_per_ball": ("kinetic_rel", "level"),
}


def samples(series: Mapping[str, np.ndarray], name: str, kind: str, n_balls: int) -> tuple[np.ndarray, float]:
    t = np.asarray(series["time"], dtype=float)
    y = np.asarray(series[name], dtype=float)
    if len(t) < 3:
        return np.array([]), math.nan
    dt = float(np.median(np.diff(t)))
    # A run's closing sample may follow the last regular one by a sliver of a step: its rate
    # would be a spike of no weight in time. The samples stay on the regular grid.
    keep = np.concatenate([[True], np.diff(t) > 0.5 * dt])
    t, y = t[keep], y[keep]
    if kind == "rate":
        return np.diff(y) / np.diff(t), dt
    # Levels are sampled at t_0..t_N; drop t_0 so a level and a rate of one run align sample for sample.
    return y[1:] / n_balls, dt


def steady_observables(series: Mapping[str, np.ndarray], n_balls: int) -> dict[str, SteadyEstimate]:
    """Steady estimates of ``OBSERVED_SERIES`` from one run's series, all from one start: the
    latest of the starts detected on each (every observable steady)."""
    per = {k: samples(series, name, kind, n_balls) for k, (name, kind) in OBSERVED_SERIES.items()}
    if any(len(x) < MIN_SAMPLES or not np.all(np.isfinite(x)) for x, _ in per.values()):
        return {k: SteadyEstimate.nan() for k in per}
    start = max(detect_start(x) for x, _ in per.values())
    return {k: steady_mean(x, dt, start) for k, (x, dt) in per.items()}


def summary_fields(series: Mapping[str, np.ndarray], n_balls: int) -> dict[str, Any]:
    """The steady keys of a run's summary (``simulate.summarize``), see docs/model.md."""
    est = steady_observables(series, n_balls)
    power_samples, _ = samples(series, "wall_work", "rate", n_balls)
    p = est["power"]
    return {
        "power_mean_sem_w": whole_mean_sem(power_samples),
        "power_steady_w": p.mean,
        "power_steady_sem_w": p.sem,
        "power_steady_ess": p.ess,
        "steady_start_s": p.start_s,
        "friction_power_steady_w": est["friction_power"].mean,
        "friction_power_steady_sem_w": est["friction_power"].sem,
        "kinetic_per_ball_steady_j": est["kinetic_per_ball"].mean,
        "kinetic_per_ball_steady_sem_j": est["kinetic_per_ball"].sem,
        "kinetic_rel_per_ball_steady_j": est["kinetic_rel_per_ball"].mean,
        "kinetic_rel_per_ball_steady_sem_j": est["kinetic_rel_per_ball"].sem,
    }


__all__ = [
    "SteadyEstimate",
    "detect_start",
    "samples",
    "statistical_inefficiency",
    "steady_mean",
    "steady_observables",
    "summary_fields",
    "whole_mean_sem",
]
