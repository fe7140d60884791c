"""Run simulations and reduce them to the figures a user reads: power, kinetic energy, the
split of the input power into its sinks, and the energy-balance residual.

Stepping happens in the Rust core with the GIL released; a Python call runs millions of steps.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import _core
from .config import MillConfig
from .exceptions import ConfigError, PlanetmillError
from .steady import preload, summary_fields

#: Default milled time of one run [s].
DEFAULT_SECONDS = 2.0
#: Default sampling interval of the series [s].
DEFAULT_SAMPLE_INTERVAL = 1e-3
#: Energy-balance residual, as a share of the wall work, above which a run warns (SPEC §7:
#: keep it well under 1 %; the default dt gives ~1e-4).
RESIDUAL_WARNING = 5e-3
#: Number of blocks for the block-average uncertainty of the power.
POWER_BLOCKS = 8

#: The ledger's sinks, in order (the core's ``Term`` enum): each has a ledger entry, a series
#: column and a ``<sink>_power_w`` summary key.
SINKS: tuple[str, ...] = tuple(_core.SINKS)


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
    config: MillConfig,
    series: dict[str, np.ndarray],
    wall_seconds: float,
    ledger: dict[str, float],
    premilled_seconds: float = 0.0,
    settle_steps: int | None = None,
) -> dict[str, Any]:
    """The summary figures of a run (the keys of ``planetmill simulate --json``).
    ``premilled_seconds``: the milled time [s] of the charge the run continued from (``start``
    of :func:`simulate`); its series then starts at that time, and its settle steps were made
    by the charge, counted in ``steps_per_second`` as its wall time is in ``wall_seconds``.
    ``settle_steps``: the steps the settle ran (fewer than ``settle_seconds / dt`` when it ended
    at rest, ``settle_rest_speed``); default ``settle_seconds / dt``."""
    t = series["time"]
    seconds = float(t[-1] - t[0]) if len(t) else 0.0
    dt = float(config.dt) if config.dt is not None else float("nan")
    steps = round(seconds / dt) if seconds > 0 else 0
    per_second = (lambda x: x / seconds) if seconds > 0 else (lambda x: float("nan"))
    wall_work = ledger["wall_work"]
    n = config.n_balls
    steady = summary_fields(series, n)
    sink_powers = {f"{sink}_power_w": per_second(ledger[sink]) for sink in SINKS}
    # The two dashpots together, as the paper reports them, after friction (the JSON's order).
    sink_powers = {
        "friction_power_w": sink_powers.pop("friction_power_w"),
        "viscous_power_w": per_second(ledger["viscous_normal"] + ledger["viscous_shear"]),
        **sink_powers,
    }
    summary: dict[str, Any] = {
        "speed_rpm": config.speed_rpm,
        "kinematics": config.kinematics,
        "n_balls": n,
        "seconds": seconds,
        "dt": dt,
        "steps": steps,
        "settle_seconds": config.settle_seconds,
        "premilled_seconds": premilled_seconds,
        "local_damping": config.local_damping,
        "viscous_normal": config.viscous_normal,
        "viscous_shear": config.viscous_shear,
        "dashpot_mode": config.dashpot_mode,
        # The paper's power (wall work / milled time, start-up included) under both names;
        # power_sem_w is its error (docs/model.md, 'Power').
        "power_w": per_second(wall_work),
        "power_mean_w": per_second(wall_work),
        "power_sem_w": steady["power_mean_sem_w"],
        **steady,
        "kinetic_per_ball_j": float(np.mean(series["kinetic"]) / n) if len(t) else float("nan"),
        "kinetic_rel_per_ball_j": float(np.mean(series["kinetic_rel"]) / n) if len(t) else float("nan"),
        **sink_powers,
        "gravity_power_w": per_second(ledger["gravity_work"]),
        "energy_residual_j": ledger["residual"],
        "energy_residual": abs(ledger["residual"]) / abs(wall_work) if wall_work != 0 else float("nan"),
        "wall_seconds": wall_seconds,
        # Wall time covers the settle phase (and a premilled start) too, so count their steps.
        "steps_per_second": (steps + (round(config.settle_seconds / dt) if settle_steps is None else settle_steps)
                             + round(premilled_seconds / dt)) / wall_seconds
        if wall_seconds > 0
        else float("nan"),
    }
    summary["friction_fraction"] = summary["friction_power_w"] / summary["power_w"] if wall_work else float("nan")
    return summary


def result_of(
    config: MillConfig,
    mill: Any,
    keep_log: bool = False,
    series: dict[str, np.ndarray] | None = None,
    start: MilledCharge | None = None,
) -> SimulationResult:
    """The result of a finished ``_core.Mill`` (``series`` overrides the mill's own, e.g. the
    series of a resumed run; ``start`` the milled charge it continued from)."""
    series = dict(mill.series()) if series is None else series
    ledger = dict(mill.ledger())
    if start is None:
        # A mill continued from a charge settled in another process counts no settle steps of
        # its own, though its wall time holds that settle's: then the config's count.
        summary = summarize(config, series, mill.wall_seconds, ledger, settle_steps=mill.settle_steps_run or None)
    else:
        summary = summarize(config, series, mill.wall_seconds + start.wall_seconds, ledger, start.start.seconds)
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


#: Settings in which a run may differ from the milled charge it continues (``MilledStart``):
#: what the balls dissipate and resist with, and what only the placement, the settle or the
#: bookkeeping read. Everything else (the bowl, its speed and clock, the balls, the stiffnesses,
#: gravity) must be equal, or the restored balls, springs and bowl phase would not be this mill's.
MAY_DIFFER_FROM_MILLED: tuple[str, ...] = (
    "local_damping", "viscous_normal", "viscous_shear", "dashpot_mode", "coulomb_normal", "shear_history",
    "tangential_spring",
    "ball_friction", "wall_friction", "liner_friction", "liner_viscous",
    "ball_restitution", "wall_restitution", "lid_restitution", "hertz_damping", "hertz_impact_speed",
    "rolling_friction", "air_drag_cd", "air_density", "charge_damping",
    "seed", "settle_seconds", "neighbor_skin", "max_overlap_fraction", "dt",
)  # fmt: skip


@dataclass(frozen=True)
class MilledStart:
    """Where a run starts when it continues a charge in motion: the charge of ``config``,
    settled and then milled for ``seconds`` [s], which carries the start-up behind it. A run of
    another config (differing only in ``MAY_DIFFER_FROM_MILLED``) continues from its state at
    that time: the bowl's clock goes on from ``seconds`` (to within half of the run's own step,
    if its ``dt`` differs), the energy sums and impact statistics start afresh, and the run's
    series starts at ``seconds``. What then remains of a transient is the short relaxation to
    the run's own settings, which the steady estimates (``planetmill.steady``) cut off.

    This is the restart-file workflow of DEM codes: many runs that share a speed share one
    start-up (docs/loop.md, 'Design runs')."""

    config: MillConfig
    seconds: float

    def check(self, config: MillConfig) -> None:
        """Raise ConfigError naming the first setting in which ``config`` may not differ."""
        mine, theirs = config.resolved().core_dict(), self.config.resolved().core_dict()
        for name, value in mine.items():
            if name not in MAY_DIFFER_FROM_MILLED and value != theirs[name]:
                raise ConfigError(
                    f"invalid start: the milled charge has {name} = {theirs[name]!r}, this run {value!r}; a run "
                    f"continuing a milled charge may differ from it only in {', '.join(MAY_DIFFER_FROM_MILLED)}"
                )


@dataclass(frozen=True)
class MilledCharge:
    """The charge of a ``MilledStart``, made (``milled_charge``): the mill's full state at the
    end (``_core.Mill.state``, a dict of arrays, picklable) and the wall time it took [s]."""

    start: MilledStart
    state: dict[str, Any]
    wall_seconds: float


def milled_charge(start: MilledStart) -> MilledCharge:
    """Settle the charge of ``start.config`` and mill it for ``start.seconds`` (the energy
    balance checked at every millisecond, as in any run)."""
    cfg = start.config.resolved()
    mill = _core.Mill(cfg.core_dict())
    mill.run(start.seconds, DEFAULT_SAMPLE_INTERVAL)
    return MilledCharge(start, dict(mill.state()), float(mill.wall_seconds))


def _continue_milled(cfg: MillConfig, charge: MilledCharge, record_balls: bool, keep_impact_log: bool) -> Any:
    """The mill of ``cfg`` at the state of ``charge``, milling with its own settings from here."""
    charge.start.check(cfg)
    mill = _core.Mill(cfg.core_dict())
    mill.record_balls = record_balls
    mill.keep_impact_log = keep_impact_log
    state = dict(charge.state)
    # The bowl's clock is step_index * dt: the same time under this run's step.
    state["step_index"] = round(charge.start.seconds / cfg.step_s)
    mill.restore(state)
    mill.reset_ledger()
    mill.sample()
    return mill


#: Steps between two progress calls of ``simulate(on_progress=)`` (~0.1 s of wall time, 15 balls).
PROGRESS_STEPS = 200_000


def _mill_for(mill: Any, seconds: float, sample_interval: float, dt: float, on_progress: Callable[[float], None] | None) -> None:
    """``mill.run(seconds, sample_interval)``, or, with ``on_progress``, the same steps and
    samples in chunks that end on sampling instants (as the kernel's own chunks do), calling
    ``on_progress(milled_seconds)`` before the first and after each."""
    if on_progress is None:
        mill.run(seconds, sample_interval)
        return
    total = round(seconds / dt)
    every = max(1, round(sample_interval / dt))
    if total > 0:
        mill.settle()  # nothing to do for a mill that mills already
    begin = mill.step_index if mill.is_milling else 0
    on_progress(0.0)
    while mill.step_index - begin < total:
        # Sampling instants are multiples of `every` in the step index, counted from the start of milling.
        chunk = every * max(1, PROGRESS_STEPS // every) - mill.step_index % every
        mill.run_steps(min(chunk, total - (mill.step_index - begin)), every)
        on_progress((mill.step_index - begin) * dt)


def simulate(
    config: MillConfig | None = None,
    seconds: float = DEFAULT_SECONDS,
    sample_interval: float = DEFAULT_SAMPLE_INTERVAL,
    record_balls: bool = False,
    keep_impact_log: bool = False,
    settled: dict[str, Any] | None = None,
    start: MilledStart | MilledCharge | None = None,
    on_progress: Callable[[float], None] | None = None,
) -> SimulationResult:
    """Settle the charge, mill for ``seconds`` and return the series and the summary.

    Arguments:

    - ``config``: the mill's settings (``MillConfig``, SI units; default the paper's mill).
    - ``seconds``: milled time [s] after the settle (default 2.0), a finite number > 0.
    - ``sample_interval``: spacing of the series' samples [s] (default 1e-3).
    - ``record_balls``: also keep ``positions_bowl`` [m], ``velocities`` [m/s] and ``spins``
      [rad/s] of every ball at every sample (``series``; the VTK output and ``motion`` read them).
    - ``keep_impact_log``: keep one row per impact in ``result.impact_log`` (``impacts``
      always holds their statistics).
    - ``settled``: a charge settled already (``settle_charge`` of a config that differs from
      this one in ``speed_rpm`` and ``ramp_seconds`` at most): the run continues from it instead
      of settling, bit-identical to a run that settles itself (``wall_seconds`` counts that
      settle).
    - ``start``: continue a charge in motion instead (a ``MilledStart``, made here, or its
      ``MilledCharge`` made already), past the start-up; ``summary['premilled_seconds']`` says
      how long it had milled. ConfigError if this config may not continue it.
    - ``on_progress``: ``on_progress(milled_seconds)`` is called as the run goes (every ~0.1 s
      of wall time for the paper's mill); the same steps and samples as without it.

    Returns a ``SimulationResult``: ``config`` (resolved: ``dt`` filled in), ``series`` (time
    [s] and the cumulative energy sums [J], see ``_core.SERIES_NAMES``), ``summary``,
    ``impacts`` (and ``impact_log``). Raises ConfigError for a bad setting, InstabilityError
    if the run blows up (naming the step, or the settle's step, and the ball).

    The summary's keys (``planetmill simulate --json`` prints the same dict; W = J/s):

    - the run: ``speed_rpm`` [r/min], ``kinematics``, ``n_balls``, ``seconds`` (milled) [s],
      ``dt`` [s], ``steps`` (milling steps), ``settle_seconds`` [s], ``premilled_seconds`` [s],
      ``local_damping`` (L_d), ``viscous_normal`` (V_dn), ``viscous_shear`` (V_ds),
      ``dashpot_mode``;
    - power, the paper's definition: ``power_w`` = ``power_mean_w`` (wall work / milled time,
      start-up included) [W], its standard error ``power_sem_w`` = ``power_mean_sem_w`` [W];
    - steady power, the start-up cut off (``planetmill.steady``): ``power_steady_w``,
      ``power_steady_sem_w`` [W], ``power_steady_ess`` (effective number of independent
      samples), ``steady_start_s`` (where the steady part starts) [s];
      ``friction_power_steady_w`` and ``friction_power_steady_sem_w`` [W],
      ``kinetic_per_ball_steady_j``, ``kinetic_per_ball_steady_sem_j``,
      ``kinetic_rel_per_ball_steady_j`` and ``kinetic_rel_per_ball_steady_sem_j`` [J];
    - kinetic energy per ball averaged over the run: ``kinetic_per_ball_j`` (lab frame) and
      ``kinetic_rel_per_ball_j`` (relative to the bowl) [J];
    - where the power goes, each the sink's energy / milled time [W]: ``friction_power_w``,
      ``viscous_power_w`` (both dashpots) = ``viscous_normal_power_w`` +
      ``viscous_shear_power_w``, ``local_damping_power_w``, ``rolling_power_w``,
      ``air_drag_power_w``, ``charge_damping_power_w``; ``shear_stiffness_power_w``, the
      shear strain energy that Hertz–Mindlin's overlap-dependent k_t releases under a held
      shear force, |F_s|^2 / 2 (1/k_old - 1/k_new) per contact and step (signed, not a
      dissipation; 0 for the linear law; docs/model.md §7); ``gravity_power_w`` (work of
      gravity / time, about 0); ``friction_fraction`` (friction_power_w / power_w);
    - the energy ledger: ``energy_residual_j`` (input - stored - dissipated) [J] and
      ``energy_residual`` (its size / wall work; above 5e-3 the run warns);
    - the machine: ``wall_seconds`` [s], ``steps_per_second`` (settle steps included) [1/s],
      ``neighbor_rebuilds``.

    >>> r = simulate(MillConfig(speed_rpm=200, settle_seconds=0.02), seconds=0.01)
    >>> sorted(r.summary)[:3]
    ['air_drag_power_w', 'charge_damping_power_w', 'dashpot_mode']
    """
    cfg = (config or MillConfig()).resolved()
    preload()  # the summary's pymbar, imported while the kernel steps
    if start is not None:
        if settled is not None:
            raise ConfigError("invalid run: give a settled charge or a milled start, not both")
        charge = start if isinstance(start, MilledCharge) else milled_charge(start)
        mill = _continue_milled(cfg, charge, record_balls, keep_impact_log)
        _mill_for(mill, seconds, sample_interval, cfg.step_s, on_progress)
        return result_of(cfg, mill, keep_impact_log, start=charge)
    if settled is None:
        mill = _core.Mill(cfg.core_dict())
        mill.record_balls = record_balls
        mill.keep_impact_log = keep_impact_log
    else:
        mill = _core.Mill.from_settled(cfg.core_dict(), settled, record_balls, keep_impact_log)
    _mill_for(mill, seconds, sample_interval, cfg.step_s, on_progress)
    return result_of(cfg, mill, keep_impact_log)


def simulate_together(
    configs: Sequence[MillConfig],
    seconds: float = DEFAULT_SECONDS,
    sample_interval: float = DEFAULT_SAMPLE_INTERVAL,
    settled: dict[str, Any] | None = None,
    start: MilledStart | MilledCharge | None = None,
    threads: int = 1,
) -> list[SimulationResult | PlanetmillError]:
    """Runs that share their start, stepped together: each config's run continues the
    ``settled`` charge, or the milled ``start`` (made here once if it is a ``MilledStart``), or
    (neither) settles itself, and ``_core.mill_many`` mills them on ``threads`` threads, those
    of one shape four at a time in SIMD lanes. Each result equals ``simulate(config, seconds,
    sample_interval, settled=settled, start=start)`` bit for bit but for the timings
    (``wall_seconds``: its lane group's; ``neighbor_rebuilds``). Returns, per config, its
    result or the PlanetmillError its run raised; a milled start that cannot be made raises.
    (How a sweep's worker makes up to four runs of one start group: ``planetmill.sweep``.)"""
    if start is not None and settled is not None:
        raise ConfigError("invalid run: give a settled charge or a milled start, not both")
    resolved = [c.resolved() for c in configs]
    preload()
    charge = None if start is None else start if isinstance(start, MilledCharge) else milled_charge(start)
    out: list[SimulationResult | PlanetmillError | None] = [None] * len(resolved)
    built: list[tuple[int, Any]] = []
    for i, cfg in enumerate(resolved):
        try:
            if charge is not None:
                mill = _continue_milled(cfg, charge, False, False)
            elif settled is not None:
                mill = _core.Mill.from_settled(cfg.core_dict(), settled, False, False)
            else:
                mill = _core.Mill(cfg.core_dict())
        except PlanetmillError as e:
            out[i] = e
            continue
        built.append((i, mill))
    failures = _core.mill_many([m for _, m in built], seconds, sample_interval, threads)
    for (i, mill), err in zip(built, failures):
        out[i] = err if err is not None else result_of(resolved[i], mill, start=charge)
    return [r for r in out if r is not None]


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
    preload()
    mills = _core.run_many([{**c.core_dict(), **flags} for c in resolved], seconds, sample_interval, threads)
    out = []
    for cfg, m in zip(resolved, mills):
        if isinstance(m, BaseException):
            raise m
        out.append(result_of(cfg, m, keep_impact_log))
    return out


__all__ = [
    "MAY_DIFFER_FROM_MILLED",
    "MilledCharge",
    "MilledStart",
    "PlanetmillError",
    "SimulationResult",
    "block_power",
    "milled_charge",
    "settle_charge",
    "settle_key",
    "simulate",
    "simulate_many",
    "simulate_together",
    "summarize",
]
