"""The likelihood's error model: the measurement's sd (stated, or assumed where the data give
none) and a model error proportional to the measured value, in quadrature."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..measured import Measured
from .defaults import ASSUMED_SD, MODEL_ERROR


def _sigma(data: Measured, out: str, i: int, assumed_sd: float, model_error: float) -> float:
    """Measurement sd and model error of one data point, in quadrature."""
    y = abs(float(data.columns[out][i]))
    meas = float(data.power_sd[i]) if out == "power_w" and data.power_sd is not None else assumed_sd * y
    return math.hypot(meas, model_error * y)


@dataclass(frozen=True)
class Errors:
    """The likelihood's error model: ``assumed_sd`` where the data give none, ``model_error``."""

    assumed_sd: float = ASSUMED_SD
    model_error: float = MODEL_ERROR


#: The default error model (a module-level instance: a frozen dataclass, safe as a default argument).
DEFAULT_ERRORS = Errors()
