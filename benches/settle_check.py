"""Does the settle change the steady milling? Runs the paper mill at 200-500 r/min, several
seeds, with three settles: today's fixed 0.3 s; the settle that ends at rest
(``settle_rest_speed`` 1 mm/s held 10 ms, capped at 2 s); and a short fixed 0.05 s. Prints,
per speed and settle, the seed mean of the steady power, friction power and kinetic energy per
ball with their standard errors (seed scatter and each run's own error combined), the
difference against the fixed 0.3 s settle in units of the combined error, and the settle's
simulated length.

    python benches/settle_check.py --seeds 4 --seconds 1.5
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

from planetmill import MillConfig, _core
from planetmill.simulate import simulate_many

SETTLES = {
    "fixed 0.3 s": {"settle_seconds": 0.3},
    "at rest (cap 2 s)": {"settle_seconds": 2.0, "settle_rest_speed": 1e-3, "settle_rest_seconds": 0.01},
    "fixed 0.05 s": {"settle_seconds": 0.05},
}
KEYS = [("power_steady_w", "power_steady_sem_w"), ("friction_power_steady_w", "friction_power_steady_sem_w"),
        ("kinetic_per_ball_steady_j", "kinetic_per_ball_steady_sem_j")]


def seed_mean(values: list[float], sems: list[float]) -> tuple[float, float]:
    """Mean over seeds and its error: the larger of the seed scatter's and the runs' own."""
    n = len(values)
    scatter = statistics.stdev(values) / math.sqrt(n) if n > 1 else float("nan")
    own = math.sqrt(sum(s * s for s in sems)) / n
    return statistics.fmean(values), max(scatter, own)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--seconds", type=float, default=1.5)
    parser.add_argument("--speeds", type=float, nargs="+", default=[200.0, 300.0, 400.0, 500.0])
    parser.add_argument("--settles", nargs="+", default=list(SETTLES), choices=list(SETTLES),
                        help="the settles to run; the first is the reference")
    args = parser.parse_args()
    base = {"dt": 2.5e-7}
    reference = args.settles[0]
    results: dict[tuple[str, float], list[dict]] = {}
    for name in args.settles:
        settle = SETTLES[name]
        configs = [MillConfig(**base, **settle, speed_rpm=s, seed=seed)  # type: ignore[arg-type]
                   for s in args.speeds for seed in range(1, args.seeds + 1)]
        start = time.perf_counter()
        runs = simulate_many(configs, seconds=args.seconds)
        wall = time.perf_counter() - start
        for cfg, run in zip(configs, runs):
            results.setdefault((name, cfg.speed_rpm), []).append(run.summary)
        lengths = []
        for seed in range(1, args.seeds + 1):
            mill = _core.Mill(MillConfig(**base, **settle, seed=seed).core_dict())  # type: ignore[arg-type]
            mill.settle()
            lengths.append(mill.settle_steps_run * base["dt"])
        print(f"{name}: settle lengths {[round(x, 3) for x in lengths]} s; batch wall time {wall:.1f} s", flush=True)
        print(f"{'r/min':>6} {'settle':<18} " + " ".join(f"{k:>34}" for k, _ in KEYS))
        for speed in args.speeds:
            ref = results[(reference, speed)]
            cells = []
            for k, e in KEYS:
                ref_mean, ref_err = seed_mean([r[k] for r in ref], [r[e] for r in ref])
                mine = results[(name, speed)]
                mean, err = seed_mean([r[k] for r in mine], [r[e] for r in mine])
                z = (mean - ref_mean) / math.hypot(err, ref_err) if name != reference else 0.0
                cells.append(f"{mean:>12.5g} +- {err:<9.3g} z={z:>+5.2f}")
            print(f"{speed:>6.0f} {name:<18} " + " ".join(f"{c:>34}" for c in cells), flush=True)


if __name__ == "__main__":
    main()
