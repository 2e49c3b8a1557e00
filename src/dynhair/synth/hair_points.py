"""Stand-in for the line-aware MVS of §3: oriented hair points sampled from GT strands.

What :mod:`dynhair.static.mvs` is to produce (``RUN/hair_points``), made from the ground truth
so that the steps after it (isocurves, ribbons, direction of growth) can be built and measured
alone: for every view, the visible GT hair is sampled densely, one point kept per hair pixel
(what a per-pixel MVS gives its reference view), only where two or more views see the hair;
then ~1 mm position noise, a few degrees of tangent noise, random tangent signs and a share
of outliers. Scores of the ribbons built on these points are the ceiling of what the real
points can give.
"""

from __future__ import annotations

import numpy as np

from ..static.points import OrientedPoints

__all__ = ["standin_hair_points"]


def _dense_samples(strands: np.ndarray, spacing_m: float):
    """Points every ``spacing_m`` along every strand, with the index of the nearest vertex."""
    n, k = strands.shape[:2]
    seg = strands[:, 1:] - strands[:, :-1]                     # (N, K-1, 3)
    seg_len = np.linalg.norm(seg, axis=2).reshape(-1)
    count = np.maximum(1, np.ceil(seg_len / spacing_m)).astype(np.int64)
    seg_id = np.repeat(np.arange(len(seg_len)), count)
    start = np.repeat(np.cumsum(count) - count, count)
    frac = ((np.arange(len(seg_id)) - start) + 0.5) / count[seg_id]
    strand = seg_id // (k - 1)
    j = seg_id % (k - 1)
    a = strands[strand, j]
    p = a + frac[:, None] * seg.reshape(-1, 3)[seg_id]
    tang = seg.reshape(-1, 3)[seg_id] / np.maximum(seg_len[seg_id], 1e-12)[:, None]
    nearest = strand * k + j + (frac > 0.5)
    return p.astype(np.float32), tang.astype(np.float32), nearest


def standin_hair_points(strands, visibility, cameras, *, noise_m: float = 0.001,
                        angle_noise_deg: float = 5.0, outlier_fraction: float = 0.02,
                        min_views: int = 2, points_per_pixel: float = 1.0,
                        seed: int = 0) -> OrientedPoints:
    """Oriented points as a line-aware MVS would give them, from one frame's GT strands.

    Parameters
    ----------
    strands : (N, K, 3) float
        GT strands of the frame, world metres.
    visibility : (V, N, K) bool
        Which strand points each view sees (``dynhair.capture.read_gt_visibility`` for
        synthetic captures, ``dynhair.geometry.visibility.strand_visibility`` otherwise).
    cameras : sequence of V Cameras
        In the order of ``visibility``.
    noise_m : float
        Standard deviation of the 3D position noise (RMS over the three axes), metres.
    angle_noise_deg : float
        Standard deviation of the tangent noise, degrees.
    outlier_fraction : float
        Outliers added, as a share of the inliers: uniform in the hair's bounding box (2 cm
        margin), random tangents, low confidence.
    min_views : int
        A point is kept only where at least this many views see its strand vertex.
    points_per_pixel : float
        Points kept per hair pixel of each reference view (1: one per pixel, as a per-pixel
        MVS gives; less thins them out at random).
    seed : int
        Random seed.

    Returns
    -------
    OrientedPoints
        Points (world metres), undirected tangents (random signs), confidence in (0, 1]
        (inliers 0.5–1, outliers 0.1–0.5), ``view`` = the reference view.

    Examples
    --------
    >>> from dynhair.capture import Camera
    >>> cams = [Camera.look_at([x, -0.5, 0], [0, 0, 0], [0, 0, 1], 160, 120, 40.0) for x in (-0.2, 0.2)]
    >>> s = np.stack([np.zeros(20), np.zeros(20), np.linspace(-0.05, 0.05, 20)], 1)[None]
    >>> pts = standin_hair_points(s, np.ones((2, 1, 20), bool), cams, outlier_fraction=0)
    >>> bool(np.abs(pts.points[:, 2]).max() < 0.06), sorted(set(pts.view.tolist()))
    (True, [0, 1])
    """
    s = np.asarray(strands, np.float64)
    vis = np.asarray(visibility, bool)
    cams = list(cameras.values()) if isinstance(cameras, dict) else list(cameras)
    if s.ndim != 3 or s.shape[2] != 3 or s.shape[1] < 2:
        raise ValueError(f"strands must be (N, K >= 2, 3) world metres, got {s.shape}")
    if vis.shape != (len(cams),) + s.shape[:2]:
        raise ValueError(f"visibility must be (V, N, K) = ({len(cams)}, {s.shape[0]}, "
                         f"{s.shape[1]}) for {len(cams)} cameras, got {vis.shape}")
    rng = np.random.default_rng(seed)
    # sample finer than the finest pixel footprint of any view
    depth_scale = min(float(np.median(np.abs((s.reshape(-1, 3) @ c.R.T + c.t)[:, 2])))
                      / float(c.K[0, 0]) for c in cams) if cams else 1e-3
    p, tang, nearest = _dense_samples(s, 0.5 * depth_scale)
    seen = vis.reshape(len(cams), -1)[:, nearest]                # (V, S)
    located = seen.sum(0) >= min_views
    keep_idx, keep_view = [], []
    for v, cam in enumerate(cams):
        sel = np.flatnonzero(seen[v] & located)
        if not len(sel):
            continue
        uv, _ = cam.project(p[sel])
        px = np.round(uv).astype(np.int64)
        inside = (px[:, 0] >= 0) & (px[:, 0] < cam.width) & (px[:, 1] >= 0) & (px[:, 1] < cam.height)
        sel, px = sel[inside], px[inside]
        order = rng.permutation(len(sel))                        # a random sample per pixel
        _, first = np.unique((px[order, 1] * cam.width + px[order, 0]), return_index=True)
        chosen = sel[order[first]]
        if points_per_pixel < 1:
            chosen = chosen[rng.random(len(chosen)) < points_per_pixel]
        keep_idx.append(chosen)
        keep_view.append(np.full(len(chosen), v, np.int16))
    if not keep_idx:
        return OrientedPoints(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))
    idx = np.concatenate(keep_idx)
    view = np.concatenate(keep_view)
    m = len(idx)
    pts = p[idx] + rng.normal(0.0, noise_m / np.sqrt(3.0), (m, 3))
    t = tang[idx] + rng.normal(0.0, np.deg2rad(angle_noise_deg), (m, 3))
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    t *= rng.choice([-1.0, 1.0], m)[:, None]
    conf = rng.uniform(0.5, 1.0, m)
    n_out = int(round(outlier_fraction * m))
    if n_out:
        lo, hi = pts.min(0) - 0.02, pts.max(0) + 0.02
        out_p = rng.uniform(lo, hi, (n_out, 3))
        out_t = rng.normal(size=(n_out, 3))
        pts = np.concatenate([pts, out_p])
        t = np.concatenate([t, out_t / np.linalg.norm(out_t, axis=1, keepdims=True)])
        conf = np.concatenate([conf, rng.uniform(0.1, 0.5, n_out)])
        view = np.concatenate([view, rng.integers(0, len(cams), n_out).astype(np.int16)])
    return OrientedPoints(pts, t, conf, view)
