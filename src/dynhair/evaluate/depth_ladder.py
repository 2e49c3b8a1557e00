"""The §3 depth ladder: candidate per-view hair-depth designs measured against the GT surface.

For one frame and a cluster of reference views (the view with the most hair pixels and its
nearest neighbours by baseline) each design gives a depth map per view; measured:

* per view, over the *confident hair pixels* (inside the hair mask, orientation confidence
  ≥ ``MVSParams.min_confidence``) where the GT hair reaches half opacity (the visibility rule's
  surface, :func:`surface_depth`): the share whose depth lies within 3 mm of that surface (a
  pixel without a hypothesis counts as a miss), the share with a hypothesis, the median depth
  error of those with one, and the share of those within 3 mm whose direction is within 30° of
  the GT tangent there;
* fused (:func:`dynhair.static.fusion.fuse_depth_maps`, the default fusion, the reference
  views' maps only): precision and recall at 3 mm / 30° over the GT hair two of those views see;
* CPU seconds per view of the design's depth step (``time.process_time``, one thread).

Designs (:data:`DESIGNS`): ``a`` the line PatchMatch (:func:`dynhair.static.mvs.depth_map`) with
its hypothesis' directions, ``a_lift`` its depths with lifted directions; ``b`` the front of the
visual hull (first depth inside every other view's mask, bounded by the head's z-buffer),
directions lifted; ``c`` the slanted-patch PatchMatch
(:func:`dynhair.static.patch_stereo.patch_depth_map`, best 2 of the views that see the point),
``c_mean`` the same averaged over all of them, ``c_lift`` c's depths with lifted directions;
``d`` c's cost over a hull-bounded depth volume aggregated by semi-global matching
(:func:`dynhair.static.patch_stereo.sgm_depth_map`), directions lifted; ``ceiling`` the GT
itself — the half-opacity surface's depth and the tangent of the visible GT point nearest it
at each confident pixel (cost 0): what a perfectly photo-consistent stereo would give, through
the same fusion.

Masks (``masks=``): ``gt`` a synthetic capture's GT coverage masks (``gt/masks/<view>/%04d.png``),
``gtproj`` the GT points each view sees projected and dilated 2 px (an oracle, for captures
without GT masks), ``run:RUN`` the ``hair_masks`` stage of a ``dynhair run`` folder.

``dynhair bench --only depth_ladder`` writes the table (:func:`format_ladder_table`) for the
synthetic standard and wind captures and the Cycles captures.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

#: the designs in table order, and the fusion's max_cost each is scored with
DESIGNS = {"a": 0.5, "a_lift": 0.5, "b": 1.0, "c_mean": 0.4, "c": 0.4, "c_lift": 0.4, "d": 0.4,
           "ceiling": 1.0}


@dataclass
class LadderFrame:
    """One frame of a capture with what the ladder scores against.

    Attributes: ``capture`` (Capture), ``frame``, ``cameras`` (V Camera), ``images`` (V (H, W, 3)
    uint8), ``masks`` (V (H, W) bool), ``head_vertices`` ((M, 3) float64 world, posed),
    ``head_faces``, ``gt`` ((N, K, 3) GT strands, m), ``visibility`` ((V, N, K) bool, which
    view sees each GT point)."""

    capture: object
    frame: int
    cameras: list
    images: list
    masks: list
    head_vertices: np.ndarray
    head_faces: np.ndarray
    gt: np.ndarray
    visibility: np.ndarray


def projected_gt_masks(cameras, gt, visibility, dilate_px: int = 2) -> list:
    """Oracle hair masks: the GT points each view sees, projected and dilated ``dilate_px``.

    ``gt`` (N, K, 3) strands, ``visibility`` (V, N, K) bool → V (H, W) bool masks."""
    import cv2

    from .hair_points import densify_strands

    pts, _, src = densify_strands(gt, 0.0005)
    out = []
    for cam, vis in zip(cameras, visibility):
        uv, z = cam.project(pts[vis.reshape(-1)[src]])
        m = np.zeros((cam.height, cam.width), np.uint8)
        ok = cam.in_image(uv) & (z > 0)
        iu, iv = np.floor(uv[ok] + 0.5).astype(int).T
        m[iv, iu] = 1
        out.append(cv2.dilate(m, np.ones((2 * dilate_px + 1,) * 2, np.uint8)) > 0)
    return out


def frame_masks(capture, frame: int, spec: str, cameras, gt, visibility) -> list:
    """V (H, W) bool hair masks of ``frame``: ``spec`` ``gt``, ``gtproj`` or ``run:RUN``
    (module doc)."""
    import cv2

    if spec == "gtproj":
        return projected_gt_masks(cameras, gt, visibility)
    if spec != "gt" and not spec.startswith("run:"):
        raise ValueError(f"masks {spec!r}: use gt, gtproj or run:RUN")
    out = []
    for v in capture.view_names:
        if spec == "gt":
            path = Path(capture.root) / "gt" / "masks" / v / f"{frame:04d}.png"
        else:
            path = Path(spec.split(":", 1)[1]) / "hair_masks" / f"{v}_f{frame:06d}" / "mask.png"
        m = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if m is None:
            raise FileNotFoundError(f"{path}: no mask (masks 'gt' needs a synthetic capture's "
                                    "GT masks; 'run:RUN' a run with the hair_masks stage; "
                                    "'gtproj' works on any capture with GT strands)")
        out.append(m > (0 if spec == "gt" else 127))
    return out


def load_ladder_frame(capture, frame: int = 0, masks: str = "gt") -> LadderFrame:
    """Read one frame of a capture with GT (path or Capture) for the ladder."""
    from ..capture import load_capture
    from ..geometry.visibility import strand_visibility

    cap = load_capture(capture) if isinstance(capture, (str, Path)) else capture
    if cap.ground_truth is None:
        raise ValueError(f"{cap.root}: no ground truth (gt/strands.npz); the depth ladder "
                         "scores against GT")
    cams = [cap.view(v).camera for v in cap.view_names]
    R, t = cap.head_pose(frame)
    verts = cap.head.vertices.astype(np.float64) @ R.T + t
    gt = cap.load_ground_truth(frame, frame + 1)[0]
    vis = strand_visibility(cams, gt, verts, cap.head.faces)
    return LadderFrame(cap, frame, cams, [cap.view(v).source.read(frame) for v in cap.view_names],
                       frame_masks(cap, frame, masks, cams, gt, vis), verts, cap.head.faces,
                       gt, vis)


def gt_zbuffer(camera, points, tangents, surface=None):
    """(H, W) depth and (H, W, 3) tangent of the given (visible) GT points splatted to their
    pixel: the nearest point, or with ``surface`` ((H, W) depth, m) the point nearest that
    depth (inf / 0 where no point falls)."""
    uv, z = camera.project(points)
    iu, iv = np.floor(uv + 0.5).astype(int).T
    ok = (iu >= 0) & (iv >= 0) & (iu < camera.width) & (iv < camera.height) & (z > 0)
    gz = np.full((camera.height, camera.width), np.inf)
    gd = np.zeros((camera.height, camera.width, 3))
    order = (np.argsort(-z[ok]) if surface is None      # the nearest written last
             else np.argsort(-np.abs(z[ok] - surface[iv[ok], iu[ok]])))
    gz[iv[ok][order], iu[ok][order]] = z[ok][order]
    gd[iv[ok][order], iu[ok][order]] = tangents[ok][order]
    return gz, gd


def surface_depth(camera, gt, head_vertices, head_faces) -> np.ndarray:
    """(H, W) camera-frame depth (m) where the GT hair becomes half opaque, else the head's
    (the rule of :mod:`dynhair.geometry.visibility`)."""
    from ..geometry import raster
    from ..geometry.visibility import FIBRE_OPACITY, STRAND_WIDTH_M

    n, k = gt.shape[:2]
    huv, hz = camera.project(head_vertices)
    zbuf, _, _ = raster.rasterize_triangles(huv, hz, np.asarray(head_faces, np.int64),
                                            camera.width, camera.height)
    uv, z = camera.project(gt.reshape(-1, 3))
    focal = 0.5 * (camera.K[0, 0] + camera.K[1, 1])
    _, _, hd = raster.composite_segments(
        uv.astype(np.float32), z.astype(np.float32), np.zeros((n * k, 3), np.float32), n, k,
        zbuf, STRAND_WIDTH_M * focal, FIBRE_OPACITY, record_depth=True)
    return np.minimum(hd, zbuf)


def _map_from_pixels(view: int, camera, xs, ys, z, directions):
    from ..static.mvs import DepthMap

    h, w = camera.height, camera.width
    out = [np.full((h, w), np.nan, np.float32), np.full((h, w, 3), np.nan, np.float32),
           np.full((h, w, 3), np.nan, np.float32), np.full((h, w), np.nan, np.float32)]
    out[0][ys, xs] = z
    out[1][ys, xs] = camera.unproject(np.stack([xs, ys], 1).astype(np.float64), z)
    out[2][ys, xs] = directions
    out[3][ys, xs] = 0.0
    return DepthMap(view, out[0], out[1], out[2], out[3], out[3].copy())


def hull_front_map(stack, cameras, reference: int, center, head_z, params):
    """Design b: each confident hair pixel's first depth inside the visual hull, directions
    lifted from the views' orientations (:func:`dynhair.static.lift.lift_directions`)."""
    from ..static.lift import lift_directions
    from ..static.mvs import hull_depth_range

    cam = cameras[reference]
    h, w = cam.height, cam.width
    sel = (stack.mask[reference, :h, :w] > 0) & (stack.conf[reference, :h, :w]
                                                 >= params.min_confidence)
    ys, xs = np.nonzero(sel)
    lo, hi = hull_depth_range(cam, stack, reference, xs, ys, center, params.hull_radius_m,
                              params.hull_samples, params.hull_head_occludes)
    hi = np.minimum(hi, head_z[ys, xs] - params.head_margin_m)
    ok = np.isfinite(lo) & np.isfinite(hi) & (hi >= lo)
    xs, ys, z = xs[ok], ys[ok], lo[ok].astype(np.float64)
    d, _ = lift_directions(cam.unproject(np.stack([xs, ys], 1).astype(np.float64), z), stack)
    return _map_from_pixels(reference, cam, xs, ys, z, d)


def with_lifted_directions(depth_map, stack):
    """The same depths, directions lifted from the views' orientations (the map's own kept
    where fewer than two views see a point)."""
    from ..static.lift import lift_directions
    from ..static.mvs import DepthMap

    ok = depth_map.valid
    d, _ = lift_directions(depth_map.points[ok], stack, fallback=depth_map.direction[ok])
    dirs = depth_map.direction.copy()
    dirs[ok] = d
    return DepthMap(depth_map.view, depth_map.depth, depth_map.points, dirs, depth_map.cost,
                    depth_map.tilt)


def orientation_error(cameras, thetas, confs, frame: LadderFrame, min_confidence: float = 0.1):
    """Median angle (degrees) between the 2D orientation fields and the projected tangents of
    the visible GT points, over all views: (all points, points where confidence ≥
    ``min_confidence``)."""
    from .hair_points import densify_strands

    pts, tan, src = densify_strands(frame.gt, 0.0005)
    errs, errs_c = [], []
    for j, cam in enumerate(cameras):
        k = frame.visibility[j].reshape(-1)[src]
        P, T = pts[k][::10], tan[k][::10]
        a, _ = cam.project(P)
        b, _ = cam.project(P + 0.001 * T)
        ang = np.arctan2(b[:, 1] - a[:, 1], b[:, 0] - a[:, 0])
        iu, iv = np.floor(a + 0.5).astype(int).T
        ok = (iu >= 0) & (iv >= 0) & (iu < cam.width) & (iv < cam.height)
        d = np.abs(ang[ok] - thetas[j][iv[ok], iu[ok]]) % np.pi
        d = np.degrees(np.minimum(d, np.pi - d))
        errs.append(d)
        errs_c.append(d[confs[j][iv[ok], iu[ok]] >= min_confidence])
    return tuple(round(float(np.median(np.concatenate(e))), 1) if sum(map(len, e)) else None
                 for e in (errs, errs_c))


def per_view_depth(depth_map, surface_z, surface_dir, selected) -> dict:
    """Depth and direction scores of one map against the GT surface at the ``selected``
    (H, W) pixels (``surface_z`` (H, W) m, ``surface_dir`` (H, W, 3))."""
    has = selected & depth_map.valid
    err = np.abs(depth_map.depth[has] - surface_z[has])
    good = err < 0.003
    d, g = depth_map.direction[has][good], surface_dir[has][good]
    cosang = np.abs(np.sum(d * g, 1)) / np.maximum(
        np.linalg.norm(d, axis=1) * np.linalg.norm(g, axis=1), 1e-12)
    n = max(int(selected.sum()), 1)
    return {"pixels": int(selected.sum()), "coverage": round(float(has.sum() / n), 3),
            "within_3mm": round(float(good.sum() / n), 3),
            "median_err_mm": round(float(np.median(err)) * 1e3, 2) if len(err) else None,
            "dir_30deg": round(float((cosang >= np.cos(np.radians(30))).mean()), 3)
            if len(cosang) else None}


def fusion_sweep(depth_maps, cameras, gt, visibility, settings, params=None) -> list[dict]:
    """The same maps fused with other settings, the points scored at 3 mm / 30°.

    ``settings``: strings ``min_views:depth_tol_m:max_cost:match_radius_px`` (e.g.
    ``"4:0.003:0.3:2"``); ``params``: the MVSParams they change (default MVSParams()).
    Returns one dict per setting: ``setting``, ``points``, ``precision``, ``recall_seen``."""
    from ..static.fusion import fuse_depth_maps
    from ..static.mvs import MVSParams
    from .hair_points import score_hair_points

    base = params or MVSParams()
    rows = []
    for spec in settings:
        try:
            mv, dt, mc, rad = spec.split(":")
            p = replace(base, min_views=int(mv), depth_tol_m=float(dt), max_cost=float(mc),
                        match_radius_px=int(rad))
        except ValueError:
            raise ValueError(f"fusion setting {spec!r}: use min_views:depth_tol_m:max_cost:"
                             "match_radius_px, e.g. 4:0.003:0.3:2") from None
        pts = fuse_depth_maps(depth_maps, cameras, p)
        sc = score_hair_points(pts.points, pts.tangents, gt, visibility,
                               thresholds=((0.003, 30.0),), recall_all=False)["3mm_30deg"]
        rows.append({"setting": spec, "points": len(pts), "precision": sc["precision"],
                     "recall_seen": sc["recall_seen"]})
    return rows


def depth_ladder(capture, masks: str = "gt", designs=tuple(DESIGNS), n_views: int = 4,
                 frame: int = 0, smooth_sigma: float | None = None, sweep=()) -> dict:
    """Measure each design of :data:`DESIGNS` on one frame (module doc).

    Parameters
    ----------
    capture : capture folder (or Capture) with GT strands.
    masks : ``gt``, ``gtproj`` or ``run:RUN``.
    designs : names from :data:`DESIGNS`, measured in this order.
    n_views : reference views (the one with most hair pixels and its nearest neighbours).
    frame : the frame measured.
    smooth_sigma : the orientation field's final smoothing, px (None: MVSParams').
    sweep : fusion settings (:func:`fusion_sweep`) also tried on each design's maps.

    Returns
    -------
    dict: ``capture``, ``masks``, ``views``, ``size``, ``frame``, ``reference_views``,
    ``orientation_s_per_view``, ``orientation_err_deg`` (all, confident), and ``designs``:
    name → ``cpu_s_per_view``, ``per_view`` (view → :func:`per_view_depth`), ``mean``,
    ``fused_points``, ``fused_precision``, ``fused_recall_seen``, ``max_cost``, ``sweep``.
    """
    from ..orient import orientation_field
    from ..static.fusion import fuse_depth_maps
    from ..static.mvs import MVSParams, _gray, depth_map, head_depth, select_neighbors, stack_views
    from ..static.patch_stereo import PatchStereoParams, bandpass, patch_depth_map, sgm_depth_map
    from .hair_points import densify_strands, score_hair_points

    unknown = [d for d in designs if d not in DESIGNS]
    if unknown:
        raise ValueError(f"unknown depth-ladder design(s) {unknown}; choose from {list(DESIGNS)}")
    fr = load_ladder_frame(capture, frame, masks)
    cams, base = fr.cameras, MVSParams()
    sigma = base.orientation_smooth_px if smooth_sigma is None else smooth_sigma
    t0 = time.process_time()
    th, cf = zip(*[orientation_field(_gray(im), n_orientations=base.n_orientations,
                                     refine_passes=base.refine_passes, mask=m,
                                     smooth_sigma=sigma)
                   for im, m in zip(fr.images, fr.masks)])
    t_orient = (time.process_time() - t0) / len(cams)
    hz = [head_depth(c, fr.head_vertices, fr.head_faces) for c in cams]
    stack = stack_views(cams, fr.images, fr.masks, th, cf, base, hz)
    center = fr.head_vertices.mean(0)
    r0 = int(np.argmax([m.sum() for m in fr.masks]))
    refs = [r0] + [int(r) for r in select_neighbors(cams, center, r0, n_views - 1)]
    pts, tan, src = densify_strands(fr.gt, 0.0005)
    surfaces = {}
    for r in refs:
        keep = fr.visibility[r].reshape(-1)[src]
        sz = surface_depth(cams[r], fr.gt, fr.head_vertices, fr.head_faces)
        hair = sz < hz[r] - 1e-6                     # the hair, not the head, is half opaque
        sz_near, sd = gt_zbuffer(cams[r], pts[keep], tan[keep], sz)
        sel = fr.masks[r] & (cf[r] >= base.min_confidence) & hair & np.isfinite(sz_near)
        surfaces[r] = (np.where(hair, sz, np.nan), sd, sel)
    o_err = orientation_error(cams, th, cf, fr, base.min_confidence)
    out = {"capture": str(fr.capture.root), "masks": masks, "views": len(cams),
           "size": [cams[0].width, cams[0].height], "frame": frame, "reference_views": refs,
           "orientation_s_per_view": round(t_orient, 3), "orientation_err_deg": list(o_err),
           "designs": {}}
    pp = PatchStereoParams()
    bp = bandpass(stack.gray, pp.bandpass_sigmas_px) if \
        {"c", "c_mean", "c_lift", "d"} & set(designs) else None
    cached = {}

    def line_maps():
        if "a" not in cached:
            line = replace(base, directions="line", stereo="line")
            cached["a"] = [depth_map(stack, cams, r, center, hz[r], line) for r in refs]
        return cached["a"]

    def patch_maps():
        if "c" not in cached:
            cached["c"] = [patch_depth_map(stack, cams, r, center, hz[r], pp, bp) for r in refs]
        return cached["c"]

    for name in designs:
        t0 = time.process_time()
        if name in ("a", "a_lift"):
            maps = line_maps() if name == "a" else [with_lifted_directions(m, stack)
                                                    for m in line_maps()]
        elif name == "b":
            maps = [hull_front_map(stack, cams, r, center, hz[r], base) for r in refs]
        elif name in ("c", "c_lift"):
            maps = patch_maps() if name == "c" else [with_lifted_directions(m, stack)
                                                     for m in patch_maps()]
        elif name == "c_mean":
            maps = [patch_depth_map(stack, cams, r, center, hz[r], replace(pp, best_k=0), bp)
                    for r in refs]
        elif name == "d":
            maps = [with_lifted_directions(sgm_depth_map(stack, cams, r, center, hz[r], pp, bp),
                                           stack) for r in refs]
        else:                                          # the ceiling: the GT surface itself
            maps = []
            for r in refs:
                sz, sd, sel = surfaces[r]
                ys, xs = np.nonzero(sel & np.isfinite(sz))
                maps.append(_map_from_pixels(r, cams[r], xs, ys, sz[ys, xs], sd[ys, xs]))
        sec = (time.process_time() - t0) / len(refs)
        views = {int(r): per_view_depth(m, *surfaces[r]) for r, m in zip(refs, maps)}
        fused = fuse_depth_maps(maps, cams, replace(base, max_cost=DESIGNS[name]))
        sc = score_hair_points(fused.points, fused.tangents, fr.gt, fr.visibility[refs],
                               thresholds=((0.003, 30.0),), recall_all=False)["3mm_30deg"]
        mean = {k: (round(float(np.mean(vals)), 3) if vals else None) for k in
                ("coverage", "within_3mm", "median_err_mm", "dir_30deg")
                for vals in [[v[k] for v in views.values() if v[k] is not None]]}
        out["designs"][name] = {
            "cpu_s_per_view": round(sec, 2), "per_view": views, "mean": mean,
            "fused_points": len(fused), "fused_precision": sc["precision"],
            "fused_recall_seen": sc["recall_seen"], "max_cost": DESIGNS[name],
            "sweep": fusion_sweep(maps, cams, fr.gt, fr.visibility[refs], sweep, base)}
    return out


def format_ladder_table(results) -> str:
    """Markdown table of :func:`depth_ladder` results (one block of rows per capture)."""
    def cell(x, fmt="{:.3f}"):
        return "–" if x is None else fmt.format(x)

    lines = ["| capture (views, size, masks) | ref views | 2D orient. err ° | design | "
             "within 3 mm (per view) | mean | median err mm | coverage | dir ≤30° | fused P | "
             "fused R | CPU s/view |", "|---" * 12 + "|"]
    for r in results:
        err = r["orientation_err_deg"]
        first = [f"{Path(r['capture']).name} ({r['views']}, {r['size'][0]}×{r['size'][1]}, "
                 f"{r['masks']})", ",".join(map(str, r["reference_views"])),
                 f"{cell(err[0], '{}')} ({cell(err[1], '{}')})"]
        for i, (name, d) in enumerate(r["designs"].items()):
            m = d["mean"]
            lines.append("| " + " | ".join((first if i == 0 else ["", "", ""]) + [
                name, " / ".join(f"{v['within_3mm']:.2f}" for v in d["per_view"].values()),
                f"**{cell(m['within_3mm'])}**", cell(m["median_err_mm"], "{:.2f}"),
                cell(m["coverage"], "{:.2f}"), cell(m["dir_30deg"]),
                f"{d['fused_precision']:.3f}", f"{d['fused_recall_seen']:.3f}",
                f"{d['cpu_s_per_view']:.2f}"]) + " |")
    return "\n".join(lines)
