"""Why the line stereo misses on a capture: GT depth as an oracle, for one reference view.

    PYTHONPATH=src NUMBA_NUM_THREADS=1 python scripts/diag_hair_points.py CAPTURE VIEW \
        [MASKS] [field=value ...]

Prints the depth error of the found hypotheses against the GT z-buffer (visible GT points,
0.5 mm apart), how far the GT tangent lies from the pixel's line plane (2D orientation
error), the cost at the GT hypothesis against the found one (is the cost or the search
failing?), and the 2D orientation error of every neighbour view at the visible GT points.
MASKS: ``gtproj`` (default), ``gt`` or ``run:RUN`` as in bench_hair_points.py.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_hair_points import _masks  # noqa: E402

from dynhair.capture import load_capture  # noqa: E402
from dynhair.evaluate.hair_points import densify_strands  # noqa: E402
from dynhair.geometry.visibility import strand_visibility  # noqa: E402
from dynhair.static.mvs import (  # noqa: E402
    MVSParams,
    _ray_frames,
    depth_map,
    head_depth,
    line_cost,
    select_neighbors,
    stack_views,
)


def _gt_zbuffer(cam, pts, tan):
    uv, z = cam.project(pts)
    iu, iv = np.floor(uv + 0.5).astype(int).T
    ok = (iu >= 0) & (iv >= 0) & (iu < cam.width) & (iv < cam.height) & (z > 0)
    gz = np.full((cam.height, cam.width), np.inf)
    gd = np.zeros((cam.height, cam.width, 3))
    order = np.argsort(-z[ok])                 # nearest written last
    gz[iv[ok][order], iu[ok][order]] = z[ok][order]
    gd[iv[ok][order], iu[ok][order]] = tan[ok][order]
    return gz, gd


def main():
    cap = load_capture(sys.argv[1])
    ref = int(sys.argv[2])
    spec = sys.argv[3] if len(sys.argv) > 3 and "=" not in sys.argv[3] else "gtproj"
    p = MVSParams()
    for kv in [a for a in sys.argv[3:] if "=" in a]:
        k, v = kv.split("=")
        p = replace(p, **{k: type(getattr(p, k))(v)})
    cams = [cap.view(v).camera for v in cap.view_names]
    R, t = cap.head_pose(0)
    verts = cap.head.vertices @ R.T + t
    faces = cap.head.faces
    gt = cap.load_ground_truth(0, 1)[0]
    vis = strand_visibility(cams, gt, verts, faces)
    masks = _masks(cap, 0, spec, cams, gt, vis)
    images = [cap.view(v).source.read(0) for v in cap.view_names]
    st = stack_views(cams, images, masks, params=p,
                     head_z=[head_depth(c, verts, faces) for c in cams])
    cam = cams[ref]
    pts, tan, src = densify_strands(gt, 0.0005)
    keep = vis[ref].reshape(-1)[src]
    gz, gd = _gt_zbuffer(cam, pts[keep], tan[keep])
    t0 = time.process_time()
    dm = depth_map(st, cams, ref, verts.mean(0), head_depth(cam, verts, faces), p)
    out = {"cpu_s": round(time.process_time() - t0, 3), "hypotheses": int(dm.valid.sum())}
    sel = dm.valid & np.isfinite(gz)
    ys, xs = np.nonzero(sel)
    err = np.abs(dm.depth[sel] - gz[sel])
    out.update(with_gt=int(sel.sum()), depth_err_median_mm=round(float(np.median(err)) * 1e3, 2),
               share_within_3mm=round(float((err < 0.003).mean()), 3))
    xn, e1, e2 = _ray_frames(cam, xs, ys, st.theta[ref, ys, xs].astype(float))
    Dc = gd[ys, xs] @ cam.R.T
    u1, u2 = np.sum(Dc * e1, 1), np.sum(Dc * e2, 1)
    tilt = np.where(u1 < 0, np.arctan2(-u2, -u1), np.arctan2(u2, u1))
    off = np.abs(np.sum(Dc * np.cross(e1, e2), 1))
    out["gt_tangent_off_plane_deg_median"] = round(float(np.degrees(np.arcsin(np.median(off)))), 1)
    nb = select_neighbors(cams, verts.mean(0), ref, p.neighbors, p.min_angle_deg, p.max_angle_deg)
    s = np.random.default_rng(0).permutation(len(xs))[:1500]
    lim = np.radians(p.max_tilt_deg)
    cg = line_cost(st, ref, nb, cam, xs[s], ys[s], gz[ys[s], xs[s]], np.clip(tilt[s], -lim, lim), p)
    cf = dm.cost[ys[s], xs[s]]
    good = err[s] < 0.003
    out.update(cost_at_gt_median=round(float(np.median(cg)), 3),
               cost_found_median=round(float(np.median(cf)), 3),
               share_gt_cheaper=round(float((cg < cf - 1e-6).mean()), 3),
               found_cost_good=round(float(np.median(cf[good])), 3) if good.any() else None,
               found_cost_bad=round(float(np.median(cf[~good])), 3) if (~good).any() else None,
               neighbors=nb.tolist(), orientation_err_deg={})
    for j in nb:
        cj = cams[j]
        kj = vis[j].reshape(-1)[src]
        P, T = pts[kj][::20], tan[kj][::20]
        a, _ = cj.project(P)
        b, _ = cj.project(P + 0.001 * T)
        ang = np.arctan2(b[:, 1] - a[:, 1], b[:, 0] - a[:, 0])
        iu, iv = np.floor(a + 0.5).astype(int).T
        ok = (iu >= 0) & (iv >= 0) & (iu < cj.width) & (iv < cj.height)
        th, c = st.theta[j, iv[ok], iu[ok]], st.conf[j, iv[ok], iu[ok]]
        d = np.abs(ang[ok] - th) % np.pi
        d = np.degrees(np.minimum(d, np.pi - d))
        out["orientation_err_deg"][int(j)] = {
            "median": round(float(np.median(d)), 1), "conf_median": round(float(np.median(c)), 2),
            "median_conf_gt_0.5": round(float(np.median(d[c > 0.5])), 1) if (c > 0.5).any() else None}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
