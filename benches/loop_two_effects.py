"""Does the loop find two hidden effects at its default design runs? (issue 16, docs/loop.md,
'More than one effect'). 'Measured' data are made by planetmill with two effects switched on
and hidden (2 % noise, 5 speeds, power, friction power and kinetic energy relative to the
bowl, each value a 1 s run from its own charge milled 0.5 s, up to 3 seeds); the loop runs
with every candidate, 1 s design runs continuing the base model's milled charge, one seed a
point. Prints per data set the accepted effects with their 95 % intervals and every step's
errors and what was tried on top. Tens of minutes on two cores with a fresh store; the store
keeps the design runs, so a second data set on the same model costs only its own runs.

    python benches/loop_two_effects.py --store /tmp/two.sqlite drive+rolling charge+rolling
"""

from __future__ import annotations

import argparse
import json
import time

from planetmill import MillConfig
from planetmill.loop import run_loop, synthetic_data

SPEEDS = (200.0, 275.0, 350.0, 425.0, 500.0)
COLUMNS = ("power_w", "friction_power_w", "kinetic_rel_per_ball_j")
BASE = MillConfig(settle_seconds=0.05)
TRUTH = BASE.with_(viscous_normal=0.3, viscous_shear=0.3)
DATA_SETS = {
    "drive+rolling": {"hidden": {"rolling_friction": 0.07}, "drive_train": {"c0_w": 35.0}},
    "charge+rolling": {"hidden": {"charge_damping": 20.0, "rolling_friction": 0.25}},
    "charge+drive": {"hidden": {"charge_damping": 70.0}, "drive_train": {"c0_w": 35.0}},
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data_sets", nargs="+", choices=sorted(DATA_SETS))
    ap.add_argument("--store", required=True, help="results store (SQLite file) kept between data sets")
    ap.add_argument("--seconds", type=float, default=1.0, help="milled time of each design and data run [s]")
    ap.add_argument("--max-replicas", type=int, default=1, help="design runs per point (seeds)")
    ap.add_argument("--json-dir", help="write each data set's loop JSON here")
    args = ap.parse_args()
    for name in args.data_sets:
        t = time.time()
        data = synthetic_data(TRUTH, SPEEDS, args.seconds, columns=COLUMNS, noise=0.02, seed=1, store=args.store,
                              max_replicas=3, **DATA_SETS[name])
        j = run_loop(data, BASE, seconds=args.seconds, store=args.store, max_replicas=args.max_replicas, progress=False).to_json()
        if args.json_dir:
            with open(f"{args.json_dir}/loop-{name}.json", "w") as f:
                json.dump(j, f, default=str)
        found = [(e["effect"], {k: (round(v["value"], 4), [round(c, 4) for c in v["ci95"]]) for k, v in e["params"].items()})
                 for e in j["effects"]]
        print(f"{name}: {round(time.time() - t)} s wall; effects {found}", flush=True)
        for st in j["steps"]:
            print(f"  step + {st['added']}: error {st['error_pct']:.2f} %, LOO {st['loo_error_pct']:.2f} %, AICc {st['aicc']:.2f}"
                  + (f" ({st['reason']})" if st.get("reason") else ""), flush=True)
            for tried in st.get("next_tried", []):
                why = tried.get("not_supported_because") or tried.get("why") or "supported"
                print(f"    tried {tried['effect']}: p = {tried.get('lr_p_value')}, AICc {tried.get('aicc')}, "
                      f"LOO {tried.get('loo_error_pct')} %: {why}", flush=True)


if __name__ == "__main__":
    main()
