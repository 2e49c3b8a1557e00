"""Ceiling of §3's fusion: perfect per-view depth and direction maps, the same fusion, scored.

    PYTHONPATH=src NUMBA_NUM_THREADS=1 python scripts/ceiling_hair_points.py CAPTURE \
        [--masks gt|gtproj|run:RUN] [--sweep min_views:depth_tol_m[:match_radius_px],...] [--out OUT.json]

Each reference view's map is the GT instead of the stereo: at every confident hair pixel
(inside the hair mask, orientation confidence >= ``min_confidence``) the depth of the nearest
GT point that view sees (visible GT points 0.5 mm apart splatted to their pixel, nearest
kept) and, as the direction,

* ``gt``: that point's 3D tangent;
* ``gt_plane``: the tangent projected into the pixel's line plane (the plane through the
  camera centre containing the pixel's 2D orientation line: the only directions the stereo's
  hypothesis can take);
* ``gt_all_pixels``: as ``gt`` at every mask pixel with a GT point (no confidence threshold);
* ``surface``: the depth where the hair becomes half opaque (the visibility rule's hair
  depth, :mod:`dynhair.geometry.visibility`) and the tangent of the visible GT point nearest
  it at the pixel: what a photo-consistent stereo would find.

Costs are 0, so ``max_cost`` keeps everything; the maps go through the same
:func:`dynhair.static.fusion.fuse_depth_maps` and :func:`score_hair_points` as the stereo
(``bench_hair_points.py``). ``min_views 1`` is the pixel selection's coverage alone.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_hair_points import _masks  # noqa: E402

from dynhair.capture import load_capture  # noqa: E402
from dynhair.evaluate.hair_points import densify_strands, score_hair_points  # noqa: E402
from dynhair.geometry.visibility import strand_visibility  # noqa: E402
from dynhair.orient import orientation_field  # noqa: E402
from dynhair.static.fusion import fuse_depth_maps  # noqa: E402
from dynhair.static.mvs import DepthMap, MVSParams, _gray, _ray_frames  # noqa: E402


def gt_zbuffer(cam, pts, tan, surface=None):
    """(H, W) nearest depth and (H, W, 3) tangent of the given (visible) GT points; with
    ``surface`` ((H, W) depth), the point nearest that depth at each pixel instead."""
    uv, z = cam.project(pts)
    iu, iv = np.floor(uv + 0.5).astype(int).T
    ok = (iu >= 0) & (iv >= 0) & (iu < cam.width) & (iv < cam.height) & (z > 0)
    gz = np.full((cam.height, cam.width), np.inf)
    gd = np.zeros((cam.height, cam.width, 3))
    if surface is None:
        order = np.argsort(-z[ok])                 # nearest written last
    else:
        order = np.argsort(-np.abs(z[ok] - surface[iv[ok], iu[ok]]))
    gz[iv[ok][order], iu[ok][order]] = z[ok][order]
    gd[iv[ok][order], iu[ok][order]] = tan[ok][order]
    return gz, gd


def surface_depth(cam, gt, verts, faces):
    """(H, W) depth where the hair becomes half opaque, else the head's (visibility's rule)."""
    from dynhair.geometry import raster
    from dynhair.geometry.visibility import FIBRE_OPACITY, STRAND_WIDTH_M

    n, k = gt.shape[:2]
    huv, hz = cam.project(verts)
    zbuf, _, _ = raster.rasterize_triangles(huv, hz, np.asarray(faces, np.int64), cam.width,
                                            cam.height)
    uv, z = cam.project(gt.reshape(-1, 3))
    focal = 0.5 * (cam.K[0, 0] + cam.K[1, 1])
    _, _, hd = raster.composite_segments(
        uv.astype(np.float32), z.astype(np.float32), np.zeros((n * k, 3), np.float32), n, k,
        zbuf, STRAND_WIDTH_M * focal, FIBRE_OPACITY, record_depth=True)
    return np.minimum(hd, zbuf)


def gt_map(view, cam, gz, gd, sel, theta, plane: bool) -> DepthMap:
    """A DepthMap holding the GT depth/direction at the ``sel`` pixels (cost 0)."""
    h, w = gz.shape
    ys, xs = np.nonzero(sel & np.isfinite(gz))
    z = gz[ys, xs]
    xn, e1, e2 = _ray_frames(cam, xs, ys, theta[ys, xs].astype(np.float64))
    d_world = gd[ys, xs]
    if plane:
        dc = d_world @ cam.R.T
        dc = np.sum(dc * e1, 1)[:, None] * e1 + np.sum(dc * e2, 1)[:, None] * e2
        dc /= np.maximum(np.linalg.norm(dc, axis=1, keepdims=True), 1e-12)
        d_world = dc @ cam.R
    x_cam = np.concatenate([xn, np.ones((len(xn), 1))], 1) * z[:, None]
    depth = np.full((h, w), np.nan, np.float32)
    pts = np.full((h, w, 3), np.nan, np.float32)
    dirs = np.full((h, w, 3), np.nan, np.float32)
    cost = np.full((h, w), np.nan, np.float32)
    depth[ys, xs] = z
    pts[ys, xs] = (x_cam - cam.t) @ cam.R
    dirs[ys, xs] = d_world
    cost[ys, xs] = 0.0
    return DepthMap(view, depth, pts, dirs, cost, cost.copy())


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("capture")
    ap.add_argument("--frame", type=int, default=0)
    ap.add_argument("--masks", default="gt")
    ap.add_argument("--sweep", default="1:0.003,2:0.003,2:0.003:1,2:0.004:1,3:0.003:1")
    ap.add_argument("--variants", default="gt,gt_plane,gt_all_pixels,surface")
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    cap = load_capture(a.capture)
    cams = [cap.view(v).camera for v in cap.view_names]
    base = MVSParams()
    frame = a.frame
    R, t = cap.head_pose(frame)
    verts = cap.head.vertices.astype(np.float64) @ R.T + t
    gt = cap.load_ground_truth(frame, frame + 1)[0]
    vis = strand_visibility(cams, gt, verts, cap.head.faces)
    masks = _masks(cap, frame, a.masks, cams, gt, vis)
    images = [cap.view(v).source.read(frame) for v in cap.view_names]
    pts, tan, src = densify_strands(gt, 0.0005)
    per_view = []
    for i, (cam, im, m) in enumerate(zip(cams, images, masks)):
        th, cf = orientation_field(_gray(im), n_orientations=base.n_orientations,
                                   refine_passes=base.refine_passes, mask=m)
        keep = vis[i].reshape(-1)[src]
        gz, gd = gt_zbuffer(cam, pts[keep], tan[keep])
        sz = surface_depth(cam, gt, verts, cap.head.faces)
        sz_, sd = gt_zbuffer(cam, pts[keep], tan[keep], sz)
        sz = np.where(np.isfinite(sz) & np.isfinite(sz_), sz, np.inf)
        per_view.append((cam, m, th, cf, gz, gd, sz, sd))
    report = {"capture": str(cap.root), "views": len(cams), "masks": a.masks,
              "size": [cams[0].width, cams[0].height], "variants": {}}
    for name in a.variants.split(","):
        maps = []
        for i, (cam, m, th, cf, gz, gd, sz, sd) in enumerate(per_view):
            sel = m if name == "gt_all_pixels" else m & (cf >= base.min_confidence)
            if name == "surface":
                gz, gd = sz, sd
            maps.append(gt_map(i, cam, gz, gd, sel, th, plane=name == "gt_plane"))
        res = {"pixels_per_view": int(np.mean([dm.valid.sum() for dm in maps]))}
        for spec in a.sweep.split(","):
            mv, dt, rad = (spec + ":0").split(":")[:3]
            p = replace(base, min_views=int(mv), depth_tol_m=float(dt), match_radius_px=int(rad))
            fp = fuse_depth_maps(maps, cams, p)
            sc = score_hair_points(fp.points, fp.tangents, gt, vis,
                                   thresholds=((0.003, 30.0),), recall_all=False)
            res[spec] = {"points": len(fp), "seen_share": round(sc["seen_share"], 3),
                         **sc["3mm_30deg"]}
            print(name, spec, json.dumps(res[spec]), flush=True)
        report["variants"][name] = res
    text = json.dumps(report, indent=1)
    if a.out:
        Path(a.out).write_text(text)
    print(text)


if __name__ == "__main__":
    main()
