"""Shared fixtures: tiny mills that run in a fraction of a second."""

import pytest
from planetmill import MillConfig


@pytest.fixture
def tiny() -> MillConfig:
    """The paper's mill with a very short settle phase."""
    return MillConfig(settle_seconds=0.02)
