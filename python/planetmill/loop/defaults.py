"""The loop's default settings and rule constants (docs/loop.md has the reasons for each)."""

from __future__ import annotations

#: Default measurement uncertainty where the data give none, relative [-].
ASSUMED_SD = 0.03
#: Default model error, relative [-]: see docs/loop.md ('Model error') for the measurements behind it.
MODEL_ERROR = 0.03
#: A design point is replicated until its steady SEM is below this fraction of the measurement's sd.
PRECISION = 1.0 / 3.0
#: At most this many runs (placement seeds) per design point.
MAX_REPLICAS = 2
#: Milled time [s] of the charge every design run continues (``MilledStart``): the base model at
#: the run's speed, seed and ball count, past its start-up (docs/loop.md, 'Design runs').
PREMILL_SECONDS = 0.5
#: Default milled time of one design run [s], after its premilled start.
DESIGN_SECONDS = 1.0
#: Floor of a response surface's relative uncertainty [-].
SURFACE_FLOOR = 0.01
#: Candidates within this AICc of the chosen one are listed as indistinguishable (Burnham & Anderson's
#: rule of thumb); since issue 25 no longer an acceptance rule (the bootstrap replaced it).
AICC_MARGIN = 2.0
#: Level of the test that the effect's parameter is not 'off'.
ALPHA = 0.05
#: A design range is extended at most this many times per family.
MAX_EXTENSIONS = 3
#: A fit within this fraction of its design span from a bound 'sits on' it.
ON_BOUND = 0.03
#: At most this many levels of a new effect in the block of a joint design (issue 16).
BLOCK_LEVELS = 3
#: The mill's speed range for a proposed measurement [r/min] (Pulverisette 6: 100-650).
MILL_SPEED_RANGE = (100.0, 650.0)
#: Relative error of a kinetic energy from high-speed video of the balls, where the data do not say.
VIDEO_SD = 0.05
#: How a family's outputs are emulated: 'gp' (Gaussian processes of the mean response, each design
#: point's SEM its noise; docs/loop.md, 'Emulators') or 'polynomial' (issue 12's surfaces).
EMULATOR = "gp"
#: The emulators ``--emulator`` may name.
EMULATORS = ("gp", "polynomial")
#: A data point is 'unresolved' where the emulator's sd at a fit exceeds this fraction of the
#: measurement's sd (issue 25): the comparison there needs more runs, and the output says so.
UNRESOLVED_FRACTION = 1.0 / 3.0
#: Waves of runs at the fits after the first design (issue 25, item 2; ``design.refine_at_fits``):
#: each adds a point at every unresolved candidate's best fit at every speed, then refits.
#: Off by default until its cost on the paper's data is measured (docs/loop.md, 'Waves': each
#: wave adds (1 + k + 1) points per family and speed, times their replicas). The earlier reason,
#: that with 2 waves null data made under another dashpot law came back `liner`, is answered by
#: the model forms (``MODEL_FORMS``; docs/loop.md, 'Model forms').
WAVES = 0
#: Direct runs (``direct.direct_scores``) place their balls with seeds from base seed + this,
#: so they are independent of the design runs (seeds from the base seed up) they check.
DIRECT_SEED_OFFSET = 1000
#: Direct runs are replicated up to max(--max-replicas, this) seeds until their SEM is below
#: --precision x the measurement sd: they decide each step, so they get more seeds than a design
#: point (a single 0.15-1 s run's steady SEM is 5-30 %, docs/loop.md).
DIRECT_REPLICAS = 3
#: A step's verdict on direct runs is decided once its likelihood ratio is at least this many of
#: its own simulation sd from the test's critical value (``direct.DirectRuns.settle``); until
#: then the direct values that carry that sd get more seeds, up to ``DIRECT_MAX_SEEDS``.
VERDICT_Z = 2.0
#: At most this many seeds per direct value while a step's verdict is undecided (``--direct-max-seeds``).
DIRECT_MAX_SEEDS = 8
#: Rival forms of the base model (``effects.model_forms``: the base under every other dashpot
#: mode) are run and scored beside the effects (issue 25: a real mill is never exactly the model).
#: An effect that predicts the left-out speeds worse than one of them is not accepted.
MODEL_FORMS = True
#: Runs (seeds) per design point of a model form: it guards a verdict and makes none, so its
#: points are not replicated to precision (one seed a point, as a coarse first wave).
FORM_REPLICAS = 1
