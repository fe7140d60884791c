"""The LIGGGHTS data sets shipped for the loop's test on data from an independent code
(tests/data/, issue 12): they load as measured data and say how they were made."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from planetmill.measured import load_measured

DATA = Path(__file__).resolve().parents[1] / "data"
FILES = {"liggghts_no_effect.csv": False, "liggghts_rolling_cdt.csv": True}


@pytest.mark.parametrize("name, rolling", FILES.items())
def test_peer_csv_loads_with_the_documented_columns(name, rolling):
    m = load_measured(DATA / name)
    assert m.speeds.tolist() == [200.0, 300.0, 400.0, 500.0]
    assert m.observables == ["power_w", "kinetic_per_ball_j", "kinetic_rel_per_ball_j"]
    power, sd = m.columns["power_w"], m.power_sd
    assert sd is not None and np.all(sd > 0) and np.all(sd < 0.25 * power)
    # The draw of a planetary mill rises with the disc speed, and so does the balls' energy.
    assert np.all(np.diff(power) > 0) and np.all(np.diff(m.columns["kinetic_per_ball_j"]) > 0)
    # The energy relative to the bowl is a part of the lab energy's scale, not more than it.
    assert np.all(m.columns["kinetic_rel_per_ball_j"] < m.columns["kinetic_per_ball_j"])


@pytest.mark.parametrize("name, rolling", FILES.items())
def test_peer_csv_says_how_it_was_made(name, rolling):
    comments = "\n".join(line for line in (DATA / name).read_text().splitlines() if line.startswith("#"))
    for needle in ("LIGGGHTS-PUBLIC 3.8.0", "benches/liggghts_peer.py", "dt = 2.5e-07 s", "MSER-5", "power_sd_w = standard error",
                   "viscous_normal=0.3", "dashpot_mode=2", "local_damping=0.0", "limitForce off"):
        assert needle in comments, needle
    for speed in (200, 300, 400, 500):
        assert f"{speed} r/min: window" in comments and "truncation" in comments
    assert ("rolling_friction cdt" in comments and "coefficientRollingFriction 0.05" in comments) == rolling
