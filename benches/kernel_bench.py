"""Kernel benchmark: steps per second and ns per ball-step of the planetmill core.

Cases: the paper's 15-ball mill on one thread; large charges (N = 100 ... 50 000 balls in a
bowl scaled to a 35 % filling, stacked lattice settled 1 ms, milling at 400 r/min) on 1 and 2
threads; batches
of K paper mills stepped by one ``run_many`` call on all cores. Prints one table (case, steps
per second, ns per ball-step, threads, speed-up, efficiency) and the memory per ball.

Times are medians over ``--repeats`` rounds, each round timing every case once, so that a change
of the machine's load falls on all cases alike. Run it with nothing else heavy on the machine:
``python benches/kernel_bench.py`` (``--quick`` for a short smoke run).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from planetmill import _core

PAPER_STEPS = 1_000_000
#: (balls, steps measured): about a second of wall time each on one core.
LARGE = [(100, 20_000), (1_000, 2_000), (10_000, 250), (50_000, 50)]
BATCH_SIZES = [1, 4, 8]
#: Batches also run with four lanes (``_core.allow_lanes``; the default when the CPU has AVX2,
#: so the plain rows turn them off).
LANE_BATCH_SIZES = [4, 8]
LARGE_DT = 1.5e-7


class Case:
    """One row of the table: a prepared run and the times of its rounds."""

    def __init__(self, row: dict, run, timed=None):
        """``timed``: instead of timing ``run`` whole, call it and take its (wall, CPU)
        seconds (for a case whose preparation is not to be counted)."""
        self.row, self.run, self.timed = row, run, timed
        self.walls: list[float] = []
        self.cpus: list[float] = []

    def time_once(self) -> None:
        if self.timed is not None:
            wall, cpu = self.timed()
            self.walls.append(wall)
            self.cpus.append(cpu)
            return
        start, start_cpu = time.perf_counter(), time.process_time()
        self.run()
        self.walls.append(time.perf_counter() - start)
        self.cpus.append(time.process_time() - start_cpu)


def measure_in_rounds(cases: list[Case], repeats: int) -> None:
    """Time every case once per round, round after round, and keep the medians: a change of
    the machine's load during the benchmark then falls on all cases alike, instead of on
    whichever case was running (on a shared host the load changes by 2x within minutes)."""
    for case in cases:
        case.run()  # warm-up: pools, caches, buffers
    for _ in range(repeats):
        for case in cases:
            case.time_once()
    for case in cases:
        steps = case.row.pop("steps")
        case.row["steps_per_s"] = steps / statistics.median(case.walls)
        case.row["cpu_steps_per_s"] = steps / statistics.median(case.cpus)


_PROBE = """
import time
from planetmill import _core
mill = _core.Mill({"settle_seconds": 0.0})
start = time.perf_counter()
mill.run_steps(%d, 0)
print(time.perf_counter() - start)
"""


def core_capacity(steps: int, repeats: int) -> float:
    """Throughput of two independent one-thread processes run at once, relative to one alone
    (median over ``repeats`` rounds): 2.0 when the second core is free and as fast as the
    first, 1.0 when there is no second core to be had. Threaded and batch speed-ups cannot
    exceed it."""
    import subprocess
    import sys

    def launch():
        return subprocess.Popen([sys.executable, "-c", _PROBE % steps], stdout=subprocess.PIPE, text=True)

    ratios = []
    for _ in range(repeats):
        alone = float(launch().communicate()[0])
        pair = [launch(), launch()]
        together = [float(p.communicate()[0]) for p in pair]
        ratios.append(sum(alone / t for t in together))
    return statistics.median(ratios)


def paper_mill(steps: int) -> list[Case]:
    """The paper's mill, settled briefly, milling at 400 r/min on one thread."""
    mill = _core.Mill({"settle_seconds": 0.05})
    mill.run(0.01, 0.0)
    row = {"case": "paper mill, N=15", "n": 15, "threads": 1, "steps": steps, "bytes_per_ball": mill.heap_bytes / 15}
    return [Case(row, lambda: mill.run_steps(steps, 0))]


def large_charges(n: int, steps: int) -> list[Case]:
    """``n`` balls on a stacked lattice in a bowl scaled to a 35 % filling, settled 1 ms (the
    contact network forms under gravity), milled 0.25 ms from rest at 400 r/min, then timed
    on 1 and 2 threads (the same mill: results do not depend on the thread count)."""
    # dt = 1.5e-7 s: with ~3.4 contacts a ball the default 2.5e-7 s is not stable (it is for the
    # loose poured pile and the paper's mill).
    cfg = _core.scaled_bowl({"settle_seconds": 0.001, "dt": LARGE_DT}, n, 0.35)
    mill = _core.Mill(cfg, _core.lattice_pile(cfg))
    mill.threads = 0
    mill.run(0.00025, 0.0)
    contacts = len(mill.state()["pair_index"]) / n
    cases = []
    for threads in (1, 2):
        def run(threads=threads):
            mill.threads = threads
            mill.run_steps(steps, 0)
        row = {"case": f"large charge, N={n}", "n": n, "threads": threads, "steps": steps,
               "bytes_per_ball": mill.heap_bytes / n, "contacts_per_ball": contacts}
        cases.append(Case(row, run))
    return cases


def batch(k: int, seconds: float, lanes: int = 1, threads: int | None = None) -> list[Case]:
    """K paper mills (different seeds) settled and milled by one ``run_many`` call; with
    ``lanes=4`` mills of one shape step four at a time in lockstep (``_core.allow_lanes``, the
    same results bit for bit). ``threads``: default 1 for K = 1, else all cores."""
    configs = [{"settle_seconds": 0.01, "seed": 1 + i} for i in range(k)]
    dt = _core.recommended_dt(configs[0])
    steps = k * round((0.01 + seconds) / dt)
    if threads is None:
        threads = 1 if k == 1 else 0
    name = f"batch of K={k} paper mills" + (f", {lanes} lanes" if lanes > 1 else "") + (", 1 thread" if threads == 1 and k > 1 else "")
    row = {"case": name, "n": 15, "threads": threads or os.cpu_count(), "steps": steps}

    def run() -> None:
        before = _core.uses_lanes()
        _core.allow_lanes(lanes > 1)
        try:
            _core.run_many(configs, seconds, 0.0, threads)
        finally:
            _core.allow_lanes(before)
    return [Case(row, run)]


#: The settings of the issue's user command (issue 15): ``planetmill simulate --speed 400
#: --local-damping 0 --viscous 0.3 --dashpot-mode 3 --dt 2.5e-7 --settle 0.3 --seconds 1 --json``.
USER_SETTINGS = {"speed_rpm": 400.0, "local_damping": 0.0, "viscous_normal": 0.3, "viscous_shear": 0.3,
                 "dashpot_mode": 3, "dt": 2.5e-7}


#: The rows of the user's path; their speed-up column is against the simulate command's row.
USER_ROWS = ("simulate command (process)", "simulate() in Python", "Mill.run, milling alone")


def user_path(settle: float, seconds: float) -> list[Case]:
    """The paper mill as a user runs it, all steps (settle and milling) counted: the
    ``planetmill simulate`` command in a new process (interpreter start, imports, settle,
    milling sampled every 1 ms, summary, JSON), ``simulate()`` in this process, and the
    milling alone by ``Mill.run`` (sampled every 1 ms) of a charge settled beforehand."""
    import subprocess
    import sys

    from planetmill.config import MillConfig
    from planetmill.simulate import simulate

    dt = USER_SETTINGS["dt"]
    steps = round((settle + seconds) / dt)
    cfg = MillConfig(**USER_SETTINGS, settle_seconds=settle)  # type: ignore[arg-type]
    command = [sys.executable, "-m", "planetmill.cli", "simulate", "--speed", "400", "--local-damping", "0",
               "--viscous", "0.3", "--dashpot-mode", "3", "--dt", str(dt), "--settle", str(settle),
               "--seconds", str(seconds), "--json"]

    def cli() -> tuple[float, float]:
        import resource

        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - start
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        return wall, (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)

    def milling_alone() -> tuple[float, float]:
        # The settle is done before the clock starts: only the milling is timed.
        mill = _core.Mill(cfg.core_dict())
        mill.settle()
        start, start_cpu = time.perf_counter(), time.process_time()
        mill.run(seconds, 1e-3)
        return time.perf_counter() - start, time.process_time() - start_cpu

    rows = [
        Case({"case": USER_ROWS[0], "n": 15, "threads": 1, "steps": steps}, cli, cli),
        Case({"case": USER_ROWS[1], "n": 15, "threads": 1, "steps": steps}, lambda: simulate(cfg, seconds=seconds)),
    ]
    alone = Case({"case": USER_ROWS[2], "n": 15, "threads": 1, "steps": round(seconds / dt)}, milling_alone, milling_alone)
    return [*rows, alone]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3,
                        help="rounds over all cases; each case's median is shown (default 3)")
    parser.add_argument("--quick", action="store_true", help="short runs, to check that the script works")
    parser.add_argument("--max-balls", type=int, default=50_000, help="skip larger charges (default 50000)")
    parser.add_argument("--no-user-path", action="store_true",
                        help="skip the rows of the user's path (the simulate command, simulate(), Mill.run)")
    args = parser.parse_args(argv)
    scale = 0.05 if args.quick else 1.0
    repeats = 1 if args.quick else args.repeats

    cases = paper_mill(max(1000, int(PAPER_STEPS * scale)))
    for n, steps in LARGE:
        if n > args.max_balls:
            continue
        cases.extend(large_charges(n, max(5, int(steps * scale))))
    for k in BATCH_SIZES:
        cases.extend(batch(k, 0.05 * scale))
    # The batch path per lane width (issue 15): all cores, and one core (mill-steps per core).
    for k in LANE_BATCH_SIZES:
        cases.extend(batch(k, 0.05 * scale, lanes=4))
    for lanes in (1, 4):
        cases.extend(batch(8, 0.05 * scale, lanes=lanes, threads=1))
    if not args.no_user_path:
        cases.extend(user_path(0.3 * scale, 1.0 * scale))
    measure_in_rounds(cases, repeats)
    rows = [case.row for case in cases]

    serial = {}
    capacity = core_capacity(max(20_000, int(PAPER_STEPS * scale)), repeats)
    for row in rows:
        row["ns_per_ball_step"] = 1e9 / (row["steps_per_s"] * row["n"])
        row["cpu_ns_per_ball_step"] = 1e9 / (row["cpu_steps_per_s"] * row["n"])
        key = row["case"] if not row["case"].startswith("batch") else "batch"
        if row["case"].startswith("batch") and row["case"].endswith("1 thread"):
            key = "batch, 1 thread"  # against the first such row: the same mills one at a time
        if row["case"] in USER_ROWS:
            key = "user path"
        if row["threads"] == 1 and key not in serial:
            serial[key] = row["steps_per_s"]
        base = serial.get(key)
        row["speedup"] = row["steps_per_s"] / base if base else float("nan")
        row["efficiency"] = row["speedup"] / row["threads"]

    load = os.getloadavg()[0]
    print(f"planetmill kernel benchmark: {os.cpu_count()} cores, load average {load:.2f} at start of output, "
          f"median of {repeats} round(s) over all cases; AVX2 copy of the serial step: {'yes' if _core.uses_avx2() else 'no'}")
    print(f"core capacity (two one-thread processes at once / one alone): {capacity:.2f} "
          "(2.00: a second free core; speed-ups below cannot exceed this)")
    header = (f"{'case':<44} {'steps/s':>12} {'ns/ball-step':>13} {'CPU ns/b-s':>11} {'threads':>8} "
              f"{'speed-up':>9} {'efficiency':>11}")
    print(header)
    print("-" * len(header))
    for row in rows:
        print(f"{row['case']:<44} {row['steps_per_s']:>12.4g} {row['ns_per_ball_step']:>13.1f} "
              f"{row['cpu_ns_per_ball_step']:>11.1f} {row['threads']:>8d} {row['speedup']:>9.2f} {row['efficiency']:>11.2f}")
    print("(CPU ns/b-s: process CPU time, all threads, per ball-step; for one thread the steadier number)")
    print()
    print("memory (heap bytes per ball, series and impact log excluded) and ball-ball contacts per ball:")
    for row in rows:
        if "bytes_per_ball" in row and row["threads"] == 1:
            contacts = f"{row['contacts_per_ball']:.2f}" if "contacts_per_ball" in row else "-"
            print(f"  {row['case']:<28} {row['bytes_per_ball']:>8.0f} B   contacts/ball {contacts}")


if __name__ == "__main__":
    main()
