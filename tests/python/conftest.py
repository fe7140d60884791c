"""Shared fixtures: tiny mills that run in a fraction of a second."""

import os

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
