"""Fits against speed, the power split and the time series of planetmill.analysis."""

import numpy as np
import pytest
from planetmill import MillConfig, simulate
from planetmill.analysis import SPLIT_TERMS, block_powers, linear_fit, power_law_fit, power_split, running_power


def test_power_law_recovers_a_known_exponent_exactly():
    n = np.array([200.0, 300.0, 400.0, 500.0])
    f = power_law_fit(n, 3.2e-7 * n**2.3)
    assert f.b == pytest.approx(2.3, abs=1e-12)
    assert f.a == pytest.approx(3.2e-7, rel=1e-10)
    assert f.r2 == pytest.approx(1.0, abs=1e-12)
    assert f.r2_linear == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(f(n), 3.2e-7 * n**2.3, rtol=1e-10)


def test_power_law_recovers_exponent_within_its_error_under_noise():
    rng = np.random.default_rng(7)
    n = np.linspace(150.0, 600.0, 12)
    y = 2e-6 * n**1.7 * np.exp(rng.normal(0.0, 0.05, n.size))
    f = power_law_fit(n, y)
    assert abs(f.b - 1.7) < 3 * f.b_err
    assert 0.9 < f.r2 < 1.0


def test_power_law_r2_is_computed_on_logs():
    # log-log points (0,0), (1,2), (2,1) in base e: slope 0.5, intercept 0.5, R^2 = 0.25 by hand.
    x = np.exp([0.0, 1.0, 2.0])
    y = np.exp([0.0, 2.0, 1.0])
    f = power_law_fit(x, y)
    assert f.b == pytest.approx(0.5)
    assert f.a == pytest.approx(np.exp(0.5))
    assert f.r2 == pytest.approx(0.25)


def test_linear_fit_by_hand():
    f = linear_fit([0.0, 1.0, 2.0], [0.0, 2.0, 1.0])
    assert (f.slope, f.intercept) == pytest.approx((0.5, 0.5))
    assert f.r2 == pytest.approx(0.25)
    g = linear_fit([200, 300, 400, 500], [81.4, 114, 152, 204])
    # Normal equations by hand: Sxx = 50000, Sxy = 20290 -> slope 0.4058.
    assert g.slope == pytest.approx(20290 / 50000)
    assert g.intercept == pytest.approx(137.85 - 0.4058 * 350)


@pytest.mark.parametrize(
    "x, y, msg",
    [([1.0], [1.0], "at least 2"), ([1.0, 2.0], [1.0], "same length"), ([1.0, 1.0], [1.0, 2.0], "distinct"),
     ([1.0, float("nan")], [1.0, 2.0], "finite")],
)
def test_fits_refuse_bad_input(x, y, msg):
    with pytest.raises(ValueError, match=msg):
        linear_fit(x, y)


def test_power_law_refuses_non_positive_values():
    with pytest.raises(ValueError, match="x > 0 and y > 0"):
        power_law_fit([1.0, 2.0], [1.0, 0.0])


def test_running_and_block_power_of_a_steady_series():
    t = np.linspace(0.0, 2.0, 2001)
    series = {"time": t, "wall_work": 50.0 * t, "friction": 5.0 * t + 0.1 * np.sin(t)}
    tt, p = running_power(series)
    assert tt[0] > 0
    np.testing.assert_allclose(p, 50.0)
    bt, bp = block_powers(series, blocks=10)
    assert len(bt) == 10
    np.testing.assert_allclose(bp, 50.0)
    np.testing.assert_allclose(bt, np.arange(10) * 0.2 + 0.1)


def test_power_split_closes_and_matches_the_stored_energy_of_the_series():
    r = simulate(MillConfig(speed_rpm=300, settle_seconds=0.02, viscous_normal=0.3, viscous_shear=0.3), seconds=0.05)
    s = power_split(r.summary)
    sinks = sum(s[f"{k}_w"] for k in ("friction", "viscous_normal", "viscous_shear", "local_damping", "rolling", "air_drag", "charge_damping"))
    assert s["input_w"] + s["gravity_w"] == pytest.approx(sinks + s["stored_w"] + s["residual_w"], rel=1e-12)
    # 'stored' is the change of kinetic + strain energy per milled time, computed independently here.
    ser = r.series
    t = float(ser["time"][-1])
    stored = (ser["kinetic"][-1] + ser["strain"][-1] - ser["kinetic"][0] - ser["strain"][0]) / t
    assert s["stored_w"] == pytest.approx(stored, rel=1e-3, abs=1e-3 * s["input_w"])
    assert s["friction_fraction"] == pytest.approx(r.summary["friction_fraction"])
    assert s["viscous_normal_w"] > 0 and s["local_damping_w"] > 0


def test_power_split_carries_the_hertz_shear_stiffness_term():
    # Under Hertz–Mindlin the signed shear-stiffness term is one of the split's terms: the
    # split closes with it, and it is the summary's power (ledger term / milled time).
    r = simulate(MillConfig(contact_law="hertz_mindlin", speed_rpm=300, settle_seconds=0.1), seconds=0.02)
    s = power_split(r.summary)
    assert s["shear_stiffness_w"] == r.summary["shear_stiffness_power_w"] != 0.0
    assert s["shear_stiffness_fraction"] == pytest.approx(s["shear_stiffness_w"] / s["input_w"], rel=1e-12)
    sinks = sum(s[f"{k}_w"] for k, _ in SPLIT_TERMS)
    assert s["input_w"] + s["gravity_w"] == pytest.approx(sinks + s["stored_w"] + s["residual_w"], rel=1e-12)
