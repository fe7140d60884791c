"""planetmill: discrete-element simulation of planetary ball mills.

A Rust kernel (the PFC linear contact model with slip, local and viscous damping, the bowl's
planetary motion, and an energy ledger) driven from Python::

    from planetmill import MillConfig, simulate
    result = simulate(MillConfig(speed_rpm=300), seconds=2.0)
    print(result.summary["power_w"], result.summary["energy_residual"])

Modules follow the user's work: ``config`` (settings), ``simulate`` (one run), ``sweep``
(many runs and the results store), ``calibrate`` (fit damping to measured power), ``loop``
(find and add the effect the model lacks), ``report`` (the paper's study, with figures).
"""

from . import _core
from .config import MillConfig
from .exceptions import (
    ConfigError,
    DataError,
    InstabilityError,
    PlanetmillError,
    StateError,
)
from .simulate import EnergyResidualWarning, SimulationResult, simulate, simulate_many

__version__ = _core.__version__
Mill = _core.Mill

__all__ = [
    "ConfigError",
    "DataError",
    "EnergyResidualWarning",
    "InstabilityError",
    "Mill",
    "MillConfig",
    "PlanetmillError",
    "SimulationResult",
    "StateError",
    "__version__",
    "simulate",
    "simulate_many",
]
