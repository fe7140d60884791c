"""Sweeps: the same numbers on every executor, reuse of stored runs, order, failures, the CLI."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from planetmill import MillConfig, cli
from planetmill import sweep as sweep_mod
from planetmill.exceptions import ConfigError, InstabilityError
from planetmill.simulate import MilledStart, simulate
from planetmill.store import ResultStore, run_key
from planetmill.sweep import comparable, run_sweep, speed_sweep

BASE = MillConfig(settle_seconds=0.01)
SECONDS = 0.01
SPEEDS = (200.0, 400.0, 300.0)
ROOT = Path(__file__).resolve().parents[2]


def same(a: dict, b: dict) -> bool:
    """Bit-equal summaries (json writes floats exactly and NaN as NaN)."""
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def assert_same_runs(a, b):
    assert [r.key for r in a] == [r.key for r in b]
    for x, y in zip(a, b):
        assert same(comparable(x.summary), comparable(y.summary))
        assert set(x.series) == set(y.series)
        for name in x.series:
            assert np.array_equal(x.series[name], y.series[name]), name


@pytest.fixture(scope="module")
def serial():
    return speed_sweep(BASE, SPEEDS, seconds=SECONDS, workers=1, progress=False)


@pytest.fixture(scope="module")
def dask_address():
    distributed = pytest.importorskip("dask.distributed")
    cluster = distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=40
    )
    yield cluster.scheduler_address
    cluster.close()


def test_serial_sweep_equals_direct_simulations_in_config_order(serial):
    assert [r.summary["speed_rpm"] for r in serial] == list(SPEEDS)
    assert not any(r.reused for r in serial)
    for r, s in zip(serial, SPEEDS):
        direct = simulate(BASE.with_(speed_rpm=s), seconds=SECONDS)
        assert r.key == run_key(BASE.with_(speed_rpm=s), SECONDS, 1e-3)
        assert same(comparable(r.summary), comparable(direct.summary))
        assert np.array_equal(r.series["wall_work"], direct.series["wall_work"])


def test_processes_give_the_same_numbers(serial):
    assert_same_runs(speed_sweep(BASE, SPEEDS, seconds=SECONDS, workers=2, progress=False), serial)


def test_dask_cluster_gives_the_same_numbers_and_reuses_the_store(serial, dask_address, tmp_path):
    store = tmp_path / "s.sqlite"
    on_dask = speed_sweep(BASE, SPEEDS, seconds=SECONDS, scheduler=dask_address, store=store, progress=False)
    assert_same_runs(on_dask, serial)
    assert not any(r.reused for r in on_dask)
    again = speed_sweep(BASE, SPEEDS, seconds=SECONDS, scheduler=dask_address, store=store, progress=False)
    assert all(r.reused for r in again)
    assert_same_runs(again, serial)


def test_store_reuses_finished_runs_without_simulating(tmp_path, monkeypatch, serial):
    store = tmp_path / "s.sqlite"
    first = speed_sweep(BASE, SPEEDS[:2], seconds=SECONDS, store=store, workers=1, progress=False)
    assert not any(r.reused for r in first)
    made = []
    real = sweep_mod._simulate_record

    def counting(key, cfg, seconds, si):
        made.append(cfg.speed_rpm)
        return real(key, cfg, seconds, si)

    monkeypatch.setattr(sweep_mod, "_simulate_record", counting)
    again = speed_sweep(BASE, SPEEDS, seconds=SECONDS, store=store, workers=1, progress=False)
    assert made == [SPEEDS[2]]  # only the run not yet stored
    assert [r.reused for r in again] == [True, True, False]
    assert_same_runs(again, serial)
    with ResultStore(store) as st:
        assert len(st) == 3


def test_other_settings_are_simulated_not_reused(tmp_path, monkeypatch):
    store = tmp_path / "s.sqlite"
    run_sweep([BASE.with_(speed_rpm=300.0)], SECONDS, store=store, workers=1, progress=False)
    for cfg, sec, si in [
        (BASE.with_(speed_rpm=300.0, viscous_normal=0.5), SECONDS, 1e-3),
        (BASE.with_(speed_rpm=300.0), 0.012, 1e-3),
        (BASE.with_(speed_rpm=300.0), SECONDS, 5e-4),
    ]:
        (rec,) = run_sweep([cfg], sec, sample_interval=si, store=store, workers=1, progress=False)
        assert not rec.reused
        assert rec.summary["viscous_normal"] == cfg.viscous_normal
        # Samples every sample_interval, rounded to whole steps.
        assert rec.sample_interval == si
        assert np.median(np.diff(rec.series["time"])) == pytest.approx(si, abs=rec.config.dt)
        assert rec.series["time"][-1] == pytest.approx(sec, abs=si)
    with ResultStore(store) as st:
        assert len(st) == 4


def test_equal_configs_run_once(monkeypatch):
    made = []
    real = sweep_mod._simulate_record
    monkeypatch.setattr(sweep_mod, "_simulate_record", lambda *a: made.append(1) or real(*a))
    recs = run_sweep([BASE, BASE.with_(speed_rpm=400)], SECONDS, workers=1, progress=False)
    assert len(made) == 1 and recs[0] is recs[1]


def test_failed_run_is_raised_after_the_others_are_stored(tmp_path):
    store = tmp_path / "s.sqlite"
    good = BASE.with_(speed_rpm=300.0)
    bad = BASE.with_(speed_rpm=400.0, max_overlap_fraction=1e-4)  # trips the overlap guard at once
    with pytest.raises(InstabilityError, match=r"sweep entry 1 \(speed_rpm=400\).*unstable"):
        run_sweep([good, bad, good.with_(speed_rpm=200.0)], SECONDS, store=store, workers=2, progress=False)
    with ResultStore(store) as st:
        assert sorted(r.config.speed_rpm for r in st.records()) == [200.0, 300.0]


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"workers": 0}, "--workers"),
        ({"workers": 2.5}, "--workers"),
        ({"scheduler": "localhost"}, "--scheduler"),
        ({"scheduler": "tcp://127.0.0.1:8786", "workers": 2}, "--workers"),
        ({"sample_interval": -1.0}, "sample_interval"),
    ],
)
def test_bad_sweep_arguments_are_named(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        run_sweep([BASE], SECONDS, progress=False, **kwargs)


def test_bad_configs_are_named_before_any_run():
    # A bad value is refused where the config is made (issue 24), before the sweep sees it.
    with pytest.raises(ConfigError, match=r"local_damping = 1.5"):
        BASE.with_(local_damping=1.5)
    with pytest.raises(ConfigError, match="entry 0 is a dict"):
        run_sweep([{"speed_rpm": 300}], SECONDS, progress=False)
    with pytest.raises(ConfigError, match="seconds"):
        run_sweep([BASE], 0.0, progress=False)
    for s in (-100.0, float("nan"), "fast"):
        with pytest.raises(ConfigError, match="--speeds"):
            speed_sweep(BASE, [200.0, s], seconds=SECONDS, progress=False)


def test_progress_bar_shows_runs_done_of_total(capsys):
    speed_sweep(BASE, (200.0, 300.0), seconds=SECONDS, workers=1, progress=True, desc="my sweep")
    err = capsys.readouterr().err
    assert "my sweep" in err and "2/2" in err


def run_cli(argv, capsys):
    try:
        code = cli.main(argv)
    except SystemExit as e:
        code = e.code
    out = capsys.readouterr()
    return code, out.out, out.err


def test_cli_json_has_the_contract_keys(tmp_path, capsys, serial):
    store = str(tmp_path / "s.sqlite")
    argv = ["sweep", "--speeds", "200", "400", "--seconds", str(SECONDS), "--settle", "0.01", "--store", store,
            "--workers", "1", "--json", "--no-progress"]
    code, out, err = run_cli(argv, capsys)
    assert code == 0, err
    runs = json.loads(out)["runs"]
    assert [r["speed_rpm"] for r in runs] == [200.0, 400.0]
    for r, ref in zip(runs, serial[:2]):
        assert list(r)[:6] == ["speed_rpm", "power_w", "kinetic_per_ball_j", "friction_power_w", "energy_residual", "reused"]
        assert r["reused"] is False
        assert r["power_w"] == ref.summary["power_w"]
    code, out, err = run_cli(argv, capsys)
    assert code == 0 and [r["reused"] for r in json.loads(out)["runs"]] == [True, True]


def test_cli_table(capsys):
    code, out, err = run_cli(
        ["sweep", "--speeds", "300", "--seconds", str(SECONDS), "--settle", "0.01", "--no-progress"], capsys
    )
    assert code == 0, err
    lines = out.splitlines()
    assert "1 speeds" in lines[0]
    assert lines[-1].split()[0] == "300" and lines[-1].split()[-1] == "no"


@pytest.mark.parametrize(
    "extra, name",
    [
        (["--speeds", "200", "-100"], "--speeds"),
        (["--speeds", "nan"], "--speeds"),
        (["--speeds", "300", "300"], "--speeds"),
        (["--speeds", "fast"], "--speeds"),
        (["--workers", "0"], "--workers"),
        (["--seconds", "0"], "--seconds"),
        (["--sample-interval", "0"], "--sample-interval"),
        (["--scheduler", "nowhere"], "--scheduler"),
        (["--local-damping", "1.5"], "local_damping"),
    ],
)
def test_cli_bad_options_exit_2_naming_the_option(extra, name, capsys):
    try:
        code = cli.main(["sweep", "--seconds", str(SECONDS), "--settle", "0.01", "--no-progress", *extra])
    except SystemExit as e:  # argparse's own checks (a speed that is not a number)
        code = e.code
    err = capsys.readouterr().err
    assert code == 2
    assert name in err and "Traceback" not in err


def test_cli_bad_store_file_exits_2_and_is_untouched(tmp_path, capsys):
    path = tmp_path / "measured.csv"
    path.write_text("speed_rpm,power_w\n200,60\n")
    code, _out, err = run_cli(["sweep", "--speeds", "200", "--seconds", str(SECONDS), "--store", str(path)], capsys)
    assert code == 2 and "measured.csv" in err and "not an SQLite database" in err
    assert path.read_text() == "speed_rpm,power_w\n200,60\n"


def test_cli_unreachable_scheduler_exits_2(capsys, monkeypatch):
    monkeypatch.setattr(sweep_mod, "DASK_CONNECT_TIMEOUT", "1s")
    code, _out, err = run_cli(
        ["sweep", "--speeds", "200", "--seconds", str(SECONDS), "--scheduler", "tcp://127.0.0.1:9", "--no-progress"], capsys
    )
    assert code == 2 and "--scheduler" in err and "127.0.0.1:9" in err


def test_example_script_runs(tmp_path):
    env = dict(os.environ, MPLBACKEND="Agg")
    out = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "sweep_my_mill.py"), "--seconds", "0.01", "--settle", "0.01",
         "--speeds", "200", "300", "--store", str(tmp_path / "mine.sqlite"), "--out", str(tmp_path / "power.png")],
        capture_output=True, text=True, env=env, timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "power.png").stat().st_size > 1000
    assert "200" in out.stdout and "300" in out.stdout
    with ResultStore(tmp_path / "mine.sqlite") as st:
        assert len(st) == 2


# -- shared settles -------------------------------------------------------------------------------

SHARED = MillConfig(settle_seconds=0.02)
SHARED_RUNS = [
    SHARED.with_(speed_rpm=200.0),
    SHARED.with_(speed_rpm=400.0, ramp_seconds=0.005),
    SHARED.with_(speed_rpm=300.0, seed=4),  # a group of one: settles inside its run
    SHARED.with_(speed_rpm=300.0),
]


@pytest.mark.parametrize("executor", ["serial", "processes", "dask"])
def test_runs_that_share_a_settle_equal_runs_settled_alone(executor, request):
    kw = {"serial": {"workers": 1}, "processes": {"workers": 2}}.get(executor)
    if kw is None:
        kw = {"scheduler": request.getfixturevalue("dask_address")}
    recs = run_sweep(SHARED_RUNS, 0.02, progress=False, **kw)
    for cfg, rec in zip(SHARED_RUNS, recs):
        alone = simulate(cfg, seconds=0.02)
        assert same(comparable(rec.summary), comparable(alone.summary)), cfg.speed_rpm
        assert set(rec.series) == set(alone.series)
        for name in alone.series:
            assert np.array_equal(rec.series[name], alone.series[name]), name


def test_each_settle_group_of_runs_still_to_make_settles_once(tmp_path, monkeypatch):
    store = tmp_path / "s.sqlite"
    settles = []
    real = sweep_mod.settle_charge
    monkeypatch.setattr(sweep_mod, "settle_charge", lambda cfg: settles.append(cfg) or real(cfg))
    run_sweep(SHARED_RUNS[:1], 0.01, store=store, workers=1, progress=False)
    assert settles == []  # one run: it settles itself
    recs = run_sweep(SHARED_RUNS, 0.01, store=store, workers=1, progress=False)
    # Entries 1 and 3 are still to make and share a settle; 0 is stored, 2 is a group of one.
    assert [r.reused for r in recs] == [True, False, False, False]
    assert len(settles) == 1 and settles[0].seed == SHARED.seed
    assert sweep_mod._start_groups([(str(k), c.resolved()) for k, c in enumerate(SHARED_RUNS)], {}) == [(None, ["0", "1", "3"])]
    no_settle = [(str(s), SHARED.with_(speed_rpm=s, settle_seconds=0.0).resolved()) for s in (200, 300)]
    assert sweep_mod._start_groups(no_settle, {}) == []


def test_a_failed_settle_fails_each_run_of_its_group_alone(tmp_path):
    store = tmp_path / "s.sqlite"
    good = BASE.with_(speed_rpm=300.0)
    bad = BASE.with_(speed_rpm=400.0, max_overlap_fraction=1e-4)  # trips the overlap guard at once
    with pytest.raises(InstabilityError, match=r"sweep entry 1 \(speed_rpm=400\).*unstable.*\(1 more runs failed\)"):
        run_sweep([good, bad, good.with_(speed_rpm=200.0), bad.with_(speed_rpm=500.0)], SECONDS, store=store, workers=2, progress=False)
    with ResultStore(store) as st:
        assert sorted(r.config.speed_rpm for r in st.records()) == [200.0, 300.0]


def test_a_settled_charge_continues_only_a_run_of_the_same_charge():
    from planetmill import _core
    from planetmill.exceptions import StateError
    from planetmill.simulate import settle_charge

    charge = settle_charge(SHARED.with_(speed_rpm=250.0))
    with pytest.raises(StateError, match=r"seed = 1 there, 2 here.*only speed_rpm and ramp_seconds"):
        simulate(SHARED.with_(seed=2), seconds=0.001, settled=charge)
    with pytest.raises(ConfigError, match="speed_rpm"):
        _core.Mill.from_settled({**SHARED.resolved().core_dict(), "speed_rpm": -5.0}, charge)
    milled = _core.Mill(SHARED.resolved().core_dict())
    milled.run(0.001)
    with pytest.raises(StateError, match="not a settled charge"):
        _core.Mill.from_settled(SHARED.resolved().core_dict(), {**charge, **milled.state()})
    with pytest.raises(StateError, match="not settled yet|has not settled"):
        milled.settle_shared()


def test_sweep_table_prints_mean_and_steady_power_each_with_its_own_error():
    # Issue 13 item 2: the table printed 'power_w +- power_sem_w', the SEM of another quantity.
    from planetmill.sweep import format_table, speed_sweep

    (rec,) = speed_sweep(MillConfig(settle_seconds=0.02), [300.0], seconds=0.05, workers=1, progress=False)
    s = rec.summary
    head, _units, row = format_table([rec]).splitlines()
    assert "mean power" in head and "steady power" in head
    cells = row.split()
    assert [float(c) for c in cells[1:5]] == pytest.approx(
        [s["power_mean_w"], s["power_mean_sem_w"], s["power_steady_w"], s["power_steady_sem_w"]], abs=0.006)
    assert s["power_mean_w"] == s["power_w"]


# -- issue 24: a --scheduler that is not a Dask scheduler, a script without its main guard ------


@pytest.fixture
def web_server():
    """A plain HTTP server on 127.0.0.1 (it waits for a request, as the Dask dashboard does)."""
    import http.server
    import threading

    server = http.server.HTTPServer(("127.0.0.1", 0), http.server.SimpleHTTPRequestHandler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"tcp://127.0.0.1:{server.server_address[1]}"
    server.shutdown()
    server.server_close()


@pytest.fixture
def banner_server():
    """A TCP server on 127.0.0.1 that greets with a line of text, which Dask would read as a
    message of 3.07 EiB."""
    import socket
    import threading

    sock = socket.create_server(("127.0.0.1", 0))
    stop = threading.Event()

    def serve():
        sock.settimeout(0.2)
        while not stop.is_set():
            try:
                conn, _ = sock.accept()
            except OSError:
                continue
            with conn:
                conn.sendall(b"HTTP/1.1 400 Bad Request\r\n\r\n")

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    yield f"tcp://127.0.0.1:{sock.getsockname()[1]}"
    stop.set()
    thread.join()
    sock.close()


@pytest.mark.parametrize("server", ["web_server", "banner_server"])
def test_cli_scheduler_that_is_not_dask_exits_2(server, request, capsys, monkeypatch):
    pytest.importorskip("dask.distributed")
    address = request.getfixturevalue(server)
    monkeypatch.setattr(sweep_mod, "DASK_GREETING_TIMEOUT", 1.0)
    code, out, err = run_cli(["sweep", "--speeds", "200", "--seconds", str(SECONDS), "--scheduler", address, "--no-progress"], capsys)
    assert code == 2 and out == ""
    assert f"--scheduler {address}: not a Dask scheduler" in err and err.count("\n") == 1


def test_a_real_scheduler_passes_the_greeting_check(dask_address):
    sweep_mod._check_dask_greeting(dask_address)  # no error: it greets as a scheduler


def test_a_script_without_its_main_guard_is_told_so(tmp_path):
    # The docs/sweeps.md snippet pasted as it was died in multiprocessing bootstrap errors and
    # "worker processes died 4 times in a row".
    script = tmp_path / "my_sweep.py"
    script.write_text(
        "from planetmill import MillConfig\n"
        "from planetmill.sweep import speed_sweep\n"
        f"runs = speed_sweep(MillConfig(settle_seconds=0.01), (200, 300), seconds={SECONDS}, workers=2, progress=False)\n"
    )
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert p.returncode == 1
    assert f"{script} starts the sweep at its top level" in p.stderr
    assert 'if __name__ == "__main__":' in p.stderr and "bootstrapping" not in p.stderr
    # Under the guard, as docs/sweeps.md now shows it, the same sweep runs.
    body = script.read_text().splitlines()
    script.write_text("\n".join(body[:2] + ['if __name__ == "__main__":', "    " + body[2], "    print(len(runs))"]) + "\n")
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert p.returncode == 0 and p.stdout.strip() == "2", p.stderr


def test_the_docs_sweep_snippet_has_its_main_guard():
    text = (ROOT / "docs" / "sweeps.md").read_text(encoding="utf-8")
    snippet = text.split("```python\n", 1)[1].split("```", 1)[0]
    calls = [line for line in snippet.splitlines() if "_sweep(" in line and not line.lstrip().startswith(("#", "from"))]
    assert calls and all(line.startswith("    ") for line in calls)
    assert 'if __name__ == "__main__":' in snippet


# -- runs of one start stepped together in lanes (issue 23) -----------------------------------------

#: A small sweep of two start groups: four speeds sharing a settle, and four local dampings
#: continuing one milled charge (local damping leaves the default step alone: one lane shape).
LANED_BASE = MillConfig(settle_seconds=0.01)
LANED_START = MilledStart(LANED_BASE.with_(speed_rpm=300.0), 0.01)
LANED_RUNS = [LANED_BASE.with_(speed_rpm=s) for s in (200.0, 300.0, 400.0, 500.0)] + [
    LANED_BASE.with_(speed_rpm=300.0, local_damping=ld) for ld in (0.0, 0.1, 0.3, 0.6)
]
LANED_STARTS = [None] * 4 + [LANED_START] * 4


def test_a_batch_job_makes_the_records_of_one_run_jobs_bit_for_bit(monkeypatch):
    from planetmill import _core
    from planetmill.simulate import milled_charge, settle_charge

    lane_steps = []
    real = _core.mill_many

    def counting(mills, *args):
        out = real(mills, *args)
        lane_steps.extend(m.lane_steps for m in mills)
        return out

    monkeypatch.setattr(_core, "mill_many", counting)
    before = _core.uses_lanes()
    _core.allow_lanes(True)
    try:
        settled = settle_charge(LANED_RUNS[0])
        charge = milled_charge(LANED_START)
        bad = LANED_BASE.with_(speed_rpm=300.0, max_overlap_fraction=1e-4)  # trips the overlap guard at once
        cases = [(LANED_RUNS[:4], settled, None), (LANED_RUNS[4:] + [bad], charge, LANED_START), (LANED_RUNS[4:6], None, LANED_START)]
        for configs, made, start in cases:
            keys = [f"k{i}" for i in range(len(configs))]
            lane_steps.clear()
            batch = sweep_mod._simulate_batch(keys, [c.resolved() for c in configs], SECONDS, 1e-3, made, start)
            assert all(n > 0 for n in lane_steps[:4 if len(configs) > 2 else 2])
            for key, cfg, out in zip(keys, configs, batch):
                if cfg is bad:
                    with pytest.raises(InstabilityError) as err:
                        sweep_mod._simulate_record(key, cfg.resolved(), SECONDS, 1e-3, start=made)
                    assert isinstance(out, InstabilityError) and str(out) == str(err.value)
                    continue
                args = {"settled": made} if start is None else {"start": made or start}
                version, alone = sweep_mod._simulate_record(key, cfg.resolved(), SECONDS, 1e-3, **args)
                assert out[0] == version
                assert_same_runs([out[1]], [alone])
                assert out[1].start == alone.start and out[1].config == alone.config
    finally:
        _core.allow_lanes(before)


def test_the_process_pool_hands_a_worker_the_runs_of_one_start_together(tmp_path, monkeypatch):
    from planetmill import _core

    monkeypatch.setattr(_core, "uses_lanes", lambda: True)
    # Four runs a job while there are four a worker left; three lanes pay, two do not.
    assert [sweep_mod.runs_per_job(n, 2) for n in (100, 8, 7, 6, 5, 4, 1)] == [4, 4, 3, 3, 1, 1, 1]
    todo = [(str(i), c.resolved()) for i, c in enumerate(LANED_RUNS)]
    plan = sweep_mod._Plan(todo, SECONDS, 1e-3, {str(i): s for i, s in enumerate(LANED_STARTS) if s is not None})
    assert [keys for _, keys in plan.groups] == [["0", "1", "2", "3"], ["4", "5", "6", "7"]]
    ok = (sweep_mod.CODE_VERSION, None)
    assert plan.settled(0, ok, 4)[0] == [("batch", ("0", "1", "2", "3"), None)]
    assert plan.settled(1, ok, 3)[0] == [("batch", ("4", "5", "6"), None), ("run", "7", None)]
    assert plan.settled(0, ok, 1)[0] == [("run", k, None) for k in "0123"]
    assert plan.settled(0, ok, 2)[0] == [("run", k, None) for k in "0123"]
    # Runs that cannot share lanes (another step) are not put in one job.
    mixed = [(str(i), LANED_BASE.with_(speed_rpm=300.0, dt=dt).resolved()) for i, dt in enumerate((2e-7, 1e-7, 2e-7, 2e-7))]
    mixed_plan = sweep_mod._Plan(mixed, SECONDS, 1e-3, dict.fromkeys("0123", LANED_START))
    assert mixed_plan.settled(0, ok, 4)[0] == [("batch", ("0", "2", "3"), None), ("run", "1", None)]
    # End to end: the store holds what the one-run path (serial) gives, bit for bit.
    monkeypatch.undo()
    serial = run_sweep(LANED_RUNS, SECONDS, workers=1, progress=False, starts=LANED_STARTS)
    store = tmp_path / "s.sqlite"
    handed: list = []
    real = sweep_mod._Plan.settled
    monkeypatch.setattr(sweep_mod._Plan, "settled", lambda self, *a: handed.extend(real(self, *a)[0]) or real(self, *a))
    pooled = run_sweep(LANED_RUNS, SECONDS, workers=2, progress=False, starts=LANED_STARTS, store=store)
    if _core.uses_lanes():  # a CPU with AVX2: the first group's four runs go to one worker
        assert [len(j[1]) for j in handed if j[0] == "batch"][:1] == [4], handed
    assert_same_runs(pooled, serial)
    with ResultStore(store) as st:
        assert_same_runs([st.get(r.key) for r in serial], serial)


#: The Hertz–Mindlin counterpart (issue 22): four speeds sharing a settle, and four restitutions
#: continuing one milled charge, at one step (the recommended step of the lowest restitution:
#: the restitution sets the dashpot and so the recommended step).
HERTZ_BASE = MillConfig(contact_law="hertz_mindlin", settle_seconds=0.01)
HERTZ_BASE = HERTZ_BASE.with_(dt=HERTZ_BASE.with_(ball_restitution=0.5, wall_restitution=0.5).resolved().step_s)
HERTZ_START = MilledStart(HERTZ_BASE.with_(speed_rpm=300.0), 0.01)
HERTZ_RUNS = [HERTZ_BASE.with_(speed_rpm=s) for s in (200.0, 300.0, 450.0, 600.0)] + [
    HERTZ_BASE.with_(speed_rpm=300.0, ball_restitution=e, wall_restitution=w) for e, w in ((0.5, 0.6), (0.7, 0.5), (0.9, 0.8), (0.95, 0.9))
]


def test_hertz_runs_share_lanes_by_law_and_a_batch_job_makes_their_one_run_records_bit_for_bit(monkeypatch):
    from planetmill import _core
    from planetmill.simulate import milled_charge, settle_charge

    # The lane key takes either law and tells them apart.
    linear_key, hertz_key = sweep_mod._lane_key(MillConfig().resolved()), sweep_mod._lane_key(HERTZ_BASE.resolved())
    assert linear_key is not None and hertz_key is not None and linear_key != hertz_key
    assert sweep_mod._lane_key(MillConfig(dt=HERTZ_BASE.step_s).resolved()) != hertz_key  # one step, two laws
    lane_steps = []
    real = _core.mill_many

    def counting(mills, *args):
        out = real(mills, *args)
        lane_steps.extend(m.lane_steps for m in mills)
        return out

    monkeypatch.setattr(_core, "mill_many", counting)
    before = _core.uses_lanes()
    _core.allow_lanes(True)
    try:
        settled = settle_charge(HERTZ_RUNS[0])
        charge = milled_charge(HERTZ_START)
        for configs, made, start in [(HERTZ_RUNS[:4], settled, None), (HERTZ_RUNS[4:], charge, HERTZ_START)]:
            keys = [f"h{i}" for i in range(len(configs))]
            lane_steps.clear()
            batch = sweep_mod._simulate_batch(keys, [c.resolved() for c in configs], SECONDS, 1e-3, made, start)
            assert len(lane_steps) == 4 and all(n > 0 for n in lane_steps), lane_steps
            for key, cfg, out in zip(keys, configs, batch):
                args = {"settled": made} if start is None else {"start": made or start}
                version, alone = sweep_mod._simulate_record(key, cfg.resolved(), SECONDS, 1e-3, **args)
                assert out[0] == version
                assert_same_runs([out[1]], [alone])
                assert out[1].start == alone.start and out[1].config == alone.config
    finally:
        _core.allow_lanes(before)
    # A sweep plans Hertz runs of one start into batch jobs, and linear ones apart from them.
    todo = [(str(i), c.resolved()) for i, c in enumerate(HERTZ_RUNS[:4])] + [("L", HERTZ_BASE.with_(contact_law="linear", speed_rpm=300.0).resolved())]
    plan = sweep_mod._Plan(todo, SECONDS, 1e-3)
    jobs = [j for g in range(len(plan.groups)) for j in plan.settled(g, (sweep_mod.CODE_VERSION, None), 4)[0]]
    assert ("batch", ("0", "1", "2", "3"), None) in jobs and all("L" not in j[1] for j in jobs if j[0] == "batch"), jobs
