"""Run simulations and reduce them to the figures a user reads: power, kinetic energy, the
split of the input power into its sinks, and the energy-balance residual.

Stepping happens in the Rust core with the GIL released; a Python call runs millions of steps.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from . import _core
from .config import MillConfig
from .exceptions import PlanetmillError

#: Default milled time of one run [s].
DEFAULT_SECONDS = 2.0
#: Default sampling interval of the series [s].
DEFAULT_SAMPLE_INTERVAL = 1e-3
#: Energy-balance residual, as a share of the wall work, above which a run warns (SPEC §7:
#: keep it well under 1 %; the default dt gives ~1e-4).
RESIDUAL_WARNING = 5e-3
#: Number of blocks for the block-average uncertainty of the power.
POWER_BLOCKS = 8

SINKS = ("friction", "viscous_normal", "viscous_shear", "local_damping", "rolling", "air_drag", "charge_damping")


class EnergyResidualWarning(UserWarning):
    """A run's energy balance did not close to RESIDUAL_WARNING of its wall work."""


@dataclass
class SimulationResult:
    """One finished run.

    ``series`` holds 1-D arrays sampled every ``sample_interval`` from the start of milling
    (``time`` [s], cumulative energy sums [J]; see ``_core.SERIES_NAMES``), plus
    ``positions_bowl`` and ``velocities`` of shape (samples, N, 3) when balls were recorded.
    ``summary`` is the dict that ``planetmill simulate --json`` prints.
    """

    config: MillConfig
    series: dict[str, np.ndarray]
    summary: dict[str, Any]
    impacts: dict[str, Any] = field(default_factory=dict)
    impact_log: dict[str, np.ndarray] | None = None


def block_power(time_s: np.ndarray, wall_work: np.ndarray, blocks: int = POWER_BLOCKS) -> tuple[float, float]:
    """Mean power [W] of the second half of a run and its standard error from ``blocks`` block
    averages (the power of successive blocks is close to independent once blocks are longer
    than the balls' cycle; with short runs the error is a lower bound)."""
    if len(time_s) < 2 * blocks + 1:
        return float("nan"), float("nan")
    half = len(time_s) // 2
    edges = np.linspace(half, len(time_s) - 1, blocks + 1).round().astype(int)
    p = np.diff(wall_work[edges]) / np.diff(time_s[edges])
    return float(p.mean()), float(p.std(ddof=1) / np.sqrt(blocks))


def summarize(
    config: MillConfig, series: dict[str, np.ndarray], wall_seconds: float, ledger: dict[str, float]
) -> dict[str, Any]:
    """The summary figures of a run (the keys of ``planetmill simulate --json``)."""
    t = series["time"]
    seconds = float(t[-1]) if len(t) else 0.0
    dt = float(config.dt) if config.dt is not None else float("nan")
    steps = int(round(seconds / dt)) if seconds > 0 else 0
    per_second = (lambda x: x / seconds) if seconds > 0 else (lambda x: float("nan"))
    wall_work = ledger["wall_work"]
    half = t >= 0.5 * seconds
    if half.sum() >= 2:
        power_steady = float(np.polyfit(t[half], series["wall_work"][half], 1)[0])
    else:
        power_steady = float("nan")
    _, power_sem = block_power(t, series["wall_work"])
    n = config.n_balls
    summary: dict[str, Any] = {
        "speed_rpm": config.speed_rpm,
        "kinematics": config.kinematics,
        "n_balls": n,
        "seconds": seconds,
        "dt": dt,
        "steps": steps,
        "settle_seconds": config.settle_seconds,
        "local_damping": config.local_damping,
        "viscous_normal": config.viscous_normal,
        "viscous_shear": config.viscous_shear,
        "dashpot_mode": config.dashpot_mode,
        "power_w": per_second(wall_work),
        "power_steady_w": power_steady,
        "power_sem_w": power_sem,
        "kinetic_per_ball_j": float(np.mean(series["kinetic"]) / n) if len(t) else float("nan"),
        "kinetic_rel_per_ball_j": float(np.mean(series["kinetic_rel"]) / n) if len(t) else float("nan"),
        "friction_power_w": per_second(ledger["friction"]),
        "viscous_power_w": per_second(ledger["viscous_normal"] + ledger["viscous_shear"]),
        "viscous_normal_power_w": per_second(ledger["viscous_normal"]),
        "viscous_shear_power_w": per_second(ledger["viscous_shear"]),
        "local_damping_power_w": per_second(ledger["local_damping"]),
        "rolling_power_w": per_second(ledger["rolling"]),
        "air_drag_power_w": per_second(ledger["air_drag"]),
        "charge_damping_power_w": per_second(ledger["charge_damping"]),
        "gravity_power_w": per_second(ledger["gravity_work"]),
        "energy_residual_j": ledger["residual"],
        "energy_residual": abs(ledger["residual"]) / abs(wall_work) if wall_work != 0 else float("nan"),
        "wall_seconds": wall_seconds,
        # Wall time covers the settle phase too, so count its steps.
        "steps_per_second": (steps + round(config.settle_seconds / dt)) / wall_seconds if wall_seconds > 0 else float("nan"),
    }
    summary["friction_fraction"] = summary["friction_power_w"] / summary["power_w"] if wall_work else float("nan")
    return summary


def result_of(config: MillConfig, mill: Any, keep_log: bool = False, series: dict[str, np.ndarray] | None = None) -> SimulationResult:
    """The result of a finished ``_core.Mill`` (``series`` overrides the mill's own, e.g. the
    series of a resumed run)."""
    series = dict(mill.series()) if series is None else series
    ledger = dict(mill.ledger())
    summary = summarize(config, series, mill.wall_seconds, ledger)
    summary["neighbor_rebuilds"] = mill.neighbor_rebuilds
    if summary["energy_residual"] > RESIDUAL_WARNING:
        warnings.warn(
            f"energy balance residual {summary['energy_residual']:.2e} of the wall work exceeds "
            f"{RESIDUAL_WARNING:.0e} at dt = {summary['dt']:.3e} s: the numbers are not to be trusted; use a smaller dt",
            EnergyResidualWarning,
            stacklevel=3,
        )
    impacts = dict(mill.impacts())
    log = dict(mill.impact_log()) if keep_log else None
    return SimulationResult(config=config, series=series, summary=summary, impacts=impacts, impact_log=log)


def simulate(
    config: MillConfig | None = None,
    seconds: float = DEFAULT_SECONDS,
    sample_interval: float = DEFAULT_SAMPLE_INTERVAL,
    record_balls: bool = False,
    keep_impact_log: bool = False,
    settled: dict[str, Any] | None = None,
) -> SimulationResult:
    """Settle the charge, mill for ``seconds`` and return the series and the summary.

    ``settled``: a charge settled already (``settle_charge`` of a config that differs from this
    one in ``speed_rpm`` and ``ramp_seconds`` at most): the run continues from it instead of
    settling, bit-identical to a run that settles itself (``wall_seconds`` counts that settle).

    >>> r = simulate(MillConfig(speed_rpm=200, settle_seconds=0.02), seconds=0.01)
    >>> sorted(r.summary)[:3]
    ['dashpot_mode', 'dt', 'energy_residual']
    """
    cfg = (config or MillConfig()).resolved()
    if settled is None:
        mill = _core.Mill(cfg.core_dict())
        mill.record_balls = record_balls
        mill.keep_impact_log = keep_impact_log
    else:
        mill = _core.Mill.from_settled(cfg.core_dict(), settled, record_balls, keep_impact_log)
    mill.run(seconds, sample_interval)
    return result_of(cfg, mill, keep_impact_log)


def settle_key(config: MillConfig) -> tuple[tuple[str, Any], ...]:
    """What the settle of a config depends on (the core's ``MillConfig::settle_key``: its
    settings as it runs but ``speed_rpm`` and ``ramp_seconds``, as the disc is at rest until
    milling starts), as a hashable value. Runs with equal keys can share one settle
    (``settle_charge``)."""
    return tuple(sorted(_core.settle_key(config.core_dict()).items()))


def settle_charge(config: MillConfig) -> dict[str, Any]:
    """Settle the charge of ``config`` (the disc at rest) and return it for ``simulate(...,
    settled=)`` of any config with the same ``settle_key``: a dict of arrays and numbers, small
    and picklable (``_core.Mill.settle_shared``)."""
    mill = _core.Mill(_core.settle_key(config.core_dict()))
    return dict(mill.settle_shared())


def simulate_many(
    configs: Sequence[MillConfig],
    seconds: float = DEFAULT_SECONDS,
    sample_interval: float = DEFAULT_SAMPLE_INTERVAL,
    threads: int = 0,
    record_balls: bool = False,
    keep_impact_log: bool = False,
) -> list[SimulationResult]:
    """Run independent simulations on ``threads`` cores (0: all) from one call, the GIL
    released. A run that fails raises its error after all runs end. ``record_balls`` and
    ``keep_impact_log`` as in :func:`simulate`, for every run. Runs that differ only in
    ``speed_rpm`` and ``ramp_seconds`` settle once and continue from copies of the settled
    charge (bit-identical to settling each; a speed sweep of 0.1 s runs is ~3x faster)."""
    resolved = [c.resolved() for c in configs]
    flags = {"record_balls": record_balls, "keep_impact_log": keep_impact_log}
    mills = _core.run_many([{**c.core_dict(), **flags} for c in resolved], seconds, sample_interval, threads)
    out = []
    for cfg, m in zip(resolved, mills):
        if isinstance(m, BaseException):
            raise m
        out.append(result_of(cfg, m, keep_impact_log))
    return out


__all__ = ["SimulationResult", "simulate", "simulate_many", "settle_charge", "settle_key", "summarize", "block_power", "PlanetmillError"]
