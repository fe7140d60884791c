"""The report's PNG figures (the paper's Figs. 2/8, 5, 6, 7, 10, 11, 12, 13 and the calibration
curves)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from .. import _core, analysis, paper
from .study import Study
from .summary import bowl_translation_ke, kinetic_fit, run_power


def _figure(w: float = 6.4, h: float = 4.0) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), dpi=110, layout="constrained")


def _save(study: Study, out: Path, fig_id: str, fig: Any, name: str | None = None) -> None:
    name = name or f"fig{fig_id}.png"
    fig.savefig(out / name)
    study.figures[fig_id] = name


def make_figures(study: Study, out: Path) -> None:
    """Write every PNG into ``out`` and list them in ``study.figures``."""
    s = study.settings
    # Fig. 5: bowl-centre velocity at 200 r/min over two disc revolutions.
    cfg = study.base.with_(speed_rpm=200.0)
    # From just after t = 0: the disc is at rest until milling starts, so the sample at t = 0
    # would draw a jump from 0 that the mill in motion does not have.
    t = np.linspace(0.0, 2 * 60.0 / 200.0, 401)[1:]
    bm = _core.bowl_motion(cfg.core_dict(), t)
    fig = _figure()
    ax = fig.subplots()
    ax.plot(t, bm["velocity_x"], label="$V_x$")
    ax.plot(t, bm["velocity_y"], label="$V_y$")
    ax.set(xlabel="time [s]", ylabel="bowl-centre velocity [m/s]", title="Fig. 5: bowl-centre velocity, 200 r/min")
    ax.legend()
    _save(study, out, "5", fig)

    # Fig. 6: power vs speed.
    speeds = np.array([m.speed_rpm for m in study.measured])
    meas = np.array([m.power_w for m in study.measured])
    fig = _figure(6.4, 5.6)
    ax = fig.subplots()
    ax.plot(speeds, meas, "ks-", label="measured (paper)")
    ax.plot(speeds, meas * (1 - paper.MECHANICAL_LOSS), "k^:", label="measured x 0.9 (paper's loss)")
    rows = [study.model_row(n) for n in speeds]
    if all(rows):
        ax.plot(speeds, [r.model_power_w for r in rows], "bo--", label="paper's PFC3D, Table 2")  # type: ignore[union-attr]
    pc = [run_power(study.calibrated[n]) for n in speeds]
    ax.errorbar(speeds, [p for p, _ in pc], yerr=[e for _, e in pc], fmt="ro-", capsize=3,
                label="planetmill, calibrated V per speed (steady power ± its standard error)")
    v0 = [study.grid_record(n, min(s.viscous_grid)) for n in speeds]
    if all(v0):
        # Drawn above the calibrated points, which sit on it when the calibration reaches V = 0.
        ax.plot(speeds, [run_power(r)[0] for r in v0], "+:", color="tab:purple", ms=14, mew=2, zorder=3,
                label=f"planetmill, V = {min(s.viscous_grid):g}: calibration runs of {s.seconds:g} s (steady; the largest power)")
    if study.loop is not None:
        j = study.loop.to_json()
        loop_speeds = [float(k) for k in j["error_before_by_speed_pct"]]
        v = j["base_params"].get("viscous", {}).get("value")
        fitted = f"V = {v:.2g}" if v is not None and abs(v) > 1e-9 else "V = 0, on its bound"
        ax.plot(loop_speeds, j["predicted_before_w"], "gx--",
                label=f"planetmill, one V for all speeds ({fitted}): the loop's base fit, on its {j['settings']['seconds']:g} s design runs")
        if j["effect"] != "none":
            ax.plot(loop_speeds, j["predicted_after_w"], "gD-", lw=2, label=f"planetmill + {j['effect']} (the loop's effect)")
    ax.set(xlabel="disc speed [r/min]", ylabel="power [W]", title="Fig. 6: power draw vs speed")
    # Below the axes, so that no entry hides a line.
    fig.legend(loc="outside lower center", fontsize=7, ncols=1)
    _save(study, out, "6", fig)

    # Calibration curves (no paper figure): P(V) per speed with the targets.
    fig = _figure()
    ax = fig.subplots()
    for n, c in study.calibration.curves.items():
        vv = np.linspace(*c.bounds, 200)
        line = ax.plot(vv, c(vv), label=f"{n:g} r/min")[0]
        ax.errorbar(c.viscous, c.power_w, yerr=c.power_sem_w, fmt="o", color=line.get_color(), capsize=2)
        m = next(mm for mm in study.measured if mm.speed_rpm == n)
        ax.axhline(m.power_w, color=line.get_color(), ls=":", lw=1)
    ax.set(xlabel="$V_{dn} = V_{ds}$", ylabel="steady power [W]", title="Calibration: power vs viscous damping (dotted: measured)")
    ax.legend(fontsize=8)
    _save(study, out, "cal", fig)

    # Fig. 7: power over time, three V at 400 r/min: the whole range (the start-up included) and
    # a zoom on the steady part below it.
    sens_speed = 400.0 if 400.0 in study.calibration.curves else max(study.calibration.curves)
    fig = _figure(6.4, 6.0)
    full, zoom = fig.subplots(2, 1, sharex=True)
    tops = []
    for v in (0.0, 0.3, 0.6):
        r = study.grid_record(sens_speed, v)
        if r is None:
            continue
        tt, pp = analysis.running_power(r.series)
        bt, bp = analysis.block_powers(r.series, blocks=20)
        ps, _ = run_power(r)
        for ax in (full, zoom):
            line = ax.plot(tt, pp, label=f"V = {v:g}, cumulative / time")[0]
            ax.plot(bt, bp, ".", color=line.get_color(), alpha=0.6)
            if math.isfinite(ps):
                ax.axhline(ps, color=line.get_color(), ls=":", lw=1)
        tops.append(ps)
    full.set(ylabel="power [W]", title=f"Fig. 7: power over time, {sens_speed:g} r/min, $L_d$ = 0.4")
    full.legend(fontsize=8)
    finite = [t for t in tops if math.isfinite(t) and t > 0]
    if finite:
        zoom.set_ylim(0.0, 2.0 * max(finite))
    zoom.set(xlabel="time [s]", ylabel="power [W]", title="the same, zoomed on the steady part (dots: blocks; dotted: steady power)")
    zoom.title.set_fontsize(9)
    _save(study, out, "7", fig)

    # Fig. 10: total kinetic energy over time; Fig. 12: friction power over time.
    lr = study.long_run
    fig = _figure()
    ax = fig.subplots()
    ax.plot(lr.series["time"], lr.series["kinetic"], lw=0.6, label="lab frame (paper's)")
    ax.plot(lr.series["time"], lr.series["kinetic_rel"], lw=0.6, label="relative to the bowl")
    ax.set(xlabel="time [s]", ylabel="total kinetic energy [J]", title=f"Fig. 10: kinetic energy, {lr.config.speed_rpm:g} r/min")
    ax.legend(fontsize=8)
    _save(study, out, "10", fig)
    fig = _figure(6.4, 6.0)
    full, zoom = fig.subplots(2, 1, sharex=True)
    tt, fp = analysis.running_power(lr.series, "friction")
    bt, bp = analysis.block_powers(lr.series, "friction", blocks=40)
    for ax in (full, zoom):
        ax.plot(tt, fp, label="cumulative friction / time")
        ax.plot(bt, bp, ".", alpha=0.6, label="per block")
    steady_f = lr.summary.get("friction_power_steady_w", float("nan"))
    if math.isfinite(steady_f):
        for ax in (full, zoom):
            ax.axhline(steady_f, color="k", ls=":", lw=1, label="steady" if ax is full else None)
    full.set(ylabel="friction power [W]", title=f"Fig. 12: friction power, {lr.config.speed_rpm:g} r/min")
    full.legend(fontsize=8)
    half = fp[len(fp) // 2 :]
    if len(half) and np.isfinite(half).all() and half.max() > 0:
        zoom.set_ylim(0.0, 2.0 * float(half.max()))
    zoom.set(xlabel="time [s]", ylabel="friction power [W]", title="the same, zoomed on the steady part")
    zoom.title.set_fontsize(9)
    _save(study, out, "12", fig)

    # Fig. 11: kinetic energy per ball vs speed with the power law.
    kf = kinetic_fit(study)
    ke = [study.calibrated[n].summary["kinetic_per_ball_j"] for n in speeds]
    ker = [study.calibrated[n].summary["kinetic_rel_per_ball_j"] for n in speeds]
    fig = _figure()
    ax = fig.subplots()
    ax.plot(speeds, ke, "ro", label="planetmill, lab frame")
    xs = np.linspace(speeds.min(), speeds.max(), 100)
    ax.plot(xs, kf(xs), "r-", label=f"fit $E = {kf.a:.3g}\\,n^{{{kf.b:.2f}}}$, $R^2$ = {kf.r2:.3f}")
    ax.plot(speeds, ker, "gs", label="planetmill, relative to the bowl")
    ax.plot(speeds, [bowl_translation_ke(study.calibrated[n].config) for n in speeds], "k:", label="$\\frac{1}{2} m (R\\omega)^2$")
    ax.axhspan(*paper.KINETIC_RANGE_J, color="b", alpha=0.1, label="paper: 0.01-0.07 J")
    ax.set(xlabel="disc speed [r/min]", ylabel="kinetic energy per ball [J]", title="Fig. 11: kinetic energy per ball")
    ax.legend(fontsize=8)
    _save(study, out, "11", fig)

    # Fig. 13: friction power vs speed.
    fig = _figure()
    ax = fig.subplots()
    fsum = [study.calibrated[n].summary for n in speeds]
    ax.errorbar(speeds, [x.get("friction_power_steady_w", float("nan")) for x in fsum],
                yerr=[x.get("friction_power_steady_sem_w", float("nan")) for x in fsum], fmt="ro-", capsize=3,
                label="planetmill, calibrated V: steady ± standard error")
    ax.plot(speeds, [x["friction_power_w"] for x in fsum], "r+:", label="planetmill: mean over the run (start-up included)")
    if all(rows):
        ax.plot(speeds, [r.friction_power_w for r in rows], "bo--", label="paper (fraction x model power)")  # type: ignore[union-attr]
    ax.set(xlabel="disc speed [r/min]", ylabel="friction power [W]", title="Fig. 13: friction power vs speed")
    ax.legend(fontsize=8)
    _save(study, out, "13", fig)

    # Figs. 2/8: the balls in the bowl frame, top and side views, at four instants.
    pic = study.picture
    pos = pic.series["positions_bowl"]
    tp = pic.series["time"]
    cfgp = pic.config
    k = len(tp)
    fig = _figure(2.4 * k, 5.2)
    axes = fig.subplots(2, k, squeeze=False)
    from matplotlib.patches import Circle, Rectangle

    rb, hb, r = cfgp.bowl_radius, cfgp.bowl_height, cfgp.ball_radius
    motion = _core.bowl_motion(cfgp.core_dict(), np.maximum(np.asarray(tp, float), 0.0))
    bar = 0.01 if rb > 0.02 else 0.001  # a 10 mm scale bar (1 mm in a small bowl)
    for j in range(k):
        top, side = axes[0][j], axes[1][j]
        top.add_patch(Circle((0, 0), rb, fill=False, lw=1.5))
        side.add_patch(Rectangle((-rb, 0), 2 * rb, hb, fill=False, lw=1.5))
        for p in pos[j]:
            top.add_patch(Circle((p[0], p[1]), r, color="tab:orange", alpha=0.7))
            side.add_patch(Circle((p[0], p[2]), r, color="tab:orange", alpha=0.7))
        top.set(xlim=(-1.1 * rb, 1.1 * rb), ylim=(-1.1 * rb, 1.1 * rb), aspect="equal", title=f"t = {tp[j]:.3f} s", xticks=[], yticks=[])
        side.set(xlim=(-1.1 * rb, 1.1 * rb), ylim=(-0.05 * hb, 1.05 * hb), aspect="equal", xticks=[], yticks=[])
        # Where the disc centre lies, seen from the bowl centre in the bowl's turning axes.
        cx, cy = float(motion["centre_x"][j]), float(motion["centre_y"][j])
        a = float(motion["angle"][j])
        ux, uy = -cx, -cy
        dx, dy = math.cos(a) * ux + math.sin(a) * uy, -math.sin(a) * ux + math.cos(a) * uy
        norm = math.hypot(dx, dy) or 1.0
        dx, dy = dx / norm, dy / norm
        top.annotate("", xy=(0.95 * rb * dx, 0.95 * rb * dy), xytext=(0.0, 0.0),
                     arrowprops={"arrowstyle": "->", "color": "tab:blue", "lw": 1.2})
        top.text(0.5 * rb * dx, 0.5 * rb * dy, "disc\ncentre", color="tab:blue", fontsize=6, ha="center", va="center")
        for ax in (top, side):
            y0 = -1.05 * rb if ax is top else -0.03 * hb
            ax.plot([-rb, -rb + bar], [y0, y0], "k-", lw=2)
            # Beside the bar, clear of the bowl's outline above it.
            ax.text(-rb + 1.15 * bar, y0, f"{bar * 1e3:g} mm", fontsize=6, ha="left", va="center")
    axes[0][0].set_ylabel("top view (x-y)")
    axes[1][0].set_ylabel("side view (x-z)")
    fig.suptitle(f"Figs. 2/8: balls in the bowl frame, {cfgp.speed_rpm:g} r/min, V = {cfgp.viscous_normal:g} "
                 "(arrow: towards the disc centre)")
    _save(study, out, "8", fig)
    if study.loop is not None:
        loop_figures(study, out)


def loop_figures(study: Study, out: Path) -> None:
    """The loop's residual against speed and measured against predicted power, each with a
    title, the second with a labelled 1:1 line (the powers are the loop's fit, docs/loop.md);
    then the forward selection's steps (``planetmill.loop.step_figures``)."""
    j = study.loop.to_json()
    speeds = np.array([float(k) for k in j["error_before_by_speed_pct"]])
    measured = np.array(j["measured_w"], float)
    data = study.loop.data
    sd = np.asarray(data.power_sd, float) if getattr(data, "power_sd", None) is not None else np.full(len(measured), np.nan)
    if not np.isfinite(sd).any():
        sd = j["settings"].get("assumed_sd_pct", 3.0) / 100.0 * measured
    before, after = np.array(j["predicted_before_w"], float), np.array(j["predicted_after_w"], float)
    added = " + ".join(e["effect"] for e in j.get("effects", [])) or j["effect"]
    fig = _figure()
    ax = fig.subplots()
    ax.errorbar(speeds, measured - before, yerr=sd, fmt="o-", capsize=3, label="before: the paper's model, one V")
    if j["effect"] != "none":  # no effect chosen: 'after' is 'before'
        ax.errorbar(speeds + 3, measured - after, yerr=sd, fmt="s-", capsize=3, label=f"after: + {added}")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set(xlabel="disc speed [r/min]", ylabel="measured - model power [W]",
           title="The loop: power residual against speed, before and after" if j["effect"] != "none"
           else "The loop: power residual against speed (no effect chosen)")
    ax.legend(fontsize=8, title="error bars: the measurement's sd", title_fontsize=8)
    _save(study, out, "loop_residual", fig, "loop_residual.png")
    fig = _figure(5.2, 5.0)
    ax = fig.subplots()
    ax.errorbar(measured, before, xerr=sd, fmt="o", capsize=3, label="before: the paper's model, one V")
    if j["effect"] != "none":
        ax.errorbar(measured, after, xerr=sd, fmt="s", capsize=3, label=f"after: + {added}")
    hi = 1.1 * float(np.nanmax(np.concatenate([measured, before, after])))
    ax.plot([0.0, hi], [0.0, hi], "k--", lw=0.8, label="1:1 (model = measurement)")
    ax.set(xlim=(0.0, hi), ylim=(0.0, hi), aspect="equal", xlabel="measured power [W]", ylabel="predicted power [W]",
           title="The loop: measured against predicted power")
    ax.legend(fontsize=8, title="error bars: the measurement's sd", title_fontsize=8)
    _save(study, out, "loop_measured_vs_predicted", fig, "loop_measured_vs_predicted.png")
    # The forward selection, a panel per step, and the errors after each step (issue 16).
    from ..loop import step_figures

    for name, fig in step_figures(j, data).items():
        _save(study, out, name, fig, f"{name}.png")
