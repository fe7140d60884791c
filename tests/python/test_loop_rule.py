"""The loop's statistics of issue 25 on a closed-form stand-in for the simulator
(``planetmill.loop.rates``: emulators fitted to design points of a known law, no runs): the
emulators are the Gaussian-process prediction of the mean, the likelihood carries no emulator
variance, points the emulator cannot resolve are flagged, the bootstrap reproduces the
boundary reference where that is exact, and the rule finds a strong loss at n = 4."""

import math

import numpy as np
import pytest
from planetmill.loop import Errors, Model, chi_bar_square_sf, fit_model, judge, score
from planetmill.loop.bootstrap import bootstrap_lr_p
from planetmill.loop.emulators import Emulator, EmulatorStack
from planetmill.loop.rates import analytic_family, draw, law
from planetmill.measured import Measured

ERR = Errors()


def test_an_emulator_stack_is_the_gaussian_process_prediction_of_the_mean():
    """EmulatorStack's value and sd are scikit-learn's GaussianProcessRegressor.predict at the
    same points (another code's result), its sd without the white term the fit learned (the sd
    of the mean response, not of one more run), for log-emulated and signed outputs."""
    rng = np.random.default_rng(4)
    x = rng.uniform(0, 1, (14, 2))
    positive = 30 * np.exp(-1.2 * x[:, 0] + 0.4 * x[:, 1] ** 2) * (1 + 0.02 * rng.standard_normal(14))
    signed = x[:, 0] - 0.5 * x[:, 1] + 0.05 * rng.standard_normal(14)
    ems = [Emulator(x, positive, 0.02 * positive), Emulator(x, signed, np.full(14, 0.05))]
    points = rng.uniform(0, 1, (9, 2))
    y, sd = EmulatorStack(ems)(points)
    for k, e in enumerate(ems):
        mu, std = e.gp.predict(points, return_std=True)
        latent_sd = np.sqrt(std**2 - e.excess_sd**2)
        if e.positive:
            want_y, want_sd = np.exp(mu + e.mean), np.exp(mu + e.mean) * latent_sd
        else:
            want_y, want_sd = mu + e.mean, latent_sd
        assert y[:, k] == pytest.approx(want_y, rel=1e-9)
        assert sd[:, k] == pytest.approx(want_sd, rel=1e-6)
    assert ems[0].positive and not ems[1].positive


def test_the_likelihood_has_no_emulator_variance_and_unresolved_points_are_flagged():
    """chi^2 of a fit is sum ((measured - prediction) / sigma)^2 with sigma the measurement's sd
    and the model error only, worked out here by hand from the fit's own predictions; with
    design points of 20 % SEM the emulator's sd exceeds a third of the 3 % measurement sd at
    every speed and each is listed in ``unresolved``, with 0.01 % none is."""
    speeds = [200.0, 300.0, 400.0, 500.0]
    rng = np.random.default_rng(2)
    data = draw(speeds, 0.0, rng, ERR)
    for design_sem, flagged in ((0.20, 4), (1e-4, 0)):
        fam = analytic_family(speeds, design_sem=design_sem, seed=3)
        fit = fit_model(Model(fam), data, ERR, profile=False)
        sigma = np.hypot(data.power_sd, ERR.model_error * data.columns["power_w"])
        assert fit.chi2 == pytest.approx(float(np.sum(((data.columns["power_w"] - fit.predicted["power_w"]) / sigma) ** 2)), rel=1e-9)
        assert len(fit.unresolved) == flagged, fit.unresolved
        for u in fit.unresolved:
            assert u["emulator_sd"] > u["measurement_sd"] / 3


def test_the_bootstrap_reproduces_the_boundary_reference_where_it_is_exact():
    """A loss c0 >= 0 added to an exactly known law whose only other parameter is a scale
    (V enters as 1 / (1 + 0.8 V), far from its bounds at the null's fit): the likelihood ratio
    of c0 is then a 50:50 mixture of chi^2_0 and chi^2_1 (Self & Liang 1987; the model is
    nearly linear in its parameters), so the bootstrap's p of an observed ratio of 2.706 must
    be chi-bar-square's 0.05 within the Monte-Carlo error of 199 draws (sd 0.015; 3 sd)."""
    speeds = [200.0, 300.0, 400.0, 500.0, 600.0]
    fam = analytic_family(speeds, design_sem=1e-5, seed=1)
    data = draw(speeds, 0.0, np.random.default_rng(11), ERR)
    base = fit_model(Model(fam), data, ERR, profile=False)
    loss = Model(fam, ("c0_w",))
    alt = fit_model(loss, data, ERR, profile=False)
    lr = 2.706
    assert chi_bar_square_sf(lr, 1) == pytest.approx(0.05, abs=1e-4)
    boot = bootstrap_lr_p(lr, base, [(Model(fam), base)], (loss, alt), data, ERR, alpha=1.0, draws=199, seed=5)
    assert boot["draws"] == 199
    assert boot["p_value"] == pytest.approx(0.05, abs=3 * math.sqrt(0.05 * 0.95 / 199)), boot
    # A ratio no draw reaches: the first stage's exact 39-draw test answers p = 1/40 and stops.
    strong = bootstrap_lr_p(1e6, base, [(Model(fam), base)], (loss, alt), data, ERR, draws=199, seed=5)
    assert (strong["draws"], strong["exceed"], strong["p_value"]) == (39, 0, 1 / 40)
    # The two stages' size (docs/loop.md): 9/200 from the full test plus the nulls the first
    # stage rejects that the full test would not, by exchangeability of the observed ratio's rank.
    size = 9 / 200 + sum(math.comb(160, e) / math.comb(199, e) for e in range(9, 200)) / 200
    assert 0.048 < size < 0.05


def test_a_strong_loss_is_found_at_four_speeds_and_null_data_give_nothing():
    """Four speeds, a loss of 2 W (40 % of the power at 200 r/min): the drive train is supported
    by every rule; on null data from the same law it is not."""
    speeds = [200.0, 300.0, 400.0, 500.0]
    fam = analytic_family(speeds)
    for c0, want in ((2.0, True), (0.0, False)):
        data = draw(speeds, c0, np.random.default_rng(21), ERR)
        base = score(Model(fam), data, ERR)
        cand = score(Model(fam, ("c0_w",)), data, ERR)
        judge(cand, base, data, ERR)
        assert cand.supported is want, (c0, cand.why_not, cand.lr_p_value, cand.lr_bootstrap_p_value)
        if want:
            assert cand.lr_bootstrap_p_value < 0.05
            lo, hi = cand.fit.ci95[-1]
            assert lo <= c0 <= hi
    assert float(law(200.0, 0.3)) == pytest.approx(60 * 0.4**2.5 / 1.24)


def test_measured_data_keep_their_speeds_in_a_bootstrap_draw():
    from planetmill.loop.bootstrap import null_draws

    speeds = [200.0, 350.0, 500.0]
    data = Measured("x", np.array(speeds), {"power_w": np.array([5.0, 20.0, 50.0])}, np.array([0.2, 0.5, 1.0]))
    fam = analytic_family(speeds)
    fit = fit_model(Model(fam), data, ERR, profile=False)
    draws = null_draws(fit, data, ERR, np.random.default_rng(0), 400)
    assert all(np.array_equal(d.speeds, data.speeds) and np.array_equal(d.power_sd, data.power_sd) for d in draws)
    values = np.array([d.columns["power_w"] for d in draws])
    sigma = np.hypot(data.power_sd, ERR.model_error * data.columns["power_w"])
    # The draws scatter about the fit's prediction with the likelihood's sd (400 draws: 5 % on an sd).
    assert values.mean(axis=0) == pytest.approx(fit.predicted["power_w"], abs=float(4 * sigma.max() / 20))
    assert values.std(axis=0) == pytest.approx(sigma, rel=0.15)


@pytest.mark.parametrize("design_sem", [1e-4, 0.05])
def test_the_intervals_carry_the_emulators_sd_at_the_fit(design_sem):
    """A fit read off emulators is known no better than they are: the sd of V is the linear
    propagation 1 / sqrt(sum J_i^2 / (sigma_i^2 + e_i^2)) with J_i = dP/dV of the closed-form
    law (differentiated by hand), sigma_i the likelihood's sd and e_i the emulator's sd at the
    fit, times the root of the data's own Birge ratio; with precise design points (e_i ~ 0) that is the data's
    sd alone, with 5 % design points it is wider by the hand-computed factor. chi^2, which
    the rules use, stays the data's alone."""
    speeds = [200.0, 300.0, 400.0, 500.0, 600.0]
    data = draw(speeds, 0.0, np.random.default_rng(7), ERR)
    fam = analytic_family(speeds, design_sem=design_sem, seed=2)
    fit = fit_model(Model(fam), data, ERR)
    v = float(fit.values[0])
    s = np.asarray(speeds)
    slope = -60.0 * (s / 500.0) ** 2.5 * 0.8 / (1.0 + 0.8 * v) ** 2
    sigma = np.hypot(data.power_sd, ERR.model_error * data.columns["power_w"])
    e = fit.predicted_sd["power_w"]
    wide = sigma**2 + e**2
    birge = max(1.0, fit.chi2 / (len(speeds) - 1))  # the data's own misfit
    want = math.sqrt(birge / float(np.sum(slope**2 / wide)))
    assert fit.sd[0] == pytest.approx(want, rel=0.05)
    assert fit.chi2 == pytest.approx(float(np.sum(((data.columns["power_w"] - fit.predicted["power_w"]) / sigma) ** 2)), rel=1e-9)
    lo, hi = fit.ci95[0]
    # The profile interval of a near-linear model: about 1.96 sd each side, cut at V's bounds.
    assert hi - lo == pytest.approx(min(v + 1.96 * want, 1.0) - max(v - 1.96 * want, 0.0), rel=0.15)
    data_only = math.sqrt(max(1.0, fit.chi2 / (len(speeds) - 1)) / float(np.sum(slope**2 / sigma**2)))
    if design_sem < 1e-3:
        assert want == pytest.approx(data_only, rel=0.01)
    else:
        assert want > 1.1 * data_only


def _stand_in(effect, aicc, loo, supported=True, plausible=True):
    """A scored candidate as ``first_step`` reads it: its effect, AICc, leave-one-out errors
    and the rules' verdicts (the fit itself plays no part in the first step's order)."""
    from types import SimpleNamespace

    from planetmill.loop.selection import Candidate

    fit = SimpleNamespace(effect=effect, aicc=aicc)
    return Candidate(fit=fit, errors=np.array(loo), loo=np.array(loo), supported=supported, plausible=plausible)


def test_a_refuted_first_choice_hands_the_step_to_the_next_supported_candidate():
    """Issue 25, item 3: the supported candidates are tried in the rules' order (plausible
    first, then AICc) until one holds on direct runs; the refuted one loses its support, says
    why, and is no rival to the next (its leave-one-out error is better, yet it does not stop
    the step)."""
    from planetmill.loop.selection import _supported_in_order, first_step

    liner = _stand_in("liner", 10.0, [0.05, 0.05])
    charge = _stand_in("charge_damping", 9.0, [0.04, 0.04])
    drag = _stand_in("air_drag", 8.0, [0.02, 0.02], plausible=False)  # a catch-all: tried last
    rolling = _stand_in("rolling_resistance", 12.0, [0.30, 0.30], supported=False)
    ordered = _supported_in_order([liner, charge, drag, rolling])
    assert [c.effect for c in ordered] == ["charge_damping", "liner", "air_drag"]
    verdicts = {"charge_damping": False, "liner": True, "air_drag": True}
    asked = []

    def confirm(c):
        asked.append(c.effect)
        return {"added": c.effect, "confirmed": verdicts[c.effect], "lr_statistic": 0.4, "lr_p_value": 0.26}

    out = first_step(ordered, [liner, charge, drag, rolling], confirm)
    assert out.chosen is liner and asked == ["charge_damping", "liner"] and out.withheld is None
    assert [c.effect for c in out.refuted] == ["charge_damping"] and not charge.supported
    assert "not confirmed by the simulator" in charge.why_not[0] and "0.40" in charge.why_not[0]
    assert [s["added"] for s in out.steps] == ["charge_damping", "liner"]


def test_when_every_supported_candidate_is_refuted_nothing_is_accepted_and_each_reason_is_kept():
    """... and a catch-all (a fit outside its physics' range) is never the fallback for refuted
    plausible candidates: it is tried only where it is the sole kind supported."""
    from planetmill.loop.selection import first_step

    a, b = _stand_in("liner", 10.0, [0.05]), _stand_in("air_drag", 11.0, [0.06])
    catch_all = _stand_in("charge_damping", 5.0, [0.01], plausible=False)
    asked = []

    def refute(c):
        asked.append(c.effect)
        return {"confirmed": False, "lr_statistic": 0.0, "lr_p_value": 1.0}

    out = first_step([a, b, catch_all], [a, b, catch_all], refute)
    assert out.chosen is None and out.withheld is not None and asked == ["liner", "air_drag"]
    assert out.withheld["refuted"] == ["liner", "air_drag"] and out.withheld["why"].count("not confirmed") == 2
    assert catch_all.supported
    # Where only catch-alls are supported, the first of them is tried, and no second.
    other = _stand_in("rolling_resistance", 6.0, [0.01], plausible=False)
    asked.clear()
    assert first_step([catch_all, other], [catch_all, other], refute).chosen is None and asked == ["charge_damping"]
    # Without direct runs the emulators decide: the first in order, nothing asked.
    a.supported = b.supported = True
    assert first_step([a, b], [a, b], None).chosen is a


def test_an_undecided_direct_verdict_is_never_taken_and_says_what_would_decide_it():
    """A step whose direct likelihood ratio sits within its own simulation noise of the critical
    value (``decided`` False) is neither taken nor refuted, whichever side its ratio lies on: it
    keeps its support, is listed as pending with the seeds that would decide it, and the next
    candidate is tried; with none confirmed the answer is the model before, withheld for that
    reason."""
    from planetmill.loop.selection import first_step, pending_step

    liner, charge = _stand_in("liner", 10.0, [0.05]), _stand_in("charge_damping", 11.0, [0.06])
    # The LIGGGHTS null set's liner on 1 s direct runs (docs/loop.md): 8.8 +- 7.6 against 5.99.
    undecided = {"confirmed": True, "decided": False, "lr_statistic": 8.8, "lr_p_value": 0.012, "lr_sd": 7.6,
                 "lr_critical": 5.99, "seeds_to_decide": 89}
    verdicts = {"liner": undecided, "charge_damping": {**undecided, "confirmed": False, "lr_statistic": 3.1, "seeds_to_decide": None}}
    drag = _stand_in("air_drag", 5.0, [0.01], plausible=False)  # a catch-all: never tried while plausible ones are
    out = first_step([liner, charge, drag], [liner, charge, drag], lambda c: {"added": c.effect, **verdicts[c.effect]})
    assert out.chosen is None and out.refuted == [] and liner.supported and charge.supported
    # Every candidate the answer may name as the best unsupported one says why it was not taken.
    assert "catch-all" in drag.why_not[0] and "undecided" in liner.why_not[0]
    assert [p["effect"] for p in out.pending] == ["liner", "charge_damping"]
    assert [p["leaning"] for p in out.pending] == ["accept", "refuse"]
    assert out.pending[0]["seeds_to_decide"] == 89 and "--direct-max-seeds 89" in out.pending[0]["why"]
    assert "8.80 +- 7.60" in out.pending[0]["why"] and "5.99" in out.pending[0]["why"]
    assert "more seeds alone will not decide it" in out.pending[1]["why"]
    assert out.withheld["effect"] == "liner" and out.withheld["pending"] == ["liner", "charge_damping"]
    # A decided confirmation after an undecided one is taken; the undecided one stays listed.
    verdicts["charge_damping"] = {**undecided, "decided": True, "lr_statistic": 40.0}
    out = first_step([liner, charge], [liner, charge], lambda c: {"added": c.effect, **verdicts[c.effect]})
    assert out.chosen is charge and out.withheld is None and [p["effect"] for p in out.pending] == ["liner"]
    # A forward step's pending entry names what it was tried on top of.
    assert "charge_damping on top of drive_train is undecided" in pending_step("charge_damping", ["drive_train"], undecided)["why"]


def test_a_plausible_unsupported_rival_with_the_better_leave_one_out_error_stops_the_step():
    """The rule of issue 25 (never accept an effect predicting the left-out speeds worse than a
    plausible rival the rules did not support) is applied before any direct run is spent."""
    from planetmill.loop.selection import first_step

    chosen = _stand_in("liner", 10.0, [0.08, 0.08])
    rival = _stand_in("drive_train", 11.0, [0.03, 0.03], supported=False)
    out = first_step([chosen], [chosen, rival], lambda c: pytest.fail("no direct run before the rival rule"))
    assert out.chosen is None and out.rival == (chosen, rival)
    assert out.withheld["rival"] == "drive_train" and out.withheld["rival_loo_error_pct"] == pytest.approx(3.0)


def test_history_matching_rules_out_what_the_closed_form_rules_out():
    """Implausibility I(V) = max_i |z_i - P(n_i, V)| / sigma_i on emulators of near-exact design
    points equals the closed form's own (the law, not the emulator, on the right), within 1 %;
    the truth V = 0.3 is not ruled out, V = 1 (31 % less power, ~7 sigma) is."""
    from planetmill.loop.history_matching import IMPLAUSIBILITY_CUTOFF, implausibility, screen

    speeds = [200.0, 300.0, 400.0, 500.0]
    data = draw(speeds, 0.0, np.random.default_rng(5), ERR)
    model = Model(analytic_family(speeds, design_sem=1e-4, seed=3))
    sigma = np.hypot(data.power_sd, ERR.model_error * data.columns["power_w"])
    vs = np.array([0.0, 0.15, 0.3, 0.6, 1.0])
    x = np.array([model.family.scale([v]) for v in vs])
    imp, resolution = implausibility(model, data, ERR, x)
    by_hand = [np.max(np.abs(data.columns["power_w"] - law(np.array(speeds), v)) / sigma) for v in vs]
    assert imp == pytest.approx(by_hand, rel=0.01)
    assert imp[2] < IMPLAUSIBILITY_CUTOFF < imp[4]
    assert np.all(resolution < 1 / 3)  # design points of 0.01 % SEM: the emulators know the law
    region = screen(model, data, ERR)
    lo, hi = region.row(model)["ranges"]["viscous"]
    assert lo < 0.3 < hi < 1.0 and region.resolved


def test_a_loss_region_is_the_base_box_some_loss_leaves_open():
    """With a hidden 30 W loss, the base model rules out every V (it lacks the 30 W), while the
    drive-train model's implausibility at V is the best over c0 >= 0 of max_i |z_i - P(n_i, V) -
    c0| / sigma_i: equal, within 1 %, to a brute-force search over a fine grid of c0 (not the
    linear program the code solves); the truth V = 0.3 is then not ruled out."""
    from planetmill.loop.history_matching import IMPLAUSIBILITY_CUTOFF, implausibility, screen

    speeds = [200.0, 300.0, 400.0, 500.0]
    data = draw(speeds, 30.0, np.random.default_rng(5), ERR)
    fam = analytic_family(speeds, design_sem=1e-4, seed=3)
    base, loss = Model(fam), Model(fam, ("c0_w",))
    sigma = np.hypot(data.power_sd, ERR.model_error * data.columns["power_w"])
    vs = np.array([0.0, 0.15, 0.3, 0.6, 1.0])
    x = np.array([fam.scale([v]) for v in vs])
    c0 = np.linspace(0.0, 200.0, 400_001)
    by_hand = [np.min(np.max(np.abs(data.columns["power_w"][:, None] - law(np.array(speeds), v)[:, None] - c0[None, :])
                             / sigma[:, None], axis=0)) for v in vs]
    imp, _ = implausibility(loss, data, ERR, x)
    assert imp == pytest.approx(by_hand, rel=0.01)
    assert imp[2] < IMPLAUSIBILITY_CUTOFF
    assert np.all(implausibility(base, data, ERR, x)[0] >= IMPLAUSIBILITY_CUTOFF)
    region = screen(loss, data, ERR)
    assert region.effect == "drive_train" and region.samples.shape[1] == 1  # V only: the loss is profiled
    lo, hi = region.row(loss)["ranges"]["viscous"]
    assert lo < 0.3 < hi and screen(base, data, ERR).row(base)["ruled_out_everywhere"]


def test_a_wave_goes_where_the_region_is_not_resolved():
    """Design points of 20 % SEM leave the emulator's sd above a third of the 3 % measurement sd
    all over the region not ruled out: the region is unresolved, and a wave asks for k + 1
    distinct points inside it, the least resolved first; with 0.01 % SEM it asks for none."""
    from planetmill.loop.history_matching import screen, wave_points

    speeds = [200.0, 300.0, 400.0, 500.0]
    data = draw(speeds, 0.0, np.random.default_rng(5), ERR)
    noisy = Model(analytic_family(speeds, design_sem=0.20, seed=3))
    region = screen(noisy, data, ERR)
    assert not region.resolved and region.row(noisy)["worst_resolution"] > 1 / 3
    pts = wave_points(region, 2)
    assert len(pts) == 2 and not np.allclose(pts[0], pts[1])
    inside = {tuple(x) for x in region.samples[region.unresolved]}
    assert all(tuple(p) in inside for p in pts)
    assert np.allclose(pts[0], region.samples[region.unresolved][np.argmax(region.resolution[region.unresolved])])
    exact = Model(analytic_family(speeds, design_sem=1e-4, seed=3))
    assert wave_points(screen(exact, data, ERR), 2) == []


def _direct_stand_in(monkeypatch, truths, sem_per_seed):
    """``DirectRuns`` on a stand-in simulator: a model is a viscous ratio, and each seed of a
    direct value observes its model's closed-form power ``truths[viscous](speed)`` plus a
    Gaussian error of sd ``sem_per_seed(speed)`` x that power, drawn from (seed, speed, model),
    and reports that sd as its SEM. Returns a factory of candidates for a viscous ratio."""
    from types import SimpleNamespace

    from planetmill.config import MillConfig
    from planetmill.loop import design, direct
    from planetmill.loop.selection import Candidate

    def run_points(points, seconds, sweep_kw, desc):
        for pt in points:
            for cfg in pt.configs[len(pt.observed):]:
                truth = truths[cfg.viscous_normal](cfg.speed_rpm)
                noise = np.random.default_rng([cfg.seed, int(cfg.speed_rpm), int(1000 * cfg.viscous_normal)]).standard_normal()
                sem = sem_per_seed(cfg.speed_rpm)
                pt.observed.append({"power_w": (truth * (1 + sem * noise), sem * truth)})

    monkeypatch.setattr(design, "_run_points", run_points)
    monkeypatch.setattr(direct, "_run_points", run_points)

    def candidate(viscous, effects=("none",)):
        family = SimpleNamespace(config=lambda base, speed, values: base.with_(speed_rpm=speed, viscous_normal=values[0],
                                                                               viscous_shear=values[0]))
        model = SimpleNamespace(family=family, kernel_values=lambda x: [viscous], loss=lambda x, speed: 0.0)
        fit = SimpleNamespace(x=np.array([viscous]), effects=list(effects), chi2=0.0)
        return Candidate(fit=fit, errors=np.zeros(1), loo=np.zeros(1), model=model)

    return candidate, MillConfig()


SPEEDS = np.array([200.0, 300.0, 400.0, 500.0])


def _data(power):
    return Measured("stand-in", SPEEDS, {"power_w": np.asarray(power, dtype=float)}, 0.03 * np.asarray(power, dtype=float))


def test_chi_bar_square_critical_values_are_the_closed_forms():
    """One parameter on a bound: 0.5 P(chi^2_1 > x) = 0.05, x = chi^2_1's 0.9 quantile (2.706);
    one inside: chi^2_1's 0.95 quantile (3.841); none: 0."""
    from planetmill.loop.selection import chi_bar_square_critical
    from scipy import stats

    assert chi_bar_square_critical(0.05, 1, 0) == pytest.approx(stats.chi2.isf(0.10, 1), rel=1e-8)
    assert chi_bar_square_critical(0.05, 0, 1) == pytest.approx(stats.chi2.isf(0.05, 1), rel=1e-8)
    assert chi_bar_square_critical(0.05, 0, 0) == 0.0


def test_the_direct_likelihood_ratios_sd_is_its_scatter_over_seeds(monkeypatch):
    """The ratio's simulation sd ``lr_sd`` (first order in the direct values' SEMs) against the
    sd of the ratio itself over 400 independent sets of seeds of the stand-in, within 15 %."""
    from planetmill.loop.direct import DirectRuns

    measured = 100.0 + 0.2 * SPEEDS
    truths = {0.1: lambda s: 0.85 * (100.0 + 0.2 * s), 0.2: lambda s: 0.99 * (100.0 + 0.2 * s)}
    candidate, base = _direct_stand_in(monkeypatch, truths, sem_per_seed=lambda s: 0.02)
    data = _data(measured)
    ratios, sds = [], []
    for k in range(400):
        runs = DirectRuns(data, base.with_(seed=10 * k), 1.0, ERR, {float(s): {"power_w": 0.01} for s in SPEEDS}, 1, {})
        v = runs.verdict(candidate(0.1), candidate(0.2, ("none", "liner")), 1, 0)
        ratios.append(v["chi2_before"] - v["chi2_after"])
        sds.append(v["lr_sd"])
    assert float(np.median(sds)) == pytest.approx(float(np.std(ratios)), rel=0.15)


def test_a_close_verdict_gets_seeds_where_its_error_lies_and_a_clear_one_none(monkeypatch):
    """Sequential direct runs: a step far from the critical value is decided on the first seed
    and gets no more; one near it gets seeds only at the direct values that carry the ratio's
    sd (never at a speed where both models meet the measurement, whose share is 0), its sd
    falls, and where the cap stops it the output says how many seeds would decide it."""
    from planetmill.loop.direct import DirectRuns

    measured = 100.0 + 0.2 * SPEEDS
    exact = lambda s: 100.0 + 0.2 * s
    targets = {float(s): {"power_w": 0.01} for s in SPEEDS}
    # Clear: the base 20 % low everywhere, the candidate exact.
    candidate, base = _direct_stand_in(monkeypatch, {0.1: lambda s: 0.8 * exact(s), 0.2: exact}, sem_per_seed=lambda s: 0.02)
    runs = DirectRuns(_data(measured), base, 1.0, ERR, targets, 1, {})
    clear = runs.settle(candidate(0.1), candidate(0.2, ("none", "liner")), 1, 0, max_seeds=8)
    assert clear["decided"] and clear["confirmed"] and clear["added_seeds"] == 0
    # Close: the base 4.5 % low at 300-500 r/min, the candidate exact; 5 % a seed, except at
    # 200 r/min, where both are exact and the simulator has no scatter (no share of the sd).
    def low(s):
        return exact(s) * (1.0 if s == 200.0 else 0.955)

    candidate, base = _direct_stand_in(monkeypatch, {0.1: low, 0.2: exact}, sem_per_seed=lambda s: 0.0 if s == 200.0 else 0.05)
    runs = DirectRuns(_data(measured), base, 1.0, ERR, targets, 1, {})
    b, a = candidate(0.1), candidate(0.2, ("none", "liner"))
    first = runs.verdict(b, a, 1, 0)
    assert not first["decided"], first
    settled = runs.settle(b, a, 1, 0, max_seeds=6)
    assert settled["added_seeds"] > 0 and settled["lr_sd"] < first["lr_sd"]
    seeds = [runs.row(c)["replicas"] for c in (b, a)]
    assert all(row[0] == 1 for row in seeds) and max(max(row) for row in seeds) <= 6, seeds
    assert settled["decided"] or (settled["seeds_to_decide"] > 6 and all(n == 6 for row in seeds for n in row[1:])), (settled, seeds)
    # A cap of one seed: no sequential seeds, the verdict as it stands.
    runs = DirectRuns(_data(measured), base.with_(seed=7), 1.0, ERR, targets, 1, {})
    capped = runs.settle(candidate(0.1), candidate(0.2, ("none", "liner")), 1, 0, max_seeds=1)
    assert capped["added_seeds"] == 0 and capped["decided"] == runs.verdict(candidate(0.1), candidate(0.2), 1, 0)["decided"]


def test_a_model_form_that_predicts_the_left_out_speeds_better_withholds_the_effect():
    """A model form (the base model under another dashpot law) is never supported, and an
    effect whose leave-one-out error is worse than a form's is not accepted: the data cannot
    tell the effect from a base model built another way (issue 25: a real mill is never
    exactly the model). A form that predicts worse stops nothing."""
    from types import SimpleNamespace

    from planetmill.loop.selection import first_step, is_form

    chosen = _stand_in("liner", 10.0, [0.08, 0.08])
    form = _stand_in("dashpot_mode_2", 12.0, [0.03, 0.03], supported=False)
    form.model = SimpleNamespace(family=SimpleNamespace(form=(("dashpot_mode", 2),)))
    assert is_form(form) and not is_form(chosen)
    out = first_step([chosen], [chosen, form], lambda c: pytest.fail("no direct run before the rival rule"))
    assert out.chosen is None and out.rival == (chosen, form)
    assert out.withheld["rival"] == "dashpot_mode_2" and out.withheld["rival_is_model_form"]
    assert "dashpot_mode = 2" in out.withheld["why"] and "no parameter tests" in out.withheld["why"]
    worse = _stand_in("dashpot_mode_3", 12.0, [0.2, 0.2], supported=False)
    worse.model = SimpleNamespace(family=SimpleNamespace(form=(("dashpot_mode", 3),)))
    confirmed = first_step([chosen], [chosen, worse], lambda c: {"added": c.effect, "confirmed": True, "decided": True})
    assert confirmed.chosen is chosen and confirmed.withheld is None


def test_a_model_forms_family_runs_every_point_under_its_own_settings():
    """Every config a model form's family makes (design points, waves, direct runs and the
    next measurement all go through ``Family.config``) is the base's with the form's settings,
    then the family's parameters; the base's family keeps the base's."""
    from planetmill import MillConfig
    from planetmill.loop.design import Family
    from planetmill.loop.effects import BASE_PARAMS, model_forms

    base = MillConfig(dashpot_mode=3, local_damping=0.0)
    forms = model_forms(base)
    assert [f.name for f in forms] == ["dashpot_mode_0", "dashpot_mode_1", "dashpot_mode_2"]
    fam = Family(forms[2].name, [BASE_PARAMS["viscous"]], base=base, form=forms[2].settings)
    cfg = fam.config(base, 350.0, (0.2,))
    assert (cfg.dashpot_mode, cfg.viscous_normal, cfg.viscous_shear, cfg.speed_rpm, cfg.local_damping) == (2, 0.2, 0.2, 350.0, 0.0)
    plain = Family("none", [BASE_PARAMS["viscous"]], base=base).config(base, 350.0, (0.2,))
    assert plain == cfg.with_(dashpot_mode=3)
