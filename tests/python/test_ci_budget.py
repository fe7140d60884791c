"""CI's rule for the slow suite (.ci/slow_budget.py): it runs on a machine at its usual speed
and is skipped, saying why, when the machine is slow enough that it would overrun 90 minutes."""

import importlib.util
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / ".ci" / "slow_budget.py"
spec = importlib.util.spec_from_file_location("slow_budget", SCRIPT)
budget = importlib.util.module_from_spec(spec)
spec.loader.exec_module(budget)
USUAL_REF = budget.REFERENCE_USUAL_S
USUAL_SUITE = budget.DEFAULT_SUITE_USUAL_S


def test_a_machine_at_its_usual_speed_runs_the_slow_suite():
    # CI of 2026-12-21: 17.5 min before the slow suite, the reference command 17.6 s, the
    # README's command 11.9 min; 17.5 + 49 = 66.5 min, under 90 - 6.
    ok, why = budget.fits(17.5 * 60, 17.6, 11.9 * 60)
    assert ok, why
    assert budget.slowdown(17.6, 11.9 * 60) == 1.0


def test_a_machine_four_times_slower_skips_it_and_says_why():
    # Four times the usual reference time: 49 min of slow suite become ~196 min.
    ok, why = budget.fits(30 * 60, 4 * USUAL_REF, USUAL_SUITE)
    assert not ok
    assert "4.00x slower" in why and "~196 min" in why


def test_the_larger_of_the_two_slowdowns_decides():
    # The reference command ran at its usual speed, but the test suite took twice its usual
    # time (the machine slowed down meanwhile): 2x, 98 min of slow suite, skipped.
    assert budget.slowdown(USUAL_REF, 2 * USUAL_SUITE) == 2.0
    assert not budget.fits(20 * 60, USUAL_REF, 2 * USUAL_SUITE)[0]
    # 1.2x on a usual start: 17.5 + 58.8 = 76.3 min still fits 84.
    assert budget.fits(17.5 * 60, 1.2 * USUAL_REF, USUAL_SUITE)[0]


def test_the_command_line_exits_1_with_the_reason_when_it_does_not_fit():
    done = subprocess.run([sys.executable, str(SCRIPT), "1800", str(4 * USUAL_REF), str(USUAL_SUITE)], capture_output=True, text=True)
    assert done.returncode == 1 and "SKIPPED" in done.stdout and "pytest -m slow" in done.stdout
    done = subprocess.run([sys.executable, str(SCRIPT), "1050", "17.6", "714"], capture_output=True, text=True)
    assert done.returncode == 0 and done.stdout.startswith("slow suite: runs")
    assert subprocess.run([sys.executable, str(SCRIPT), "1"], capture_output=True).returncode == 2
