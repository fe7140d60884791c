"""Forward selection over more than one effect (issue 16): two kernel effects at once through
their joint design, a base parameter pushed onto a bound counting in the next step, and the
steps in the report and the figures.

The 'measured' data and the loop's settings are test_loop.py's (its helpers are imported, not
copied): planetmill's own kernel with the effects switched on and hidden, 2 % noise, 3 speeds,
power, friction power and kinetic energy relative to the bowl, 0.15 s design runs.
"""

import itertools
import math

import numpy as np
import pytest
from planetmill.loop import BASE_PARAMS, KERNEL_EFFECTS, Family, _bracket, format_report, run_loop, step_figures
from test_loop import BASE, LOOP_KW, SECONDS, assert_intervals_physical, data_for

#: Two kernel effects hidden at once: a weak charge damping and a rolling resistance inside
#: the range where its physical reading holds (0..0.3), beyond the first design levels.
TWO_KERNEL = {"charge_damping": 20.0, "rolling_friction": 0.25}


def test_a_joint_design_reuses_the_single_designs_and_adds_one_block():
    """The joint family of charge damping and rolling resistance: its faces are exactly the two
    single families' designs (already in the store), and the only new points are the block where
    both act: V and gamma at the two levels around their fit, mu_r at its levels but 'off'."""
    v = BASE_PARAMS["viscous"]
    (cd,), (rr,) = KERNEL_EFFECTS["charge_damping"], KERNEL_EFFECTS["rolling_resistance"]
    block = {0: _bracket(v.levels, 0.33), 1: _bracket(cd.levels, 56.0)}
    assert block == {0: (0.2, 0.5), 1: (50.0, 100.0)}
    joint = Family("charge_damping+rolling_resistance", [v, cd, rr], block=block)
    design = joint.design()
    assert len(design) == len(set(design))
    single_cd = {(a, b, 0.0) for a, b in itertools.product(v.levels, cd.levels)}
    single_rr = {(a, 0.0, c) for a, c in itertools.product(v.levels, rr.levels)}
    new = set(design) - single_cd - single_rr
    assert single_cd | single_rr <= set(design)
    assert new == set(itertools.product((0.2, 0.5), (50.0, 100.0), (0.05, 0.1)))
    # 16 + 12 - 4 shared (both off) + 2 x 2 x 2 new, per speed.
    assert len(design) == 16 + 12 - 4 + 8
    # The fit's value on a level takes that level and the next one; beyond the levels, the two nearest.
    assert _bracket((0.0, 0.2, 0.5, 1.0), 0.2) == (0.0, 0.2)
    assert _bracket((0.0, 0.05, 0.1), 0.3) == (0.05, 0.1)


@pytest.fixture(scope="module")
def two_kernel(store):
    """The loop on the two-effect data, default settings (up to two effects by forward selection)."""
    data = data_for(store, hidden=TWO_KERNEL)
    return data, run_loop(data, BASE, seconds=SECONDS, store=store, **LOOP_KW)


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="known gap (docs/loop.md, 'More than one effect'): on 0.15 s single-seed design runs charge "
    "damping alone takes up both drags (74.4 1/s, 95 % 42.7-100, truth 20; leave-one-out 13.4 %, confirmed "
    "on direct runs, likelihood ratio 873) and rolling resistance on top gains nothing on the joint "
    "design (p = 1.0): with power, friction power and kinetic energy at 3 speeds the two are not told apart",
)
def test_two_hidden_kernel_effects_are_both_found(two_kernel):
    """Charge damping 20 1/s and rolling resistance 0.25 at once: the loop must accept both, the
    second through their joint design, each true value inside its 95 % interval."""
    _, result = two_kernel
    j = result.to_json()
    assert sorted(e["effect"] for e in j["effects"]) == ["charge_damping", "rolling_resistance"], j["steps"]
    params = {k: v for e in j["effects"] for k, v in e["params"].items()}
    for name, truth in (("charge_damping", 20.0), ("rolling_friction", 0.25)):
        lo, hi = params[name]["ci95"]
        assert lo <= truth <= hi, (name, params[name])
    assert [s["added"] for s in j["steps"]] == ["none"] + [e["effect"] for e in j["effects"]]
    assert j["steps"][-1]["loo_error_pct"] == pytest.approx(j["loo_error_after_pct"])


@pytest.mark.slow
def test_the_second_kernel_effect_is_tried_through_the_joint_design(two_kernel):
    """Whatever the verdict, the second kernel effect was scored on the joint family's surfaces,
    against the first effect alone on the same surfaces, with its own runs in design_points;
    the liner is not combined and says why; the first effect is one of the two hidden ones and
    confirmed on direct runs. (Its interval need not hold its own truth: alone, it takes up the
    other's drag too; see the xfail above for the numbers.)"""
    _, result = two_kernel
    j = result.to_json()
    first = j["effects"][0]["effect"]
    assert first in ("charge_damping", "rolling_resistance"), j["steps"]
    assert j["direct_runs"]["steps"][0]["added"] == first and j["direct_runs"]["steps"][0]["confirmed"], j["direct_runs"]
    second = "charge_damping" if first == "rolling_resistance" else "rolling_resistance"
    tried = {t["effect"]: t for t in j["steps"][1]["next_tried"]}
    assert tried[second]["tried"] and set(tried[second]["params"]) >= {"viscous", "charge_damping", "rolling_friction"}
    # Scored: a p-value of its likelihood ratio against the first effect alone on the joint
    # surfaces (1.0 here, measured 2026-12-20: the joint fit puts the second drag at 'off').
    assert math.isfinite(tried[second]["lr_p_value"]) and 0.0 <= tried[second]["lr_p_value"] <= 1.0
    assert not tried["liner"]["tried"] and "tied" in tried["liner"]["why"]
    families = {p["effect"] for p in j["design_points"]}
    assert f"{first}+{second}" in families, sorted(families)
    assert_intervals_physical(j)


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="known gap: since issue 25's likelihood (no emulator variance in it) the base fit of these data "
    "sits on V's upper bound itself (1.0 on the Gaussian processes; 0.57 on the polynomials, where charge "
    "damping then leaves V at 0.31), so no accepted effect pushes V onto it and the rule is not exercised "
    "on full designs; data that push need a stronger effect than these 0.15 s runs resolve",
)
def test_a_base_parameter_pushed_onto_a_bound_takes_the_selection_one_step_further(two_kernel):
    """On the same data the first effect drives V (truth 0.3) onto its upper bound 1 where the
    base fit had it inside: the selection tries a next step, and what is left unexplained is
    said (the rule that takes the selection past --max-effects)."""
    _, result = two_kernel
    j = result.to_json()
    base_v = j["base_params"]["viscous"]["value"]
    pushed = j["steps"][1]["base_on_bound"]
    assert 0.03 < base_v < 0.97 and [(b["param"], b["side"]) for b in pushed] == [("viscous", "upper")], (base_v, pushed)
    assert {t["effect"] for t in j["steps"][1]["next_tried"]} == {"drive_train", "rolling_resistance", "liner", "air_drag",
                                                                   "charge_damping"} - {j["effects"][0]["effect"]}
    if len(j["effects"]) == 1:
        assert j["base_on_bound"] == pushed and "viscous" in j["still_missing"]
        assert "still missing something" in format_report(result)
    else:
        assert j["steps"][2]["reason"].startswith("tried because viscous")


@pytest.mark.slow
def test_without_a_push_max_effects_stops_the_selection(store):
    """A charge damping of 70 1/s alone (test_loop.py's data): the accepted effect leaves V inside
    its range, and --max-effects 1 ends the selection after the first step, as before."""
    data = data_for(store, hidden={"charge_damping": 70.0})
    j = run_loop(data, BASE, candidates=("charge_damping", "drive_train"), seconds=SECONDS, store=store, max_effects=1,
                 **LOOP_KW).to_json()
    assert [e["effect"] for e in j["effects"]] == ["charge_damping"], j["steps"]
    assert j["steps"][1]["base_on_bound"] == [] and "next_tried" not in j["steps"][1]
    assert j["still_missing"] is None and j["base_on_bound"] == []


@pytest.mark.slow
def test_the_steps_are_in_the_text_report_and_the_figures(two_kernel, tmp_path):
    data, result = two_kernel
    j = result.to_json()
    text = format_report(result)
    for k, st in enumerate(j["steps"][1:], start=1):
        assert f"step {k}: + {st['added']}" in text
    figs = step_figures(j, data)
    panels = figs["loop_steps"].axes
    assert len(panels) == len(j["steps"]) * len(data.observables)
    # Each column's title carries that step's errors, before -> after; every panel has the 1:1 line.
    for k, st in enumerate(j["steps"]):
        title = panels[k].get_title()
        assert f"{st['error_pct']:.1f}" in title and f"{st['loo_error_pct']:.1f}" in title, title
        if k:
            assert f"+ {st['added']}" in title and f"{j['steps'][k - 1]['loo_error_pct']:.1f} -> " in title
    for ax in panels:
        one = [ln for ln in ax.get_lines() if "1:1" in ln.get_label()]
        assert len(one) == 1 and np.array_equal(one[0].get_xdata(), one[0].get_ydata())
    # The predicted points of the last column are the final model's.
    last_power = panels[len(j["steps"]) - 1]
    assert list(last_power.containers[0].lines[0].get_ydata()) == pytest.approx(j["predicted_after_w"])
    bars = figs["loop_step_errors"].axes[0].patches
    assert [b.get_height() for b in bars] == pytest.approx([s["error_pct"] for s in j["steps"]] + [s["loo_error_pct"] for s in j["steps"]])
    for name, fig in figs.items():
        fig.savefig(tmp_path / f"{name}.png")
        assert (tmp_path / f"{name}.png").stat().st_size > 0
    assert math.isfinite(j["steps"][-1]["aicc"])
