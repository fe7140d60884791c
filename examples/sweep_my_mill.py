"""A speed sweep of your own mill: copy this file and edit MY_MILL.

Runs one simulation per disc speed on all cores, keeps every finished run in an SQLite store
(stop it with Ctrl-C and start it again: only the missing runs are made), prints a table and
plots power and kinetic energy per ball against speed.

    python sweep_my_mill.py                         # 2 s of milling per speed
    python sweep_my_mill.py --seconds 0.5 --speeds 150 250 350
    python sweep_my_mill.py --scheduler tcp://10.0.0.5:8786   # on a Dask cluster
"""

from __future__ import annotations

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from planetmill import MillConfig
from planetmill.sweep import speed_sweep

# Your mill, SI units: here a smaller steel-ball charge in the paper's bowl (edit freely; the
# field names are those of planetmill.MillConfig).
MY_MILL = MillConfig(
    n_balls=20,
    ball_radius=0.0075,
    ball_density=7800.0,  # steel [kg/m^3]
    ball_friction=0.25,
    wall_friction=0.25,
    local_damping=0.4,
    viscous_normal=0.5,
    viscous_shear=0.5,
)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--speeds", type=float, nargs="+", default=[200, 300, 400, 500], help="disc speeds [r/min]")
    p.add_argument("--seconds", type=float, default=2.0, help="milled time per run [s]")
    p.add_argument("--settle", type=float, default=0.3, help="settle time before milling [s]")
    p.add_argument("--store", default="my_mill_runs.sqlite", help="results store (SQLite file)")
    p.add_argument("--scheduler", help="Dask scheduler address (default: local processes)")
    p.add_argument("--out", default="my_mill_power.png", help="figure file")
    args = p.parse_args()

    base = MY_MILL.with_(settle_seconds=args.settle)
    runs = speed_sweep(base, args.speeds, seconds=args.seconds, store=args.store, scheduler=args.scheduler)

    # Two powers per run: the mean (wall work / milled time, the paper's definition, start-up
    # included) and the steady draw after the start-up; compare a measured power with the steady one.
    print(f"{'speed r/min':>12} {'mean W':>9} {'±sem W':>7} {'steady W':>9} {'±sem W':>7} {'KE/ball J':>10} "
          f"{'friction %':>10} {'reused':>7}")
    for r in runs:
        s = r.summary
        print(
            f"{s['speed_rpm']:>12.0f} {s['power_mean_w']:>9.2f} {s['power_mean_sem_w']:>7.2f} "
            f"{s['power_steady_w']:>9.2f} {s['power_steady_sem_w']:>7.2f} "
            f"{s['kinetic_per_ball_j']:>10.4g} {100 * s['friction_fraction']:>10.1f} {r.reused!s:>7}"
        )

    speeds = [r.summary["speed_rpm"] for r in runs]
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.5), constrained_layout=True)
    a.errorbar(speeds, [r.summary["power_mean_w"] for r in runs], yerr=[r.summary["power_mean_sem_w"] for r in runs],
               marker="o", label="mean (wall work / milled time) ± its standard error")
    a.errorbar(speeds, [r.summary["power_steady_w"] for r in runs], yerr=[r.summary["power_steady_sem_w"] for r in runs],
               marker="s", label="steady (start-up cut off) ± its standard error")
    a.set(xlabel="disc speed [r/min]", ylabel="power [W]", title="power drawn")
    a.legend(fontsize=8, loc="upper left")  # the power rises with speed: the upper left is free of data
    b.plot(speeds, [r.summary["kinetic_per_ball_j"] for r in runs], marker="s")
    b.set(xlabel="disc speed [r/min]", ylabel="kinetic energy per ball [J]", title="mean kinetic energy (lab)")
    fig.savefig(args.out, dpi=120)
    print(f"figure: {args.out}; runs kept in {args.store}")


if __name__ == "__main__":
    main()
