"""Block matching (§4.1, eq. 1) between consecutive frames of motion-path slices.

For each pixel ``(x, t)`` of a slice ``I (T, W[, C])`` find the shift ``s``, ``|s| <= S``,
that moves its window in row ``t`` onto row ``t + 1``:
``x' = x + s``, ``s = argmin_s sum_{j=-r..r} ||I(x + j, t) - I(x + s + j, t + 1)||^2`` (eq. 1).

Two extensions of eq. 1, both measured on synthetic captures and on the Blender capture
(``BENCHMARKS.md``), both keeping eq. 1's robustness to temporal aliasing (whole-window
matching, any shift up to ``S``, no coarse-to-fine, no smoothness prior):

* **Patch rows** (``half_height = h``). Eq. 1 compares a 1 × (2r + 1) window. On fine, dense
  hair (the Blender capture: strands thinner than a pixel, render noise) a 7-px row has many
  near-equal minima: block matching alone was 2.6 px off the true motion (median,
  point-to-curve). Summing the cost over the ``2h + 1`` image rows around the slice's row
  (a ``(2h + 1) × (2r + 1)`` patch, all rows shifted by the same ``s`` along the slice)
  cut that to 1.0 px with ``h = 2``; neighbouring rows of a strand move alike over 5 px.
  :func:`block_match_band` takes a band of rows for this; ``h = 0`` is eq. 1.
* **Temporal support** (``temporal_support = K``). The cost of a shift is the mean over the
  ``2K + 1`` consecutive frame pairs around ``t`` *along the candidate trajectory* (pair
  ``t + k`` compared at ``x + k s``: constant velocity over ``2K + 2`` frames). It removes
  most remaining false minima (coverage at confidence 0.3 rose from 22 % to 31 % on the
  Blender capture with ``K = 1``). Near the first and last frames the pairs that exist are used.

Sub-pixel: a parabola through the cost at the best integer shift and its two neighbours.
Ties go to the smallest ``|s|``. The last row (no next frame) gets the shift of the pair
before it (with ``K = 0``: matched against row ``T - 2``), so it has a direction.

Speed: one numba pass per slice row; the costs of the ``2K + 1`` pairs in use live in a
small ring buffer (``(2K + 1) (2S + 1) (W + 2 S K)`` floats, in cache), so memory traffic is
the frames and the output only. Per pixel and shift: ``(2h + 1) C`` squared differences and
``2r + 1`` window adds, every inner loop over x, contiguous (SIMD).

Examples
--------
>>> import numpy as np
>>> x = np.arange(64)
>>> img = np.exp(-0.5 * ((x[None] - (20.0 + 2.0 * np.arange(10))[:, None]) / 0.8) ** 2)
>>> dx, cost = block_match(img.astype(np.float32))
>>> round(float(dx[4, 28]), 2), dx.shape
(2.0, (10, 64))
>>> band = np.repeat(img[:, None, :], 5, axis=1)          # (T, rows, W): 5 identical rows
>>> dxb, _ = block_match_band(band.astype(np.float32), half_height=2)
>>> dxb.shape, round(float(dxb[4, 2, 28]), 2)
((10, 5, 64), 2.0)
"""

from __future__ import annotations

import numba
import numpy as np

from .slices import slice_to_float

__all__ = ["block_match", "block_match_band"]


@numba.njit(cache=True, nogil=True, fastmath=True)
def _pair_cost(P, t, y0, y1, r, S, m, pad, out, colsum):
    """``out[q, X]``: eq. 1 over rows ``y0..y1-1`` for frames ``t -> t + 1``, shift ``q - S``,
    image x ``X - m``. ``P (T, R, C, Wp)`` is padded by ``pad = S + m + r`` along x.

    Inner loops run over views starting at 0 (no index arithmetic that may be negative), so
    LLVM drops the wrap-around checks and vectorizes them."""
    C = P.shape[2]
    n = 2 * S + 1
    L = out.shape[1]
    N = L + 2 * r
    a0 = pad - m - r  # P index of the first colsum sample
    five = C == 1 and y1 - y0 == 5  # the default 5-row luma patch: one pass, not five
    for q in range(n):
        s = q - S
        if five:
            a_0, b_0 = P[t, y0, 0, a0:a0 + N], P[t + 1, y0, 0, a0 + s:a0 + s + N]
            a_1, b_1 = P[t, y0 + 1, 0, a0:a0 + N], P[t + 1, y0 + 1, 0, a0 + s:a0 + s + N]
            a_2, b_2 = P[t, y0 + 2, 0, a0:a0 + N], P[t + 1, y0 + 2, 0, a0 + s:a0 + s + N]
            a_3, b_3 = P[t, y0 + 3, 0, a0:a0 + N], P[t + 1, y0 + 3, 0, a0 + s:a0 + s + N]
            a_4, b_4 = P[t, y0 + 4, 0, a0:a0 + N], P[t + 1, y0 + 4, 0, a0 + s:a0 + s + N]
            for k in range(N):
                d0 = a_0[k] - b_0[k]
                d1 = a_1[k] - b_1[k]
                d2 = a_2[k] - b_2[k]
                d3 = a_3[k] - b_3[k]
                d4 = a_4[k] - b_4[k]
                colsum[k] = d0 * d0 + d1 * d1 + d2 * d2 + d3 * d3 + d4 * d4
        else:
            for k in range(N):
                colsum[k] = 0.0
            for y in range(y0, y1):
                for c in range(C):
                    a = P[t, y, c, a0:a0 + N]
                    b = P[t + 1, y, c, a0 + s:a0 + s + N]
                    for k in range(N):
                        d = a[k] - b[k]
                        colsum[k] += d * d
        row = out[q]
        if r == 3:  # the default 7-px window in one pass
            c0, c1, c2, c3 = colsum[0:L], colsum[1:L + 1], colsum[2:L + 2], colsum[3:L + 3]
            c4, c5, c6 = colsum[4:L + 4], colsum[5:L + 5], colsum[6:L + 6]
            for X in range(L):
                row[X] = ((c0[X] + c1[X]) + (c2[X] + c3[X])) + ((c4[X] + c5[X]) + c6[X])
        else:  # window sums as 2r + 1 shifted adds: contiguous, SIMD
            for X in range(L):
                row[X] = colsum[X]
            for j in range(1, 2 * r + 1):
                cs = colsum[j:j + L]
                for X in range(L):
                    row[X] += cs[X]


@numba.njit(cache=True, nogil=True, fastmath=True)
def _match_rows(P, W, h, r, S, K, m, rows0, rows1, out_dx, out_cost):
    T, R = P.shape[0], P.shape[1]
    n = 2 * S + 1
    L = W + 2 * m
    pad = S + m + r
    ring = np.empty((2 * K + 1, n, L), np.float32)
    colsum = np.empty(L + 2 * r, np.float32)
    order = np.empty(n, np.int64)  # shifts by increasing |s|: ties keep the smaller motion
    order[0] = S
    for k in range(1, S + 1):
        order[2 * k - 1] = S - k
        order[2 * k] = S + k
    total = np.empty((n, W), np.float32)
    bc = np.empty(W, np.float32)
    best = np.empty(W, np.int64)
    nring = 2 * K + 1
    for y in range(rows0, rows1):
        y0 = max(0, y - h)
        y1 = min(R, y + h + 1)
        for tt in range(T + K):
            if tt <= T - 2:  # produce pair tt; the ring holds pairs tt - 2K .. tt
                _pair_cost(P, tt, y0, y1, r, S, m, pad, ring[tt % nring], colsum)
            t = tt - K
            if t < 0 or t >= T:
                continue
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
                    o = m + k * s
                    src = ring[(t + k) % nring, q, o:o + W]
                    for x in range(W):
                        row[x] += src[x]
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
                out_dx[t, y - rows0, x] = bi - S + sub
                out_cost[t, y - rows0, x] = bc[x]


def block_match_band(band, half_height: int = 2, radius: int = 3, max_shift: int = 10,
                     temporal_support: int = 1, rows=None, color: bool = False):
    """Block matching along the rows of a band of slices, with a ``(2h + 1) × (2r + 1)`` patch.

    Parameters
    ----------
    band : (T, R, W) grey or (T, R, W, C) colour frames of ``R`` consecutive image rows
        (for vertical slices: columns, transposed so that the slice runs along the last
        axis), any numeric dtype (integers scaled to [0, 1]).
    half_height : int >= 0, h: rows either side of a slice's row in the patch (clamped to
        the band; pass ``h`` halo rows either side to avoid that). 0 is eq. 1's 1D window.
    radius : int >= 1, the half-width r of the window along the slice, pixels.
    max_shift : int >= 1, largest |x' - x| searched, pixels per frame.
    temporal_support : int >= 0, K (module notes).
    rows : ``(first, stop)`` band rows to match (default all); the others serve as halo.
    color : bool, match all channels (default: ITU-R BT.601 luma, ~C times faster and as
        accurate on our captures).

    Returns
    -------
    dx : (T, stop - first, W) float32, ``x' - x`` in pixels (sub-pixel).
    cost : (T, stop - first, W) float32, the mean SSD over the pairs at the best integer
        shift (intensity² summed over the patch).
    """
    a = np.asarray(band)
    if a.ndim == 3:
        a = a[..., None]
    if a.ndim != 4 or a.shape[3] not in (1, 3, 4):
        raise ValueError(f"band must be (T, R, W) grey or (T, R, W, 3) colour, got shape {np.shape(band)}")
    T, R, W = a.shape[:3]
    radius, max_shift = _check_window(radius, max_shift)
    K = _check_int(temporal_support, "temporal_support", "frame pairs")
    h = _check_int(half_height, "half_height", "rows")
    first, stop = (0, R) if rows is None else (int(rows[0]), int(rows[1]))
    if not 0 <= first < stop <= R:
        raise ValueError(f"rows {rows} must satisfy 0 <= first < stop <= {R} (the band's rows)")
    if T < 2:
        raise ValueError(f"block matching needs at least 2 frames, got shape {np.shape(band)}")
    m = max_shift * max(K, 1)  # x margin the aggregation reads at x + k s
    pad = max_shift + m + radius
    C = min(a.shape[3], 3) if color else 1  # RGBA matches on RGB
    planar = np.empty((T, R, C, W + 2 * pad), np.float32)
    for t in range(T):  # frame by frame: no float copy of the whole band
        planar[t, :, :, pad:pad + W] = slice_to_float(a[t], color=color).transpose(0, 2, 1)
    planar[..., :pad] = planar[..., pad:pad + 1]  # edge padding along x
    planar[..., pad + W:] = planar[..., pad + W - 1:pad + W]
    dx = np.empty((T, stop - first, W), np.float32)
    cost = np.empty((T, stop - first, W), np.float32)
    _match_rows(planar, W, h, radius, max_shift, K, m, first, stop, dx, cost)
    return dx, cost


def block_match(slice_image, radius: int = 3, max_shift: int = 10, color: bool = True,
                temporal_support: int = 1):
    """Eq. 1 (1D block matching) between consecutive rows of one slice.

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
    a = np.asarray(slice_image)
    if a.ndim not in (2, 3):
        raise ValueError(f"a slice must be (T, W) grey or (T, W, 3) colour, got shape {a.shape}")
    dx, cost = block_match_band(a[:, None], 0, radius, max_shift, temporal_support, color=color)
    return dx[:, 0], cost[:, 0]


def _check_int(value, name, unit):
    if int(value) != value or value < 0:
        raise ValueError(f"{name} must be an integer >= 0 ({unit}), got {value}")
    return int(value)


def _check_window(radius, max_shift):
    if int(radius) != radius or radius < 1:
        raise ValueError(f"block-matching radius must be an integer >= 1 (pixels), got {radius}")
    if int(max_shift) != max_shift or max_shift < 1:
        raise ValueError(f"max_shift must be an integer >= 1 (pixels per frame), got {max_shift}")
    return int(radius), int(max_shift)
