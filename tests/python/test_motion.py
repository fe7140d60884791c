"""Motion regime from ball paths (synthetic paths with a known answer), bowl-frame velocities,
Fig. 9 and the GIF."""

from __future__ import annotations

import math

import numpy as np
import pytest
from planetmill import _core, motion
from planetmill.config import MillConfig
from planetmill.simulate import SimulationResult, simulate

CFG = MillConfig(n_balls=3).resolved()
W = CFG.speed_rpm * 2 * math.pi / 60
FIELD = W * (1 + CFG.speed_ratio)  # paper reading: w = -1.82 W
T = np.linspace(0.0, 0.1, 101)
RHO = CFG.bowl_radius - CFG.ball_radius


def fake(pos, vel=None):
    series = {"time": T, "positions_bowl": pos, "velocities": np.zeros_like(pos) if vel is None else vel}
    return SimulationResult(config=CFG, series=series, summary={})


def on_wall(rate):
    """Three balls on the wall at mid height, turning at ``rate`` about the bowl axis."""
    a = rate * T[:, None] + np.array([0.0, 2.1, 4.2])[None, :]
    z = np.full_like(a, 0.04)
    return np.stack([RHO * np.cos(a), RHO * np.sin(a), z], axis=-1)


def test_balls_held_by_the_wall_roll_with_it():
    r = motion.classify(fake(on_wall(0.0)))
    assert r.regime == "rolling with the wall"
    assert r.carry == pytest.approx(1.0)
    assert r.wall_share == 1.0 and r.flight_share == 0.0
    assert r.field_rate == pytest.approx(FIELD)


def test_balls_left_behind_by_the_wall_cascade():
    r = motion.classify(fake(on_wall(FIELD)))
    assert r.regime == "cascading"
    assert r.carry == pytest.approx(0.0, abs=1e-9)


def test_balls_crossing_the_bowl_cataract():
    pos = on_wall(0.0)
    # Ball 0 crosses the bowl along a diameter, away from the others, for 10 of 101 samples.
    x = np.linspace(RHO, -RHO, 12)[1:-1]  # 22.3, 17.3, 12.4, 7.4, 2.5 mm and back
    pos[40:50, 0] = np.stack([x, np.zeros(10), np.full(10, 0.04)], axis=-1)
    pos[40:50, 1:, 2] = 0.07  # the others out of its way
    flight = motion.free_flight(pos, CFG)
    assert flight[:, 0].sum() == 6  # 22.3 and 17.3 mm are within a radius of the wall position (27.25 mm)
    assert motion.classify(fake(pos)).regime == "rolling with the wall"  # 6 / 303 < 2 % of ball-time
    pos[70:80] = pos[40:50]  # a second crossing
    r = motion.classify(fake(pos))
    assert r.regime == "cataracting"
    assert r.flight_share == pytest.approx(12 / (101 * 3))


def test_touching_balls_are_not_in_flight():
    pos = np.zeros((1, 3, 3))
    pos[0, :, 2] = 0.04
    pos[0, 1, 0] = 2 * CFG.ball_radius  # touches ball 0
    pos[0, 2] = [-RHO, 0, 0.04]  # on the wall
    assert not motion.free_flight(pos, CFG).any()
    # Ball 0 at the axis, 27 mm from the wall and clear of ball 1: in flight.
    pos[0, 1, 0] = 2.2 * CFG.ball_radius
    assert motion.free_flight(pos, CFG)[0, 0]


def test_bowl_velocity_of_a_ball_fixed_in_the_bowl_is_zero():
    pos = on_wall(0.0)
    m = _core.bowl_motion(CFG.core_dict(), T)
    c, s = np.cos(m["angle"])[:, None], np.sin(m["angle"])[:, None]
    rx, ry = c * pos[..., 0] - s * pos[..., 1], s * pos[..., 0] + c * pos[..., 1]
    vel = np.stack([m["velocity_x"][:, None] - m["spin"][:, None] * ry, m["velocity_y"][:, None] + m["spin"][:, None] * rx, np.zeros_like(rx)], -1)
    assert np.abs(motion.bowl_velocities(fake(pos, vel))).max() < 1e-12
    assert np.abs(vel).max() > 1.0


def test_figure_and_gif_from_a_recorded_run(tmp_path):
    from PIL import Image

    res = simulate(MillConfig(settle_seconds=0.02), seconds=0.02, sample_interval=1e-3, record_balls=True)
    png = tmp_path / "fig9.png"
    motion.plot_velocity_distribution([res, res], str(png), frame="bowl")
    assert png.stat().st_size > 10_000
    gif = tmp_path / "balls.gif"
    n = motion.animate(res, str(gif), max_frames=10)
    assert n == 10
    with Image.open(gif) as im:
        assert im.n_frames == 10
    with pytest.raises(ValueError, match="frame"):
        motion.plot_velocity_distribution([res], str(png), frame="disc")
    plain = simulate(MillConfig(settle_seconds=0.02), seconds=0.005)
    with pytest.raises(Exception, match="record_balls"):
        motion.classify(plain)
