"""``planetmill loop``: its options and the command."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from typing import Any

from ..exceptions import ConfigError
from ..measured import load_measured
from .defaults import (
    ASSUMED_SD,
    DESIGN_SECONDS,
    DIRECT_MAX_SEEDS,
    DIRECT_REPLICAS,
    EMULATOR,
    EMULATORS,
    FORM_REPLICAS,
    MAX_REPLICAS,
    MODEL_ERROR,
    PRECISION,
    PREMILL_SECONDS,
    WAVES,
)
from .effects import BASE_PARAMS, EFFECT_NAMES
from .figures import write_figures
from .report import format_report

#: The largest --assumed-sd-pct and --model-error-pct [%].
MAX_PCT = 100.0


def cmd_loop(args: argparse.Namespace) -> int:
    from ..cli import config_from_args, print_json

    # The package's run_loop, looked up when the command runs (tests replace it there).
    from . import run_loop

    if args.base and args.config:
        raise ConfigError("invalid option: give --base or --config, not both")
    if args.base:
        args.config = args.base
    if args.seconds is None:
        args.seconds = DESIGN_SECONDS
    if args.premill is not None and not (math.isfinite(args.premill) and args.premill >= 0):
        raise ConfigError(f"invalid option: --premill = {args.premill}: a number of seconds >= 0")
    # Each design run takes the time step its own damping needs, unless one was asked for.
    base, seconds = config_from_args(args, resolve=False)
    # Percentages of the measured value: beyond 100 % every verdict is 'none' after the whole design.
    if args.assumed_sd_pct is not None and not 0 < args.assumed_sd_pct <= MAX_PCT:
        raise ConfigError(f"invalid option: --assumed-sd-pct = {args.assumed_sd_pct:g}: a number > 0 and <= {MAX_PCT:g} [%]")
    if args.model_error_pct is not None and not 0 <= args.model_error_pct <= MAX_PCT:
        raise ConfigError(f"invalid option: --model-error-pct = {args.model_error_pct:g}: a number from 0 to {MAX_PCT:g} [%]")
    if args.precision is not None and not (args.precision > 0 and math.isfinite(args.precision)):
        raise ConfigError(f"invalid option: --precision = {args.precision}: a number > 0")
    if args.max_replicas is not None and args.max_replicas < 1:
        raise ConfigError(f"invalid option: --max-replicas = {args.max_replicas}: a whole number >= 1")
    if args.direct_replicas is not None and args.direct_replicas < 1:
        raise ConfigError(f"invalid option: --direct-replicas = {args.direct_replicas}: a whole number >= 1")
    if args.direct_max_seeds is not None and args.direct_max_seeds < 1:
        raise ConfigError(f"invalid option: --direct-max-seeds = {args.direct_max_seeds}: a whole number >= 1")
    if args.direct_seconds is not None and not (math.isfinite(args.direct_seconds) and args.direct_seconds > 0):
        raise ConfigError(f"invalid option: --direct-seconds = {args.direct_seconds}: a number of seconds > 0")
    if args.waves is not None and args.waves < 0:
        raise ConfigError(f"invalid option: --waves = {args.waves}: a whole number >= 0")
    if args.form_replicas is not None and args.form_replicas < 1:
        raise ConfigError(f"invalid option: --form-replicas = {args.form_replicas}: a whole number >= 1")
    if args.max_effects is not None and args.max_effects < 1:
        raise ConfigError(f"invalid option: --max-effects = {args.max_effects}: a whole number >= 1")
    data = load_measured(args.measured)
    result = run_loop(
        data,
        base,
        free=args.free or ["viscous"],
        candidates=args.candidates or EFFECT_NAMES[1:],
        seconds=seconds,
        premill_seconds=PREMILL_SECONDS if args.premill is None else args.premill,
        assumed_sd=(args.assumed_sd_pct or 100 * ASSUMED_SD) / 100,
        model_error=(100 * MODEL_ERROR if args.model_error_pct is None else args.model_error_pct) / 100,
        precision=PRECISION if args.precision is None else args.precision,
        max_replicas=MAX_REPLICAS if args.max_replicas is None else args.max_replicas,
        max_effects=2 if args.max_effects is None else args.max_effects,
        waves=WAVES if args.waves is None else args.waves,
        direct_replicas=DIRECT_REPLICAS if args.direct_replicas is None else args.direct_replicas,
        direct_max_seeds=DIRECT_MAX_SEEDS if args.direct_max_seeds is None else args.direct_max_seeds,
        direct_seconds=args.direct_seconds,
        direct_every_candidate=not args.direct_steps_only,
        emulator=EMULATOR if args.emulator is None else args.emulator,
        model_forms=not args.no_model_forms,
        form_replicas=FORM_REPLICAS if args.form_replicas is None else args.form_replicas,
        store=args.store,
        workers=args.workers,
        scheduler=args.scheduler,
        progress=not args.no_progress,  # on stderr, --json or not, as every command
    )
    if args.out:
        write_figures(result, args.out)
    if args.json:
        print_json(result.to_json())
    else:
        print(format_report(result))
    return 0


def add_subcommand(subparsers: Any, add_model_options: Callable[..., None]) -> None:
    """Register ``planetmill loop``."""
    from ..cli import number
    from ..measured import OPTIONAL, REQUIRED

    p = subparsers.add_parser("loop", help="find the effect the model lacks from measured data")
    p.add_argument("--measured", metavar="FILE.csv",
                   help=f"measured data, a CSV with a header line and a row per speed: columns {', '.join(REQUIRED)} "
                        f"(required), {', '.join(OPTIONAL)} (optional); '#' starts a comment line "
                        "(default: the paper's power)")
    p.add_argument("--base", metavar="CONFIG.toml", help="base model settings (as --config)")
    p.add_argument("--free", nargs="+", metavar="NAME", choices=list(BASE_PARAMS), help="base parameters the fit may move (default: viscous)")
    p.add_argument("--candidates", nargs="+", metavar="EFFECT", choices=list(EFFECT_NAMES[1:]), help="candidate effects (default: all)")
    p.add_argument("--assumed-sd-pct", type=number("%"), metavar="PCT",
                   help=f"measurement error where the data give none, %% of each measured value, > 0 to {MAX_PCT:g} (default 3)")
    p.add_argument("--model-error-pct", type=number("%"), metavar="PCT",
                   help=f"model error in the likelihood, %% of each measured value, 0 to {MAX_PCT:g} (default {100 * MODEL_ERROR:g})")
    p.add_argument("--precision", type=number(), metavar="F", help=f"replicate a design point until its steady SEM < F x the measurement sd (default {PRECISION:.2g})")
    p.add_argument("--max-replicas", type=int, metavar="N", help=f"at most N runs (seeds) per design point (default {MAX_REPLICAS})")
    p.add_argument("--waves", type=int, metavar="N",
                   help=f"waves of runs at the fits where an emulator is too uncertain to compare with the data (default {WAVES})")
    p.add_argument("--direct-replicas", type=int, metavar="N",
                   help=f"at most max(N, --max-replicas) runs (seeds) per speed of each direct run that confirms a step (default {DIRECT_REPLICAS})")
    p.add_argument("--direct-max-seeds", type=int, metavar="N",
                   help="while a step's verdict on direct runs is within 2 of its own sd of the test's critical value, "
                        "add seeds to the direct values that carry that sd, up to N a value (default "
                        f"{DIRECT_MAX_SEEDS}; at most the replicas above: no sequential seeds)")
    p.add_argument("--direct-seconds", type=number("s"), metavar="S",
                   help="milled time of each direct run [s], after its premilled start (default: the design runs' --seconds); "
                        "longer direct runs read less of a charge's relaxation after a change of setting")
    p.add_argument("--direct-steps-only", action="store_true",
                   help="run directly only the models a selection step tests, not every scorable candidate "
                        "(fewer runs; no per-candidate table in direct_runs.candidates)")
    p.add_argument("--emulator", choices=list(EMULATORS),
                   help=f"how each family's outputs are emulated between design runs: 'gp' (Gaussian processes of the mean "
                        f"response) or 'polynomial' (weighted polynomial surfaces) (default {EMULATOR})")
    p.add_argument("--no-model-forms", action="store_true",
                   help="do not run the base model under the other dashpot modes as rivals to every effect "
                        "(fewer runs; an effect may then be named where the model's own damping law is what differs)")
    p.add_argument("--form-replicas", type=int, metavar="N",
                   help=f"at most N runs (seeds) per design point of a model form (default {FORM_REPLICAS})")
    p.add_argument("--max-effects", type=int, metavar="N", help="accept at most N effects by forward selection (default 2)")
    p.add_argument("--store", metavar="FILE", help="results store (SQLite) to reuse runs")
    p.add_argument("--workers", type=int, metavar="N", help="worker processes (default: all cores)")
    p.add_argument("--scheduler", metavar="ADDR", help="Dask scheduler address")
    p.add_argument("--out", metavar="DIR", help="write the figures here")
    p.add_argument("--premill", type=number("s"), metavar="S",
                   help=f"each design run continues the base model's charge milled this long at its speed [s] "
                        f"(default {PREMILL_SECONDS:g}; 0: start from rest)")
    add_model_options(p, speed=False, seconds=False)
    model = next(g for g in p._action_groups if g.title == "model options")
    model.add_argument("--seconds", type=number("s"), metavar="S",
                       help=f"milled time of each design run [s], after its premilled start (default {DESIGN_SECONDS:g})")
    p.set_defaults(func=cmd_loop)
