"""Synthetic 'measured' data made by planetmill itself with a hidden effect switched on."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..config import MillConfig
from ..measured import Measured
from .defaults import PRECISION, PREMILL_SECONDS
from .design import DesignPoint, bring_to_precision
from .effects import DRIVE_TERMS
from .observables import SUMMARY_OF


def synthetic_data(
    base: MillConfig,
    speeds: Sequence[float],
    seconds: float,
    *,
    hidden: dict[str, float] | None = None,
    drive_train: dict[str, float] | None = None,
    noise: float = 0.02,
    seed: int = 0,
    columns: Sequence[str] = ("power_w",),
    precision: float = PRECISION,
    max_replicas: int = 4,
    store: Any = None,
    workers: int | None = None,
    progress: bool = False,
    premill_seconds: float = PREMILL_SECONDS,
    premill_from: MillConfig | None = None,
) -> Measured:
    """'Measured' data made by planetmill itself with a hidden effect switched on (kernel settings
    in ``hidden``, drive-train terms in ``drive_train``): the steady values of runs replicated
    until their error is below ``precision`` x ``noise`` (at most ``max_replicas`` seeds), plus
    Gaussian noise of relative size ``noise``. power_sd_w is the noise and the runs' own error
    in quadrature, so the stated error is the true one. Each run continues a charge milled for
    ``premill_seconds`` (a lab measures past the start-up too): its own (``premill_from`` None),
    or that of the model ``premill_from`` as the loop's design runs do (``milled_start``), for
    data made as like-for-like with short design runs (docs/loop.md, 'Design runs')."""
    cfg = base.with_(**(hidden or {}))
    points = [DesignPoint(float(s), (), [cfg.with_(speed_rpm=float(s))]) for s in speeds]
    targets = {float(s): {SUMMARY_OF[c]: precision * noise for c in columns} for s in speeds}
    kw = {"store": store, "workers": workers, "progress": progress, "premill": (premill_from or cfg, premill_seconds)}
    bring_to_precision(points, targets, seconds, max_replicas, kw, desc="synthetic data")
    rng = np.random.default_rng(seed)
    cols: dict[str, np.ndarray] = {}
    sems: dict[str, np.ndarray] = {}
    for col in columns:
        vals = [pt.value(SUMMARY_OF[col]) for pt in points]
        y = np.array([v for v, _ in vals], dtype=float)
        sems[col] = np.array([e for _, e in vals], dtype=float)
        if col == "power_w" and drive_train:
            y = y + np.array([sum(drive_train.get(t, 0.0) * s ** e for t, e in DRIVE_TERMS.items()) for s in speeds])
        cols[col] = y * (1 + noise * rng.standard_normal(len(y)))
    sd = np.hypot(noise * cols["power_w"], sems["power_w"]) if noise > 0 else None
    return Measured(source="synthetic", speeds=np.array(speeds, dtype=float), columns=cols, power_sd=sd)
