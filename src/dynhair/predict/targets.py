"""Φ^V of §4.2: the motion paths crossing each projected strand, and where they go at t′.

:func:`collect_targets` answers, for N projected strands of one view at once: which motion
paths pass within ``radius`` px of the strand's polyline at frame t, and where each of them
is at t′ (the target ``φ_{t,t'}(x_φ, y_φ, t')`` of eq. 3). Steps, all vectorised / numba:

1. sample every visible segment of each polyline every ``≤ spacing`` px (at the centres of
   equal sub-intervals);
2. :meth:`PathIndex.query_all` at the samples with radius ``radius + spacing / 2`` (so no
   path within ``radius`` of the polyline is missed between two samples) and frame offsets
   ``(0, t′ − t)``: positions at t (the path's sample, the "intersection" ``(x_φ, y_φ)``) and
   at t′ (NaN where the path does not reach t′; negative offsets read the path backwards);
3. keep one match per (strand, path) and only those whose sample at t lies within ``radius``
   of the polyline (exact point-to-segment distance);
4. with ``transport`` (default), carry the target by the path's offset from the strand:
   ``target = φ(t') + (c − φ(t))`` with ``c`` the closest point of ξ_t^V to ``φ(t)``. A path
   of a horizontal slice sits on an integer row, up to ``radius`` px from the strand, and its
   position carries the detector's sub-pixel bias; transporting keeps both out of the
   prediction (the strand moves *as* the path moves) instead of pulling the strand onto the
   path.

A dense flow (:class:`dynhair.motion.flow.DenseFlow`) in the list of indexes adds, for each
polyline sample of step 1, the sample itself as anchor and where the flow takes it at t′ as
target (no radius test, no transport: the sample lies on the strand).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

__all__ = ["PathTargets", "collect_targets", "sample_polylines"]


@dataclass(frozen=True)
class PathTargets:
    """Targets of N strands in one view, CSR by strand.

    Attributes
    ----------
    offsets : (N + 1,) int64, targets of strand ``i`` are ``offsets[i]:offsets[i + 1]``.
    target : (M, 2) float64, target image points at t′, pixels.
    anchor : (M, 2) float64, the path's image point at t, pixels.
    path : (M,) int64, path id (``+ index_number · 2**40`` for the second and later index;
        for a dense flow, the polyline sample's number).
    """

    offsets: np.ndarray
    target: np.ndarray
    anchor: np.ndarray
    path: np.ndarray

    @property
    def counts(self) -> np.ndarray:
        """(N,) int64 supporting paths per strand."""
        return np.diff(self.offsets)


def sample_polylines(uv, segment_ok, spacing: float):
    """Points every ``≤ spacing`` px along the usable segments of N polylines.

    Parameters
    ----------
    uv : (N, K, 2) float, pixels.
    segment_ok : (N, K - 1) bool, segments to sample.
    spacing : float, pixels.

    Returns
    -------
    x, y : (S,) float64 pixels; strand : (S,) int64 (non-decreasing); steep : (S,) bool,
    the sample's segment is at least as vertical as horizontal (``|dy| >= |dx|``).
    """
    uv = np.asarray(uv, np.float64)
    p0, p1 = uv[:, :-1], uv[:, 1:]
    length = np.linalg.norm(p1 - p0, axis=2)
    ok = segment_ok & np.isfinite(length)
    n = np.where(ok, np.maximum(np.ceil(length / spacing), 1), 0).astype(np.int64).ravel()
    total = int(n.sum())
    seg = np.repeat(np.arange(n.size), n)
    start = np.cumsum(n) - n
    u = (np.arange(total) - start[seg] + 0.5) / n[seg]
    a, b = p0.reshape(-1, 2)[seg], p1.reshape(-1, 2)[seg]
    pts = a + u[:, None] * (b - a)
    steep = np.abs(b[:, 1] - a[:, 1]) >= np.abs(b[:, 0] - a[:, 0])
    return pts[:, 0].copy(), pts[:, 1].copy(), seg // (uv.shape[1] - 1), steep


@numba.njit(cache=True, parallel=True, nogil=True)
def _first_per_path(strand_bounds, path, keep):
    """keep[m] for the first match of each path within each strand's range of matches."""
    for s in numba.prange(len(strand_bounds) - 1):
        a, b = strand_bounds[s], strand_bounds[s + 1]
        if b - a == 0:
            continue
        order = np.argsort(path[a:b], kind="mergesort")
        prev = -1
        for k in range(b - a):
            p = path[a + order[k]]
            if k == 0 or p != prev:
                keep[a + order[k]] = True
            prev = p


@numba.njit(cache=True, parallel=True, nogil=True)
def _closest_on_strands(uv, segment_ok, strand, pts, out_c, out_d):
    """Closest point of pts[m] on the usable segments of polyline uv[strand[m]]."""
    K = uv.shape[1]
    for m in numba.prange(len(strand)):
        s = strand[m]
        px, py = pts[m, 0], pts[m, 1]
        best = np.inf
        bx = np.nan
        by = np.nan
        for j in range(K - 1):
            if not segment_ok[s, j]:
                continue
            x0, y0 = uv[s, j, 0], uv[s, j, 1]
            ex, ey = uv[s, j + 1, 0] - x0, uv[s, j + 1, 1] - y0
            L2 = ex * ex + ey * ey
            a = 0.0
            if L2 > 1e-20:
                a = min(max(((px - x0) * ex + (py - y0) * ey) / L2, 0.0), 1.0)
            cx, cy = x0 + a * ex, y0 + a * ey
            d2 = (cx - px) ** 2 + (cy - py) ** 2
            if d2 < best:
                best, bx, by = d2, cx, cy
        out_c[m, 0] = bx
        out_c[m, 1] = by
        out_d[m] = math.sqrt(best)


def collect_targets(uv, segment_ok, t: int, t_prime: int, indices, radius: float = 2.0,
                    spacing: float = 1.0, transport: bool = True,
                    select_slices: bool = True, flow_spacing: float | None = None) -> PathTargets:
    """The motion paths crossing each of N projected strands and their targets at t′.

    Parameters
    ----------
    uv : (N, K, 2) float, the projected strands ξ_t^V, pixels.
    segment_ok : (N, K - 1) bool or None, segments that are visible in this view (paths near
        hidden segments belong to the hair in front, so they are not collected); None = all.
    t, t_prime : int frames.
    indices : a :class:`~dynhair.motion.PathIndex` or a list of them (one per slice
        direction), and/or dense flows (:class:`dynhair.motion.flow.DenseFlow`, anything
        with its ``advect(points, t, t_prime)``): each polyline sample (every ``≤ spacing``
        px of the visible segments) is then a target, where the flow takes it at t′.
    radius : float, px, how near a path must pass to the polyline (paper: 2).
    spacing : float, px, sampling step along the polyline.
    transport : bool, carry targets by the path's offset from the strand (module docstring).
    select_slices : with both a horizontal and a vertical index, query each only along the
        parts of the strand it crosses best: row slices where the projected segment is
        steeper than 45°, column slices elsewhere (the paper's remedy for slices running
        along the strand, §6 and Fig. 11). False: both everywhere.

    Returns
    -------
    PathTargets, targets grouped by strand (and, within a strand, by index then path).
    """
    uv = np.asarray(uv, np.float64)
    if uv.ndim != 3 or uv.shape[2] != 2 or uv.shape[1] < 2:
        raise ValueError(f"projected strands must be (N, K >= 2, 2) pixels, got {uv.shape}")
    N, K = uv.shape[:2]
    seg_ok = np.ones((N, K - 1), bool) if segment_ok is None else np.asarray(segment_ok, bool)
    if seg_ok.shape != (N, K - 1):
        raise ValueError(f"segment_ok must be (N, K - 1) = {(N, K - 1)}, got {seg_ok.shape}")
    if spacing <= 0 or radius <= 0 or (flow_spacing is not None and flow_spacing <= 0):
        raise ValueError(f"radius and spacing must be > 0 px, got {radius}, {spacing}")
    indices = list(indices) if isinstance(indices, (list, tuple)) else [indices]
    delta = int(t_prime) - int(t)
    qx, qy, qs, steep = sample_polylines(uv, seg_ok, spacing)
    flows = [(k, f) for k, f in enumerate(indices) if hasattr(f, "advect")]
    indices = [(k, i) for k, i in enumerate(indices) if not hasattr(i, "advect")]
    directions = {index.paths.direction for _, index in indices}
    by_orientation = select_slices and directions == {"horizontal", "vertical"}
    parts = []
    if flows:
        fx, fy, fs = (qx, qy, qs) if flow_spacing is None or flow_spacing == spacing else \
            sample_polylines(uv, seg_ok, flow_spacing)[:3]
    for k, flow in flows:
        # a dense flow: every sample of the visible polyline is its own target, the sample
        # advected to t' (it lies on the strand: nothing to transport)
        moved = flow.advect(np.stack([fx, fy], axis=1), int(t), int(t_prime))
        ok = np.isfinite(moved).all(axis=1)
        ids = np.flatnonzero(ok)
        parts.append((fs[ok], ids + (k << 40), np.stack([fx[ok], fy[ok]], axis=1), moved[ok]))
    for k, index in indices:
        use = np.ones(len(qx), bool)
        if by_orientation:
            # the slices most across the strand here (paper §6, Fig. 11): rows for steep
            # segments, columns for flat ones
            use = steep if index.paths.direction == "horizontal" else ~steep
        if not use.any():
            continue
        sx, sy, ss = qx[use], qy[use], qs[use]
        pm = index.query_all(sx, sy, int(t), deltas=(0, delta), radius=radius + 0.5 * spacing)
        strand = ss[pm.query_of()]
        path = pm.path + (k << 40)
        bounds = np.searchsorted(strand, np.arange(N + 1))
        keep = np.zeros(len(path), np.bool_)
        _first_per_path(bounds, path, keep)
        keep &= np.isfinite(pm.positions[:, 1, 0]) & np.isfinite(pm.positions[:, 0, 0])
        parts.append((strand[keep], path[keep], pm.positions[keep, 0].astype(np.float64),
                      pm.positions[keep, 1].astype(np.float64)))
    if not parts:
        z = np.zeros((0, 2))
        return PathTargets(np.zeros(N + 1, np.int64), z, z.copy(), np.zeros(0, np.int64))
    strand = np.concatenate([p[0] for p in parts])
    path = np.concatenate([p[1] for p in parts])
    anchor = np.concatenate([p[2] for p in parts])
    target = np.concatenate([p[3] for p in parts])
    close = np.empty_like(anchor)
    dist = np.empty(len(anchor))
    _closest_on_strands(uv, seg_ok, strand, anchor, close, dist)
    near = dist <= radius
    strand, path, anchor, target, close = strand[near], path[near], anchor[near], target[near], close[near]
    if transport:
        target = target + (close - anchor)
    order = np.argsort(strand, kind="stable")
    offsets = np.searchsorted(strand[order], np.arange(N + 1)).astype(np.int64)
    return PathTargets(offsets, target[order], anchor[order], path[order])
