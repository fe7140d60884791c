"""The design runs' shared step (issue 23) against each run at its own recommended step, interleaved.

``planetmill.loop.run_loop`` on the data of tests/python/test_loop_fast.py's first test (a
drive-train loss of 35 W hidden; candidates drive_train and air_drag; 0.15 s runs, one replica),
``--rounds`` times in both ways, alternating which goes first, each time with a fresh results
store. ``--premill`` sets the design runs' start (0: from rest, as the test; 0.5: the loop's
default, where every design point at one speed and seed continues one milled charge, one start
group). "own" is each run at its own recommended step (``planetmill.loop.design.SHARED_STEP``
False, the default), "shared" the rule on.

Prints per way: the median wall time of the whole loop and inside its ``run_sweep`` calls, the
median of the rounds' ratios (own / shared), how many runs the sweeps put into batch jobs (lanes)
and how many went alone, the runs' median and largest energy residual (share of the wall work),
and whether the verdict, error and parameters came out the same every time.

    PYTHONPATH=python nice -n 10 python3 benches/loop_shared_step.py --premill 0.5 --rounds 2
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--premill", type=float, default=0.5)
    ap.add_argument("--workers", type=int, default=None)
    args = ap.parse_args()

    from planetmill import MillConfig
    from planetmill import sweep as sweep_mod
    from planetmill.loop import design, run_loop, synthetic_data

    base = MillConfig(settle_seconds=0.05)
    truth = base.with_(viscous_normal=0.3, viscous_shear=0.3)
    speeds, seconds = (200.0, 350.0, 500.0), 0.15
    loop_kw = {"max_replicas": 1, "progress": False, "premill_seconds": args.premill, "workers": args.workers,
               "direct_every_candidate": True}
    in_sweeps = [0.0]
    records: list = []
    jobs = {"batched": 0, "alone": 0}
    real_sweep, real_settled = sweep_mod.run_sweep, sweep_mod._Plan.settled

    def timed(*a, **kw):
        t0 = time.perf_counter()
        try:
            out = real_sweep(*a, **kw)
            records.extend(out)
            return out
        finally:
            in_sweeps[0] += time.perf_counter() - t0

    def counted(self, group, out, per_job=1):
        made, failed = real_settled(self, group, out, per_job)
        for j in made:
            jobs["batched" if j[0] == "batch" else "alone"] += len(self.keys_of(j))
        return made, failed

    sweep_mod.run_sweep = timed
    sweep_mod._Plan.settled = counted
    default = design.SHARED_STEP
    modes = ("shared", "own")
    times: dict[str, list[tuple[float, float]]] = {m: [] for m in modes}
    verdicts: dict[str, set[str]] = {m: set() for m in modes}
    residuals: dict[str, list[float]] = {m: [] for m in modes}
    counts: dict[str, list[tuple[int, int, int, int]]] = {m: [] for m in modes}
    with tempfile.TemporaryDirectory() as tmp:
        data = synthetic_data(truth, speeds, seconds, columns=("power_w", "friction_power_w", "kinetic_rel_per_ball_j"),
                              noise=0.02, seed=1, store=Path(tmp) / "data.db", max_replicas=3, premill_seconds=0.0,
                              drive_train={"c0_w": 35.0}, workers=args.workers)
        for r in range(args.rounds):
            for mode in (modes if r % 2 == 0 else modes[::-1]):
                design.SHARED_STEP = mode == "shared"
                in_sweeps[0] = 0.0
                records.clear()
                jobs.update(batched=0, alone=0)
                t0 = time.perf_counter()
                j = run_loop(data, base, candidates=("drive_train", "air_drag"), seconds=seconds,
                             store=Path(tmp) / f"runs-{r}-{mode}.db", **loop_kw).to_json()
                total = time.perf_counter() - t0
                times[mode].append((total, in_sweeps[0]))
                verdicts[mode].add(json.dumps([j["effect"], j["error_after_pct"], j["effect_params"]], sort_keys=True))
                residuals[mode] = [float(rec.summary["energy_residual"]) for rec in records]
                steps = {rec.config.step_s for rec in records}
                counts[mode].append((len(records), jobs["batched"], jobs["alone"], len(steps)))
                print(f"round {r} {mode:6s}: loop {total:6.1f} s, in its sweeps {in_sweeps[0]:6.1f} s, effect {j['effect']}, "
                      f"runs {len(records)} ({jobs['batched']} in batch jobs, {jobs['alone']} alone after a group start), "
                      f"steps used {sorted(steps)}", flush=True)
    design.SHARED_STEP = default
    for i, name in enumerate(("loop", "in its sweeps")):
        s = [t[i] for t in times["shared"]]
        o = [t[i] for t in times["own"]]
        ratios = [y / x for x, y in zip(s, o)]
        print(f"{name}: median shared {statistics.median(s):.1f} s, own {statistics.median(o):.1f} s, "
              f"median ratio own / shared {statistics.median(ratios):.3f} (rounds: {', '.join(f'{q:.3f}' for q in ratios)})")
    for m in modes:
        res = residuals[m]
        print(f"{m}: runs, in batch jobs, alone, distinct steps per round {counts[m]}; energy residual median "
              f"{statistics.median(res):.2e}, largest {max(res):.2e}")
    same = verdicts["shared"] == verdicts["own"] and len(verdicts["shared"]) == 1
    print(f"same verdict, error and parameters every time: {same}")
    if not same:
        print(verdicts)


if __name__ == "__main__":
    main()
