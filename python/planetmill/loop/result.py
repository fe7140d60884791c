"""What the loop found, as the ``planetmill loop --json`` object."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ..measured import Measured
from .effects import EFFECTS
from .selection import Candidate, _speed_key, params_dict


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
    #: An effect that passed the rules but was not accepted, because a plausible rival they did
    #: not support predicts the left-out speeds better (issue 25), or None.
    withheld: dict[str, Any] | None = None
    #: The base and the final model run at their fits at every measured speed (``direct``), or None.
    direct_runs: dict[str, Any] | None = None
    #: Steps whose direct verdict stayed undecided at the seeds allowed, never taken
    #: (``selection.pending_step``): the effect, which way it leans and the seeds that would decide it.
    pending: list[dict[str, Any]] = field(default_factory=list)
    #: The base model's rival forms (``effects.model_forms``), scored as candidates, never accepted.
    model_forms: list[Candidate] = field(default_factory=list)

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
            "model_forms": [_form_row(c, self.base) for c in self.model_forms],
            "best_unsupported": None if best is None else {"effect": best.effect, "why": best.why_not, "notes": best.notes},
            "indistinguishable": self.indistinguishable,
            "bounds_hit": self.bounds_hit,
            "base_on_bound": self.base_on_bound,
            "still_missing": self.still_missing,
            "withheld": self.withheld,
            "direct_runs": self.direct_runs,
            "pending": self.pending,
            "unresolved_before": self.base.fit.unresolved,
            "unresolved_after": after.fit.unresolved,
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
    own = set(EFFECTS[effect].param_names)
    return {k: v for k, v in all_params.items() if k in own}


def _form_row(cand: Candidate, base: Candidate) -> dict[str, Any]:
    """A model form's row: a candidate's, its settings, and whether it predicts the left-out
    speeds better than the base model by more than its own standard error."""
    assert cand.model is not None
    return {**cand.row(), "settings": dict(cand.model.family.form),
            "loo_better_than_base": bool(base.loo.mean() - cand.loo.mean() > cand.loo_se)}
