"""The results store: keys, round trips, no duplicates, damaged rows, foreign files, and several
processes writing at once."""

from __future__ import annotations

import hashlib
import json
import math
import multiprocessing
import sqlite3
import warnings
from pathlib import Path

import numpy as np
import planetmill
import pytest
from planetmill import MillConfig, _core
from planetmill import store as store_mod
from planetmill.exceptions import DataError
from planetmill.simulate import simulate
from planetmill.store import CODE_VERSION, ResultStore, RunRecord, run_key

SHORT = MillConfig(speed_rpm=300.0, settle_seconds=0.01)
SECONDS = 0.01
SI = 1e-3


def same_summary(a: dict, b: dict) -> bool:
    """Equal, NaN equal to NaN (json round trips NaN exactly)."""
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


@pytest.fixture(scope="module")
def real_run() -> RunRecord:
    r = simulate(SHORT, seconds=SECONDS, sample_interval=SI)
    return RunRecord(run_key(SHORT, SECONDS, SI), r.config, SECONDS, SI, r.summary, r.series)


def synthetic(seed: int, tag: float = 0.0, n: int = 50) -> RunRecord:
    """A record with a real key (the store checks keys against settings) and made-up series in
    which every value equals ``tag``, so that a row mixed from two writers would show."""
    cfg = SHORT.with_(seed=seed)
    series = {"time": np.full(n, tag), "wall_work": np.full(n, tag), "kinetic": np.full(n, tag)}
    return RunRecord(run_key(cfg, SECONDS, SI), cfg.resolved(), SECONDS, SI, {"tag": tag, "seed": seed}, series)


def test_code_version_is_package_version_and_core_hash():
    core = hashlib.sha256(Path(_core.__file__).read_bytes()).hexdigest()[:12]
    assert CODE_VERSION.startswith(planetmill.__version__ + "+" + core)


def test_key_ignores_spelling_but_not_settings():
    k = run_key(SHORT, SECONDS, SI)
    assert len(k) == 64 and int(k, 16) >= 0
    # The same run written differently: int speed, dt given as the recommended value, extras.
    assert run_key(SHORT.with_(speed_rpm=300), SECONDS, SI) == k
    assert run_key(SHORT.with_(dt=SHORT.resolved().dt), SECONDS, SI) == k
    assert run_key(SHORT.with_(extra={"note": "x"}), SECONDS, SI) == k
    others = [
        run_key(SHORT.with_(speed_rpm=300.0000001), SECONDS, SI),
        run_key(SHORT.with_(viscous_normal=0.5), SECONDS, SI),
        run_key(SHORT.with_(seed=2), SECONDS, SI),
        run_key(SHORT.with_(dt=2e-7), SECONDS, SI),
        run_key(SHORT, 0.02, SI),
        run_key(SHORT, SECONDS, 2e-3),
    ]
    assert len(set(others + [k])) == len(others) + 1


def test_key_depends_on_code_version(monkeypatch):
    k = run_key(SHORT, SECONDS, SI)
    monkeypatch.setattr(store_mod, "CODE_VERSION", CODE_VERSION + "-other")
    assert run_key(SHORT, SECONDS, SI) != k


def test_key_refuses_bad_run_settings():
    with pytest.raises(ValueError, match="seconds"):
        run_key(SHORT, 0.0, SI)
    with pytest.raises(ValueError, match="sample_interval"):
        run_key(SHORT, SECONDS, float("nan"))


def test_round_trip_is_exact(tmp_path, real_run):
    with ResultStore(tmp_path / "s.sqlite") as st:
        assert st.get(real_run.key) is None
        st.put(real_run)
    with ResultStore(tmp_path / "s.sqlite") as st:  # a new connection reads what the first wrote
        assert st.keys() == [real_run.key]
        got = st.get(real_run.key)
    assert got is not None and got.reused
    assert got.config == real_run.config
    assert (got.seconds, got.sample_interval) == (SECONDS, SI)
    assert same_summary(got.summary, real_run.summary)
    assert set(got.series) == set(real_run.series)
    for name, arr in real_run.series.items():
        assert got.series[name].dtype == arr.dtype
        assert np.array_equal(got.series[name], arr)


def test_wal_mode_and_schema(tmp_path, real_run):
    path = tmp_path / "s.sqlite"
    ResultStore(path).close()
    con = sqlite3.connect(path)
    assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert con.execute("SELECT value FROM planetmill_meta WHERE name='schema_version'").fetchone()[0] == "2"
    con.close()


def test_second_put_keeps_the_first(tmp_path):
    a = synthetic(seed=7, tag=1.0)
    b = synthetic(seed=7, tag=2.0)
    assert a.key == b.key
    with ResultStore(tmp_path / "s.sqlite") as st:
        st.put(a)
        st.put(b)
        assert len(st) == 1
        assert st.get(a.key).summary["tag"] == 1.0
        assert np.all(st.get(a.key).series["time"] == 1.0)


def test_never_returns_a_run_made_with_other_settings(tmp_path, real_run, monkeypatch):
    path = tmp_path / "s.sqlite"
    with ResultStore(path) as st:
        st.put(real_run)
        for cfg, sec, si in [
            (SHORT.with_(speed_rpm=301.0), SECONDS, SI),
            (SHORT.with_(local_damping=0.3), SECONDS, SI),
            (SHORT, 0.02, SI),
            (SHORT, SECONDS, 5e-4),
        ]:
            assert st.get(run_key(cfg, sec, si)) is None
    # Other code: the run is invisible (not returned, not listed) to it.
    monkeypatch.setattr(store_mod, "CODE_VERSION", CODE_VERSION + "-other")
    with ResultStore(path) as st:
        assert st.keys() == [] and st.records() == [] and len(st) == 0
        assert st.get(real_run.key) is None


def test_row_whose_settings_do_not_match_its_key_is_refused(tmp_path, real_run):
    path = tmp_path / "s.sqlite"
    with ResultStore(path) as st:
        st.put(real_run)
    con = sqlite3.connect(path)
    cfg = json.loads(con.execute("SELECT config_json FROM runs").fetchone()[0])
    cfg["speed_rpm"] = 500.0
    con.execute("UPDATE runs SET config_json = ?", (json.dumps(cfg),))
    con.commit()
    con.close()
    with ResultStore(path) as st, pytest.warns(RuntimeWarning, match="do not match its key"):
        assert st.get(real_run.key) is None


@pytest.mark.parametrize("damage", ["random bytes", "truncated, checksum fixed", "summary"])
def test_damaged_row_is_absent_with_a_warning_and_replaced_by_put(tmp_path, real_run, damage):
    path = tmp_path / "s.sqlite"
    with ResultStore(path) as st:
        st.put(real_run)
    con = sqlite3.connect(path)
    blob = con.execute("SELECT series FROM runs").fetchone()[0]
    if damage == "random bytes":
        con.execute("UPDATE runs SET series = ?", (bytes(np.random.default_rng(0).integers(0, 256, 500, dtype=np.uint8)),))
    elif damage == "truncated, checksum fixed":
        cut = blob[: len(blob) // 2]
        con.execute("UPDATE runs SET series = ?, series_sha256 = ?", (cut, hashlib.sha256(cut).hexdigest()))
    else:
        con.execute("UPDATE runs SET summary_json = '{\"power_w\": 1.'")
    con.commit()
    con.close()
    with ResultStore(path) as st:
        with pytest.warns(RuntimeWarning, match="damaged"):
            assert st.get(real_run.key) is None
        with pytest.warns(RuntimeWarning, match="damaged"):
            assert st.records() == []
        st.put(real_run)  # the run made again replaces the damaged row
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            got = st.get(real_run.key)
        assert got is not None and same_summary(got.summary, real_run.summary)
        assert len(st) == 1


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _no_side_files(path: Path) -> bool:
    return not Path(str(path) + "-wal").exists() and not Path(str(path) + "-shm").exists()


def test_text_file_is_refused_and_untouched(tmp_path):
    path = tmp_path / "notes.txt"
    path.write_text("speed,power\n200,60\n")
    before = _digest(path)
    with pytest.raises(DataError, match=r"notes\.txt.*not an SQLite database"):
        ResultStore(path)
    assert _digest(path) == before and _no_side_files(path)


def test_sqlite_magic_then_garbage_is_refused(tmp_path):
    path = tmp_path / "broken.sqlite"
    path.write_bytes(b"SQLite format 3\x00" + bytes(range(256)) * 8)
    before = _digest(path)
    with pytest.raises(DataError, match=r"broken\.sqlite"):
        ResultStore(path)
    assert _digest(path) == before


def test_foreign_sqlite_database_is_refused_and_untouched(tmp_path):
    path = tmp_path / "other.db"
    con = sqlite3.connect(path)
    con.execute("CREATE TABLE runs (id INTEGER PRIMARY KEY, name TEXT)")
    con.execute("INSERT INTO runs (name) VALUES ('not ours')")
    con.commit()
    con.close()
    before = _digest(path)
    with pytest.raises(DataError, match=r"other\.db.*not a planetmill results store"):
        ResultStore(path)
    assert _digest(path) == before and _no_side_files(path)


def test_other_schema_version_is_refused(tmp_path):
    path = tmp_path / "s.sqlite"
    ResultStore(path).close()
    con = sqlite3.connect(path)
    con.execute("UPDATE planetmill_meta SET value = '99' WHERE name = 'schema_version'")
    con.commit()
    con.close()
    with pytest.raises(DataError, match=r"s\.sqlite has schema version 99.*reads version 2"):
        ResultStore(path)


def test_a_version_1_store_gains_the_start_column_and_keeps_its_runs(tmp_path, real_run):
    # Version 1 (before runs could continue a milled charge) had no start_json column.
    path = tmp_path / "v1.sqlite"
    with ResultStore(path) as st:
        st.put(real_run)
    con = sqlite3.connect(path)
    con.execute("ALTER TABLE runs DROP COLUMN start_json")
    con.execute("UPDATE planetmill_meta SET value = '1' WHERE name = 'schema_version'")
    con.commit()
    con.close()
    with ResultStore(path) as st:
        assert st.keys() == [real_run.key] and same_summary(st.get(real_run.key).summary, real_run.summary)
    con = sqlite3.connect(path)
    assert con.execute("SELECT value FROM planetmill_meta WHERE name = 'schema_version'").fetchone() == ("2",)
    assert "start_json" in {r[1] for r in con.execute("PRAGMA table_info(runs)")}
    con.close()


def test_directory_and_missing_directory_are_refused(tmp_path):
    with pytest.raises(DataError, match="is a directory"):
        ResultStore(tmp_path)
    with pytest.raises(DataError, match="does not exist"):
        ResultStore(tmp_path / "nowhere" / "s.sqlite")


def test_empty_file_becomes_a_store(tmp_path):
    path = tmp_path / "empty.sqlite"
    path.touch()
    with ResultStore(path) as st:
        st.put(synthetic(seed=3))
        assert len(st) == 1


def _writer(path: str, writer: int, seeds: list[int], barrier) -> None:
    barrier.wait()
    with ResultStore(path) as st:
        for s in seeds:
            st.put(synthetic(seed=s, tag=float(writer), n=2000))


def test_several_processes_writing_at_once(tmp_path):
    """Four processes put overlapping sets of runs at the same moment: every run is stored once,
    whole (all its values from one writer), and nothing fails with 'database is locked'."""
    path = str(tmp_path / "s.sqlite")
    ResultStore(path).close()
    ctx = multiprocessing.get_context("forkserver")
    barrier = ctx.Barrier(4)
    plans = {w: [(w * 3 + i) % 12 + 100 for i in range(9)] for w in range(4)}
    procs = [ctx.Process(target=_writer, args=(path, w, seeds, barrier)) for w, seeds in plans.items()]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
    assert [p.exitcode for p in procs] == [0, 0, 0, 0]
    expected = {synthetic(seed=s).key for seeds in plans.values() for s in seeds}
    with ResultStore(path) as st, warnings.catch_warnings():
        warnings.simplefilter("error")
        recs = st.records()
    assert sorted(r.key for r in recs) == sorted(expected)
    for r in recs:
        tag = r.summary["tag"]
        assert r.summary["seed"] in plans[int(tag)]  # written by a writer that had it
        assert all(np.all(a == tag) for a in r.series.values())
    con = sqlite3.connect(path)
    assert con.execute("SELECT COUNT(*), COUNT(DISTINCT key) FROM runs").fetchone() == (len(expected), len(expected))
    con.close()


def test_nan_summary_values_survive(tmp_path):
    rec = synthetic(seed=5)
    rec.summary["power_sem_w"] = float("nan")
    with ResultStore(tmp_path / "s.sqlite") as st:
        st.put(rec)
        assert math.isnan(st.get(rec.key).summary["power_sem_w"])
