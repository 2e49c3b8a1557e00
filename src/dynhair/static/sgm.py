"""Semi-global aggregation of a sparse depth cost volume (Hirschmüller 2008), the ladder's rung d.

The volume holds, for a set of reference pixels (hair pixels of one view), the matching cost at
``K`` depth labels shared by all pixels (``z_k = z0 + k · step``; a label outside a pixel's
visual-hull interval holds a high cost). Four scanline paths (left→right, right→left,
top→bottom, bottom→top) each accumulate

    L_r(p, k) = C(p, k) + min(L_r(q, k), L_r(q, k ± 1) + P1, min_j L_r(q, j) + P2) - min_j L_r(q, j)

from the previous pixel ``q`` on the path (a path restarts where it leaves the pixel set). The
depth label of a pixel minimises the sum over the paths; :func:`sgm_depths` refines it to a
fraction of a label by a parabola through its two neighbours.

References
----------
Hirschmüller, *Stereo processing by semiglobal matching and mutual information*, TPAMI 2008.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["sgm_aggregate", "sgm_depths"]


@numba.njit(cache=True)
def _path(cost, index, dy, dx, p1, p2, lr, total):
    """One scanline direction ``(dy, dx)`` (the previous pixel is ``(y - dy, x - dx)``)."""
    H, W = index.shape
    K = cost.shape[1]
    for yi in range(H):
        y = yi if dy >= 0 else H - 1 - yi
        for xi in range(W):
            x = xi if dx >= 0 else W - 1 - xi
            p = index[y, x]
            if p < 0:
                continue
            qy, qx = y - dy, x - dx
            q = index[qy, qx] if (qy >= 0 and qy < H and qx >= 0 and qx < W) else -1
            if q < 0:
                for k in range(K):
                    lr[p, k] = cost[p, k]
            else:
                m = lr[q, 0]
                for k in range(1, K):
                    if lr[q, k] < m:
                        m = lr[q, k]
                for k in range(K):
                    best = lr[q, k]
                    if k > 0 and lr[q, k - 1] + p1 < best:
                        best = lr[q, k - 1] + p1
                    if k < K - 1 and lr[q, k + 1] + p1 < best:
                        best = lr[q, k + 1] + p1
                    if m + p2 < best:
                        best = m + p2
                    lr[p, k] = cost[p, k] + best - m
            for k in range(K):
                total[p, k] += lr[p, k]


def sgm_aggregate(cost, index, p1: float, p2: float) -> np.ndarray:
    """Sum of the four scanline paths' aggregated costs.

    Parameters
    ----------
    cost : (N, K) float32 matching cost of N pixels at K depth labels.
    index : (H, W) int64, the row of ``cost`` at each pixel, -1 where none.
    p1 : float, penalty of a one-label change between neighbouring pixels.
    p2 : float >= p1, penalty of a larger change.

    Returns
    -------
    (N, K) float32 aggregated cost.
    """
    c = np.ascontiguousarray(cost, np.float32)
    idx = np.ascontiguousarray(index, np.int64)
    if c.ndim != 2 or idx.ndim != 2 or (len(c) and idx.max() >= len(c)):
        raise ValueError(f"cost must be (N, K) and index (H, W) with values < N; got {c.shape}, "
                         f"{idx.shape}")
    if not 0 <= p1 <= p2:
        raise ValueError(f"need 0 <= p1 <= p2, got {p1}, {p2}")
    total = np.zeros_like(c)
    lr = np.empty_like(c)
    for dy, dx in ((0, 1), (0, -1), (1, 0), (-1, 0)):
        _path(c, idx, dy, dx, np.float32(p1), np.float32(p2), lr, total)
    return total


def sgm_depths(aggregated, z0: float, step: float):
    """Per pixel: the depth of the label minimising the aggregated cost, sub-label refined.

    Parameters
    ----------
    aggregated : (N, K) float, :func:`sgm_aggregate`'s result.
    z0, step : float, label ``k`` is depth ``z0 + k step`` (metres).

    Returns
    -------
    depth : (N,) float64 metres; label : (N,) int64 the winning label.

    Examples
    --------
    >>> a = np.array([[3.0, 1.0, 2.0, 5.0]])
    >>> d, k = sgm_depths(a, 1.0, 0.01)
    >>> k.tolist(), round(float(d[0]), 4)
    ([1], 1.0117)
    """
    a = np.asarray(aggregated, np.float64)
    k = np.argmin(a, axis=1)
    n = np.arange(len(a))
    lo = np.clip(k - 1, 0, a.shape[1] - 1)
    hi = np.clip(k + 1, 0, a.shape[1] - 1)
    cm, c0, cp = a[n, lo], a[n, k], a[n, hi]
    den = cm - 2 * c0 + cp
    inner = (k > 0) & (k < a.shape[1] - 1) & (den > 1e-12)
    off = np.where(inner, 0.5 * (cm - cp) / np.where(inner, den, 1.0), 0.0)
    return z0 + (k + np.clip(off, -0.5, 0.5)) * step, k
