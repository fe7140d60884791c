"""Calibration of V = V_dn = V_ds to measured power, and the paper's shipped data."""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from planetmill import DataError, MillConfig, paper
from planetmill.calibrate import (
    PowerCurve,
    calibrate,
    calibrate_global,
    calibrate_speed,
    grid_configs,
    sensitivity,
    steady_power,
)
from planetmill.exceptions import ConfigError
from planetmill.paper import MeasuredPower
from planetmill.sweep import run_sweep

REPO = Path(__file__).resolve().parents[2]


def u(v):
    return 1.0 / (1.0 + np.asarray(v, dtype=float) / 0.1)


def basis_curve(v):
    """A decreasing curve inside the fit's basis: P = 30 + 50 u + 20 u^2 [W]."""
    return 30.0 + 50.0 * u(v) + 20.0 * u(v) ** 2


GRID = np.array([0.0, 0.05, 0.1, 0.2, 0.3, 0.6, 1.2])


# -- the shipped data -----------------------------------------------------------------------------


def test_shipped_data_are_the_papers():
    assert [(m.speed_rpm, m.power_w) for m in paper.load_measured_power()] == [
        (200, 81.4), (300, 114), (400, 152), (500, 204)]
    t = paper.load_model_table()
    assert [(r.viscous_normal, r.model_power_w, r.friction_fraction) for r in t] == [
        (0, 81.6, 0.057), (0.3, 102, 0.11), (0.6, 147, 0.11), (1.2, 264, 0.13)]
    assert t[0].friction_power_w == pytest.approx(0.057 * 81.6)
    d = paper.load_power_by_duration()
    assert [(r.duration_min, r.power_w, r.power_sd_w) for r in d] == [(3, 151, 6), (5, 152, 7), (8, 153, 9)]
    assert paper.measurement_sd_w(400) == 9 and paper.measurement_sd_w(200) is None


@pytest.mark.parametrize(
    "text, match",
    [
        ("speed_rpm,power_w\n200,81.4\n300,abc\n", r"line 3, column 'power_w': 'abc'"),
        ("# comment\nspeed_rpm,watts\n200,81\n", r"line 2: missing column 'power_w'"),
        ("speed_rpm,power_w\n200,81.4,7\n", r"line 2: 3 values, the header has 2"),
        ("speed_rpm,power_w\n200,nan\n", r"line 2, column 'power_w': 'nan' is not a finite number"),
        ("speed_rpm,power_w\n200,-3\n", r"column 'power_w': -3.0 must be > 0"),
        ("speed_rpm,power_w\n200,80\n200,81\n", r"speed 200 appears more than once"),
        ("speed_rpm,power_w\n", r"no data rows"),
    ],
)
def test_malformed_measured_csv_names_file_row_and_column(tmp_path, text, match):
    p = tmp_path / "mine.csv"
    p.write_text(text)
    with pytest.raises(DataError, match=match) as e:
        paper.load_measured_power(p)
    assert "mine.csv" in str(e.value)


def test_missing_file_is_a_data_error(tmp_path):
    with pytest.raises(DataError, match="not found"):
        paper.load_measured_power(tmp_path / "nope.csv")


def test_user_csv_with_optional_sd(tmp_path):
    p = tmp_path / "m.csv"
    p.write_text("speed_rpm,power_w,power_sd_w\n300,100,4\n100,50,\n")
    got = paper.load_measured_power(p)
    assert got == [MeasuredPower(100, 50, None), MeasuredPower(300, 100, 4)]


# -- the smooth curve and the root finder ---------------------------------------------------------


def test_three_point_curve_passes_through_its_points_with_their_errors():
    v = np.array([0.0, 0.3, 0.6])
    p = np.array([95.0, 54.0, 48.0])
    sem = np.array([3.0, 2.0, 1.5])
    c = PowerCurve.fit(400, v, p, sem)
    np.testing.assert_allclose(c(v), p, rtol=1e-10)
    # With as many parameters as points the fit interpolates: its error at a point is that point's SEM.
    np.testing.assert_allclose(c.sigma(v), sem, rtol=1e-8)
    assert c.birge == 1.0 and math.isnan(c.chi2_dof)


def test_root_and_its_uncertainty_on_a_curve_in_the_basis():
    sem = np.full(GRID.size, 0.5)
    c = PowerCurve.fit(300, GRID, basis_curve(GRID), sem)
    assert c.chi2_dof == pytest.approx(0.0, abs=1e-16)
    cal = calibrate_speed(c, measured_w=float(basis_curve(0.15)))
    assert cal.status == "root" and cal.reachable
    assert cal.viscous == pytest.approx(0.15, abs=1e-9)
    # sigma_V = sigma_P / |dP/dV|, dP/dV = (50 + 40 u) du/dV, du/dV = -u^2 / 0.1.
    uu = float(u(0.15))
    slope = (50 + 40 * uu) * (-(uu**2) / 0.1)
    assert c.derivative(0.15) == pytest.approx(slope, rel=1e-10)
    assert cal.viscous_err == pytest.approx(c.sigma(0.15) / abs(slope), rel=1e-10)
    # The measurement's own SD adds in quadrature.
    cal2 = calibrate_speed(c, float(basis_curve(0.15)), target_sd_w=2.0)
    assert cal2.viscous_err == pytest.approx(math.hypot(c.sigma(0.15), 2.0) / abs(slope), rel=1e-10)


def test_noisy_curve_outside_the_basis_recovers_v_within_its_uncertainty():
    rng = np.random.default_rng(3)
    truth = lambda v: 40.0 + 60.0 * np.exp(-np.asarray(v) / 0.12)
    sem = np.full(GRID.size, 1.0)
    c = PowerCurve.fit(400, GRID, truth(GRID) + rng.normal(0.0, 1.0, GRID.size), sem)
    for v_true in (0.05, 0.15, 0.25):
        cal = calibrate_speed(c, float(truth(v_true)))
        assert cal.status == "root"
        assert abs(cal.viscous - v_true) < 2.5 * cal.viscous_err, (v_true, cal)


def test_mechanical_loss_lowers_the_target():
    c = PowerCurve.fit(300, GRID, basis_curve(GRID), np.full(GRID.size, 0.5))
    measured = float(basis_curve(0.2)) / 0.9
    cal = calibrate_speed(c, measured, mechanical_loss=0.10)
    assert cal.target_w == pytest.approx(measured * 0.9)
    assert cal.viscous == pytest.approx(0.2, abs=1e-9)
    with pytest.raises(ConfigError, match="mechanical_loss"):
        calibrate_speed(c, measured, mechanical_loss=1.0)


def test_unreachable_targets_say_so_and_give_the_closest_bound():
    c = PowerCurve.fit(200, GRID, basis_curve(GRID), np.full(GRID.size, 0.5))
    p0, p_end = float(basis_curve(0.0)), float(basis_curve(1.2))
    above = calibrate_speed(c, 120.0)
    assert above.status == "above_range" and not above.reachable
    assert above.viscous == pytest.approx(0.0, abs=1e-6)
    assert math.isnan(above.viscous_err)
    assert above.power_w == pytest.approx(p0, rel=1e-6)
    assert above.relative_error_pct == pytest.approx(100 * (p0 - 120.0) / 120.0, rel=1e-5)
    below = calibrate_speed(c, 10.0)
    assert below.status == "below_range" and below.viscous == pytest.approx(1.2, abs=1e-6)
    assert below.power_w == pytest.approx(p_end, rel=1e-6)


def test_global_v_matches_the_closed_form_optimum():
    # Same curve, two targets: d/dV sum ((P - t)/t)^2 = 0 gives P* = sum(1/t) / sum(1/t^2).
    c = PowerCurve.fit(300, GRID, basis_curve(GRID), np.full(GRID.size, 0.5))
    t1, t2 = float(basis_curve(0.1)), float(basis_curve(0.3))
    p_star = (1 / t1 + 1 / t2) / (1 / t1**2 + 1 / t2**2)
    v_star = calibrate_speed(c, p_star).viscous
    g = calibrate_global([c, c], [t1, t2])
    assert not g.on_bound
    assert g.viscous == pytest.approx(v_star, abs=1e-6)
    assert math.isfinite(g.viscous_err) and g.viscous_err > 0
    assert g.per_speed[0]["relative_error_pct"] == pytest.approx(100 * (p_star - t1) / t1, rel=1e-4)


def test_global_v_on_a_bound_has_no_error_bar():
    c = PowerCurve.fit(300, GRID, basis_curve(GRID), np.full(GRID.size, 0.5))
    g = calibrate_global([c, c], [200.0, 300.0])  # both above the curve: V = 0 is best
    assert g.on_bound and g.viscous == pytest.approx(0.0, abs=1e-6) and math.isnan(g.viscous_err)


def test_grid_configs_and_bad_grids():
    cfgs = grid_configs(MillConfig(), [200, 300], [0.0, 0.5])
    assert [(c.speed_rpm, c.viscous_normal, c.viscous_shear) for c in cfgs] == [
        (200, 0, 0), (200, 0.5, 0.5), (300, 0, 0), (300, 0.5, 0.5)]
    with pytest.raises(ConfigError, match="viscous grid"):
        grid_configs(MillConfig(), [200], [0.3, 0.3])
    with pytest.raises(ConfigError, match="viscous grid"):
        grid_configs(MillConfig(), [200], [-0.1, 0.3])


# -- synthetic 'measured' power from planetmill itself ------------------------------------------


def test_calibration_recovers_the_v_that_made_synthetic_measurements():
    """'Measured' power: planetmill at V = 0.1 and 500 r/min with another ball placement (seed),
    its own block-average SEM as the measurement error; the calibration on a grid that does not
    contain 0.1 must find it within its uncertainty (2.5 sigma: the noise of both the
    'measurement' and the grid runs is real simulation noise)."""
    base = MillConfig(settle_seconds=0.1)
    seconds = 0.5
    truth = run_sweep([base.with_(speed_rpm=500.0, viscous_normal=0.1, viscous_shear=0.1, seed=2)], seconds,
                      workers=1, progress=False)[0]
    p, sem = steady_power(truth.series, truth.summary)
    measured = [MeasuredPower(500.0, p, sem)]
    res = calibrate(measured, base, seconds=seconds, viscous_grid=(0.0, 0.05, 0.15, 0.3, 0.6), use_measured_sd=True,
                    progress=False)
    cal = res.per_speed[0.0][500.0]
    assert cal.status == "root", cal
    assert abs(cal.viscous - 0.1) < 2.5 * cal.viscous_err, cal
    assert cal.viscous_err < 0.05  # an informative fit, not an error bar that accepts anything
    # Without the measurement's error the uncertainty is the curve's alone, and smaller.
    assert calibrate_speed(res.curves[500.0], p).viscous_err < cal.viscous_err


def test_example_script_runs_on_short_settings(tmp_path):
    csv = tmp_path / "mine.csv"
    csv.write_text("speed_rpm,power_w\n300,40\n400,60\n")
    out = subprocess.run(
        [sys.executable, str(REPO / "examples" / "calibrate_to_my_data.py"), "--csv", str(csv), "--seconds", "0.03",
         "--settle", "0.02", "--grid", "0", "0.3", "0.6", "--workers", "2"],
        capture_output=True, text=True, timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert "300" in out.stdout and "global" in out.stdout


def test_sensitivity_runs_each_v_in_order():
    pts = sensitivity(MillConfig(settle_seconds=0.02), 400.0, (0.6, 0.0), seconds=0.03, sample_interval=5e-4,
                      progress=False)
    assert [p.viscous for p in pts] == [0.6, 0.0]
    for p in pts:
        cfg = p.record.config
        assert (cfg.speed_rpm, cfg.viscous_normal, cfg.viscous_shear, cfg.local_damping) == (400.0, p.viscous, p.viscous, 0.4)
        assert (p.power_w, p.power_sem_w) == steady_power(p.record.series, p.record.summary)


@pytest.mark.slow
def test_sensitivity_power_falls_with_viscous_damping():
    """Measured on this kernel: ~95 W at V = 0 and ~48 W at V = 0.6 (400 r/min, L_d = 0.4)."""
    pts = sensitivity(MillConfig(), 400.0, (0.0, 0.3, 0.6), seconds=2.0, progress=False)
    p = [x.power_w for x in pts]
    e = [x.power_sem_w for x in pts]
    assert p[0] - p[1] > 3 * math.hypot(e[0], e[1])
    assert p[0] - p[2] > 3 * math.hypot(e[0], e[2])


def test_curve_is_monotone_where_noise_makes_a_hump():
    """Issue 12 item 6: a 500 r/min grid whose V = 0.05 point lies 10 W above its V = 0 point
    (noise on a falling truth). An unconstrained cubic in the basis rises there, and a root
    finder would read the hump as a V; the fitted curve falls everywhere on the range, so each
    target has at most one V."""
    from planetmill.fitting import weighted_least_squares

    truth = 40.0 + 130.0 * np.exp(-GRID / 0.1)
    p = truth.copy()
    p[1] = truth[0] + 10.0
    sem = np.full(GRID.size, 3.0)
    c = PowerCurve.fit(500, GRID, p, sem)
    assert c.monotone == "decreasing"
    dense = np.linspace(0.0, 1.2, 2001)
    assert np.all(np.diff(c(dense)) <= 1e-9)
    assert np.all(c.derivative(dense) <= 1e-9)
    # The premise: without the constraint the same basis makes the hump.
    from planetmill.calibrate import _basis

    free = weighted_least_squares(_basis(GRID, 3, c.scale, 1.2), p, sem)
    assert np.any(np.diff(_basis(dense, 3, c.scale, 1.2) @ free.coef) > 1e-6)
    # One crossing per target: above the curve's top there is no root, not a hump's V.
    top = c(0.0)
    assert calibrate_speed(c, top + 1.0).status == "above_range"
    cal = calibrate_speed(c, float(c(0.3)))
    assert cal.status == "root" and cal.viscous == pytest.approx(0.3, abs=1e-6)


def test_rising_points_give_a_rising_curve():
    rising = 200.0 - basis_curve(GRID)  # in the basis, rising in V
    c = PowerCurve.fit(300, GRID, rising, np.full(GRID.size, 0.5))
    assert c.monotone == "increasing"
    assert np.all(np.diff(c(np.linspace(0, 1.2, 200))) >= -1e-9)
    np.testing.assert_allclose(c(GRID), rising, rtol=1e-8)
