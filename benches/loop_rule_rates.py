"""How often does the loop's rule err? (issue 25, item 5; docs/loop.md, 'How often the rules err')

False-positive rate on null data and power at a stated effect size, for 4, 5 and 7 speeds, of
the rules the loop applies (``planetmill.loop.judge``: likelihood ratio with the chi-bar-square
reference, its parametric bootstrap, the leave-one-out rule) and of issue 12's rule (the AICc
margin in place of the bootstrap), on the closed-form stand-in of ``planetmill.loop.rates``
(emulators fitted to design points of a known law, so no simulation is run). Prints a Markdown
table and writes JSON with --json.

    python benches/loop_rule_rates.py [--sets 60] [--power-sets 30] [--c0 0.5] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import time

from planetmill.loop import rates


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--sets", type=int, default=60, help="null data sets per number of speeds")
    p.add_argument("--power-sets", type=int, default=30, help="data sets with the effect per number of speeds")
    p.add_argument("--c0", type=float, default=0.5, help="the effect: a drive-train loss c0 [W]")
    p.add_argument("--speeds", type=int, nargs="+", default=[4, 5, 7])
    p.add_argument("--json", help="write the rows here")
    args = p.parse_args()
    rows = []
    for n in args.speeds:
        for c0, sets in ((0.0, args.sets), (args.c0, args.power_sets)):
            t0 = time.perf_counter()
            row = rates.error_rates(n, c0, sets)
            row["wall_s"] = time.perf_counter() - t0
            rows.append(row)
            print(json.dumps(row), flush=True)
    low = float(rates.law(200.0, rates.V_TRUE))
    print(f"\nclosed-form stand-in: P = {rates.P_REF:g} W (n/500)^{rates.EXPONENT:g} / (1 + {rates.DAMPING_SLOPE:g} V), V = {rates.V_TRUE:g}, "
          f"speeds evenly 200-500 r/min, stated sd 3 %, noise 3 % (+) 3 % model error; effect c0 = {args.c0:g} W "
          f"({100 * args.c0 / low:.0f} % of the power at 200 r/min)\n")
    print(f"| speeds | false-positive rate (c0 = 0) | power (c0 = {args.c0:g} W) | issue 12's rule: false positives | issue 12's rule: power |")
    print("|---|---|---|---|---|")
    for n in args.speeds:
        null = next(r for r in rows if r["n_speeds"] == n and r["c0_w"] == 0.0)
        eff = next(r for r in rows if r["n_speeds"] == n and r["c0_w"] != 0.0)
        print(f"| {n} | {null['accepted']}/{null['sets']} = {100 * null['rate']:.1f} % | {eff['accepted']}/{eff['sets']} = "
              f"{100 * eff['rate']:.0f} % | {null['accepted_aicc_rule']}/{null['sets']} | {eff['accepted_aicc_rule']}/{eff['sets']} |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
