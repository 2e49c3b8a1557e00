"""Measure §3's line-stereo hair points on a capture: precision / recall, ablations, speed.

    PYTHONPATH=src NUMBA_NUM_THREADS=1 python scripts/bench_hair_points.py CAPTURE \
        --frames 0 --masks gt --out /tmp/lpmvs/bench.json [--variants full,orient,photo,line]

``line``: the hypothesis' directions instead of the lifted ones (``MVSParams.directions``); with
``--variants line,full`` the ``full`` maps are the ``line`` maps with their directions lifted
(the same search; the depth-map seconds of ``full`` are then the lift's alone).

``--masks gt`` reads a synthetic capture's GT coverage masks (``gt/masks/<view>/%04d.png``,
any coverage); ``--masks run:RUN`` the ``hair_masks`` stage of a ``dynhair run`` folder; ``--masks gtproj``
oracle masks, the GT points each view sees projected and dilated 2 px (captures without masks).
Visibility of the GT (for the recall of hair two views see) is computed from the geometry
(:func:`dynhair.geometry.visibility.strand_visibility`, the renderer's definition).
Timings are per frame·view, CPU seconds of this process (``time.process_time``: the machine
is shared, wall time is not this code's), one thread (set ``NUMBA_NUM_THREADS=1`` and
``OMP_NUM_THREADS=1``); peak memory is the process's maximum resident set.
"""

from __future__ import annotations

import argparse
import json
import resource
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from dynhair.capture import load_capture
from dynhair.evaluate.hair_points import score_hair_points
from dynhair.geometry.visibility import strand_visibility
from dynhair.orient import orientation_field
from dynhair.static.depth import hair_depth_map
from dynhair.static.fusion import fuse_depth_maps
from dynhair.static.mvs import MVSParams, _gray, head_depth, stack_views

THR = ((0.003, 30.0),)  # --all-thresholds: the HairGS three
VARIANTS = {"full": {}, "orient": {"alpha": 1.0}, "photo": {"alpha": 0.0},
            "line": {"directions": "line"}}


def _projected_masks(cams, gt, vis, dilate=2):
    """Oracle hair masks: the GT points each view sees, projected and dilated ``dilate`` px."""
    from dynhair.evaluate.hair_points import densify_strands

    pts, _, src = densify_strands(gt, 0.0005)
    out = []
    for c, v in zip(cams, vis):
        keep = v.reshape(-1)[src]
        uv, z = c.project(pts[keep])
        m = np.zeros((c.height, c.width), np.uint8)
        ok = c.in_image(uv) & (z > 0)
        iu, iv = np.floor(uv[ok] + 0.5).astype(int).T
        m[iv, iu] = 1
        out.append(cv2.dilate(m, np.ones((2 * dilate + 1,) * 2, np.uint8)) > 0)
    return out


def _lifted(dm, stack):
    """A line-direction map with the directions lifted (what ``directions="lift"`` gives)."""
    from dynhair.static.lift import lift_directions
    from dynhair.static.mvs import DepthMap

    ok = dm.valid
    d, _ = lift_directions(dm.points[ok], stack, fallback=dm.direction[ok])
    dirs = dm.direction.copy()
    dirs[ok] = d
    return DepthMap(dm.view, dm.depth, dm.points, dirs, dm.cost, dm.tilt)


def _masks(cap, frame, spec, cams=None, gt=None, vis=None):
    if spec == "gtproj":
        return _projected_masks(cams, gt, vis)
    out = []
    for v in cap.view_names:
        if spec == "gt":
            path = cap.root / "gt" / "masks" / v / f"{frame:04d}.png"
        else:
            path = Path(spec.split(":", 1)[1]) / "hair_masks" / f"{v}_f{frame:06d}" / "mask.png"
        m = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if m is None:
            raise FileNotFoundError(f"{path}: no mask (use --masks gt on synthetic captures or "
                                    "--masks run:RUN after `dynhair run --stages hair_masks`)")
        out.append(m > (0 if spec == "gt" else 127))
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("capture")
    ap.add_argument("--frames", default="0")
    ap.add_argument("--masks", default="gt")
    ap.add_argument("--variants", default="full,orient,photo")
    ap.add_argument("--set", action="append", default=[], help="MVSParams field=value")
    ap.add_argument("--sweep", default="", help="fusion settings tried on the full variant's "
                    "maps: min_views:depth_tol_m:max_cost[:match_radius_px],... e.g. 3:0.002:0.3")
    ap.add_argument("--all-thresholds", action="store_true")
    ap.add_argument("--ribbons", action="store_true", help="also link the full variant's fused "
                    "points into directed ribbons (default RibbonsConfig) and score them")
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    global THR
    if a.all_thresholds:
        from dynhair.evaluate.geometry import THRESHOLDS
        THR = THRESHOLDS
    cap = load_capture(a.capture)
    cams = [cap.view(v).camera for v in cap.view_names]
    base = MVSParams()
    for kv in a.set:
        k, v = kv.split("=")
        kind = type(getattr(base, k))
        base = replace(base, **{k: v.lower() in ("1", "true") if kind is bool else kind(v)})
    report = {"capture": str(cap.root), "views": len(cams),
              "size": [cams[0].width, cams[0].height],
              "params": {k: getattr(base, k) for k in base.__dataclass_fields__}, "frames": {}}
    gt_all = cap.load_ground_truth()
    for frame in [int(f) for f in a.frames.split(",")]:
        images = [cap.view(v).source.read(frame) for v in cap.view_names]
        R, t = cap.head_pose(frame)
        verts = cap.head.vertices.astype(np.float64) @ R.T + t
        faces = cap.head.faces
        gt = gt_all[frame]
        vis = strand_visibility(cams, gt, verts, faces)
        masks = _masks(cap, frame, a.masks, cams, gt, vis)
        t0 = time.process_time()
        th, cf = zip(*[orientation_field(_gray(im), n_orientations=base.n_orientations,
                                         refine_passes=base.refine_passes, mask=m,
                                         smooth_sigma=base.orientation_smooth_px)
                       for im, m in zip(images, masks)])
        t_orient = (time.process_time() - t0) / len(cams)
        t0 = time.process_time()
        hz = [head_depth(c, verts, faces) for c in cams]
        t_head = (time.process_time() - t0) / len(cams)
        stack = stack_views(cams, images, masks, th, cf, base, hz)
        fr = {"orientation_s_per_view": round(t_orient, 3), "head_zbuffer_s_per_view":
              round(t_head, 3), "hair_pixels_per_view": int(np.mean([m.sum() for m in masks])),
              "variants": {}}
        line_maps = None
        for name in a.variants.split(","):
            p = replace(base, **VARIANTS[name])
            t0 = time.process_time()
            if name == "full" and line_maps is not None and base.directions == "lift":
                # the same search as "line": lift its maps' directions instead of searching again
                maps = [_lifted(m, stack) for m in line_maps]
            else:
                maps = [hair_depth_map(stack, cams, r, verts.mean(0), hz[r], p)
                        for r in range(len(cams))]
            if name == "line":
                line_maps = maps
            t_pm = (time.process_time() - t0) / len(cams)
            t0 = time.process_time()
            pts = fuse_depth_maps(maps, cams, p)
            t_fuse = (time.process_time() - t0) / len(cams)
            score = score_hair_points(pts.points, pts.tangents, gt, vis, thresholds=THR,
                                      recall_all=False)
            # per-pixel hypotheses before fusion (below max_cost), pooled over views
            raw_p = np.concatenate([m.points[m.valid & (m.cost <= p.max_cost)] for m in maps])
            raw_d = np.concatenate([m.direction[m.valid & (m.cost <= p.max_cost)] for m in maps])
            sub = np.random.default_rng(0).permutation(len(raw_p))[:200000]
            raw = score_hair_points(raw_p[sub], raw_d[sub], gt, vis, thresholds=((0.003, 30.0),),
                                    recall_all=False)
            fr["variants"][name] = {
                "depth_map_s_per_view": round(t_pm, 3), "fusion_s_per_view": round(t_fuse, 3),
                "hypotheses_per_view": int(np.mean([m.valid.sum() for m in maps])),
                "fused": score, "raw_3mm_30deg": raw["3mm_30deg"]}
            if name in ("full", "line") and a.ribbons:
                from dynhair.evaluate.ribbons import score_ribbons
                from dynhair.static.direction import RibbonsConfig, build_ribbons

                roots = cap.head.scalp_points.astype(np.float64) @ R.T + t
                t0 = time.process_time()
                rib, _ = build_ribbons(pts, roots, verts, RibbonsConfig())
                sr = score_ribbons(rib, gt, vis)["ribbons"]
                fr["variants"][name]["ribbons"] = {
                    "seconds": round(time.process_time() - t0, 2),
                    **{k: (round(v, 4) if isinstance(v, float) else v) for k, v in sr.items()}}
            print(frame, name, json.dumps(fr["variants"][name]), flush=True)
            if name == "full" and a.sweep:
                fr["sweep"] = {}
                for spec in a.sweep.split(","):
                    mv, dt, mc, rad = (spec + ":0").split(":")[:4]
                    q = replace(p, min_views=int(mv), depth_tol_m=float(dt), max_cost=float(mc),
                                match_radius_px=int(rad))
                    fp = fuse_depth_maps(maps, cams, q)
                    sc = score_hair_points(fp.points, fp.tangents, gt, vis,
                                           thresholds=((0.003, 30.0),), recall_all=False)
                    fr["sweep"][spec] = {"points": len(fp), **sc["3mm_30deg"]}
                    print(frame, "sweep", spec, json.dumps(fr["sweep"][spec]), flush=True)
        report["frames"][frame] = fr
    report["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    text = json.dumps(report, indent=1)
    if a.out:
        Path(a.out).write_text(text)
    print(text)


if __name__ == "__main__":
    main()
