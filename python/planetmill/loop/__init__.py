"""Close the loop with measured data: fit a base model with one parameter set for all speeds,
read its residual, try each candidate missing effect, and keep one only on evidence.

How it stays cheap: for every model family (the base model, and the base model with one
effect) the simulated observables at each measured speed are replaced by an emulator of the
mean response in the free parameters, a Gaussian process fitted to a factorial design of runs
with each run's own steady SEM as its noise (issue 25; ``emulator='polynomial'`` keeps issue
12's weighted polynomials).
Every design run goes through the sweep machinery, so runs are parallel and stored, and a rerun
or another data set on the same model reuses them. Fits, profiles, leave-one-speed-out
predictions and their uncertainties are then done on the surfaces with scipy, which costs no
simulation.

What the loop compares (issue 12): steady values of every run (``planetmill.steady``: start-up
cut where the series shows it, errors from the statistical inefficiency), each design point
replicated with other placement seeds until its error is below ``precision`` x the
measurement's sd (or ``max_replicas`` is reached, said per point). The likelihood carries a
model error and no emulator variance: sigma^2 = sd_measured^2 + (model_error x measured)^2;
where the emulator's sd exceeds a third of the measurement's the point is flagged
``unresolved`` (issue 25). Every candidate is scored against the same reference, the base model
at its own best fit (or its own family's 'off', whichever fits better). An effect is accepted
only if (a) the likelihood ratio rejects its 'off' value at 5 % with the boundary-valid
chi-bar-square reference (Self & Liang 1987), (b) also against its parametric bootstrap under
the fitted reference (issue 25; it replaced issue 12's AICc margin), and (c) its
leave-one-speed-out error is lower by more than that error's own standard error; and it is not
accepted where a plausible rival the rules did not support predicts the left-out speeds
better. Design ranges grow where a fit sits on a bound that is not physical;
intervals are profile-likelihood intervals inside the physical range; where rivals cannot be
told apart the loop names the one measurement that separates them best. docs/loop.md has the
details and the choices.

The package, by concern (issue 25): ``effects`` (the effect catalogue: ``EFFECTS``, one entry
per effect), ``observables`` (``OBSERVABLES``: measured columns, steady keys, model outputs),
``defaults``, ``design`` (design points, families, runs), ``surfaces``, ``error_model``,
``emulators``, ``fits``, ``selection`` (rules and forward selection), ``bootstrap``, ``rates``
(the rules' error rates on a closed-form stand-in), ``direct`` (direct runs at the verdict),
``next_measurement``, ``synthetic``,
``result``, ``run`` (``run_loop``), ``report``, ``figures`` and ``cli``. Every name other
modules, tests and benches use is importable from ``planetmill.loop`` itself.
"""

from __future__ import annotations

from .bootstrap import BOOTSTRAP_DRAWS, bootstrap_lr_p
from .cli import add_subcommand, cmd_loop
from .defaults import (
    AICC_MARGIN,
    ALPHA,
    ASSUMED_SD,
    BLOCK_LEVELS,
    DESIGN_SECONDS,
    MAX_EXTENSIONS,
    MAX_REPLICAS,
    MILL_SPEED_RANGE,
    MODEL_ERROR,
    ON_BOUND,
    PRECISION,
    PREMILL_SECONDS,
    SURFACE_FLOOR,
    VIDEO_SD,
    WAVES,
)
from .design import (
    DesignPoint,
    Family,
    _bracket,
    _run_points,
    _targets,
    bring_to_precision,
    build_families,
    extend_family,
    joint_family,
    milled_start,
    refine_at_fits,
    run_observables,
)
from .direct import direct_scores
from .effects import (
    BASE_PARAMS,
    DRIVE_BOUND_W,
    DRIVE_TERMS,
    DRIVE_UNITS,
    EFFECT_NAMES,
    EFFECTS,
    KERNEL_EFFECTS,
    LOSS_EFFECTS,
    SIGNATURES,
    Effect,
    Param,
)
from .emulators import Emulator, EmulatorStack
from .error_model import Errors, _sigma
from .figures import step_figures, write_figures
from .fits import Fit, Model, _forward_jacobian, _least_squares, _residuals, fit_model, loo_errors, profile_interval, relative_errors
from .next_measurement import next_measurement
from .observables import DIAGNOSTICS, MEASURABLE, OBSERVABLE_LABEL, OBSERVABLES, SINK_SERIES, STEADY_OF, SUMMARY_OF, Observable
from .report import format_report, format_steps
from .result import LoopResult
from .run import run_loop
from .selection import Candidate, chi_bar_square_sf, judge, params_dict, score, signature, telling_measurement
from .surfaces import Surface, SurfaceStack, _features
from .synthetic import synthetic_data

__all__ = [
    "AICC_MARGIN",
    "ALPHA",
    "ASSUMED_SD",
    "BASE_PARAMS",
    "BLOCK_LEVELS",
    "BOOTSTRAP_DRAWS",
    "DESIGN_SECONDS",
    "DIAGNOSTICS",
    "DRIVE_BOUND_W",
    "DRIVE_TERMS",
    "DRIVE_UNITS",
    "EFFECTS",
    "EFFECT_NAMES",
    "KERNEL_EFFECTS",
    "LOSS_EFFECTS",
    "MAX_EXTENSIONS",
    "MAX_REPLICAS",
    "MEASURABLE",
    "MILL_SPEED_RANGE",
    "MODEL_ERROR",
    "OBSERVABLES",
    "OBSERVABLE_LABEL",
    "ON_BOUND",
    "PRECISION",
    "PREMILL_SECONDS",
    "SIGNATURES",
    "SINK_SERIES",
    "STEADY_OF",
    "SUMMARY_OF",
    "SURFACE_FLOOR",
    "VIDEO_SD",
    "WAVES",
    "Candidate",
    "DesignPoint",
    "Effect",
    "Emulator",
    "EmulatorStack",
    "Errors",
    "Family",
    "Fit",
    "LoopResult",
    "Model",
    "Observable",
    "Param",
    "Surface",
    "SurfaceStack",
    "_bracket",
    "_features",
    "_forward_jacobian",
    "_least_squares",
    "_residuals",
    "_run_points",
    "_sigma",
    "_targets",
    "add_subcommand",
    "bootstrap_lr_p",
    "bring_to_precision",
    "build_families",
    "chi_bar_square_sf",
    "cmd_loop",
    "direct_scores",
    "extend_family",
    "fit_model",
    "format_report",
    "format_steps",
    "joint_family",
    "judge",
    "loo_errors",
    "milled_start",
    "next_measurement",
    "params_dict",
    "profile_interval",
    "refine_at_fits",
    "relative_errors",
    "run_loop",
    "run_observables",
    "score",
    "signature",
    "step_figures",
    "synthetic_data",
    "telling_measurement",
    "write_figures",
]
