"""The §3 depth ladder (issue 23): candidate hair-depth designs measured against the GT surface.

    PYTHONPATH=src NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1 python scripts/depth_ladder.py \
        CAPTURE:MASKS [CAPTURE:MASKS ...] [--designs a,b,c,c_lift] [--views 4] \
        [--frame 0] [--out ladder.json] [--markdown ladder.md]

MASKS is ``gt`` (a synthetic capture's GT coverage masks), ``gtproj`` (GT points each view
sees, projected and dilated 2 px: an oracle) or ``run:RUN`` (a ``hair_masks`` stage), as in
``bench_hair_points.py``. For one frame and a cluster of reference views (the view with the
most hair pixels and its nearest neighbours by baseline, ``--views`` in all) each design gives
a depth map per view; measured:

* per view, over the *confident hair pixels* (inside the hair mask, orientation confidence
  >= 0.1) where the GT hair reaches half opacity (the visibility rule's surface,
  ``ceiling_hair_points.surface_depth``): the share whose depth lies within 3 mm of that
  surface (a pixel without a hypothesis counts as a miss), the share with a hypothesis, the
  median depth error of those with one, and the share of those within 3 mm whose direction is
  within 30° of the GT tangent there;
* fused (:func:`dynhair.static.fusion.fuse_depth_maps`, the default fusion, the reference
  views' maps only): precision and recall at 3 mm / 30° over the GT hair two of those views
  see;
* CPU seconds per view of the design's depth step (one thread).

Designs: ``a`` the line PatchMatch (:func:`dynhair.static.mvs.depth_map`) with its hypothesis'
directions (the stereo before issue 23), ``a_lift`` its depths with lifted directions (the
default since); ``b`` the front
of the visual hull (first depth inside every other view's mask, the head's z-buffer bounding it)
with directions lifted from the views' orientations (:func:`dynhair.static.lift.lift_directions`);
``c`` photometric PatchMatch of slanted square patches
(:func:`dynhair.static.patch_stereo.patch_depth_map`, the mean over the best 2 of 6 views that
see the point), directions from its line hypothesis; ``c_mean`` the same averaged over all the
views that see the point (the issue's literal rung c); ``c_lift`` c's depths with lifted
directions; ``d`` c's cost (fronto-parallel window, tilt 0) over a depth volume of 1 mm labels
bounded by the hull, aggregated by four-path semi-global matching
(:func:`dynhair.static.patch_stereo.sgm_depth_map`), directions lifted. Also per capture: the 2D orientation error
(median angle between ``orientation_field`` and the projected GT tangents of the visible GT
points, all views).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_hair_points import _masks  # noqa: E402
from ceiling_hair_points import gt_zbuffer, surface_depth  # noqa: E402

from dynhair.capture import load_capture  # noqa: E402
from dynhair.evaluate.hair_points import densify_strands, score_hair_points  # noqa: E402
from dynhair.geometry.visibility import strand_visibility  # noqa: E402
from dynhair.orient import orientation_field  # noqa: E402
from dynhair.static.fusion import fuse_depth_maps  # noqa: E402
from dynhair.static.lift import lift_directions  # noqa: E402
from dynhair.static.mvs import (  # noqa: E402
    DepthMap,
    MVSParams,
    _gray,
    depth_map,
    head_depth,
    hull_depth_range,
    select_neighbors,
    stack_views,
)
from dynhair.static.patch_stereo import (  # noqa: E402
    PatchStereoParams,
    bandpass,
    patch_depth_map,
    sgm_depth_map,
)

MAX_COST = {"a": 0.5, "a_lift": 0.5, "b": 1.0, "c_mean": 0.4, "c": 0.4, "c_lift": 0.4, "d": 0.4}


def hull_front_map(stack, cams, ref, center, head_z, p: MVSParams) -> DepthMap:
    """Design b: the first depth of each confident hair pixel's ray inside the visual hull."""
    cam = cams[ref]
    h, w = cam.height, cam.width
    sel = (stack.mask[ref, :h, :w] > 0) & (stack.conf[ref, :h, :w] >= p.min_confidence)
    ys, xs = np.nonzero(sel)
    lo, hi = hull_depth_range(cam, stack, ref, xs, ys, center, p.hull_radius_m, p.hull_samples,
                              p.hull_head_occludes)
    hi = np.minimum(hi, head_z[ys, xs] - p.head_margin_m)
    ok = np.isfinite(lo) & np.isfinite(hi) & (hi >= lo)
    xs, ys, z = xs[ok], ys[ok], lo[ok].astype(np.float64)
    pts = cam.unproject(np.stack([xs, ys], 1).astype(np.float64), z)
    d, _ = lift_directions(pts, stack)
    out = [np.full((h, w), np.nan, np.float32), np.full((h, w, 3), np.nan, np.float32),
           np.full((h, w, 3), np.nan, np.float32), np.full((h, w), np.nan, np.float32)]
    out[0][ys, xs] = z
    out[1][ys, xs] = pts
    out[2][ys, xs] = d
    out[3][ys, xs] = 0.0
    return DepthMap(ref, out[0], out[1], out[2], out[3], out[3].copy())


def with_lifted_directions(dm: DepthMap, stack) -> DepthMap:
    """The same depths, directions lifted from the views' orientations (line kept where < 2)."""
    ok = dm.valid
    d, _ = lift_directions(dm.points[ok], stack, fallback=dm.direction[ok])
    dirs = dm.direction.copy()
    dirs[ok] = d
    return DepthMap(dm.view, dm.depth, dm.points, dirs, dm.cost, dm.tilt)


def orientation_error(cams, thetas, confs, pts, tan, src, vis):
    """Median angle (degrees) between the 2D orientation and the projected GT tangent."""
    errs, errs_c = [], []
    for j, cam in enumerate(cams):
        k = vis[j].reshape(-1)[src]
        P, T = pts[k][::10], tan[k][::10]
        a, _ = cam.project(P)
        b, _ = cam.project(P + 0.001 * T)
        ang = np.arctan2(b[:, 1] - a[:, 1], b[:, 0] - a[:, 0])
        iu, iv = np.floor(a + 0.5).astype(int).T
        ok = (iu >= 0) & (iv >= 0) & (iu < cam.width) & (iv < cam.height)
        th, c = thetas[j][iv[ok], iu[ok]], confs[j][iv[ok], iu[ok]]
        d = np.abs(ang[ok] - th) % np.pi
        d = np.degrees(np.minimum(d, np.pi - d))
        errs.append(d)
        errs_c.append(d[c >= 0.1])
    return (round(float(np.median(np.concatenate(errs))), 1),
            round(float(np.median(np.concatenate(errs_c))), 1))


def per_view_depth(dm, sz, sd, sel):
    """Depth and direction metrics of one map against the GT surface at the ``sel`` pixels."""
    has = sel & dm.valid
    err = np.abs(dm.depth[has] - sz[has])
    good = err < 0.003
    d = dm.direction[has][good]
    g = sd[has][good]
    cosang = np.abs(np.sum(d * g, 1)) / np.maximum(
        np.linalg.norm(d, axis=1) * np.linalg.norm(g, axis=1), 1e-12)
    return {"pixels": int(sel.sum()), "coverage": round(float(has.sum() / max(sel.sum(), 1)), 3),
            "within_3mm": round(float(good.sum() / max(sel.sum(), 1)), 3),
            "median_err_mm": round(float(np.median(err)) * 1e3, 2) if len(err) else None,
            "dir_30deg": round(float((cosang >= np.cos(np.radians(30))).mean()), 3)
            if len(cosang) else None}


def ladder(spec: str, designs, n_views: int, frame: int, smooth_sigma: float = 5.0) -> dict:
    if ":run:" in spec:
        path, masks_spec = spec.split(":run:")[0], "run:" + spec.split(":run:")[1]
    elif spec.rsplit(":", 1)[-1] in ("gt", "gtproj"):
        path, masks_spec = spec.rsplit(":", 1)
    else:
        path, masks_spec = spec, "gt"
    cap = load_capture(path)
    cams = [cap.view(v).camera for v in cap.view_names]
    R, t = cap.head_pose(frame)
    verts = cap.head.vertices.astype(np.float64) @ R.T + t
    faces = cap.head.faces
    gt = cap.load_ground_truth(frame, frame + 1)[0]
    vis = strand_visibility(cams, gt, verts, faces)
    masks = _masks(cap, frame, masks_spec, cams, gt, vis)
    images = [cap.view(v).source.read(frame) for v in cap.view_names]
    base = MVSParams()
    t0 = time.process_time()
    th, cf = zip(*[orientation_field(_gray(im), n_orientations=base.n_orientations,
                                     refine_passes=base.refine_passes, mask=m,
                                     smooth_sigma=smooth_sigma)
                   for im, m in zip(images, masks)])
    t_orient = (time.process_time() - t0) / len(cams)
    hz = [head_depth(c, verts, faces) for c in cams]
    stack = stack_views(cams, images, masks, th, cf, base, hz)
    center = verts.mean(0)
    r0 = int(np.argmax([m.sum() for m in masks]))
    refs = [r0] + select_neighbors(cams, center, r0, n_views - 1).tolist()
    pts, tan, src = densify_strands(gt, 0.0005)
    o_err, o_err_conf = orientation_error(cams, th, cf, pts, tan, src, vis)
    gts = {}
    for r in refs:
        cam = cams[r]
        keep = vis[r].reshape(-1)[src]
        sz = surface_depth(cam, gt, verts, faces)
        hair = sz < hz[r] - 1e-6                     # the hair, not the head, is half opaque
        sz_, sd = gt_zbuffer(cam, pts[keep], tan[keep], sz)
        sel = masks[r] & (cf[r] >= base.min_confidence) & hair & np.isfinite(sz_)
        gts[r] = (np.where(hair, sz, np.nan), sd, sel)
    out = {"capture": str(cap.root), "masks": masks_spec, "views": len(cams),
           "size": [cams[0].width, cams[0].height], "frame": frame, "reference_views": refs,
           "orientation_s_per_view": round(t_orient, 3),
           "orientation_err_deg": o_err, "orientation_err_deg_conf": o_err_conf, "designs": {}}
    pp = PatchStereoParams()
    bp = bandpass(stack.gray, pp.bandpass_sigmas_px)
    maps_a = maps_c = None
    for name in designs:
        t0 = time.process_time()
        if name in ("a", "a_lift"):
            if maps_a is None:
                line = replace(base, directions="line", stereo="line")
                maps_a = [depth_map(stack, cams, r, center, hz[r], line) for r in refs]
            maps = maps_a if name == "a" else [with_lifted_directions(m, stack) for m in maps_a]
        elif name == "b":
            maps = [hull_front_map(stack, cams, r, center, hz[r], base) for r in refs]
        elif name == "d":
            maps = [with_lifted_directions(sgm_depth_map(stack, cams, r, center, hz[r], pp, bp),
                                           stack) for r in refs]
        elif name == "c_mean":
            maps = [patch_depth_map(stack, cams, r, center, hz[r], replace(pp, best_k=0), bp)
                    for r in refs]
        elif name in ("c", "c_lift"):
            if maps_c is None:
                maps_c = [patch_depth_map(stack, cams, r, center, hz[r], pp, bp) for r in refs]
            maps = maps_c if name == "c" else [with_lifted_directions(m, stack) for m in maps_c]
        else:
            raise SystemExit(f"unknown design {name!r}: use a, a_lift, b, c_mean, c, c_lift, d")
        sec = (time.process_time() - t0) / len(refs)
        views = {int(r): per_view_depth(m, *gts[r]) for r, m in zip(refs, maps)}
        p = replace(base, max_cost=MAX_COST[name])
        fp = fuse_depth_maps(maps, cams, p)
        sc = score_hair_points(fp.points, fp.tangents, gt, vis[refs],
                               thresholds=((0.003, 30.0),), recall_all=False)["3mm_30deg"]
        mean = {k: round(float(np.mean([v[k] for v in views.values() if v[k] is not None])), 3)
                for k in ("coverage", "within_3mm", "median_err_mm", "dir_30deg")}
        out["designs"][name] = {"cpu_s_per_view": round(sec, 2), "per_view": views, "mean": mean,
                                "fused_points": len(fp), "fused_precision": sc["precision"],
                                "fused_recall_seen": sc["recall_seen"],
                                "max_cost": MAX_COST[name]}
        print(Path(path).name, name, json.dumps(out["designs"][name]), flush=True)
    return out


def markdown(results) -> str:
    lines = ["| capture (views, size, masks) | ref views | 2D orient. err ° | design | "
             "within 3 mm (per view) | mean | median err mm | coverage | dir ≤30° | fused P | "
             "fused R | CPU s/view |", "|---" * 12 + "|"]
    for r in results:
        head = (f"{Path(r['capture']).name} ({r['views']}, {r['size'][0]}×{r['size'][1]}, "
                f"{r['masks']})")
        first = [head, ",".join(map(str, r["reference_views"])),
                 f"{r['orientation_err_deg']} ({r['orientation_err_deg_conf']})"]
        for i, (name, d) in enumerate(r["designs"].items()):
            per = " / ".join(f"{v['within_3mm']:.2f}" for v in d["per_view"].values())
            m = d["mean"]
            cells = (first if i == 0 else ["", "", ""]) + [
                name, per, f"**{m['within_3mm']:.3f}**", str(m["median_err_mm"]),
                f"{m['coverage']:.2f}", str(m["dir_30deg"]), f"{d['fused_precision']:.3f}",
                f"{d['fused_recall_seen']:.3f}", str(d["cpu_s_per_view"])]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def merge(paths, order) -> list:
    """One result per capture with the designs of every file, in ``order``."""
    by_capture = {}
    for path in paths:
        for r in json.loads(Path(path).read_text()):
            key = (r["capture"], tuple(r["reference_views"]))
            by_capture.setdefault(key, {**r, "designs": {}})["designs"].update(r["designs"])
    out = []
    for r in by_capture.values():
        r["designs"] = {k: r["designs"][k] for k in order if k in r["designs"]}
        out.append(r)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("captures", nargs="*", help="CAPTURE[:gt|:gtproj|:run:RUN]")
    ap.add_argument("--merge", nargs="+", default=None, metavar="JSON",
                    help="instead of measuring: merge the designs of earlier runs' --out files "
                    "(same captures and reference views) into one --markdown table")
    ap.add_argument("--designs", default="a,a_lift,b,c_mean,c,c_lift,d")
    ap.add_argument("--views", type=int, default=4)
    ap.add_argument("--frame", type=int, default=0)
    ap.add_argument("--smooth-sigma", type=float, default=MVSParams().orientation_smooth_px,
                    help="the orientation refinement's final smoothing, pixels (default: "
                    "MVSParams'; the ladder tables used 1.5, the default before)")
    ap.add_argument("--out", default=None)
    ap.add_argument("--markdown", default=None)
    a = ap.parse_args()
    if a.merge:
        text = markdown(merge(a.merge, a.designs.split(",")))
        if a.markdown:
            Path(a.markdown).write_text(text)
        print(text)
        return
    results = []
    for spec in a.captures:
        results.append(ladder(spec, a.designs.split(","), a.views, a.frame, a.smooth_sigma))
        if a.out:
            Path(a.out).write_text(json.dumps(results, indent=1))
        if a.markdown:
            Path(a.markdown).write_text(markdown(results))
    print(markdown(results))


if __name__ == "__main__":
    main()
