"""§5 figures of issue 17 on one synthetic capture: run the pipeline with --ribbons gt, then score.

Usage (from the repository root)::

    PYTHONPATH=src NUMBA_NUM_THREADS=1 python scripts/spacetime_measure.py CAPTURE RUN STRANDS [--euclidean]

``--euclidean``: the interior distance D by Euclidean distance instead of the paper's diffusion
(about half of the per-frame field time), and at most 6 EM iterations (else the defaults).
Prints the pipeline summary, :func:`dynhair.evaluate.temporal.evaluate_sequence` (final and
per-frame baseline) and the stage's seconds per frame of each §5 step.
"""

import json
import sys
import time

import numba

from dynhair.evaluate.temporal import evaluate_sequence
from dynhair.pipeline import make_executor, run_pipeline
from dynhair.spacetime.em import EMParams
from dynhair.spacetime.frame import GrowParams
from dynhair.stages import default_stages
from dynhair.stages.spacetime import SpacetimeConfig, read_spacetime_summary, read_strands

numba.set_num_threads(1)
capture, run, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
if "--euclidean" in sys.argv:
    cfg = SpacetimeConfig(strands=n, points=24, grow=GrowParams(distance_method="euclidean"),
                          em=EMParams(max_iterations=6, min_iterations=3))
else:
    cfg = SpacetimeConfig(strands=n)
ex = make_executor(None, 1, processes=False)
clock = time.time()
try:
    print(run_pipeline(capture, run, default_stages(ribbons="gt", spacetime=cfg), executor=ex, progress=False))
finally:
    ex.close()
print("pipeline wall s", round(time.time() - clock, 1))
print(json.dumps(evaluate_sequence(capture, read_strands(run)), indent=1, default=float))
s = read_spacetime_summary(run)
print(json.dumps({k: s.get(k) for k in ("seconds_per_frame", "em", "warp", "grown", "valid",
                                        "frames", "strands", "peak_rss_mb")}, indent=1))
