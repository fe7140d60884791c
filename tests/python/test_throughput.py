"""Throughput of the user's path (issue 15): the settle that ends at rest (``settle_rest_speed``,
capped by ``settle_seconds``), as the binding, the config file and the command line carry it,
and what a command imports before its first step."""

import json
import subprocess
import sys

import numpy as np
import pytest
from planetmill import MillConfig, _core
from planetmill.simulate import simulate, simulate_many
from planetmill.sweep import comparable

DT = 2.5e-7


def test_a_charge_at_rest_settles_early_and_mills_from_t_0():
    # Three balls poured onto the bottom are at rest from the start: the settle runs the hold
    # time (0.005 s) and no more, instead of its 0.3 s cap.
    cfg = MillConfig(n_balls=3, dt=DT, settle_seconds=0.3, settle_rest_speed=1e-3, settle_rest_seconds=0.005)
    mill = _core.Mill(cfg.core_dict())
    assert mill.settle_steps_run == 0
    mill.run(0.002, 1e-3)
    assert mill.settle_steps_run == round(0.005 / DT)
    assert mill.step_index == round(0.002 / DT)
    speeds = np.linalg.norm(np.asarray(mill.velocities()), axis=1)
    assert speeds.max() > 1e-3, "milling at 400 r/min moves the balls"
    # Off (the default): the whole settle_seconds, as before.
    fixed = _core.Mill(cfg.with_(settle_rest_speed=0.0).core_dict())
    fixed.settle()
    assert fixed.settle_steps_run == round(0.3 / DT)


def test_the_setting_round_trips_through_toml_and_a_bad_value_exits_2(tmp_path):
    cfg = MillConfig(settle_rest_speed=2e-3, settle_rest_seconds=0.02)
    path = tmp_path / "mill.toml"
    path.write_text(cfg.to_toml())
    assert MillConfig.from_toml(path) == cfg
    bad = tmp_path / "bad.toml"
    bad.write_text("settle_rest_speed = -1.0\n")
    p = subprocess.run([sys.executable, "-m", "planetmill.cli", "simulate", "--config", str(bad), "--seconds", "0.001",
                        "--json"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, p.stderr
    err = p.stderr.strip()
    assert err.count("\n") == 0 and "settle_rest_speed" in err and ">= 0" in err, err


def test_a_run_that_settles_at_rest_reports_a_closed_energy_balance():
    cfg = MillConfig(n_balls=3, dt=DT, settle_seconds=0.3, settle_rest_speed=1e-3, settle_rest_seconds=0.002)
    result = simulate(cfg, seconds=0.02)
    assert result.summary["steps"] == round(0.02 / DT)
    assert result.summary["energy_residual"] < 1e-3
    assert json.dumps(result.summary)


def _same(a, b) -> bool:
    """Equal dicts of numbers and arrays, nested."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    return bool(np.array_equal(a, b))


def _summary_text(summary: dict) -> str:
    """A summary without its timings and the neighbour list's rebuild count (``comparable``;
    the lanes build a union list: a diagnostic), every float exactly, NaN equal to NaN."""
    return json.dumps(comparable(summary), sort_keys=True)


def test_run_many_and_simulate_many_in_lanes_equal_single_runs():
    # Lanes over mills (issue 15): mills of one shape step four in lockstep, each lane the
    # single run's own arithmetic. Speeds, damping, friction and seeds differ; five runs make a
    # group of four in lanes and one alone on the plain path.
    base = MillConfig(dt=DT, settle_seconds=0.01)
    configs = [base.with_(speed_rpm=200.0 + 80.0 * k, seed=1 + k, local_damping=0.1 * k, ball_friction=0.3 - 0.05 * k)
               for k in range(5)]
    seconds, interval = 0.01, 1e-3
    before = _core.uses_lanes()  # on by default when the CPU has AVX2 (issue 23)
    _core.allow_lanes(True)
    try:
        mills = _core.run_many([c.core_dict() for c in configs], seconds, interval, 2)
        results = simulate_many(configs, seconds=seconds, sample_interval=interval)
    finally:
        _core.allow_lanes(before)
    assert [m.lane_steps for m in mills] == [round(0.02 / DT)] * 4 + [0]
    for cfg, mill, result in zip(configs, mills, results):
        single = _core.Mill(cfg.core_dict())
        single.run(seconds, interval)
        assert mill.ledger() == single.ledger()
        for part in ("positions", "velocities", "spins"):
            assert np.array_equal(getattr(mill, part)(), getattr(single, part)()), part
        series, single_series = mill.series(), single.series()
        assert all(np.array_equal(series[k], single_series[k]) for k in single_series)
        assert _same(mill.impacts(), single.impacts())
        # simulate_many's results are simulate's, but for the wall time.
        alone = simulate(cfg, seconds=seconds, sample_interval=interval)
        assert _summary_text(result.summary) == _summary_text(alone.summary)
        assert abs(result.summary["energy_residual"]) < 1e-3


def test_simulate_imports_no_other_command_and_pymbar_beside_the_kernel():
    # `planetmill simulate` builds only its own parser (the loop's, the report's and the
    # study's modules pull in scipy and matplotlib, ~1.4 s), and pymbar, which its summary
    # needs, is imported by a thread while the kernel steps. Fresh interpreter: nothing cached.
    code = (
        "import sys, io, contextlib\n"
        "from planetmill import cli, steady\n"
        "with contextlib.redirect_stdout(io.StringIO()) as out:\n"
        "    rc = cli.main(['simulate', '--settle', '0.01', '--seconds', '0.01', '--json'])\n"
        "mods = ['planetmill.loop', 'planetmill.report', 'planetmill.study', 'planetmill.sweep', 'matplotlib']\n"
        "print(rc, [m for m in mods if m in sys.modules], steady._preloading is not None)\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split("\n")[0] == "0 [] True"


def test_each_command_builds_its_own_parser_and_help_lists_all():
    from planetmill import cli

    def commands(argv):
        sub = next(a for a in cli.build_parser(argv)._actions if a.dest == "command")
        return set(sub.choices)

    everything = {"simulate", *cli.SUBCOMMANDS}
    assert commands([]) == commands(["--help"]) == commands(["simulte"]) == everything
    assert commands(["simulate", "--speed", "300"]) == {"simulate"}
    for name in cli.SUBCOMMANDS:  # each module adds the command it is listed for
        assert commands([name, "--help"]) == {"simulate", name}


def test_a_settle_called_on_its_own_is_in_the_wall_time():
    # `simulate` with progress (every `planetmill simulate`) settles before its milling
    # chunks; the summary's wall_seconds and steps_per_second must count that settle.
    mill = _core.Mill(MillConfig(settle_seconds=0.02, dt=DT).core_dict())
    assert mill.wall_seconds == 0.0
    mill.settle()
    settled = mill.wall_seconds
    assert settled > 0.0
    mill.run_steps(1000, 0)
    assert mill.wall_seconds > settled


def test_steps_per_second_counts_the_steps_an_early_settle_ran():
    # A settle that ends at rest ran fewer steps than settle_seconds / dt: steps_per_second
    # counts the steps run, so wall_seconds * steps_per_second is every step of the run.
    cfg = MillConfig(n_balls=3, dt=DT, settle_seconds=0.3, settle_rest_speed=1e-3, settle_rest_seconds=0.005)
    r = simulate(cfg, 0.002)
    steps = round(0.005 / DT) + round(0.002 / DT)
    assert abs(r.summary["steps_per_second"] * r.summary["wall_seconds"] - steps) < 1e-6 * steps


def test_mill_many_steps_built_mills_in_lanes_each_equal_to_its_own_run():
    # Issue 23: mills built in Python (continued from a shared settle, from a milled charge, or
    # fresh) milled together by one call, mills of one shape in lanes; each is bit for bit the
    # same mill built the same way and run alone. A mill whose run fails fails alone.
    from planetmill.simulate import MilledStart, _continue_milled, milled_charge, settle_charge

    base = MillConfig(dt=DT, settle_seconds=0.01)
    charge = settle_charge(base)
    milled = milled_charge(MilledStart(base.with_(speed_rpm=300.0), 0.005))
    builders = [lambda s=s: _core.Mill.from_settled(base.with_(speed_rpm=s).resolved().core_dict(), charge)
                for s in (200.0, 300.0, 400.0, 500.0)]
    builders += [lambda ld=ld: _continue_milled(base.with_(speed_rpm=300.0, local_damping=ld).resolved(), milled, False, False)
                 for ld in (0.0, 0.3)]
    builders += [lambda: _core.Mill(base.with_(seed=3).resolved().core_dict()),  # fresh: settles first
                 lambda: _core.Mill(base.with_(max_overlap_fraction=1e-4).resolved().core_dict())]  # fails in its settle
    seconds, interval = 0.01, 1e-3
    before = _core.uses_lanes()
    _core.allow_lanes(True)
    try:
        mills = [b() for b in builders]
        outcomes = _core.mill_many(mills, seconds, interval, 2)
    finally:
        _core.allow_lanes(before)
    steps = round(seconds / DT)
    assert [m.lane_steps for m in mills[:6]] == [steps] * 6
    assert all(o is None for o in outcomes[:7]) and isinstance(outcomes[7], _core.InstabilityError)
    for build, mill in zip(builders[:7], mills):
        single = build()
        single.run(seconds, interval)
        assert single.lane_steps == 0
        assert mill.ledger() == single.ledger()
        for part in ("positions", "velocities", "spins"):
            assert np.array_equal(getattr(mill, part)(), getattr(single, part)()), part
        series, single_series = mill.series(), single.series()
        assert set(series) == set(single_series) and all(np.array_equal(series[k], single_series[k]) for k in single_series)
        assert _same(mill.impacts(), single.impacts())
    alone = builders[7]()
    with pytest.raises(_core.InstabilityError) as err:
        alone.run(seconds, interval)
    assert str(err.value) == str(outcomes[7])


def test_mill_many_refuses_a_mill_given_twice_and_bad_durations():
    mill = _core.Mill(MillConfig(dt=DT, settle_seconds=0.001).resolved().core_dict())
    with pytest.raises(_core.ConfigError, match="twice"):
        _core.mill_many([mill, mill], 0.001)
    with pytest.raises(_core.ConfigError, match="entry 1"):
        _core.mill_many([mill, "not a mill"], 0.001)  # type: ignore[list-item]
    out = _core.mill_many([mill], -1.0)
    assert isinstance(out[0], _core.ConfigError) and not mill.is_milling  # untouched
