"""Sweeps that resume: ``planetmill sweep --store`` killed at random moments (SIGKILL or SIGINT of
the sweep process, SIGKILL of a worker process) and started again with the same command.

After every kill the store is checked: every row decodes (no half-written run), the runs stored
before are still there and were not written again (same created_at), no worker process is left
running. The final, uninterrupted restart must make only the missing runs, and every run must be
bit-identical to an uninterrupted serial sweep of the same settings.

The fast test runs 3 episodes (8 kills); ``-m slow`` runs 10 episodes on more runs.
"""

from __future__ import annotations

import json
import os
import random
import signal
import sqlite3
import subprocess
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from planetmill import MillConfig
from planetmill.store import ResultStore
from planetmill.sweep import comparable, speed_sweep

psutil = pytest.importorskip("psutil")

SECONDS = 0.02
SETTLE = 0.01


@dataclass
class Trial:
    kind: str
    after_runs: int  # killed once this many runs were stored (-1: at a moment from the start)
    delay: float
    returncode: int
    stored_before: int
    stored_after: int


@dataclass
class Episode:
    trials: list[Trial] = field(default_factory=list)
    reused_at_end: int = 0


def command(store: Path, speeds: list[float]) -> list[str]:
    return [
        sys.executable, "-m", "planetmill.cli", "sweep", "--speeds", *(f"{s:g}" for s in speeds),
        "--seconds", str(SECONDS), "--settle", str(SETTLE), "--workers", "2", "--no-progress", "--json",
        "--store", str(store),
    ]  # fmt: skip


def stored(store: Path) -> dict[str, float]:
    """key -> created_at of every row, after checking that every row reads back whole."""
    if not store.exists():
        return {}
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a damaged row warns: make it fail the test
        with ResultStore(store) as st:
            records = st.records()
    con = sqlite3.connect(store)
    rows = dict(con.execute("SELECT key, created_at FROM runs").fetchall())
    con.close()
    assert sorted(rows) == sorted(r.key for r in records)
    return rows


def has_opened(proc: psutil.Process, store: Path) -> bool:
    try:
        return any(Path(f.path) == store for f in proc.open_files())
    except (psutil.NoSuchProcess, psutil.AccessDenied):
        return False


def wait_for(cond, timeout: float = 30.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.01)
    return False


def workers_of(proc: psutil.Process) -> list[psutil.Process]:
    """The worker processes: the forkserver's children (the sweep's grandchildren)."""
    try:
        kids = proc.children(recursive=True)
    except psutil.NoSuchProcess:
        return []
    out = []
    for k in kids:
        try:
            if k.ppid() != proc.pid:
                out.append(k)
        except psutil.NoSuchProcess:
            pass
    return out


def rows(store: Path) -> int:
    """How many runs the store holds now (read-only; 0 before the file exists)."""
    if not store.exists():
        return 0
    try:
        con = sqlite3.connect(f"file:{store}?mode=ro", uri=True, timeout=5)
        try:
            return con.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
        finally:
            con.close()
    except sqlite3.Error:
        return 0


def kill_trial(cmd: list[str], store: Path, kind: str, rng: random.Random, n_runs: int) -> Trial:
    """Start the sweep and kill it (or one of its workers) at a random moment: a random
    number of runs into the sweep plus a random fraction of a run, or, for a quarter of the
    SIGKILLs, any moment from the start (interpreter start-up included)."""
    before = stored(store)
    env = dict(os.environ, PYTHONFAULTHANDLER="1")
    # SIGINT's default restored in the child: a runner that starts the suite in the background
    # hands it SIGINT ignored, and Python then keeps it ignored (no KeyboardInterrupt to test).
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True, env=env,
                         preexec_fn=_default_sigint)  # noqa: PLW1509 - it only resets one signal disposition
    proc = psutil.Process(p.pid)
    target = rng.randint(len(before), n_runs - 1)
    if kind == "SIGKILL" and rng.random() < 0.25:
        target = -1
        delay = rng.uniform(0.0, 1.5)
        time.sleep(delay)
    else:
        if kind == "SIGINT":  # Ctrl-C during interpreter start-up is Python's business, not ours
            assert wait_for(lambda: has_opened(proc, store) or p.poll() is not None)
        assert wait_for(lambda: rows(store) >= target or p.poll() is not None)
        delay = rng.uniform(0.0, 0.15)
        time.sleep(delay)
    kids = [] if p.poll() is not None else proc.children(recursive=True)
    if kind == "SIGKILL":
        p.send_signal(signal.SIGKILL)
    elif kind == "SIGINT":
        p.send_signal(signal.SIGINT)
    elif kind == "worker":
        assert wait_for(lambda: bool(workers_of(proc)) or p.poll() is not None)
        victims = workers_of(proc)
        if victims:
            victims[0].kill()
    try:
        _out, err = p.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGABRT)  # faulthandler prints where each thread waits
        _out, err = p.communicate(timeout=10)
        os.killpg(p.pid, signal.SIGKILL)
        pytest.fail(f"{kind} after {delay:.2f} s: the sweep hung\n{err.decode()[-6000:]}")
    rc = p.returncode
    after = stored(store)
    expected = {"SIGKILL": (0, -9), "SIGINT": (0, 130), "worker": (0,)}[kind]
    if kind == "SIGINT" and len(after) == n_runs and not err:
        # The sweep had finished and the interpreter was exiting: Python gives SIGINT back its
        # default action during finalization, so a Ctrl-C then ends the process by the signal.
        expected = (0, 130, -signal.SIGINT)
    assert rc in expected, f"{kind} after {delay:.2f} s: exit {rc}, {len(after)} of {n_runs} runs stored\n{err.decode()}"
    assert b"Traceback" not in err, err.decode()
    # No worker outlives the sweep (they watch their parent).
    _, alive = psutil.wait_procs(kids, timeout=10)
    assert not alive, f"{kind}: processes left running: {alive}"
    assert set(before) <= set(after), "a stored run was lost"
    assert all(after[k] == t for k, t in before.items()), "a stored run was written again"
    return Trial(kind, target, delay, rc, len(before), len(after))


@pytest.fixture(scope="module")
def reference_cache():
    return {}


def reference(speeds, cache):
    """An uninterrupted serial sweep of the same settings, as the CLI builds them."""
    key = tuple(speeds)
    if key not in cache:
        base = MillConfig().with_(settle_seconds=SETTLE)
        cache[key] = speed_sweep(base, speeds, seconds=SECONDS, workers=1, progress=False)
    return cache[key]


def episode(tmp: Path, speeds, kinds, rng, cache) -> Episode:
    store = tmp / f"sweep-{rng.randrange(10**9)}.sqlite"
    cmd = command(store, speeds)
    ep = Episode()
    for kind in kinds:
        if len(stored(store)) == len(speeds):
            break  # the last trial's sweep finished before its kill: nothing left to interrupt
        ep.trials.append(kill_trial(cmd, store, kind, rng, len(speeds)))
    before = stored(store)
    done = subprocess.run(cmd, capture_output=True, timeout=120)
    assert done.returncode == 0, done.stderr.decode()
    runs = json.loads(done.stdout)["runs"]
    after = stored(store)
    ref = reference(speeds, cache)
    assert [r["key"] for r in runs] == [r.key for r in ref]
    assert sorted(after) == sorted(r.key for r in ref)  # every run present, once
    # Only the missing runs were made; the stored ones were reused, not rewritten.
    assert [r["reused"] for r in runs] == [r.key in before for r in ref]
    assert all(after[k] == t for k, t in before.items())
    ep.reused_at_end = sum(r["reused"] for r in runs)
    with ResultStore(store) as st:
        for r in ref:
            got = st.get(r.key)
            assert json.dumps(comparable(got.summary), sort_keys=True) == json.dumps(
                comparable(r.summary), sort_keys=True
            )
            for name, arr in r.series.items():
                assert np.array_equal(got.series[name], arr), name
    return ep


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def report(episodes: list[Episode]) -> str:
    lines = []
    for i, ep in enumerate(episodes):
        parts = [
            f"{t.kind}@{'start' if t.after_runs < 0 else f'{t.after_runs} runs'}+{t.delay:.2f}s rc={t.returncode} "
            f"stored {t.stored_before}->{t.stored_after}"
            for t in ep.trials
        ]
        lines.append(f"episode {i}: " + "; ".join(parts) + f"; final run reused {ep.reused_at_end}")
    return "\n".join(lines)


def test_killed_sweeps_resume_without_loss_or_duplicates(tmp_path, reference_cache):
    rng = random.Random(20261214)
    # 12 runs on 2 workers: two jobs of four runs stepped in lanes (their 8 rows land together),
    # then 4 one-run jobs, so a kill after the first 8 rows finds the sweep part-way.
    speeds = [float(s) for s in range(150, 510, 30)]
    plans = [["SIGKILL", "SIGINT"], ["worker", "SIGKILL", "SIGINT"], ["SIGINT", "SIGKILL", "SIGKILL"]]
    episodes = [episode(tmp_path, speeds, kinds, rng, reference_cache) for kinds in plans]
    print(report(episodes))
    trials = [t for ep in episodes for t in ep.trials]
    # The kills did land mid-sweep: some trial stopped with part of the runs stored.
    assert any(0 < t.stored_after < len(speeds) for t in trials), report(episodes)


@pytest.mark.slow
def test_killed_sweeps_resume_many_times(tmp_path, reference_cache):
    rng = random.Random(int(os.environ.get("PLANETMILL_RESUME_SEED", "7")))
    speeds = [float(s) for s in range(150, 560, 30)]
    episodes = []
    for _ in range(10):
        kinds = [rng.choice(["SIGKILL", "SIGKILL", "SIGINT", "worker"]) for _ in range(rng.randint(2, 5))]
        episodes.append(episode(tmp_path, speeds, kinds, rng, reference_cache))
    print(report(episodes))
    assert any(0 < t.stored_after < len(speeds) for ep in episodes for t in ep.trials)
