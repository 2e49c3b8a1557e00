"""§5.3 EM on a run's checkpoints, printing what each iteration does to each energy term.

Reads ``RUN/spacetime_work`` (``s0.npy``, ``fields/``, left by the spacetime stage once its
length pass is done) and the run's paths, roots and head track, and runs
:func:`dynhair.spacetime.em.optimize_sequence` with the default EMParams, as the stage
does, logging per iteration eq. 7's direction and data terms, eq. 7 at the E-step average
and the E-step spread (EMResult.terms).

    PYTHONPATH=src python scripts/em_energy_terms.py CAPTURE RUN --strands 300 [--iterations 6]

``--strands`` / ``--seed``: the subset of scalp roots the run used (its SpacetimeConfig).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("capture", type=Path)
    ap.add_argument("run", type=Path)
    ap.add_argument("--strands", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--iterations", type=int, default=6)
    args = ap.parse_args()

    from dynhair.capture import load_capture
    from dynhair.motion import PathIndex
    from dynhair.motion.flow import DenseFlow
    from dynhair.spacetime.em import EMParams, make_warp, optimize_sequence
    from dynhair.spacetime.grid import VoxelGrid
    from dynhair.spacetime.sequence import SequenceInputs
    from dynhair.stages.motion import read_view_paths
    from dynhair.stages.preprocess import read_head_track, read_roots

    cap = load_capture(args.capture)
    work = args.run / "spacetime_work"
    s0 = np.load(work / "s0.npy", mmap_mode="r")
    T, N = s0.shape[:2]
    roots = read_roots(args.run).roots.astype(np.float64)
    if args.strands and args.strands < len(roots):
        roots = roots[np.sort(np.random.default_rng(args.seed).choice(len(roots), args.strands,
                                                                      replace=False))]
    if len(roots) != N:
        raise SystemExit(f"{work / 's0.npy'} has {N} strands, the roots {len(roots)}: give the "
                         "run's --strands/--seed")
    track = read_head_track(args.run)
    views = cap.view_names
    inputs = SequenceInputs(T, None, roots, np.zeros_like(roots),
                            lambda f: (track.R[f].astype(np.float64), track.t[f].astype(np.float64)),
                            [cap.view(v).camera for v in views],
                            [[PathIndex.build(p) for p in read_view_paths(args.run, v)]
                             + [DenseFlow(cap.view(v).source)] for v in views],
                            cap.head.vertices.astype(np.float64), cap.head.faces, cap.fps)

    def field_at(t):
        with np.load(work / "fields" / f"f{t:06d}.npz") as z:
            return (VoxelGrid(z["origin"], float(z["voxel"]), tuple(z["shape"])),
                    z["direction"].astype(np.float32))

    warp = make_warp(inputs.cameras, inputs.path_indices, head_motion=inputs.head_motion,
                     visibility=inputs.visibility)
    out = np.full(s0.shape, np.nan, np.float32)
    params = replace(EMParams(), max_iterations=args.iterations, min_iterations=args.iterations)
    res = optimize_sequence(s0, inputs.roots_world, field_at, warp, out, params, log=print)
    print(json.dumps({"energies": res.energies, "terms": res.terms, "changes": res.changes}))


if __name__ == "__main__":
    main()
