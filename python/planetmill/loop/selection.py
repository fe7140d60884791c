"""Selection: each candidate scored, judged against its reference by the acceptance rules, the
residual's signature, and forward selection of one effect after another (issue 16)."""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import stats
from scipy.optimize import brentq

from ..measured import Measured
from .bootstrap import bootstrap_lr_p
from .defaults import ALPHA, ON_BOUND
from .design import Family
from .effects import DRIVE_TERMS, DRIVE_TRAIN, EFFECTS, KERNEL_EFFECTS, LOSS_EFFECTS, SIGNATURES
from .error_model import DEFAULT_ERRORS, Errors, _sigma
from .fits import Fit, Model, fit_model, loo_errors, relative_errors
from .observables import SUMMARY_OF


@dataclass
class Candidate:
    """A scored candidate and the verdict on it."""

    fit: Fit
    errors: np.ndarray
    loo: np.ndarray
    model: Model | None = None
    lr: float = math.nan
    lr_p_value: float = math.nan
    #: The reference chi^2 the likelihood ratio is taken from (``judge``).
    reference_chi2: float = math.nan
    #: Parametric-bootstrap p-value of the likelihood ratio (NaN: not drawn, another rule failed).
    lr_bootstrap_p_value: float = math.nan
    bootstrap_draws: int = 0
    supported: bool = False
    why_not: list[str] = field(default_factory=list)
    plausible: bool = True
    notes: list[str] = field(default_factory=list)
    #: The nested model a forward step's direct runs are compared with: the same family's
    #: surfaces with the new effect 'off' (None: the model the step starts from).
    nested: Candidate | None = None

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
            "lr_bootstrap_p_value": self.lr_bootstrap_p_value,
            "bootstrap_draws": self.bootstrap_draws,
            "reference_chi2": self.reference_chi2,
            "unresolved": self.fit.unresolved,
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


def score(model: Model, data: Measured, err: Errors, profile: bool = True) -> Candidate:
    """Fit ``model`` (with profile-likelihood intervals unless ``profile`` is False: they do
    not enter any rule) and its leave-one-speed-out errors."""
    fit = fit_model(model, data, err, profile=profile)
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


def chi_bar_square_critical(alpha: float, boundary: int, interior: int = 0) -> float:
    """The likelihood ratio at which ``chi_bar_square_sf`` is ``alpha``: the test's critical
    value (2.71 for one parameter on a bound at 5 %, 3.84 for one inside); 0 with no parameter."""
    if boundary + interior == 0:
        return 0.0
    hi = 1.0
    while chi_bar_square_sf(hi, boundary, interior) > alpha:
        hi *= 2
    return float(brentq(lambda x: chi_bar_square_sf(x, boundary, interior) - alpha, 0.0, hi, xtol=1e-10))


def new_parameter_counts(cand: Candidate, ref: Candidate) -> tuple[int, int]:
    """How many of ``cand``'s parameters that ``ref`` lacks have their 'off' value on the edge
    of their physical range (drive-train terms, and kernel effects whose 'off' is the bottom of
    their range), and how many have it inside: the chi-bar-square reference of the likelihood
    ratio of ``cand`` against ``ref`` mixes over the first, not the second."""
    model = cand.model
    assert model is not None
    by_name = {p.name: p for p in model.family.params}
    new = [name for name in cand.fit.names if name not in ref.fit.names]

    def off_on_bound(name: str) -> bool:
        param = by_name.get(name)
        return param is None or (param.off is not None and param.off <= param.physical[0])

    boundary = sum(1 for name in new if off_on_bound(name))
    return boundary, len(new) - boundary


def judge(cand: Candidate, ref: Candidate, data: Measured, err: Errors = DEFAULT_ERRORS, off: Candidate | None = None,
          bootstrap: bool = True) -> None:
    """The acceptance rules (issues 12 and 25) against the reference model ``ref`` (the base
    model at its own best fit, or the model of the effects accepted so far), and the physical
    reading of the fit.

    One footing (issue 25, item 4): every candidate is scored with the same error model
    against the same reference. Where the candidate's own family has an 'off' model (``off``:
    the same surfaces with the effect held off), the reference chi^2 is the lower of the two,
    so neither a poor 'off' face of the family (which would make any effect look good) nor a
    lucky one (its surface noise) moves the verdict. The rules: (a) the likelihood ratio
    rejects 'off' at ``ALPHA`` with the boundary-valid chi-bar-square reference; (b) it does
    so also against its parametric bootstrap under the fitted reference (``bootstrap_lr_p``;
    this replaces issue 12's AICc margin, which forbids any second parameter at n = 4), and
    (c) the leave-one-speed-out error is lower than the reference's by more than its standard
    error."""
    model = cand.model
    assert model is not None
    by_name = {p.name: p for p in model.family.params}
    new = [(i, name) for i, name in enumerate(cand.fit.names) if name not in ref.fit.names]
    boundary, interior = new_parameter_counts(cand, ref)
    refs = [ref] + ([off] if off is not None and off is not ref else [])
    cand.reference_chi2 = min(r.fit.chi2 for r in refs)
    cand.lr = max(0.0, cand.reference_chi2 - cand.fit.chi2)
    cand.lr_p_value = chi_bar_square_sf(cand.lr, boundary, interior)
    why = []
    if cand.fit.n <= cand.fit.k:
        # With no residual degree of freedom the fit passes through every point: nothing is tested.
        why.append(f"it cannot be scored with {len(data.speeds)} speeds ({cand.fit.n} measured values): its "
                   f"{cand.fit.k} parameters need at least {cand.fit.k + 1}")
    if not cand.lr_p_value < ALPHA:
        why.append(f"its parameters do not exclude 'off' at 95 % (likelihood ratio {cand.lr:.2f}, p = {cand.lr_p_value:.3f})")
    gain = float(ref.loo.mean() - cand.loo.mean())
    if not gain > cand.loo_se:
        why.append(f"leave-one-out error {100 * cand.loo.mean():.2f} % is not lower than {100 * ref.loo.mean():.2f} % "
                   f"by more than its standard error {100 * cand.loo_se:.2f} %")
    if not why and bootstrap and all(r.model is not None for r in refs):
        boot = bootstrap_lr_p(cand.lr, ref.fit, [(r.model, r.fit) for r in refs if r.model is not None], (model, cand.fit),
                              data, err, alpha=ALPHA, seed=len(data.speeds) + 7 * len(cand.fit.names))
        cand.lr_bootstrap_p_value, cand.bootstrap_draws = boot["p_value"], boot["draws"]
        if not cand.lr_bootstrap_p_value < ALPHA:
            why.append(f"its likelihood ratio {cand.lr:.2f} is not beyond what the fitted reference gives by chance "
                       f"(parametric bootstrap, p = {cand.lr_bootstrap_p_value:.3f} from {boot['draws']} draws)")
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
            edge = next((b for b in p.physical if abs(v - b) <= 1e-9 * max(1.0, p.physical[1] - p.physical[0])), None)
            if edge is not None:  # pinned at the end of what is allowed: no value to read as anything
                notes.append(f"{p.name} = {edge:g} (on its bound) is outside the range of {p.reading} "
                             f"({p.plausible[0]:g}..{p.plausible[1]:g})")
            else:
                notes.append(f"{p.name} = {v:.4g} is outside the range of {p.reading} ({p.plausible[0]:g}..{p.plausible[1]:g}): "
                             "read it as a catch-all absorbing model error, not as that effect")
    if model.drive_terms:
        loss = np.array([model.loss(cand.fit.x, float(s)) for s in data.speeds])
        if np.any(loss >= data.columns["power_w"]):
            cand.plausible = False
            notes.append("the drive-train loss exceeds the measured power: not a loss")
    cand.notes = notes


def signature(base: Candidate, data: Measured, err: Errors = DEFAULT_ERRORS) -> dict[str, Any]:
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
        # A sink the fit switched off (V = 0: viscous_power_w ~ 1e-10 W) tracks nothing.
        negligible = term.endswith("_power_w") and term != "power_w" and (
            np.max(np.abs(model_term)) <= 1e-3 * np.max(np.abs(base.fit.predicted["power_w"])))
        if np.all(np.isfinite(model_term)) and not negligible and np.std(model_term) > 0 and np.std(resid) > 0 and len(resid) > 2:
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


def _drive_best(family: Family, data: Measured, err: Errors, k_base: int, like: Model | None = None,
                profile: bool = True) -> Candidate | None:
    """The drive-train loss (the subset of terms with the lowest AICc) on top of ``family``, or
    on top of the model ``like`` (its pins and effects kept, the loss added last)."""
    n = len(data.speeds) * len(data.observables)

    def model(terms: tuple[str, ...]) -> Model:
        if like is None:
            return Model(family, terms)
        return Model(family, terms, like.pinned, order=[*like.effects, DRIVE_TRAIN.name], tied=like.tied_names)

    options = [score(model(terms), data, err, profile) for terms in _drive_subsets(n, k_base)]
    options = [o for o in options if math.isfinite(o.fit.aicc)]
    return min(options, key=lambda o: o.fit.aicc) if options else None


def _reference(cand: Candidate, data: Measured, err: Errors) -> Candidate | None:
    """The candidate's own family with the effect held 'off' (the nested model on the same
    surfaces), scored; None where the family has no 'off' (a loss: its 'off' is the base)."""
    off = cand.model.off() if cand.model is not None else None
    return score(off, data, err) if off is not None else None


def _better_loo_rival(chosen: Candidate, cands: Sequence[Candidate]) -> Candidate | None:
    """The plausible candidate the rules did not support whose leave-one-speed-out error is
    lower than ``chosen``'s (the lowest such), or None. A model form (``is_form``) is never
    supported: it is such a rival whenever it predicts the left-out speeds better."""
    better = [c for c in cands if c is not chosen and not c.supported and c.plausible and c.loo.mean() < chosen.loo.mean()]
    return min(better, key=lambda c: float(c.loo.mean())) if better else None


def is_form(cand: Candidate) -> bool:
    """Whether ``cand`` is a model form of the base (``effects.ModelForm``), not an effect."""
    return cand.model is not None and bool(cand.model.family.form)


def score_form(family: Family, data: Measured, err: Errors, reading: str) -> Candidate:
    """A model form scored on the footing of every candidate (``score``), marked as never
    supported: it adds no parameter for a test to accept, it only stands as a rival."""
    cand = score(Model(family, order=[family.effect]), data, err, profile=False)
    cand.why_not = [f"a model form, not an effect ({reading}): no parameter tests it; it is a rival to every effect"]
    return cand


def _rival_words(rival: Candidate) -> str:
    if is_form(rival):
        assert rival.model is not None
        settings = ", ".join(f"{k} = {v}" for k, v in rival.model.family.form)
        return f"the base model itself under {settings} ({rival.effect}), a form of the model no parameter tests"
    return f"{rival.effect}, which they do not support"


def _supported_in_order(cands: Sequence[Candidate]) -> list[Candidate]:
    """The supported candidates, physically plausible ones first, each group by AICc."""
    return sorted((c for c in cands if c.supported), key=lambda c: (not c.plausible, c.fit.aicc))


def _choose(cands: Sequence[Candidate]) -> Candidate | None:
    """The supported candidate with the lowest AICc, physically plausible ones first."""
    ok = _supported_in_order(cands)
    return ok[0] if ok else None


@dataclass
class FirstStep:
    """The outcome of ``first_step``."""

    chosen: Candidate | None
    #: Supported on the emulators, refuted on direct runs, in the order tried.
    refuted: list[Candidate]
    #: Why no effect was accepted although the emulators supported one (None: nothing withheld).
    withheld: dict[str, Any] | None
    #: The direct runs' test of each candidate tried (``confirm``'s rows).
    steps: list[dict[str, Any]]
    #: (candidate, rival) where a rival with the better leave-one-out error stopped the step.
    rival: tuple[Candidate, Candidate] | None = None
    #: The candidates whose direct verdict stayed undecided at the seeds allowed (``pending_step``).
    pending: list[dict[str, Any]] = field(default_factory=list)


def first_step(
    ordered: Sequence[Candidate],
    scorable: Sequence[Candidate],
    confirm: Callable[[Candidate], dict[str, Any]] | None,
) -> FirstStep:
    """The first effect of the selection: the emulators' supported candidates ``ordered`` as
    the rules rank them, each put to the simulator (``confirm``: its direct runs' test against
    the base, a row with ``confirmed``, ``lr_statistic`` and ``lr_p_value``; None: the
    emulators decide) until one holds there.

    A candidate the direct runs refute is the emulators' error, not the data's answer (issue
    25: on another code's null data every kernel family 'fitted better' on 0.15 s single-seed
    emulators, and no better on direct runs), so it loses its support and the next is tried.
    Before each is tried, a plausible candidate the rules did not support that predicts the
    left-out speeds better stops the step (the data cannot tell the two apart); a refuted
    candidate is never that rival. An effect is named only at a magnitude its physics allows:
    a catch-all (implausible fit) is tried only where no plausible candidate is supported, as
    ``_choose`` has it, never as the fallback for refuted plausible ones. A candidate whose
    direct verdict stays undecided at the seeds allowed is neither taken nor refuted: it is
    listed as pending (``pending_step``) and the next is tried."""
    refuted: list[Candidate] = []
    steps: list[dict[str, Any]] = []
    pending: list[dict[str, Any]] = []
    to_try = [c for c in ordered if c.plausible] or list(ordered[:1])
    for c in ordered:
        if all(c is not t for t in to_try) and not c.why_not:
            c.why_not = [(f"{c.effect} passes the rules on the emulators, but its fit is a catch-all (outside its physics' range), "
                          "tried only where no plausible candidate is supported")]
    for cand in to_try:
        rival = _better_loo_rival(cand, [c for c in scorable if all(c is not r for r in refuted)])
        if rival is not None:
            why = (f"{cand.effect} passes the rules but its leave-one-out error {100 * float(cand.loo.mean()):.2f} % is worse "
                   f"than that of {_rival_words(rival)} ({100 * float(rival.loo.mean()):.2f} %): "
                   "the data cannot tell the two apart")
            withheld: dict[str, Any] = {"effect": cand.effect, "rival": rival.effect, "rival_is_model_form": is_form(rival),
                        "loo_error_pct": 100 * float(cand.loo.mean()),
                        "rival_loo_error_pct": 100 * float(rival.loo.mean()), "why": why,
                        "refuted": [c.effect for c in refuted]}
            return FirstStep(None, refuted, withheld, steps, (cand, rival), pending=pending)
        if confirm is None:
            return FirstStep(cand, refuted, None, steps)
        step = confirm(cand)
        steps.append(step)
        if not step.get("decided", True):
            # Undecided: the simulator's own noise could put the ratio on either side of the
            # critical value, so the step is neither taken nor refuted (its support stands) and
            # the next candidate is tried; the answer names it with the seeds that would decide it.
            pending.append(pending_step(cand.effect, [], step))
            cand.why_not = [pending[-1]["why"]]
            continue
        if step["confirmed"]:
            return FirstStep(cand, refuted, None, steps, pending=pending)
        cand.supported = False
        cand.why_not = [(f"{cand.effect} passes the rules on the emulators, but on direct runs at the fits its likelihood ratio "
                         f"against the base model is {step['lr_statistic']:.2f} (p = {step['lr_p_value']:.3g}): "
                         "not confirmed by the simulator; the emulators need more or longer runs there")]
        refuted.append(cand)
    if not refuted and not pending:
        return FirstStep(None, refuted, None, steps)
    lead = pending[0]["effect"] if pending else refuted[0].effect
    withheld = {"effect": lead, "rival": None, "refuted": [c.effect for c in refuted], "pending": [p["effect"] for p in pending],
                "why": "; ".join([p["why"] for p in pending] + [c.why_not[0] for c in refuted])}
    return FirstStep(None, refuted, withheld, steps, pending=pending)


def pending_step(effect: str, on_top_of: Sequence[str], step: dict[str, Any]) -> dict[str, Any]:
    """A step whose direct verdict is undecided (``DirectRuns.settle``): which way its ratio
    leans, and what would decide it. It is never taken: an uncertainty, the emulators' or the
    direct runs', is a reason to run the simulator more, not to accept a parameter."""
    leaning = "accept" if step["confirmed"] else "refuse"
    seeds = step.get("seeds_to_decide")
    more = (f"about {seeds} seeds per direct value (--direct-max-seeds {seeds}) or longer direct runs (--direct-seconds) "
            "would decide it" if seeds else "the ratio sits on the critical value, so more seeds alone will not decide it")
    top = f" on top of {'+'.join(on_top_of)}" if on_top_of else ""
    why = (f"{effect}{top} is undecided on direct runs: likelihood ratio {step['lr_statistic']:.2f} +- {step['lr_sd']:.2f} "
           f"(its simulation sd) against the critical {step['lr_critical']:.2f}, leaning to {leaning}; not added: {more}")
    return {"effect": effect, "on_top_of": list(on_top_of), "leaning": leaning, "lr_statistic": step["lr_statistic"],
            "lr_sd": step["lr_sd"], "lr_critical": step["lr_critical"], "seeds_to_decide": seeds, "why": why}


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
        off_cand = None
        if effect in LOSS_EFFECTS:
            cand = _drive_best(cur.family, data, err, len(cur.free_index), like=cur)
            if cand is None:
                tried.append({"effect": effect, "tried": False, "why": "too few data points for another loss term"})
                continue
        elif effect in KERNEL_EFFECTS:
            kernel = [e for e in current.fit.effects if e in KERNEL_EFFECTS]
            fam = families.get(effect) if not kernel else joint(current, effect)
            if fam is None:
                why = next(EFFECTS[e].no_joint_design for e in [*kernel, effect] if EFFECTS[e].no_joint_design)
                tried.append({"effect": effect, "tried": False, "why": why})
                continue
            cand = grow(score(Model(fam, cur.drive_terms, order=[*current.fit.effects, effect]), data, err))
            assert cand.model is not None
            off = cand.model.off(effect)
            off_cand = score(off, data, err) if off is not None else None
        else:
            continue
        judge(cand, current, data, err, off=off_cand)
        cand.nested = off_cand
        if cand.supported and not cand.plausible:
            # A second effect at a magnitude its physics does not allow is the first one's model
            # error (or the emulators') given a name: it is not added (issue 25). The first step
            # may still name a catch-all, flagged, where no plausible rival exists.
            cand.supported = False
            cand.why_not = [f"not added on top of {'+'.join(current.fit.effects)}: its fit is outside the range of the "
                            "physical effect (" + "; ".join(cand.notes) + ")"]
        options.append(cand)
        tried.append({"effect": effect, "tried": True, "supported": cand.supported, "lr_p_value": cand.lr_p_value,
                      "aicc": cand.fit.aicc, "error_pct": 100 * float(cand.errors.mean()),
                      "loo_error_pct": 100 * float(cand.loo.mean()), "not_supported_because": cand.why_not,
                      "plausible": cand.plausible, "notes": cand.notes, "params": params_dict(cand.fit)})
    return _choose(options), tried
