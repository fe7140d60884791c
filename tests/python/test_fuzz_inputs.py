"""The seeded fuzz of bad inputs (issue 24, item 5), one case each: every one ends in a clear
one-line refusal (exit 2) or an instability report (exit 3) naming what to change, never a
traceback or a run that starts and dies."""

from __future__ import annotations

import pytest
from planetmill import MillConfig, cli
from planetmill.exceptions import ConfigError, DataError
from planetmill.measured import parse_measured

SHORT = ["--seconds", "0.01", "--settle", "0.01"]


def run(argv, capsys):
    try:
        code = cli.main(argv)
    except SystemExit as e:  # argparse refusals
        code = e.code
    out = capsys.readouterr()
    return code, out.out, out.err


def test_a_lone_double_dash_as_an_options_value_is_refused_naming_the_option(capsys):
    # `--checkpoint-every=--`: argparse handed the option an empty list, and math.isfinite a
    # TypeError traceback ("must be real number, not list").
    code, _, err = run(["simulate", "--checkpoint-every=--", *SHORT], capsys)
    assert code == 2
    assert "--checkpoint-every" in err and "'--' is not a number" in err and "Traceback" not in err


@pytest.mark.parametrize("line, field, allowed", [
    ("gravity = 1e9", "gravity", "0 to 1000"),
    ("charge_damping = 1e300", "charge_damping", "0 to 10000"),
    ("speed_ratio = 1e30", "speed_ratio", "0 to 10"),
])
def test_absurd_magnitudes_in_a_config_file_are_refused_before_the_run(tmp_path, capsys, line, field, allowed):
    # They were accepted and the run died in the settle ("unstable at step -8199").
    path = tmp_path / "mine.toml"
    path.write_text(line + "\n")
    code, out, err = run(["simulate", "--config", str(path), *SHORT], capsys)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and f"{field} = " in err and allowed in err and str(path) in err


def test_a_study_of_an_absurd_speed_ratio_is_refused_naming_the_study_value(capsys):
    # `study speed-ratio 1e30` was accepted and went unstable at step 2.
    code, _, err = run(["study", "speed-ratio", "1e30", *SHORT], capsys)
    assert code == 2
    assert "speed_ratio = 1e30" in err and "0 to 10" in err and "study speed-ratio = 1e+30" in err


def test_an_instability_in_the_settle_counts_the_settles_own_steps(tmp_path, capsys):
    # A run stopped at the first overlap (max_overlap_fraction tiny) blows up while settling:
    # the message counts steps and time from the settle's start, never negative ones.
    path = tmp_path / "strict.toml"
    path.write_text("max_overlap_fraction = 1e-9\n")
    code, _, err = run(["simulate", "--config", str(path), *SHORT], capsys)
    assert code == 3
    assert "during the settle at its step" in err and "s into the settle" in err
    assert "step -" not in err and "t = -" not in err


def test_measured_friction_above_the_measured_power_is_refused():
    with pytest.raises(DataError, match=r"m\.csv, line 3, column friction_power_w: 50 W exceeds power_w 40 W"):
        parse_measured("speed_rpm,power_w,friction_power_w\n200,30,10\n300,40,50\n", "m.csv")


def test_the_loop_refuses_measured_friction_above_power_before_any_run(tmp_path, capsys):
    path = tmp_path / "m.csv"
    path.write_text("# my mill\nspeed_rpm,power_w,friction_power_w\n200,30,10\n300,40,50\n")
    code, out, err = run(["loop", "--measured", str(path), "--json"], capsys)
    assert code == 2 and out == ""
    assert f"{path}, line 4, column friction_power_w" in err


def test_a_config_constructed_with_a_bad_value_is_refused_at_construction():
    # MillConfig(ball_radius=20) and MillConfig(speed_rpm="300") constructed; simulate() refused.
    with pytest.raises(ConfigError, match=r"ball_radius = 20: .*settings are SI units: ball_radius is in m \(20 mm would be 0\.02\)"):
        MillConfig(ball_radius=20)
    with pytest.raises(ConfigError, match="speed_rpm = '300': a number"):
        MillConfig(speed_rpm="300")
    with pytest.raises(ConfigError, match="gravity"):
        MillConfig().with_(gravity=-1.0)


def test_json_into_a_closed_pipe_exits_quietly():
    # `simulate --json | head -c 300` ended in a BrokenPipeError traceback.
    import subprocess
    import sys

    p = subprocess.Popen([sys.executable, "-m", "planetmill.cli", "simulate", "--json", *SHORT, "--balls", "3"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert p.stdout is not None and p.stderr is not None
    p.stdout.close()  # the reader went away before the first byte
    err = p.stderr.read().decode()
    assert p.wait(timeout=120) == 141
    assert err == ""


@pytest.mark.parametrize("option", ["--model-error-pct", "--assumed-sd-pct"])
def test_the_loops_error_percentages_have_a_range(option, capsys):
    # `loop --model-error-pct 1e30` was accepted: every verdict 'none' after the whole design.
    code, out, err = run(["loop", option, "1e30", "--json"], capsys)
    assert code == 2 and out == ""
    assert f"{option} = 1e+30" in err and "100 [%]" in err


def test_loop_json_shows_progress_on_stderr_unless_told_not_to(monkeypatch):
    from planetmill import loop

    seen = []

    class Stop(Exception):
        pass

    def fake_run_loop(data, base, **kw):
        seen.append(kw["progress"])
        raise Stop

    monkeypatch.setattr(loop, "run_loop", fake_run_loop)
    for extra in ([], ["--no-progress"]):
        with pytest.raises(Stop):
            cli.main(["loop", "--json", "--seconds", "0.01", *extra])
    assert seen == [True, False]


def test_loop_help_names_the_csv_columns(capsys):
    from planetmill.measured import OPTIONAL, REQUIRED

    with pytest.raises(SystemExit):
        cli.main(["loop", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for column in (*REQUIRED, *OPTIONAL):
        assert column in text


def test_a_parameter_on_its_bound_prints_as_the_bound():
    from planetmill.loop.report import format_param

    assert format_param({"value": 4.64e-17, "sd": 0.15, "ci95": [0.0, 0.4]}) == "0 (on its bound)"
    assert format_param({"value": 0.3, "sd": 0.1, "ci95": [0.1, 0.5]}) == "0.3 +- 0.1"


def test_a_model_that_cannot_be_scored_says_why_in_words():
    # It said "AICc inf is not more than 2 below 62.57". A fit with as many parameters as measured
    # values passes through every point: it needs at least one more value to be tested.
    import math
    from types import SimpleNamespace

    import numpy as np
    from planetmill.loop.selection import judge
    from planetmill.measured import load_measured

    data = load_measured()  # the paper's power at 4 speeds
    fit = SimpleNamespace(names=["viscous", "c0_w", "c1_w_per_rpm", "c3_w_per_rpm3"], chi2=1.0, n=4, k=4,
                          aicc=math.inf, values=np.zeros(4))
    cand = SimpleNamespace(model=SimpleNamespace(family=SimpleNamespace(params=[]), drive_terms=()), fit=fit,
                           loo=np.array([0.05]), loo_se=0.01)
    ref = SimpleNamespace(fit=SimpleNamespace(names=["viscous"], chi2=60.0, aicc=62.57), loo=np.array([0.5]))
    judge(cand, ref, data)
    assert "it cannot be scored with 4 speeds (4 measured values): its 4 parameters need at least 5" in cand.why_not
    assert not any("AICc inf" in why for why in cand.why_not)
