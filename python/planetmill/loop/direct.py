"""Direct runs at the verdict (issue 25, item 3): the base model and every scorable candidate are
run at their best fits at every measured speed, replicated until each steady value's SEM is
below ``precision`` x the measurement's sd (or ``max_replicas`` is reached), and scored with
their simulation error in quadrature, so the verdict the emulators gave is read against the
simulator itself.

A step's verdict is then made sequential (``DirectRuns.settle``; issue 23's "replicas only
where a point's own error decides the verdict"): while the likelihood ratio is within
``VERDICT_Z`` of its own simulation sd from the test's critical value, the direct values that
carry most of that sd get one more seed, up to a cap; a verdict still undecided at the cap
says so, and how many seeds would decide it."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..config import MillConfig
from ..measured import Measured
from .defaults import ALPHA, DIRECT_SEED_OFFSET, VERDICT_Z
from .design import DesignPoint, _run_points, bring_to_precision
from .error_model import Errors, _sigma
from .observables import SUMMARY_OF
from .selection import Candidate, chi_bar_square_critical, chi_bar_square_sf


class DirectRuns:
    """The direct runs of the loop's candidates at their best fits: their points (one per
    measured speed, each with its seeds), their rows (``row``) computed afresh from whatever
    seeds have run, and the sequential settling of a step's verdict (``settle``)."""

    def __init__(self, data: Measured, base: MillConfig, seconds: float, err: Errors,
                 targets: dict[float, dict[str, float]], max_replicas: int, sweep_kw: dict[str, Any]) -> None:
        self.data, self.base, self.seconds, self.err = data, base, seconds, err
        self.targets, self.max_replicas, self.sweep_kw = targets, max_replicas, sweep_kw
        self._points: dict[int, tuple[Candidate, list[DesignPoint]]] = {}

    def __contains__(self, cand: Candidate) -> bool:
        return id(cand) in self._points

    def run(self, cands: Sequence[Candidate]) -> None:
        """Run every candidate of ``cands`` not run yet at its fit at every measured speed, all in
        one batch (so the process pool gets every model's speeds and seeds at once), replicated
        to the SEM target up to ``max_replicas`` seeds."""
        new = []
        for cand in cands:
            if id(cand) in self._points:
                continue
            model = cand.model
            assert model is not None
            values = model.kernel_values(cand.fit.x)
            # Seeds of their own: a direct run that shared a design run's seed (a wave's point at
            # the same fit) would be that run again, and confirm the emulator with its own noise.
            pts = [DesignPoint(float(s), (), [model.family.config(self.base, float(s), values).with_(seed=self.base.seed + DIRECT_SEED_OFFSET)])
                   for s in self.data.speeds]
            self._points[id(cand)] = (cand, pts)
            new += pts
        if new:
            bring_to_precision(new, self.targets, self.seconds, self.max_replicas, self.sweep_kw, desc="direct runs at the fits")

    def row(self, cand: Candidate) -> dict[str, Any]:
        """{effects, chi2, error_pct, emulator_chi2, emulator_error_pct, predicted, sem, replicas,
        sem_short (the values whose SEM missed its target)} of ``cand``'s direct runs, chi^2 with
        sigma^2 = measurement sd^2 + (model error x measured)^2 + SEM^2."""
        self.run([cand])
        row, _ = self._score(cand)
        return row

    def _score(self, cand: Candidate) -> tuple[dict[str, Any], list[tuple[DesignPoint, float]]]:
        """The row, and each point's share of the chi^2's simulation variance: for a residual
        d = m - y whose y has a Gaussian error of sd e = SEM, var(d^2) = 4 mu^2 e^2 + 2 e^4 with
        mu^2 = E d^2 - e^2 estimated by max(d^2 - e^2, 0), divided by sigma^4; summed over the
        point's observables."""
        data, err = self.data, self.err
        _, pts = self._points[id(cand)]
        model = cand.model
        assert model is not None
        chi2, errors, predicted, sems, short = 0.0, [], {}, {}, []
        share = [0.0] * len(pts)
        for o in data.observables:
            out = SUMMARY_OF[o]
            ys, es = [], []
            for i, pt in enumerate(pts):
                y, e = pt.value(out)
                if o == "power_w":
                    y += model.loss(cand.fit.x, float(data.speeds[i]))
                m = float(data.columns[o][i])
                e_known = e if math.isfinite(e) else 0.0
                sig = math.hypot(_sigma(data, o, i, err.assumed_sd, err.model_error), e_known)
                chi2 += ((m - y) / sig) ** 2
                mu2 = max((m - y) ** 2 - e_known**2, 0.0)
                share[i] += (4 * mu2 * e_known**2 + 2 * e_known**4) / sig**4
                errors.append(abs(y - m) / abs(m))
                ys.append(y)
                es.append(e)
                target = self.targets[float(data.speeds[i])].get(out)
                if target is not None and not (math.isfinite(e) and abs(y) > 0 and e / abs(y) <= target):
                    short.append({"speed_rpm": float(data.speeds[i]), "observable": o, "sem_pct": 100 * e / abs(y) if y else math.nan,
                                  "target_pct": 100 * target})
            predicted[o], sems[o] = ys, es
        row = {
            "effects": list(cand.fit.effects), "chi2": chi2, "error_pct": 100 * float(np.mean(errors)),
            "emulator_chi2": cand.fit.chi2, "emulator_error_pct": 100 * float(cand.errors.mean()),
            "predicted": predicted, "sem": sems, "replicas": [len(p.observed) for p in pts], "sem_short": short,
        }
        return row, list(zip(pts, share))

    def verdict(self, before: Candidate, after: Candidate, boundary: int, interior: int) -> dict[str, Any]:
        """The direct runs' test of ``after`` against ``before`` as they stand (``direct_verdict``),
        with the likelihood ratio's simulation sd ``lr_sd`` (the two models' shares added: their
        seeds are common, so where both models move alike with a seed this is an upper bound),
        the test's critical value ``lr_critical`` and whether the verdict is ``decided``: the
        ratio at least ``VERDICT_Z`` sd from the critical value."""
        self.run([before, after])
        (row_b, share_b), (row_a, share_a) = self._score(before), self._score(after)
        out = direct_verdict(row_b, row_a, boundary, interior)
        lr_sd = math.sqrt(sum(v for _, v in share_b) + sum(v for _, v in share_a))
        critical = chi_bar_square_critical(ALPHA, boundary, interior)
        raw = row_b["chi2"] - row_a["chi2"]
        out.update({"chi2_before": row_b["chi2"], "chi2_after": row_a["chi2"], "lr_sd": lr_sd, "lr_critical": critical,
                    "decided": bool(abs(raw - critical) >= VERDICT_Z * lr_sd)})
        return out

    def settle(self, before: Candidate, after: Candidate, boundary: int, interior: int, max_seeds: int) -> dict[str, Any]:
        """``verdict``, made sequential: while it is undecided, every direct value (model and
        speed) below ``max_seeds`` seeds whose share of the ratio's variance is at least a
        quarter of the largest such share gets one more seed; then the verdict as it stands,
        with ``added_seeds`` and, if still undecided, ``seeds_to_decide``: the seeds a value
        would need if the ratio's sd fell as 1 / sqrt(seeds) (an overestimate: its e^4 part
        falls faster)."""
        added = 0
        while True:
            out = self.verdict(before, after, boundary, interior)
            if out["decided"]:
                break
            open_shares = [(pt, v) for pt, v in self._score(before)[1] + self._score(after)[1] if len(pt.configs) < max_seeds]
            largest = max((v for _, v in open_shares), default=0.0)
            grow = [pt for pt, v in open_shares if largest > 0 and v >= largest / 4]
            if not grow:
                break
            for pt in grow:
                first = pt.configs[0]
                pt.configs.append(first.with_(seed=first.seed + len(pt.configs)))
            added += len(grow)
            _run_points(grow, self.seconds, self.sweep_kw, "direct runs deciding a step")
        out["added_seeds"] = added
        if not out["decided"]:
            gap = abs(out["chi2_before"] - out["chi2_after"] - out["lr_critical"])
            seeds = max(len(pt.configs) for pt, _ in self._score(before)[1] + self._score(after)[1])
            # None: the ratio sits on the critical value, which no finite number of seeds decides.
            out["seeds_to_decide"] = None if gap == 0 else math.ceil(seeds * (VERDICT_Z * out["lr_sd"] / gap) ** 2)
        return out


def direct_scores(
    cands: Sequence[Candidate],
    data: Measured,
    base: MillConfig,
    seconds: float,
    err: Errors,
    targets: dict[float, dict[str, float]],
    max_replicas: int,
    sweep_kw: dict[str, Any],
) -> list[dict[str, Any]]:
    """Each candidate's model run at its best fit at every measured speed (stored sweeps): its
    ``DirectRuns.row``."""
    runs = DirectRuns(data, base, seconds, err, targets, max_replicas, sweep_kw)
    runs.run(cands)
    return [runs.row(c) for c in cands]


def direct_verdict(base_row: dict[str, Any], final_row: dict[str, Any], boundary: int, interior: int) -> dict[str, Any]:
    """The likelihood ratio of the final model against the base on the direct runs, with the
    chi-bar-square reference of the emulators' test, and whether it still rejects 'off'."""
    lr = max(0.0, base_row["chi2"] - final_row["chi2"])
    p = chi_bar_square_sf(lr, boundary, interior)
    return {"lr_statistic": lr, "lr_p_value": p, "confirmed": bool(p < ALPHA)}
