"""The loop: validate the settings, run the designs, score every candidate, grow ranges where
fits sit on bounds that are not physical, judge, select, and propose the next measurement."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from ..config import MillConfig
from ..exceptions import ConfigError
from ..measured import Measured, load_measured
from .bootstrap import BOOTSTRAP_DRAWS
from .defaults import (
    AICC_MARGIN,
    ALPHA,
    ASSUMED_SD,
    DESIGN_SECONDS,
    DIRECT_MAX_SEEDS,
    DIRECT_REPLICAS,
    EMULATOR,
    EMULATORS,
    FORM_REPLICAS,
    MAX_EXTENSIONS,
    MAX_REPLICAS,
    MODEL_ERROR,
    MODEL_FORMS,
    PRECISION,
    PREMILL_SECONDS,
    UNRESOLVED_FRACTION,
    VERDICT_Z,
    WAVES,
)
from .design import Family, _targets, build_families, extend_family, joint_family, refine_at_fits
from .direct import DirectRuns
from .effects import BASE_PARAMS, EFFECT_NAMES, KERNEL_EFFECTS, LOSS_EFFECTS
from .effects import model_forms as model_forms_of
from .error_model import Errors
from .fits import Model
from .history_matching import IMPLAUSIBILITY_CUTOFF, Region, screen, wave_points
from .next_measurement import next_measurement
from .result import LoopResult
from .selection import (
    Candidate,
    _bound_hits,
    _drive_best,
    _next_effect,
    _reference,
    _step,
    _supported_in_order,
    first_step,
    judge,
    new_parameter_counts,
    pending_step,
    score,
    score_form,
    signature,
    telling_measurement,
)


def _rounded(values: Any) -> tuple[float, ...]:
    """Parameter values to 4 significant figures: a design point's key in the store."""
    return tuple(float(f"{v:.4g}") for v in values)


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
    waves: int = WAVES,
    direct_replicas: int = DIRECT_REPLICAS,
    direct_max_seeds: int = DIRECT_MAX_SEEDS,
    direct_seconds: float | None = None,
    direct_every_candidate: bool = True,
    emulator: str = EMULATOR,
    model_forms: bool = MODEL_FORMS,
    form_replicas: int = FORM_REPLICAS,
    propose: bool = True,
    confirm: bool = True,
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
    if "restitution" in free and (clash := [n for n in free if n.startswith("viscous")]):
        raise ConfigError(f"invalid option: --free restitution {' '.join(clash)}: both set the dashpots "
                          "(restitution through V = beta(e)); free one of them")
    for c in candidates:
        if c not in EFFECT_NAMES[1:]:
            raise ConfigError(f"invalid option: candidate {c!r}: allowed: {', '.join(EFFECT_NAMES[1:])}")
    if not (math.isfinite(model_error) and model_error >= 0):
        raise ConfigError(f"invalid option: --model-error-pct = {100 * model_error:g}: a number >= 0")
    if not (math.isfinite(precision) and precision > 0):
        raise ConfigError(f"invalid option: --precision = {precision:g}: a number > 0")
    if isinstance(max_replicas, bool) or not isinstance(max_replicas, int) or max_replicas < 1:
        raise ConfigError(f"invalid option: --max-replicas = {max_replicas!r}: a whole number >= 1")
    if isinstance(direct_replicas, bool) or not isinstance(direct_replicas, int) or direct_replicas < 1:
        raise ConfigError(f"invalid option: --direct-replicas = {direct_replicas!r}: a whole number >= 1")
    if isinstance(direct_max_seeds, bool) or not isinstance(direct_max_seeds, int) or direct_max_seeds < 1:
        raise ConfigError(f"invalid option: --direct-max-seeds = {direct_max_seeds!r}: a whole number >= 1")
    if direct_seconds is not None and not (math.isfinite(direct_seconds) and direct_seconds > 0):
        raise ConfigError(f"invalid option: --direct-seconds = {direct_seconds:g}: a number of seconds > 0")
    if isinstance(waves, bool) or not isinstance(waves, int) or waves < 0:
        raise ConfigError(f"invalid option: --waves = {waves!r}: a whole number >= 0")
    if isinstance(form_replicas, bool) or not isinstance(form_replicas, int) or form_replicas < 1:
        raise ConfigError(f"invalid option: --form-replicas = {form_replicas!r}: a whole number >= 1")
    if emulator not in EMULATORS:
        raise ConfigError(f"invalid option: --emulator {emulator}: allowed: {', '.join(EMULATORS)}")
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
    forms = model_forms_of(base) if model_forms else ()
    families = build_families(base, free, speeds, candidates, seconds, targets=targets, max_replicas=max_replicas,
                              premill_seconds=premill_seconds, emulator=emulator, forms=forms, form_replicas=form_replicas,
                              **sweep_kw)
    # The base model's rival forms, scored once on the footing of every candidate (their
    # families take no waves or range extensions: they guard the first step, ``first_step``).
    form_cands = [score_form(families[f.name], data, err, f.reading) for f in forms]
    sweep_kw["premill"] = (base, premill_seconds)
    k_base = len(free)

    def score_all() -> tuple[Candidate, dict[str, Candidate]]:
        base_cand = score(Model(families["none"]), data, err)
        out: dict[str, Candidate] = {}
        for effect in candidates:
            if effect in LOSS_EFFECTS:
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
    # Waves (issue 25, item 2): runs where the fits land, as long as a fit's emulator is too
    # uncertain there to trust the comparison with the data ('unresolved'), and in each
    # candidate's region not yet ruled out by the data (history matching) where the emulators
    # know too little to judge it; then refit. A loss's region is the part of the base family's
    # box that some loss leaves open (its points are base-family points).
    def regions() -> list[tuple[Model, Region]]:
        pairs = [("none", base_cand), *scored.items()]
        # The kernel families first, each with the Sobol seed it had before losses had regions.
        models = [c.model for name, c in pairs if name not in LOSS_EFFECTS] + [c.model for name, c in pairs if name in LOSS_EFFECTS]
        return [(m, screen(m, data, err, seed=k)) for k, m in enumerate(models) if m is not None]

    wave_log: list[dict[str, Any]] = []
    for wave in range(1, waves + 1):
        unsettled = [c for c in [base_cand, *scored.values()] if c.fit.unresolved and c.model is not None]
        fits = []
        for u in unsettled:
            assert u.model is not None
            fits.append((u.model.family, _rounded(u.model.kernel_values(u.fit.x))))
        screened = regions()
        region_fits = [(m.family, _rounded(m.kernel_values(x))) for m, r in screened
                       for x in wave_points(r, len(m.free_index) + 1)]
        new_points = refine_at_fits(fits + region_fits, base, speeds, seconds, targets, max_replicas, sweep_kw) if fits or region_fits else 0
        wave_log.append({"wave": wave, "unresolved": [u.effect for u in unsettled], "new_points": new_points,
                         "unresolved_regions": [m.effect for m, r in screened if not r.resolved],
                         "region_points_asked": len(region_fits)})
        if not new_points:
            break
        base_cand, scored = score_all()
    history = [r.row(m) for m, r in regions()]
    bounds_hit = []
    for name, cand in [("none", base_cand)] + list(scored.items()):
        assert cand.model is not None
        fam = cand.model.family
        on_bound = _bound_hits(cand)
        # A parameter whose range was extended hit its bound on the way, wherever it ended.
        for i, p in enumerate(fam.params):
            ext = [e for e in fam.extensions if e["param"] == p.name]
            if ext and name not in LOSS_EFFECTS and i not in [j for j, _ in on_bound]:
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
        judge(cand, base_cand, data, err, off=_reference(cand, data, err))
    scored_list = [scored[e] for e in candidates if e in scored]
    scorable = [c for c in scored_list if math.isfinite(c.fit.aicc)]

    # Direct runs (issue 25, item 3): the base and every scorable candidate are run at their
    # best fits at every measured speed, and every step of the selection is confirmed on the
    # simulator itself before it is taken (the model with the step against the model without
    # it). The emulators propose; the direct runs decide.
    # Direct runs may be longer than the design runs: a verdict read from runs shorter than the
    # charge's relaxation after a change of setting (~0.5 s, docs/loop.md) reads their bias too.
    direct_s = seconds if direct_seconds is None else float(direct_seconds)
    direct_runs = DirectRuns(data, base, direct_s, err, targets, max(max_replicas, direct_replicas), sweep_kw)

    def confirmed_step(before: Candidate, after: Candidate, settle: bool = True) -> dict[str, Any]:
        """The direct runs' likelihood ratio of ``after`` against ``before``; a step the loop
        takes or refuses on it (``settle``) gets seeds until its verdict is decided or capped."""
        boundary, interior = new_parameter_counts(after, before)
        verdict = (direct_runs.settle(before, after, boundary, interior, max(direct_max_seeds, max_replicas, direct_replicas))
                   if settle else direct_runs.verdict(before, after, boundary, interior))
        return {"effects": list(after.fit.effects), "added": after.fit.effects[-1], **verdict}

    if confirm:
        direct_runs.run([base_cand, *(scorable if direct_every_candidate else [])])
    # The first step: the supported candidates in the rules' order, each put to the simulator
    # until one holds there (``first_step``).
    ordered = _supported_in_order(scored_list)
    first_choice = ordered[0] if ordered else None
    first = first_step(ordered, [*scorable, *form_cands], (lambda c: confirmed_step(base_cand, c)) if confirm else None)
    chosen, refuted, withheld, direct_steps = first.chosen, first.refuted, first.withheld, first.steps
    pending = list(first.pending)
    indistinguishable: list[dict[str, Any]] = []
    rivals: list[Candidate] = []
    if first.rival is not None:
        cand, rival = first.rival
        indistinguishable.append({
            "effects": [cand.effect, rival.effect],
            "aicc_difference": rival.fit.aicc - cand.fit.aicc,
            "other_supported": rival.supported,
            "why": first.withheld["why"] if first.withheld else "",
            "measurement_that_tells_them_apart": telling_measurement(cand, rival, data),
        })
        rivals = [cand, rival]
    best_unsupported = None
    if chosen is None and refuted:
        best_unsupported = refuted[0]
    if chosen is None and pending and best_unsupported is None:
        best_unsupported = scored[pending[0]["effect"]]
    if chosen is None and scorable and best_unsupported is None:
        best_unsupported = min(scorable, key=lambda c: c.fit.aicc)
    # The candidates the emulators cannot tell from the one accepted (or, where the direct runs
    # refuted every supported one, from the emulators' first choice).
    lead = chosen if chosen is not None else (refuted[0] if refuted and first.rival is None else None)
    if lead is not None:
        for other in [*scorable, *form_cands]:
            if other is not lead and other.fit.aicc - lead.fit.aicc <= AICC_MARGIN:
                indistinguishable.append({
                    "effects": [lead.effect, other.effect],
                    "aicc_difference": other.fit.aicc - lead.fit.aicc,
                    "other_supported": other.supported,
                    "measurement_that_tells_them_apart": telling_measurement(lead, other, data),
                })
        close = [c for c in scorable if c is not lead and c.fit.aicc - lead.fit.aicc <= AICC_MARGIN]
        if close:
            rivals = [lead, min(close, key=lambda c: c.fit.aicc)]
    elif not rivals and best_unsupported is not None and best_unsupported.fit.aicc <= base_cand.fit.aicc + AICC_MARGIN:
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
            if confirm:
                # Against the nested model fitted on the same (joint) surfaces: the joint design
                # has points around the current fit that its own family lacks, so the current
                # model at its own fit would lose to any model fitted on them, effect or none.
                step = confirmed_step(nxt.nested or final, nxt)
                direct_steps.append(step)
                if not step["decided"]:
                    pending.append(pending_step(nxt.fit.effects[-1], final.fit.effects, step))
                    steps[-1]["not_confirmed"] = {"effect": nxt.fit.effects[-1], "why": pending[-1]["why"], "pending": True}
                    break
                if not step["confirmed"]:
                    # Forward steps are where the emulators' noise fakes a gain most easily: the
                    # second effect is fitted to what the first left, on surfaces of single short runs.
                    steps[-1]["not_confirmed"] = {
                        "effect": nxt.fit.effects[-1],
                        "why": (f"{nxt.fit.effects[-1]} on top of {'+'.join(final.fit.effects)} passes the rules on the emulators, "
                                f"but on direct runs its likelihood ratio is {step['lr_statistic']:.2f} "
                                f"(p = {step['lr_p_value']:.3g}): not confirmed by the simulator"),
                    }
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
    direct: dict[str, Any] | None = None
    if confirm and base_cand in direct_runs:
        # The verdict read against the simulator: the base and the final model (or the first
        # choice, where the direct runs withheld it) at their fits, the whole model's test
        # against the base, each step's own, and every scorable candidate's own test against
        # the base (run whatever the emulators said of it).
        top = final if final is not None else first_choice
        table = []
        for scored_cand in [c for c in scorable if c in direct_runs]:
            # The table reads each candidate as its direct runs stand: no seeds are added for it.
            test = confirmed_step(base_cand, scored_cand, settle=False)
            row = direct_runs.row(scored_cand)
            was_refuted = any(scored_cand is r for r in refuted)
            table.append({"effect": scored_cand.effect, "chi2": row["chi2"], "error_pct": row["error_pct"],
                          "emulator_chi2": row["emulator_chi2"], "emulator_error_pct": row["emulator_error_pct"],
                          "lr_statistic": test["lr_statistic"], "lr_p_value": test["lr_p_value"],
                          "beats_base": test["confirmed"],
                          "supported_on_emulators": scored_cand.supported or was_refuted,
                          "refuted": was_refuted, "sem_short": len(row["sem_short"])})
        # What the emulators missed: a candidate they did not support that beats the base on
        # the simulator itself is a reason to run its family more densely, not an answer.
        missed = [t["effect"] for t in table if t["beats_base"] and not t["supported_on_emulators"]]
        direct = {"base": direct_runs.row(base_cand), "steps": direct_steps, "candidates": table,
                  "beat_base_not_supported_on_emulators": missed}
        if top is not None:
            whole = confirmed_step(base_cand, top, settle=False)
            direct.update({"final": direct_runs.row(top), "lr_statistic": whole["lr_statistic"], "lr_p_value": whole["lr_p_value"],
                           "confirmed": final is not None and bool(whole["confirmed"])})
    all_families = [f for name, f in families.items() if name not in LOSS_EFFECTS]  # a loss shares the base's points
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
        "emulator": emulator,
        "model_forms": [f.name for f in forms],
        "form_replicas": form_replicas,
        "bootstrap_draws": BOOTSTRAP_DRAWS,
        "unresolved_fraction": UNRESOLVED_FRACTION,
        "alpha": ALPHA,
        "design_runs": len({r.key for r in records}),
        "waves": wave_log,
        "history_matching": history,
        "implausibility_cutoff": IMPLAUSIBILITY_CUTOFF,
        "direct_replicas": max(max_replicas, direct_replicas),
        "direct_max_seeds": max(direct_max_seeds, max_replicas, direct_replicas),
        "direct_seconds": direct_s,
        "verdict_z": VERDICT_Z,
        "direct_every_candidate": direct_every_candidate,
        "design_points_short_of_precision": sum(1 for r in design_rows if not r["precision_reached"]),
        "dt": sorted({r.config.dt for r in records}),
        "max_energy_residual": max(r.summary["energy_residual"] for r in records),
        "source": data.source,
        "base_config": {k: v for k, v in base.core_dict().items() if k != "dt"},
    }
    return LoopResult(
        data, base_cand, scored_list, chosen, indistinguishable, signature(base_cand, data, err), settings,
        bounds_hit=bounds_hit, next_measurement=nm, design_points=design_rows, best_unsupported=best_unsupported,
        steps=steps, final=final, base_on_bound=base_on_bound, still_missing=still_missing, withheld=withheld,
        direct_runs=direct, pending=pending, model_forms=form_cands,
    )
