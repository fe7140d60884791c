"""Running the study the report reads: the presets, the ``Study`` record and ``run_study``.

One calibration sweep (every speed x a V grid), one sweep at the calibrated V of each speed and
at the global V, one long run at 200 r/min (Figs. 10, 12), one short run with the balls recorded
(the picture), the loop of issue 4 on the paper's power and the Burgio comparison.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .. import paper
from ..calibrate import DEFAULT_VISCOUS_GRID, CalibrationResult, calibrate
from ..config import MillConfig
from ..exceptions import ConfigError
from ..simulate import DEFAULT_SAMPLE_INTERVAL, SimulationResult, simulate, simulate_many
from ..store import RunRecord

#: Mechanical-loss options the report compares: none, and the paper's 10 %.
LOSSES = (0.0, paper.MECHANICAL_LOSS)


@dataclass(frozen=True)
class Settings:
    """How long and how many runs. ``seconds``: milled time of every calibration and
    calibrated run [s]; ``long_seconds``: the run at 200 r/min for Figs. 10 and 12 [s] (the
    paper's Fig. 10 spans 10 s); ``settle_seconds``: settling at rest before milling [s];
    ``picture_revolutions``: milled disc revolutions before the last ball picture."""

    name: str = "full"
    speeds: tuple[float, ...] = (200.0, 300.0, 400.0, 500.0)
    seconds: float = 3.0
    settle_seconds: float = 0.3
    viscous_grid: tuple[float, ...] = DEFAULT_VISCOUS_GRID
    long_seconds: float = 10.0
    sample_interval: float = 1e-3
    picture_revolutions: float = 1.0


#: ``full`` (default), ``--quick`` and ``--tiny`` (the test suite's smoke test: a few
#: hundredths of a second per run, numbers meaningless, every part of the report exercised).
PRESETS = {
    "full": Settings(),
    "quick": Settings(name="quick", seconds=0.5, settle_seconds=0.15, viscous_grid=(0.0, 0.1, 0.3, 0.6), long_seconds=1.0),
    "tiny": Settings(
        name="tiny", seconds=0.04, settle_seconds=0.02, viscous_grid=(0.0, 0.3, 0.6), long_seconds=0.04,
        sample_interval=5e-4, picture_revolutions=0.1,
    ),
}


@dataclass
class Study:
    """Everything the report's sections read."""

    settings: Settings
    base: MillConfig
    measured: list[paper.MeasuredPower]
    model_table: list[paper.ModelRow]
    by_duration: list[paper.PowerByDuration]
    calibration: CalibrationResult
    calibrated: dict[float, Any]  # speed -> RunRecord at the per-speed V (no mechanical loss)
    global_runs: dict[float, Any]  # speed -> RunRecord at the global V (no mechanical loss)
    long_run: Any  # RunRecord at 200 r/min (or the lowest speed), long_seconds
    picture: SimulationResult
    # (purpose, RunRecord) of every run but the ball picture: the calibration grid, the calibrated
    # and global-V runs, the long run, the loop's design runs and the Burgio comparison's.
    runs: list[tuple[str, Any]] = field(default_factory=list)
    figures: dict[str, str] = field(default_factory=dict)  # figure id -> file name
    wall_seconds: float = 0.0
    # The loop on the paper's data (issue 4) and the Burgio comparison, filled by run_study.
    loop: Any = None
    burgio_md: str = ""

    @property
    def n_runs(self) -> int:
        """Every run of the study: the listed ones and the ball picture."""
        return len(self.runs) + 1

    def model_row(self, speed: float) -> paper.ModelRow | None:
        return next((r for r in self.model_table if r.speed_rpm == speed), None)

    def grid_record(self, speed: float, viscous: float) -> Any | None:
        for r in self.calibration.records:
            if r.config.speed_rpm == speed and r.config.viscous_normal == viscous:
                return r
        return None


def _round_v(v: float) -> float:
    return float(round(v, 4))


def run_study(
    settings: Settings,
    base: MillConfig | None = None,
    *,
    store: str | Path | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
) -> Study:
    """Run every simulation the report needs (progress bar per sweep) and return them."""
    from ..store import run_key
    from ..sweep import run_sweep

    t0 = time.perf_counter()
    base = (base or MillConfig()).with_(settle_seconds=settings.settle_seconds)
    measured_all = paper.load_measured_power()
    known = [m.speed_rpm for m in measured_all]
    unknown = [n for n in settings.speeds if n not in known]
    if unknown:
        raise ConfigError(f"invalid option: --speeds {unknown[0]:g}: no measured power at that speed (measured: "
                          f"{', '.join(f'{n:g}' for n in known)} r/min)")
    measured = [m for m in measured_all if m.speed_rpm in settings.speeds] if settings.speeds else measured_all
    if len(measured) < 2:
        raise ConfigError(f"invalid option: speeds {list(settings.speeds)}: at least two of the measured speeds "
                          f"{[m.speed_rpm for m in measured_all]}")
    kw: dict[str, Any] = {"store": store, "workers": workers, "scheduler": scheduler, "progress": progress}
    si = settings.sample_interval
    cal = calibrate(
        measured, base, seconds=settings.seconds, viscous_grid=settings.viscous_grid, mechanical_losses=LOSSES,
        sample_interval=si, desc="calibration grid", **kw,
    )
    runs: list[tuple[str, Any]] = [("calibration grid", r) for r in cal.records]
    done = {r.key: r for r in cal.records}

    gv = _round_v(cal.global_fit[0.0].viscous)
    wanted: list[tuple[str, float, MillConfig]] = []
    for m in measured:
        v = _round_v(cal.per_speed[0.0][m.speed_rpm].viscous)
        wanted.append(("calibrated", m.speed_rpm, base.with_(speed_rpm=m.speed_rpm, viscous_normal=v, viscous_shear=v)))
        wanted.append(("global V", m.speed_rpm, base.with_(speed_rpm=m.speed_rpm, viscous_normal=gv, viscous_shear=gv)))
    keys = [run_key(c.resolved(), settings.seconds, si) for _, _, c in wanted]
    todo = [c for k, (_, _, c) in zip(keys, wanted) if k not in done]
    if todo:
        for r in run_sweep(todo, settings.seconds, sample_interval=si, desc="calibrated runs", **kw):
            done[r.key] = r
            runs.append(("calibrated / global V", r))
    calibrated = {n: done[k] for k, (p, n, _) in zip(keys, wanted) if p == "calibrated"}
    global_runs = {n: done[k] for k, (p, n, _) in zip(keys, wanted) if p == "global V"}

    low = 200.0 if 200.0 in calibrated else min(calibrated)
    long_cfg = calibrated[low].config
    long_key = run_key(long_cfg, settings.long_seconds, si)
    if long_key in done:
        long_run = done[long_key]
    else:
        long_run = run_sweep([long_cfg], settings.long_seconds, sample_interval=si, desc=f"{low:g} r/min long run", **kw)[0]
        runs.append(("long run", long_run))

    pic_speed = 400.0 if 400.0 in calibrated else max(calibrated)
    pic_cfg = calibrated[pic_speed].config
    pic_seconds = settings.picture_revolutions * 60.0 / pic_speed
    picture = simulate(pic_cfg, seconds=pic_seconds, sample_interval=pic_seconds / 4, record_balls=True)

    # The loop of issue 4 on the paper's power: the base model is the paper's (L_d = 0.4, one
    # global V), every candidate effect tried. Runs go through the same store.
    from .. import burgio
    from ..loop import PREMILL_SECONDS, run_loop
    from ..sweep import collect_runs

    loop_seconds = LOOP_SECONDS.get(settings.name, settings.seconds)
    with collect_runs() as loop_runs:
        loop_result = run_loop(
            None, base.with_(settle_seconds=settings.settle_seconds), seconds=loop_seconds,
            premill_seconds=LOOP_PREMILL_SECONDS.get(settings.name, PREMILL_SECONDS), store=store, workers=workers, scheduler=scheduler, progress=progress,
            **LOOP_DESIGN.get(settings.name, {}),
        )
    listed = {r.key for _, r in runs}
    for desc, r in loop_runs:  # the loop's runs, each once, unless the study made it already
        if r.key not in listed:
            listed.add(r.key)
            # Direct runs check the fits (docs/loop.md); they are not design runs.
            runs.append(("loop direct runs" if desc.startswith("direct runs") else "loop design", r))
    # The Burgio comparison's runs are made here, so that they are listed with the rest.
    burgio_base = base.with_(settle_seconds=settings.settle_seconds)
    burgio_seconds = BURGIO_SECONDS.get(settings.name, 0.5)
    speed_cfgs, fill_cfgs = burgio.report_configs(burgio_base)
    burgio_results = simulate_many(speed_cfgs + fill_cfgs, seconds=burgio_seconds, threads=workers or 0)
    rows = burgio.dem_rows(speed_cfgs + fill_cfgs, burgio_seconds, results=burgio_results)
    burgio_md = burgio.report_section(config=burgio_base, seconds=burgio_seconds, rows=rows)
    for res in burgio_results:
        runs.append(("Burgio comparison", RunRecord(
            key=run_key(res.config, burgio_seconds, DEFAULT_SAMPLE_INTERVAL), config=res.config, seconds=burgio_seconds,
            sample_interval=DEFAULT_SAMPLE_INTERVAL, summary=res.summary, series=res.series,
        )))

    return Study(
        settings=settings, base=base, measured=measured, model_table=paper.load_model_table(),
        by_duration=paper.load_power_by_duration(), calibration=cal, calibrated=calibrated,
        global_runs=global_runs, long_run=long_run, picture=picture, runs=runs,
        wall_seconds=time.perf_counter() - t0, loop=loop_result, burgio_md=burgio_md,
    )


#: Milled time of each loop design run and of each Burgio-comparison run, per preset [s]: the
#: loop needs ~180 runs, so they are shorter than the calibration's.
LOOP_SECONDS = {"full": 0.5, "quick": 0.1, "tiny": 0.02}
#: The loop's premilled start [s] per preset (the tiny preset's runs are smoke tests, not steady).
LOOP_PREMILL_SECONDS = {"tiny": 0.02}
BURGIO_SECONDS = {"full": 0.5, "quick": 0.1, "tiny": 0.02}
#: The loop's design per preset (``run_loop`` options): ``--quick`` and ``--tiny`` run one seed
#: a design point and keep the design ranges as they start (240 design runs where the full
#: preset makes ~640). What they give up: the replicas that bring each point's error under the
#: stated precision (the loop lists the points short of it), and the growth of a range where a
#: fit sits on a bound that is not physical (such a fit stays on its bound, and says so).
LOOP_DESIGN: dict[str, dict[str, Any]] = {
    "quick": {"max_replicas": 1, "extend_ranges": False},
    # The smoke test's loop tries two candidates, a loss and one kernel family (the fast loop
    # tests' pair), not all five, and no model forms: every part of the loop's section is still
    # drawn, from 2 of the 5 families' design runs and fits (the test suite's longest setup, issue 23).
    "tiny": {"max_replicas": 1, "extend_ranges": False, "candidates": ("drive_train", "air_drag"), "model_forms": False},
}
