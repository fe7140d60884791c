"""The loop's text report."""

from __future__ import annotations

import itertools
import math
from typing import Any

from .result import LoopResult


def format_param(v: dict[str, Any]) -> str:
    """A fitted parameter, ``value +- sd``; one at the end of its own 95 % interval sits on a
    bound of its range and prints as ``0 (on its bound)``, not as 4.64e-17 +- 0.15."""
    lo, hi = v["ci95"] if v.get("ci95") else (math.nan, math.nan)
    tol = 1e-9 * max(1.0, abs(hi - lo)) if math.isfinite(lo) and math.isfinite(hi) else 0.0
    for bound in (lo, hi):
        if math.isfinite(bound) and abs(v["value"] - bound) <= tol:
            return f"{bound:.4g} (on its bound)"
    return f"{v['value']:.4g} +- {v['sd']:.2g}"


def format_report(result: LoopResult) -> str:
    """A readable account of the loop."""
    j = result.to_json()
    lines = [f"planetmill loop on {result.data.source}: {len(result.data.speeds)} speeds, observables {', '.join(result.data.observables)}"]
    lines.append(f"base model: free {', '.join(result.settings['free'])}; " + ", ".join(
        f"{k} = {format_param(v)}" for k, v in j["base_params"].items()))
    sig = result.signature
    lines.append("residual of the base model (measured - model) per speed:")
    for s, r, sd, rel in zip(sig["speeds_rpm"], sig["power_residual_w"], sig["power_residual_sd_w"], sig["relative_residual_pct"]):
        lines.append(f"  {s:6.0f} r/min  {r:+9.2f} +- {sd:6.2f} W  ({rel:+6.1f} %)")
    if sig.get("growth_exponent") is not None:
        trend = "grows" if sig["growth_exponent"] > 0 else "falls"
        lines.append(f"  {sig['sign']}; the residual's size {trend} as speed^{sig['growth_exponent']:.2f}")
    else:
        lines.append(f"  the residual {sig['sign']}")
    if sig["correlation_with_model_terms"]:
        top = max(sig["correlation_with_model_terms"].items(), key=lambda kv: abs(kv[1]))
        lines.append(f"  it tracks {top[0]} of the model most closely (r = {top[1]:+.2f})")
    lines.append("")
    lines.append(f"  {'candidate':<20} {'error %':>8} {'LOO %':>8} {'AICc':>10}  parameters")
    for row, tag in [(r, "") for r in j["candidates"]] + [(r, "  (model form)") for r in j.get("model_forms", [])]:
        ps = ", ".join(f"{k} = {format_param(v)}" for k, v in row["params"].items())
        aicc = f"{row['aicc']:.2f}" if math.isfinite(row["aicc"]) else "n/a"
        lines.append(f"  {row['effect']:<20} {row['error_pct']:8.2f} {row['loo_error_pct']:8.2f} {aicc:>10}  {ps}{tag}")
    better = [r["effect"] for r in j.get("model_forms", []) if r["loo_better_than_base"]]
    if better:
        lines.append(f"  the base model under {', '.join(better)} predicts the left-out speeds better than the base itself: "
                     "the mill's contact damping may follow another law than the base model's")
    lines.append("")
    lines.append(f"compared: steady values; model error {j['model_error_pct']:g} % in the likelihood")
    for row in j["candidates"][1:]:
        verdict = "supported" if row["supported"] else "not supported: " + "; ".join(row["not_supported_because"])
        boot = f", bootstrap p = {row['lr_bootstrap_p_value']:.3g}" if math.isfinite(row.get("lr_bootstrap_p_value", math.nan)) else ""
        lines.append(f"  {row['effect']:<20} p = {row['lr_p_value']:.3g}{boot}  {verdict}")
        for note in row["notes"]:
            lines.append(f"  {'':<20} note: {note}")
    for hit in j["bounds_hit"]:
        ext = "; extended " + ", ".join(f"{e['from']:g} -> {e['to']:g}" for e in hit["extended"]) if hit["extended"] else ""
        lines.append(f"  bound hit: {hit['effect']}: {hit['param']} = {hit['value']:.4g} on its {hit['side']} bound {hit['bound']:g}"
                     f" ({'physical' if hit['physical_bound'] else 'design'}){ext}")
    lines.append("")
    lines.append(f"effect chosen: {j['effect']}")
    for k, v in j["effect_params"].items():
        unit = " " + v["unit"] if v["unit"] else ""
        if format_param(v).endswith("(on its bound)"):
            lines.append(f"  {k} = {format_param(v).replace(' (on its bound)', unit + ' (on its bound)')} (95 % {v['ci95'][0]:.4g} .. {v['ci95'][1]:.4g})")
        else:
            lines.append(f"  {k} = {v['value']:.4g}{unit} (sd {v['sd']:.2g}; 95 % {v['ci95'][0]:.4g} .. {v['ci95'][1]:.4g})")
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
    if j.get("withheld"):
        lines.append(f"  not accepted: {j['withheld']['why']}")
    shown = " ".join([(j.get("withheld") or {}).get("why", "")] + [(st.get("not_confirmed") or {}).get("why", "") for st in j.get("steps", [])])
    for p in j.get("pending", []):
        if p["why"] not in shown:
            lines.append(f"  pending: {p['why']}")
    for key, what in (("unresolved_before", "base model"), ("unresolved_after", "final model")):
        if j.get(key):
            pts = ", ".join(f"{u['observable']} at {u['speed_rpm']:g} r/min" for u in j[key])
            lines.append(f"  unresolved ({what}): the emulator's sd exceeds 1/3 of the measurement's at {pts}: "
                         "more or longer runs there would be needed to trust the comparison")
    for r in j["settings"].get("history_matching", []):
        if r["ruled_out_everywhere"]:
            lines.append(f"  history matching: {r['effect']} is ruled out everywhere in its design box "
                         f"(smallest implausibility {r['smallest_implausibility']:.1f})")
        elif not r["resolved"]:
            lines.append(f"  history matching: {r['effect']}'s region not ruled out ({100 * r['not_ruled_out_fraction']:.0f} % of its box) "
                         f"is not resolved: the emulators' sd reaches {r['worst_resolution']:.2f} of the measurement sd there "
                         "(target 1/3); more waves (--waves) would run there")
    d = j.get("direct_runs")
    if d and d.get("final"):
        lines.append(f"  direct runs at the fits: error {d['base']['error_pct']:.2f} -> {d['final']['error_pct']:.2f} % "
                     f"(emulators {d['base']['emulator_error_pct']:.2f} -> {d['final']['emulator_error_pct']:.2f} %); "
                     f"likelihood ratio {d['lr_statistic']:.2f}, p = {d['lr_p_value']:.3g}: "
                     + ("the verdict holds on the simulator itself" if d["confirmed"] else "the verdict does NOT hold on direct runs"))
        short = len(d["base"]["sem_short"]) + len(d["final"]["sem_short"])
        if short:
            lines.append(f"    {short} direct values missed SEM < 1/3 of the measurement sd at the replicas allowed")
        for st in d.get("steps", [])[1:]:
            lines.append(f"    step + {st['added']}: direct likelihood ratio {st['lr_statistic']:.2f}, p = {st['lr_p_value']:.3g}: "
                         + ("confirmed" if st["confirmed"] else "NOT confirmed, not added"))
    for st in (d or {}).get("steps", []):
        if "decided" not in st:
            continue
        seeds = f" after {st['added_seeds']} more seeds" if st.get("added_seeds") else ""
        if st["decided"]:
            if st.get("added_seeds"):
                lines.append(f"    + {st['added']} decided on direct runs{seeds}: likelihood ratio {st['lr_statistic']:.2f} +- "
                             f"{st['lr_sd']:.2f} against the critical {st['lr_critical']:.2f}")
        else:
            more = (f"about {st['seeds_to_decide']} seeds a direct value would decide it" if st.get("seeds_to_decide")
                    else "the ratio sits on the critical value")
            lines.append(f"    + {st['added']} is NOT decided on direct runs{seeds}: likelihood ratio {st['lr_statistic']:.2f} +- "
                         f"{st['lr_sd']:.2f} against the critical {st['lr_critical']:.2f} ({more}; --direct-max-seeds)")
    if d and d.get("candidates"):
        lines.append(f"  every candidate on direct runs (base chi^2 {d['base']['chi2']:.1f}):")
        for t in d["candidates"]:
            said = "refuted" if t["refuted"] else ("supported" if t["supported_on_emulators"] else "not supported")
            lines.append(f"    {t['effect']:<20} chi^2 {t['chi2']:.1f} (emulators {t['emulator_chi2']:.1f}), error {t['error_pct']:.2f} %, "
                         f"likelihood ratio {t['lr_statistic']:.2f}, p = {t['lr_p_value']:.3g}; emulators: {said}")
        for effect in d.get("beat_base_not_supported_on_emulators", []):
            lines.append(f"    {effect} beats the base on direct runs though the emulators did not support it: "
                         "its family needs more or longer design runs before it can be judged")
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
    seeds = f"up to {st['max_replicas']} seeds a point" if st["max_replicas"] > 1 else "one seed a point"
    lines.append(f"({st['design_runs']} design runs of {st['seconds']:g} s ({start}), {seeds}, "
                 f"{st['design_points_short_of_precision']} of {len(j['design_points'])} points short of SEM < {st['precision']:.2g} x sd; "
                 f"dt {', '.join(f'{d:.3g}' for d in st['dt'])} s; largest energy residual {st['max_energy_residual']:.2e})")
    return "\n".join(lines)


def format_steps(j: dict[str, Any]) -> list[str]:
    """The forward selection, a step per line: what was added, the errors before and after that
    step (fitted and leave-one-speed-out), AICc and the parameters with their 95 % intervals."""
    steps = j.get("steps") or []
    if len(steps) < 2:
        return []
    lines = ["forward selection, one effect added per step:"]
    for k, (prev, st) in enumerate(itertools.pairwise(steps), start=1):
        ps = ", ".join(f"{name} = {format_param(v).split(' +- ')[0]} ({v['ci95'][0]:.4g} .. {v['ci95'][1]:.4g})"
                       for name, v in st["params"].items())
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
    if steps[-1].get("not_confirmed"):
        lines.append(f"  not added: {steps[-1]['not_confirmed']['why']}")
    return lines
