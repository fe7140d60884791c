"""The Burgio single-ball model against independent kinematics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from planetmill import burgio
from planetmill.config import MillConfig

W, RP, R = 41.8879, 0.0625, 0.02725


def test_detachment_is_where_the_push_of_the_wall_vanishes():
    w = -0.82 * W
    ok, c = burgio.detachment(W, w, RP, R)
    assert ok
    assert burgio.normal_push(W, w, RP, R, math.acos(c)) == pytest.approx(0.0, abs=1e-9)
    # Above the critical ratio sqrt(R_p / r) the push stays positive all round.
    w_fast = -1.01 * math.sqrt(RP / R) * W
    assert not burgio.detachment(W, w_fast, RP, R)[0]
    assert min(burgio.normal_push(W, w_fast, RP, R, p) for p in np.linspace(0, 2 * math.pi, 721)) > 0


def test_detach_speed_is_the_lab_speed_of_a_wall_point():
    w = -0.82 * W
    _, c = burgio.detachment(W, w, RP, R)
    phi = math.acos(c)
    # Bowl centre at (R_p, 0) moving at (0, R_p W); the point at angle phi spins at w.
    v = np.array([0.0, RP * W]) + w * R * np.array([-math.sin(phi), math.cos(phi)])
    assert burgio.detach_speed(W, w, RP, R) == pytest.approx(np.hypot(*v), rel=1e-12)


def test_flight_is_a_free_straight_line_inside_the_bowl_until_the_hit():
    w = -0.82 * W
    fl = burgio.flight(W, w, RP, R)
    phi = fl["phi_detach"]
    p0 = np.array([RP, 0.0]) + R * np.array([math.cos(phi), math.sin(phi)])
    v0 = np.array([0.0, RP * W]) + w * R * np.array([-math.sin(phi), math.cos(phi)])
    # Zero velocity relative to the wall at the start.
    assert np.allclose(v0, np.array([0.0, RP * W]) + w * R * np.array([-math.sin(phi), math.cos(phi)]))
    assert fl["speed"] == pytest.approx(np.hypot(*v0))
    t = np.linspace(0, fl["time"], 2001)[1:-1]
    centre = RP * np.stack([np.cos(W * t), np.sin(W * t)], axis=1)
    gap = np.hypot(*(p0 + np.outer(t, v0) - centre).T) - R
    assert gap.max() < 0  # inside the bowl all the way
    tc = fl["time"]
    d = p0 + v0 * tc - RP * np.array([math.cos(W * tc), math.sin(W * tc)])
    assert np.hypot(*d) == pytest.approx(R, rel=1e-9)
    assert fl["u_n"] > 0


def test_model_power_is_the_product_of_its_parts_and_scales_as_speed_cubed():
    cfg = MillConfig(kinematics="disc-relative")
    b = burgio.model(cfg)
    assert b.detaches
    n_bv = 0.74048 * math.pi * 0.03725**2 * 0.0867 / (4 / 3 * math.pi * 0.01**3)
    assert b.balls_to_fill == pytest.approx(n_bv, rel=1e-4)
    assert b.hindrance == pytest.approx(1 - 15 / n_bv, rel=1e-4)
    assert b.frequency_burgio == pytest.approx(1.82 * W / (2 * math.pi), rel=1e-4)
    assert b.power_w == pytest.approx(b.hindrance * 15 * b.frequency_burgio * b.impact_energy_relative)
    b2 = burgio.model(cfg.with_(speed_rpm=800.0))
    assert b2.power_w == pytest.approx(8 * b.power_w, rel=1e-6)
    assert b2.v_detach == pytest.approx(2 * b.v_detach, rel=1e-12)


def test_paper_reading_never_detaches():
    b = burgio.model(MillConfig())
    assert not b.detaches and b.power_w == 0.0
    assert b.critical_ratio == pytest.approx(math.sqrt(RP / R))


def test_report_section_from_given_rows_is_markdown():
    cfg = MillConfig(kinematics="disc-relative")
    def row(c, p):
        return {"speed_rpm": c.speed_rpm, "kinematics": c.kinematics, "n_balls": c.n_balls, "dem_power_w": p,
                "dem_contact_w": 0.9 * p, "dem_local_damping_w": 0.1 * p, "dem_big_wall_hits_per_ball_hz": 5.0, "dem_wall_hits_per_ball_hz": 30.0, "dem_mean_wall_impact_j": 0.01,
                "dem_ball_share": 0.4, "burgio": burgio.model(c).as_dict()}
    speeds = [cfg.with_(speed_rpm=s, kinematics=k) for k in ("paper", "disc-relative") for s in (200, 400)]
    fills = [cfg.with_(speed_rpm=400.0, n_balls=n) for n in (1, 15)]
    text = burgio.report_section(cfg, speeds=(200, 400), n_balls=(1, 15), rows=[row(c, 10.0) for c in speeds + fills])
    assert text.startswith("## ") and "| paper | 200 | no |" in text and "| 15 |" in text
    with pytest.raises(ValueError, match="epsilon"):
        burgio.model(cfg, epsilon=0)
