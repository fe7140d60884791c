"""Steady-state means and their errors (planetmill.steady) on series whose answers are known:
AR(1) series x_i = phi x_(i-1) + e_i have statistical inefficiency g = (1 + phi) / (1 - phi)
exactly, and a start-up transient added to them must be cut off."""

import math

import numpy as np
import pytest
from planetmill import MillConfig, simulate
from planetmill.steady import detect_start, statistical_inefficiency, steady_mean, steady_observables


def ar1(n, phi, rng):
    e = rng.standard_normal(n)
    x = np.empty(n)
    x[0] = e[0] / math.sqrt(1 - phi**2)
    for i in range(1, n):
        x[i] = phi * x[i - 1] + e[i]
    return x


@pytest.mark.parametrize("phi", [0.0, 0.5, 0.8])
def test_statistical_inefficiency_of_ar1_is_its_closed_form(phi):
    rng = np.random.default_rng(7)
    g_true = (1 + phi) / (1 - phi)
    gs = [statistical_inefficiency(ar1(4000, phi, rng)) for _ in range(40)]
    # The truncated sum is biased low by a few percent at most; 40 series of 4000 samples pin the mean.
    assert np.mean(gs) == pytest.approx(g_true, rel=0.1)


def test_error_of_a_correlated_mean_covers_the_truth():
    """sem = sqrt(g var / N): over 200 AR(1) series (phi = 0.8) the spread of the means equals
    the mean sem, and about 95 % of the 1.96-sem intervals hold the true mean 0."""
    rng = np.random.default_rng(3)
    est = [steady_mean(ar1(2000, 0.8, rng), start=0) for _ in range(200)]
    means = np.array([e.mean for e in est])
    sems = np.array([e.sem for e in est])
    # sd of the mean of an AR(1): sqrt(g var / N) with var = 1 / (1 - phi^2), g = 9.
    exact = math.sqrt(9 / (1 - 0.64) / 2000)
    assert np.mean(sems) == pytest.approx(exact, rel=0.1)
    assert np.std(means) == pytest.approx(exact, rel=0.15)
    assert 0.88 <= np.mean(np.abs(means) < 1.96 * sems) <= 0.99
    assert all(e.ess == pytest.approx(e.kept / e.g) for e in est)


def test_a_start_up_transient_is_cut_off():
    """A transient 6 sd high decaying with 40 samples on an AR(1) with tau ~ 4.5: the start is
    found past 1.5 decay times (the transient below 1.4 sd there) and well before the end, the
    steady mean is unbiased within its error (the bias left, 6 * 40 e^(-t0/40) / N, is a
    fraction of the sem), where the plain mean is off by its known bias, 6 * 40 / N = 1.8 sem."""
    rng = np.random.default_rng(11)
    n, decay = 2000, 40.0
    starts, zs, plain = [], [], []
    for _ in range(50):
        x = ar1(n, 0.8, rng) * math.sqrt(1 - 0.64)  # unit variance
        x = x + 6.0 * np.exp(-np.arange(n) / decay)
        e = steady_mean(x, sample_interval_s=1e-3)
        starts.append(e.start)
        zs.append(e.mean / e.sem)
        plain.append(x.mean() / e.sem)
        assert e.start_s == pytest.approx(e.start * 1e-3)
    assert np.median(starts) > 1.5 * decay
    assert np.median(starts) < n / 4
    assert abs(np.mean(zs)) < 1.0
    bias_in_sems = 6.0 * decay / n / math.sqrt(9 / n)
    assert np.mean(plain) == pytest.approx(bias_in_sems, abs=0.5)


def test_white_noise_keeps_nearly_everything():
    rng = np.random.default_rng(5)
    starts = [detect_start(rng.standard_normal(1000)) for _ in range(30)]
    assert np.median(starts) < 100


def test_short_or_constant_series():
    assert math.isnan(steady_mean(np.ones(5)).mean)
    e = steady_mean(np.full(100, 2.5))
    assert e.mean == 2.5 and e.sem == 0.0 and e.start == 0


def test_summary_steady_keys_of_a_run(tiny):
    """The summary's steady values are those of steady_observables on its own series, the
    paper's power has both names, and power_sem_w is the error of power_w."""
    r = simulate(tiny.with_(speed_rpm=400.0), seconds=0.06)
    s = r.summary
    assert s["power_mean_w"] == s["power_w"]
    assert s["power_sem_w"] == s["power_mean_sem_w"] > 0
    est = steady_observables(r.series, 15)
    assert s["power_steady_w"] == est["power"].mean
    assert s["power_steady_sem_w"] == est["power"].sem > 0
    assert s["steady_start_s"] == est["power"].start_s
    assert 0 < s["power_steady_ess"] <= len(r.series["time"]) - 1
    # The steady power is the wall work after the start over its time (a telescoping sum).
    # (The run's closing sample, a sliver of a step after the last regular one, is not used.)
    t, w = r.series["time"], r.series["wall_work"]
    last = len(t) - 2 if t[-1] - t[-2] < 0.5 * (t[1] - t[0]) else len(t) - 1
    i = est["power"].start
    assert s["power_steady_w"] == pytest.approx((w[last] - w[i]) / (t[last] - t[i]), rel=1e-9)
    k = r.series["kinetic"][1 : last + 1][i:] / 15
    assert s["kinetic_per_ball_steady_j"] == pytest.approx(k.mean())
    for key in ("friction_power_steady_w", "kinetic_rel_per_ball_steady_j"):
        assert math.isfinite(s[key]) and s[key] > 0


def test_a_run_too_short_for_a_steady_state_says_nan():
    s = simulate(MillConfig(settle_seconds=0.02), seconds=0.005).summary
    assert math.isnan(s["power_steady_w"]) and math.isnan(s["power_sem_w"])
    assert math.isfinite(s["power_w"])
