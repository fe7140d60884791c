"""The loop end to end on a small design, in the default suite (the full checks of test_loop.py
and test_loop_steps.py are marked slow: `pytest -m slow`, and .ci/run runs them).

Same 'measured' data as test_loop.py (planetmill's own kernel with an effect switched on and
hidden, 2 % noise, 3 speeds, 0.15 s runs), but only one or two candidates, so the design is
the base family (4 levels of V) and at most one kernel family: tens of runs, not hundreds.
"""

import math

import pytest
from planetmill.loop import run_loop
from planetmill.loop.defaults import DIRECT_MAX_SEEDS
from test_loop import BASE, SECONDS, assert_intervals_physical, data_for
from test_loop import LOOP_KW as SLOW_KW

#: Every scorable candidate run directly, as a user's loop does by default. The model forms
#: (three more families) are left to the test that checks them here and to the slow verdict
#: tests, which run them as the default does: the suite's time is its runs.
LOOP_KW = {**SLOW_KW, "direct_every_candidate": True, "direct_max_seeds": DIRECT_MAX_SEEDS, "model_forms": False}


def test_a_hidden_drive_train_is_named_confirmed_and_alone(store):
    """A drive-train loss of 35 W hidden in the data; candidates: the loss and air drag. The
    loop must name the loss, hold c0 = 35 W inside its 95 % interval, halve the leave-one-out
    error, confirm the step on direct runs, and add nothing on top of it."""
    data = data_for(store, drive_train={"c0_w": 35.0})
    j = run_loop(data, BASE, candidates=("drive_train", "air_drag"), seconds=SECONDS, store=store, **LOOP_KW).to_json()
    assert j["effect"] == "drive_train", [(c["effect"], c["not_supported_because"]) for c in j["candidates"]]
    lo, hi = j["effect_params"]["c0_w"]["ci95"]
    assert lo <= 35.0 <= hi, j["effect_params"]
    assert j["loo_error_after_pct"] <= 0.5 * j["loo_error_before_pct"]
    assert [e["effect"] for e in j["effects"]] == ["drive_train"], j["steps"]
    d = j["direct_runs"]
    assert d["confirmed"] and d["steps"][0]["added"] == "drive_train" and d["steps"][0]["confirmed"], d["steps"]
    # Each step's test is the chi-bar-square of its own direct likelihood ratio.
    for st in d["steps"]:
        assert st["lr_statistic"] == pytest.approx(max(0.0, st["chi2_before"] - st["chi2_after"]))
        assert st["confirmed"] == (st["lr_p_value"] < 0.05)
        # Sequential seeds: decided once the ratio is 2 of its own sd from the critical value
        # (2.71: one parameter on its bound), else seeded up to the cap.
        assert st["lr_critical"] == pytest.approx(2.7055, rel=1e-4)
        assert st["decided"] == (abs(st["chi2_before"] - st["chi2_after"] - st["lr_critical"]) >= 2 * st["lr_sd"])
    assert max(n for row in (d["base"], d["final"]) for n in row["replicas"]) <= j["settings"]["direct_max_seeds"] == DIRECT_MAX_SEEDS
    # A step is taken only once its verdict is decided (an undecided one is pending, never taken).
    assert d["steps"][0]["decided"] and j["pending"] == [], (d["steps"], j["pending"])
    # Unless --direct-seconds says otherwise, a direct run mills as long as a design run.
    assert j["settings"]["direct_seconds"] == SECONDS
    # Every scorable candidate is run at its fit, whatever the emulators said of it, and tested
    # against the base's direct runs the same way.
    table = {t["effect"]: t for t in d["candidates"]}
    assert set(table) == {c["effect"] for c in j["candidates"] if c["effect"] != "none" and math.isfinite(c["aicc"])}
    for t in table.values():
        assert t["lr_statistic"] == pytest.approx(max(0.0, d["base"]["chi2"] - t["chi2"]))
        assert t["beats_base"] == (t["lr_p_value"] < 0.05)
    assert table["drive_train"]["beats_base"] and table["drive_train"]["supported_on_emulators"]
    # Each candidate's region not ruled out is read, waves or not (a loss's on the base family's box).
    regions = {r["effect"]: r for r in j["settings"]["history_matching"]}
    assert set(regions) == {"none", "air_drag", "drive_train"}
    assert set(regions["drive_train"]["ranges"]) <= {"viscous"}  # the loss is profiled, not sampled
    for r in regions.values():
        assert 0.0 <= r["not_ruled_out_fraction"] <= 1.0 and r["ruled_out_everywhere"] == (r["not_ruled_out_fraction"] == 0.0)
    assert_intervals_physical(j)
    for key in ("error_before_pct", "error_after_pct", "loo_error_before_pct", "loo_error_after_pct", "effect",
                "effect_params", "candidates", "indistinguishable", "model_error_pct", "bounds_hit", "next_measurement",
                "effects", "steps", "direct_runs"):
        assert key in j


def test_null_data_on_a_small_design_give_none(store, monkeypatch):
    """No effect hidden, the drive-train loss the only candidate: `none`, the errors unchanged."""
    j = run_loop(data_for(store), BASE, candidates=("drive_train",), seconds=SECONDS, store=store, **LOOP_KW).to_json()
    assert j["effect"] == "none", [(c["effect"], c["not_supported_because"]) for c in j["candidates"]]
    assert j["error_after_pct"] == j["error_before_pct"] and j["effects"] == []
    # Nothing was accepted, yet the base and the loss were run at their fits and reported.
    d = j["direct_runs"]
    assert [t["effect"] for t in d["candidates"]] == ["drive_train"]
    assert ("final" in d) == bool(d["steps"]) and all(not st["confirmed"] for st in d["steps"])
    # --direct-steps-only: only the models a step tested are run directly (the same seeds, so
    # the same rows), and the table lists only those.
    j2 = run_loop(data_for(store), BASE, candidates=("drive_train",), seconds=SECONDS, store=store,
                  **{**LOOP_KW, "direct_every_candidate": False}).to_json()
    d2 = j2["direct_runs"]
    assert j2["effect"] == "none" and d2["base"]["chi2"] == d["base"]["chi2"]
    assert [t["effect"] for t in d2["candidates"]] == [st["added"] for st in d2["steps"]]
    # --direct-seconds reaches the direct runs (and only them): the design runs are the store's,
    # the first direct batch asks for the length given (stopped there: its runs are not needed).
    from planetmill.loop import direct

    class Asked(Exception):
        pass

    def record(points, targets, seconds, *args, **kwargs):
        raise Asked(seconds)

    monkeypatch.setattr(direct, "bring_to_precision", record)
    with pytest.raises(Asked) as asked:
        run_loop(data_for(store), BASE, candidates=("drive_train",), seconds=SECONDS, store=store,
                 **{**LOOP_KW, "direct_seconds": 2.5 * SECONDS})
    assert asked.value.args == (2.5 * SECONDS,)


def test_waves_put_runs_at_the_fits(store):
    """Each wave adds a design point at every unresolved candidate's best fit at every speed
    (so the base family grows by 3 points a wave here), and stops once a wave adds nothing."""
    data = data_for(store)
    j = run_loop(data, BASE, candidates=("drive_train",), seconds=SECONDS, store=store, waves=2, **LOOP_KW).to_json()
    none_points = [p for p in j["design_points"] if p["effect"] == "none"]
    waves = j["settings"]["waves"]
    grid = 4 * 3  # V levels x speeds
    assert len(none_points) == grid + sum(w["new_points"] for w in waves)
    for w in waves:
        # Points at the unresolved fits and in each family's unresolved region (history matching).
        assert w["new_points"] % 3 == 0 and (w["new_points"] > 0) == bool(w["unresolved"] or w["region_points_asked"])
        assert bool(w["region_points_asked"]) == bool(w["unresolved_regions"])
    fit_v = j["base_params"]["viscous"]["value"]
    if waves and waves[0]["new_points"]:
        # The last wave's points sit where some fit landed; the final base fit is near one of them.
        added = {round(p["params"]["viscous"], 6) for p in none_points} - {0.0, 0.2, 0.5, 1.0}
        assert added and min(abs(v - fit_v) for v in added) < 0.25, (added, fit_v)
    j0 = run_loop(data, BASE, candidates=("drive_train",), seconds=SECONDS, store=store, waves=0, **LOOP_KW).to_json()
    assert j0["settings"]["waves"] == [] and len([p for p in j0["design_points"] if p["effect"] == "none"]) == grid


def test_free_restitution_sets_every_impact_under_either_law():
    """`--free restitution` (issue 22): the linear law's dashpots V_dn = V_ds = beta(e), with
    beta = -ln e / sqrt(pi^2 + ln^2 e) (e = 0.5: 0.693147 / 3.217203 = 0.215454 by hand), and
    Hertz–Mindlin's own restitution of every material pair."""
    from planetmill import MillConfig
    from planetmill.loop import BASE_PARAMS

    p = BASE_PARAMS["restitution"]
    linear = p.apply(MillConfig(), 0.5)
    assert linear.viscous_normal == pytest.approx(0.215454, abs=2e-6) and linear.viscous_shear == linear.viscous_normal
    hertz = p.apply(MillConfig(contact_law="hertz_mindlin"), 0.5)
    assert (hertz.ball_restitution, hertz.wall_restitution, hertz.lid_restitution) == (0.5, 0.5, 0.5)


def test_free_restitution_with_viscous_is_refused_before_any_run():
    from planetmill.exceptions import ConfigError
    from planetmill.measured import load_measured

    with pytest.raises(ConfigError, match="restitution viscous: both set the dashpots"):
        run_loop(load_measured(), BASE, free=("restitution", "viscous"), progress=False)


def test_an_unknown_emulator_is_refused_before_any_run():
    from planetmill.exceptions import ConfigError
    from planetmill.measured import load_measured

    with pytest.raises(ConfigError, match="--emulator kriging: allowed: gp, polynomial"):
        run_loop(load_measured(), BASE, emulator="kriging", progress=False)


def test_the_form_that_made_the_data_is_the_model_form_that_fits(store):
    """Null data made under another dashpot law (mode 2; the base's is mode 0), candidates: the
    loss only. The base model under mode 2 is one of the loop's model forms: it must predict the
    left-out speeds better than the base model and than the other forms, be flagged so, and
    never be accepted (it has no parameter to test)."""
    from test_loop import TRUTH

    data = data_for(store, truth=TRUTH.with_(dashpot_mode=2))
    # The forms' rows are read off the emulators: no direct runs or next measurement are needed.
    kw = {**LOOP_KW, "confirm": False, "propose": False}
    j = run_loop(data, BASE, candidates=("drive_train",), seconds=SECONDS, store=store, **{**kw, "model_forms": True}).to_json()
    forms = {r["effect"]: r for r in j["model_forms"]}
    assert set(forms) == {"dashpot_mode_1", "dashpot_mode_2", "dashpot_mode_3"} == set(j["settings"]["model_forms"])
    assert all(r["settings"] == {"dashpot_mode": int(name[-1])} and not r["supported"] for name, r in forms.items())
    assert forms["dashpot_mode_2"]["loo_better_than_base"], (forms["dashpot_mode_2"]["loo_error_pct"], j["loo_error_before_pct"])
    assert min(forms.values(), key=lambda r: r["loo_error_pct"])["effect"] == "dashpot_mode_2"
    # One seed a form's point (FORM_REPLICAS; test_loop_rule checks each config's dashpot mode).
    assert all(p["replicas"] == 1 for p in j["design_points"] if p["effect"] in forms)
    off = run_loop(data, BASE, candidates=("drive_train",), seconds=SECONDS, store=store, **kw).to_json()
    assert off["model_forms"] == [] and off["settings"]["model_forms"] == []
    assert not any(p["effect"] in forms for p in off["design_points"])
