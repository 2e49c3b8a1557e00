"""Φ^V of §4.2: the motion paths crossing each projected strand, and where they go at t′.

:func:`collect_targets` answers, for N projected strands of one view at once: which motion
paths pass within ``radius`` px of the strand's polyline at frame t, and where each of them
is at t′ (the target ``φ_{t,t'}(x_φ, y_φ, t')`` of eq. 3). One numba kernel per index walks
all strands (``prange``), without a Python loop or an intermediate array per sample:

1. each usable segment visits the slices (rows of a horizontal index, columns of a vertical
   one) that its capsule of radius ``radius`` crosses and, in each, binary-searches the
   index's samples at frame t whose position along the slice is within ``radius`` of the
   part of the segment near that slice (a superset of the capsule);
2. a sample is the path at frame t (one sample per path and frame); it is kept when its exact
   distance to the polyline is within ``radius`` and the path reaches t′ (negative
   offsets read the path backwards), counted once per strand (from the first segment
   within ``radius`` of it), with its closest point ``c`` on the polyline;
3. with ``transport`` (default), carry the target by the path's offset from the strand:
   ``target = φ(t') + (c − φ(t))`` with ``c`` the closest point of ξ_t^V to ``φ(t)``. A path
   of a horizontal slice sits on an integer row, up to ``radius`` px from the strand, and its
   position carries the detector's sub-pixel bias; transporting keeps both out of the
   prediction (the strand moves *as* the path moves) instead of pulling the strand onto the
   path.

A dense flow (:class:`dynhair.motion.flow.DenseFlow`) in the list of indexes adds, for
samples every ``≤ flow_spacing`` px of the visible polyline, the sample itself as anchor
and where the flow takes it at t′ as target (no radius test, no transport: the sample lies
on the strand). ``PathTargets.from_flow`` marks those targets and ``path_counts`` counts
the motion paths alone.

:func:`collect_targets_multi` does the search once for several t′ (only the lookup of each
path's sample at t′ depends on it): the E-step's warps of frame t to t ± 1..3 and the
support tests share one search.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from ..motion.index import _lower_bound, _positions  # the path index's own search and lookup

__all__ = ["PathTargets", "collect_targets", "collect_targets_multi", "sample_polylines"]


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
    from_flow : (M,) bool or None, which targets come from a dense flow (its samples along
        the strand) rather than from a motion path; None: not recorded (all paths).
    """

    offsets: np.ndarray
    target: np.ndarray
    anchor: np.ndarray
    path: np.ndarray
    from_flow: np.ndarray | None = None

    @property
    def counts(self) -> np.ndarray:
        """(N,) int64 targets per strand (motion paths and dense-flow samples)."""
        return np.diff(self.offsets)

    @property
    def path_counts(self) -> np.ndarray:
        """(N,) int64 motion paths per strand (the targets not from a dense flow): what
        §5.1's "intersecting motion paths" counts."""
        if self.from_flow is None:
            return self.counts
        n = len(self.offsets) - 1
        strand = np.repeat(np.arange(n), self.counts)
        return np.bincount(strand[~self.from_flow], minlength=n).astype(np.int64)


def sample_polylines(uv, segment_ok, spacing: float):
    """Points every ``≤ spacing`` px along the usable segments of N polylines.

    Parameters
    ----------
    uv : (N, K, 2) float, pixels.
    segment_ok : (N, K - 1) bool, segments to sample.
    spacing : float, pixels.

    Returns
    -------
    x, y : (S,) float64 pixels; strand : (S,) int64 (non-decreasing).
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
    return pts[:, 0].copy(), pts[:, 1].copy(), seg // (uv.shape[1] - 1)


@numba.njit(cache=True, nogil=True, inline="always")
def _segment_distance2(uv, s, j, px, py, out):
    """Squared distance of (px, py) to segment j of polyline s; out[:2] = the closest point."""
    x0, y0 = uv[s, j, 0], uv[s, j, 1]
    ex, ey = uv[s, j + 1, 0] - x0, uv[s, j + 1, 1] - y0
    L2 = ex * ex + ey * ey
    a = 0.0
    if L2 > 1e-20:
        a = min(max(((px - x0) * ex + (py - y0) * ey) / L2, 0.0), 1.0)
    out[0] = x0 + a * ex
    out[1] = y0 + a * ey
    return (out[0] - px) ** 2 + (out[1] - py) ** 2


@numba.njit(cache=True, nogil=True)
def _slice_intervals(uv, seg_ok, use_seg, s, r, n_slices, horizontal):
    """The slices that the capsules (radius r) of the used segments of polyline s cross, and
    in each the interval along the slice that holds them: ``(first slice, lo, hi)`` with
    ``lo``/``hi`` (S,) (``lo > hi``: nothing on that slice). Each segment contributes the
    part of itself within r of the slice, widened by r (a superset of its capsule there)."""
    K = uv.shape[1]
    first, last = n_slices, -1
    for j in range(K - 1):
        if seg_ok[s, j] and use_seg[s, j]:
            b0, b1 = (uv[s, j, 1], uv[s, j + 1, 1]) if horizontal else (uv[s, j, 0], uv[s, j + 1, 0])
            first = min(first, max(int(math.ceil(min(b0, b1) - r)), 0))
            last = max(last, min(int(math.floor(max(b0, b1) + r)), n_slices - 1))
    n = max(last - first + 1, 0)
    lo = np.full(n, np.inf)
    hi = np.full(n, -np.inf)
    for j in range(K - 1):
        if not (seg_ok[s, j] and use_seg[s, j]):
            continue
        if horizontal:
            a0, b0, a1, b1 = uv[s, j, 0], uv[s, j, 1], uv[s, j + 1, 0], uv[s, j + 1, 1]
        else:
            a0, b0, a1, b1 = uv[s, j, 1], uv[s, j, 0], uv[s, j + 1, 1], uv[s, j + 1, 0]
        db = b1 - b0
        sl_lo = max(int(math.ceil(min(b0, b1) - r)), first)
        sl_hi = min(int(math.floor(max(b0, b1) + r)), last)
        for sl in range(sl_lo, sl_hi + 1):
            u0, u1 = 0.0, 1.0
            if abs(db) > 1e-12:
                u0 = (sl - r - b0) / db
                u1 = (sl + r - b0) / db
                if u0 > u1:
                    u0, u1 = u1, u0
                u0 = max(u0, 0.0)
                u1 = min(u1, 1.0)
                if u0 > u1:
                    continue
            e0 = a0 + u0 * (a1 - a0)
            e1 = a0 + u1 * (a1 - a0)
            lo[sl - first] = min(lo[sl - first], min(e0, e1) - r)
            hi[sl - first] = max(hi[sl - first], max(e0, e1) + r)
    return first, lo, hi


@numba.njit(cache=True, parallel=True, nogil=True)
def _index_paths(uv, seg_ok, use_seg, t, deltas, r, bucket, sx, ssample, sample_path,
                 path_offsets, px, psl, n_frames, n_slices, horizontal):
    """The paths of one index within ``r`` of the used segments of every polyline at frame t
    that reach t + delta, for each of D ``deltas``: ``(strand, path, anchor, target (C, D,
    2), close)`` over the C candidates (CSR by strand; ``target[:, d]`` is finite for the
    paths found for ``deltas[d]``, NaN elsewhere; the search does not depend on delta, only
    the lookup of the path's sample at t + delta does: the index's own
    :func:`~dynhair.motion.index._positions`).

    Pass 1 counts the candidates, the samples at t in each strand's slice intervals
    (:func:`_slice_intervals`; a sample is the path at frame t, one per path and frame, so
    each is met once per strand); pass 2 keeps those within r of a used segment whose path
    reaches t + delta, with the closest point ``close`` over all usable segments."""
    N, K = uv.shape[0], uv.shape[1]
    counts = np.zeros(N + 1, np.int64)
    if 0 <= t < n_frames:
        for s in numba.prange(N):
            first, lo, hi = _slice_intervals(uv, seg_ok, use_seg, s, r, n_slices, horizontal)
            c = 0
            for i in range(len(lo)):
                if lo[i] <= hi[i]:
                    key = t * n_slices + first + i
                    b0, b1 = bucket[key], bucket[key + 1]
                    c += _lower_bound(sx, b0, b1, np.nextafter(hi[i], np.inf)) - \
                        _lower_bound(sx, b0, b1, lo[i])
            counts[s + 1] = c
    offsets = np.cumsum(counts)
    M = offsets[-1]
    strand = np.empty(M, np.int64)
    path = np.empty(M, np.int64)
    anchor = np.empty((M, 2))
    target = np.full((M, len(deltas), 2), np.nan)
    close = np.empty((M, 2))
    r2 = r * r
    for s in numba.prange(N):
        if offsets[s + 1] == offsets[s]:
            continue
        first, lo, hi = _slice_intervals(uv, seg_ok, use_seg, s, r, n_slices, horizontal)
        tmp = np.empty(2)
        m = offsets[s]
        for i in range(len(lo)):
            if not lo[i] <= hi[i]:
                continue
            sl = first + i
            key = t * n_slices + sl
            b0, b1 = bucket[key], bucket[key + 1]
            k = _lower_bound(sx, b0, b1, lo[i])
            while k < b1 and sx[k] <= hi[i]:
                qx, qy = (float(sx[k]), float(sl)) if horizontal else (float(sl), float(sx[k]))
                smp = ssample[k]
                k += 1
                m += 1
                near = False
                best = np.inf
                cx = 0.0
                cy = 0.0
                for j in range(K - 1):
                    if not seg_ok[s, j]:
                        continue
                    d2 = _segment_distance2(uv, s, j, qx, qy, tmp)
                    near = near or (d2 <= r2 and use_seg[s, j])
                    if d2 < best:
                        best, cx, cy = d2, tmp[0], tmp[1]
                if not near:
                    continue
                w = m - 1
                strand[w] = s
                path[w] = sample_path[smp]
                anchor[w, 0] = qx
                anchor[w, 1] = qy
                close[w, 0] = cx
                close[w, 1] = cy
                _positions(smp, deltas, sample_path, path_offsets, px, psl, horizontal, target,
                           w)
    return strand, path, anchor, target, close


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
    spacing : float, px, step of the dense flows' samples along the polyline when
        ``flow_spacing`` is None (the paths are found exactly within ``radius``).
    flow_spacing : float or None, px, that step (None: ``spacing``).
    transport : bool, carry targets by the path's offset from the strand (module docstring).
    select_slices : with both a horizontal and a vertical index, query each only along the
        parts of the strand it crosses best: row slices where the projected segment is
        steeper than 45°, column slices elsewhere (the paper's remedy for slices running
        along the strand, §6 and Fig. 11). False: both everywhere.

    Returns
    -------
    PathTargets, targets grouped by strand (and, within a strand, by index then path).
    """
    return collect_targets_multi(uv, segment_ok, t, [t_prime], indices, radius, spacing,
                                 transport, select_slices, flow_spacing)[0]


def collect_targets_multi(uv, segment_ok, t: int, t_primes, indices, radius: float = 2.0,
                          spacing: float = 1.0, transport: bool = True,
                          select_slices: bool = True,
                          flow_spacing: float | None = None) -> list[PathTargets]:
    """:func:`collect_targets` for several target frames at once: one path search at t.

    Which paths cross a strand at t does not depend on t′; only where each of them is at
    t′ (and whether it reaches t′) does. Same parameters as :func:`collect_targets`, with
    ``t_primes`` a sequence of D frames instead of one.

    Returns
    -------
    list of D PathTargets, the i-th the same as ``collect_targets(..., t, t_primes[i], ...)``.
    """
    uv = np.asarray(uv, np.float64)
    if uv.ndim != 3 or uv.shape[2] != 2 or uv.shape[1] < 2:
        raise ValueError(f"projected strands must be (N, K >= 2, 2) pixels, got {uv.shape}")
    N, K = uv.shape[:2]
    seg_ok = np.ones((N, K - 1), bool) if segment_ok is None else np.asarray(segment_ok, bool)
    if seg_ok.shape != (N, K - 1):
        raise ValueError(f"segment_ok must be (N, K - 1) = {(N, K - 1)}, got {seg_ok.shape}")
    seg_ok = seg_ok & np.isfinite(np.diff(uv, axis=1)).all(axis=2)
    if spacing <= 0 or radius <= 0 or (flow_spacing is not None and flow_spacing <= 0):
        raise ValueError(f"radius and spacing must be > 0 px, got {radius}, {spacing}")
    indices = list(indices) if isinstance(indices, (list, tuple)) else [indices]
    t_primes = [int(tp) for tp in np.atleast_1d(t_primes)]
    deltas = np.array([tp - int(t) for tp in t_primes], np.int64)
    D = len(deltas)
    flows = [(k, f) for k, f in enumerate(indices) if hasattr(f, "advect")]
    indices = [(k, i) for k, i in enumerate(indices) if not hasattr(i, "advect")]
    directions = {index.paths.direction for _, index in indices}
    by_orientation = select_slices and directions == {"horizontal", "vertical"}
    parts = [[] for _ in range(D)]
    if flows:
        fx, fy, fs = sample_polylines(uv, seg_ok, flow_spacing or spacing)
        flow_anchor = np.stack([fx, fy], axis=1)
    for k, flow in flows:
        # a dense flow: every sample of the visible polyline is its own target, the sample
        # advected to t' (it lies on the strand: nothing to transport)
        for d, tp in enumerate(t_primes):
            moved = flow.advect(flow_anchor, int(t), tp)
            ok = np.isfinite(moved).all(axis=1)
            parts[d].append((fs[ok], np.flatnonzero(ok) + (k << 40), flow_anchor[ok],
                             moved[ok], flow_anchor[ok], np.ones(int(ok.sum()), bool)))
    d = np.diff(uv, axis=1)
    steep = np.abs(d[..., 1]) >= np.abs(d[..., 0])          # (N, K - 1) segments
    for k, index in indices:
        use = np.ones((N, K - 1), np.bool_)
        if by_orientation:
            # the slices most across the strand here (paper §6, Fig. 11): rows for steep
            # segments, columns for flat ones
            use = steep if index.paths.direction == "horizontal" else ~steep
        if not use.any():
            continue
        bucket, sx, ssample, sample_path, n_frames, n_slices, horizontal = index.arrays
        p = index.paths
        strand, path, anchor, target, close = _index_paths(
            uv, seg_ok, np.ascontiguousarray(use), int(t), deltas, float(radius), bucket, sx,
            ssample, sample_path, p.offsets, p.x, p.slice, n_frames, n_slices, horizontal)
        for i in range(D):
            kk = ~np.isnan(target[:, i, 0])            # the path reaches t + deltas[i]
            parts[i].append((strand[kk], path[kk] + (k << 40), anchor[kk], target[kk, i],
                             close[kk], np.zeros(int(kk.sum()), bool)))
    return [_group(pp, N, transport) for pp in parts]


def _group(parts, N: int, transport: bool) -> PathTargets:
    """One PathTargets from ``(strand, path, anchor, target, close, from_flow)`` parts, by
    strand."""
    if not parts:
        z = np.zeros((0, 2))
        return PathTargets(np.zeros(N + 1, np.int64), z, z.copy(), np.zeros(0, np.int64),
                           np.zeros(0, bool))
    strand, path, anchor, target, close, from_flow = (np.concatenate([p[i] for p in parts])
                                                      for i in range(6))
    if transport:
        target = target + (close - anchor)
    order = np.argsort(strand, kind="stable")
    offsets = np.searchsorted(strand[order], np.arange(N + 1)).astype(np.int64)
    return PathTargets(offsets, target[order], anchor[order], path[order], from_flow[order])
