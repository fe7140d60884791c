"""Which time step do the observables a user reads need? (docs/validation.md, 'The time step
chosen on evidence').

For each case (dashpot mode, V = V_dn = V_ds, L_d, speed) and seed, one charge is milled 0.3 s
at today's default step (the restart-file workflow, ``MilledStart``), then continued at
dt = f * critical_dt for every fraction f of ``FRACTIONS`` and at the reference f = 0.1 / 4,
each for ``--seconds`` of milling. Each run's steady power, friction power, kinetic energy per
ball (lab and relative to the bowl), impact rates and mean impact energies, and its energy
residual, go to a JSON-lines file as it ends, so a study that is stopped resumes where it was.

``--report`` reads that file and prints, per case and fraction, each observable's difference
from the reference in per cent and in units of the difference's standard error, and which
fractions pass the rule of docs/validation.md:

    |x_f - x_ref| <= max(1 % of x_ref, 3 SE)    for every observable, and
    energy residual <= 0.5 % of the wall work,

where SE combines both sides' errors (each the larger of the seed scatter's and the runs' own
steady errors). Because the leapfrog's error is O(dt^2), the report also fits x(f) = a + b f^2
over all fractions per observable (weighted by the errors) and gives the bias b f^2 at each
fraction with its error: the test that uses every run at once.

    python benches/dt_study.py --seeds 2 --seconds 2 --workers 2
    python benches/dt_study.py --report [--figure docs/figures/dt_study.png]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np
from planetmill import InstabilityError, MillConfig, _core
from planetmill.simulate import MilledStart, milled_charge, simulate

#: Fractions of the critical step studied, and the reference (a quarter of the smallest).
FRACTIONS = (0.1, 0.2, 0.3, 0.45, 0.6, 0.8)
REFERENCE = FRACTIONS[0] / 4
#: Milled time of the shared start-up [s].
PREMILL_S = 0.3

#: The cases: a fraction of the 2 x 3 x 2 x 2 factorial (dashpot mode 0, 3; V 0, 0.3, 1;
#: L_d 0, 0.4; 200, 500 r/min) that holds every level of every factor, the paper's settings
#: (mode 0, L_d 0.4) and the loop's noisiest corner (mode 3, L_d 0, V 0) among them.
CASES: dict[str, dict[str, Any]] = {
    "m0 V0 Ld0.4 200": {"dashpot_mode": 0, "viscous_normal": 0.0, "viscous_shear": 0.0, "local_damping": 0.4, "speed_rpm": 200.0},
    "m0 V0 Ld0.4 500": {"dashpot_mode": 0, "viscous_normal": 0.0, "viscous_shear": 0.0, "local_damping": 0.4, "speed_rpm": 500.0},
    "m0 V0.3 Ld0.4 500": {"dashpot_mode": 0, "viscous_normal": 0.3, "viscous_shear": 0.3, "local_damping": 0.4, "speed_rpm": 500.0},
    "m0 V1 Ld0.4 200": {"dashpot_mode": 0, "viscous_normal": 1.0, "viscous_shear": 1.0, "local_damping": 0.4, "speed_rpm": 200.0},
    "m3 V0 Ld0 500": {"dashpot_mode": 3, "viscous_normal": 0.0, "viscous_shear": 0.0, "local_damping": 0.0, "speed_rpm": 500.0},
    "m3 V0.3 Ld0 200": {"dashpot_mode": 3, "viscous_normal": 0.3, "viscous_shear": 0.3, "local_damping": 0.0, "speed_rpm": 200.0},
    "m3 V1 Ld0 500": {"dashpot_mode": 3, "viscous_normal": 1.0, "viscous_shear": 1.0, "local_damping": 0.0, "speed_rpm": 500.0},
}

#: Observables compared: name -> (summary key, its standard error's key); the impact figures
#: are per second and per impact, their errors Poisson-like (see ``observables``).
STEADY = {
    "power_w": ("power_steady_w", "power_steady_sem_w"),
    "friction_power_w": ("friction_power_steady_w", "friction_power_steady_sem_w"),
    "kinetic_per_ball_j": ("kinetic_per_ball_steady_j", "kinetic_per_ball_steady_sem_j"),
    "kinetic_rel_per_ball_j": ("kinetic_rel_per_ball_steady_j", "kinetic_rel_per_ball_steady_sem_j"),
}
IMPACT_KINDS = ("ball_ball", "ball_wall")
#: Impacts counted as hits: impact energy 0.5 m_c v_n^2 at or above this [J]. Every contact is
#: an event, rattles included (docs/impacts.md), and how many rattles a resting ball makes
#: depends on the step; the hits and the energy they bring do not.
HIT_ENERGY_J = 1e-4
#: Rule of docs/validation.md.
RELATIVE_TOLERANCE = 0.01
SE_MULTIPLE = 3.0
RESIDUAL_LIMIT = 5e-3


def hits(stats: dict[str, Any], threshold_j: float = HIT_ENERGY_J) -> float:
    """Events of one kind with impact energy >= ``threshold_j`` (a decade edge of the histogram,
    10 bins per decade from ``energy_hist_min``)."""
    first = round(10 * math.log10(threshold_j / stats["energy_hist_min"]))
    return float(np.sum(stats["energy_hist"][first:]))


def observables(summary: dict[str, Any], impacts: dict[str, Any], seconds: float) -> dict[str, tuple[float, float]]:
    """Each observable's value and standard error for one run. Hit counts are treated as
    Poisson (rate error sqrt(N) / T), and so is the energy they bring (its error the flux /
    sqrt(N)): lower bounds, as collisions come in bursts; the seed scatter usually decides.
    Every contact's count (``*_contacts_per_s``) is kept to show the rattles' dependence on dt."""
    out = {name: (float(summary[v]), float(summary[e])) for name, (v, e) in STEADY.items()}
    for kind in IMPACT_KINDS:
        stats = {**impacts[kind], "energy_hist_min": impacts["energy_hist_min"]}
        n_hits = hits(stats)
        out[f"{kind}_hits_per_s"] = (n_hits / seconds, math.sqrt(max(n_hits, 1.0)) / seconds)
        flux = stats["impact_energy_sum"] / seconds
        out[f"{kind}_impact_power_w"] = (flux, flux / math.sqrt(max(n_hits, 1.0)))
        n = float(stats["count"])
        out[f"{kind}_contacts_per_s"] = (n / seconds, math.sqrt(max(n, 1.0)) / seconds)
    return out


#: Observables the rule judges (the contact counts are shown, not judged: see ``observables``).
def judged(name: str) -> bool:
    return not name.endswith("_contacts_per_s")


def plain(x: Any) -> Any:
    """``x`` with its numpy arrays and numbers as lists and floats, for JSON."""
    if isinstance(x, dict):
        return {k: plain(v) for k, v in x.items()}
    return x.tolist() if hasattr(x, "tolist") else x


def case_config(case: str, seed: int) -> MillConfig:
    return MillConfig(seed=seed, **CASES[case])


def run_one(case: str, seed: int, seconds: float, fraction: float) -> dict[str, Any]:
    """Mill one charge at the default step (deterministic: every fraction of a seed continues
    the same charge), then continue it at ``fraction`` of the critical step. A run that goes
    unstable is a result too: the row says so."""
    os.setpriority(os.PRIO_PROCESS, 0, max(5, os.getpriority(os.PRIO_PROCESS, 0)))
    base = case_config(case, seed)
    critical = _core.critical_dt(base.resolved().core_dict())
    charge = milled_charge(MilledStart(base, PREMILL_S))
    cfg = base.with_(dt=fraction * critical)
    row: dict[str, Any] = {"case": case, "seed": seed, "fraction": fraction, "dt": cfg.dt, "critical_dt": critical,
                           "seconds": seconds}
    t0 = time.perf_counter()
    try:
        r = simulate(cfg, seconds=seconds, start=charge)
    except InstabilityError as e:
        return {**row, "unstable": str(e), "wall_seconds": time.perf_counter() - t0}
    return {
        **row, "energy_residual": float(r.summary["energy_residual"]), "steps": int(r.summary["steps"]),
        "wall_seconds": time.perf_counter() - t0,
        "observables": observables(r.summary, r.impacts, float(r.summary["seconds"])),
        "impacts": plain(r.impacts),
    }


def done_keys(path: Path) -> set[tuple[str, int, float]]:
    if not path.exists():
        return set()
    return {(r["case"], r["seed"], r["fraction"]) for r in map(json.loads, path.read_text().splitlines()) if r}


def run(args: argparse.Namespace) -> None:
    path = Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    done = done_keys(path)
    every = [REFERENCE] if args.reference_only else sorted({*FRACTIONS, REFERENCE})
    jobs = []
    for case in args.cases or CASES:
        if case not in CASES:
            sys.exit(f"unknown case {case!r}: one of {', '.join(CASES)}")
        for seed in range(1, args.seeds + 1):
            jobs += [(case, seed, f) for f in every if (case, seed, f) not in done]
    print(f"{len(jobs)} runs to make, {len(done)} stored in {path}", flush=True)
    with ProcessPoolExecutor(max_workers=args.workers) as pool, path.open("a") as out:
        futures = {pool.submit(run_one, case, seed, args.seconds, f): (case, seed, f) for case, seed, f in jobs}
        for fut in as_completed(futures):
            out.write(json.dumps(fut.result()) + "\n")
            out.flush()
            print(f"done {futures[fut]}", flush=True)


def load(path: Path) -> dict[tuple[str, float], dict[str, Any]]:
    """Per (case, fraction): seed means of every observable with their errors, the largest
    residual, the step. A mean's error is the larger of two: the runs' own steady errors
    combined, and the seed scatter, its variance pooled over the case's fractions (every
    fraction runs the same seeds from the same charges, so the scatter is alike; pooling gives
    it (fractions x (seeds - 1)) degrees of freedom instead of seeds - 1)."""
    rows = [json.loads(x) for x in path.read_text().splitlines() if x]
    groups: dict[tuple[str, float], list[dict[str, Any]]] = {}
    for r in rows:
        if "unstable" not in r:
            groups.setdefault((r["case"], r["fraction"]), []).append(r)
    pooled: dict[tuple[str, str], list[float]] = {}
    for (case, _), rs in groups.items():
        if len(rs) > 1:
            for n in rs[0]["observables"]:
                values = [r["observables"][n][0] for r in rs]
                pooled.setdefault((case, n), []).append(statistics.variance(values))
    out = {}
    for (case, f), rs in groups.items():
        obs = {}
        for n in rs[0]["observables"]:
            values = [r["observables"][n][0] for r in rs]
            own = math.sqrt(sum(r["observables"][n][1] ** 2 for r in rs)) / len(rs)
            scatter = math.sqrt(statistics.fmean(pooled[(case, n)]) / len(rs)) if (case, n) in pooled else 0.0
            obs[n] = (statistics.fmean(values), max(own, scatter))
        out[(case, f)] = {"obs": obs, "residual": max(abs(r["energy_residual"]) for r in rs), "dt": rs[0]["dt"],
                          "seeds": len(rs)}
    return out


def trend_bias(fs: np.ndarray, x: np.ndarray, se: np.ndarray) -> tuple[float, float]:
    """Weighted fit x = a + b f^2 (the leapfrog's error is O(dt^2)); returns b and its
    standard error (scaled by the fit's chi^2/dof when that exceeds 1)."""
    w = 1 / se**2
    design = np.column_stack([np.ones_like(fs), fs**2])
    cov = np.linalg.inv(design.T @ (design * w[:, None]))
    coef = cov @ design.T @ (w * x)
    dof = len(x) - 2
    chi2 = float(np.sum(w * (x - design @ coef) ** 2))
    scale = max(1.0, chi2 / dof) if dof > 0 else 1.0
    return float(coef[1]), float(math.sqrt(cov[1, 1] * scale))


def judge(data: dict[tuple[str, float], dict[str, Any]], case: str, f: float, name: str) -> tuple[float, float, float, float, bool]:
    """One observable of one case at fraction ``f`` against the reference: the difference, its
    standard error, the dt^2 trend's bias at ``f`` fitted on the reference and every fraction
    up to ``f`` (so that a collapse at a larger step does not bend it) and its error, and
    whether the rule passes: |difference| <= max(1 % of the reference, 3 SE)."""
    (x, s), (x0, s0) = data[(case, f)]["obs"][name], data[(case, REFERENCE)]["obs"][name]
    diff, se = x - x0, math.hypot(s, s0)
    pts = np.array([(g, *data[(case, g)]["obs"][name]) for g in [REFERENCE, *FRACTIONS] if g <= f and (case, g) in data])
    pts = pts[np.isfinite(pts[:, 1]) & (pts[:, 2] > 0)]
    bias, bias_se = math.nan, math.nan
    if len(pts) >= 2:
        b, sb = trend_bias(pts[:, 0], pts[:, 1], pts[:, 2])
        bias, bias_se = b * (f**2 - REFERENCE**2), sb * (f**2 - REFERENCE**2)
    good = abs(diff) <= max(RELATIVE_TOLERANCE * abs(x0), SE_MULTIPLE * se)
    return diff, se, bias, bias_se, good or not judged(name)


def unstable_runs(path: Path) -> dict[tuple[str, float], list[str]]:
    """Per (case, fraction): the messages of the runs that went unstable."""
    out: dict[tuple[str, float], list[str]] = {}
    for r in (json.loads(x) for x in path.read_text().splitlines() if x):
        if "unstable" in r:
            out.setdefault((r["case"], r["fraction"]), []).append(f"seed {r['seed']}: {r['unstable']}")
    return out


def report(args: argparse.Namespace) -> None:
    data = load(Path(args.out))
    unstable = unstable_runs(Path(args.out))
    for (case, f), messages in sorted(unstable.items()):
        print(f"UNSTABLE {case} at f = {f:g}: " + "; ".join(messages))
    passing_all = set(FRACTIONS) - {f for _, f in unstable}
    cases = sorted({c for c, _ in data}, key=list(CASES).index)
    lines = []
    for case in cases:
        ref = data.get((case, REFERENCE))
        if ref is None:
            lines.append(f"\n### {case}: no reference run yet")
            continue
        fs = [f for f in FRACTIONS if (case, f) in data]
        names = list(ref["obs"])
        lines.append(f"\n### {case} ({ref['seeds']} seeds; critical dt {ref['dt'] / REFERENCE:.3g} s)\n")
        lines.append("| f | dt [s] | residual | " + " | ".join(names) + " | passes |")
        lines.append("|---|---|---|" + "---|" * len(names) + "---|")
        row_ref = [f"{ref['obs'][n][0]:.4g} ± {ref['obs'][n][1]:.2g}" for n in names]
        lines.append(f"| ref {REFERENCE:g} | {ref['dt']:.3g} | {ref['residual']:.1e} | " + " | ".join(row_ref) + " | |")
        for f in fs:
            d = data[(case, f)]
            cells, ok = [], d["residual"] <= RESIDUAL_LIMIT
            for n in names:
                diff, se, bias, bias_se, good = judge(data, case, f, n)
                x0 = abs(ref["obs"][n][0])
                ok &= good
                cells.append(f"{100 * diff / x0:+.1f} % ({diff / se:+.1f}σ; trend {100 * bias / x0:+.1f} ± {100 * bias_se / x0:.1f} %)"
                             + ("" if good else " ✗"))
            if not ok:
                passing_all.discard(f)
            lines.append(f"| {f:g} | {d['dt']:.3g} | {d['residual']:.1e} | " + " | ".join(cells) + f" | {'yes' if ok else 'no'} |")
    print("\n".join(lines))
    largest = max((f for f in FRACTIONS if all(f2 in passing_all for f2 in FRACTIONS if f2 <= f)), default=None)
    print(f"\nFractions passing in every case: {sorted(passing_all)}; largest with every smaller one passing: {largest}")
    if args.figure:
        figure(data, cases, Path(args.figure))


def figure(data: dict[tuple[str, float], dict[str, Any]], cases: list[str], path: Path) -> None:
    import matplotlib.pyplot as plt

    names = ["power_w", "kinetic_rel_per_ball_j", "friction_power_w", "ball_wall_hits_per_s"]
    fig, axes = plt.subplots(1, len(names) + 1, figsize=(4.2 * (len(names) + 1), 3.8), constrained_layout=True)
    for case in cases:
        ref = data.get((case, REFERENCE))
        if ref is None:
            continue
        fs = [f for f in [REFERENCE, *FRACTIONS] if (case, f) in data]
        for ax, n in zip(axes, names):
            x0 = ref["obs"][n][0]
            y = [100 * (data[(case, f)]["obs"][n][0] / x0 - 1) for f in fs]
            e = [100 * data[(case, f)]["obs"][n][1] / abs(x0) for f in fs]
            ax.errorbar(fs, y, yerr=e, marker="o", ms=3, capsize=2, label=case)
        axes[-1].semilogy(fs, [max(data[(case, f)]["residual"], 1e-7) for f in fs], marker="o", ms=3, label=case)
    for ax, n in zip(axes, names):
        ax.axhspan(-100 * RELATIVE_TOLERANCE, 100 * RELATIVE_TOLERANCE, color="0.85")
        ax.set(xlabel="dt / critical dt", ylabel="difference from reference [%]", title=n)
    axes[-1].axhline(RESIDUAL_LIMIT, color="k", ls="--", lw=0.8)
    axes[-1].set(xlabel="dt / critical dt", ylabel="|energy residual| / wall work", title="energy residual (largest seed)")
    axes[-1].legend(fontsize=7)
    fig.suptitle("Observables against the time step (error bars: 1 standard error of the seed mean)")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    print(f"figure: {path}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--seconds", type=float, default=2.0, help="milled seconds per run after the shared start-up")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--reference-only", action="store_true", help="run only the reference step (more seeds for it)")
    parser.add_argument("--cases", nargs="*", help=f"subset of: {', '.join(CASES)}")
    parser.add_argument("--out", default="target/dt_study/runs.jsonl", help="JSON-lines store of the runs (resumable)")
    parser.add_argument("--report", action="store_true", help="analyse the stored runs instead of running")
    parser.add_argument("--figure", help="with --report: write the figure here")
    args = parser.parse_args()
    report(args) if args.report else run(args)


if __name__ == "__main__":
    main()
