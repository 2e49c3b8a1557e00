"""Which motion paths pass near a pixel, and where they go: the query index of §4.1/§5.

§5 asks, for millions of points ``(x, y)`` in frame ``t`` at once, "which motion path passes
within ``r`` px, and where is it in frames ``t + Δ``" (ribbon warping, Δ = ±1, ±2, with a
2 px threshold; the E-step, Δ = -3..3). :class:`PathIndex` answers both in
``O(P · (2r + 1) · log n)`` without Python loops:

* **Buckets.** Samples are sorted by ``(t, slice, x)``; a CSR array over the
  ``T × n_slices`` buckets gives each (frame, slice) its contiguous, x-sorted range.
* **"Within r px"** is the Euclidean image distance. A sample of a horizontal slice sits at
  ``(x_s, y_s)``, so for a query ``(x, y)`` the index visits every slice (row) ``y_s`` with
  ``|y_s - y| <= r`` and, in it, binary-searches the samples with
  ``|x_s - x| <= sqrt(r² - (y_s - y)²)``; vertical slices swap the roles of x and y. The
  nearest such path is ``nearest_path``; :meth:`PathIndex.query_all` returns them all.
* **Where it goes.** A path holds one sample per consecutive frame, so the sample of the
  same path at ``t + Δ`` is ``sample + Δ`` when it stays inside the path's range.

``positions`` are the *path's own* image positions (on its slice, which may be up to ``r``
rows from the query); ``offset`` says how far the query was from it. Adding
``query - anchor`` to them instead transports the query point itself — the caller's choice.

Memory. The index keeps, per sample, the sorted position (float32, 4 B) and the sample's
index (int32 below 2³¹ samples, else int64: 4–8 B), and per (frame, slice) bucket one
int64 (8 B): ``12·M + 8·T·n_slices`` bytes, next to the 24 B per sample of
:class:`~dynhair.motion.paths.MotionPaths` itself (path 8, slice 4, t 4, x 4, conf 4).
Measured: the blender_dev capture (384×288, long straight hair) gives ~870 samples per
view-frame → 21 KB of paths + 13 KB of index ≈ 34 KB per view-frame; a 720p strand
texture with motion everywhere (the speed benchmark) gives ~40k samples per view-frame →
~1.5 MB per view-frame, i.e. ~1.9 GB for 21 views × 60 frames in memory at once (§5 needs
only a ±3-frame window of them; files are compressed).

Examples
--------
>>> from dynhair.motion.paths import MotionPaths
>>> paths = MotionPaths.from_lists([(5, 0, [10.0, 11.0, 12.0, 13.0])], width=32, height=16, num_frames=4)
>>> q = PathIndex.build(paths).query([10.5], [6.0], [1], deltas=(-1, 1, 3), radius=2.0)
>>> int(q.nearest_path[0]), round(float(q.offset[0]), 3), q.positions[0].tolist()
(0, 1.118, [[10.0, 5.0], [12.0, 5.0], [nan, nan]])
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from .paths import MotionPaths

__all__ = ["PathIndex", "PathMatches", "PathQuery"]


@dataclass(frozen=True)
class PathQuery:
    """Nearest motion path of each query point.

    Attributes
    ----------
    nearest_path : (P,) int64, path id (as stored in the paths), -1 if none within radius.
    sample : (P,) int64, index of the matched sample in the paths' arrays, -1 if none.
    offset : (P,) float32, image distance from the query to that sample, pixels (inf if none).
    anchor : (P, 2) float32, image (x, y) of the matched sample at frame t (NaN if none).
    positions : (P, D, 2) float32, image (x, y) of that path at ``t + deltas[d]``; NaN where
        the path does not reach that frame (or there is no path).
    deltas : (D,) int64, the frame offsets asked for.
    """

    nearest_path: np.ndarray
    sample: np.ndarray
    offset: np.ndarray
    anchor: np.ndarray
    positions: np.ndarray
    deltas: np.ndarray

    @property
    def found(self) -> np.ndarray:
        """(P,) bool, a path is within the radius."""
        return self.nearest_path >= 0


@dataclass(frozen=True)
class PathMatches:
    """All motion paths within the radius of each query point, as CSR.

    Attributes
    ----------
    offsets : (P + 1,) int64, the matches of query ``i`` are ``offsets[i]:offsets[i + 1]``,
        nearest first.
    path : (K,) int64, path ids.
    sample : (K,) int64, matched sample index per match.
    distance : (K,) float32, pixels.
    positions : (K, D, 2) float32, image (x, y) of each matched path at ``t + deltas``, NaN
        where it does not reach.
    deltas : (D,) int64.
    """

    offsets: np.ndarray
    path: np.ndarray
    sample: np.ndarray
    distance: np.ndarray
    positions: np.ndarray
    deltas: np.ndarray

    def query_of(self) -> np.ndarray:
        """(K,) int64 query index of every match."""
        return np.repeat(np.arange(len(self.offsets) - 1), np.diff(self.offsets))

    def nearest_reaching(self) -> np.ndarray:
        """(P, D) int64: for each query and offset, the match (index into ``path``,
        ``positions``, ...) of the nearest path that reaches ``t + deltas[d]``; -1 if none.

        The nearest path of all (:meth:`PathIndex.query`) may end before ``t + Δ`` while
        another one within the radius goes on; this picks the one that does.
        """
        P, K = len(self.offsets) - 1, len(self.path)
        out = np.full((P, len(self.deltas)), K, np.int64)
        q = self.query_of()
        for d in range(len(self.deltas)):  # matches are nearest first within each query
            cand = np.where(np.isfinite(self.positions[:, d, 0]), np.arange(K), K)
            np.minimum.at(out[:, d], q, cand)
        out[out == K] = -1
        return out


@numba.njit(cache=True, nogil=True, inline="always")
def _lower_bound(a, lo, hi, value):
    """First index in the sorted ``a[lo:hi]`` with ``a[i] >= value`` (``hi`` if none)."""
    while lo < hi:
        mid = (lo + hi) >> 1
        if a[mid] < value:
            lo = mid + 1
        else:
            hi = mid
    return lo


@numba.njit(cache=True, nogil=True)
def _visit(along, across, t, r, n_frames, n_slices, bucket, sx, ssample, out_s, out_d, cap):
    """Samples within r of one query, nearest first, into ``out_*[:cap]``; returns the count."""
    count = 0
    if t < 0 or t >= n_frames or not (r >= 0.0):
        return 0
    r2 = r * r
    s_lo = max(int(math.ceil(across - r)), 0)
    s_hi = min(int(math.floor(across + r)), n_slices - 1)
    for sl in range(s_lo, s_hi + 1):
        db = sl - across
        rem = r2 - db * db
        if rem < 0.0:
            continue
        w = math.sqrt(rem)
        key = t * n_slices + sl
        hi = bucket[key + 1]
        j = _lower_bound(sx, bucket[key], hi, along - w)
        while j < hi and sx[j] <= along + w:
            da = sx[j] - along
            d2 = da * da + db * db
            if d2 <= r2:
                # insertion into the cap nearest so far, nearest first (few per query)
                k = count if count < cap else (cap - 1 if cap > 0 and d2 < out_d[cap - 1] else -1)
                if k >= 0:
                    while k > 0 and out_d[k - 1] > d2:
                        out_d[k] = out_d[k - 1]
                        out_s[k] = out_s[k - 1]
                        k -= 1
                    out_d[k] = d2
                    out_s[k] = ssample[j]
                count += 1
            j += 1
    return count


@numba.njit(cache=True, nogil=True, inline="always")
def _positions(s0, deltas, sample_path, offsets, x, sl, horizontal, out, row):
    p = sample_path[s0]
    a, b = offsets[p], offsets[p + 1]
    for d in range(len(deltas)):
        s = s0 + deltas[d]
        if a <= s < b:
            if horizontal:
                out[row, d, 0] = x[s]
                out[row, d, 1] = sl[s]
            else:
                out[row, d, 0] = sl[s]
                out[row, d, 1] = x[s]


@numba.njit(cache=True, parallel=True, nogil=True)
def _query_nearest(qa, qb, qt, r, n_frames, n_slices, bucket, sx, ssample, deltas, sample_path,
                   offsets, x, sl, horizontal, out_sample, out_dist, out_pos):
    for i in numba.prange(len(qa)):
        s_buf = np.empty(1, np.int64)
        d_buf = np.empty(1, np.float64)
        n = _visit(qa[i], qb[i], qt[i], r, n_frames, n_slices, bucket, sx, ssample, s_buf, d_buf, 1)
        if n > 0:
            out_sample[i] = s_buf[0]
            out_dist[i] = math.sqrt(d_buf[0])
            _positions(s_buf[0], deltas, sample_path, offsets, x, sl, horizontal, out_pos, i)


@numba.njit(cache=True, parallel=True, nogil=True)
def _count_all(qa, qb, qt, r, n_frames, n_slices, bucket, sx, ssample, counts):
    for i in numba.prange(len(qa)):
        s_buf = np.empty(0, np.int64)
        d_buf = np.empty(0, np.float64)
        counts[i] = _visit(qa[i], qb[i], qt[i], r, n_frames, n_slices, bucket, sx, ssample, s_buf, d_buf, 0)


@numba.njit(cache=True, parallel=True, nogil=True)
def _fill_all(qa, qb, qt, r, n_frames, n_slices, bucket, sx, ssample, starts, deltas, sample_path,
              offsets, x, sl, horizontal, out_sample, out_dist, out_pos):
    for i in numba.prange(len(qa)):
        a = starts[i]
        m = starts[i + 1] - a
        if m == 0:
            continue
        s_buf = np.empty(m, np.int64)
        d_buf = np.empty(m, np.float64)
        _visit(qa[i], qb[i], qt[i], r, n_frames, n_slices, bucket, sx, ssample, s_buf, d_buf, m)
        for k in range(m):
            out_sample[a + k] = s_buf[k]
            out_dist[a + k] = math.sqrt(d_buf[k])
            _positions(s_buf[k], deltas, sample_path, offsets, x, sl, horizontal, out_pos, a + k)


class PathIndex:
    """Spatial-temporal index of one view's motion paths (see the module docstring).

    Build with :meth:`build`; query with :meth:`query` (nearest path) or :meth:`query_all`.
    Thread-safe for queries (read-only arrays); numba threads run the queries in parallel.
    """

    def __init__(self, paths: MotionPaths, bucket, sorted_along, sorted_sample, sample_path):
        self.paths = paths
        self._bucket = bucket
        self._sx = sorted_along
        self._ssample = sorted_sample
        self._sample_path = sample_path
        self._horizontal = paths.direction == "horizontal"
        self._n_slices = paths.height if self._horizontal else paths.width
        self._n_frames = paths.num_frames

    @classmethod
    def build(cls, paths: MotionPaths) -> PathIndex:
        """Index ``paths`` (they need ``width``, ``height`` and ``num_frames`` set).

        Cost: one ``lexsort`` of the M samples and a ``searchsorted`` over the
        ``T × n_slices`` bucket keys.
        """
        if not isinstance(paths, MotionPaths):
            raise TypeError(f"PathIndex.build needs a MotionPaths, got {type(paths).__name__}")
        n_slices = paths.height if paths.direction == "horizontal" else paths.width
        n_frames = paths.num_frames
        if paths.num_samples and (n_slices <= 0 or n_frames <= 0):
            raise ValueError("motion paths have no image size / frame count (width, height, num_frames); "
                             "load them from a paths.npz or pass them to MotionPaths")
        key = paths.t.astype(np.int64) * max(n_slices, 1) + paths.slice
        order = np.lexsort((paths.x, key))
        idx_dtype = np.int32 if paths.num_samples < 2 ** 31 else np.int64
        bucket = np.searchsorted(key[order], np.arange(n_frames * n_slices + 1, dtype=np.int64)).astype(np.int64)
        sample_path = np.repeat(np.arange(paths.num_paths, dtype=idx_dtype), paths.lengths())
        return cls(paths, bucket, np.ascontiguousarray(paths.x[order]), order.astype(idx_dtype), sample_path)

    @property
    def arrays(self) -> tuple:
        """The index's arrays, for numba kernels that walk it themselves
        (:func:`dynhair.predict.targets.collect_targets`): ``(bucket (T·S + 1,) int64 CSR
        over (frame, slice), sorted_along (M,) float32, sorted_sample (M,) int, sample_path
        (M,) int, n_frames, n_slices, horizontal)``; read-only."""
        return (self._bucket, self._sx, self._ssample, self._sample_path, self._n_frames,
                self._n_slices, self._horizontal)

    @property
    def nbytes(self) -> int:
        """Bytes held by the index arrays (not counting the paths themselves)."""
        return self._bucket.nbytes + self._sx.nbytes + self._ssample.nbytes + self._sample_path.nbytes

    def _queries(self, x, y, t, deltas):
        qx = np.asarray(x, np.float64).ravel()
        qy = np.asarray(y, np.float64).ravel()
        qt = np.broadcast_to(np.asarray(t, np.int64), qx.shape).ravel() if np.ndim(t) == 0 else \
            np.asarray(t, np.int64).ravel()
        if not (qx.shape == qy.shape == qt.shape):
            raise ValueError(f"x, y and t must have the same length, got {qx.shape}, {qy.shape}, {qt.shape}")
        d = np.asarray(deltas, np.int64).ravel()
        along, across = (qx, qy) if self._horizontal else (qy, qx)
        return np.ascontiguousarray(along), np.ascontiguousarray(across), np.ascontiguousarray(qt), d

    def _common(self):
        p = self.paths
        return (p.offsets, p.x, p.slice, self._horizontal)

    def query(self, x, y, t, deltas=(-3, -2, -1, 1, 2, 3), radius: float = 2.0) -> PathQuery:
        """Nearest path within ``radius`` of each ``(x, y)`` at frame ``t``, and its positions.

        Parameters
        ----------
        x, y : (P,) float, image coordinates, pixels.
        t : (P,) int or int, frame of each query.
        deltas : (D,) int, frame offsets to report positions at.
        radius : float, pixels (Euclidean image distance, inclusive).

        Returns
        -------
        PathQuery
        """
        qa, qb, qt, d = self._queries(x, y, t, deltas)
        P = len(qa)
        sample = np.full(P, -1, np.int64)
        dist = np.full(P, np.inf, np.float32)
        pos = np.full((P, len(d), 2), np.nan, np.float32)
        offsets, px, psl, horizontal = self._common()
        _query_nearest(qa, qb, qt, float(radius), self._n_frames, self._n_slices, self._bucket, self._sx,
                       self._ssample, d, self._sample_path, offsets, px, psl, horizontal, sample, dist, pos)
        found = sample >= 0
        nearest = np.full(P, -1, np.int64)
        nearest[found] = self.paths.path[sample[found]]
        anchor = np.full((P, 2), np.nan, np.float32)
        s = sample[found]
        along, across = self.paths.x[s], self.paths.slice[s].astype(np.float32)
        anchor[found] = np.stack((along, across) if self._horizontal else (across, along), axis=1)
        return PathQuery(nearest, sample, dist, anchor, pos, d)

    def query_all(self, x, y, t, deltas=(-3, -2, -1, 1, 2, 3), radius: float = 2.0) -> PathMatches:
        """Every path within ``radius`` of each query (§4.2's "paths crossing a strand"), CSR.

        Parameters and units as :meth:`query`. Two passes (count, fill), both parallel.
        A path has one sample per frame, so each path appears at most once per query.
        """
        qa, qb, qt, d = self._queries(x, y, t, deltas)
        P = len(qa)
        counts = np.zeros(P, np.int64)
        _count_all(qa, qb, qt, float(radius), self._n_frames, self._n_slices, self._bucket, self._sx,
                   self._ssample, counts)
        starts = np.zeros(P + 1, np.int64)
        np.cumsum(counts, out=starts[1:])
        K = int(starts[-1])
        sample = np.empty(K, np.int64)
        dist = np.empty(K, np.float32)
        pos = np.full((K, len(d), 2), np.nan, np.float32)
        offsets, px, psl, horizontal = self._common()
        _fill_all(qa, qb, qt, float(radius), self._n_frames, self._n_slices, self._bucket, self._sx,
                  self._ssample, starts, d, self._sample_path, offsets, px, psl, horizontal, sample, dist, pos)
        return PathMatches(starts, self.paths.path[sample], sample, dist, pos, d)
