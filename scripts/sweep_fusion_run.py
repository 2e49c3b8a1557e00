"""Fusion settings tried on a run's saved hair_depth maps, the fused points scored against GT.

    PYTHONPATH=src python scripts/sweep_fusion_run.py CAPTURE RUN --frame 0 \
        --sweep min_views:depth_tol_m:max_cost:match_radius_px,... [--ribbons]

Reads ``RUN/hair_depth/<view>_f<frame>/depth.npz``, fuses them with each setting
(:func:`dynhair.static.fusion.fuse_depth_maps`), scores precision / recall of the GT hair two
views see at 3 mm / 30°; ``--ribbons`` also links each setting's points (default
``RibbonsConfig``, roots the scalp posed by the GT head pose) and scores the ribbons.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace

import numpy as np

from dynhair.capture import load_capture
from dynhair.evaluate.hair_points import score_hair_points
from dynhair.geometry.visibility import strand_visibility
from dynhair.pipeline.stage import Item
from dynhair.stages.static import load_depth_map
from dynhair.static.fusion import fuse_depth_maps
from dynhair.static.mvs import MVSParams


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("capture")
    ap.add_argument("run")
    ap.add_argument("--frame", type=int, default=0)
    ap.add_argument("--sweep", required=True)
    ap.add_argument("--ribbons", action="store_true")
    a = ap.parse_args()
    cap = load_capture(a.capture)
    cams = [cap.view(v).camera for v in cap.view_names]
    maps = [load_depth_map(f"{a.run}/hair_depth/{Item(view=v, frame=a.frame).name}/depth.npz")
            for v in cap.view_names]
    R, t = cap.head_pose(a.frame)
    verts = cap.head.vertices.astype(np.float64) @ R.T + t
    gt = cap.load_ground_truth(a.frame, a.frame + 1)[0]
    vis = strand_visibility(cams, gt, verts, cap.head.faces)
    for spec in a.sweep.split(","):
        mv, dt, mc, rad = spec.split(":")
        p = replace(MVSParams(), min_views=int(mv), depth_tol_m=float(dt), max_cost=float(mc),
                    match_radius_px=int(rad))
        pts = fuse_depth_maps(maps, cams, p)
        sc = score_hair_points(pts.points, pts.tangents, gt, vis, thresholds=((0.003, 30.0),),
                               recall_all=False)["3mm_30deg"]
        row = {"setting": spec, "points": len(pts), "precision": sc["precision"],
               "recall_seen": sc["recall_seen"]}
        if a.ribbons:
            from dynhair.evaluate.ribbons import score_ribbons
            from dynhair.static.direction import RibbonsConfig, build_ribbons

            roots = cap.head.scalp_points.astype(np.float64) @ R.T + t
            rib, _ = build_ribbons(pts, roots, verts, RibbonsConfig())
            sr = score_ribbons(rib, gt, vis)["ribbons"]
            row["ribbons"] = {k: round(float(sr[k]), 4) for k in
                              ("p@3mm", "located_r@3mm", "direction_right")}
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
