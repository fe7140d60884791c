"""The report's markdown sections: ``SECTIONS`` is the list of functions ``section(study) ->
markdown``, in order; append to it to add a section."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

from .. import analysis, paper
from .study import Study
from .summary import RUNS_CSV, _sensitivity, build_summary, max_residual, powers, run_effects, run_power


def _f(v: Any, spec: str = ".3g") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return format(v, spec)


def _table(head: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def _img(study: Study, fig_id: str, alt: str) -> str:
    return f"![{alt}]({study.figures[fig_id]})" if fig_id in study.figures else ""


def section_overview(study: Study) -> str:
    s = study.settings
    all_runs = [r for _, r in study.runs]
    dts = sorted({r.summary["dt"] for r in all_runs})
    sm = build_summary(study)
    speeds = [m.speed_rpm for m in study.measured]
    unreachable = [n for n in speeds if study.calibration.per_speed[0.0][n].status == "above_range"]
    too_high = [n for n in speeds if study.calibration.per_speed[0.0][n].status == "below_range"]
    lines = [
        "# planetmill reproduces Guzman et al. (2015), *Application of PFC3D to simulate a planetary ball mill*",
        "",
        f"Preset **{s.name}**: {study.n_runs} runs in all ("
        + ", ".join(f"{g['runs']} {g['purpose']}" for g in run_groups(study))
        + f"; see 'Definitions and runs'), {_f(s.seconds, 'g')} s milled per run of the calibration after "
        f"{_f(s.settle_seconds, 'g')} s of settling, {_f(s.long_seconds, 'g')} s for the long run at "
        f"{study.long_run.config.speed_rpm:g} r/min; time step dt = {_f(dts[0], '.3g')}"
        + (f" to {_f(dts[-1], '.3g')}" if dts[-1] != dts[0] else "")
        + f" s (recommended dt for each V); series sampled every {_f(s.sample_interval, 'g')} s; the runs took "
        f"{study.wall_seconds:.0f} s of wall time (the command prints its total, writing this report included). Largest energy-balance residual of any of the {study.n_runs} runs: "
        f"{_f(max_residual(study), '.2e')} of the wall work (every run is listed in the last section and in {RUNS_CSV}).",
        "",
        "## Findings",
        "",
    ]
    if unreachable:
        lines.append(
            f"- **Power: planetmill disagrees with the paper.** At {', '.join(f'{n:g}' for n in unreachable)} r/min "
            "no viscous damping in the grid's range reaches the measured power: in planetmill the power *falls* as V grows "
            "(as the paper's §3.1.2 says it does in PFC3D), and even V = 0 stays below the measurement. The paper reached "
            "81.6-264 W with V = 0-1.2; planetmill reaches at most "
            + ", ".join(f"{_f(sm[f'{n:g}']['curve_power_w'], '.0f')} W at {n:g}" for n in unreachable)
            + " r/min. Calibrating V cannot close this gap, so the per-speed V values of Table 2 do not carry over."
        )
    if too_high:
        lines.append(
            f"- At {', '.join(f'{n:g}' for n in too_high)} r/min even the largest V in the grid gives more than the "
            "measured power: the grid's range is too narrow there."
        )
    if not unreachable and not too_high:
        lines.append("- **Power:** every measured power is reached by some V in the grid's range.")
    pu = sm.get("power_law_power_undamped")
    if pu:
        pm = sm["power_law_power_measured"]["exponent"]
        text = (
            f"- The undamped simulated power grows as n^{pu['exponent']:.2f} with speed, the measured power as "
            f"n^{pm:.2f} (linear fit R^2 = {sm['measured_power_linear']['r2']:.3f})."
        )
        if pu["exponent"] > pm + 0.5:
            text += (
                " Balls thrown about by the bowl dissipate roughly m (R w)^2 w, i.e. ~n^3; a draw that grows like n is "
                "what a constant-torque loss in the drive train gives (P = T w). So the measured power looks mostly like "
                "drive-train loss, far more than the paper's fixed 10 %, at the lower speeds: the missing effect is outside "
                "the charge, and a damping coefficient fitted per speed only absorbs it."
            )
        lines.append(text)
    sens_speed = 400.0 if 400.0 in study.calibration.curves else max(study.calibration.curves)
    lo_v, hi_v = min(s.viscous_grid), max(s.viscous_grid)
    r_lo, r_hi = study.grid_record(sens_speed, lo_v), study.grid_record(sens_speed, hi_v)
    if r_lo is not None and r_hi is not None:
        a, b = analysis.power_split(r_lo.summary), analysis.power_split(r_hi.summary)
        lines.append(
            f"- **Where the power goes** (at {sens_speed:g} r/min): with V = {lo_v:g}, local damping takes "
            f"{100 * a['local_damping_fraction']:.0f} % of the wall work, friction {100 * a['friction_fraction']:.0f} %, "
            f"the dashpots {100 * (a['viscous_normal_fraction'] + a['viscous_shear_fraction']):.0f} %; with V = {hi_v:g}: "
            f"local damping {100 * b['local_damping_fraction']:.0f} %, friction {100 * b['friction_fraction']:.1f} %, dashpots "
            f"{100 * (b['viscous_normal_fraction'] + b['viscous_shear_fraction']):.0f} %. PFC's local damping (not "
            "frame-invariant, acting on the bowl-driven accelerations) is a large sink in this mill; viscous damping "
            "lowers the power, likely because damped balls follow the wall more and are thrown less (a reading, not measured here)."
        )
    kf = sm["power_law_kinetic"]
    ke = [sm[f"{n:g}"]["kinetic_per_ball_j"] for n in speeds]
    lo_k, hi_k = paper.KINETIC_RANGE_J
    verdict = "agrees" if 0.5 * lo_k <= min(ke) and max(ke) <= 1.5 * hi_k else "differs"
    lines.append(
        f"- **Kinetic energy per ball {verdict}**: {_f(min(ke), '.3f')}-{_f(max(ke), '.3f')} J over "
        f"{speeds[0]:g}-{speeds[-1]:g} r/min (paper 0.01-0.07 J), a power law with exponent {kf['exponent']:.2f} and "
        f"R^2 = {kf['r2']:.3f} (paper 0.98). Most of it is the bowl's own translation, 1/2 m (R w)^2, which is why the lab "
        "figure hardly depends on the damping; the energy relative to the bowl, which drives impacts, is smaller."
    )
    ff = [sm[f"{n:g}"]["friction_fraction"] for n in speeds]
    lines.append(
        f"- **Friction share** at the calibrated V: {', '.join(_f(100 * x, '.1f') for x in ff)} % at "
        f"{', '.join(f'{n:g}' for n in speeds)} r/min (paper "
        f"{', '.join(_f(100 * r.friction_fraction, '.1f') for r in study.model_table if r.speed_rpm in speeds)} %). "
        "Like the paper's, these come from the calibrated runs, so they inherit the calibration's disagreement."
    )
    if s.name != "full":
        lines.append(f"- These are **{s.name}** runs: short averages, noisy numbers. Run without `--{s.name}` for the full study.")
    return "\n".join(lines)


def section_bowl_motion(study: Study) -> str:
    w = 2 * math.pi * 200 / 60
    return "\n".join([
        "## Bowl motion (Fig. 5)",
        "",
        (f"The bowl centre moves on a circle of R = {study.base.disc_radius * 1e3:g} mm; at 200 r/min its speed is "
        f"R w = {study.base.disc_radius * w:.3f} m/s (paper Fig. 5: the same sine and cosine components). "
        f"Kinematics reading: `{study.base.kinematics}`."),
        "",
        _img(study, "5", "Fig. 5"),
    ])


def section_calibration(study: Study) -> str:
    cal = study.calibration
    sm = build_summary(study)
    rows = []
    for m in study.measured:
        n = m.speed_rpm
        c = cal.per_speed[0.0][n]
        pr = study.model_row(n)
        d = sm[f"{n:g}"]
        vtxt = f"{c.viscous:.3f} ± {_f(c.viscous_err, '.3f')}" if c.status == "root" else f"{c.viscous:.3f} (closest; target {c.status.replace('_', ' ')})"
        rows.append([
            f"{n:g}", _f(pr.viscous_normal if pr else None, "g"), vtxt,
            _f(pr.model_power_w if pr else None, "g"), f"{d['power_steady_w']:.1f} ± {_f(d['power_steady_sem_w'], '.1f')}",
            _f(d["power_steady_w"] - pr.model_power_w if pr else None, "+.1f"), f"{m.power_w:g}",
            _f(pr.relative_error_pct if pr else None, "g"), _f(d["relative_error_pct"], "+.1f"),
        ])
    loss_rows = []
    for m in study.measured:
        n = m.speed_rpm
        a, b = cal.per_speed[0.0][n], cal.per_speed[paper.MECHANICAL_LOSS][n]
        loss_rows.append([
            f"{n:g}",
            f"{a.target_w:.1f}", f"{a.viscous:.3f} {'± ' + _f(a.viscous_err, '.3f') if a.reachable else '(' + a.status + ')'}",
            f"{a.power_w:.1f} ± {a.power_err_w:.1f}", _f(a.relative_error_pct, "+.1f"),
            f"{b.target_w:.1f}", f"{b.viscous:.3f} {'± ' + _f(b.viscous_err, '.3f') if b.reachable else '(' + b.status + ')'}",
            f"{b.power_w:.1f} ± {b.power_err_w:.1f}", _f(b.relative_error_pct, "+.1f"),
        ])
    g_rows = []
    for loss, g in cal.global_fit.items():
        for ps in g.per_speed:
            g_rows.append([
                f"{100 * loss:g} %", f"{g.viscous:.3f} {'± ' + _f(g.viscous_err, '.3f') if not g.on_bound else '(on bound)'}",
                f"{ps['speed_rpm']:g}", f"{ps['target_w']:.1f}", f"{ps['power_w']:.1f} ± {ps['power_err_w']:.1f}",
                _f(ps["relative_error_pct"], "+.1f"),
            ])
    gv_runs = [[f"{n:g}", f"{r.config.viscous_normal:g}", f"{run_power(r)[0]:.1f} ± {_f(run_power(r)[1], '.1f')}"]
               for n, r in study.global_runs.items()]
    curve_rows = [[f"{n:g}", ", ".join(f"{v:g}" for v in c.viscous), ", ".join(f"{p:.1f}±{e:.2g}" for p, e in zip(c.power_w, c.power_sem_w)),
                   f"{c.degree}, {c.scale:g}", _f(c.chi2_dof, ".2f"), _f(c.birge, ".2f")] for n, c in cal.curves.items()]
    return "\n".join([
        "## Power calibration (Table 2, Fig. 6)",
        "",
        ("V = V_dn = V_ds fitted per speed with L_d = 0.4, as the paper did, to the measured power. Every power here is "
        "a **steady power** (see Definitions) ± its standard error; a smooth curve of it against V (weighted by 1/SEM^2, "
        "docs/reproduce.md) is fitted per speed and solved for the target by Brent's method; the "
        "uncertainty of V is the curve's error over its slope. Where no V in the range gives the target, the table says "
        "so and gives the closest V (bounded minimiser) and the error left. 'planetmill steady power' is a separate run at the "
        "calibrated V (rounded to 4 decimals). Relative errors: (planetmill steady - measured) / measured; the paper's column "
        "is unsigned. No mechanical loss in this table (the paper's relative errors match the raw measurements)."),
        "",
        _table(["speed r/min", "paper V", "planetmill V", "paper power W", "planetmill steady power W", "difference W",
                "measured W", "paper error %", "planetmill error %"], rows),
        "",
        "### With and without the paper's 10 % mechanical loss (curve values)",
        "",
        _table(["speed", "target W (0 %)", "V (0 %)", "steady curve W", "error %", "target W (10 %)", "V (10 %)", "steady curve W", "error %"], loss_rows),
        "",
        "### One V for all speeds",
        "",
        ("The paper found no single V that works (over 40 % error at 300 r/min). planetmill's global V minimises the sum of "
        "squared relative errors over the speeds:"),
        "",
        _table(["loss", "global V", "speed", "target W", "steady curve W", "error %"], g_rows),
        "",
        "Runs at the global V (no loss):",
        "",
        _table(["speed", "V", "steady power W"], gv_runs),
        "",
        "### Calibration grid",
        "",
        _table(["speed", "V grid", "steady power W ± SEM", "degree, V0", "chi^2/dof", "error scale"], curve_rows),
        "",
        _img(study, "cal", "calibration curves"),
        "",
        _img(study, "6", "Fig. 6"),
        "",
        ("*Fig. 6: error bars are the steady power's standard error. The two V = 0 curves differ by their runs, not by "
         "the model: the purple + points are the calibration's own runs at V = 0, the green crosses the loop's fit "
         "(one V for all speeds, on its bound at V = 0 when the data push it there) read off a response surface "
         "fitted to its shorter design runs, which continue a milled charge (section 'Closing the loop').*"
         if study.loop is not None else "*Fig. 6: error bars are the steady power's standard error.*"),
        "",
        (f"Linear fit of planetmill's calibrated power vs speed: R^2 = {sm['power_linear']['r2']:.3f} "
        f"(paper's measured power: R^2 {paper.POWER_LINEAR_R2}; the shipped measured values give "
        f"{sm['measured_power_linear']['r2']:.3f})."),
    ])


def section_sensitivity(study: Study) -> str:
    sens = _sensitivity(study)
    row4 = study.model_row(400.0)
    rows = []
    for v, d in sens.items():
        paper_p = row4.model_power_w if row4 and float(v) == row4.viscous_normal else None
        rows.append([v, _f(paper_p, "g"), f"{d['power_steady_w']:.1f} ± {_f(d['power_steady_sem_w'], '.1f')}",
                     f"{d['power_mean_w']:.1f} ± {_f(d['power_mean_sem_w'], '.1f')}",
                     _f(d["power_steady_w"] - paper_p if paper_p else None, "+.1f")])
    return "\n".join([
        "## Sensitivity to the viscous damping (Fig. 7)",
        "",
        ("Power at 400 r/min, L_d = 0.4. The paper gives the power only at its calibrated V = 0.6 (147 W, Table 2); its "
        "text says that more damping lowers the power, which planetmill reproduces in direction, not in size."),
        "",
        _table(["V", "paper W", "planetmill steady W", "planetmill mean W", "difference (steady) W"], rows),
        "",
        _img(study, "7", "Fig. 7"),
    ])


def section_kinetic(study: Study) -> str:
    sm = build_summary(study)
    rows = []
    for m in study.measured:
        d = sm[f"{m.speed_rpm:g}"]
        rows.append([f"{m.speed_rpm:g}", f"{d['kinetic_per_ball_j']:.4f}", f"{d['kinetic_rel_per_ball_j']:.4f}", f"{d['bowl_translation_ke_j']:.4f}"])
    kf = sm["power_law_kinetic"]
    return "\n".join([
        "## Kinetic energy (Figs. 10, 11)",
        "",
        ("Time mean of the total kinetic energy (translation + rotation, Eq. 7) over the run, per ball, at the calibrated V. "
        "The paper gives no table, only the range 0.01-0.07 J and a power law with R^2 = 0.98."),
        "",
        _table(["speed r/min", "lab J", "relative to bowl J", "1/2 m (R w)^2 J"], rows),
        "",
        _table(["fit", "paper", "planetmill", "difference"], [
            ["exponent b of E = a n^b", "not given", f"{kf['exponent']:.2f} ± {_f(kf['exponent_err'], '.2f')}", "n/a"],
            ["R^2 (log space)", f"{paper.KINETIC_POWER_LAW_R2}", f"{kf['r2']:.3f}", _f(kf["r2"] - paper.KINETIC_POWER_LAW_R2, "+.3f")],
            ["range J", "0.01-0.07", f"{min(r[1] for r in rows)}-{max(r[1] for r in rows)}", ""],
        ]),
        "",
        _img(study, "11", "Fig. 11"),
        "",
        _img(study, "10", "Fig. 10"),
    ])


def section_friction(study: Study) -> str:
    sm = build_summary(study)
    rows, split_rows = [], []
    for m in study.measured:
        n = m.speed_rpm
        d = sm[f"{n:g}"]
        pr = study.model_row(n)
        rows.append([f"{n:g}", _f(100 * pr.friction_fraction if pr else None, ".1f"), f"{100 * d['friction_fraction']:.1f}",
                     _f(100 * (d["friction_fraction"] - pr.friction_fraction) if pr else None, "+.1f"),
                     _f(pr.friction_power_w if pr else None, ".1f"), f"{d['friction_power_w']:.2f}"])
        sp = d["power_split_w"]
        split_rows.append([f"{n:g}", f"{sp['input_w']:.1f}", f"{sp['friction_w']:.2f}", f"{sp['viscous_normal_w']:.2f}",
                           f"{sp['viscous_shear_w']:.2f}", f"{sp['local_damping_w']:.2f}",
                           f"{sp['rolling_w'] + sp['air_drag_w'] + sp['charge_damping_w']:.2f}", f"{sp['gravity_w']:.2f}",
                           f"{sp['stored_w']:.2f}", f"{sp['residual_w']:.2e}"])
    return "\n".join([
        "## Friction and the split of the input power (Figs. 12, 13)",
        "",
        ("Friction power is the friction work (Eq. 8) over the milled time, at the calibrated V; the paper's friction power "
        "is its fraction times its model power."),
        "",
        _table(["speed r/min", "paper friction %", "planetmill friction %", "difference (points)", "paper friction W", "planetmill friction W"], rows),
        "",
        ("Where the wall power goes (W, mean over the run; 'stored' is the growth of kinetic + strain energy, the "
        "start-up transient; input + gravity = sinks + stored + residual):"),
        "",
        _table(["speed", "input", "friction", "viscous normal", "viscous shear", "local damping", "other sinks", "gravity",
                "stored", "residual"], split_rows),
        "",
        _img(study, "13", "Fig. 13"),
        "",
        _img(study, "12", "Fig. 12"),
    ])


def section_picture(study: Study) -> str:
    return "\n".join([
        "## The balls in the bowl (Figs. 2, 8)",
        "",
        (f"Positions in the bowl frame over {study.settings.picture_revolutions:g} disc revolution(s) at "
        f"{study.picture.config.speed_rpm:g} r/min (top and side views)."),
        "",
        _img(study, "8", "Figs. 2/8"),
    ])


def _pm(value: float, err: float) -> str:
    return f"{_f(value, '.1f')} ± {_f(err, '.1f')}"


def section_runs(study: Study) -> str:
    rows = []
    for purpose, r in study.runs:
        pw = powers(r)
        rows.append([purpose, f"{r.config.speed_rpm:g}", r.config.kinematics, f"{r.config.n_balls}", f"{r.config.viscous_normal:g}",
                     run_effects(r), f"{r.summary['dt']:.3g}", f"{r.seconds:g}", _pm(pw["power_mean_w"], pw["power_mean_sem_w"]),
                     _pm(pw["power_steady_w"], pw["power_steady_sem_w"]), f"{r.summary['energy_residual']:.2e}",
                     "yes" if r.reused else "no"])
    ps = study.picture.summary
    rows.append(["ball picture", f"{ps['speed_rpm']:g}", ps["kinematics"], f"{ps['n_balls']}", f"{ps['viscous_normal']:g}",
                 "-", f"{ps['dt']:.3g}", f"{ps['seconds']:.3g}", _pm(ps["power_w"], ps.get("power_sem_w", float("nan"))), "n/a",
                 f"{ps['energy_residual']:.2e}", "no"])
    return "\n".join([
        "## Every run",
        "",
        (f"All {study.n_runs} runs of this report, also in [{RUNS_CSV}]({RUNS_CSV}) (one line each, every setting that "
        "differs between them; 'other settings' lists those not at the paper's values: the loop's effect parameters, L_d, "
        "the placement seed, and a milled start, the charge a run continued). Energy-balance residual as defined in "
        "'Definitions and runs', at the end of the run."),
        "",
        _table(["purpose", "speed r/min", "kinematics", "balls", "V", "other settings", "dt s", "milled s", "mean power W",
                "steady power W", "residual", "reused"], rows),
    ])


def run_groups(study: Study) -> list[dict[str, Any]]:
    """The runs by purpose, in the order they first appear: count, milled time, dt range,
    largest residual."""
    groups: dict[str, list[Any]] = {}
    for purpose, r in study.runs:
        groups.setdefault(purpose, []).append(r)
    out = []
    for purpose, rs in groups.items():
        out.append({"purpose": purpose, "runs": len(rs), "seconds": sorted({r.seconds for r in rs}),
                    "dt": (min(r.summary["dt"] for r in rs), max(r.summary["dt"] for r in rs)),
                    "max_residual": max(r.summary["energy_residual"] for r in rs)})
    ps = study.picture.summary
    out.append({"purpose": "ball picture", "runs": 1, "seconds": [ps["seconds"]], "dt": (ps["dt"], ps["dt"]),
                "max_residual": ps["energy_residual"]})
    return out


#: Which power each section's tables show (the vocabulary of docs/model.md, 'Power').
POWER_USED = {
    "calibration grid": "steady (compared with the measured power)",
    "calibrated / global V": "steady (compared with the measured power)",
    "long run": "time series (Figs. 10, 12)",
    "loop design": "the loop's fitted model power (docs/loop.md)",
    "loop direct runs": "steady (the loop's model at its fits, run to check them: docs/loop.md)",
    "Burgio comparison": "mean (the Burgio table's 'DEM mean power')",
    "ball picture": "positions only",
}


def section_definitions(study: Study) -> str:
    """One set of definitions for the whole report, and what every group of runs is."""
    rows = [[g["purpose"], f"{g['runs']}", ", ".join(f"{x:.3g}" for x in g["seconds"]),
             f"{g['dt'][0]:.3g}" + (f"-{g['dt'][1]:.3g}" if g["dt"][1] != g["dt"][0] else ""), f"{g['max_residual']:.2e}",
             POWER_USED.get(g["purpose"], "")] for g in run_groups(study)]
    return "\n".join([
        "## Definitions and runs",
        "",
        ("- **Mean power** (`power_w` = `power_mean_w` in summary.json and every planetmill output): wall work over the "
        "whole milled time, start-up included: the paper's definition."),
        ("- **Steady power** (`power_steady_w`): the power after the start-up, cut off where the series is found to "
        "become stationary (`steady_start_s`), ± its standard error from the statistical inefficiency (docs/model.md). "
        "Every comparison with a measured power uses the steady power."),
        ("- A run of a few tenths of a second is mostly start-up, so its mean power can be several times its steady "
        "power; powers of the same setting from groups with different milled times or definitions differ for that "
        "reason (the loop's and the Burgio comparison's runs are shorter than the calibration's, to keep the report's "
        "cost down)."),
        "",
        "Symbols and words, defined once for the whole report:",
        "",
        ("- **V** = V_dn = V_ds: the viscous damping, PFC's critical-damping ratio of the normal (**V_dn**) and shear "
         "(**V_ds**) contact dashpots; **L_d**: PFC's local damping coefficient (docs/model.md §4-5)."),
        ("- **E_w**: the work of the bowl's walls on the balls (the input); **W_g**: the work of gravity; **dE_k**, "
         "**dE_s**: the change of the kinetic and the contact-spring (strain) energy; **E_f**, **E_v**, **E_l**: the energy "
         "dissipated by friction, by the viscous dashpots and by local damping. The energy-balance residual is "
         "|E_w + W_g - (dE_k + dE_s + E_f + E_v + E_l)| / E_w."),
        ("- **chi^2/dof**: a fit's chi-square per degree of freedom (about 1 when the scatter is what the errors say)."),
        ("- **AICc**: Akaike's information criterion with its small-sample correction, chi^2 + 2k + 2k(k+1)/(n-k-1) for k "
         "parameters fitted to n measured values; lower is better, and the loop counts a difference of more than 2. It "
         "needs n >= k + 2."),
        ("- **Leave-one-out** (leave-one-speed-out) error: the mean relative error of predicting each speed from a fit "
         "made without it."),
        ("- **Likelihood ratio**: the drop of chi^2 when an effect is added; its p-value (the chi-bar-square reference "
         "of Self & Liang 1987, since 'off' is on a bound) says whether the data exclude the effect being off."),
        ("- **Catch-all**: a fitted effect whose size lies outside the range its physical reading allows: it absorbs "
         "whatever the model lacks rather than measuring that effect."),
        "",
        _table(["purpose", "runs", "milled s", "dt s", "largest residual", "power shown"], rows),
    ])


def section_loop(study: Study) -> str:
    """The loop on the paper's measured power."""
    from ..loop import format_report
    from ..loop.report import format_param

    if study.loop is None:
        return ""
    j = study.loop.to_json()
    rows = [
        [c["effect"], _f(c["error_pct"], ".1f"), _f(c["loo_error_pct"], ".1f"), _f(c["aicc"], ".1f"),
         ", ".join(f"{k} = {format_param(v).replace(' +- ', ' ± ')}" for k, v in c["params"].items())]
        for c in j["candidates"]
    ]
    by_speed = [
        [k, _f(j["measured_w"][i], ".1f"), _f(j["predicted_before_w"][i], ".1f"), _f(j["error_before_by_speed_pct"][k], ".1f"),
         _f(j["predicted_after_w"][i], ".1f"), _f(j["error_after_by_speed_pct"][k], ".1f")]
        for i, k in enumerate(j["error_before_by_speed_pct"])
    ]
    return "\n".join([
        "## Closing the loop: the effect the model lacks",
        "",
        ("The paper needed a different viscous damping at every speed and still missed 500 r/min by 28 %. "
        "`planetmill loop` fits the paper's model with ONE V for all speeds (L_d = 0.4), reads the residual, "
        "then refits with each candidate missing effect and scores it by AICc and leave-one-speed-out error "
        f"(design runs of {j['settings']['seconds']:g} s, each continuing the base model's charge milled "
        f"{j['settings'].get('premill_seconds', 0):g} s at its speed, so that steady values are compared; see docs/loop.md)."),
        "",
        _table(["candidate", "error %", "leave-one-out %", "AICc", "fitted parameters"], rows),
        "",
        _table(["speed r/min", "measured W", "before W", "before error %", f"after ({' + '.join(e['effect'] for e in j.get('effects', [])) or j['effect']}) W", "after error %"], by_speed),
        "",
        (f"**Effect chosen: {j['effect']}" + (f" (then {', '.join(e['effect'] for e in j.get('effects', [])[1:])})"
                                                if len(j.get("effects", [])) > 1 else "") + f".** Mean error {j['error_before_pct']:.1f} % before, {j['error_after_pct']:.1f} % after; "
        f"leave-one-speed-out {j['loo_error_before_pct']:.1f} % before, {j['loo_error_after_pct']:.1f} % after."),
        "",
        *_loop_extras(j),
        "```",
        format_report(study.loop),
        "```",
        "",
        _img(study, "loop_residual", "Power residual against speed, before and after"),
        "",
        _img(study, "loop_measured_vs_predicted", "Measured against predicted power"),
        "",
        (f"*Both figures: error bars are the measurement's sd ({j['settings'].get('assumed_sd_pct', 3):g} % of the measured "
         "power where the data give none); the likelihood also carries the response surface's sd and the model error "
         f"({j['settings'].get('model_error_pct', 3):g} % of each measured value), which are not drawn.*"),
        "",
        _img(study, "loop_steps", "The loop step by step: measured against predicted"),
        "",
        ("*The loop step by step: one column per forward-selection step (the base model, then each effect added), one row "
         "per measured observable; each point is one speed (labelled in r/min), measured (x, with its sd) against the "
         "step's model (y, with the surface's sd); the dashed line is model = measurement. The titles give the mean "
         "relative error and the leave-one-speed-out error before and after the step.*" if "loop_steps" in study.figures else ""),
        "",
        _img(study, "loop_step_errors", "Error after each step"),
        "",
        ("*Left: mean relative error after each step, fitted and leave-one-speed-out (mean over speeds and observables). "
         "Right: the leave-one-speed-out error at each speed after each step.*" if "loop_step_errors" in study.figures else ""),
    ])


def _cell(v: Any) -> str:
    if isinstance(v, float):
        return _f(v, ".3g")
    if isinstance(v, dict):
        return ", ".join(f"{k} = {_cell(x)}" for k, x in v.items())
    if isinstance(v, (list, tuple)):
        return ", ".join(_cell(x) for x in v)
    return str(v)


def _loop_extras(j: dict[str, Any]) -> list[str]:
    """The loop's forward steps, the effects it kept and the measurement that would best tell
    the candidates apart, where the loop's JSON has them (older loops do not)."""
    out: list[str] = []
    steps = j.get("steps")
    if steps:
        rows = []
        for i, st in enumerate(steps):
            prev = steps[i - 1] if i else st
            params = st.get("params") or {}
            rows.append([f"{i}", _cell(st.get("added")),
                         f"{_f(prev.get('error_pct'), '.1f')} → {_f(st.get('error_pct'), '.1f')}" if i else _f(st.get("error_pct"), ".1f"),
                         f"{_f(prev.get('loo_error_pct'), '.1f')} → {_f(st.get('loo_error_pct'), '.1f')}" if i else _f(st.get("loo_error_pct"), ".1f"),
                         _f(st.get("aicc"), ".1f"),
                         ", ".join(f"{k} = {v['value']:.3g} ({v['ci95'][0]:.3g} .. {v['ci95'][1]:.3g})" for k, v in params.items()
                                   if isinstance(v, dict) and "ci95" in v)])
        out += [("Forward selection, one effect added per step (errors before → after the step; parameters with their "
                "95 % profile intervals):"), "",
                _table(["step", "added", "error %", "leave-one-out %", "AICc", "parameters (95 %)"], rows), ""]
        pushed = [(i, b) for i, st in enumerate(steps) for b in st.get("base_on_bound") or []]
        for i, b in pushed:
            out += [(f"Step {i} pushed {b['param']} onto its {b['side']} bound ({b['value']:.3g}): the model still lacks "
                    "something, so the selection took a further step."), ""]
        if j.get("still_missing"):
            out += [f"**{j['still_missing'][0].upper()}{j['still_missing'][1:]}.**", ""]
    effects = j.get("effects")
    if effects:
        if isinstance(effects, list) and all(isinstance(e, dict) for e in effects):
            keys = list(dict.fromkeys(k for e in effects for k in e))
            out += ["Effects kept:", "", _table(keys, [[_cell(e.get(k)) for k in keys] for e in effects]), ""]
        elif isinstance(effects, dict) and all(isinstance(e, dict) for e in effects.values()):
            keys = list(dict.fromkeys(k for e in effects.values() for k in e))
            out += ["Effects kept:", "", _table(["effect", *keys], [[name, *[_cell(e.get(k)) for k in keys]] for name, e in effects.items()]), ""]
        else:
            out += [f"Effects kept: {_cell(effects)}.", ""]
    nm = j.get("next_measurement")
    if nm:
        sep = nm.get("separation_sigma")
        predicted = nm.get("predicted_by_candidate", nm.get("predicted"))
        out += [f"**The measurement that would tell the candidates apart best:** {_cell(nm.get('quantity'))} at "
                f"{_cell(nm.get('condition'))}" + (f", where their predictions are {_f(sep, '.2g')} sigma apart" if sep is not None else "")
                + (f" ({_cell(predicted)})" if predicted else "") + ".", ""]
    return out


def section_burgio(study: Study) -> str:
    """The Burgio et al. (1991) analytic baseline beside the DEM (docs/burgio.md)."""
    return study.burgio_md


#: The report, in order: each function takes the Study and returns a markdown section.
SECTIONS: list[Callable[[Study], str]] = [
    section_overview,
    section_definitions,
    section_bowl_motion,
    section_calibration,
    section_sensitivity,
    section_kinetic,
    section_friction,
    section_picture,
    section_loop,
    section_burgio,
    section_runs,
]
