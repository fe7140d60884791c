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
from planetmill.loop import BASE_PARAMS, KERNEL_EFFECTS, Family, _bracket, format_report, run_loop, step_figures, synthetic_data
from test_loop import BASE, LOOP_KW, SECONDS, assert_intervals_physical, data_for, store  # noqa: F401 (store: the fixture)

#: Two kernel effects hidden at once, each inside its default design range.
TWO_KERNEL = {"charge_damping": 40.0, "rolling_friction": 0.07}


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
def two_kernel(store):  # noqa: F811 (the fixture imported above)
    data = data_for(store, hidden=TWO_KERNEL)
    return data, run_loop(data, BASE, seconds=SECONDS, store=store, **LOOP_KW)


def test_two_hidden_kernel_effects_are_both_found(two_kernel):
    """Charge damping 40 1/s and rolling resistance 0.07 at once: the loop must accept both, the
    second through their joint design, each true value inside its 95 % interval."""
    _, result = two_kernel
    j = result.to_json()
    assert sorted(e["effect"] for e in j["effects"]) == ["charge_damping", "rolling_resistance"], j["steps"]
    params = {k: v for e in j["effects"] for k, v in e["params"].items()}
    for name, truth in (("charge_damping", 40.0), ("rolling_friction", 0.07)):
        lo, hi = params[name]["ci95"]
        assert lo <= truth <= hi, (name, params[name])
    assert [s["added"] for s in j["steps"]] == ["none"] + [e["effect"] for e in j["effects"]]
    last = j["steps"][-1]
    assert last["loo_error_pct"] == pytest.approx(j["loo_error_after_pct"])
    assert last["loo_error_pct"] < j["steps"][1]["loo_error_pct"] < j["steps"][0]["loo_error_pct"]
    # The second effect came from the joint family's own runs, reported with the others.
    joint = {p["effect"] for p in j["design_points"]} & {"charge_damping+rolling_resistance", "rolling_resistance+charge_damping"}
    assert joint, sorted({p["effect"] for p in j["design_points"]})
    assert_intervals_physical(j)
    # The second step's own verdict: against the first effect alone, on the same surfaces.
    tried = {t["effect"]: t for t in j["steps"][1]["next_tried"]}
    second = j["effects"][1]["effect"]
    assert tried[second]["supported"] and tried[second]["lr_p_value"] < 0.05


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


#: Candidates of the bound test (the drive train, and a kernel effect to try on top of it).
BOUND_CANDIDATES = ("drive_train", "rolling_resistance")
#: The bound test's data: the motor power alone (as the paper's), at four speeds so that a
#: drive-train term and V can be scored (n - k - 1 > 0).
BOUND_SPEEDS = (200.0, 275.0, 350.0, 500.0)


def power_data(store, truth, c0_w):  # noqa: F811
    return synthetic_data(truth, BOUND_SPEEDS, SECONDS, drive_train={"c0_w": c0_w}, noise=0.02, seed=1, store=store, max_replicas=3)


def test_a_base_parameter_pushed_onto_a_bound_takes_the_selection_one_step_further(store):  # noqa: F811
    """Power data at V = 0 (its physical lower bound) with a drive-train loss of 60 W: the base
    model, short of power everywhere, fits V high; the accepted drive-train loss takes V to 0, a
    bound the base fit was not on. With --max-effects 1 the selection still tries a next step
    (the bound says the model may lack something) and says what it found: here nothing else is
    in the data, so no second effect is added, and the report says the bound is unexplained."""
    data = power_data(store, BASE.with_(viscous_normal=0.0, viscous_shear=0.0), 60.0)
    result = run_loop(data, BASE, candidates=BOUND_CANDIDATES, seconds=SECONDS, store=store, max_effects=1, **LOOP_KW)
    j = result.to_json()
    assert j["effect"] == "drive_train", j["candidates"]
    assert [e["effect"] for e in j["effects"]] == ["drive_train"], j["steps"]
    base_v = j["base_params"]["viscous"]["value"]
    pushed = j["steps"][1]["base_on_bound"]
    assert base_v > 0.1 and [(b["param"], b["side"]) for b in pushed] == [("viscous", "lower")], (base_v, pushed)
    tried = j["steps"][1]["next_tried"]
    assert [t["effect"] for t in tried] == ["rolling_resistance"] and not tried[0]["supported"], tried
    assert j["base_on_bound"] == pushed and "viscous" in j["still_missing"]
    assert "still missing something" in format_report(result)


def test_without_a_push_max_effects_stops_the_selection(store):  # noqa: F811
    """The same kind of data at V = 0.3: the drive train leaves V inside its range, and
    --max-effects 1 ends the selection after the first step, as before."""
    data = power_data(store, BASE.with_(viscous_normal=0.3, viscous_shear=0.3), 60.0)
    j = run_loop(data, BASE, candidates=BOUND_CANDIDATES, seconds=SECONDS, store=store, max_effects=1, **LOOP_KW).to_json()
    assert [e["effect"] for e in j["effects"]] == ["drive_train"], j["steps"]
    assert j["steps"][1]["base_on_bound"] == [] and "next_tried" not in j["steps"][1]
    assert j["still_missing"] is None
