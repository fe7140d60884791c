"""Close the loop with measured data: fit a base model with one parameter set for all speeds,
read its residual, try each candidate missing effect, and keep one only on evidence.

How it stays cheap: for every model family (the base model, and the base model with one
effect) the simulated observables at each measured speed are replaced by a smooth response
surface in the free parameters, a weighted polynomial fitted to a factorial design of runs.
Every design run goes through the sweep machinery, so runs are parallel and stored, and a rerun
or another data set on the same model reuses them. Fits, profiles, leave-one-speed-out
predictions and their uncertainties are then done on the surfaces with scipy, which costs no
simulation.

What the loop compares (issue 12): steady values of every run (``planetmill.steady``: start-up
cut where the series shows it, errors from the statistical inefficiency), each design point
replicated with other placement seeds until its error is below ``precision`` x the
measurement's sd (or ``max_replicas`` is reached, said per point). The likelihood carries a
model error: sigma^2 = sd_measured^2 + sd_surface^2 + (model_error x measured)^2. An effect is
accepted only if (a) the likelihood ratio against the base model rejects its 'off' value at
5 % with the boundary-valid chi-bar-square reference (Self & Liang 1987), (b) its AICc is lower
by more than 2, and (c) its leave-one-speed-out error is lower by more than that error's own
standard error. Design ranges grow where a fit sits on a bound that is not physical;
intervals are profile-likelihood intervals inside the physical range; where rivals cannot be
told apart the loop names the one measurement that separates them best. docs/loop.md has the
details and the choices.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import optimize, stats

from .config import MillConfig
from .exceptions import ConfigError
from .fitting import weighted_least_squares
from .measured import Measured, load_measured
from .simulate import MAY_DIFFER_FROM_MILLED, MilledStart
from .steady import samples, steady_observables

# Model observables compared with each measured column (steady values of the runs).
SUMMARY_OF = {
    "power_w": "power_w",
    "kinetic_per_ball_j": "kinetic_per_ball_j",
    "friction_power_w": "friction_power_w",
    "kinetic_rel_per_ball_j": "kinetic_rel_per_ball_j",
}
# Further model outputs used to read the residual's signature and to tell candidates apart.
DIAGNOSTICS = ("power_w", "friction_power_w", "kinetic_per_ball_j", "kinetic_rel_per_ball_j", "viscous_power_w", "local_damping_power_w")
# Steady estimate of each output (planetmill.steady names).
STEADY_OF = {
    "power_w": "power",
    "friction_power_w": "friction_power",
    "kinetic_per_ball_j": "kinetic_per_ball",
    "kinetic_rel_per_ball_j": "kinetic_rel_per_ball",
}
# Diagnostic sinks read as steady rates from the same start, with their cumulative series.
SINK_SERIES = {"viscous_power_w": ("viscous_normal", "viscous_shear"), "local_damping_power_w": ("local_damping",)}

EFFECT_NAMES = ("none", "drive_train", "rolling_resistance", "liner", "air_drag", "charge_damping")

#: Default measurement uncertainty where the data give none, relative [-].
ASSUMED_SD = 0.03
#: Default model error, relative [-]: see docs/loop.md ('Model error') for the measurements behind it.
MODEL_ERROR = 0.03
#: A design point is replicated until its steady SEM is below this fraction of the measurement's sd.
PRECISION = 1.0 / 3.0
#: At most this many runs (placement seeds) per design point.
MAX_REPLICAS = 2
#: Milled time [s] of the charge every design run continues (``MilledStart``): the base model at
#: the run's speed, seed and ball count, past its start-up (docs/loop.md, 'Design runs').
PREMILL_SECONDS = 0.5
#: Default milled time of one design run [s], after its premilled start.
DESIGN_SECONDS = 1.0
#: Floor of a response surface's relative uncertainty [-].
SURFACE_FLOOR = 0.01
#: AICc must drop by more than this for an effect to be accepted; candidates within it of the
#: best are indistinguishable (Burnham & Anderson's rule of thumb).
AICC_MARGIN = 2.0
#: Level of the test that the effect's parameter is not 'off'.
ALPHA = 0.05
#: A design range is extended at most this many times per family.
MAX_EXTENSIONS = 3
#: A fit within this fraction of its design span from a bound 'sits on' it.
ON_BOUND = 0.03
#: At most this many levels of a new effect in the block of a joint design (issue 16).
BLOCK_LEVELS = 3
#: The mill's speed range for a proposed measurement [r/min] (Pulverisette 6: 100-650).
MILL_SPEED_RANGE = (100.0, 650.0)


@dataclass(frozen=True)
class Param:
    """A fitted parameter: its design levels and bounds, how it sets a config, its physical
    range (the design may grow up to it), the range where its physical reading holds
    (``plausible``; outside it the fit is a catch-all), and its 'off' value (None: none)."""

    name: str
    levels: tuple[float, ...]
    bounds: tuple[float, float]
    unit: str
    apply: Callable[[MillConfig, float], MillConfig]
    physical: tuple[float, float]
    plausible: tuple[float, float] | None = None
    off: float | None = None
    reading: str = ""
    #: None: the surface is polynomial in the value; a number a: in log(1 + value / a), for
    #: responses that saturate (a charge damping of 50 1/s already stops most relative motion).
    axis: float | None = None

    def _g(self, v: Any) -> Any:
        return np.log1p(np.asarray(v, dtype=float) / self.axis) if self.axis else np.asarray(v, dtype=float)

    def to_unit(self, v: Any) -> Any:
        """The value on the surface's axis, 0 and 1 at the design bounds."""
        g0, g1 = self._g(self.bounds[0]), self._g(self.bounds[1])
        return (self._g(v) - g0) / (g1 - g0)

    def from_unit(self, t: Any) -> Any:
        g0, g1 = self._g(self.bounds[0]), self._g(self.bounds[1])
        g = g0 + np.asarray(t, dtype=float) * (g1 - g0)
        return self.axis * np.expm1(g) if self.axis else g

    def extended(self, side: str) -> Param:
        """One more level beyond the ``side`` ('upper' or 'lower') design bound: the span
        doubled, capped at the physical range."""
        lo, hi = self.bounds
        span = hi - lo
        if side == "upper":
            new = min(self.physical[1], hi + span)
            return dataclasses.replace(self, levels=tuple(sorted(set(self.levels) | {new})), bounds=(lo, new))
        new = max(self.physical[0], lo - span)
        return dataclasses.replace(self, levels=tuple(sorted(set(self.levels) | {new})), bounds=(new, hi))


def _set(*fields: str) -> Callable[[MillConfig, float], MillConfig]:
    return lambda cfg, v: cfg.with_(**{f: float(v) for f in fields})


# Physical ranges (docs/loop.md, 'Physical ranges'): a damping ratio beyond 1 adds nothing in
# mode 0 (restitution is already 0); Cundall's local damping must stay below 1; a friction
# coefficient of dry contacts is below 1.
BASE_PARAMS = {
    "viscous": Param("viscous", (0.0, 0.2, 0.5, 1.0), (0.0, 1.0), "", _set("viscous_normal", "viscous_shear"), (0.0, 1.0)),
    "viscous_normal": Param("viscous_normal", (0.0, 0.2, 0.5, 1.0), (0.0, 1.0), "", _set("viscous_normal"), (0.0, 1.0)),
    "viscous_shear": Param("viscous_shear", (0.0, 0.2, 0.5, 1.0), (0.0, 1.0), "", _set("viscous_shear"), (0.0, 1.0)),
    "local_damping": Param("local_damping", (0.0, 0.2, 0.45, 0.7), (0.0, 0.7), "", _set("local_damping"), (0.0, 0.9)),
    "friction": Param("friction", (0.1, 0.3, 0.5), (0.1, 0.5), "", _set("ball_friction", "wall_friction"), (0.0, 1.0)),
}

KERNEL_EFFECTS = {
    # mu_r is a lever arm over the contact's reduced radius: well below 1 for any sphere.
    "rolling_resistance": (
        Param("rolling_friction", (0.0, 0.05, 0.1), (0.0, 0.1), "", _set("rolling_friction"), (0.0, 0.5), (0.0, 0.3), 0.0,
              "rolling resistance of the balls (CDT)"),
    ),
    # 'Off' for the liner is the balls' own friction and damping: inside the range.
    "liner": (
        Param("liner_friction", (0.3, 0.6), (0.3, 0.6), "", _set("liner_friction"), (0.0, 1.0), (0.05, 1.0), None, "ball-wall friction"),
        Param("liner_viscous", (0.1, 0.8), (0.1, 0.8), "", _set("liner_viscous"), (0.0, 1.0), (0.0, 1.0), None, "ball-wall damping ratio"),
    ),
    # Air: C_d ~ 0.5 for a sphere (0.1-2 over any Reynolds number this mill has); the design goes
    # far beyond, so the candidate stands for any drag quadratic in the speed relative to the bowl,
    # and a fit outside 'plausible' is reported as such a catch-all, not as air drag.
    "air_drag": (
        Param("air_drag_cd", (0.0, 800.0, 1600.0), (0.0, 1600.0), "", _set("air_drag_cd"), (0.0, 12800.0), (0.0, 2.0), 0.0,
              "air drag (C_d of a sphere in air 0.1-2)"),
    ),
    # A drag linear in the speed relative to the bowl: no medium in a dry mill gives more than a
    # few 1/s; the range stands for any such sink.
    "charge_damping": (
        Param("charge_damping", (0.0, 25.0, 50.0, 100.0), (0.0, 100.0), "1/s", _set("charge_damping"), (0.0, 1000.0), None, 0.0,
              "linear drag of the charge relative to the bowl", axis=10.0),
    ),
}

#: Drive-train loss terms, P_loss = c0 + c1 n + c3 n^3 (n in r/min), added to the balls' power.
DRIVE_TERMS = {"c0_w": 0, "c1_w_per_rpm": 1, "c3_w_per_rpm3": 3}
DRIVE_UNITS = {"c0_w": "W", "c1_w_per_rpm": "W/(r/min)", "c3_w_per_rpm3": "W/(r/min)^3"}
#: Bound of a drive-train term, in W at the reference speed (no physical upper limit; a loss
#: above the measured power is flagged as implausible).
DRIVE_BOUND_W = 1.0e4

# What each effect leaves untouched or changes, for naming a telling measurement when the
# surfaces predict no difference in the observables the model has.
SIGNATURES = {
    "drive_train": "changes only the motor's power, nothing the balls do",
    "rolling_resistance": "slows ball spin relative to the bowl; its sink grows with the normal forces",
    "liner": "acts only at ball-wall contacts",
    "air_drag": "a sink growing as the cube of the speed relative to the bowl",
    "charge_damping": "a sink growing as the square of the speed relative to the bowl",
}


# ------------------------------------------------------------------------ steady design points


def run_observables(rec: Any) -> dict[str, Any]:
    """Steady outputs of one stored run: {output: (mean, sem)} plus the start [s] and the
    effective sample size of its power."""
    est = steady_observables(rec.series, rec.config.n_balls)
    out: dict[str, Any] = {name: (est[k].mean, est[k].sem) for name, k in STEADY_OF.items()}
    p = est["power"]
    for name, keys in SINK_SERIES.items():
        rates = sum(samples(rec.series, key, "rate", 1)[0] for key in keys)
        if isinstance(rates, np.ndarray) and len(rates) > p.start and math.isfinite(p.mean):
            value = float(np.mean(rates[p.start :]))
            out[name] = (value, abs(value) * p.sem / p.mean if p.mean else math.nan)
        else:
            out[name] = (math.nan, math.nan)
    out["start_s"] = p.start_s
    out["ess"] = p.ess
    return out


@dataclass
class DesignPoint:
    """One design point (family, speed, parameter values) and its replicas."""

    speed: float
    values: tuple[float, ...]
    configs: list[MillConfig]
    observed: list[dict[str, Any]] = field(default_factory=list)
    records: list[Any] = field(default_factory=list)

    def value(self, out: str) -> tuple[float, float]:
        """Mean over replicas and its error [unit of ``out``]."""
        means = np.array([o[out][0] for o in self.observed], dtype=float)
        sems = np.array([o[out][1] for o in self.observed], dtype=float)
        if not len(means) or not np.all(np.isfinite(means)):
            return math.nan, math.nan
        return float(means.mean()), float(math.sqrt(np.nansum(sems**2)) / len(sems))

    def row(self, family: Family, targets: dict[str, float]) -> dict[str, Any]:
        sem_pct = {o: 100 * self.value(o)[1] / abs(self.value(o)[0]) for o in targets if self.value(o)[0]}
        return {
            "effect": family.effect,
            "speed_rpm": self.speed,
            "params": dict(zip([p.name for p in family.params], self.values)),
            "replicas": len(self.observed),
            "steady_start_s": [o["start_s"] for o in self.observed],
            "ess": [o["ess"] for o in self.observed],
            "sem_pct": sem_pct,
            "target_sem_pct": {o: 100 * t for o, t in targets.items()},
            "precision_reached": all(sem_pct.get(o, math.inf) <= 100 * t for o, t in targets.items()),
        }


class Surface:
    """Response surface of one model output at one speed: a weighted polynomial in the
    parameters scaled to [0, 1] by their design bounds, fitted to log(output) so that the steep,
    multiplicative responses (friction falls tenfold as V goes from 0 to 0.4) stay smooth.
    A parameter with L design levels gets terms up to degree min(L - 1, 3); pairs get a
    bilinear term."""

    def __init__(self, x: np.ndarray, y: np.ndarray, sd: np.ndarray, degrees: Sequence[int]):
        self.degrees = list(degrees)
        self.positive = bool(np.all(y > 0))
        a = _features(np.atleast_2d(x), self.degrees)
        if self.positive:
            target = np.log(y)
            sd_target = np.maximum(sd / y, SURFACE_FLOOR)
        else:
            target = y
            sd_target = np.maximum(sd, SURFACE_FLOOR * np.maximum(np.abs(y).max(), 1e-12))
        fit = weighted_least_squares(a, target, sd_target)
        self.coef = fit.coef
        self.cov = fit.cov * fit.birge
        # Scatter of design points about the surface beyond their own errors (chaotic dynamics
        # make each run one realisation; so is every 'measured' point the surface is compared with).
        raw = a @ fit.coef - target
        self.scatter = float(np.sqrt(raw @ raw / fit.dof)) if fit.dof > 0 else 0.0

    def __call__(self, x: np.ndarray) -> tuple[float, float]:
        """Value and error at the scaled parameters ``x`` (through a stack of one surface: the
        formula is written once, in ``SurfaceStack``)."""
        y, sd = SurfaceStack([self])(x)
        return float(y[0]), float(sd[0])


def _features(x: np.ndarray, degrees: Sequence[int]) -> np.ndarray:
    """The surfaces' polynomial terms of the rows of ``x`` (scaled parameters): 1, each
    parameter's powers up to its degree, and every pair's product."""
    cols = [np.ones(len(x))]
    for i, degree in enumerate(degrees):
        for power in range(1, degree + 1):
            cols.append(x[:, i] ** power)
    for i, j in itertools.combinations(range(len(degrees)), 2):
        cols.append(x[:, i] * x[:, j])
    return np.stack(cols, axis=1)


class SurfaceStack:
    """Several surfaces of one family (same parameters, same degrees) evaluated at one point
    at once: what a fit's residuals need at every step, for every speed and observable. The
    terms are built once and the surfaces' coefficients and covariances applied as one matrix
    product, the same numbers as calling each ``Surface`` (to rounding)."""

    def __init__(self, surfaces: Sequence[Surface]):
        self.surfaces = tuple(surfaces)
        self.degrees = surfaces[0].degrees
        if any(s.degrees != self.degrees for s in surfaces):
            raise ValueError("a SurfaceStack needs surfaces of the same degrees")
        self.coef = np.stack([s.coef for s in surfaces], axis=1)
        self.cov = np.stack([s.cov for s in surfaces])
        self.scatter2 = np.array([s.scatter**2 for s in surfaces])
        self.positive = np.array([s.positive for s in surfaces])

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Values and errors of every surface at ``x`` (one point), or (rows, surfaces) arrays
        for the rows of a 2-D ``x``."""
        x = np.asarray(x, dtype=float)
        f = _features(np.atleast_2d(x), self.degrees)
        value = f @ self.coef
        var = np.einsum("pm,smn,pn->ps", f, self.cov, f)
        sd = np.sqrt(np.maximum(0.0, var) + self.scatter2)
        y = np.where(self.positive, np.exp(np.minimum(value, 700.0)), value)
        sd = np.where(self.positive, y * np.maximum(sd, SURFACE_FLOOR), np.maximum(sd, SURFACE_FLOOR * np.abs(value)))
        return (y[0], sd[0]) if x.ndim == 1 else (y, sd)


@dataclass
class Family:
    """A model family: the base parameters plus an effect's kernel parameters, with a response
    surface per speed and model output, fitted to its design points."""

    effect: str
    params: list[Param]
    surfaces: dict[tuple[float, str], Surface] = field(default_factory=dict)
    points: list[DesignPoint] = field(default_factory=list)
    extensions: list[dict[str, Any]] = field(default_factory=list)
    base: MillConfig | None = None
    #: A joint family of several kernel effects (issue 16): per parameter index, the levels it
    #: takes in the block of points where every effect acts (the others take all their levels
    #: but 'off'). None: a single family, a full factorial.
    block: dict[int, tuple[float, ...]] | None = None
    #: ``stack``'s cache: the surfaces of a list of (speed, output) keys as one SurfaceStack.
    _stacks: dict[tuple[tuple[float, str], ...], SurfaceStack] = field(default_factory=dict, repr=False, compare=False)

    @property
    def kernel_effects(self) -> tuple[str, ...]:
        """The kernel effects this family's design varies ('a+b' for a joint family)."""
        if self.effect in ("none", "drive_train"):
            return ()
        return tuple(self.effect.split("+"))

    def effect_index(self, effect: str) -> list[int]:
        """Indices of ``effect``'s parameters in ``params``."""
        own = {p.name for p in KERNEL_EFFECTS[effect]}
        return [i for i, p in enumerate(self.params) if p.name in own]

    def design(self) -> list[tuple[float, ...]]:
        """A single family: the full factorial of its levels. A joint family: one face per
        effect (that effect at all its levels, the other effects 'off', the base parameters at
        all theirs), which are the single families' designs and so already in the store, plus
        one block where every effect acts (``block``'s levels, the rest at their levels but
        'off')."""
        if self.block is None:
            return list(itertools.product(*(p.levels for p in self.params)))
        groups = [self.effect_index(e) for e in self.kernel_effects]
        in_effect = {i for g in groups for i in g}
        out: list[tuple[float, ...]] = []
        for g in groups:
            out += itertools.product(*((p.levels if i in g or i not in in_effect else (float(p.off),))  # type: ignore[arg-type]
                                       for i, p in enumerate(self.params)))
        out += itertools.product(*(self.block.get(i, tuple(v for v in p.levels if v != p.off) if i in in_effect else p.levels)
                                   for i, p in enumerate(self.params)))
        return list(dict.fromkeys(out))

    def scale(self, values: Sequence[float]) -> np.ndarray:
        return np.array([float(p.to_unit(v)) for v, p in zip(values, self.params)])

    def config(self, base: MillConfig, speed: float, values: Sequence[float] | np.ndarray) -> MillConfig:
        cfg = base.with_(speed_rpm=float(speed))
        for p, v in zip(self.params, values):
            cfg = p.apply(cfg, v)
        return cfg

    @property
    def records(self) -> list[Any]:
        return [r for pt in self.points for r in pt.records]

    def stack(self, keys: Sequence[tuple[float, str]]) -> SurfaceStack:
        """The surfaces of ``keys`` (speed, output) as one ``SurfaceStack``, made again only
        when a surface has been refitted since (a range extension)."""
        surfaces = tuple(self.surfaces[k] for k in keys)
        stack = self._stacks.get(tuple(keys))
        if stack is None or any(a is not b for a, b in zip(stack.surfaces, surfaces)):
            stack = self._stacks[tuple(keys)] = SurfaceStack(surfaces)
        return stack

    def fit_surfaces(self, speeds: Sequence[float]) -> None:
        # Degree at most 2: a cubic through 4 single-seed levels interpolates their noise.
        degrees = [min(len(p.levels) - 1, 2) for p in self.params]
        for s in speeds:
            pts = [pt for pt in self.points if pt.speed == s]
            x = np.array([self.scale(pt.values) for pt in pts]).reshape(len(pts), len(self.params))
            for out in DIAGNOSTICS:
                vals = [pt.value(out) for pt in pts]
                y = np.array([v for v, _ in vals], dtype=float)
                sd = np.array([e if math.isfinite(e) else SURFACE_FLOOR * abs(v) for v, e in vals], dtype=float)
                self.surfaces[(s, out)] = Surface(x, y, sd, degrees)


def _targets(data: Measured, assumed_sd: float, precision: float) -> dict[float, dict[str, float]]:
    """Relative SEM each design point must reach at each speed, per measured observable."""
    out: dict[float, dict[str, float]] = {}
    for i, s in enumerate(data.speeds):
        out[float(s)] = {SUMMARY_OF[o]: precision * _sigma(data, o, i, assumed_sd, 0.0) / abs(float(data.columns[o][i]))
                         for o in data.observables}
    return out


def milled_start(cfg: MillConfig, premill: tuple[MillConfig, float] | None) -> MilledStart | None:
    """Where the design run of ``cfg`` starts: the charge of the same mill (speed, balls, seed)
    under the base model's dissipation ``premill[0]``, milled for ``premill[1]`` seconds, so that
    every design point at one speed and seed shares one start-up and compares steady values.
    None (settle and start from rest) without a premill."""
    if premill is None or premill[1] <= 0:
        return None
    base, seconds = premill
    source = cfg.with_(**{k: getattr(base, k) for k in MAY_DIFFER_FROM_MILLED if k != "seed"})
    return MilledStart(source, seconds)


def _run_points(points: Sequence[DesignPoint], seconds: float, sweep_kw: dict[str, Any], desc: str) -> None:
    """Run every config of ``points`` that has no observation yet (one stored sweep), each from
    its premilled start (``sweep_kw['premill']``: (base config, seconds), see ``milled_start``)."""
    from .sweep import run_sweep

    todo = [(pt, cfg) for pt in points for cfg in pt.configs[len(pt.observed):]]
    if not todo:
        return
    kw = dict(sweep_kw)
    premill = kw.pop("premill", None)
    configs = [cfg for _, cfg in todo]
    records = run_sweep(configs, seconds, desc=desc, starts=[milled_start(c, premill) for c in configs], **kw)
    for (pt, _), rec in zip(todo, records):
        pt.records.append(rec)
        pt.observed.append(run_observables(rec))


def bring_to_precision(
    points: Sequence[DesignPoint],
    targets: dict[float, dict[str, float]],
    seconds: float,
    max_replicas: int,
    sweep_kw: dict[str, Any],
    desc: str = "loop design",
) -> None:
    """Run the points, then add replicas (placement seeds seed + 1, + 2, ...) to every point
    whose steady SEM misses its target, up to ``max_replicas`` runs per point."""
    _run_points(points, seconds, sweep_kw, desc)
    for _ in range(max_replicas - 1):
        short = []
        for pt in points:
            for out, target in targets[pt.speed].items():
                v, e = pt.value(out)
                if not (math.isfinite(e) and abs(v) > 0 and e / abs(v) <= target):
                    short.append(pt)
                    break
        if not short:
            return
        for pt in short:
            first = pt.configs[0]
            pt.configs.append(first.with_(seed=first.seed + len(pt.configs)))
        _run_points(short, seconds, sweep_kw, desc + " (replicas)")


def build_families(
    base: MillConfig,
    free: Sequence[str],
    speeds: Sequence[float],
    candidates: Sequence[str],
    seconds: float,
    *,
    targets: dict[float, dict[str, float]] | None = None,
    max_replicas: int = MAX_REPLICAS,
    store: Any = None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    premill_seconds: float = 0.0,
) -> dict[str, Family]:
    """Run every design point of every family (stored sweeps, replicated to precision) and fit
    the surfaces. The drive-train family reuses the base family's surfaces."""
    base_params = [BASE_PARAMS[name] for name in free]
    families = {"none": Family("none", list(base_params), base=base)}
    for effect in candidates:
        if effect in KERNEL_EFFECTS:
            families[effect] = Family(effect, base_params + list(KERNEL_EFFECTS[effect]), base=base)
    targets = targets or {float(s): {} for s in speeds}
    for fam in families.values():
        fam.points = [DesignPoint(float(s), values, [fam.config(base, s, values)]) for values in fam.design() for s in speeds]
    sweep_kw = {"store": store, "workers": workers, "scheduler": scheduler, "progress": progress, "premill": (base, premill_seconds)}
    bring_to_precision([pt for f in families.values() for pt in f.points], targets, seconds, max_replicas, sweep_kw)
    for fam in families.values():
        fam.fit_surfaces(speeds)
    if "drive_train" in candidates:
        families["drive_train"] = Family("drive_train", list(base_params), families["none"].surfaces, families["none"].points)
    return families


def extend_family(
    fam: Family,
    index: int,
    side: str,
    base: MillConfig,
    speeds: Sequence[float],
    seconds: float,
    targets: dict[float, dict[str, float]],
    max_replicas: int,
    sweep_kw: dict[str, Any],
) -> None:
    """Grow the design of parameter ``index`` of ``fam`` beyond its ``side`` bound (new runs
    through the store) and refit the surfaces."""
    old = fam.params[index]
    fam.params[index] = old.extended(side)
    have = {(pt.speed, pt.values) for pt in fam.points}
    new = [DesignPoint(float(s), values, [fam.config(base, s, values)]) for values in fam.design() for s in speeds
           if (float(s), values) not in have]
    bring_to_precision(new, targets, seconds, max_replicas, sweep_kw, desc=f"loop design ({fam.effect}: {old.name} extended)")
    fam.points.extend(new)
    fam.fit_surfaces(speeds)


# ----------------------------------------------------------------------------------------- fits


@dataclass
class Fit:
    """A fitted candidate. ``x`` are the scaled parameters of its model; ``ci95`` profile-
    likelihood intervals (unscaled), inside the range the surfaces cover."""

    effect: str
    names: list[str]
    units: list[str]
    values: np.ndarray
    sd: np.ndarray
    chi2: float
    n: int
    k: int
    predicted: dict[str, np.ndarray]
    predicted_sd: dict[str, np.ndarray]
    drive_terms: tuple[str, ...] = ()
    x: np.ndarray = field(default_factory=lambda: np.zeros(0))
    ci95: list[tuple[float, float]] = field(default_factory=list)
    effects: tuple[str, ...] = ()

    @property
    def aicc(self) -> float:
        if self.n - self.k - 1 <= 0:
            return math.inf
        return self.chi2 + 2 * self.k + 2 * self.k * (self.k + 1) / (self.n - self.k - 1)


class Model:
    """Predictions of one family, with a choice of drive-train loss terms on top of it and some
    of its kernel parameters pinned (``pinned``: name -> value, e.g. an effect held 'off' to
    make the nested model it is tested against on the same surfaces)."""

    def __init__(self, family: Family, drive_terms: Sequence[str] = (), pinned: dict[str, float] | None = None,
                 order: Sequence[str] | None = None, tied: dict[str, str] | None = None):
        self.family = family
        self.drive_terms = tuple(drive_terms)
        self.n_ref = 500.0
        self.pinned = dict(pinned or {})
        names = [p.name for p in family.params]
        # tied: name -> name of the free parameter whose value it takes (the liner's 'off').
        self.tied_names = dict(tied or {})
        self.tied = {names.index(a): names.index(b) for a, b in self.tied_names.items()}
        self.free_index = [i for i, p in enumerate(family.params) if p.name not in self.pinned and i not in self.tied]
        self.pinned_x = {i: float(p.to_unit(self.pinned[p.name])) for i, p in enumerate(family.params) if p.name in self.pinned}
        kernel = [(family.params[i].name, family.params[i].unit, family.params[i].bounds) for i in self.free_index]
        drive = [(t, DRIVE_UNITS[t], (0.0, DRIVE_BOUND_W)) for t in self.drive_terms]
        self.names = [n for n, _, _ in kernel + drive]
        self.units = [u for _, u, _ in kernel + drive]
        self.bounds = [b for _, _, b in kernel + drive]
        self.n_kernel = len(kernel)
        # The family's kernel effects that act (none of their parameters pinned or tied).
        self.kernel_effects = tuple(e for e in family.kernel_effects if not any(
            p.name in self.pinned or names.index(p.name) in self.tied for p in KERNEL_EFFECTS[e]))
        effects = list(self.kernel_effects) + (["drive_train"] if self.drive_terms else [])
        self.effects = tuple(order) if order is not None else tuple(effects)

    @property
    def effect(self) -> str:
        return self.effects[0] if self.effects else "none"

    def kernel_x(self, x: np.ndarray) -> np.ndarray:
        """Scaled values of all the family's parameters, the pinned ones included."""
        full = np.empty(len(self.family.params))
        full[self.free_index] = x[: self.n_kernel]
        for i, v in self.pinned_x.items():
            full[i] = v
        params = self.family.params
        for i, j in self.tied.items():
            full[i] = float(params[i].to_unit(params[j].from_unit(full[j])))
        return full

    def kernel_values(self, x: np.ndarray) -> np.ndarray:
        """The family's parameters (unscaled), for a config."""
        full = self.kernel_x(x)
        return np.array([float(p.from_unit(v)) for p, v in zip(self.family.params, full)])

    def predict(self, x: np.ndarray, speed: float, out: str) -> tuple[float, float]:
        """Model output at scaled parameters ``x`` (free kernel parameters in [0, 1], drive-train
        terms in W at the reference speed)."""
        y, sd = self.predict_many(x, [(speed, out)])
        return float(y[0]), float(sd[0])

    def predict_many(self, x: np.ndarray, keys: Sequence[tuple[float, str]]) -> tuple[np.ndarray, np.ndarray]:
        """``predict`` at every (speed, output) of ``keys`` at once, as arrays; for the rows of
        a 2-D ``x`` (several parameter sets), arrays of (rows, keys)."""
        rows = np.atleast_2d(x)
        y, sd = self.family.stack(keys)(np.array([self.kernel_x(r) for r in rows]))
        if self.drive_terms:
            for k, (speed, out) in enumerate(keys):
                if out == "power_w":
                    y[:, k] += [self.loss(r, speed) for r in rows]
        return (y[0], sd[0]) if np.ndim(x) == 1 else (y, sd)

    def loss(self, x: np.ndarray, speed: float) -> float:
        return float(sum(x[self.n_kernel + j] * (speed / self.n_ref) ** DRIVE_TERMS[t] for j, t in enumerate(self.drive_terms)))

    def unscale(self, x: np.ndarray) -> np.ndarray:
        out = np.empty(len(x))
        for j, i in enumerate(self.free_index):
            out[j] = float(self.family.params[i].from_unit(x[j]))
        for j, t in enumerate(self.drive_terms):
            out[self.n_kernel + j] = x[self.n_kernel + j] / self.n_ref ** DRIVE_TERMS[t]
        return out

    def unscale_sd(self, sd: np.ndarray, x: np.ndarray) -> np.ndarray:
        """sd on the parameters' own scale, through the local slope of the axis at ``x``."""
        h = 1e-6
        return np.abs(self.unscale(x + h) - self.unscale(x - h)) / (2 * h) * sd

    def scaled_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo = [0.0] * self.n_kernel + [0.0] * len(self.drive_terms)
        hi = [1.0] * self.n_kernel + [hi for _, hi in self.bounds[self.n_kernel :]]
        return np.array(lo), np.array(hi)

    def off(self, effect: str | None = None) -> Model | None:
        """The nested model with ``effect`` (default: the last acting kernel effect of the
        family) held at its 'off' value, on the same surfaces (None where there is none)."""
        if effect is None:
            if not self.kernel_effects:
                return None
            effect = self.kernel_effects[-1]
        params = KERNEL_EFFECTS.get(effect, ())
        order = [e for e in self.effects if e != effect]
        names = [p.name for p in self.family.params]
        if effect == "liner":
            # Off: the liner has the balls' friction and damping ratio (the base's, free or fixed).
            base = self.family.base or MillConfig()
            pinned, tied = dict(self.pinned), dict(self.tied_names)
            for liner, free_names, fixed in (("liner_friction", ("friction",), base.wall_friction),
                                             ("liner_viscous", ("viscous", "viscous_normal"), base.viscous_normal)):
                source = next((n for n in free_names if n in names), None)
                if source:
                    tied[liner] = source
                else:
                    pinned[liner] = float(fixed)
            return Model(self.family, self.drive_terms, pinned, order=order, tied=tied)
        if not params or any(p.off is None for p in params):
            return None
        pinned = {**self.pinned, **{p.name: float(p.off) for p in params if p.off is not None}}
        return Model(self.family, self.drive_terms, pinned, order=order, tied=self.tied_names)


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


def _residuals(model: Model, data: Measured, err: Errors) -> Callable[[np.ndarray], np.ndarray]:
    """Weighted residuals of every speed and observable at scaled parameters ``x``; for the rows
    of a 2-D ``x``, one row of residuals each (how ``_forward_jacobian`` takes its steps)."""
    outs = data.observables
    index = [(i, out) for i in range(len(data.speeds)) for out in outs]
    keys = [(float(data.speeds[i]), SUMMARY_OF[out]) for i, out in index]
    sig = np.array([_sigma(data, out, i, err.assumed_sd, err.model_error) for i, out in index])
    measured = np.array([float(data.columns[out][i]) for i, out in index])

    def residuals(x: np.ndarray) -> np.ndarray:
        y, sd = model.predict_many(x, keys)
        # The surface's relative uncertainty applied to the measured value: taken at the
        # prediction it would reward a fit for going where the prediction is large and
        # uncertain (a wrong fit with a wide error bar).
        with np.errstate(divide="ignore", invalid="ignore"):
            sd_surface = np.where(y != 0, sd / np.abs(y) * np.abs(measured), sd)
        return (measured - y) / np.hypot(sig, sd_surface)

    return residuals


def _forward_jacobian(residuals: Callable[[np.ndarray], np.ndarray], lo: np.ndarray, hi: np.ndarray) -> Callable[..., np.ndarray]:
    """The Jacobian that least_squares' default '2-point' scheme takes (a forward step of
    sqrt(eps) x max(1, |x|), backward where it would leave the bounds), with every step
    evaluated in one call of the row-wise ``residuals``."""
    root_eps = math.sqrt(np.finfo(float).eps)

    def jac(x: np.ndarray) -> np.ndarray:
        h = root_eps * np.where(x >= 0, 1.0, -1.0) * np.maximum(1.0, np.abs(x))
        h = np.where((x + h > hi) | (x + h < lo), -h, h)
        steps = x + np.diag(h)
        r = residuals(np.vstack([x, steps]))
        return ((r[1:] - r[0]) / (np.diag(steps) - x)[:, None]).T

    return jac


def _least_squares(residuals: Callable[[np.ndarray], np.ndarray], lo: np.ndarray, hi: np.ndarray, starts: Sequence[np.ndarray]) -> Any:
    best = None
    jac = _forward_jacobian(residuals, lo, hi)
    for x0 in starts:
        res = optimize.least_squares(residuals, np.clip(x0, lo, hi), jac=jac, bounds=(lo, hi), method="trf", x_scale="jac")
        if best is None or res.cost < best.cost:
            best = res
    return best


def fit_model(model: Model, data: Measured, err: Errors = Errors(), start: np.ndarray | None = None, profile: bool = True) -> Fit:
    """Weighted least squares of ``model`` on ``data`` (all observables present), from several
    starting points; sd from the Jacobian and 95 % intervals from the profile likelihood, both
    inflated by the reduced chi^2 when the fit is worse than its errors say."""
    k = len(model.names)
    n = len(data.speeds) * len(data.observables)
    residuals = _residuals(model, data, err)
    lo, hi = model.scaled_bounds()
    # Kernel parameters start across their design range, loss terms across the measured power.
    span = np.r_[np.ones(model.n_kernel), np.full(len(model.drive_terms), float(np.median(data.columns["power_w"])))]
    starts = [lo + f * span for f in (0.05, 0.3, 0.6, 0.95)]
    if model.drive_terms:
        starts += [np.r_[lo[: model.n_kernel] + f * span[: model.n_kernel], lo[model.n_kernel :] + g * span[model.n_kernel :]]
                   for f in (0.3, 0.6) for g in (0.05, 0.6)]
    if start is not None:
        starts = [start] + starts
    best = _least_squares(residuals, lo, hi, starts)
    chi2 = float(2 * best.cost)
    birge = chi2 / (n - k) if n > k and chi2 / (n - k) > 1 else 1.0
    cov = np.linalg.pinv(best.jac.T @ best.jac) * birge
    sd_scaled = np.sqrt(np.clip(np.diag(cov), 0, None))
    at_best = {o: [model.predict(best.x, float(s), o) for s in data.speeds] for o in DIAGNOSTICS}
    predicted = {o: np.array([y for y, _ in v]) for o, v in at_best.items()}
    predicted_sd = {o: np.array([sd for _, sd in v]) for o, v in at_best.items()}
    values = model.unscale(best.x)
    ci = [profile_interval(residuals, best.x, chi2, i, lo, hi, birge, model) for i in range(k)] if profile else []
    return Fit(
        effect=model.effect,
        names=model.names,
        units=model.units,
        values=values,
        sd=model.unscale_sd(sd_scaled, best.x),
        chi2=chi2,
        n=n,
        k=k,
        predicted=predicted,
        predicted_sd=predicted_sd,
        drive_terms=model.drive_terms,
        x=best.x,
        ci95=ci,
        effects=model.effects,
    )


def profile_interval(
    residuals: Callable[[np.ndarray], np.ndarray],
    x_best: np.ndarray,
    chi2_min: float,
    index: int,
    lo: np.ndarray,
    hi: np.ndarray,
    birge: float,
    model: Model,
) -> tuple[float, float]:
    """95 % profile-likelihood interval of parameter ``index`` (Venzon & Moolgavkar 1988): where
    the chi^2 minimised over the others rises by 3.84 x birge, searched inside the fit's bounds
    (the physical range, or the design's where that is narrower); an interval that reaches a
    bound ends there."""
    others = [j for j in range(len(x_best)) if j != index]
    threshold = stats.chi2.ppf(0.95, 1) * birge

    def excess(v: float) -> float:
        if not others:
            x = x_best.copy()
            x[index] = v
            r = residuals(x)
            return float(r @ r) - chi2_min - threshold

        def reduced(z: np.ndarray) -> np.ndarray:
            x = np.empty(len(x_best))
            x[others] = z
            x[index] = v
            return residuals(x)

        res = optimize.least_squares(reduced, x_best[others], bounds=(lo[others], hi[others]), method="trf", x_scale="jac")
        return float(2 * res.cost) - chi2_min - threshold

    ends = []
    for bound in (lo[index], hi[index]):
        if abs(bound - x_best[index]) < 1e-12 or excess(bound) < 0:
            ends.append(bound)
        else:
            ends.append(optimize.brentq(excess, x_best[index], bound, xtol=1e-6 * max(1.0, abs(bound))) if excess(x_best[index]) < 0 else x_best[index])
    a = np.array(x_best, dtype=float)
    b = np.array(x_best, dtype=float)
    a[index], b[index] = ends
    return float(model.unscale(a)[index]), float(model.unscale(b)[index])


def relative_errors(fit: Fit, data: Measured) -> np.ndarray:
    """|model - measured| / measured at each speed, averaged over the observables present."""
    errs = [np.abs(fit.predicted[SUMMARY_OF[o]] - data.columns[o]) / data.columns[o] for o in data.observables]
    return np.mean(errs, axis=0)


def loo_errors(model: Model, data: Measured, err: Errors, full: Fit) -> np.ndarray:
    """Leave-one-speed-out: refit without each speed (starting from the full fit) and predict
    every observable there; relative errors per speed, averaged over the observables."""
    errors = []
    for i, s in enumerate(data.speeds):
        fit = fit_model(model, data.without(i), err, start=full.x, profile=False)
        e = []
        for o in data.observables:
            y, _ = model.predict(fit.x, float(s), SUMMARY_OF[o])
            e.append(abs(y - data.columns[o][i]) / data.columns[o][i])
        errors.append(float(np.mean(e)))
    return np.array(errors)


# ------------------------------------------------------------------------------------- the loop


@dataclass
class Candidate:
    """A scored candidate and the verdict on it."""

    fit: Fit
    errors: np.ndarray
    loo: np.ndarray
    model: Model | None = None
    lr: float = math.nan
    lr_p_value: float = math.nan
    supported: bool = False
    why_not: list[str] = field(default_factory=list)
    plausible: bool = True
    notes: list[str] = field(default_factory=list)

    @property
    def effect(self) -> str:
        return self.fit.effect

    @property
    def loo_se(self) -> float:
        n = len(self.loo)
        return float(np.std(self.loo, ddof=1) / math.sqrt(n)) if n > 1 else math.inf

    def row(self) -> dict[str, Any]:
        return {
            "effect": self.effect,
            "effects": list(self.fit.effects),
            "error_pct": 100 * float(self.errors.mean()),
            "loo_error_pct": 100 * float(self.loo.mean()),
            "loo_error_se_pct": 100 * self.loo_se,
            "aicc": self.fit.aicc,
            "chi2": self.fit.chi2,
            "k": self.fit.k,
            "n": self.fit.n,
            "params": params_dict(self.fit),
            "lr_statistic": self.lr,
            "lr_p_value": self.lr_p_value,
            "supported": self.supported,
            "not_supported_because": self.why_not,
            "plausible": self.plausible,
            "notes": self.notes,
        }


def params_dict(fit: Fit) -> dict[str, dict[str, Any]]:
    """Fitted parameters with their standard deviation and 95 % interval (profile likelihood,
    inside the physical range; +-1.96 sd clipped to it where no profile was made)."""
    out = {}
    for i, (name, unit, v, sd) in enumerate(zip(fit.names, fit.units, fit.values, fit.sd)):
        ci = list(fit.ci95[i]) if i < len(fit.ci95) else [float(v - 1.96 * sd), float(v + 1.96 * sd)]
        out[name] = {"value": float(v), "sd": float(sd), "ci95": [float(ci[0]), float(ci[1])], "unit": unit}
    return out


def _drive_subsets(n: int, k_base: int) -> list[tuple[str, ...]]:
    terms = list(DRIVE_TERMS)
    out: list[tuple[str, ...]] = []
    for size in range(1, len(terms) + 1):
        if n - (k_base + size) - 1 <= 0:
            break
        out.extend(itertools.combinations(terms, size))
    return out


def score(model: Model, data: Measured, err: Errors) -> Candidate:
    fit = fit_model(model, data, err)
    return Candidate(fit=fit, errors=relative_errors(fit, data), loo=loo_errors(model, data, err, fit), model=model)


def chi_bar_square_sf(lr: float, boundary: int, interior: int = 0) -> float:
    """P(LR > lr) for ``boundary`` parameters whose 'off' value is on the edge of their range
    and ``interior`` ones inside it (Self & Liang 1987, case of independent parameters: a
    binomial mixture of chi^2 with interior + j degrees of freedom, j = 0..boundary)."""
    if lr <= 0:
        return 1.0
    total = 0.0
    for j in range(boundary + 1):
        w = math.comb(boundary, j) / 2**boundary
        dof = interior + j
        total += w * (float(stats.chi2.sf(lr, dof)) if dof > 0 else 0.0)
    return total


def judge(cand: Candidate, ref: Candidate, data: Measured) -> None:
    """The acceptance rules of issue 12 against the reference model ``ref`` (the base model, or
    the model of the effects accepted so far), and the physical reading of the fit."""
    model = cand.model
    assert model is not None
    by_name = {p.name: p for p in model.family.params}
    new = [(i, name) for i, name in enumerate(cand.fit.names) if name not in ref.fit.names]
    # Drive-train terms and kernel effects whose 'off' is the bottom of their range sit on a bound.
    def on_bound(name: str) -> bool:
        param = by_name.get(name)
        return param is None or (param.off is not None and param.off <= param.physical[0])

    boundary = sum(1 for _, name in new if on_bound(name))
    interior = len(new) - boundary
    cand.lr = max(0.0, ref.fit.chi2 - cand.fit.chi2)
    cand.lr_p_value = chi_bar_square_sf(cand.lr, boundary, interior)
    why = []
    if not cand.lr_p_value < ALPHA:
        why.append(f"its parameters do not exclude 'off' at 95 % (likelihood ratio {cand.lr:.2f}, p = {cand.lr_p_value:.3f})")
    if not (math.isfinite(cand.fit.aicc) and cand.fit.aicc < ref.fit.aicc - AICC_MARGIN):
        why.append(f"AICc {cand.fit.aicc:.2f} is not more than {AICC_MARGIN:g} below {ref.fit.aicc:.2f}")
    gain = float(ref.loo.mean() - cand.loo.mean())
    if not gain > cand.loo_se:
        why.append(f"leave-one-out error {100 * cand.loo.mean():.2f} % is not lower than {100 * ref.loo.mean():.2f} % "
                   f"by more than its standard error {100 * cand.loo_se:.2f} %")
    cand.why_not = why
    cand.supported = not why
    notes = []
    for i, name in new:
        p = by_name.get(name)
        if p is None or p.plausible is None:
            continue
        v = float(cand.fit.values[i])
        if not p.plausible[0] <= v <= p.plausible[1]:
            cand.plausible = False
            notes.append(f"{p.name} = {v:.4g} is outside the range of {p.reading} ({p.plausible[0]:g}..{p.plausible[1]:g}): "
                         "read it as a catch-all absorbing model error, not as that effect")
    if model.drive_terms:
        loss = np.array([model.loss(cand.fit.x, float(s)) for s in data.speeds])
        if np.any(loss >= data.columns["power_w"]):
            cand.plausible = False
            notes.append("the drive-train loss exceeds the measured power: not a loss")
    cand.notes = notes


def signature(base: Candidate, data: Measured, err: Errors = Errors()) -> dict[str, Any]:
    """How the base model's power residual grows with speed and which energy terms it tracks."""
    measured = data.columns["power_w"]
    resid = measured - base.fit.predicted["power_w"]
    sd = np.array([math.hypot(_sigma(data, "power_w", i, err.assumed_sd, err.model_error), base.fit.predicted_sd["power_w"][i])
                   for i in range(len(resid))])
    out: dict[str, Any] = {
        "speeds_rpm": data.speeds.tolist(),
        "power_residual_w": resid.tolist(),
        "power_residual_sd_w": sd.tolist(),
        "relative_residual_pct": (100 * resid / measured).tolist(),
    }
    if np.all(resid > 0) or np.all(resid < 0):
        slope, _ = np.polyfit(np.log(data.speeds), np.log(np.abs(resid)), 1)
        out["growth_exponent"] = float(slope)
        out["sign"] = "model below measurement" if resid[0] > 0 else "model above measurement"
    else:
        out["growth_exponent"] = None
        out["sign"] = "changes sign with speed"
    tracks = {}
    for term in ("friction_power_w", "viscous_power_w", "local_damping_power_w", "kinetic_rel_per_ball_j", "power_w"):
        model_term = base.fit.predicted[term]
        if np.all(np.isfinite(model_term)) and np.std(model_term) > 0 and np.std(resid) > 0 and len(resid) > 2:
            tracks[term] = float(np.corrcoef(model_term, resid)[0, 1])
    out["correlation_with_model_terms"] = tracks
    for col in data.observables[1:]:
        r = data.columns[col] - base.fit.predicted[SUMMARY_OF[col]]
        out[f"{col}_residual"] = r.tolist()
    return out


def telling_measurement(a: Candidate, b: Candidate, data: Measured) -> str:
    """The model output that differs most, in units of its uncertainty, between two fits."""
    best = (0.0, "", 0.0, 0.0, 0.0)
    # Quantities a lab or another code can measure; the motor power alone cannot tell them apart.
    for out in ("kinetic_per_ball_j", "kinetic_rel_per_ball_j", "friction_power_w"):
        for i, s in enumerate(data.speeds):
            ya, yb = a.fit.predicted[out][i], b.fit.predicted[out][i]
            sd = math.hypot(a.fit.predicted_sd[out][i], b.fit.predicted_sd[out][i]) or 1e-12
            z = abs(ya - yb) / sd
            if z > best[0]:
                best = (z, out, float(s), float(ya), float(yb))
    z, out, s, ya, yb = best
    if not out:
        return f"no model output separates them; {a.effect}: {SIGNATURES.get(a.effect, '')}; {b.effect}: {SIGNATURES.get(b.effect, '')}"
    return f"{out} at {s:g} r/min: {a.effect} predicts {ya:.4g}, {b.effect} {yb:.4g} ({z:.1f} sd apart)"


# ------------------------------------------------------------------------- the next measurement

#: What a lab measures for each proposed quantity, and with which relative error when the data
#: do not say (high-speed video of the balls: ~5 % on a kinetic energy).
VIDEO_SD = 0.05
MEASURABLE = {
    "power_w": "motor power (watt-hour meter)",
    "kinetic_per_ball_j": "kinetic energy per ball in the lab frame (high-speed video of the balls)",
    "kinetic_rel_per_ball_j": "kinetic energy per ball relative to the bowl (high-speed video from a camera turning with the bowl)",
}


def _model_config(cand: Candidate, base: MillConfig, speed: float) -> MillConfig:
    model = cand.model
    assert model is not None
    return model.family.config(base, speed, model.kernel_values(cand.fit.x))


def next_measurement(
    rivals: Sequence[Candidate],
    data: Measured,
    base: MillConfig,
    seconds: float,
    err: Errors,
    sweep_kw: dict[str, Any],
    replicas: int = 2,
) -> dict[str, Any] | None:
    """The single measurement that separates the rivals best (Box & Hill 1967: where their
    predictions differ most in units of the combined uncertainty): motor power at a speed of
    the mill's range that was not measured, power with twice the balls at the top measured
    speed, or a kinetic energy from high-speed video at a measured speed. Each rival's fitted
    model is run at the new conditions (stored, ``replicas`` seeds); separation_sigma =
    |difference| / sqrt(measurement sd^2 + both predictions' sd^2)."""
    if len(rivals) < 2:
        return None
    power_rel = (float(np.median(data.power_sd / data.columns["power_w"])) if data.power_sd is not None else err.assumed_sd)
    lo, hi = MILL_SPEED_RANGE
    new_speeds = sorted({s for s in (lo, hi, 0.5 * (float(data.speeds.min()) + lo)) if s not in set(data.speeds.tolist())})
    top = float(data.speeds.max())
    conditions: list[tuple[str, str, dict[str, Any]]] = [("power_w", f"{s:g} r/min", {"speed_rpm": s}) for s in new_speeds]
    conditions.append(("power_w", f"{top:g} r/min with {2 * base.n_balls} balls", {"speed_rpm": top, "n_balls": 2 * base.n_balls}))
    points: list[tuple[int, int, DesignPoint]] = []
    for ci, (_, _, change) in enumerate(conditions):
        for ri, cand in enumerate(rivals):
            cfg = _model_config(cand, base, change["speed_rpm"]).with_(**{k: v for k, v in change.items() if k != "speed_rpm"})
            pt = DesignPoint(change["speed_rpm"], (), [cfg.with_(seed=cfg.seed + r) for r in range(replicas)])
            points.append((ci, ri, pt))
    _run_points([pt for _, _, pt in points], seconds, sweep_kw, "next measurement")
    options = []
    for ci, (quantity, condition, change) in enumerate(conditions):
        preds = []
        for ri, cand in enumerate(rivals):
            pt = next(p for c, r, p in points if c == ci and r == ri)
            y, e = pt.value("power_w")
            assert cand.model is not None
            y += cand.model.loss(cand.fit.x, change["speed_rpm"])
            preds.append((y, e))
        options.append((quantity, condition, preds, power_rel))
    for out in ("kinetic_per_ball_j", "kinetic_rel_per_ball_j"):
        if out in data.columns:
            continue
        for i, s in enumerate(data.speeds):
            preds = [(float(c.fit.predicted[out][i]), float(c.fit.predicted_sd[out][i])) for c in rivals]
            options.append((out, f"{s:g} r/min", preds, VIDEO_SD))
    best = None
    for quantity, condition, preds, rel in options:
        (ya, ea), (yb, eb) = preds[0], preds[1]
        scale = max(abs(ya), abs(yb))
        sigma = math.sqrt((rel * scale) ** 2 + ea**2 + eb**2)
        z = abs(ya - yb) / sigma if sigma > 0 else 0.0
        if best is None or z > best[0]:
            best = (z, quantity, condition, preds, rel)
    assert best is not None
    z, quantity, condition, preds, rel = best
    return {
        "quantity": quantity,
        "what": MEASURABLE.get(quantity, quantity),
        "condition": condition,
        "predicted": {"+".join(c.fit.effects) or "none": {"value": p[0], "sd": p[1]} for c, p in zip(rivals, preds)},
        "measurement_sd_pct": 100 * rel,
        "separation_sigma": z,
        "between": ["+".join(c.fit.effects) or "none" for c in rivals],
    }


# ------------------------------------------------------------------------------- the decision


@dataclass
class LoopResult:
    """Everything the loop found; ``to_json()`` is the ``planetmill loop --json`` object."""

    data: Measured
    base: Candidate
    candidates: list[Candidate]
    chosen: Candidate | None
    indistinguishable: list[dict[str, Any]]
    signature: dict[str, Any]
    settings: dict[str, Any]
    bounds_hit: list[dict[str, Any]] = field(default_factory=list)
    next_measurement: dict[str, Any] | None = None
    design_points: list[dict[str, Any]] = field(default_factory=list)
    best_unsupported: Candidate | None = None
    steps: list[dict[str, Any]] = field(default_factory=list)
    final: Candidate | None = None
    base_on_bound: list[dict[str, Any]] = field(default_factory=list)
    #: Why the final model still lacks something (a base parameter it pushed onto a bound), or None.
    still_missing: str | None = None

    @property
    def effect(self) -> str:
        return self.chosen.effect if self.chosen else "none"

    def to_json(self) -> dict[str, Any]:
        after = self.final or self.chosen or self.base
        speeds = list(map(_speed_key, self.data.speeds))
        effects = []
        if self.final is not None:
            for name in self.final.fit.effects:
                effects.append({"effect": name, "params": _params_of(self.final, name, self.base)})
        best = self.best_unsupported
        return {
            "effect": self.effect,
            "effect_params": params_dict(self.chosen.fit) if self.chosen else {},
            "effect_plausible": self.chosen.plausible if self.chosen else None,
            "effect_notes": self.chosen.notes if self.chosen else [],
            "base_params": params_dict(self.base.fit),
            "error_before_pct": 100 * float(self.base.errors.mean()),
            "error_after_pct": 100 * float(after.errors.mean()),
            "loo_error_before_pct": 100 * float(self.base.loo.mean()),
            "loo_error_after_pct": 100 * float(after.loo.mean()),
            "error_before_by_speed_pct": dict(zip(speeds, (100 * self.base.errors).tolist())),
            "error_after_by_speed_pct": dict(zip(speeds, (100 * after.errors).tolist())),
            "loo_error_before_by_speed_pct": dict(zip(speeds, (100 * self.base.loo).tolist())),
            "loo_error_after_by_speed_pct": dict(zip(speeds, (100 * after.loo).tolist())),
            "predicted_before_w": self.base.fit.predicted["power_w"].tolist(),
            "predicted_after_w": after.fit.predicted["power_w"].tolist(),
            "measured_w": self.data.columns["power_w"].tolist(),
            "compared": "steady values (start-up cut off; planetmill.steady)",
            "model_error_pct": self.settings["model_error_pct"],
            "candidates": [self.base.row()] + [c.row() for c in self.candidates],
            "best_unsupported": None if best is None else {"effect": best.effect, "why": best.why_not, "notes": best.notes},
            "indistinguishable": self.indistinguishable,
            "bounds_hit": self.bounds_hit,
            "base_on_bound": self.base_on_bound,
            "still_missing": self.still_missing,
            "next_measurement": self.next_measurement,
            "effects": effects,
            "steps": self.steps,
            "residual_signature": self.signature,
            "design_points": self.design_points,
            "settings": self.settings,
        }


def _params_of(cand: Candidate, effect: str, base: Candidate) -> dict[str, dict[str, Any]]:
    """The parameters of one effect in a fit with several: its kernel parameters or its loss terms."""
    all_params = params_dict(cand.fit)
    if effect == "drive_train":
        return {k: v for k, v in all_params.items() if k in DRIVE_TERMS}
    own = {p.name for p in KERNEL_EFFECTS.get(effect, ())}
    return {k: v for k, v in all_params.items() if k in own}


def _speed_key(s: float) -> str:
    return f"{s:g}"


def _bound_hits(cand: Candidate) -> list[tuple[int, str]]:
    """Kernel parameters of a fit sitting on a design bound: (index, 'upper' | 'lower')."""
    model = cand.model
    assert model is not None
    out = []
    for j, i in enumerate(model.free_index):
        if cand.fit.x[j] >= 1.0 - ON_BOUND:
            out.append((i, "upper"))
        elif cand.fit.x[j] <= ON_BOUND:
            out.append((i, "lower"))
    return out


def _drive_best(family: Family, data: Measured, err: Errors, k_base: int, like: Model | None = None) -> Candidate | None:
    """The drive-train loss (the subset of terms with the lowest AICc) on top of ``family``, or
    on top of the model ``like`` (its pins and effects kept, the loss added last)."""
    n = len(data.speeds) * len(data.observables)

    def model(terms: tuple[str, ...]) -> Model:
        if like is None:
            return Model(family, terms)
        return Model(family, terms, like.pinned, order=[*like.effects, "drive_train"], tied=like.tied_names)

    options = [score(model(terms), data, err) for terms in _drive_subsets(n, k_base)]
    options = [o for o in options if math.isfinite(o.fit.aicc)]
    return min(options, key=lambda o: o.fit.aicc) if options else None


def _reference(cand: Candidate, base_cand: Candidate, data: Measured, err: Errors) -> Candidate:
    """The model a candidate is tested against: its own family with the effect held 'off' (so
    that the test compares nested models on the same surfaces), or the base model."""
    off = cand.model.off() if cand.model is not None else None
    return score(off, data, err) if off is not None else base_cand


def _choose(cands: Sequence[Candidate]) -> Candidate | None:
    """The supported candidate with the lowest AICc, physically plausible ones first."""
    ok = [c for c in cands if c.supported]
    if not ok:
        return None
    plausible = [c for c in ok if c.plausible]
    return min(plausible or ok, key=lambda c: c.fit.aicc)


def run_loop(
    data: Measured | None = None,
    base: MillConfig | None = None,
    free: Sequence[str] = ("viscous",),
    candidates: Sequence[str] = EFFECT_NAMES[1:],
    seconds: float = DESIGN_SECONDS,
    *,
    premill_seconds: float = PREMILL_SECONDS,
    assumed_sd: float = ASSUMED_SD,
    model_error: float = MODEL_ERROR,
    precision: float = PRECISION,
    max_replicas: int = MAX_REPLICAS,
    max_effects: int = 2,
    extend_ranges: bool = True,
    propose: bool = True,
    store: Any = None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
) -> LoopResult:
    """The loop of issues 4, 12 and 16 on ``data`` (default: the paper's power) with the base
    model ``base`` (default: the paper's, L_d = 0.4) and its free parameters ``free`` (default:
    V_dn = V_ds). See the module doc and docs/loop.md."""
    data = data if data is not None else load_measured()
    base = base or MillConfig()
    free = list(free)
    for name in free:
        if name not in BASE_PARAMS:
            raise ConfigError(f"invalid option: --free {name}: allowed: {', '.join(BASE_PARAMS)}")
    if not free:
        raise ConfigError("invalid option: --free: name at least one base parameter")
    for c in candidates:
        if c not in EFFECT_NAMES[1:]:
            raise ConfigError(f"invalid option: candidate {c!r}: allowed: {', '.join(EFFECT_NAMES[1:])}")
    if not (math.isfinite(model_error) and model_error >= 0):
        raise ConfigError(f"invalid option: --model-error-pct = {100 * model_error:g}: a number >= 0")
    if not (math.isfinite(precision) and precision > 0):
        raise ConfigError(f"invalid option: --precision = {precision:g}: a number > 0")
    if isinstance(max_replicas, bool) or not isinstance(max_replicas, int) or max_replicas < 1:
        raise ConfigError(f"invalid option: --max-replicas = {max_replicas!r}: a whole number >= 1")
    if not (math.isfinite(premill_seconds) and premill_seconds >= 0):
        raise ConfigError(f"invalid option: --premill = {premill_seconds:g}: a number of seconds >= 0")
    n_data = len(data.speeds) * len(data.observables)
    if n_data - len(free) - 1 <= 0:
        raise ConfigError(
            f"invalid data: {n_data} data points cannot score {len(free)} free base parameter(s); give more speeds or observables"
        )
    err = Errors(assumed_sd, model_error)
    speeds = [float(s) for s in data.speeds]
    targets = _targets(data, assumed_sd, precision)
    sweep_kw = {"store": store, "workers": workers, "scheduler": scheduler, "progress": progress}
    families = build_families(base, free, speeds, candidates, seconds, targets=targets, max_replicas=max_replicas,
                              premill_seconds=premill_seconds, **sweep_kw)
    sweep_kw["premill"] = (base, premill_seconds)
    k_base = len(free)

    def score_all() -> tuple[Candidate, dict[str, Candidate]]:
        base_cand = score(Model(families["none"]), data, err)
        out: dict[str, Candidate] = {}
        for effect in candidates:
            if effect == "drive_train":
                best = _drive_best(families["none"], data, err, k_base)
                if best is not None:
                    out[effect] = best
            else:
                out[effect] = score(Model(families[effect]), data, err)
        return base_cand, out

    base_cand, scored = score_all()
    # Ranges that follow the data: a kernel parameter on a design bound that is not physical
    # gets levels beyond it, and the family is refitted.
    if extend_ranges:
        for _ in range(MAX_EXTENSIONS):
            grown = False
            for name, cand in [("none", base_cand)] + [(e, c) for e, c in scored.items() if e in KERNEL_EFFECTS]:
                fam = families[name]
                for i, side in _bound_hits(cand):
                    p = fam.params[i]
                    limit = p.physical[1] if side == "upper" else p.physical[0]
                    at = p.bounds[1] if side == "upper" else p.bounds[0]
                    if abs(at - limit) > 1e-12:
                        extend_family(fam, i, side, base, speeds, seconds, targets, max_replicas, sweep_kw)
                        fam.extensions.append({"param": p.name, "side": side, "from": at, "to": fam.params[i].bounds[1 if side == "upper" else 0]})
                        grown = True
            if not grown:
                break
            base_cand, scored = score_all()
    bounds_hit = []
    for name, cand in [("none", base_cand)] + list(scored.items()):
        assert cand.model is not None
        fam = cand.model.family
        on_bound = _bound_hits(cand)
        # A parameter whose range was extended hit its bound on the way, wherever it ended.
        for i, p in enumerate(fam.params):
            ext = [e for e in fam.extensions if e["param"] == p.name]
            if ext and name != "drive_train" and i not in [j for j, _ in on_bound]:
                bounds_hit.append({
                    "effect": name, "param": p.name, "side": ext[-1]["side"], "bound": ext[0]["from"],
                    "value": float(cand.model.kernel_values(cand.fit.x)[i]), "physical_bound": False, "extended": ext,
                    "still_on_bound": False,
                })
        for i, side in on_bound:
            p = fam.params[i]
            at = p.bounds[1] if side == "upper" else p.bounds[0]
            limit = p.physical[1] if side == "upper" else p.physical[0]
            bounds_hit.append({
                "effect": name, "param": p.name, "side": side, "bound": at, "value": float(cand.fit.values[i]),
                "physical_bound": abs(at - limit) <= 1e-12,
                "extended": [e for e in fam.extensions if e["param"] == p.name],
                "still_on_bound": True,
            })
    for cand in scored.values():
        judge(cand, _reference(cand, base_cand, data, err), data)
    scored_list = [scored[e] for e in candidates if e in scored]
    chosen = _choose(scored_list)
    scorable = [c for c in scored_list if math.isfinite(c.fit.aicc)]
    best_unsupported = None
    if chosen is None and scorable:
        best_unsupported = min(scorable, key=lambda c: c.fit.aicc)
    indistinguishable: list[dict[str, Any]] = []
    rivals: list[Candidate] = []
    if chosen is not None:
        for other in scorable:
            if other is not chosen and other.fit.aicc - chosen.fit.aicc <= AICC_MARGIN:
                indistinguishable.append({
                    "effects": [chosen.effect, other.effect],
                    "aicc_difference": other.fit.aicc - chosen.fit.aicc,
                    "other_supported": other.supported,
                    "measurement_that_tells_them_apart": telling_measurement(chosen, other, data),
                })
        close = [c for c in scorable if c is not chosen and c.fit.aicc - chosen.fit.aicc <= AICC_MARGIN]
        if close:
            rivals = [chosen, min(close, key=lambda c: c.fit.aicc)]
    elif best_unsupported is not None and best_unsupported.fit.aicc <= base_cand.fit.aicc + AICC_MARGIN:
        rivals = [base_cand, best_unsupported]
    # Forward selection (issue 16): every remaining candidate on top of the accepted ones.
    def joint(current: Candidate, effect: str) -> Family | None:
        own = scored.get(effect)
        hint = dict(zip(own.fit.names, own.fit.values.tolist())) if own is not None else None
        return joint_family(current, effect, families, base, speeds, seconds, targets, max_replicas, sweep_kw, hint)

    def grow(cand: Candidate) -> Candidate:
        """Extend the design where the fit sits on a bound that is not physical, and refit."""
        for _ in range(MAX_EXTENSIONS if extend_ranges else 0):
            model = cand.model
            assert model is not None
            fam = model.family
            hits = [(i, side) for i, side in _bound_hits(cand)
                    if abs((fam.params[i].bounds[1] if side == "upper" else fam.params[i].bounds[0])
                           - (fam.params[i].physical[1] if side == "upper" else fam.params[i].physical[0])) > 1e-12]
            if not hits:
                break
            for i, side in hits:
                at = fam.params[i].bounds[1 if side == "upper" else 0]
                extend_family(fam, i, side, base, speeds, seconds, targets, max_replicas, sweep_kw)
                fam.extensions.append({"param": fam.params[i].name, "side": side, "from": at,
                                       "to": fam.params[i].bounds[1 if side == "upper" else 0]})
            cand = score(Model(fam, model.drive_terms, model.pinned, order=model.effects, tied=model.tied_names), data, err)
        return cand

    steps = [_step(base_cand, "none", data)]
    final = chosen
    if chosen is not None:
        steps.append(_step(chosen, chosen.effect, data, base_cand, k_base))
        # A base parameter pushed onto a bound by the accepted effects says the model still
        # lacks something: the selection then takes the next step even past max_effects.
        while final is not None and (len(final.fit.effects) < max_effects or steps[-1]["base_on_bound"]):
            nxt, tried = _next_effect(final, families, candidates, data, err, joint, grow)
            steps[-1]["next_tried"] = tried
            if nxt is None:
                break
            final = nxt
            steps.append(_step(nxt, nxt.fit.effects[-1], data, base_cand, k_base))
            if steps[-2]["base_on_bound"]:
                steps[-1]["reason"] = "tried because " + "; ".join(
                    f"{b['param']} = {b['value']:.4g} was pushed onto its {b['side']} bound" for b in steps[-2]["base_on_bound"])
    base_on_bound = list(steps[-1].get("base_on_bound", []))
    still_missing = None
    if base_on_bound:
        still_missing = ("the model is still missing something: " + "; ".join(
            f"{b['param']} = {b['value']:.4g} sits on its {b['side']} bound, where the base fit did not put it" for b in base_on_bound)
            + "; no further candidate is supported")
    nm = next_measurement(rivals, data, base, seconds, err, sweep_kw) if propose and rivals else None
    all_families = [f for name, f in families.items() if name != "drive_train"]  # drive_train shares the base's points
    records = [r for f in all_families for r in f.records]
    design_rows = [pt.row(f, targets[pt.speed]) for f in all_families for pt in f.points]
    settings = {
        "seconds": seconds,
        "premill_seconds": premill_seconds,
        "free": free,
        "candidates": list(candidates),
        "assumed_sd_pct": 100 * assumed_sd,
        "model_error_pct": 100 * model_error,
        "precision": precision,
        "max_replicas": max_replicas,
        "max_effects": max_effects,
        "aicc_margin": AICC_MARGIN,
        "alpha": ALPHA,
        "design_runs": len({r.key for r in records}),
        "design_points_short_of_precision": sum(1 for r in design_rows if not r["precision_reached"]),
        "dt": sorted({r.config.dt for r in records}),
        "max_energy_residual": max(r.summary["energy_residual"] for r in records),
        "source": data.source,
        "base_config": {k: v for k, v in base.core_dict().items() if k != "dt"},
    }
    return LoopResult(
        data, base_cand, scored_list, chosen, indistinguishable, signature(base_cand, data, err), settings,
        bounds_hit=bounds_hit, next_measurement=nm, design_points=design_rows, best_unsupported=best_unsupported,
        steps=steps, final=final, base_on_bound=base_on_bound, still_missing=still_missing,
    )


def _step(cand: Candidate, added: str, data: Measured, base_cand: Candidate | None = None, k_base: int = 0) -> dict[str, Any]:
    """One forward-selection step: the effect added, the model's errors (fitted and leave-one-
    speed-out, overall and per speed), AICc, parameters, predictions, and the base parameters
    this model pushed onto a bound where the base fit was not (``base_on_bound``)."""
    speeds = list(map(_speed_key, data.speeds))
    pushed = []
    if base_cand is not None:
        before = set(_bound_hits(base_cand))
        for i, side in _bound_hits(cand):
            if i < k_base and (i, side) not in before:
                pushed.append({"param": cand.fit.names[i], "side": side, "value": float(cand.fit.values[i]),
                               "note": "pushed onto a bound by the accepted effects: something may still be missing"})
    return {
        "added": added,
        "effects": list(cand.fit.effects),
        "error_pct": 100 * float(cand.errors.mean()),
        "loo_error_pct": 100 * float(cand.loo.mean()),
        "aicc": cand.fit.aicc,
        "params": params_dict(cand.fit),
        "error_by_speed_pct": dict(zip(speeds, (100 * cand.errors).tolist())),
        "loo_error_by_speed_pct": dict(zip(speeds, (100 * cand.loo).tolist())),
        "predicted": {o: cand.fit.predicted[SUMMARY_OF[o]].tolist() for o in data.observables},
        "predicted_sd": {o: cand.fit.predicted_sd[SUMMARY_OF[o]].tolist() for o in data.observables},
        "lr_p_value": cand.lr_p_value,
        "base_on_bound": pushed,
    }


def _bracket(levels: Sequence[float], value: float) -> tuple[float, float]:
    """The two adjacent design levels around ``value`` (the two nearest at either end)."""
    lv = sorted(levels)
    for a, b in itertools.pairwise(lv):
        if a <= value <= b:
            return a, b
    return (lv[0], lv[1]) if value < lv[0] else (lv[-2], lv[-1])


def joint_family(
    current: Candidate,
    effect: str,
    families: dict[str, Family],
    base: MillConfig,
    speeds: Sequence[float],
    seconds: float,
    targets: dict[float, dict[str, float]],
    max_replicas: int,
    sweep_kw: dict[str, Any],
    hint: dict[str, float] | None = None,
) -> Family | None:
    """The family of the kernel effects of ``current`` plus ``effect`` (issue 16), with its
    design run through the store and its surfaces fitted; None where the pair cannot share a
    design (the liner: its 'off' is tied to the base parameters, not a design level).

    Design: the faces (each effect alone, the others 'off') are the single families' designs,
    whose points are reused as they are; the new runs are one block where every effect acts:
    the base parameters and the accepted effects' parameters at the two design levels around
    their fit in ``current``, the new effect at its levels but 'off' (at most the
    ``BLOCK_LEVELS`` nearest its fit in its own family, ``hint``, where its range grew). With one
    base parameter and one accepted effect that is 2 x 2 x min(levels - 1, 3) points per speed."""
    assert current.model is not None
    have = [e for e in current.fit.effects if e in KERNEL_EFFECTS]
    if "liner" in [*have, effect] or effect in have:
        return None
    name = "+".join([*have, effect])
    if name in families:
        return families[name]
    cur = current.model.family
    values = current.model.kernel_values(current.fit.x)
    new_params = [p for p in families[effect].params if p.name in {q.name for q in KERNEL_EFFECTS[effect]}]
    block: dict[int, tuple[float, ...]] = {i: _bracket(p.levels, float(v)) for i, (p, v) in enumerate(zip(cur.params, values))}
    for j, p in enumerate(new_params, start=len(cur.params)):
        on = [v for v in p.levels if v != p.off]
        if len(on) > BLOCK_LEVELS:
            near = float(p.to_unit((hint or {}).get(p.name, on[-1])))
            distance = {v: abs(float(p.to_unit(v)) - near) for v in on}
            block[j] = tuple(sorted(sorted(on, key=distance.__getitem__)[:BLOCK_LEVELS]))
    fam = Family(name, list(cur.params) + new_params, base=base, block=block)
    known = {(pt.speed, pt.configs[0]): pt for f in families.values() for pt in f.points if pt.configs}
    new: list[DesignPoint] = []
    for values_ in fam.design():
        for s in speeds:
            cfg = fam.config(base, s, values_)
            pt = known.get((float(s), cfg))
            if pt is None:
                pt = DesignPoint(float(s), values_, [cfg])
                new.append(pt)
            elif pt.values != values_:
                pt = dataclasses.replace(pt, values=values_)
            fam.points.append(pt)
    bring_to_precision(new, targets, seconds, max_replicas, sweep_kw, desc=f"loop design ({name})")
    fam.fit_surfaces(speeds)
    families[name] = fam
    return fam


def _next_effect(
    current: Candidate,
    families: dict[str, Family],
    candidates: Sequence[str],
    data: Measured,
    err: Errors,
    joint: Callable[[Candidate, str], Family | None],
    grow: Callable[[Candidate], Candidate],
) -> tuple[Candidate | None, list[dict[str, Any]]]:
    """Forward selection: each remaining candidate on top of the model ``current``, judged by
    the same three rules against the nested model with that candidate 'off' on the same
    surfaces. A drive-train loss goes on top of any family; a kernel effect on top of a kernel
    effect needs their joint family (``joint``: built and run on first use); ``grow`` extends a
    candidate's design range where its fit sits on a bound that is not physical. Returns the
    supported candidate with the lowest AICc (or None) and a row per candidate tried."""
    assert current.model is not None
    have = set(current.fit.effects)
    cur = current.model
    options: list[Candidate] = []
    tried: list[dict[str, Any]] = []
    for effect in candidates:
        if effect in have:
            continue
        ref = current
        if effect == "drive_train":
            cand = _drive_best(cur.family, data, err, len(cur.free_index), like=cur)
            if cand is None:
                tried.append({"effect": effect, "tried": False, "why": "too few data points for another loss term"})
                continue
        elif effect in KERNEL_EFFECTS:
            kernel = [e for e in current.fit.effects if e in KERNEL_EFFECTS]
            fam = families.get(effect) if not kernel else joint(current, effect)
            if fam is None:
                tried.append({"effect": effect, "tried": False,
                              "why": "the liner's 'off' is tied to the base parameters: it has no joint design with another kernel effect"})
                continue
            cand = grow(score(Model(fam, cur.drive_terms, order=[*current.fit.effects, effect]), data, err))
            assert cand.model is not None
            off = cand.model.off(effect)
            ref = score(off, data, err) if off is not None else current
        else:
            continue
        judge(cand, ref, data)
        options.append(cand)
        tried.append({"effect": effect, "tried": True, "supported": cand.supported, "lr_p_value": cand.lr_p_value,
                      "aicc": cand.fit.aicc, "error_pct": 100 * float(cand.errors.mean()),
                      "loo_error_pct": 100 * float(cand.loo.mean()), "not_supported_because": cand.why_not,
                      "plausible": cand.plausible, "notes": cand.notes, "params": params_dict(cand.fit)})
    return _choose(options), tried


# ------------------------------------------------------------------------------- synthetic data


def synthetic_data(
    base: MillConfig,
    speeds: Sequence[float],
    seconds: float,
    *,
    hidden: dict[str, float] | None = None,
    drive_train: dict[str, float] | None = None,
    noise: float = 0.02,
    seed: int = 0,
    columns: Sequence[str] = ("power_w",),
    precision: float = PRECISION,
    max_replicas: int = 4,
    store: Any = None,
    workers: int | None = None,
    progress: bool = False,
    premill_seconds: float = PREMILL_SECONDS,
    premill_from: MillConfig | None = None,
) -> Measured:
    """'Measured' data made by planetmill itself with a hidden effect switched on (kernel settings
    in ``hidden``, drive-train terms in ``drive_train``): the steady values of runs replicated
    until their error is below ``precision`` x ``noise`` (at most ``max_replicas`` seeds), plus
    Gaussian noise of relative size ``noise``. power_sd_w is the noise and the runs' own error
    in quadrature, so the stated error is the true one. Each run continues a charge milled for
    ``premill_seconds`` (a lab measures past the start-up too): its own (``premill_from`` None),
    or that of the model ``premill_from`` as the loop's design runs do (``milled_start``), for
    data made as like-for-like with short design runs (docs/loop.md, 'Design runs')."""
    cfg = base.with_(**(hidden or {}))
    points = [DesignPoint(float(s), (), [cfg.with_(speed_rpm=float(s))]) for s in speeds]
    targets = {float(s): {SUMMARY_OF[c]: precision * noise for c in columns} for s in speeds}
    kw = {"store": store, "workers": workers, "progress": progress, "premill": (premill_from or cfg, premill_seconds)}
    bring_to_precision(points, targets, seconds, max_replicas, kw, desc="synthetic data")
    rng = np.random.default_rng(seed)
    cols: dict[str, np.ndarray] = {}
    sems: dict[str, np.ndarray] = {}
    for col in columns:
        vals = [pt.value(SUMMARY_OF[col]) for pt in points]
        y = np.array([v for v, _ in vals], dtype=float)
        sems[col] = np.array([e for _, e in vals], dtype=float)
        if col == "power_w" and drive_train:
            y = y + np.array([sum(drive_train.get(t, 0.0) * s ** e for t, e in DRIVE_TERMS.items()) for s in speeds])
        cols[col] = y * (1 + noise * rng.standard_normal(len(y)))
    sd = np.hypot(noise * cols["power_w"], sems["power_w"]) if noise > 0 else None
    return Measured(source="synthetic", speeds=np.array(speeds, dtype=float), columns=cols, power_sd=sd)


# ---------------------------------------------------------------------------------- the report


def format_report(result: LoopResult) -> str:
    """A readable account of the loop."""
    j = result.to_json()
    lines = [f"planetmill loop on {result.data.source}: {len(result.data.speeds)} speeds, observables {', '.join(result.data.observables)}"]
    lines.append(f"base model: free {', '.join(result.settings['free'])}; " + ", ".join(
        f"{k} = {v['value']:.4g} +- {v['sd']:.2g}" for k, v in j["base_params"].items()))
    sig = result.signature
    lines.append("residual of the base model (measured - model) per speed:")
    for s, r, sd, rel in zip(sig["speeds_rpm"], sig["power_residual_w"], sig["power_residual_sd_w"], sig["relative_residual_pct"]):
        lines.append(f"  {s:6.0f} r/min  {r:+9.2f} +- {sd:6.2f} W  ({rel:+6.1f} %)")
    if sig.get("growth_exponent") is not None:
        lines.append(f"  {sig['sign']}; the residual grows as speed^{sig['growth_exponent']:.2f}")
    else:
        lines.append(f"  the residual {sig['sign']}")
    if sig["correlation_with_model_terms"]:
        top = max(sig["correlation_with_model_terms"].items(), key=lambda kv: abs(kv[1]))
        lines.append(f"  it tracks {top[0]} of the model most closely (r = {top[1]:+.2f})")
    lines.append("")
    lines.append(f"  {'candidate':<20} {'error %':>8} {'LOO %':>8} {'AICc':>10}  parameters")
    for row in j["candidates"]:
        ps = ", ".join(f"{k} = {v['value']:.4g} +- {v['sd']:.2g}" for k, v in row["params"].items())
        aicc = f"{row['aicc']:.2f}" if math.isfinite(row["aicc"]) else "n/a"
        lines.append(f"  {row['effect']:<20} {row['error_pct']:8.2f} {row['loo_error_pct']:8.2f} {aicc:>10}  {ps}")
    lines.append("")
    lines.append(f"compared: steady values; model error {j['model_error_pct']:g} % in the likelihood")
    for row in j["candidates"][1:]:
        verdict = "supported" if row["supported"] else "not supported: " + "; ".join(row["not_supported_because"])
        lines.append(f"  {row['effect']:<20} p = {row['lr_p_value']:.3g}  {verdict}")
        for note in row["notes"]:
            lines.append(f"  {'':<20} note: {note}")
    for hit in j["bounds_hit"]:
        ext = "; extended " + ", ".join(f"{e['from']:g} -> {e['to']:g}" for e in hit["extended"]) if hit["extended"] else ""
        lines.append(f"  bound hit: {hit['effect']}: {hit['param']} = {hit['value']:.4g} on its {hit['side']} bound {hit['bound']:g}"
                     f" ({'physical' if hit['physical_bound'] else 'design'}){ext}")
    lines.append("")
    lines.append(f"effect chosen: {j['effect']}")
    for k, v in j["effect_params"].items():
        lines.append(f"  {k} = {v['value']:.4g}{' ' + v['unit'] if v['unit'] else ''} (sd {v['sd']:.2g}; 95 % {v['ci95'][0]:.4g} .. {v['ci95'][1]:.4g})")
    for note in j["effect_notes"]:
        lines.append(f"  note: {note}")
    if j["best_unsupported"]:
        b = j["best_unsupported"]
        lines.append(f"  best candidate {b['effect']} is not supported: " + "; ".join(b["why"]))
    for item in j["indistinguishable"]:
        lines.append(f"  indistinguishable from {item['effects'][1]} (dAICc {item['aicc_difference']:.2f}); tell them apart by {item['measurement_that_tells_them_apart']}")
    lines.extend(format_steps(j))
    if j.get("still_missing"):
        lines.append(f"  {j['still_missing']}")
    nm = j["next_measurement"]
    if nm:
        preds = ", ".join(f"{k} {v['value']:.4g} +- {v['sd']:.2g}" for k, v in nm["predicted"].items())
        lines.append(f"next measurement: {nm['what']} at {nm['condition']}: {preds} "
                     f"({nm['separation_sigma']:.1f} sigma apart with a {nm['measurement_sd_pct']:.0f} % measurement)")
    lines.append(
        f"error before {j['error_before_pct']:.2f} %, after {j['error_after_pct']:.2f} %; "
        f"leave-one-speed-out before {j['loo_error_before_pct']:.2f} %, after {j['loo_error_after_pct']:.2f} %"
    )
    st = result.settings
    start = f"each after the base model's charge milled {st['premill_seconds']:g} s" if st.get("premill_seconds") else "each from rest"
    lines.append(f"({st['design_runs']} design runs of {st['seconds']:g} s ({start}), up to {st['max_replicas']} seeds a point, "
                 f"{st['design_points_short_of_precision']} of {len(j['design_points'])} points short of SEM < {st['precision']:.2g} x sd; "
                 f"dt {', '.join(f'{d:.3g}' for d in st['dt'])} s; largest energy residual {st['max_energy_residual']:.2e})")
    return "\n".join(lines)


def format_steps(j: dict[str, Any]) -> list[str]:
    """The forward selection, a step per line: what was added, the errors before and after that
    step (fitted and leave-one-speed-out), AICc and the parameters with their 95 % intervals."""
    steps = j.get("steps") or []
    if len(steps) < 2:
        return []
    lines = ["forward selection (issue 16), one effect added per step:"]
    for k, (prev, st) in enumerate(itertools.pairwise(steps), start=1):
        ps = ", ".join(f"{name} = {v['value']:.4g} ({v['ci95'][0]:.4g} .. {v['ci95'][1]:.4g})" for name, v in st["params"].items())
        lines.append(f"  step {k}: + {st['added']}: error {prev['error_pct']:.2f} -> {st['error_pct']:.2f} %, "
                     f"LOO {prev['loo_error_pct']:.2f} -> {st['loo_error_pct']:.2f} %, AICc {prev['aicc']:.2f} -> {st['aicc']:.2f}; {ps}")
        if st.get("reason"):
            lines.append(f"          {st['reason']}")
        for b in st.get("base_on_bound", []):
            lines.append(f"          {b['param']} = {b['value']:.4g} on its {b['side']} bound: {b['note']}")
    tried = steps[-1].get("next_tried") or []
    if tried:
        lines.append("  then tried on top, none added:" if not any(t.get("supported") for t in tried) else "  then tried on top:")
        for t in tried:
            if not t["tried"]:
                lines.append(f"    {t['effect']:<20} not tried: {t['why']}")
            else:
                verdict = "supported" if t["supported"] else "not supported: " + "; ".join(t["not_supported_because"])
                lines.append(f"    {t['effect']:<20} p = {t['lr_p_value']:.3g}, AICc {t['aicc']:.2f}: {verdict}")
    return lines


#: Axis labels of the observables in the step figures.
OBSERVABLE_LABEL = {
    "power_w": ("power [W]", 1.0),
    "friction_power_w": ("friction power [W]", 1.0),
    "kinetic_per_ball_j": ("KE per ball, lab [mJ]", 1e3),
    "kinetic_rel_per_ball_j": ("KE per ball rel. bowl [mJ]", 1e3),
}


def step_figures(j: dict[str, Any], data: Measured) -> dict[str, Any]:
    """The forward selection's figures (matplotlib Figures, no pyplot), from the loop's JSON:

    ``loop_steps``: a panel per step (columns) and measured observable (rows), measured against
    predicted at every speed, error bars the measurement's sd (x) and the model's (y), with the
    1:1 line; the panel title gives the step's fitted and leave-one-out errors before and after.
    ``loop_step_errors``: the mean relative error after each step, fitted and leave-one-speed-
    out (left), and the leave-one-out error at each speed after each step (right)."""
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    steps = j["steps"]
    observables = list(data.observables)
    assumed = j["settings"].get("assumed_sd_pct", 100 * ASSUMED_SD) / 100
    figs: dict[str, Any] = {}
    fig = Figure(figsize=(3.3 * len(steps) + 0.6, 3.1 * len(observables) + 0.5), dpi=110, layout="constrained")
    axes = fig.subplots(len(observables), len(steps), squeeze=False)
    for col, st in enumerate(steps):
        prev = steps[col - 1] if col else None
        for row, out in enumerate(observables):
            ax = axes[row][col]
            measured = np.asarray(data.columns[out], float)
            if out == "power_w" and data.power_sd is not None:
                sd = np.asarray(data.power_sd, float)
            else:
                sd = assumed * np.abs(measured)
            label, unit = OBSERVABLE_LABEL.get(out, (out, 1.0))
            measured, sd = unit * measured, unit * sd
            pred = unit * np.asarray(st["predicted"][out], float)
            pred_sd = unit * np.asarray(st["predicted_sd"][out], float)
            ax.errorbar(measured, pred, xerr=sd, yerr=pred_sd, fmt="o", capsize=3, color=f"C{col}")
            for s, x, y in zip(data.speeds, measured, pred):
                ax.annotate(f"{s:g}", (x, y), textcoords="offset points", xytext=(4, -10), fontsize=7)
            finite = np.concatenate([measured, pred[np.isfinite(pred)]])
            hi = 1.15 * float(np.nanmax(finite)) if len(finite) else 1.0
            ax.plot([0.0, hi], [0.0, hi], "k--", lw=0.8, label="1:1 (model = measurement)")
            ax.set(xlim=(0.0, hi), ylim=(0.0, hi), xlabel=f"measured {label}", ylabel=f"predicted {label}")
            ax.set_aspect("equal")
            ax.xaxis.set_major_locator(MaxNLocator(4))
            ax.yaxis.set_major_locator(MaxNLocator(4))
            if row == 0:
                what = "base model" if col == 0 else f"step {col}: + {st['added']}"
                errs = (f"error {st['error_pct']:.1f} %, LOO {st['loo_error_pct']:.1f} %" if prev is None else
                        f"error {prev['error_pct']:.1f} -> {st['error_pct']:.1f} %\nLOO {prev['loo_error_pct']:.1f} -> {st['loo_error_pct']:.1f} %")
                ax.set_title(f"{what}\n{errs}", fontsize=9)
            if row == 0 and col == 0:
                ax.legend(fontsize=7, loc="upper left")
    fig.suptitle("The loop, step by step: measured against predicted (labels: disc speed in r/min)", fontsize=10)
    figs["loop_steps"] = fig
    fig = Figure(figsize=(10.0, 4.0), dpi=110, layout="constrained")
    left, right = fig.subplots(1, 2)
    names = ["base" if k == 0 else f"+ {st['added']}" for k, st in enumerate(steps)]
    x = np.arange(len(steps))
    left.bar(x - 0.2, [st["error_pct"] for st in steps], 0.4, label="fitted")
    left.bar(x + 0.2, [st["loo_error_pct"] for st in steps], 0.4, label="leave-one-speed-out")
    left.set_xticks(x, names, fontsize=8)
    left.set(ylabel="mean relative error [%]", title="Error after each step (mean over speeds and observables)")
    left.legend(fontsize=8)
    for k, st in enumerate(steps):
        by_speed = st["loo_error_by_speed_pct"]
        right.plot([float(v) for v in by_speed], list(by_speed.values()), "o-", label=names[k])
    right.set(xlabel="disc speed [r/min]", ylabel="leave-one-speed-out error [%]", title="Leave-one-out error at each speed, per step")
    right.set_ylim(bottom=0.0)
    right.legend(fontsize=8)
    figs["loop_step_errors"] = fig
    return figs


def write_figures(result: LoopResult, out: str | Path) -> list[Path]:
    """Residual against speed before and after, measured against predicted, and the forward
    selection's steps (``step_figures``) (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    j = result.to_json()
    s = result.data.speeds
    measured = result.data.columns["power_w"]
    sd = result.data.power_sd if result.data.power_sd is not None else ASSUMED_SD * measured
    paths = []
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.errorbar(s, measured - np.array(j["predicted_before_w"]), yerr=sd, fmt="o-", label="before (base model)")
    after = " + ".join(e["effect"] for e in j["effects"]) or j["effect"]
    ax.errorbar(s + 3, measured - np.array(j["predicted_after_w"]), yerr=sd, fmt="s-", label=f"after ({after})")
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xlabel("disc speed [r/min]")
    ax.set_ylabel("measured - model power [W]")
    ax.legend()
    ax.set_title("Power residual against speed")
    fig.tight_layout()
    paths.append(out / "loop_residual.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.errorbar(measured, j["predicted_before_w"], xerr=sd, fmt="o", label="before")
    ax.errorbar(measured, j["predicted_after_w"], xerr=sd, fmt="s", label="after")
    lim = [0, 1.1 * max(measured.max(), max(j["predicted_before_w"]), max(j["predicted_after_w"]))]
    ax.plot(lim, lim, "k--", lw=0.8)
    ax.set_xlabel("measured power [W]")
    ax.set_ylabel("predicted power [W]")
    ax.legend()
    fig.tight_layout()
    paths.append(out / "loop_measured_vs_predicted.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)
    for name, fig in step_figures(j, result.data).items():
        paths.append(out / f"{name}.png")
        fig.savefig(paths[-1])
    return paths


# ----------------------------------------------------------------------------------------- CLI


def cmd_loop(args: argparse.Namespace) -> int:
    from .cli import config_from_args, print_json

    if args.base and args.config:
        raise ConfigError("invalid option: give --base or --config, not both")
    if args.base:
        args.config = args.base
    if args.seconds is None:
        args.seconds = DESIGN_SECONDS
    if args.premill is not None and not (math.isfinite(args.premill) and args.premill >= 0):
        raise ConfigError(f"invalid option: --premill = {args.premill}: a number of seconds >= 0")
    # Each design run takes the time step its own damping needs, unless one was asked for.
    base, seconds = config_from_args(args, resolve=False)
    if args.assumed_sd_pct is not None and not (args.assumed_sd_pct > 0 and math.isfinite(args.assumed_sd_pct)):
        raise ConfigError(f"invalid option: --assumed-sd-pct = {args.assumed_sd_pct}: a number > 0")
    if args.model_error_pct is not None and not (args.model_error_pct >= 0 and math.isfinite(args.model_error_pct)):
        raise ConfigError(f"invalid option: --model-error-pct = {args.model_error_pct}: a number >= 0")
    if args.precision is not None and not (args.precision > 0 and math.isfinite(args.precision)):
        raise ConfigError(f"invalid option: --precision = {args.precision}: a number > 0")
    if args.max_replicas is not None and args.max_replicas < 1:
        raise ConfigError(f"invalid option: --max-replicas = {args.max_replicas}: a whole number >= 1")
    if args.max_effects is not None and args.max_effects < 1:
        raise ConfigError(f"invalid option: --max-effects = {args.max_effects}: a whole number >= 1")
    data = load_measured(args.measured)
    result = run_loop(
        data,
        base,
        free=args.free or ["viscous"],
        candidates=args.candidates or EFFECT_NAMES[1:],
        seconds=seconds,
        premill_seconds=PREMILL_SECONDS if args.premill is None else args.premill,
        assumed_sd=(args.assumed_sd_pct or 100 * ASSUMED_SD) / 100,
        model_error=(100 * MODEL_ERROR if args.model_error_pct is None else args.model_error_pct) / 100,
        precision=PRECISION if args.precision is None else args.precision,
        max_replicas=MAX_REPLICAS if args.max_replicas is None else args.max_replicas,
        max_effects=2 if args.max_effects is None else args.max_effects,
        store=args.store,
        workers=args.workers,
        scheduler=args.scheduler,
        progress=not args.json,
    )
    if args.out:
        write_figures(result, args.out)
    if args.json:
        print_json(result.to_json())
    else:
        print(format_report(result))
    return 0


def add_subcommand(subparsers: Any, add_model_options: Callable[..., None]) -> None:
    """Register ``planetmill loop``."""
    p = subparsers.add_parser("loop", help="find the effect the model lacks from measured data")
    p.add_argument("--measured", metavar="FILE.csv", help="measured data (default: the paper's power)")
    p.add_argument("--base", metavar="CONFIG.toml", help="base model settings (as --config)")
    p.add_argument("--free", nargs="+", metavar="NAME", choices=list(BASE_PARAMS), help="base parameters the fit may move (default: viscous)")
    p.add_argument("--candidates", nargs="+", metavar="EFFECT", choices=list(EFFECT_NAMES[1:]), help="candidate effects (default: all)")
    p.add_argument("--assumed-sd-pct", type=float, metavar="PCT", help="measurement error where the data give none (default 3)")
    p.add_argument("--model-error-pct", type=float, metavar="PCT", help=f"model error in the likelihood, %% of each measured value (default {100 * MODEL_ERROR:g})")
    p.add_argument("--precision", type=float, metavar="F", help=f"replicate a design point until its steady SEM < F x the measurement sd (default {PRECISION:.2g})")
    p.add_argument("--max-replicas", type=int, metavar="N", help=f"at most N runs (seeds) per design point (default {MAX_REPLICAS})")
    p.add_argument("--max-effects", type=int, metavar="N", help="accept at most N effects by forward selection (default 2)")
    p.add_argument("--store", metavar="FILE", help="results store (SQLite) to reuse runs")
    p.add_argument("--workers", type=int, metavar="N", help="worker processes (default: all cores)")
    p.add_argument("--scheduler", metavar="ADDR", help="Dask scheduler address")
    p.add_argument("--out", metavar="DIR", help="write the figures here")
    p.add_argument("--premill", type=float, metavar="S",
                   help=f"each design run continues the base model's charge milled this long at its speed [s] "
                        f"(default {PREMILL_SECONDS:g}; 0: start from rest)")
    add_model_options(p, speed=False, seconds=False)
    model = next(g for g in p._action_groups if g.title == "model options")
    model.add_argument("--seconds", type=float, metavar="S",
                       help=f"milled time of each design run [s], after its premilled start (default {DESIGN_SECONDS:g})")
    p.set_defaults(func=cmd_loop)
