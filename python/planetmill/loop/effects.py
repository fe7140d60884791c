"""The effect catalogue: the base model's free parameters and every candidate effect the loop
can add, each one entry of ``EFFECTS`` (its parameters with their design levels, 'off' values,
physical and plausible ranges, the residual signature it leaves, and whether it can share a
joint design with another effect). A new effect is one more entry; the rest of the loop reads
only this registry."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..config import MillConfig
from ..impacts import with_restitution


@dataclass(frozen=True)
class Param:
    """A fitted parameter: its design levels and bounds, how it sets a config, its physical
    range (the design may grow up to it), the range where its physical reading holds
    (``plausible``; outside it the fit is a catch-all), and its 'off' value (None: none).

    An 'off' that is not a number but the base model's own value (the liner: the balls'
    friction and damping) is ``off_tied``: the first of these free base parameters the family
    has, else the base config's field ``off_field``."""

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
    off_tied: tuple[str, ...] = ()
    off_field: str | None = None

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
    # Every impact's restitution, as EDEM users calibrate it: the dashpots' beta(e) under the
    # linear law, the materials' e under Hertz–Mindlin (planetmill.impacts.with_restitution).
    "restitution": Param("restitution", (0.1, 0.3, 0.6, 0.9), (0.1, 0.9), "", with_restitution, (0.01, 1.0)),
}

#: Drive-train loss terms, P_loss = c0 + c1 n + c3 n^3 (n in r/min), added to the balls' power:
#: name -> power of the speed.
DRIVE_TERMS = {"c0_w": 0, "c1_w_per_rpm": 1, "c3_w_per_rpm3": 3}
DRIVE_UNITS = {"c0_w": "W", "c1_w_per_rpm": "W/(r/min)", "c3_w_per_rpm3": "W/(r/min)^3"}
#: Bound of a drive-train term, in W at the reference speed (no physical upper limit; a loss
#: above the measured power is flagged as implausible).
DRIVE_BOUND_W = 1.0e4


@dataclass(frozen=True)
class Effect:
    """A candidate effect: either kernel parameters (``params``: the design varies them, each
    family gets its own runs) or a loss added to the motor power outside the balls
    (``loss_terms``: fitted on the base family's surfaces, no runs of its own).
    ``signature``: what it leaves untouched or changes, for naming a telling measurement when
    the surfaces predict no difference in the observables the model has."""

    name: str
    signature: str
    params: tuple[Param, ...] = ()
    loss_terms: tuple[str, ...] = ()

    @property
    def in_kernel(self) -> bool:
        return bool(self.params)

    @property
    def param_names(self) -> tuple[str, ...]:
        """Its parameters' names in a fit: kernel parameters or loss terms."""
        return tuple(p.name for p in self.params) + self.loss_terms

    @property
    def no_joint_design(self) -> str | None:
        """Why the effect cannot share a joint design with another kernel effect (the joint
        design's faces hold each effect at an 'off' design level), or None where it can."""
        if self.in_kernel and any(p.off is None for p in self.params):
            return f"the {self.name}'s 'off' is tied to the base parameters: it has no joint design with another kernel effect"
        return None


EFFECTS: dict[str, Effect] = {e.name: e for e in (
    Effect("drive_train", "changes only the motor's power, nothing the balls do", loss_terms=tuple(DRIVE_TERMS)),
    # mu_r is a lever arm over the contact's reduced radius: well below 1 for any sphere.
    Effect("rolling_resistance", "slows ball spin relative to the bowl; its sink grows with the normal forces", (
        Param("rolling_friction", (0.0, 0.05, 0.1), (0.0, 0.1), "", _set("rolling_friction"), (0.0, 0.5), (0.0, 0.3), 0.0,
              "rolling resistance of the balls (CDT)"),
    )),
    # 'Off' for the liner is the balls' own friction and damping: inside the range.
    Effect("liner", "acts only at ball-wall contacts", (
        Param("liner_friction", (0.3, 0.6), (0.3, 0.6), "", _set("liner_friction"), (0.0, 1.0), (0.05, 1.0), None, "ball-wall friction",
              off_tied=("friction",), off_field="wall_friction"),
        Param("liner_viscous", (0.1, 0.8), (0.1, 0.8), "", _set("liner_viscous"), (0.0, 1.0), (0.0, 1.0), None, "ball-wall damping ratio",
              off_tied=("viscous", "viscous_normal"), off_field="viscous_normal"),
    )),
    # Air: C_d ~ 0.5 for a sphere (0.1-2 over any Reynolds number this mill has); the design goes
    # far beyond, so the candidate stands for any drag quadratic in the speed relative to the bowl,
    # and a fit outside 'plausible' is reported as such a catch-all, not as air drag.
    Effect("air_drag", "a sink growing as the cube of the speed relative to the bowl", (
        Param("air_drag_cd", (0.0, 800.0, 1600.0), (0.0, 1600.0), "", _set("air_drag_cd"), (0.0, 12800.0), (0.0, 2.0), 0.0,
              "air drag (C_d of a sphere in air 0.1-2)"),
    )),
    # A drag linear in the speed relative to the bowl: no medium in a dry mill gives more than a
    # few 1/s; the range stands for any such sink.
    Effect("charge_damping", "a sink growing as the square of the speed relative to the bowl", (
        Param("charge_damping", (0.0, 25.0, 50.0, 100.0), (0.0, 100.0), "1/s", _set("charge_damping"), (0.0, 1000.0), None, 0.0,
              "linear drag of the charge relative to the bowl", axis=10.0),
    )),
)}

#: 'none' (the base model) and every candidate, in the order the loop reports them.
EFFECT_NAMES = ("none", *EFFECTS)
#: The kernel effects' parameters, by effect.
KERNEL_EFFECTS = {e.name: e.params for e in EFFECTS.values() if e.in_kernel}
#: The effects that are a loss on the motor power, fitted on the base family's surfaces.
LOSS_EFFECTS = tuple(e.name for e in EFFECTS.values() if e.loss_terms)
SIGNATURES = {e.name: e.signature for e in EFFECTS.values()}
#: The effect whose loss terms (``DRIVE_TERMS``) a ``Model`` adds to the power.
DRIVE_TRAIN = EFFECTS["drive_train"]


@dataclass(frozen=True)
class ModelForm:
    """A rival form of the base model itself (issue 25: a real mill is never exactly the
    model): the base model's free parameters under other settings, here another dashpot law.
    It adds no parameter, so no test can accept it; it stands beside the candidates as the
    answer 'the model's own form differs'. An effect whose leave-one-speed-out error is worse
    than a model form's is not accepted (``selection.first_step``'s rival rule): the data then
    cannot tell the effect from a base model built another way."""

    name: str
    settings: tuple[tuple[str, Any], ...]
    reading: str


#: PFC's dashpot modes (docs/model.md §4): the damping laws a PFC user chooses among, each a config change.
DASHPOT_LAWS = {
    0: "full dashpots",
    1: "no tensile normal force",
    2: "no shear dashpot while sliding",
    3: "no tensile normal force and no shear dashpot while sliding",
}


def model_forms(base: MillConfig) -> tuple[ModelForm, ...]:
    """The base model's rival forms: the same mill under each dashpot mode but its own."""
    return tuple(ModelForm(f"dashpot_mode_{m}", (("dashpot_mode", m),), f"the base model with dashpot mode {m} ({law})")
                 for m, law in DASHPOT_LAWS.items() if m != base.dashpot_mode)
