"""What the loop compares and reads: one registry of the model's outputs, each with the measured
CSV column it is compared with (``planetmill.measured``), its key among a run's steady
estimates (``planetmill.steady``) or the energy series it is a rate of, and how a lab measures
it and a figure labels it. Every other name table of the loop is derived from it."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Observable:
    """A model output the loop fits, reads or proposes to measure.

    ``name``: the output's name in the loop (the summary's unit-suffixed name, [W] or [J]);
    ``column``: the measured CSV column compared with it (None: a diagnostic only);
    ``steady``: its key in ``planetmill.steady.steady_observables`` (None: a sink rate read
    from the cumulative energy ``series`` from the power's steady start);
    ``measurable``: what a lab measures to get it (None: not proposed as a measurement);
    ``label``, ``scale``: a figure's axis label and the factor to its unit."""

    name: str
    column: str | None
    steady: str | None
    series: tuple[str, ...] = ()
    measurable: str | None = None
    label: str = ""
    scale: float = 1.0


OBSERVABLES: dict[str, Observable] = {o.name: o for o in (
    Observable("power_w", "power_w", "power", measurable="motor power (watt-hour meter)", label="power [W]"),
    Observable("friction_power_w", "friction_power_w", "friction_power", label="friction power [W]"),
    Observable("kinetic_per_ball_j", "kinetic_per_ball_j", "kinetic_per_ball",
               measurable="kinetic energy per ball in the lab frame (high-speed video of the balls)",
               label="KE per ball, lab [mJ]", scale=1e3),
    Observable("kinetic_rel_per_ball_j", "kinetic_rel_per_ball_j", "kinetic_rel_per_ball",
               measurable="kinetic energy per ball relative to the bowl (high-speed video from a camera turning with the bowl)",
               label="KE per ball rel. bowl [mJ]", scale=1e3),
    Observable("viscous_power_w", None, None, series=("viscous_normal", "viscous_shear")),
    Observable("local_damping_power_w", None, None, series=("local_damping",)),
)}

#: Model output compared with each measured column.
SUMMARY_OF = {o.column: o.name for o in OBSERVABLES.values() if o.column}
#: Every model output: fitted ones and the diagnostics that read the residual's signature.
DIAGNOSTICS = tuple(OBSERVABLES)
#: Steady estimate (planetmill.steady name) of each output that has one.
STEADY_OF = {o.name: o.steady for o in OBSERVABLES.values() if o.steady}
#: The (mean, sem) keys of each steady estimate in a run's summary (``steady.summary_fields``:
#: the steady name, ``_steady_`` and the output's unit, e.g. ``power_steady_w``, ``power_steady_sem_w``).
SUMMARY_STEADY = {o.name: (f"{o.steady}_steady_{o.name.rsplit('_', 1)[1]}", f"{o.steady}_steady_sem_{o.name.rsplit('_', 1)[1]}")
                  for o in OBSERVABLES.values() if o.steady}
#: Diagnostic sinks read as steady rates from the same start, with their cumulative series.
SINK_SERIES = {o.name: o.series for o in OBSERVABLES.values() if o.series}
#: What a lab measures for each proposed quantity.
MEASURABLE = {o.name: o.measurable for o in OBSERVABLES.values() if o.measurable}
#: Axis labels of the observables in the step figures, and the factor to their unit.
OBSERVABLE_LABEL = {o.name: (o.label, o.scale) for o in OBSERVABLES.values() if o.label}
