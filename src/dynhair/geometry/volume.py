"""Smoothing of values scattered in 3D: normalised convolution on a voxel grid.

:func:`neighbour_average` answers, for P points carrying a value and a weight each, the
Gaussian-weighted average of their neighbours' values at every point (Knutsson & Westin
1993)::

    v̄(x) = (G_σ * Σ_p w_p v_p δ_p)(x) / (G_σ * Σ_p w_p δ_p)(x)

``δ_p`` a trilinear splat at the point, ``G_σ`` a separable Gaussian
(:func:`scipy.ndimage.gaussian_filter`), sampled back trilinearly. O(points + voxels): 50k
strands × 25 points take well under a second, where a neighbour list within 2σ in dense
hair would hold ~10⁹ pairs. Used for the spatial coherence of predicted hair motion
(:mod:`dynhair.predict.coherence`) and for hair–hair friction in the simulator
(:mod:`dynhair.synth.dynamics`).

Example
-------
>>> import numpy as np
>>> pts = np.random.default_rng(0).uniform(0, 0.01, (500, 3))
>>> vals = np.where(pts[:, :1] < 0.005, 1.0, 3.0) * np.ones((1, 3))
>>> avg, weight = neighbour_average(pts, vals, np.ones(500), sigma=0.02)
>>> bool(np.allclose(avg, vals.mean(0), atol=0.2)), bool(weight.min() > 0)
(True, True)
"""

from __future__ import annotations

import numba
import numpy as np
from scipy.ndimage import gaussian_filter

__all__ = ["neighbour_average"]

_MAX_VOXELS = 8_000_000     # 128 MB of float32 (4 channels)


@numba.njit(cache=True, nogil=True, inline="always")
def _corners(pts, p, origin, h, shape, cell, weight):
    """The voxels around point p and their trilinear weights → ``cell (8, 3)``, ``weight
    (8,)`` (0 for corners outside the grid)."""
    fx = (pts[p, 0] - origin[0]) / h
    fy = (pts[p, 1] - origin[1]) / h
    fz = (pts[p, 2] - origin[2]) / h
    ix, iy, iz = int(np.floor(fx)), int(np.floor(fy)), int(np.floor(fz))
    ax, ay, az = fx - ix, fy - iy, fz - iz
    k = 0
    for dx in range(2):
        wx = ax if dx else 1.0 - ax
        for dy in range(2):
            wy = ay if dy else 1.0 - ay
            for dz in range(2):
                wz = az if dz else 1.0 - az
                x, y, z = ix + dx, iy + dy, iz + dz
                inside = 0 <= x < shape[0] and 0 <= y < shape[1] and 0 <= z < shape[2]
                cell[k, 0], cell[k, 1], cell[k, 2] = x, y, z
                weight[k] = wx * wy * wz if inside else 0.0
                k += 1


@numba.njit(cache=True, nogil=True)
def _splat(pts, val, w, origin, h, grid):
    """Trilinear splat of w·val (4th channel: w) at pts into grid (X, Y, Z, 4)."""
    cell = np.empty((8, 3), np.int64)
    weight = np.empty(8)
    for p in range(pts.shape[0]):
        if w[p] <= 0.0:
            continue
        _corners(pts, p, origin, h, grid.shape, cell, weight)
        for k in range(8):
            if weight[k] == 0.0:
                continue
            x, y, z = cell[k, 0], cell[k, 1], cell[k, 2]
            ww = weight[k] * w[p]
            for c in range(3):
                grid[x, y, z, c] += ww * val[p, c]
            grid[x, y, z, 3] += ww


@numba.njit(cache=True, nogil=True)
def _gather(pts, origin, h, grid, out):
    """Trilinear sample of grid (X, Y, Z, 4) at pts → out (P, 4)."""
    cell = np.empty((8, 3), np.int64)
    weight = np.empty(8)
    for p in range(pts.shape[0]):
        _corners(pts, p, origin, h, grid.shape, cell, weight)
        for c in range(4):
            out[p, c] = 0.0
        for k in range(8):
            if weight[k] == 0.0:
                continue
            x, y, z = cell[k, 0], cell[k, 1], cell[k, 2]
            for c in range(4):
                out[p, c] += weight[k] * grid[x, y, z, c]


def neighbour_average(points, values, weights, sigma: float, cells_per_sigma: float = 1.5):
    """Gaussian-weighted average of ``values`` over the neighbours of every point.

    Parameters
    ----------
    points : (P, 3) float, positions (any unit; ``sigma`` in the same unit).
    values : (P, 3) float, the value carried by each point (e.g. a displacement or velocity).
    weights : (P,) float ≥ 0, confidence of each point's value (0: it only receives).
    sigma : float > 0, the Gaussian's standard deviation.
    cells_per_sigma : voxel size is ``sigma / cells_per_sigma``; coarser where the extent
        would need more than 8M voxels (memory bound).

    Returns
    -------
    average : (P, 3) float64, the neighbourhood average (the point's own value where no
    weighted point lies within ~3σ); weight : (P,) float64, the smoothed weight at each
    point (how much support the average has).
    """
    pts = np.ascontiguousarray(points, np.float64)
    val = np.ascontiguousarray(values, np.float64)
    w = np.ascontiguousarray(weights, np.float64).ravel()
    if pts.ndim != 2 or pts.shape[1] != 3 or val.shape != pts.shape or w.shape != (len(pts),):
        raise ValueError(f"points and values must be (P, 3) and weights (P,); got {pts.shape}, "
                         f"{val.shape}, {w.shape}")
    if not sigma > 0:
        raise ValueError(f"sigma must be > 0, got {sigma}")
    if len(pts) == 0:
        return val.copy(), np.zeros(0)
    pad = 3.0 * sigma
    lo, hi = pts.min(0) - pad, pts.max(0) + pad
    h = max(sigma / cells_per_sigma, float(np.prod(hi - lo) / _MAX_VOXELS) ** (1 / 3))
    shape = tuple(int(v) for v in np.ceil((hi - lo) / h).astype(int) + 2)
    grid = np.zeros((*shape, 4), np.float32)
    _splat(pts, val, w, lo, h, grid)
    for ch in range(4):
        grid[..., ch] = gaussian_filter(grid[..., ch], sigma / h, mode="constant", truncate=3.0)
    acc = np.empty((len(pts), 4), np.float64)
    _gather(pts, lo, h, grid, acc)
    den = acc[:, 3]
    ok = den > 1e-9 * max(float(den.max()), 1e-300)
    out = val.copy()
    out[ok] = acc[ok, :3] / den[ok, None]
    return out, np.where(ok, den, 0.0)
