"""The loop's figures: the residual before and after, measured against predicted, and the
forward selection's steps."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..measured import Measured
from .defaults import ASSUMED_SD
from .observables import OBSERVABLE_LABEL
from .result import LoopResult


def step_figures(j: dict[str, Any], data: Measured) -> dict[str, Any]:
    """The forward selection's figures (matplotlib Figures, no pyplot), from the loop's JSON:

    ``loop_steps``: a panel per step (columns) and measured observable (rows), measured against
    predicted at every speed, error bars the measurement's sd (x) and the model's (y), with the
    1:1 line; the panel title gives the step's fitted and leave-one-out errors before and after.
    ``loop_step_errors``: the mean relative error after each step, fitted and leave-one-speed-
    out (left), and the leave-one-out error at each speed after each step (right)."""
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    steps = j["steps"]
    observables = list(data.observables)
    assumed = j["settings"].get("assumed_sd_pct", 100 * ASSUMED_SD) / 100
    figs: dict[str, Any] = {}
    # At least two panels wide: one column alone (no effect chosen) clipped the title.
    fig = Figure(figsize=(3.3 * max(2, len(steps)) + 0.6, 3.1 * len(observables) + 0.5), dpi=110, layout="constrained")
    axes = fig.subplots(len(observables), len(steps), squeeze=False)
    for col, st in enumerate(steps):
        prev = steps[col - 1] if col else None
        for row, out in enumerate(observables):
            ax = axes[row][col]
            measured = np.asarray(data.columns[out], float)
            if out == "power_w" and data.power_sd is not None:
                sd = np.asarray(data.power_sd, float)
            else:
                sd = assumed * np.abs(measured)
            label, unit = OBSERVABLE_LABEL.get(out, (out, 1.0))
            measured, sd = unit * measured, unit * sd
            pred = unit * np.asarray(st["predicted"][out], float)
            pred_sd = unit * np.asarray(st["predicted_sd"][out], float)
            ax.errorbar(measured, pred, xerr=sd, yerr=pred_sd, fmt="o", capsize=3, color=f"C{col}")
            for s, x, y in zip(data.speeds, measured, pred):
                ax.annotate(f"{s:g}", (x, y), textcoords="offset points", xytext=(5, 3), fontsize=7)  # clear of the axis
            finite = np.concatenate([measured, pred[np.isfinite(pred)]])
            hi = 1.15 * float(np.nanmax(finite)) if len(finite) else 1.0
            ax.plot([0.0, hi], [0.0, hi], "k--", lw=0.8, label="1:1 (model = measurement)")
            ax.set(xlim=(0.0, hi), ylim=(0.0, hi), xlabel=f"measured {label}", ylabel=f"predicted {label}")
            ax.set_aspect("equal")
            ax.xaxis.set_major_locator(MaxNLocator(4))
            ax.yaxis.set_major_locator(MaxNLocator(4))
            if row == 0:
                what = "base model" if col == 0 else f"step {col}: + {st['added']}"
                errs = (f"error {st['error_pct']:.1f} %, LOO {st['loo_error_pct']:.1f} %" if prev is None else
                        f"error {prev['error_pct']:.1f} -> {st['error_pct']:.1f} %\nLOO {prev['loo_error_pct']:.1f} -> {st['loo_error_pct']:.1f} %")
                ax.set_title(f"{what}\n{errs}", fontsize=9)
            if row == 0 and col == 0:
                ax.legend(fontsize=7, loc="upper left")
    fig.suptitle("The loop, step by step: measured against predicted\n(labels: disc speed in r/min)"
                 + ("; no effect chosen" if len(steps) == 1 else ""), fontsize=10)
    figs["loop_steps"] = fig
    fig = Figure(figsize=(10.0, 4.0), dpi=110, layout="constrained")
    left, right = fig.subplots(1, 2)
    names = ["base" if k == 0 else f"+ {st['added']}" for k, st in enumerate(steps)]
    x = np.arange(len(steps))
    left.bar(x - 0.2, [st["error_pct"] for st in steps], 0.4, label="fitted")
    left.bar(x + 0.2, [st["loo_error_pct"] for st in steps], 0.4, label="leave-one-speed-out")
    left.set_xticks(x, names, fontsize=8)
    left.set(ylabel="mean relative error [%]", title="Error after each step (mean over speeds and observables)")
    left.legend(fontsize=8)
    for k, st in enumerate(steps):
        by_speed = st["loo_error_by_speed_pct"]
        right.plot([float(v) for v in by_speed], list(by_speed.values()), "o-", label=names[k])
    right.set(xlabel="disc speed [r/min]", ylabel="leave-one-speed-out error [%]", title="Leave-one-out error at each speed, per step")
    right.set_ylim(bottom=0.0)
    right.legend(fontsize=8)
    figs["loop_step_errors"] = fig
    return figs


def write_figures(result: LoopResult, out: str | Path) -> list[Path]:
    """Residual against speed before and after, measured against predicted, and the forward
    selection's steps (``step_figures``) (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    j = result.to_json()
    s = result.data.speeds
    measured = result.data.columns["power_w"]
    sd = result.data.power_sd if result.data.power_sd is not None else ASSUMED_SD * measured
    paths = []
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.errorbar(s, measured - np.array(j["predicted_before_w"]), yerr=sd, fmt="o-", label="before (base model)")
    after = " + ".join(e["effect"] for e in j["effects"]) or j["effect"]
    ax.errorbar(s + 3, measured - np.array(j["predicted_after_w"]), yerr=sd, fmt="s-", label=f"after ({after})")
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xlabel("disc speed [r/min]")
    ax.set_ylabel("measured - model power [W]")
    ax.legend()
    ax.set_title("Power residual against speed")
    fig.tight_layout()
    paths.append(out / "loop_residual.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.errorbar(measured, j["predicted_before_w"], xerr=sd, fmt="o", label="before")
    ax.errorbar(measured, j["predicted_after_w"], xerr=sd, fmt="s", label="after")
    lim = [0, 1.1 * max(measured.max(), max(j["predicted_before_w"]), max(j["predicted_after_w"]))]
    ax.plot(lim, lim, "k--", lw=0.8)
    ax.set_xlabel("measured power [W]")
    ax.set_ylabel("predicted power [W]")
    ax.legend()
    fig.tight_layout()
    paths.append(out / "loop_measured_vs_predicted.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)
    for name, fig in step_figures(j, result.data).items():
        paths.append(out / f"{name}.png")
        fig.savefig(paths[-1])
    return paths
