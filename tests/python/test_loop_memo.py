"""What the loop keeps instead of computing again (planetmill.loop.memo, issue 23): each kept
result must be the one a fresh computation gives, bit for bit, and a changed input must not
find it."""

import dataclasses
import math

import numpy as np
import pytest
from planetmill import MillConfig
from planetmill.loop import Errors, Model, design, emulators, fit_model, fits
from planetmill.loop.memo import freeze
from planetmill.loop.observables import SUMMARY_STEADY
from planetmill.loop.rates import analytic_family, draw
from planetmill.simulate import simulate
from planetmill.store import RunRecord, run_key

ERR = Errors()


def _same(a, b):
    if isinstance(a, tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b or (math.isnan(a) and math.isnan(b))


def test_a_runs_steady_observables_read_from_its_summary_are_those_of_its_series():
    """The summary's steady estimates were made from the same series: reading them (and the
    start's index from its time) gives every output, the sinks' rates included, bit for bit."""
    cfg = MillConfig(settle_seconds=0.02, speed_rpm=400.0, viscous_normal=0.3, viscous_shear=0.3)
    res = simulate(cfg, seconds=0.08, sample_interval=5e-4)
    rec = RunRecord(key=run_key(res.config, 0.08, 5e-4), config=res.config, seconds=0.08, sample_interval=5e-4,
                    summary=res.summary, series=res.series)
    # Every key the shortcut reads is in the summary (else it would fall back to the series unseen).
    assert all(k in rec.summary for pair in SUMMARY_STEADY.values() for k in pair), sorted(rec.summary)
    fresh = design._run_observables(rec)
    read = design.run_observables(rec)
    assert list(read) == list(fresh)
    assert all(_same(read[k], fresh[k]) for k in fresh), (read, fresh)
    assert fresh["start_s"] > 0  # a start-up was cut, so the index read back matters
    # Without the summary's estimates the series is read, as before.
    bare = dataclasses.replace(rec, summary={})
    assert all(_same(design.run_observables(bare)[k], fresh[k]) for k in fresh)


def test_an_emulator_fitted_to_the_same_points_is_the_same_one_and_other_points_refit():
    rng = np.random.default_rng(3)
    x = rng.uniform(0, 1, (8, 1))
    y = 20 + 5 * x[:, 0] + 0.1 * rng.standard_normal(8)
    sem = np.full(8, 0.1)
    first = emulators.fitted(x, y, sem)
    assert emulators.fitted(x.copy(), y.copy(), sem.copy()) is first
    fresh = emulators.Emulator(x, y, sem)
    points = np.linspace(0, 1, 5)[:, None]
    got, want = emulators.EmulatorStack([first])(points), emulators.EmulatorStack([fresh])(points)
    assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
    y2 = y.copy()
    y2[3] = np.nextafter(y2[3], np.inf)  # one point one ulp away: another fit
    assert emulators.fitted(x, y2, sem) is not first


def test_a_fit_kept_is_the_fresh_fit_and_a_change_of_data_or_errors_refits():
    speeds = [200.0, 300.0, 400.0, 500.0]
    fam = analytic_family(speeds)
    data = draw(speeds, 2.0, np.random.default_rng(21), ERR)
    model = Model(fam, ("c0_w",))
    kept = fit_model(model, data, ERR)
    again = fit_model(model, data, ERR)
    fresh = fits._fit_model(model, data, ERR, None, True)
    for f in (kept, again):
        assert np.array_equal(f.x, fresh.x) and f.chi2 == fresh.chi2 and f.ci95 == fresh.ci95
        assert np.array_equal(f.cov, fresh.cov) and f.unresolved == fresh.unresolved
    assert again is not kept  # a copy each call: changing one leaves the kept fit as it was
    again.values[0] = -1.0
    assert fit_model(model, data, ERR).values[0] == fresh.values[0]
    other = dataclasses.replace(data, columns={**data.columns, "power_w": data.columns["power_w"] * 1.01})
    assert fit_model(model, other, ERR).chi2 == fits._fit_model(model, other, ERR, None, True).chi2 != fresh.chi2
    wider = Errors(assumed_sd=2 * ERR.assumed_sd)
    assert fit_model(model, data, wider).chi2 == pytest.approx(fits._fit_model(model, data, wider, None, True).chi2, abs=0)
    assert fit_model(Model(fam), data, ERR).k == 1  # the model without the loss is another key


def test_keys_tell_apart_what_equality_would_merge():
    assert freeze(0.0) != freeze(-0.0)
    assert freeze(math.nan) == freeze(math.nan)
    assert freeze(np.array([1.0, 2.0])) != freeze(np.array([1.0, 2.0], dtype=np.float32))
    assert freeze(np.zeros((2, 3))) != freeze(np.zeros((3, 2)))
    assert freeze({"a": np.ones(2)}) == freeze({"a": np.ones(2)})
