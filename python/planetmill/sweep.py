"""Many simulations at once: speed sweeps on local processes or a Dask cluster, each finished run
written to the results store (``planetmill.store``) as soon as it ends, so that a sweep killed at
any point and started again makes only the runs still missing.

    from planetmill import MillConfig
    from planetmill.sweep import speed_sweep

    if __name__ == "__main__":  # the worker processes import this script
        runs = speed_sweep(MillConfig(), speeds=(200, 300, 400, 500), seconds=2.0, store="runs.sqlite")
        for r in runs:
            print(r.summary["speed_rpm"], r.summary["power_w"], r.reused)

Each run is one call of ``planetmill.simulate.simulate`` (millions of steps in the Rust core);
the parallelism is one run per worker process, never a Python loop over time steps. Runs are
deterministic: the same config and seed give bit-identical summaries and series on any executor.
See docs/sweeps.md.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import os
import signal
import sys
import threading
import time
import warnings
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from multiprocessing.connection import wait as mp_wait
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from . import _core
from .config import MillConfig, check_run_time, run_settings
from .exceptions import ConfigError, PlanetmillError
from .simulate import (
    DEFAULT_SAMPLE_INTERVAL,
    MilledCharge,
    MilledStart,
    SimulationResult,
    milled_charge,
    settle_charge,
    settle_key,
    simulate,
    simulate_together,
)
from .store import CODE_VERSION, ResultStore, RunRecord, run_key

#: The paper's speeds [r/min].
DEFAULT_SPEEDS = (200.0, 300.0, 400.0, 500.0)
#: Summary keys that measure the machine, not the mill: they differ between equal runs.
#: ``neighbor_rebuilds`` is one: a run continued from a shared settle rebuilds its neighbour list
#: at other steps than one that settled alone, with the same results (docs/sweeps.md).
TIMING_KEYS = ("wall_seconds", "steps_per_second", "neighbor_rebuilds")
#: How long a sweep waits to reach a Dask scheduler before it gives up.
DASK_CONNECT_TIMEOUT = "10s"
#: How many worker processes may die in a row, with no run finished between, before a sweep gives up.
MAX_POOL_RESTARTS = 3


# -- the work one worker does ------------------------------------------------------------------


def _simulate_record(
    key: str,
    config: MillConfig,
    seconds: float,
    sample_interval: float,
    settled: dict[str, Any] | None = None,
    start: MilledStart | MilledCharge | None = None,
) -> tuple[str, RunRecord]:
    """One run, in whatever process or Dask worker executes it, continuing from the ``settled``
    charge of its settle group if given (else it settles itself), or from its milled ``start``
    (made already by its group, or made here). Returns the code version that made it too, so
    that a worker running other code is caught before its result is stored."""
    result = simulate(config, seconds=seconds, sample_interval=sample_interval, settled=settled, start=start)
    return CODE_VERSION, _record_of(key, result, seconds, sample_interval, start)


def _record_of(
    key: str, result: SimulationResult, seconds: float, sample_interval: float, start: MilledStart | MilledCharge | None
) -> RunRecord:
    """The store record of a finished run."""
    return RunRecord(
        key=key,
        config=result.config,
        seconds=float(seconds),
        sample_interval=float(sample_interval),
        summary=dict(result.summary),
        series={k: np.asarray(v) for k, v in result.series.items()},
        start=start.start if isinstance(start, MilledCharge) else start,
    )


def _simulate_batch(
    keys: list[str],
    configs: list[MillConfig],
    seconds: float,
    sample_interval: float,
    charge: Any,
    start: MilledStart | None,
) -> list[tuple[str, RunRecord] | BaseException]:
    """Up to ``_core.LANES`` runs of one start group as one job (local worker processes): each
    continues its group's ``charge`` (the settled charge, ``start`` None; or the milled charge
    of ``start``; None when other code made it: then the runs make their start themselves), and
    ``simulate_together`` steps them four at a time in SIMD lanes, on one thread. Each record is
    ``_simulate_record``'s for that run bit for bit but for the timings; per run, (code version,
    record) or the PlanetmillError it raised."""
    if start is None:
        results = simulate_together(configs, seconds, sample_interval, settled=charge)
    else:
        results = simulate_together(configs, seconds, sample_interval, start=charge or start)
    shared = charge or start if start is not None else None
    return [r if isinstance(r, BaseException) else (CODE_VERSION, _record_of(k, r, seconds, sample_interval, shared))
            for k, r in zip(keys, results)]


def _settle_record(config: MillConfig) -> tuple[str, dict[str, Any]]:
    """The settled charge shared by the runs of one settle group, with the code version that
    made it (a charge from other code is not used: the runs then settle themselves)."""
    return CODE_VERSION, settle_charge(config)


def _milled_record(start: MilledStart) -> tuple[str, MilledCharge]:
    """The milled charge shared by the runs of one start group, with the code version that made
    it (a charge from other code is not used: the runs then make it themselves)."""
    return CODE_VERSION, milled_charge(start)


def _simulate_after_start(
    key: str, config: MillConfig, seconds: float, sample_interval: float, made: tuple[str, Any], start: MilledStart | None
) -> tuple[str, RunRecord]:
    """``_simulate_record`` from the output of its group's ``_settle_record`` (``start`` None)
    or ``_milled_record`` (the Dask path, where it arrives as a dependency)."""
    charge = _usable(made)
    if start is None:
        return _simulate_record(key, config, seconds, sample_interval, settled=charge)
    return _simulate_record(key, config, seconds, sample_interval, start=charge or start)


def _alive(pid: int) -> bool:
    """Whether process ``pid`` still runs (a zombie, dead but not yet reaped, does not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # pragma: no cover - pid reused by another user's process
        return False
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            state = f.read().rsplit(b")", 1)[1].split()[0]
        return state not in (b"Z", b"X")
    except (OSError, IndexError):  # no /proc (macOS): os.kill had the answer
        return True


def _worker_init(main_pid: int) -> None:
    """Worker processes leave Ctrl-C to the sweep (which stops them) and exit by themselves
    if the sweep process dies (SIGKILL), instead of running on as orphans. (With forkserver a
    worker's parent is the server, which lives as long as its workers: so watch the sweep.)"""
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def watch() -> None:
        while _alive(main_pid):
            time.sleep(0.25)
        os._exit(1)

    threading.Thread(target=watch, name="planetmill-parent-watch", daemon=True).start()


def _mp_context() -> multiprocessing.context.BaseContext:
    """forkserver where available: workers fork from a clean server that has planetmill
    imported (fast start, no threads or locks inherited from the caller); spawn elsewhere.
    The server imports the summaries' pymbar (and its scipy.stats) too: ~2 s of CPU that every
    worker of every sweep paid again at its first summary, once a sweep, is then paid once a
    process (a loop starts a pool for each batch of runs)."""
    if "forkserver" in multiprocessing.get_all_start_methods():
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["planetmill.sweep", "pymbar.timeseries"])
        return ctx
    return multiprocessing.get_context("spawn")  # pragma: no cover - not Linux/macOS


# -- executors -----------------------------------------------------------------------------------

Todo = list[tuple[str, MillConfig]]
Finish = Callable[[str, Any], None]  # (key, (code_version, record) or an exception)
#: Groups of runs that share their start: (the milled start, or None for a shared settle; the
#: keys of its runs, two or more, in sweep order).
Groups = list[tuple[MilledStart | None, list[str]]]


def _start_groups(todo: Todo, start_of: dict[str, MilledStart]) -> Groups:
    """The runs to make that can share their start, two or more to a group: those that continue
    one milled charge (``start_of``), and, of the others, those whose configs differ only in
    speed_rpm and ramp_seconds (``settle_key``), which share a settle. A run on its own, or with
    no settle phase, makes its start (or none) inside its run as always."""
    by_key: dict[Any, tuple[MilledStart | None, list[str]]] = {}
    for key, cfg in todo:
        start = start_of.get(key)
        group: tuple[str, Any]
        if start is not None:
            group = ("milled", run_key(start.config, start.seconds, DEFAULT_SAMPLE_INTERVAL))
        elif cfg.settle_seconds > 0:
            group = ("settle", settle_key(cfg))
        else:
            continue
        by_key.setdefault(group, (start, []))[1].append(key)
    return [(start, keys) for start, keys in by_key.values() if len(keys) >= 2]


def _usable(out: Any) -> Any:
    """The charge of a settle's or a milled start's (code_version, charge), or None if other
    code made it."""
    version, charge = out
    return charge if version == CODE_VERSION else None


#: What a worker makes: ("run", key, its group's charge or None), ("settle", group index), a
#: group's start (its shared settle or its milled charge), or ("batch", keys, charge): up to
#: ``_core.LANES`` runs of one group stepped together in SIMD lanes (local processes only).
Job = tuple[Any, ...]


def _lane_key(cfg: MillConfig) -> tuple[Any, ...] | None:
    """What runs of one start group must share to step in the lanes of one group (the core's
    ``lanes::LaneShape``, as far as the config tells it: the runs of a group share the balls,
    the bowl and the step index already), or None for a run the lanes do not take (more than
    ``_core.MAX_LANE_BALLS`` balls): it runs alone. Either contact law runs in lanes, runs of
    one law in a group (the law is part of the key)."""
    if cfg.n_balls > _core.MAX_LANE_BALLS:
        return None
    return (cfg.contact_law, cfg.step_s, cfg.dashpot_mode, cfg.coulomb_normal, cfg.shear_history, cfg.tangential_spring,
            cfg.max_overlap_fraction)


def runs_per_job(unfinished: int, workers: int) -> int:
    """How many runs of a start group a local worker process gets as one job: four (the
    lanes' width, 1.27-1.35x the plain path per core) while the sweep has at least four runs
    left per worker, fewer towards its end so that no worker idles while another steps four
    (at most ``unfinished // workers``), and 1 where that is under ``MIN_LANES_PER_JOB`` or the
    lanes do not pay (``_core.uses_lanes()`` false: a CPU without AVX2)."""
    if not _core.uses_lanes():
        return 1
    n = min(_core.LANES, unfinished // max(1, workers))
    return n if n >= MIN_LANES_PER_JOB else 1


#: The fewest runs worth stepping together in one job (below, one run per job): a group of two
#: lanes steps slower than two plain runs (0.8-0.9x), one of three faster (1.1-1.2x), one of four
#: 1.3x (examples/profile_lanes, docs/performance.md).
MIN_LANES_PER_JOB = 3


class _Plan:
    """What a sweep makes, the same on every executor: one start job per group (a shared settle,
    or a milled charge), after which each run of the group continues from that charge, and a
    run job for every other run. The executors only decide where and when a job runs."""

    def __init__(self, todo: Todo, seconds: float, sample_interval: float, start_of: dict[str, MilledStart] | None = None):
        self.todo, self.seconds, self.sample_interval = todo, seconds, sample_interval
        self.start_of = start_of or {}
        self.groups = _start_groups(todo, self.start_of)
        self.config_of = dict(todo)
        grouped = {k for _, keys in self.groups for k in keys}
        self.lone = [k for k, _ in todo if k not in grouped]

    def first_jobs(self) -> list[Job]:
        """The jobs that wait for nothing: the group starts (their runs wait for them), then the
        runs that make their own start."""
        return [("settle", g) for g in range(len(self.groups))] + [("run", k, None) for k in self.lone]

    def call(self, job: Job) -> tuple[Callable[..., Any], tuple[Any, ...]]:
        """The function a job runs and its arguments (picklable, for a worker process)."""
        if job[0] == "settle":
            start, keys = self.groups[job[1]]
            return (_settle_record, (self.config_of[keys[0]],)) if start is None else (_milled_record, (start,))
        if job[0] == "batch":
            keys, charge = list(job[1]), job[2]
            configs = [self.config_of[k] for k in keys]
            return _simulate_batch, (keys, configs, self.seconds, self.sample_interval, charge, self.start_of.get(keys[0]))
        key, charge = job[1], job[2]
        start = self.start_of.get(key)
        args: tuple[Any, ...] = (key, self.config_of[key], self.seconds, self.sample_interval)
        if start is not None:
            return _simulate_record, args + (None, charge or start)
        return _simulate_record, (args + (charge,) if charge is not None else args)

    def settled(self, group: int, out: Any, per_job: int = 1) -> tuple[list[Job], list[tuple[str, Any]]]:
        """After a group's start gave ``out`` ((code version, charge), or its error): the runs
        to make from the charge, or, when the start failed, each run of the group with that
        error (the start every run of the group would make fails for each). With ``per_job``
        > 1, runs that can share lanes (``_lane_key``) go in "batch" jobs of up to ``per_job``
        runs, in sweep order; a remainder of fewer than ``MIN_LANES_PER_JOB`` runs goes in "run"
        jobs, one run each."""
        keys = self.groups[group][1]
        if isinstance(out, BaseException):
            return [], [(k, out) for k in keys]
        charge = _usable(out)
        if per_job < 2:
            return [("run", k, charge) for k in keys], []
        alike: dict[Any, list[str]] = {}
        for i, k in enumerate(keys):
            lane = _lane_key(self.config_of[k])
            alike.setdefault(("alone", i) if lane is None else lane, []).append(k)
        jobs: list[Job] = []
        for same in alike.values():
            for at in range(0, len(same), per_job):
                chunk = same[at : at + per_job]
                if len(chunk) >= MIN_LANES_PER_JOB:
                    jobs.append(("batch", tuple(chunk), charge))
                else:
                    jobs += [("run", k, charge) for k in chunk]
        return jobs, []

    @staticmethod
    def keys_of(job: Job) -> list[str]:
        """The runs a "run" or "batch" job makes."""
        return list(job[1]) if job[0] == "batch" else [job[1]]

    def describe(self, job: Job) -> str:
        if job[0] == "settle":
            start, keys = self.groups[job[1]]
            if start is not None:
                return f"milling the charge (speed_rpm={start.config.speed_rpm:g}, {start.seconds:g} s) that {len(keys)} sweep entries continue"
            speeds = ", ".join(f"{self.config_of[k].speed_rpm:g}" for k in keys)
            return f"settling the charge of the sweep entries with speed_rpm={speeds}"
        if job[0] == "batch":
            speeds = ", ".join(f"{self.config_of[k].speed_rpm:g}" for k in job[1])
            return f"making {len(job[1])} sweep entries together in lanes (speed_rpm={speeds})"
        return f"making sweep entry with speed_rpm={self.config_of[job[1]].speed_rpm:g}"


def _run_serial(plan: _Plan, finish: Finish) -> None:
    """In this process, one job after the other; a group's runs right after its settle, so one
    charge is held at a time."""
    queue: deque[Job] = deque(plan.first_jobs())
    while queue:
        job = queue.popleft()
        func, args = plan.call(job)
        try:
            out: Any = func(*args)
        except PlanetmillError as e:
            out = e
        if job[0] == "run":
            finish(job[1], out)
            continue
        runs, failed = plan.settled(job[1], out)
        queue.extendleft(reversed(runs))
        for key, err in failed:
            finish(key, err)


@contextmanager
def _sigint_deferred() -> Iterator[None]:
    """Hold Ctrl-C while worker processes are being started (a worker interrupted half-way
    through its start cannot be stopped cleanly), then act on it."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if caught and previous is not signal.SIG_IGN:
            if callable(previous):
                previous(signal.SIGINT, None)
            else:
                raise KeyboardInterrupt


def _worker_main(conn: Any, main_pid: int) -> None:
    """A worker process: take (function, arguments) from ``conn`` (``_simulate_record`` of one
    run or ``_settle_record`` of one settle group), send back ("ok", its result) or ("err",
    exception); stop at None or when the sweep's end of the pipe closes."""
    _worker_init(main_pid)
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        if task is None:
            return
        try:
            func, args = task
            reply: tuple[str, Any] = ("ok", func(*args))
        except Exception as e:  # noqa: BLE001 - sent to the sweep, which raises it
            reply = ("err", e)
        try:
            conn.send(reply)
        except (EOFError, OSError):
            return
        except Exception:  # noqa: BLE001 - an exception that does not pickle
            conn.send(("err", PlanetmillError(f"{type(reply[1]).__name__}: {reply[1]}")))


class _Worker:
    """One worker process, its end of the pipe, and the job it is doing (if any)."""

    def __init__(self, ctx: Any):
        self.conn, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=_worker_main, args=(child, os.getpid()), daemon=True, name="planetmill-worker")
        self.proc.start()
        child.close()
        self.task: Job | None = None

    def stop(self, timeout: float) -> None:
        try:
            self.conn.send(None)
        except (OSError, ValueError):
            pass
        self.proc.join(timeout)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(5.0)
        self.conn.close()

    def kill(self) -> None:
        if self.proc.is_alive():
            self.proc.terminate()
        self.proc.join(5.0)
        self.conn.close()


def _is_main_test(test: Any) -> bool:
    """Whether an ``if`` test is ``__name__ == "__main__"`` (either way round)."""
    import ast

    if not (isinstance(test, ast.Compare) and len(test.ops) == 1 and isinstance(test.ops[0], ast.Eq)):
        return False
    sides = [test.left, test.comparators[0]]
    names = [s.id for s in sides if isinstance(s, ast.Name)]
    consts = [s.value for s in sides if isinstance(s, ast.Constant)]
    return names == ["__name__"] and consts == ["__main__"]


def unguarded_main_call() -> str | None:
    """The main script's path if the running code was called from that script's top level
    outside ``if __name__ == "__main__":``, else None. Worker processes (forkserver, spawn)
    import the main script; a sweep started at its top level then starts again in each worker,
    which dies in multiprocessing's bootstrap."""
    import ast

    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if not path:
        return None  # python -c, an interactive session, a notebook: nothing is re-imported
    frame: Any = sys._getframe(1)
    while frame is not None and not (frame.f_code.co_name == "<module>" and frame.f_globals.get("__name__") == "__main__"):
        frame = frame.f_back
    if frame is None:
        return None
    line = frame.f_lineno
    try:
        tree = ast.parse(Path(path).read_text(encoding="utf-8"))
    except (OSError, SyntaxError, UnicodeDecodeError, ValueError):
        return None
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and _is_main_test(node.test) and node.lineno <= line <= (node.end_lineno or line):
            return None
    return str(path)


def _run_processes(plan: _Plan, workers: int, finish: Finish) -> None:
    """Local worker processes, one job each at a time: first one settle per settle group (and
    the runs of no group), then each run of a group once its group's charge has settled,
    continuing from it. A worker that dies (SIGKILL, crash) is replaced and its job given to
    another; after MAX_POOL_RESTARTS deaths in a row without a finished job the sweep stops.
    Ctrl-C stops every worker at once.

    (A small pool of our own rather than concurrent.futures.ProcessPoolExecutor: on Python
    3.11 the executor can hang for good when a worker is killed while another one starts,
    which the kill-and-resume tests hit.)"""
    script = unguarded_main_call()
    if script is not None:
        raise PlanetmillError(
            f"sweep: {script} starts the sweep at its top level; its worker processes import the script and would "
            'start it again. Put the call under `if __name__ == "__main__":` (or run serially: workers=1)'
        )
    ctx = _mp_context()
    queue: deque[Job] = deque(plan.first_jobs())
    unfinished = len(plan.todo)
    pool: list[_Worker] = []
    deaths = 0

    try:
        with _sigint_deferred():  # a worker interrupted half-way through its start cannot be stopped cleanly
            pool = [_Worker(ctx) for _ in range(min(workers, len(plan.todo)))]
        while queue or any(w.task is not None for w in pool):
            for w in pool:
                if w.task is None and queue:
                    w.task = queue.popleft()
                    try:
                        w.conn.send(plan.call(w.task))
                    except (OSError, ValueError):
                        pass  # it died: seen below through its sentinel
            busy = [w for w in pool if w.task is not None]
            ready = set(mp_wait([w.conn for w in busy] + [w.proc.sentinel for w in busy]))
            for w in busy:
                reply = None
                if w.conn in ready:
                    try:
                        reply = w.conn.recv()
                    except (EOFError, OSError):
                        reply = None
                elif w.proc.sentinel not in ready:
                    continue
                job = w.task
                assert job is not None  # only busy workers are waited on
                if reply is not None:
                    w.task = None
                    deaths = 0
                    if job[0] == "run":
                        unfinished -= 1
                        finish(job[1], reply[1])
                        continue
                    if job[0] == "batch":
                        # One outcome per run, or the job's own error for each of its runs.
                        outs = reply[1] if reply[0] == "ok" else [reply[1]] * len(job[1])
                        for k, out in zip(job[1], outs):
                            unfinished -= 1
                            finish(k, out)
                        continue
                    runs, failed = plan.settled(job[1], reply[1], runs_per_job(unfinished, len(pool)))
                    queue.extend(runs)
                    for k, err in failed:
                        unfinished -= 1
                        finish(k, err)
                    continue
                # The worker died before answering: its job goes back to the front of the queue.
                w.kill()
                pool.remove(w)
                queue.appendleft(job)
                deaths += 1
                if deaths > MAX_POOL_RESTARTS:
                    raise PlanetmillError(
                        f"sweep: worker processes died {deaths} times in a row (last exit code "
                        f"{w.proc.exitcode}, {plan.describe(job)}); "
                        f"{unfinished} runs not made (finished runs are in the store; rerun to resume)"
                    )
                what = "its runs are made again" if job[0] in ("run", "batch") else "its start (settle or milled charge) is made again"
                warnings.warn(
                    f"sweep: a worker process died (exit code {w.proc.exitcode}); {what}",
                    RuntimeWarning,
                    stacklevel=2,
                )
                with _sigint_deferred():
                    pool.append(_Worker(ctx))
    except BaseException:
        for w in pool:
            w.kill()
        pool = []
        raise
    finally:
        for w in pool:
            w.stop(timeout=5.0)


#: How long a sweep waits for a TCP server to greet it as a Dask scheduler does [s].
DASK_GREETING_TIMEOUT = 5.0
#: The largest first message a Dask scheduler sends (its handshake is a few hundred bytes).
DASK_GREETING_MAX_BYTES = 1 << 20


def _check_dask_greeting(address: str) -> None:
    """PlanetmillError unless the TCP server at ``address`` (``tcp://host:port``) greets as a
    Dask scheduler does: on connecting, a scheduler sends its handshake at once, one framed
    message whose first 8 bytes give its length. Other servers either wait for a request (an
    HTTP server: Dask's client would wait for good) or send text that Dask reads as a length
    (``HTTP/1.1`` is 3.07 EiB, which it then tries to allocate). Schemes other than tcp://
    (tls://, ws://, inproc://) are left to Dask."""
    import socket
    import struct
    from urllib.parse import urlsplit

    parts = urlsplit(address)
    if parts.scheme != "tcp":
        return
    try:
        host, port = parts.hostname, parts.port
    except ValueError:
        host, port = None, None
    if not host or port is None:
        raise ConfigError(f"invalid option: --scheduler = {address!r}: a Dask scheduler address such as tcp://127.0.0.1:8786")
    not_dask = f"--scheduler {address}: not a Dask scheduler"
    deadline = time.monotonic() + DASK_GREETING_TIMEOUT
    try:
        with socket.create_connection((host, port), timeout=DASK_GREETING_TIMEOUT) as sock:
            head = b""
            while len(head) < 8:
                sock.settimeout(max(0.01, deadline - time.monotonic()))
                chunk = sock.recv(8 - len(head))
                if not chunk:
                    raise PlanetmillError(f"{not_dask}: the server closed the connection without a word")
                head += chunk
    except TimeoutError:
        raise PlanetmillError(
            f"{not_dask}: the server sent nothing in {DASK_GREETING_TIMEOUT:g} s (a scheduler greets at once; "
            "is it a web server, e.g. the dashboard's port?)"
        ) from None
    except OSError as e:
        raise PlanetmillError(f"cannot reach the Dask scheduler at {address} (--scheduler): {e.strerror or e}") from None
    (length,) = struct.unpack("<Q", head)
    if not 0 < length <= DASK_GREETING_MAX_BYTES:
        raise PlanetmillError(f"{not_dask}: the server's first bytes {head!r} are not a Dask message")


def _dask_client(scheduler: Any) -> tuple[Any, bool]:
    try:
        from dask.distributed import Client
    except ImportError:
        raise PlanetmillError(
            "scheduler (--scheduler) needs dask.distributed: pip install 'planetmill[dask]'"
        ) from None
    if isinstance(scheduler, Client):
        return scheduler, False
    if not isinstance(scheduler, str) or "://" not in scheduler:
        raise ConfigError(
            f"invalid option: --scheduler = {scheduler!r}: a Dask scheduler address such as tcp://127.0.0.1:8786"
        )
    _check_dask_greeting(scheduler)
    try:
        return Client(scheduler, timeout=DASK_CONNECT_TIMEOUT), True
    except (OSError, TimeoutError, ValueError) as e:
        raise PlanetmillError(f"cannot reach the Dask scheduler at {scheduler} (--scheduler): {e}") from None


def _run_dask(plan: _Plan, scheduler: Any, finish: Finish) -> None:
    """One Dask task per settle group and per run; a run of a group depends on its group's
    settle task (Dask hands it the charge, or the settle's error)."""
    from dask.distributed import as_completed

    client, own = _dask_client(scheduler)
    futures: list[Any] = []
    settles: list[Any] = []
    try:
        settle_of = {}
        keys: dict[str, str] = {}
        for job in plan.first_jobs():
            func, args = plan.call(job)
            fut = client.submit(func, *args, pure=False)
            if job[0] == "settle":
                settles.append(fut)
                settle_of.update(dict.fromkeys(plan.groups[job[1]][1], fut))
            else:
                keys[fut.key] = job[1]
                futures.append(fut)
        for k, settle in settle_of.items():
            # Dask hands the run its group's settle output (or the settle's error) as a dependency.
            c = plan.config_of[k]
            fut = client.submit(
                _simulate_after_start, k, c, plan.seconds, plan.sample_interval, settle, plan.start_of.get(k), pure=False
            )
            keys[fut.key] = k
            futures.append(fut)
        del settle_of
        for fut in as_completed(futures):
            try:
                out = fut.result()
            except Exception as e:  # noqa: BLE001 - a run's error or a KilledWorker
                out = e if isinstance(e, PlanetmillError) else PlanetmillError(f"Dask task failed: {type(e).__name__}: {e}")
            finish(keys[fut.key], out)
            fut.release()
    except BaseException:
        try:
            client.cancel(futures + settles)
        except Exception:  # noqa: BLE001, S110 - closing anyway
            pass
        raise
    finally:
        for fut in settles:
            fut.release()
        if own:
            client.close()


# -- the sweep -----------------------------------------------------------------------------------


def run_sweep(
    configs: Sequence[MillConfig],
    seconds: float,
    *,
    sample_interval: float = DEFAULT_SAMPLE_INTERVAL,
    store: str | Path | ResultStore | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    desc: str = "sweep",
    starts: Sequence[MilledStart | None] | None = None,
) -> list[RunRecord]:
    """Run one simulation per config for ``seconds`` of milling [s], sampling the series every
    ``sample_interval`` [s], and return one RunRecord per config, in the order of ``configs``.

    - ``store``: a results store (path or ResultStore). Runs found there are returned with
      ``reused=True`` and not simulated; every run that finishes is written at once, so a
      sweep stopped at any point resumes where it stopped. None: nothing is stored.
    - Executor: ``scheduler="tcp://host:port"`` runs on that Dask distributed cluster (a
      ``dask.distributed.Client`` is accepted too); else ``workers=1`` runs serially in this
      process; else local worker processes, ``workers`` of them (default ``os.cpu_count()``).
      A worker process that dies is replaced and its run made again.
    - ``progress``: a tqdm bar (stderr) with runs done / total and the time left.
    - ``starts``: per config, a ``MilledStart`` to continue (or None: settle as usual). Runs that
      continue one milled charge have it made once, on every executor; it is part of each
      run's store key.

    Equal configs are run once. Runs still to make whose configs differ only in ``speed_rpm`` and
    ``ramp_seconds`` settle their charge once, on every executor, and each continues from it
    (bit-identical to settling alone; a settle that fails fails each of its runs). A run that
    fails does not stop the others: they finish and are stored, then the first failure is
    raised (InstabilityError, ConfigError, ...).
    """
    seconds = check_run_time(seconds, "seconds")
    sample_interval = check_run_time(sample_interval, "sample_interval")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ConfigError(f"invalid option: --workers = {workers!r}: a whole number >= 1")
    if scheduler is not None and workers is not None:
        raise ConfigError("invalid options: --workers is for local processes; a --scheduler cluster sets its own workers")
    configs = list(configs)
    resolved = []
    for i, c in enumerate(configs):
        if not isinstance(c, MillConfig):
            raise ConfigError(f"invalid sweep: entry {i} is a {type(c).__name__}, not a MillConfig")
        try:
            resolved.append(c.resolved())
        except ConfigError as e:
            raise ConfigError(f"{e} (sweep entry {i})") from None
    if starts is None:
        starts = [None] * len(resolved)
    elif len(starts) != len(resolved):
        raise ConfigError(f"invalid sweep: {len(starts)} starts for {len(resolved)} configs")
    keys = []
    for i, (c, start) in enumerate(zip(resolved, starts)):
        try:
            keys.append(run_key(c, seconds, sample_interval, start))
        except ConfigError as e:
            raise ConfigError(f"{e} (sweep entry {i})") from None
    unique = list(dict.fromkeys(keys))
    config_of = dict(zip(keys, resolved))
    start_of = {k: s for k, s in zip(keys, starts) if s is not None}

    own_store = isinstance(store, (str, Path))
    db: ResultStore | None = ResultStore(store) if isinstance(store, (str, Path)) else store
    results: dict[str, RunRecord] = {}
    errors: list[tuple[str, BaseException]] = []
    bar = None
    try:
        if db is not None:
            for k in unique:
                rec = db.get(k)
                if rec is not None:
                    results[k] = rec
        todo = [(k, config_of[k]) for k in unique if k not in results]
        bar = tqdm(
            total=len(unique),
            initial=len(results),
            desc=desc,
            unit="run",
            file=sys.stderr,
            disable=not progress,
            smoothing=0.0,
            dynamic_ncols=True,
            postfix=f"{len(results)} reused" if results else None,
        )

        def finish(key: str, out: Any) -> None:
            if isinstance(out, BaseException):
                errors.append((key, out))
            else:
                version, rec = out
                if version != CODE_VERSION:
                    errors.append(
                        (key, PlanetmillError(f"a worker runs planetmill {version}, this process {CODE_VERSION}: "
                                              "its results are not stored"))
                    )
                    return
                rec.reused = False
                if db is not None:
                    db.put(rec)
                results[key] = rec
            bar.update(1)

        plan = _Plan(todo, seconds, sample_interval, start_of)
        if not todo:
            pass
        elif scheduler is not None:
            _run_dask(plan, scheduler, finish)
        elif workers == 1:
            _run_serial(plan, finish)
        else:
            _run_processes(plan, workers or os.cpu_count() or 1, finish)
    finally:
        if bar is not None:
            bar.close()
        if own_store and db is not None:
            db.close()
    if errors:
        # The first failure in sweep order (runs finish in any order on workers).
        key, err = min(errors, key=lambda e: keys.index(e[0]))
        i = keys.index(key)
        cfg = configs[i]
        more = f" ({len(errors) - 1} more runs failed)" if len(errors) > 1 else ""
        raise type(err)(f"sweep entry {i} (speed_rpm={cfg.speed_rpm:g}): {err}{more}") if isinstance(
            err, PlanetmillError
        ) else err
    out = [results[k] for k in keys]
    for log in _RUN_LOGS:
        log.extend((desc, r) for r in out)
    return out


#: The lists ``collect_runs`` blocks are filling (innermost last).
_RUN_LOGS: list[list[tuple[str, RunRecord]]] = []


@contextmanager
def collect_runs() -> Iterator[list[tuple[str, RunRecord]]]:
    """Within the block, every record a ``run_sweep`` call returns (in this process) is appended
    to the yielded list as (its ``desc``, RunRecord): how the report lists the runs that other
    parts of the study make (the loop's design runs) without asking each for them."""
    log: list[tuple[str, RunRecord]] = []
    _RUN_LOGS.append(log)
    try:
        yield log
    finally:
        _RUN_LOGS.remove(log)


def speed_sweep(
    base: MillConfig,
    speeds: Sequence[float] = DEFAULT_SPEEDS,
    seconds: float = 2.0,
    **kw: Any,
) -> list[RunRecord]:
    """``run_sweep`` of ``base`` at each disc speed in ``speeds`` [r/min], for ``seconds`` of
    milling [s]; keyword arguments as for ``run_sweep``. Results follow the order of ``speeds``."""
    configs = []
    for s in speeds:
        if isinstance(s, bool) or not isinstance(s, (int, float, np.floating, np.integer)) or not math.isfinite(s) or s < 0:
            raise ConfigError(f"invalid option: --speeds {s!r}: each speed a finite number >= 0 [r/min]")
        configs.append(base.with_(speed_rpm=float(s)))
    return run_sweep(configs, seconds, **kw)


def comparable(summary: dict[str, Any]) -> dict[str, Any]:
    """A summary without the timing keys (``TIMING_KEYS``), for comparing equal runs."""
    return {k: v for k, v in summary.items() if k not in TIMING_KEYS}


# -- command line ------------------------------------------------------------------------------

#: Keys every ``sweep --json`` run has first (contract); the rest of the summary follows.
JSON_KEYS = ("speed_rpm", "power_w", "kinetic_per_ball_j", "friction_power_w", "energy_residual", "reused")


def run_json(rec: RunRecord) -> dict[str, Any]:
    """One run as ``planetmill sweep --json`` prints it."""
    out: dict[str, Any] = {k: rec.summary.get(k) for k in JSON_KEYS if k != "reused"}
    out["reused"] = bool(rec.reused)
    out["key"] = rec.key
    out["sample_interval"] = rec.sample_interval
    for k, v in rec.summary.items():
        out.setdefault(k, v)
    return out


def _fmt(v: Any, spec: str) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return format(v, spec)


def format_table(records: Sequence[RunRecord]) -> str:
    """The sweep as a table: one line per run, the mean power (wall work / milled time, start-up
    included) and the steady power (start-up cut off), each with its own standard error."""
    head = (
        f"{'speed':>7} {'mean power':>10} {'±sem':>7} {'steady power':>12} {'±sem':>7} {'KE/ball lab':>12} "
        f"{'friction':>9} {'share':>6} {'residual':>9} {'reused':>6}\n"
        f"{'r/min':>7} {'W':>10} {'W':>7} {'W':>12} {'W':>7} {'J':>12} {'W':>9} {'':>6} {'':>9} {'':>6}"
    )
    lines = [head]
    for r in records:
        s = r.summary
        lines.append(
            f"{_fmt(s.get('speed_rpm'), '.0f'):>7} {_fmt(s.get('power_mean_w', s.get('power_w')), '.2f'):>10} "
            f"{_fmt(s.get('power_mean_sem_w', s.get('power_sem_w')), '.2f'):>7} {_fmt(s.get('power_steady_w'), '.2f'):>12} "
            f"{_fmt(s.get('power_steady_sem_w'), '.2f'):>7} {_fmt(s.get('kinetic_per_ball_j'), '.4g'):>12} "
            f"{_fmt(s.get('friction_power_w'), '.2f'):>9} {_fmt(s.get('friction_fraction'), '.3f'):>6} "
            f"{_fmt(s.get('energy_residual'), '.1e'):>9} {'yes' if r.reused else 'no':>6}"
        )
    return "\n".join(lines)


def cmd_sweep(args: argparse.Namespace) -> int:
    from .cli import print_json

    cfg, seconds = config_from_cli(args)
    speeds = args.speeds if args.speeds is not None else list(DEFAULT_SPEEDS)
    seen: set[float] = set()
    for s in speeds:
        if not math.isfinite(s) or s < 0:
            raise ConfigError(f"invalid option: --speeds {s:g}: each speed a finite number >= 0 [r/min]")
        if s in seen:
            raise ConfigError(f"invalid option: --speeds {s:g} given twice")
        seen.add(s)
    sample_interval = args.sample_interval
    if sample_interval is None and args.config:
        sample_interval = run_settings(args.config).get("sample_interval")
    if sample_interval is None:
        sample_interval = DEFAULT_SAMPLE_INTERVAL
    sample_interval = check_run_time(sample_interval, "--sample-interval")
    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"invalid option: --workers = {args.workers}: a whole number >= 1")
    if args.store is not None:
        ResultStore(args.store).close()  # a bad file is refused before any run starts
    records = speed_sweep(
        cfg,
        speeds,
        seconds=seconds,
        sample_interval=sample_interval,
        store=args.store,
        scheduler=args.scheduler,
        workers=args.workers,
        progress=not args.no_progress,
        desc=f"sweep {len(speeds)} speeds",
    )
    if args.json:
        print_json(
            {
                "runs": [run_json(r) for r in records],
                "seconds": seconds,
                "sample_interval": sample_interval,
                "store": args.store,
                "code_version": CODE_VERSION,
            }
        )
    else:
        reused = sum(r.reused for r in records)
        where = f"; store {args.store}: {reused} of {len(records)} reused" if args.store else ""
        print(
            f"planetmill sweep: {len(records)} speeds, {cfg.n_balls} balls, {seconds:g} s milled each, "
            f"L_d = {cfg.local_damping:g}, V_dn = {cfg.viscous_normal:g}, V_ds = {cfg.viscous_shear:g}{where}"
        )
        print(format_table(records))
    return 0


def config_from_cli(args: argparse.Namespace) -> tuple[MillConfig, float]:
    from .cli import config_from_args

    return config_from_args(args)


def add_subcommand(subparsers: Any, add_model_options: Callable[..., None]) -> None:
    """Register ``planetmill sweep``."""
    p = subparsers.add_parser(
        "sweep",
        help="run one simulation per speed, in parallel; resumable with --store",
        description="Run one simulation per disc speed (default 200 300 400 500 r/min) on local processes "
        "or a Dask cluster. With --store, every finished run is kept in an SQLite file and a rerun "
        "of the same command makes only the missing runs.",
    )
    from .cli import number

    p.add_argument("--speeds", type=number("r/min"), nargs="+", metavar="RPM", help="disc speeds [r/min] (default 200 300 400 500)")
    add_model_options(p, speed=False)
    p.add_argument("--sample-interval", type=number("s"), metavar="S", help="sampling interval of the series [s] (default 1e-3)")
    p.add_argument("--store", metavar="FILE", help="SQLite results store: reuse finished runs, keep new ones")
    p.add_argument("--scheduler", metavar="ADDR", help="Dask scheduler address, e.g. tcp://127.0.0.1:8786")
    p.add_argument("--workers", type=int, metavar="N", help="local worker processes (default: all cores; 1: serial)")
    p.set_defaults(func=cmd_sweep)


__all__ = ["DEFAULT_SPEEDS", "TIMING_KEYS", "RunRecord", "add_subcommand", "collect_runs", "comparable", "run_sweep", "speed_sweep"]
