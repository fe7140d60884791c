"""Shared fixtures: tiny mills that run in a fraction of a second; the files' order."""

import os
from pathlib import Path

import pytest
from planetmill import MillConfig


@pytest.fixture(scope="session")
def store(tmp_path_factory):
    """One results store for every loop test of the session (test_loop.py, test_loop_steps.py),
    so that their design runs are made once. PLANETMILL_TEST_STORE keeps it between local
    sessions (CI: a fresh one)."""
    return os.environ.get("PLANETMILL_TEST_STORE") or tmp_path_factory.mktemp("loop") / "runs.db"


@pytest.fixture
def tiny() -> MillConfig:
    """The paper's mill with a very short settle phase."""
    return MillConfig(settle_seconds=0.02)


#: The files whose tests take minutes, longest first (``pytest --durations``: the report's two
#: ``reproduce --tiny``, the fast loop checks' design runs). They are collected first, and
#: pyproject.toml's ``--no-loadscope-reorder`` keeps that order, so that the two xdist workers
#: start on them at once and the short files fill in around them; ordered by their number of
#: tests (xdist's default), they were handed out last and one worker ran them alone at the end.
LONGEST_FIRST = ("test_report.py", "test_loop_fast.py", "test_loop_rule.py", "test_milled_start.py", "test_checkpoint.py",
                 "test_calibrate.py", "test_resume.py", "test_sweep.py")


def pytest_collection_modifyitems(items):
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    # A stable sort: within a file the tests keep their order (module fixtures, a rerun after its run).
    items.sort(key=lambda item: rank.get(Path(str(item.fspath)).name, len(rank)))
