"""Does the slow suite fit what is left of CI's 90 minutes on this machine today?

CI runs on a shared 2-core machine whose speed is not fixed: the issue-15 reference command
(below) took 5.04 s on the host docs/performance.md was measured on, and 17.6-20.7 s on this one
on 2026-12-21 (the same power to the last digit), a day its test suites ran at their recorded
times. The slow suite takes ~49 min at this machine's usual speed (46.7 and 48.7 min in the last
two full runs), with CI's other steps ~18 min: a margin of only 1.3x below 90 minutes. This script
scales the slow suite's usual duration by how much slower than usual the machine runs now,
measured two ways (the reference command, and the README's test command against their usual
times here), takes the larger, and says whether the suite fits.

Usage: python3 .ci/slow_budget.py ELAPSED_S REFERENCE_S DEFAULT_SUITE_S
(CI's seconds so far, the reference command's, and the README test command's)
Prints one line saying what was decided and why; exits 0 if the slow suite fits, 1 if not.
"""

from __future__ import annotations

import sys

#: CI's time limit and the margin kept below it for the unexpected [s].
BUDGET_S = 90 * 60
MARGIN_S = 6 * 60
#: The slow suite (`pytest -m slow -n 0`) on this machine at its usual speed [s].
SLOW_USUAL_S = 49 * 60
#: The reference command at this machine's usual speed [s]: planetmill simulate --speed 400
#: --local-damping 0 --viscous 0.3 --dashpot-mode 3 --dt 2.5e-7 --settle 0.3 --seconds 1 (issue 15's
#: command); 17.6, 18.7, 19.3 and 20.7 s on 2026-12-21, the median of those.
REFERENCE_USUAL_S = 19.0
#: The README's test command (`cargo test --release && python3 -m pytest`) at the usual speed [s]:
#: 11.9 min in CI on 2026-12-21 (the cargo build and tests ~4 min, the Python suite 7.8 min).
DEFAULT_SUITE_USUAL_S = 12.0 * 60


def slowdown(reference_s: float, default_suite_s: float) -> float:
    """How many times slower than usual the machine runs now (never below 1: a faster day
    does not buy a tighter margin)."""
    return max(1.0, reference_s / REFERENCE_USUAL_S, default_suite_s / DEFAULT_SUITE_USUAL_S)


def fits(elapsed_s: float, reference_s: float, default_suite_s: float) -> tuple[bool, str]:
    factor = slowdown(reference_s, default_suite_s)
    expected = SLOW_USUAL_S * factor
    ok = elapsed_s + expected <= BUDGET_S - MARGIN_S
    why = (
        f"{elapsed_s / 60:.1f} min used; the machine runs {factor:.2f}x slower than usual "
        f"(reference command {reference_s:.1f} s against {REFERENCE_USUAL_S} s, default suite "
        f"{default_suite_s / 60:.1f} min against {DEFAULT_SUITE_USUAL_S / 60:.1f} min), so the slow suite "
        f"would take ~{expected / 60:.0f} min of the {(BUDGET_S - MARGIN_S - elapsed_s) / 60:.0f} min left"
    )
    return ok, why


def main(argv: list[str]) -> int:
    if len(argv) != 3:
        print(__doc__, file=sys.stderr)
        return 2
    elapsed_s, reference_s, default_suite_s = (float(a) for a in argv)
    ok, why = fits(elapsed_s, reference_s, default_suite_s)
    if ok:
        print(f"slow suite: runs ({why})")
    else:
        print(
            f"slow suite: SKIPPED, it does not fit CI's 90 minutes today ({why}). "
            "Run it where time allows: python3 -m pytest -m slow -n 0"
        )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
