"""The time-step study's arithmetic (benches/dt_study.py, docs/validation.md): its dt^2 trend,
its hit count from the energy histogram, and its rule, on numbers worked out by hand."""

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

SPEC = importlib.util.spec_from_file_location("dt_study", Path(__file__).parents[2] / "benches" / "dt_study.py")
dt_study = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(dt_study)


def test_the_trend_recovers_a_dt_squared_bias_exactly():
    f = np.array([0.025, 0.1, 0.2, 0.3])
    x = 10.0 - 4.0 * f**2
    b, sb = dt_study.trend_bias(f, x, np.full_like(f, 0.1))
    assert b == pytest.approx(-4.0, rel=1e-12)
    # Weighted least squares with equal errors s: var(b) = s^2 / sum((g - mean g)^2), g = f^2.
    g = f**2
    assert sb == pytest.approx(0.1 / math.sqrt(np.sum((g - g.mean()) ** 2)), rel=1e-12)


def test_hits_count_the_bins_from_the_threshold_decade_up():
    hist = np.zeros(60)
    hist[49] = 7  # [10^-4.1, 10^-4) J: below 1e-4 J
    hist[50] = 3  # [1e-4, 10^-3.9) J
    hist[59] = 2  # the top bin
    stats = {"energy_hist": hist, "energy_hist_min": 1e-9}
    assert dt_study.hits(stats, 1e-4) == 5
    assert dt_study.hits(stats, 1e-9) == 12


def test_the_rule_passes_within_one_percent_or_three_errors_and_not_beyond():
    ref = dt_study.REFERENCE
    for sem, limit in [(0.1, 1.0), (1.0, 3 * math.sqrt(2.0))]:  # 1 % of 100 rules, then 3 SE of the difference
        data = {("c", ref): {"obs": {"power_w": (100.0, sem)}}}
        for value, passes in [(100.0 + limit - 1e-6, True), (100.0 + limit + 1e-6, False), (100.0 - limit - 1e-6, False)]:
            data[("c", 0.3)] = {"obs": {"power_w": (value, sem)}}
            assert dt_study.judge(data, "c", 0.3, "power_w")[-1] is passes, (sem, value)
    # Raw contact counts are shown, never judged.
    data[("c", ref)]["obs"]["ball_wall_contacts_per_s"] = (100.0, 1.0)
    data[("c", 0.3)]["obs"]["ball_wall_contacts_per_s"] = (200.0, 1.0)
    assert dt_study.judge(data, "c", 0.3, "ball_wall_contacts_per_s")[-1] is True
