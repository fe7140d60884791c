"""The exceptions planetmill raises; all derive from PlanetmillError.

ConfigError: a setting, option or input file is outside what is allowed (the message names it).
InstabilityError: a run blew up (the message names the step, the ball and the likely cause).
StateError: a saved state or checkpoint cannot be restored.
DataError: a measured-data or results file is malformed (a ValueError too; not a ConfigError).
RunSettingError: a run's milled time or sampling interval is outside its range (a ConfigError,
and a ValueError as it always was).
"""

from __future__ import annotations

from pathlib import Path

from ._core import ConfigError, InstabilityError, PlanetmillError, StateError


class DataError(PlanetmillError, ValueError):
    """A measured-data or results file is malformed; the message names the file, row and column."""


class RunSettingError(ConfigError, ValueError):
    """A run's milled time or sampling interval [s] is not a finite number > 0."""


def read_input(path: str | Path, what: str, error: type[PlanetmillError]) -> bytes:
    """The bytes of an input file, or ``error`` naming ``what`` and the path when the file is
    missing or cannot be read."""
    p = Path(path)
    try:
        return p.read_bytes()
    except FileNotFoundError:
        raise error(f"{what} not found: {p}") from None
    except OSError as e:
        raise error(f"{what} {p} cannot be read: {e.strerror}") from None


__all__ = ["PlanetmillError", "ConfigError", "InstabilityError", "StateError", "DataError", "RunSettingError"]
