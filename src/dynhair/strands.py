"""Strand containers and arc-length resampling.

Two containers, both thin wrappers over flat arrays (no per-strand Python objects):

* :class:`StrandSet` — a per-frame set of polylines of varying length (ribbons, ground
  truth, imports): ``points (P, 3)`` and CSR ``offsets (N+1,)``; strand ``i`` is
  ``points[offsets[i]:offsets[i+1]]``, root first.
* :class:`DynamicStrands` — the output of the capture: ``positions (T, N, K, 3)`` where
  strand ``i`` is the same hair in every frame, plus ``roots (N, 3)`` in head coordinates
  and ``valid (T, N)`` — the number of leading points of each strand that are real in that
  frame (``K`` when untrimmed).

Examples
--------
>>> import numpy as np
>>> s = StrandSet.from_list([np.array([[0, 0, 0], [0, 0, 1.0]]),
...                          np.array([[1, 0, 0], [1, 0, 1], [1, 0, 2.0]])])
>>> s.num_strands, s.num_points, s.counts.tolist()
(2, 5, [2, 3])
>>> np.round(s.lengths(), 6).tolist()
[1.0, 2.0]
>>> s.resample(3).shape
(2, 3, 3)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StrandSet:
    """Ragged polylines: ``points (P, 3) float32`` and ``offsets (N+1,) int64``."""

    points: np.ndarray
    offsets: np.ndarray

    def __post_init__(self):
        p = np.ascontiguousarray(self.points, dtype=np.float32)
        o = np.ascontiguousarray(self.offsets, dtype=np.int64)
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"points must be (P, 3), got {p.shape}")
        if o.ndim != 1 or o.size < 1 or o[0] != 0 or o[-1] != len(p) or np.any(np.diff(o) < 0):
            raise ValueError("offsets must start at 0, end at len(points) and be non-decreasing")
        object.__setattr__(self, "points", p)
        object.__setattr__(self, "offsets", o)

    # ------------------------------------------------------------- building
    @classmethod
    def from_dense(cls, strands) -> StrandSet:
        """(N, K, 3) → StrandSet with K points per strand."""
        a = np.asarray(strands, dtype=np.float32)
        if a.ndim != 3 or a.shape[2] != 3:
            raise ValueError(f"strands must be (N, K, 3), got {a.shape}")
        n, k = a.shape[:2]
        return cls(a.reshape(-1, 3), np.arange(n + 1, dtype=np.int64) * k)

    @classmethod
    def from_list(cls, polylines) -> StrandSet:
        """A sequence of (K_i, 3) arrays → StrandSet (for I/O edges, not hot paths)."""
        polylines = [np.asarray(p, dtype=np.float32).reshape(-1, 3) for p in polylines]
        counts = np.array([len(p) for p in polylines], dtype=np.int64)
        offsets = np.concatenate([[0], np.cumsum(counts)])
        pts = np.concatenate(polylines) if polylines else np.zeros((0, 3), np.float32)
        return cls(pts, offsets)

    @classmethod
    def empty(cls) -> StrandSet:
        return cls(np.zeros((0, 3), np.float32), np.zeros(1, np.int64))

    # ------------------------------------------------------------ properties
    @property
    def num_strands(self) -> int:
        return len(self.offsets) - 1

    @property
    def num_points(self) -> int:
        return len(self.points)

    @property
    def counts(self) -> np.ndarray:
        """(N,) points per strand."""
        return np.diff(self.offsets)

    @property
    def strand_index(self) -> np.ndarray:
        """(P,) the strand each point belongs to."""
        return np.repeat(np.arange(self.num_strands), self.counts)

    def __len__(self) -> int:
        return self.num_strands

    def __getitem__(self, i: int) -> np.ndarray:
        return self.points[self.offsets[i]:self.offsets[i + 1]]

    def to_list(self) -> list[np.ndarray]:
        return [self[i] for i in range(self.num_strands)]

    def segment_mask(self) -> np.ndarray:
        """(P-1,) bool: True where points[j] → points[j+1] lies inside one strand."""
        m = np.ones(max(self.num_points - 1, 0), bool)
        ends = self.offsets[1:-1] - 1
        m[ends[(ends >= 0) & (ends < len(m))]] = False
        return m

    def segment_lengths(self) -> np.ndarray:
        """(P-1,) length of every consecutive-point segment (0 across strand boundaries)."""
        d = np.linalg.norm(np.diff(self.points.astype(np.float64), axis=0), axis=1)
        return np.where(self.segment_mask(), d, 0.0)

    def lengths(self) -> np.ndarray:
        """(N,) arc length of each strand in metres."""
        seg = self.segment_lengths()
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        last = np.maximum(self.offsets[1:] - 1, self.offsets[:-1])
        first = self.offsets[:-1]
        return cum[np.minimum(last, len(cum) - 1)] - cum[np.minimum(first, len(cum) - 1)]

    def tangents(self) -> np.ndarray:
        """(P, 3) unit tangents (central differences inside a strand, one-sided at ends)."""
        p = self.points.astype(np.float64)
        idx = np.arange(self.num_points)
        sid = self.strand_index
        lo = np.maximum(idx - 1, self.offsets[sid])
        hi = np.minimum(idx + 1, self.offsets[sid + 1] - 1)
        d = p[hi] - p[lo]
        n = np.linalg.norm(d, axis=1, keepdims=True)
        return (d / np.where(n > 0, n, 1)).astype(np.float32)

    def resample(self, k: int) -> np.ndarray:
        """(N, k, 3) float32: each strand resampled to ``k`` points evenly by arc length."""
        return resample_polylines(self.points, self.offsets, k)

    def subset(self, index) -> StrandSet:
        """Strands ``index`` (int array or bool mask), in that order."""
        index = np.arange(self.num_strands)[index]
        counts = self.counts[index]
        offsets = np.concatenate([[0], np.cumsum(counts)])
        starts = self.offsets[index]
        gather = np.repeat(starts - offsets[:-1], counts) + np.arange(offsets[-1])
        return StrandSet(self.points[gather], offsets)


def resample_polylines(points, offsets, k: int) -> np.ndarray:
    """Resample ragged polylines to ``k`` points each, evenly spaced by arc length.

    Parameters
    ----------
    points : (P, 3) float
    offsets : (N+1,) int, CSR offsets into ``points``; every strand needs ≥ 1 point
        (a 1-point strand becomes ``k`` copies of that point).
    k : int ≥ 2

    Returns
    -------
    (N, k, 3) float32; first and last points are kept exactly.
    """
    if k < 2:
        raise ValueError("k must be >= 2")
    pts = np.asarray(points, dtype=np.float64)
    off = np.asarray(offsets, dtype=np.int64)
    counts = np.diff(off)
    n = len(counts)
    if n == 0:
        return np.zeros((0, k, 3), np.float32)
    if np.any(counts < 1):
        raise ValueError("every strand needs at least one point")
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1) if len(pts) > 1 else np.zeros(0)
    inside = np.ones(len(seg), bool)
    inside[off[1:-1] - 1] = False
    seg = np.where(inside, seg, 0.0)
    cum = np.concatenate([[0.0], np.cumsum(seg)])  # global arc length, flat within gaps
    start, end = cum[off[:-1]], cum[off[1:] - 1]
    total = end - start
    # Targets in global arc length; an offset of 1e-9·(strand index) keeps targets of
    # zero-length strands inside their own strand when searching.
    s = start[:, None] + total[:, None] * np.linspace(0.0, 1.0, k)[None, :]
    j = np.searchsorted(cum, s.ravel(), side="right") - 1
    lo = np.repeat(off[:-1], k)
    hi = np.repeat(off[1:] - 1, k)
    j = np.clip(j, lo, np.maximum(hi - 1, lo))
    j1 = np.minimum(j + 1, hi)
    denom = cum[j1] - cum[j]
    w = np.where(denom > 0, (s.ravel() - cum[j]) / np.where(denom > 0, denom, 1), 0.0)
    w = np.clip(w, 0.0, 1.0)[:, None]
    out = pts[j] * (1 - w) + pts[j1] * w
    out = out.reshape(n, k, 3)
    out[:, 0] = pts[off[:-1]]
    out[:, -1] = pts[off[1:] - 1]
    return out.astype(np.float32)


@dataclass
class DynamicStrands:
    """The capture's output: the same N strands in every one of T frames.

    Attributes
    ----------
    positions : (T, N, K, 3) float32, world metres (may be a zarr array for streaming).
    roots : (N, 3) float32, root positions in head coordinates (metres).
    valid : (T, N) int16, number of leading points that are real in each frame
        (``K`` where a strand is not trimmed).
    fps : float, frames per second.
    """

    positions: np.ndarray
    roots: np.ndarray
    valid: np.ndarray | None = None
    fps: float = 120.0

    def __post_init__(self):
        shape = self.positions.shape
        if len(shape) != 4 or shape[3] != 3:
            raise ValueError(f"positions must be (T, N, K, 3), got {shape}")
        t, n, k, _ = shape
        self.roots = np.asarray(self.roots, dtype=np.float32).reshape(n, 3)
        if self.valid is None:
            self.valid = np.full((t, n), k, dtype=np.int16)
        self.valid = np.asarray(self.valid, dtype=np.int16).reshape(t, n)

    @property
    def num_frames(self) -> int:
        return self.positions.shape[0]

    @property
    def num_strands(self) -> int:
        return self.positions.shape[1]

    @property
    def points_per_strand(self) -> int:
        return self.positions.shape[2]

    def frame(self, t: int) -> StrandSet:
        """Frame ``t`` as a StrandSet, each strand cut to its valid length."""
        pos = np.asarray(self.positions[t], dtype=np.float32)
        counts = self.valid[t].astype(np.int64)
        k = pos.shape[1]
        keep = (np.arange(k)[None, :] < counts[:, None]).ravel()
        return StrandSet(pos.reshape(-1, 3)[keep], np.concatenate([[0], np.cumsum(counts)]))


def resample_polylines_every(points, offsets, spacing_m: float):
    """Resample ragged polylines every ``spacing_m`` of arc length (ends kept).

    Parameters
    ----------
    points : (P, 3) float array
        Vertices, metres.
    offsets : (C+1,) int array
        CSR offsets; polylines of fewer than 2 points are dropped.
    spacing_m : float
        Spacing, metres.

    Returns
    -------
    points : (Q, 3) float64
        Samples: 0, spacing, 2·spacing, … along each polyline, and its last vertex.
    offsets : (C'+1,) int64
        CSR offsets of the kept polylines.
    vertex : (Q,) int64
        Index into ``points`` of the input vertex nearest (along the polyline) to each sample.

    Examples
    --------
    >>> p, o, v = resample_polylines_every(np.array([[0, 0, 0], [0, 0, 0.0025]]), [0, 2], 0.001)
    >>> p[:, 2].round(4).tolist(), v.tolist()
    ([0.0, 0.001, 0.002, 0.0025], [0, 0, 1, 1])
    """
    p = np.asarray(points, np.float64).reshape(-1, 3)
    o = np.asarray(offsets, np.int64)
    cnt = np.diff(o)
    keep = np.flatnonzero(cnt >= 2)
    if len(keep) == 0 or spacing_m <= 0:
        return np.zeros((0, 3)), np.zeros(1, np.int64), np.zeros(0, np.int64)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)          # across polylines too: unused
    cum = np.concatenate([[0.0], np.cumsum(seg)])            # global arc at every vertex
    start, end = o[keep], o[keep + 1] - 1
    length = cum[end] - cum[start]
    n = np.floor(length / spacing_m + 1e-9).astype(np.int64) + 1
    extra = length - (n - 1) * spacing_m > 1e-9 * (1 + length)        # add the last vertex
    total = n + extra
    sid = np.repeat(np.arange(len(keep)), total)
    first = np.concatenate([[0], np.cumsum(total)[:-1]])
    local = np.arange(total.sum()) - first[sid]
    arc = np.minimum(local * spacing_m, length[sid])
    garc = cum[start[sid]] + arc
    j = np.searchsorted(cum, garc, side="right") - 1
    j = np.clip(j, start[sid], end[sid] - 1)
    c0, c1 = cum[j], cum[j + 1]
    w = np.clip(np.where(c1 > c0, (garc - c0) / np.where(c1 > c0, c1 - c0, 1.0), 0.0), 0, 1)
    out = p[j] + w[:, None] * (p[j + 1] - p[j])
    vertex = j + (w >= 0.5)
    return out, np.concatenate([[0], np.cumsum(total)]).astype(np.int64), vertex
