"""planetmill study: factor mappings, errors, and a tiny end-to-end run."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from planetmill import cli, study
from planetmill.config import MillConfig

BASE = MillConfig(settle_seconds=0.02)


def configs(param, values, speeds=None):
    return study.study_configs(BASE, param, values, speeds)


def test_ball_diameter_same_mass_keeps_the_filling_mass():
    for d, n in [(10.0, 120), (20.0, 15), (25.0, 8)]:  # 15 * (20/d)^3 rounded: 120, 15, 7.68 -> 8
        (_, _, c), = configs("ball-diameter-mass", [d])
        assert c.n_balls == n
        assert c.ball_radius == pytest.approx(d / 2000)
        assert c.ball_kn == pytest.approx(4 * c.ball_radius * study.YOUNG_MODULUS)  # Eq. 5


def test_ball_diameter_same_number_keeps_the_balls():
    (_, _, c), = configs("ball_diameter_number", [16])
    assert c.n_balls == 15 and c.ball_radius == pytest.approx(0.008)
    assert c.ball_ks == pytest.approx(4 * 0.008 * study.YOUNG_MODULUS)


def test_restitution_maps_to_the_damping_ratio_of_that_binary_restitution():
    (_, _, c), = configs("restitution", [0.5])
    beta = c.viscous_normal
    assert math.exp(-math.pi * beta / math.sqrt(1 - beta**2)) == pytest.approx(0.5, rel=1e-12)
    assert c.viscous_shear == beta


def test_restitution_acts_on_the_hertz_mindlin_materials_under_that_law():
    hertz = BASE.with_(contact_law="hertz_mindlin")
    (_, _, c), = study.study_configs(hertz, "restitution", [0.6])
    assert (c.ball_restitution, c.wall_restitution, c.lid_restitution) == (0.6, 0.6, 0.6)
    assert c.viscous_normal == hertz.viscous_normal


def test_other_factors_and_speeds():
    plan = configs("bowl-diameter", [60, 80], speeds=[200, 300])
    assert [(s, v) for s, v, _ in plan] == [(200, 60), (200, 80), (300, 60), (300, 80)]
    assert plan[0][2].bowl_radius == pytest.approx(0.03)
    (_, _, c), = configs("friction", [0.1])
    assert c.ball_friction == c.wall_friction == 0.1
    (_, _, c), = configs("bowl-height", [100])
    assert c.bowl_height == pytest.approx(0.1)
    (_, _, c), = configs("speed-ratio", [2.5])
    assert c.speed_ratio == 2.5


@pytest.mark.parametrize(
    "argv, message",
    [
        (["study", "colour", "1"], "invalid PARAM 'colour'"),
        (["study", "balls", "2.5"], "invalid VALUE '2.5' for balls"),
        (["study", "friction", "x"], "invalid VALUE 'x' for friction"),
        (["study", "restitution", "1.5"], "invalid VALUE '1.5' for restitution"),
        (["study", "speed", "100", "--speed", "200"], "--speed"),
        (["study", "bowl-diameter", "10"], "ball_radius"),
    ],
)
def test_bad_param_or_values_exit_2_naming_them(capsys, argv, message):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_end_to_end_json_and_plots(tmp_path, capsys):
    out = tmp_path / "st"
    rc = cli.main(["study", "balls", "1", "4", "--seconds", "0.02", "--settle", "0.02", "--json", "--out", str(out)])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["param"] == "balls" and [r["n_balls"] for r in doc["rows"]] == [1, 4]
    for r in doc["rows"]:
        assert r["regime"] in ("cascading", "cataracting", "rolling with the wall")
        assert r["specific_power_w_per_kg"] == pytest.approx(r["power_w"] / (r["n_balls"] * 2650 * 4 / 3 * math.pi * 1e-6))
        assert r["collision_frequency_hz"] > 0
    for _, _, _, name in study.PLOTS:
        assert (out / name).stat().st_size > 5_000
    assert json.loads((out / "study.json").read_text())["rows"][1]["n_balls"] == 4


def test_recorded_runs_of_a_speed_study_equal_single_runs_with_ball_paths():
    # Two speeds of one charge settle once in the batch; each run must still equal a run that
    # settled itself, ball paths included (the regime classification reads them).
    from planetmill.simulate import simulate

    cfgs = [BASE.with_(speed_rpm=s) for s in (200.0, 450.0)]
    recorded = study.run_recorded(cfgs, seconds=0.01, sample_interval=2e-3, threads=2)
    for cfg, rec in zip(cfgs, recorded):
        single = simulate(cfg, seconds=0.01, sample_interval=2e-3, record_balls=True)
        assert rec.summary["power_w"] == single.summary["power_w"]
        for name, values in single.series.items():
            np.testing.assert_array_equal(rec.series[name], values, err_msg=name)
        assert rec.series["positions_bowl"].shape == (len(single.series["time"]), 15, 3)


# -- issue 13 item 5: one name per concept, units parsed ----------------------------------------


@pytest.mark.parametrize("value", ["15mm", "1.5cm", "0.015m", "15 mm", "15000um", "15"])
def test_length_values_take_a_unit_suffix(value):
    (_, v, c), = configs("ball-diameter-mass", [value])
    assert v == pytest.approx(15.0)  # the factor's unit, mm
    assert c.ball_radius == pytest.approx(0.0075)
    # Same filling mass: N = round(15 (20 mm / 15 mm)^3) = round(35.56) = 36 balls.
    assert c.n_balls == 36


@pytest.mark.parametrize("argv, message", [
    (["study", "ball-diameter-mass", "15kg"], "invalid VALUE '15kg' for ball-diameter-mass: a length"),
    (["study", "balls", "3mm"], "invalid VALUE '3mm' for balls: a plain number"),
    (["study", "ball-diameter-mass", "0.015"], "write 0.015m for metres"),
])
def test_a_wrong_unit_is_refused_naming_the_value(capsys, argv, message):
    assert cli.main([*argv, "--seconds", "0.01"]) == 2
    assert message in capsys.readouterr().err


def test_study_takes_speeds_and_workers_like_sweep_with_the_old_spellings_kept(monkeypatch):
    seen = []

    def fake_run_study(base, param, values, speeds, seconds, threads=0):
        seen.append((list(speeds), threads))
        return study.Study(param=param, unit="", seconds=seconds)

    monkeypatch.setattr(study, "run_study", fake_run_study)
    for argv in (["--speeds", "200", "300", "--workers", "2"], ["--speed", "200", "300", "--threads", "2"]):
        assert cli.main(["study", "balls", "3", "--json", *argv]) == 0
    assert seen == [([200.0, 300.0], 2), ([200.0, 300.0], 2)]
