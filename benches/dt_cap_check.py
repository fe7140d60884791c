"""The time-step cap against the loop's precision (docs/validation.md, 'The time step chosen on
evidence'): the mill of LIGGGHTS' no-effect set (dashpot mode 2, V = 0.3, L_d = 0) at dt 2.5e-7
and 3.5e-7 s, seeds 1..S, 1.5 s milled after the default settle, at 200-500 r/min; steady power,
friction power and kinetic energies (lab and relative to the bowl) compared as seed means.

    python benches/dt_cap_check.py --seeds 6 --out benches/data/dt_cap_check_runs.jsonl
    python benches/dt_cap_check.py --report --out benches/data/dt_cap_check_runs.jsonl
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import statistics
from pathlib import Path

STEPS = (2.5e-7, 3.5e-7)
SPEEDS = (200.0, 300.0, 400.0, 500.0)
KEYS = ("power_steady_w", "friction_power_steady_w", "kinetic_per_ball_steady_j", "kinetic_rel_per_ball_steady_j")


def run(seeds: int, out: Path) -> None:
    from planetmill.config import MillConfig
    from planetmill.simulate import simulate

    # Resumable: a run already in `out` is not made again (nor counted twice by the report).
    done = {(r["seed"], r["speed"], r["dt"]) for r in load(out)} if out.exists() else set()
    with out.open("a") as f:
        for seed in range(1, seeds + 1):
            for speed in SPEEDS:
                for dt in STEPS:
                    if (seed, speed, dt) in done:
                        continue
                    cfg = MillConfig(speed_rpm=speed, local_damping=0.0, viscous_normal=0.3, viscous_shear=0.3, dashpot_mode=2, dt=dt, seed=seed)
                    summary = simulate(cfg, seconds=1.5).summary
                    row = {"seed": seed, "speed": speed, "dt": dt, **{k: v for k, v in summary.items() if "steady" in k}}
                    f.write(json.dumps(row) + "\n")
                    f.flush()


def load(out: Path) -> list[dict]:
    return [json.loads(line) for line in out.read_text().splitlines() if line.strip()]


def report(out: Path) -> None:
    rows = load(out)
    by = collections.defaultdict(list)
    for r in rows:
        by[(r["speed"], r["dt"])].append(r)
    print(f"{len(rows)} runs; difference = mean at {STEPS[1]:g} s / mean at {STEPS[0]:g} s - 1, error from the seeds' spreads")
    for speed in SPEEDS:
        for key in KEYS:
            stats = []
            for dt in STEPS:
                v = [r[key] for r in by[(speed, dt)]]
                if len(v) < 2:
                    break
                stats.append((statistics.fmean(v), statistics.stdev(v) / math.sqrt(len(v)), len(v)))
            if len(stats) < 2:
                continue
            (m0, e0, n0), (m1, e1, n1) = stats
            diff, err = (m1 / m0 - 1) * 100, math.hypot(e0, e1) / m0 * 100
            print(f"{speed:5.0f} r/min {key:32s} {m0:.5g} +- {e0:.2g} (n {n0})  {m1:.5g} +- {e1:.2g} (n {n1})  {diff:+.1f} +- {err:.1f} %")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=6)
    p.add_argument("--out", type=Path, default=Path("dt_cap_check_runs.jsonl"), help="JSON-lines store of the runs (appended)")
    p.add_argument("--report", action="store_true", help="analyse the stored runs instead of running")
    a = p.parse_args()
    if a.seeds < 2:
        p.error(f"--seeds = {a.seeds}: at least 2 (the errors are the seeds' spread)")
    if a.report:
        if not a.out.is_file():
            p.error(f"--out {a.out}: no such file of runs to report on")
        report(a.out)
    else:
        run(a.seeds, a.out)


if __name__ == "__main__":
    main()
