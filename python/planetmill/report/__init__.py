"""``planetmill reproduce``: the seed paper's study rerun on planetmill, as a report with figures.

    planetmill reproduce --out report/            # full: minutes on 2 cores
    planetmill reproduce --out report/ --quick    # the same report on short runs

Writes ``report.md``, ``report.html``, ``summary.json`` and PNG figures (Figs. 2/8, 5, 6, 7, 10,
11, 12, 13 of the paper). See docs/reproduce.md.

One module per concern: ``study`` runs every simulation the report needs; ``summary`` holds the
numbers the sections and summary.json share; ``figures`` draws the PNGs; ``sections`` writes the
markdown (the list ``SECTIONS`` of functions ``section(study) -> markdown``; append to it to add
a section); ``webpage`` makes report.html; ``command`` is the ``reproduce`` subcommand.
"""

from __future__ import annotations

from .command import add_subcommand, cmd_reproduce, settings_from_args, write_report
from .figures import make_figures
from .sections import SECTIONS
from .study import (
    BURGIO_SECONDS,
    LOOP_SECONDS,
    LOSSES,
    PRESETS,
    Settings,
    Study,
    run_study,
)
from .summary import bowl_translation_ke, build_summary, kinetic_fit, run_power
from .webpage import markdown_to_html

__all__ = [
    "BURGIO_SECONDS",
    "LOOP_SECONDS",
    "LOSSES",
    "PRESETS",
    "SECTIONS",
    "Settings",
    "Study",
    "add_subcommand",
    "bowl_translation_ke",
    "build_summary",
    "cmd_reproduce",
    "kinetic_fit",
    "make_figures",
    "markdown_to_html",
    "run_power",
    "run_study",
    "settings_from_args",
    "write_report",
]
