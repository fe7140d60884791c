"""simulate(): the summary's definitions, the energy ledger, batches and ball records."""

import numpy as np
import pytest
from planetmill import MillConfig, _core, simulate, simulate_many
from planetmill.exceptions import ConfigError
from planetmill.simulate import RESIDUAL_WARNING, EnergyResidualWarning, block_power

CONTRACT_KEYS = {
    "speed_rpm", "seconds", "dt", "steps", "power_w", "power_steady_w", "kinetic_per_ball_j",
    "kinetic_rel_per_ball_j", "friction_power_w", "viscous_power_w", "local_damping_power_w",
    "energy_residual", "wall_seconds", "steps_per_second", "shear_stiffness_power_w",
}


def test_summary_follows_its_definitions(tiny):
    r = simulate(tiny, seconds=0.05)
    s, series = r.summary, r.series
    assert CONTRACT_KEYS <= set(s)
    assert s["steps"] == round(0.05 / s["dt"])
    # power = wall work / milled time (the paper's definition)
    assert s["power_w"] == pytest.approx(series["wall_work"][-1] / series["time"][-1])
    assert s["kinetic_per_ball_j"] == pytest.approx(series["kinetic"].mean() / 15)
    assert s["viscous_power_w"] == pytest.approx(s["viscous_normal_power_w"] + s["viscous_shear_power_w"])
    # The ledger closes (SPEC §7): residual well under 0.5 % of the wall work.
    assert s["energy_residual"] < 5e-3
    # Sinks add up to the input minus what is stored, up to the residual.
    sinks = sum(series[k][-1] for k in ("friction", "viscous_normal", "viscous_shear", "local_damping"))
    stored = (series["kinetic"][-1] - series["kinetic"][0]) + (series["strain"][-1] - series["strain"][0])
    wall = series["wall_work"][-1] + series["gravity_work"][-1]
    assert wall - stored - sinks == pytest.approx(series["residual"][-1], abs=1e-9)
    # Lab kinetic energy carries the bowl's translation: at least 1/2 m (R w)^2 per ball on average.
    m = 2650 * 4 / 3 * np.pi * 0.01**3
    v_bowl = 0.0625 * 400 * 2 * np.pi / 60
    assert s["kinetic_per_ball_j"] > 0.5 * 0.5 * m * v_bowl**2


def test_the_shear_stiffness_power_is_the_ledgers_term_over_the_milled_time(tiny):
    # Issue 22: Hertz–Mindlin's k_t follows the overlap; the ledger books what its change
    # releases under a held shear force (signed), the linear law's constant k_s nothing.
    linear = simulate(tiny, seconds=0.02)
    assert linear.summary["shear_stiffness_power_w"] == 0.0
    assert np.all(linear.series["shear_stiffness"] == 0.0)
    hertz = simulate(MillConfig(contact_law="hertz_mindlin", settle_seconds=0.1, speed_rpm=300), seconds=0.02)
    s, series = hertz.summary, hertz.series
    assert s["shear_stiffness_power_w"] == series["shear_stiffness"][-1] / s["seconds"]
    assert s["shear_stiffness_power_w"] != 0.0
    # With the term booked the Hertz ledger closes as the linear law's does (the term itself
    # is ~5e-4 of the wall work, tests/integration/hertz_mill.rs).
    assert s["energy_residual"] < 1e-4
    assert abs(series["shear_stiffness"][-1]) > 10 * abs(s["energy_residual_j"])


def test_local_damping_off_means_no_local_dissipation(tiny):
    r = simulate(tiny.with_(local_damping=0.0), seconds=0.02)
    assert r.summary["local_damping_power_w"] == 0.0
    assert r.summary["energy_residual"] < 5e-3


def test_batch_equals_single_runs(tiny):
    configs = [tiny.with_(speed_rpm=200), tiny.with_(speed_rpm=300)]
    batch = simulate_many(configs, seconds=0.01, threads=2)
    single = [simulate(c, seconds=0.01) for c in configs]
    for b, s in zip(batch, single):
        assert b.summary["power_w"] == s.summary["power_w"]
        np.testing.assert_array_equal(b.series["wall_work"], s.series["wall_work"])


def test_batch_keeps_ball_paths_and_impact_log_like_single_runs(tiny):
    kw = {"seconds": 0.01, "sample_interval": 2e-3, "record_balls": True, "keep_impact_log": True}
    (batch,) = simulate_many([tiny], threads=1, **kw)
    single = simulate(tiny, **kw)
    np.testing.assert_array_equal(batch.series["positions_bowl"], single.series["positions_bowl"])
    assert batch.series["positions_bowl"].shape == (len(single.series["time"]), 15, 3)
    assert len(batch.impact_log["t_start"]) == len(single.impact_log["t_start"]) > 0
    np.testing.assert_array_equal(batch.impact_log["dissipated"], single.impact_log["dissipated"])
    # Without the flags, nothing is kept.
    (plain,) = simulate_many([tiny], seconds=0.01, sample_interval=2e-3, threads=1)
    assert "positions_bowl" not in plain.series and plain.impact_log is None


def test_avx2_switch_changes_the_speed_only(tiny):
    if not _core.uses_avx2():
        pytest.skip("this CPU has no AVX2: both runs would take the baseline copy, nothing to compare")
    on = simulate(tiny, seconds=0.01, sample_interval=1e-3)
    _core.allow_avx2(False)
    try:
        assert not _core.uses_avx2()
        off = simulate(tiny, seconds=0.01, sample_interval=1e-3)
    finally:
        _core.allow_avx2(True)
    for name in on.series:
        np.testing.assert_array_equal(on.series[name], off.series[name])


def test_run_many_refuses_a_flag_that_is_not_a_bool(tiny):
    with pytest.raises(ConfigError, match="record_balls"):
        _core.run_many([{**tiny.resolved().core_dict(), "record_balls": "yes"}], 0.001, 0.0, 1)


def test_ball_records_stay_in_the_bowl(tiny):
    r = simulate(tiny, seconds=0.01, sample_interval=1e-3, record_balls=True)
    pos = r.series["positions_bowl"]
    assert pos.shape == (len(r.series["time"]), 15, 3)
    rho = np.hypot(pos[..., 0], pos[..., 1])
    assert rho.max() <= 0.03725 - 0.01 + 1e-5  # overlaps are microns
    assert pos[..., 2].min() >= 0.01 - 1e-5


def test_block_power_of_a_straight_line():
    t = np.linspace(0, 1, 101)
    mean, sem = block_power(t, 42.0 * t + 3.0)
    assert mean == pytest.approx(42.0)
    assert sem == pytest.approx(0.0, abs=1e-9)


def test_a_coarse_step_warns_about_the_energy_residual():
    # Frictionless and undamped, the residual grows as dt^2: 1.1e-2 of the wall work at 1.5e-6 s.
    coarse = MillConfig(settle_seconds=0.05, viscous_normal=0, viscous_shear=0, local_damping=0,
                        ball_friction=0, wall_friction=0, dt=1.5e-6)
    with pytest.warns(EnergyResidualWarning, match="residual"):
        r = simulate(coarse, seconds=0.05)
    assert r.summary["energy_residual"] > RESIDUAL_WARNING
    import warnings as w

    with w.catch_warnings():
        w.simplefilter("error", EnergyResidualWarning)
        simulate(coarse.with_(dt=None), seconds=0.05)


def test_ctrl_c_interrupts_a_long_run():
    """A long run in the kernel answers Ctrl-C within a chunk of steps, with KeyboardInterrupt."""
    import signal
    import subprocess
    import sys
    import time

    code = "import planetmill\nm = planetmill.Mill({'settle_seconds': 0.0})\nprint('go', flush=True)\nm.run(1000.0)\n"
    # SIGINT's default restored in the child (a suite started in the background inherits it ignored).
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # noqa: PLW1509 - one signal reset
    assert p.stdout.readline().strip() == "go"
    time.sleep(0.5)
    p.send_signal(signal.SIGINT)
    start = time.monotonic()
    _, err = p.communicate(timeout=30)
    assert time.monotonic() - start < 10
    assert p.returncode != 0 and "KeyboardInterrupt" in err


def test_help_of_simulate_documents_every_argument_and_summary_key():
    # Issue 24: `help(planetmill.simulate)` is where a user looks up what a key means.
    import doctest
    import inspect

    import planetmill

    doc = planetmill.simulate.__doc__ or ""
    for name in inspect.signature(planetmill.simulate).parameters:
        assert f"``{name}``" in doc, name
    keys = simulate(MillConfig(settle_seconds=0.01, n_balls=4), seconds=0.02).summary
    missing = [k for k in keys if f"``{k}``" not in doc]
    assert not missing, missing
    # Its example runs as shown.
    finder = doctest.DocTestFinder()
    runner = doctest.DocTestRunner()
    for test in finder.find(planetmill.simulate, "simulate", globs={"simulate": simulate, "MillConfig": MillConfig}):
        runner.run(test)
    assert runner.summarize(verbose=False).failed == 0
