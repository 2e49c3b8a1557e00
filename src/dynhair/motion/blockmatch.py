"""1D block matching (§4.1, eq. 1) between the rows of a motion-path slice.

For each pixel ``(x, t)`` of a slice ``I (T, W[, C])`` find the shift ``s``, ``|s| <= S``,
that moves its ``2r + 1`` window in row ``t`` onto row ``t + 1``:
``x' = x + s``, ``s = argmin_s sum_{j=-r..r} ||I(x + j, t) - I(x + s + j, t + 1)||^2`` (eq. 1).

**Temporal support.** Eq. 1 compares two rows only. On fine, dense hair texture (and with
sensor noise) that single comparison has many near-equal minima: on the Blender capture
only ~26 % of the hair pixels got a shift within 0.5 px of the true one. With
``temporal_support = K`` the cost of a shift is the mean of eq. 1 over the ``2K + 1``
consecutive frame pairs around ``t`` *along the candidate trajectory* (pair ``t + k``
compared at ``x + k s``: constant velocity over ``2K + 2`` frames), which keeps eq. 1's
robustness to temporal aliasing (still whole-window matching, any shift up to ``S``) and
removes most false minima: ~36 % within 0.5 px on that capture, 49 → 63 % on the synthetic
"clean" capture, the same on a temporally aliased one (``K = 1``, the default; ``K = 0`` is
the paper's literal eq. 1). Near the first and last frames the pairs that exist are used.

Sub-pixel: a parabola through the cost at the best integer shift and its two neighbours.
Ties go to the smallest ``|s|``. The last row (no next frame) gets the shift of the pair
before it (with ``K = 0``: matched backwards against row ``T - 2``), so it has a direction.

Speed: one pass computes every pair's cost for every shift (``(2S + 1)`` shifts ×
``(C + 2r + 1)`` vector operations per pixel), a second aggregates the ``2K + 1`` pairs and
keeps the best shift; every inner loop runs over x, contiguous (SIMD); one numba call per
slice.

Examples
--------
>>> import numpy as np
>>> x = np.arange(64)
>>> img = np.exp(-0.5 * ((x[None] - (20.0 + 2.0 * np.arange(10))[:, None]) / 0.8) ** 2)
>>> dx, cost = block_match(img.astype(np.float32))
>>> round(float(dx[4, 28]), 2), dx.shape
(2.0, (10, 64))
"""

from __future__ import annotations

import numba
import numpy as np

from .slices import slice_to_float

__all__ = ["block_match"]


@numba.njit(cache=True, nogil=True, fastmath=True)
def _pair_costs(P, r, S, m, D):
    """``D[t, q, X]``: eq. 1 for rows ``t -> t + 1``, shift ``q - S``, image x ``X - m``.

    ``P (T, C, Wp)`` is the planar slice padded by ``S (K + 1) + r`` on both sides.
    """
    T, C, _ = P.shape
    n = 2 * S + 1
    L = D.shape[2]
    pad = S + m + r
    diff = np.empty(L + 2 * r, np.float32)
    for t in range(T - 1):
        for q in range(n):
            s = q - S
            a0 = pad - m - r  # P index of the first diff sample
            for k in range(L + 2 * r):
                diff[k] = 0.0
            for c in range(C):
                a = P[t, c]
                b = P[t + 1, c]
                for k in range(L + 2 * r):
                    d = a[a0 + k] - b[a0 + k + s]
                    diff[k] += d * d
            row = D[t, q]  # window sums as 2r + 1 shifted adds: contiguous, SIMD
            for X in range(L):
                row[X] = diff[X]
            for j in range(1, 2 * r + 1):
                for X in range(L):
                    row[X] += diff[X + j]


@numba.njit(cache=True, nogil=True, fastmath=True)
def _best_shifts(D, W, S, K, m, out_dx, out_cost):
    T = D.shape[0] + 1
    n = 2 * S + 1
    order = np.empty(n, np.int64)  # shifts by increasing |s|: ties keep the smaller motion
    order[0] = S
    for k in range(1, S + 1):
        order[2 * k - 1] = S - k
        order[2 * k] = S + k
    total = np.empty((n, W), np.float32)
    bc = np.empty(W, np.float32)
    best = np.empty(W, np.int64)
    for t in range(T):
        k0 = max(-K, -t)
        k1 = min(K, T - 2 - t)
        if k1 < k0:  # only with K = 0, last row: the pair before it, at constant velocity
            k0 = -1
            k1 = -1
        inv = np.float32(1.0 / (k1 - k0 + 1))
        for q in range(n):
            s = q - S
            row = total[q]
            for x in range(W):
                row[x] = 0.0
            for k in range(k0, k1 + 1):
                src = D[t + k, q]
                o = m + k * s
                for x in range(W):
                    row[x] += src[x + o]
            for x in range(W):
                row[x] *= inv
        for x in range(W):
            bc[x] = total[S, x]
            best[x] = S
        for i in range(1, n):
            q = order[i]
            row = total[q]
            for x in range(W):
                better = row[x] < bc[x]
                bc[x] = row[x] if better else bc[x]
                best[x] = q if better else best[x]
        for x in range(W):
            bi = best[x]
            sub = 0.0
            if 0 < bi < n - 1:
                cm = total[bi - 1, x]
                cp = total[bi + 1, x]
                den = cm - 2.0 * bc[x] + cp
                if den > 1e-12:
                    sub = 0.5 * (cm - cp) / den
                    sub = min(max(sub, -0.5), 0.5)
            out_dx[t, x] = bi - S + sub
            out_cost[t, x] = bc[x]


def block_match(slice_image, radius: int = 3, max_shift: int = 10, color: bool = True,
                temporal_support: int = 1):
    """1D block matching (eq. 1) between consecutive rows of a slice.

    Parameters
    ----------
    slice_image : (T, W) grey or (T, W, C) colour, any numeric dtype (integers scaled to [0, 1]).
    radius : int >= 1, the half-window r in pixels.
    max_shift : int >= 1, largest |x' - x| searched, pixels per frame.
    color : bool, match all channels (False: luma only, ~3× faster for colour input).
    temporal_support : int >= 0, K: frame pairs ``t - K .. t + K`` along each candidate
        trajectory share the cost (module notes); 0 is eq. 1 on one pair.

    Returns
    -------
    dx : (T, W) float32, ``x' - x`` in pixels (sub-pixel); borders replicated.
    cost : (T, W) float32, the mean SSD over the pairs at the best integer shift
        (intensity² summed over the window).
    """
    img = slice_to_float(slice_image, color=color)
    radius, max_shift = _check_window(radius, max_shift)
    if int(temporal_support) != temporal_support or temporal_support < 0:
        raise ValueError(f"temporal_support must be an integer >= 0 (frame pairs), got {temporal_support}")
    K = int(temporal_support)
    T, W, _ = img.shape
    if T < 2:
        raise ValueError(f"a slice needs at least 2 frames (rows) to match, got shape {np.shape(slice_image)}")
    m = max_shift * max(K, 1)  # x margin the aggregation reads at x + k s
    pad = max_shift + m + radius
    planar = np.ascontiguousarray(np.pad(img, ((0, 0), (pad, pad), (0, 0)), mode="edge").transpose(0, 2, 1))
    D = np.empty((T - 1, 2 * max_shift + 1, W + 2 * m), np.float32)
    _pair_costs(planar, radius, max_shift, m, D)
    dx = np.empty((T, W), np.float32)
    cost = np.empty((T, W), np.float32)
    _best_shifts(D, W, max_shift, K, m, dx, cost)
    return dx, cost


def _check_window(radius, max_shift):
    if int(radius) != radius or radius < 1:
        raise ValueError(f"block-matching radius must be an integer >= 1 (pixels), got {radius}")
    if int(max_shift) != max_shift or max_shift < 1:
        raise ValueError(f"max_shift must be an integer >= 1 (pixels per frame), got {max_shift}")
    return int(radius), int(max_shift)
