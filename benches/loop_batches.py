"""Runs of one start stepped together in lanes (issue 23) against one run per job, interleaved.

Two cases, each made ``--rounds`` times in both ways, alternating which goes first:

- ``loop``: ``planetmill.loop.run_loop`` on the data of tests/python/test_loop_fast.py's first
  test (a drive-train loss of 35 W hidden; candidates drive_train and air_drag; 0.15 s runs,
  one replica, no premill), each time with a fresh results store, so every design run is made.
  Timed: the whole loop, and the wall time inside its ``run_sweep`` calls (the design, the waves,
  the direct runs).
- ``sweep``: ``planetmill sweep`` of 8 speeds (a new process each time, no store).

"One run per job" is today's process-pool plan: ``_core.allow_lanes(False)`` in the process
that plans the sweep makes ``sweep.runs_per_job`` 1 (the workers are other processes). Prints
the medians [s] and the median of the rounds' own ratios (one-run jobs / batched), and checks
that both ways give the same verdict (loop) or the same summaries but for the timings (sweep).

    PYTHONPATH=python nice -n 10 python3 benches/loop_batches.py --case loop --rounds 5
    PYTHONPATH=python nice -n 10 python3 benches/loop_batches.py --case sweep --rounds 7
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SPEEDS_8 = ("150", "200", "250", "300", "350", "400", "450", "500")


def _loop_case(rounds: int, workers: int | None) -> None:
    from planetmill import MillConfig, _core
    from planetmill import sweep as sweep_mod
    from planetmill.loop import run_loop, synthetic_data

    base = MillConfig(settle_seconds=0.05)
    truth = base.with_(viscous_normal=0.3, viscous_shear=0.3)
    speeds, seconds = (200.0, 350.0, 500.0), 0.15
    loop_kw = {"max_replicas": 1, "progress": False, "premill_seconds": 0.0, "workers": workers}
    before = _core.uses_lanes()
    in_sweeps = [0.0]
    real = sweep_mod.run_sweep

    def timed(*a, **kw):  # the wall time spent in the loop's sweeps
        t0 = time.perf_counter()
        try:
            return real(*a, **kw)
        finally:
            in_sweeps[0] += time.perf_counter() - t0

    sweep_mod.run_sweep = timed
    with tempfile.TemporaryDirectory() as tmp:
        data = synthetic_data(truth, speeds, seconds, columns=("power_w", "friction_power_w", "kinetic_rel_per_ball_j"),
                              noise=0.02, seed=1, store=Path(tmp) / "data.db", max_replicas=3, premill_seconds=0.0,
                              drive_train={"c0_w": 35.0}, workers=workers)
        times: dict[str, list[tuple[float, float]]] = {"batched": [], "one-run": []}
        verdicts: dict[str, set[str]] = {"batched": set(), "one-run": set()}
        for r in range(rounds):
            order = ("batched", "one-run") if r % 2 == 0 else ("one-run", "batched")
            for mode in order:
                _core.allow_lanes(mode == "batched" and before)
                in_sweeps[0] = 0.0
                store = Path(tmp) / f"runs-{r}-{mode}.db"
                t0 = time.perf_counter()
                j = run_loop(data, base, candidates=("drive_train", "air_drag"), seconds=seconds, store=store, **loop_kw).to_json()
                total = time.perf_counter() - t0
                times[mode].append((total, in_sweeps[0]))
                verdicts[mode].add(json.dumps([j["effect"], j["error_after_pct"], j["effect_params"]], sort_keys=True))
                print(f"round {r} {mode:8s}: loop {total:6.2f} s, in its sweeps {in_sweeps[0]:6.2f} s, effect {j['effect']}",
                      flush=True)
        _core.allow_lanes(before)
    _report(times, ("loop", "in its sweeps"))
    same = verdicts["batched"] == verdicts["one-run"] and len(verdicts["batched"]) == 1
    print(f"same verdict, error and parameters every time: {same}")


def _sweep_case(rounds: int, seconds: float, workers: int | None) -> None:
    times: dict[str, list[tuple[float]]] = {"batched": [], "one-run": []}
    outputs: dict[str, set[str]] = {"batched": set(), "one-run": set()}
    argv = ["sweep", "--speeds", *SPEEDS_8, "--seconds", str(seconds), "--settle", "0.05", "--no-progress", "--json"]
    if workers is not None:
        argv += ["--workers", str(workers)]
    for r in range(rounds):
        order = ("batched", "one-run") if r % 2 == 0 else ("one-run", "batched")
        for mode in order:
            off = "" if mode == "batched" else "_core.allow_lanes(False); "
            code = f"import sys; from planetmill import _core; {off}from planetmill.cli import main; sys.exit(main({argv!r}))"
            t0 = time.perf_counter()
            p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=os.environ)
            wall = time.perf_counter() - t0
            times[mode].append((wall,))
            timing = ("wall_seconds", "steps_per_second", "neighbor_rebuilds")
            runs = [{k: v for k, v in run.items() if k not in timing} for run in json.loads(p.stdout)["runs"]]
            outputs[mode].add(json.dumps(runs, sort_keys=True))
            print(f"round {r} {mode:8s}: sweep of 8 runs {wall:6.2f} s", flush=True)
    _report(times, ("sweep of 8",))
    same = outputs["batched"] == outputs["one-run"] and len(outputs["batched"]) == 1
    print(f"same summaries (but the timings) every time: {same}")


def _report(times: dict[str, list[tuple[float, ...]]], names: tuple[str, ...]) -> None:
    for i, name in enumerate(names):
        b = [t[i] for t in times["batched"]]
        o = [t[i] for t in times["one-run"]]
        ratios = [y / x for x, y in zip(b, o)]
        print(f"{name}: median batched {statistics.median(b):.2f} s, one-run {statistics.median(o):.2f} s, "
              f"median ratio one-run / batched {statistics.median(ratios):.3f} (rounds: {', '.join(f'{q:.2f}' for q in ratios)})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", choices=("loop", "sweep"), default="loop")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=0.5, help="milled seconds of each sweep run (case sweep)")
    ap.add_argument("--workers", type=int, default=None)
    args = ap.parse_args()
    if args.case == "loop":
        _loop_case(args.rounds, args.workers)
    else:
        _sweep_case(args.rounds, args.seconds, args.workers)


if __name__ == "__main__":
    main()
