"""The design: the runs behind each model family's surfaces (factorial designs, joint designs of
several effects, ranges that grow), each run a stored sweep from a premilled start, replicated
until its steady error meets its target."""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..config import MillConfig
from ..measured import Measured
from ..simulate import MAY_DIFFER_FROM_MILLED, MilledStart
from ..steady import samples, steady_observables
from .defaults import BLOCK_LEVELS, EMULATOR, MAX_REPLICAS, SURFACE_FLOOR
from .effects import BASE_PARAMS, EFFECTS, KERNEL_EFFECTS, LOSS_EFFECTS, ModelForm, Param
from .emulators import Emulator, EmulatorStack, fitted
from .error_model import _sigma
from .memo import Memo, freeze
from .observables import DIAGNOSTICS, SINK_SERIES, STEADY_OF, SUMMARY_OF, SUMMARY_STEADY
from .surfaces import Surface, SurfaceStack

if TYPE_CHECKING:
    from .selection import Candidate


#: ``run_observables`` of runs whose summary lacks them, by the run's series and ball count.
OBSERVED = Memo(4096)


def run_observables(rec: Any) -> dict[str, Any]:
    """Steady outputs of one stored run: {output: (mean, sem)} plus the start [s] and the
    effective sample size of its power.

    A run's summary already holds its steady estimates, made by ``steady.steady_observables``
    from the same series when the run was made (a stored series is the run's, bit for bit, and
    the store's key names the code that summarised it): they are read from there, and only the
    sink rates are read from the series; detecting the start again (~400 statistical
    inefficiencies a run) gave the same numbers. A record without them is computed afresh."""
    summary = getattr(rec, "summary", None) or {}
    keys = [k for pair in SUMMARY_STEADY.values() for k in pair] + ["steady_start_s", "power_steady_ess"]
    if not all(k in summary for k in keys) or "time" not in rec.series:
        return dict(OBSERVED.get((freeze(dict(rec.series)), int(rec.config.n_balls)), lambda: _run_observables(rec)))
    out: dict[str, Any] = {name: (float(summary[m]), float(summary[e])) for name, (m, e) in SUMMARY_STEADY.items()}
    mean, sem = out["power_w"]
    start_s = float(summary["steady_start_s"])
    t = np.asarray(rec.series["time"], dtype=float)
    # The start's index, as steady_mean set start_s = index x the median sample interval.
    start = round(start_s / float(np.median(np.diff(t)))) if math.isfinite(start_s) and len(t) >= 3 else 0
    _sink_rates(rec, out, start, mean, sem)
    out["start_s"] = start_s
    out["ess"] = float(summary["power_steady_ess"])
    return out


def _sink_rates(rec: Any, out: dict[str, Any], start: int, mean: float, sem: float) -> None:
    """The diagnostic sinks' steady rates from the power's start, their error the power's relative one."""
    for name, keys in SINK_SERIES.items():
        rates = sum(samples(rec.series, key, "rate", 1)[0] for key in keys)
        if isinstance(rates, np.ndarray) and len(rates) > start and math.isfinite(mean):
            value = float(np.mean(rates[start:]))
            out[name] = (value, abs(value) * sem / mean if mean else math.nan)
        else:
            out[name] = (math.nan, math.nan)


def _run_observables(rec: Any) -> dict[str, Any]:
    est = steady_observables(rec.series, rec.config.n_balls)
    out: dict[str, Any] = {name: (est[k].mean, est[k].sem) for name, k in STEADY_OF.items()}
    p = est["power"]
    _sink_rates(rec, out, p.start, p.mean, p.sem)
    out["start_s"] = p.start_s
    out["ess"] = p.ess
    return out


#: Whether the design runs of a family at a speed share one time step when the user left ``dt``
#: unset (``shared_design_step``; issue 23). Off: measured, the extra steps of the points that
#: would run at a larger step cost more than the lanes gain (the loop 1.31x slower on the fast
#: loop test's data with the premilled start, benches/loop_shared_step.py, docs/performance.md).
#: Kept to measure again when the step rule changes (the time-step study); not a user setting.
SHARED_STEP = False


def shared_design_step(configs: Iterable[MillConfig]) -> float:
    """The one time step [s] that design runs differing only in their parameters (damping,
    friction, drag, ...) share when the user left ``dt`` unset: the smallest of their own
    recommended steps (``MillConfig.step_s``: the core's ``recommended_dt``, which falls with the
    dashpots' damping ratio), i.e. the step of the point that needs the smallest one, usually the
    most damped. No run then steps above its own recommended (stable, accurate) step, and all
    share one lane shape (``sweep._lane_key``), so a sweep worker steps them together."""
    return min(cfg.step_s for cfg in configs)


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


@dataclass
class Family:
    """A model family: the base parameters plus an effect's kernel parameters, with a response
    surface per speed and model output, fitted to its design points."""

    effect: str
    params: list[Param]
    surfaces: dict[tuple[float, str], Any] = field(default_factory=dict)
    points: list[DesignPoint] = field(default_factory=list)
    extensions: list[dict[str, Any]] = field(default_factory=list)
    base: MillConfig | None = None
    #: A joint family of several kernel effects (issue 16): per parameter index, the levels it
    #: takes in the block of points where every effect acts (the others take all their levels
    #: but 'off'). None: a single family, a full factorial.
    block: dict[int, tuple[float, ...]] | None = None
    #: ``stack``'s cache: the surfaces of a list of (speed, output) keys as one SurfaceStack.
    _stacks: dict[tuple[tuple[float, str], ...], Any] = field(default_factory=dict, repr=False, compare=False)
    #: 'gp': Gaussian-process emulators of the mean response (``emulators``, the default);
    #: 'polynomial': the weighted polynomial surfaces of issue 12 (``surfaces``).
    emulator: str = EMULATOR
    #: ``step``'s cache: per (base config, speed), the family's shared step [s].
    _steps: dict[tuple[MillConfig, float], float] = field(default_factory=dict, repr=False, compare=False)
    #: A model form's settings (``effects.ModelForm``): every config of the family is the base's
    #: with these changed first. Empty for the base model and every effect.
    form: tuple[tuple[str, Any], ...] = ()

    @property
    def kernel_effects(self) -> tuple[str, ...]:
        """The kernel effects this family's design varies ('a+b' for a joint family)."""
        return tuple(e for e in self.effect.split("+") if e in KERNEL_EFFECTS)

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

    def _own_config(self, base: MillConfig, speed: float, values: Sequence[float] | np.ndarray) -> MillConfig:
        cfg = base.with_(speed_rpm=float(speed), **dict(self.form))
        for p, v in zip(self.params, values):
            cfg = p.apply(cfg, v)
        return cfg

    def step(self, base: MillConfig, speed: float) -> float:
        """The time step [s] the family's runs at ``speed`` share when ``base.dt`` is unset:
        ``shared_design_step`` over its design points at that speed, as the design stood when
        the family first made a config (a range extension keeps it: a new point past the old
        box runs at the smaller of this and its own recommended step)."""
        key = (base, float(speed))
        if key not in self._steps:
            self._steps[key] = shared_design_step(self._own_config(base, speed, v) for v in self.design())
        return self._steps[key]

    def config(self, base: MillConfig, speed: float, values: Sequence[float] | np.ndarray) -> MillConfig:
        """The config of the point ``values`` at ``speed``: ``base`` with the family's parameters
        set. With ``dt`` unset in ``base`` (and ``SHARED_STEP``), every point of the family at
        one speed runs at its shared ``step`` (never above the point's own recommended step),
        so that points differing only in damping share lanes; a ``dt`` the user set is kept."""
        cfg = self._own_config(base, speed, values)
        if SHARED_STEP and base.dt is None:
            cfg = cfg.with_(dt=min(self.step(base, speed), cfg.step_s))
        return cfg

    @property
    def records(self) -> list[Any]:
        return [r for pt in self.points for r in pt.records]

    def stack(self, keys: Sequence[tuple[float, str]]) -> SurfaceStack | EmulatorStack:
        """The surfaces of ``keys`` (speed, output) as one ``SurfaceStack`` or
        ``EmulatorStack``, made again only when a surface has been refitted since (a range
        extension)."""
        surfaces = tuple(self.surfaces[k] for k in keys)
        stack = self._stacks.get(tuple(keys))
        if stack is None or any(a is not b for a, b in zip(stack.surfaces, surfaces)):
            make = EmulatorStack if isinstance(surfaces[0], Emulator) else SurfaceStack
            stack = self._stacks[tuple(keys)] = make(surfaces)  # type: ignore[arg-type]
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
                if self.emulator == "polynomial":
                    self.surfaces[(s, out)] = Surface(x, y, sd, degrees)
                else:
                    self.surfaces[(s, out)] = fitted(x, y, sd)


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
    from ..sweep import run_sweep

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
    emulator: str = EMULATOR,
    forms: Sequence[ModelForm] = (),
    form_replicas: int = 1,
) -> dict[str, Family]:
    """Run every design point of every family (stored sweeps, replicated to precision) and fit
    the surfaces. A loss effect's family (the drive train) reuses the base family's surfaces.
    Each model form of ``forms`` is a family of the base parameters under its settings, keyed
    by its name, its points replicated up to ``form_replicas`` runs (it guards a verdict, it
    does not make one: ``selection.first_step``)."""
    base_params = [BASE_PARAMS[name] for name in free]
    families = {"none": Family("none", list(base_params), base=base, emulator=emulator)}
    for effect in candidates:
        if effect in KERNEL_EFFECTS:
            families[effect] = Family(effect, base_params + list(KERNEL_EFFECTS[effect]), base=base, emulator=emulator)
    for form in forms:
        families[form.name] = Family(form.name, list(base_params), base=base, emulator=emulator, form=form.settings)
    targets = targets or {float(s): {} for s in speeds}
    for fam in families.values():
        fam.points = [DesignPoint(float(s), values, [fam.config(base, s, values)]) for values in fam.design() for s in speeds]
    sweep_kw = {"store": store, "workers": workers, "scheduler": scheduler, "progress": progress, "premill": (base, premill_seconds)}
    # One sweep for every first run, then the replicas: the forms' up to their own count.
    form_names = {form.name for form in forms}
    everything = [pt for f in families.values() for pt in f.points]
    _run_points(everything, seconds, sweep_kw, "loop design")
    bring_to_precision([pt for name, f in families.items() if name not in form_names for pt in f.points], targets, seconds,
                       max_replicas, sweep_kw)
    bring_to_precision([pt for name, f in families.items() if name in form_names for pt in f.points], targets, seconds,
                       min(form_replicas, max_replicas), sweep_kw, desc="loop design (model forms)")
    for fam in families.values():
        fam.fit_surfaces(speeds)
    for effect in candidates:
        if effect in LOSS_EFFECTS:
            families[effect] = Family(effect, list(base_params), families["none"].surfaces, families["none"].points,
                                      emulator=emulator)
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


def refine_at_fits(
    fits: Sequence[tuple[Family, tuple[float, ...]]],
    base: MillConfig,
    speeds: Sequence[float],
    seconds: float,
    targets: dict[float, dict[str, float]],
    max_replicas: int,
    sweep_kw: dict[str, Any],
) -> int:
    """A wave of runs where the fits land (issue 25, item 2): for each (family, parameter values)
    of ``fits``, a design point at those values at every speed (unless the family has one
    there), replicated to precision as design points are, and the family's surfaces refitted.
    The emulators then know the response where the likelihood reads it, instead of between
    grid levels. Returns the number of new points."""
    new_by_family: dict[int, tuple[Family, list[DesignPoint]]] = {}
    for fam, values in fits:
        have = {(pt.speed, pt.values) for pt in fam.points}
        _, new = new_by_family.setdefault(id(fam), (fam, []))
        have |= {(pt.speed, pt.values) for pt in new}
        for s in speeds:
            if (float(s), values) not in have:
                new.append(DesignPoint(float(s), values, [fam.config(base, s, values)]))
    todo = [pt for _, pts in new_by_family.values() for pt in pts]
    if not todo:
        return 0
    bring_to_precision(todo, targets, seconds, max_replicas, sweep_kw, desc="loop wave: runs at the fits")
    for fam, pts in new_by_family.values():
        if pts:
            fam.points.extend(pts)
            fam.fit_surfaces(speeds)
    return len(todo)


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
    design (an effect whose 'off' is tied to the base parameters, not a design level: the
    liner; ``Effect.no_joint_design``).

    Design: the faces (each effect alone, the others 'off') are the single families' designs,
    whose points are reused as they are; the new runs are one block where every effect acts:
    the base parameters and the accepted effects' parameters at the two design levels around
    their fit in ``current``, the new effect at its levels but 'off' (at most the
    ``BLOCK_LEVELS`` nearest its fit in its own family, ``hint``, where its range grew). With one
    base parameter and one accepted effect that is 2 x 2 x min(levels - 1, 3) points per speed."""
    assert current.model is not None
    have = [e for e in current.fit.effects if e in KERNEL_EFFECTS]
    if effect in have or any(EFFECTS[e].no_joint_design for e in [*have, effect]):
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
    fam = Family(name, list(cur.params) + new_params, base=base, block=block, emulator=cur.emulator)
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
