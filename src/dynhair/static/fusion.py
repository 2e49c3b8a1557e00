"""Geometric consistency check and fusion of per-view line-stereo maps into oriented points.

Each reference view's hypotheses (:func:`dynhair.static.mvs.depth_map`) are checked against
every other view's map: the 3D point is projected into view ``j``; it *agrees* with ``j``
when ``j`` has a hypothesis (cost ≤ ``max_cost``) at that pixel whose depth in ``j`` differs
by at most ``depth_tol_m`` metres and whose 3D line differs in direction by at most
``angle_tol_deg`` degrees (sign-agnostic). A point that agrees with ``min_views - 1`` other
views (``min_views`` counting its own) is kept; its position is the mean of its own and the
agreeing views' points, its direction the sign-aligned mean of their directions, and its
confidence ``(1 - mean cost) · min(n_views, 4) / 4``. Kept points are thinned to the most
confident one per ``voxel_m`` voxel (each hair is seen by several views, so it is found
several times).

References
----------
Xu et al. 2014 §3 (per-frame point cloud); Nam et al. 2019 §4.3 (consistency and fusion);
Schönberger et al., *Pixelwise view selection for unstructured MVS*, ECCV 2016 (geometric
consistency filter).
"""

from __future__ import annotations

import numba
import numpy as np

from .mvs import DepthMap, MVSParams
from .points import OrientedPoints

__all__ = ["consistency_counts", "fuse_depth_maps", "thin_points"]


def _sparse(dm: DepthMap, max_cost: float):
    ok = dm.valid & (dm.cost <= max_cost)
    flat = np.flatnonzero(ok)
    return (flat, dm.points.reshape(-1, 3)[flat].astype(np.float64),
            dm.direction.reshape(-1, 3)[flat].astype(np.float64), dm.cost.reshape(-1)[flat])


def consistency_counts(depth_maps, cameras, params: MVSParams = MVSParams()):
    """For every kept hypothesis of every view: how many other views agree, and their mean.

    Parameters
    ----------
    depth_maps : sequence of DepthMap, one per view (``dm.view`` indexes ``cameras``).
    cameras : sequence of V Camera.
    params : MVSParams (``max_cost``, ``depth_tol_m`` metres, ``angle_tol_deg`` degrees).

    Returns
    -------
    list of per-map tuples ``(pixels (P,) int64 flat index, points (P, 3) float64 fused
    position, directions (P, 3) float64 fused unit direction, cost (P,) float32 own cost,
    mean_cost (P,) float64 over agreeing views, views (P,) int64 agreeing views incl. own)``.
    """
    cams = list(cameras)
    maps = list(depth_maps)
    for dm in maps:
        if not 0 <= dm.view < len(cams):
            raise ValueError(f"depth map of view {dm.view}: only {len(cams)} cameras given")
        c = cams[dm.view]
        if dm.depth.shape != (c.height, c.width):
            raise ValueError(f"depth map of view {dm.view} is {dm.depth.shape}, its camera "
                             f"({c.height}, {c.width})")
    sparse = [_sparse(dm, params.max_cost) for dm in maps]
    # dense lookups: which kept hypothesis sits at each pixel of each map
    lookup = []
    for dm, (flat, _, _, _) in zip(maps, sparse):
        idx = np.full(dm.depth.size, -1, np.int64)
        idx[flat] = np.arange(len(flat))
        lookup.append(idx)
    cos_tol = np.cos(np.radians(params.angle_tol_deg))
    out = []
    for a, (flat, pts, dirs, cost) in enumerate(sparse):
        acc_p = pts.copy()
        acc_d = dirs.copy()
        acc_c = cost.astype(np.float64).copy()
        n = np.ones(len(flat), np.int64)
        for b, dm in enumerate(maps):
            if b == a or len(flat) == 0:
                continue
            cam = cams[dm.view]
            uv, z = cam.project(pts)
            iu = np.floor(uv[:, 0] + 0.5).astype(np.int64)
            iv = np.floor(uv[:, 1] + 0.5).astype(np.int64)
            inside = (z > 0) & (iu >= 0) & (iv >= 0) & (iu < cam.width) & (iv < cam.height)
            _, opts, odirs, ocost = sparse[b]
            sel, dot = _best_match(z, dirs, iu, iv, inside, cam.width, cam.height, lookup[b],
                                   dm.depth.reshape(-1)[sparse[b][0]], odirs,
                                   params.depth_tol_m, cos_tol, params.match_radius_px)
            rows = np.flatnonzero(sel >= 0)
            sel = sel[rows]
            dot = dot[rows]
            if len(rows) == 0:
                continue
            acc_p[rows] += opts[sel]
            acc_d[rows] += np.sign(dot)[:, None] * odirs[sel]
            acc_c[rows] += ocost[sel]
            n[rows] += 1
        d = acc_d / np.maximum(np.linalg.norm(acc_d, axis=1, keepdims=True), 1e-12)
        out.append((flat, acc_p / n[:, None], d, cost, acc_c / n, n))
    return out


@numba.njit(cache=True)
def _best_match(z, dirs, iu, iv, inside, width, height, lookup, zb, odirs, depth_tol, cos_tol,
                radius):
    """Per projected point: the agreeing hypothesis of the other view nearest in depth within
    ``radius`` pixels of the projection (-1 if none), and the dot of the two directions."""
    n = z.shape[0]
    best = np.full(n, -1, np.int64)
    best_dot = np.zeros(n)
    for i in range(n):
        if not inside[i]:
            continue
        best_dz = np.inf
        for y in range(max(iv[i] - radius, 0), min(iv[i] + radius + 1, height)):
            for x in range(max(iu[i] - radius, 0), min(iu[i] + radius + 1, width)):
                h = lookup[y * width + x]
                if h < 0:
                    continue
                dz = abs(z[i] - zb[h])
                dot = dirs[i, 0] * odirs[h, 0] + dirs[i, 1] * odirs[h, 1] + dirs[i, 2] * odirs[h, 2]
                if dz <= depth_tol and abs(dot) >= cos_tol and dz < best_dz:
                    best_dz = dz
                    best[i] = h
                    best_dot[i] = dot
    return best, best_dot


def thin_points(points: OrientedPoints, voxel_m: float) -> OrientedPoints:
    """Keep the most confident point of each ``voxel_m`` voxel (0: keep all).

    Parameters
    ----------
    points : OrientedPoints.
    voxel_m : float, voxel edge, metres.

    Returns
    -------
    OrientedPoints, a subset, in decreasing confidence.

    Examples
    --------
    >>> p = OrientedPoints([[0, 0, 0], [1e-4, 0, 0], [0.01, 0, 0]], [[1, 0, 0]] * 3, [0.2, 0.9, 0.5])
    >>> thin_points(p, 0.001).confidence.tolist()
    [0.8999999761581421, 0.5]
    """
    if voxel_m <= 0 or len(points) == 0:
        return points
    order = np.argsort(-points.confidence, kind="stable")
    keys = np.floor(points.points[order] / voxel_m).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return points.subset(order[np.sort(first)])


def fuse_depth_maps(depth_maps, cameras, params: MVSParams = MVSParams()) -> OrientedPoints:
    """Consistent hypotheses of all views fused into one frame's oriented hair points.

    Parameters
    ----------
    depth_maps : sequence of DepthMap (one per reference view).
    cameras : sequence of V Camera (``DepthMap.view`` indexes it).
    params : MVSParams: ``max_cost`` (hypotheses above it are ignored), ``depth_tol_m``
        (metres), ``angle_tol_deg`` (degrees), ``min_views`` (agreeing views including the
        reference), ``voxel_m`` (thinning voxel, metres).

    Returns
    -------
    OrientedPoints with ``view`` the reference view each point came from and ``confidence =
    (1 - mean cost of the agreeing views) · min(views, 4) / 4``.

    References
    ----------
    Nam et al. 2019 §4.3; Xu et al. 2014 §3.
    """
    parts = consistency_counts(depth_maps, cameras, params)
    keep_p, keep_d, keep_c, keep_v = [], [], [], []
    for dm, (_, pts, dirs, _, mean_cost, n) in zip(depth_maps, parts):
        k = n >= params.min_views
        keep_p.append(pts[k])
        keep_d.append(dirs[k])
        keep_c.append(np.clip(1.0 - mean_cost[k], 0, 1) * np.minimum(n[k], 4) / 4.0)
        keep_v.append(np.full(int(k.sum()), dm.view, np.int16))
    if not keep_p:
        return OrientedPoints(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0))
    pts = OrientedPoints(np.concatenate(keep_p), np.concatenate(keep_d),
                         np.concatenate(keep_c), np.concatenate(keep_v))
    return thin_points(pts, params.voxel_m)


def reconstruct_hair_points(images, masks, cameras, head_vertices=None, head_faces=None,
                            params: MVSParams = MVSParams(), theta=None, conf=None,
                            return_maps: bool = False):
    """One frame's oriented 3D hair points from its images: line stereo of every view, fused.

    Parameters
    ----------
    images : sequence of V (H, W, 3) uint8 images (or (H, W) grey).
    masks : sequence of V (H, W) bool/uint8 hair masks.
    cameras : sequence of V :class:`dynhair.capture.camera.Camera`.
    head_vertices : None or (Vh, 3) float, the head mesh posed at this frame, world metres
        (``Capture.head_pose``); hair is kept in front of it and the hull is centred on it.
    head_faces : None or (F, 3) int.
    params : MVSParams.
    theta, conf : None or per-view orientation fields and confidences (else computed).
    return_maps : also return the per-view DepthMaps.

    Returns
    -------
    OrientedPoints (and the list of DepthMap when ``return_maps``).

    References
    ----------
    Xu et al. 2014 §3; Nam et al. 2019 §4.
    """
    from .depth import hair_depth_map
    from .mvs import head_depth, stack_views

    cams = list(cameras)
    has_head = head_vertices is not None and head_faces is not None and len(head_vertices)
    hz = [head_depth(cam, head_vertices, head_faces) for cam in cams] if has_head else None
    stack = stack_views(cams, images, masks, theta, conf, params, hz)
    if has_head:
        center = np.asarray(head_vertices, np.float64).reshape(-1, 3).mean(0)
    else:
        center = _hull_center(stack, cams)
    maps = [hair_depth_map(stack, cams, r, center, hz[r] if has_head else None, params)
            for r in range(len(cams))]
    pts = fuse_depth_maps(maps, cams, params)
    return (pts, maps) if return_maps else pts


def _hull_center(stack, cams) -> np.ndarray:
    """Without a head: the point closest to every camera's ray through its mask's centroid."""
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for i, cam in enumerate(cams):
        ys, xs = np.nonzero(stack.mask[i, :cam.height, :cam.width])
        if len(xs) == 0:
            continue
        o, d = cam.rays(np.array([[xs.mean(), ys.mean()]]))
        M = np.eye(3) - np.outer(d[0], d[0])
        A += M
        b += M @ o[0]
    if np.linalg.matrix_rank(A) < 3:
        raise ValueError("no head mesh given and the hair masks do not locate the hair "
                         "(fewer than 2 views with hair pixels)")
    return np.linalg.solve(A, b)
