"""Runs that continue a charge in motion (``MilledStart``): the restart-file workflow the loop's
design runs use to skip the start-up (docs/loop.md, 'Design runs')."""

from __future__ import annotations

import numpy as np
import pytest
from planetmill import MillConfig, _core
from planetmill import sweep as sweep_mod
from planetmill.exceptions import ConfigError
from planetmill.simulate import MAY_DIFFER_FROM_MILLED, MilledStart, milled_charge, simulate
from planetmill.store import ResultStore, run_key
from planetmill.sweep import comparable, run_sweep

BASE = MillConfig(speed_rpm=400.0, settle_seconds=0.02)
PREMILLED = 0.02
SECONDS = 0.02
START = MilledStart(BASE, PREMILLED)


def part_mill_positions() -> np.ndarray:
    """The ball centres at the end of the continued run (the binding's mill, not a summary)."""
    from planetmill.simulate import _continue_milled

    mill = _continue_milled(BASE.resolved(), milled_charge(START), False, False)
    mill.run(SECONDS, 1e-3)
    return np.asarray(mill.positions())


def test_a_continued_run_is_the_rest_of_one_long_run():
    # The same config continued from its own milled charge is the uninterrupted run's second
    # part: the same balls bit for bit, and the energy sums are the long run's differences.
    whole = _core.Mill(BASE.resolved().core_dict())
    whole.run(PREMILLED, 1e-3)
    first = dict(whole.ledger())
    whole.run(SECONDS, 1e-3)
    last = dict(whole.ledger())
    part = simulate(BASE, SECONDS, start=START)
    assert part.summary["premilled_seconds"] == PREMILLED
    assert part.series["time"][0] == pytest.approx(PREMILLED, abs=BASE.resolved().step_s)
    assert part.summary["seconds"] == pytest.approx(SECONDS, abs=BASE.resolved().step_s)
    assert part.series["wall_work"][-1] == pytest.approx(last["wall_work"] - first["wall_work"], rel=1e-9)
    assert part.series["friction"][-1] == pytest.approx(last["friction"] - first["friction"], rel=1e-9)
    assert np.array_equal(part_mill_positions(), whole.positions())
    assert part.summary["energy_residual"] < 1e-3


def test_a_run_with_other_damping_continues_the_charge_and_keeps_its_ledger():
    charge = milled_charge(START)
    cfg = BASE.with_(viscous_normal=1.0, viscous_shear=1.0, rolling_friction=0.05)
    r = simulate(cfg, SECONDS, start=charge)
    # V = 1 needs a smaller step than the charge's: the clock goes on within half of it.
    assert r.summary["dt"] < BASE.resolved().step_s
    assert abs(r.series["time"][0] - PREMILLED) <= 0.5 * r.summary["dt"]
    assert r.summary["energy_residual"] < 1e-3
    assert r.summary["rolling_power_w"] > 0
    # The charge is not changed by a run that continues it (each run restores its own copy).
    again = simulate(cfg, SECONDS, start=charge)
    assert np.array_equal(again.series["wall_work"], r.series["wall_work"])


@pytest.mark.parametrize(("change", "field"), [({"speed_rpm": 300.0}, "speed_rpm"), ({"n_balls": 14}, "n_balls"),
                                               ({"ball_kn": 1e9}, "ball_kn")])
def test_a_run_that_is_not_of_the_same_mill_is_refused_naming_the_setting(change, field):
    with pytest.raises(ConfigError, match=rf"invalid start: the milled charge has {field} = .*may differ from it only in"):
        simulate(BASE.with_(**change), SECONDS, start=START)
    with pytest.raises(ConfigError, match=rf"{field}.*\(sweep entry 1\)"):
        run_sweep([BASE, BASE.with_(**change)], SECONDS, starts=[START, START], workers=1, progress=False)
    assert "speed_rpm" not in MAY_DIFFER_FROM_MILLED and "viscous_normal" in MAY_DIFFER_FROM_MILLED


def test_the_start_is_part_of_the_store_key():
    cfg = BASE.with_(viscous_normal=0.3)
    keys = {run_key(cfg, SECONDS, 1e-3), run_key(cfg, SECONDS, 1e-3, START), run_key(cfg, SECONDS, 1e-3, MilledStart(BASE, 0.03)),
            run_key(cfg, SECONDS, 1e-3, MilledStart(BASE.with_(seed=2), PREMILLED))}
    assert len(keys) == 4
    assert run_key(cfg, SECONDS, 1e-3, START) == run_key(cfg, SECONDS, 1e-3, MilledStart(BASE.with_(speed_rpm=400), PREMILLED))


@pytest.mark.parametrize("workers", [1, 2])
def test_a_sweep_mills_each_shared_charge_once_and_its_runs_equal_lone_runs(tmp_path, monkeypatch, workers):
    made = []
    real = sweep_mod.milled_charge
    monkeypatch.setattr(sweep_mod, "milled_charge", lambda s: made.append(s) or real(s))
    configs = [BASE.with_(viscous_normal=v, viscous_shear=v) for v in (0.2, 0.6, 0.9)] + [BASE.with_(speed_rpm=200.0)]
    starts = [START, START, START, None]
    store = tmp_path / "s.sqlite"
    recs = run_sweep(configs, SECONDS, starts=starts, store=store, workers=workers, progress=False)
    if workers == 1:  # counted in this process only
        assert len(made) == 1
    for cfg, start, rec in zip(configs, starts, recs):
        alone = simulate(cfg, SECONDS, start=start)
        assert comparable(rec.summary) == comparable(alone.summary)
        for name in alone.series:
            assert np.array_equal(rec.series[name], alone.series[name]), name
    assert [r.summary["premilled_seconds"] for r in recs] == [PREMILLED] * 3 + [0.0]
    again = run_sweep(configs, SECONDS, starts=starts, store=store, workers=1, progress=False)
    assert all(r.reused for r in again)
    with ResultStore(store) as st:
        assert len(st) == 4


def test_a_continued_run_with_progress_is_the_same_run(monkeypatch):
    import sys

    monkeypatch.setattr(sys.modules["planetmill.simulate"], "PROGRESS_STEPS", 20_000)
    charge = milled_charge(START)
    seen = []
    a = simulate(BASE, 0.0123, start=charge, on_progress=seen.append)  # chunks start off the sampling grid
    b = simulate(BASE, 0.0123, start=charge)
    assert comparable(a.summary) == comparable(b.summary)
    for name in b.series:
        assert np.array_equal(a.series[name], b.series[name]), name
    assert len(seen) > 3 and seen[-1] == pytest.approx(0.0123, abs=a.summary["dt"])


def test_a_dask_cluster_continues_the_shared_charge_as_one_process_does(tmp_path):
    # On Dask the milled charge is a task the runs of its group depend on: the same numbers
    # as the serial sweep, and the store filled for both.
    distributed = pytest.importorskip("dask.distributed")
    configs = [BASE.with_(viscous_normal=v, viscous_shear=v) for v in (0.2, 0.9)] + [BASE.with_(speed_rpm=200.0)]
    starts = [START, START, None]
    serial = run_sweep(configs, SECONDS, starts=starts, workers=1, progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as cluster:
        store = tmp_path / "d.sqlite"
        on_dask = run_sweep(configs, SECONDS, starts=starts, scheduler=cluster.scheduler_address, store=store,
                            progress=False)
    for a, b in zip(on_dask, serial):
        assert comparable(a.summary) == comparable(b.summary)
        for name in b.series:
            assert np.array_equal(a.series[name], b.series[name]), name
    assert [r.summary["premilled_seconds"] for r in on_dask] == [PREMILLED, PREMILLED, 0.0]
    again = run_sweep(configs, SECONDS, starts=starts, store=store, workers=1, progress=False)
    assert all(r.reused for r in again)
