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


def test_a_machine_at_its_usual_speed_runs_the_slow_suite():
    # The last full CI runs: ~17 min before the slow suite, the reference command 5.0 s, the
    # README's command ~10 min; 17 + 49 = 66 min, under 90 - 6.
    ok, why = budget.fits(17 * 60, 5.0, 10 * 60)
    assert ok, why
    assert budget.slowdown(5.0, 10 * 60) == 1.0


def test_a_machine_four_times_slower_skips_it_and_says_why():
    # 2026-12-21: the reference command took 20.7 s (4.1x); 49 min of slow suite become ~201.
    ok, why = budget.fits(30 * 60, 20.7, 25 * 60)
    assert not ok
    assert "4.11x slower" in why and "~201 min" in why


def test_the_larger_of_the_two_slowdowns_decides():
    # The reference command ran at its usual speed, but the test suite took twice its usual
    # time (the machine slowed down meanwhile): 2x, 98 min of slow suite, skipped.
    assert budget.slowdown(5.04, 2 * budget.DEFAULT_SUITE_USUAL_S) == 2.0
    assert not budget.fits(20 * 60, 5.04, 2 * budget.DEFAULT_SUITE_USUAL_S)[0]


def test_the_command_line_exits_1_with_the_reason_when_it_does_not_fit():
    done = subprocess.run([sys.executable, str(SCRIPT), "1800", "20.7", "1500"], capture_output=True, text=True)
    assert done.returncode == 1 and "SKIPPED" in done.stdout and "pytest -m slow" in done.stdout
    done = subprocess.run([sys.executable, str(SCRIPT), "1020", "5.0", "600"], capture_output=True, text=True)
    assert done.returncode == 0 and done.stdout.startswith("slow suite: runs")
    assert subprocess.run([sys.executable, str(SCRIPT), "1"], capture_output=True).returncode == 2
