"""Spatial coherence of predicted hair motion: average displacements over 3D neighbours.

Motion paths are sparse (tens of targets per strand over a dozen views, most of them from
neighbouring hair within 2 px), so one strand's §4.2 prediction is noisy where its own
paths are few. Hair a few millimetres apart moves alike, so the displacement field of all
strands of a frame, averaged over 3D neighbours with a Gaussian of ``sigma`` and weighted
by how well each particle is supported, is a better estimate for each of them.
:func:`smooth_strand_motion` does this as a *normalised convolution* (Knutsson & Westin
1993) on a voxel grid::

    D̄(x) = (G_σ * Σ_p c_p D_p δ_p)(x) / (G_σ * Σ_p c_p δ_p)(x)

with ``D_p = X_p − ξ_p`` the predicted displacement of particle p, ``c_p`` its confidence,
``δ_p`` a trilinear splat at ``ξ_p`` (the positions at t) and ``G_σ`` a separable Gaussian
(:func:`scipy.ndimage.gaussian_filter`), sampled back trilinearly. It costs O(particles +
voxels), so 50k strands × 25 particles take well under a second; a neighbour list within
2σ in dense hair would hold ~10⁹ pairs. Afterwards each strand is put back to its
segment lengths at t (follow-the-leader from the root: directions kept, lengths restored),
and roots given as fixed keep their displacement.

The paper has no such step (its prediction is per strand; its spacetime optimisation
couples strands later). Measured in :func:`dynhair.motion.predict.predict_strands`
(synthetic head shake, Δ = 1, root on the head, 2000 strands): 47.6 % of the no-motion
error without it, 34.7 % with σ = 8 mm; figures for wind and ``blender_dev`` are in
:mod:`dynhair.motion.predict`.

Example
-------
>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> xi = np.zeros((200, 5, 3)); xi[..., 2] = np.linspace(0, 0.04, 5)     # 200 strands, 1 cm wide patch
>>> xi[..., 0] += rng.uniform(0, 0.01, (200, 1)); xi[..., 1] += rng.uniform(0, 0.01, (200, 1))
>>> true = np.array([0.002, 0.0, 0.0])
>>> noisy = xi + true + rng.normal(0, 0.001, xi.shape)
>>> out = smooth_strand_motion(xi, noisy, np.ones((200, 5)), sigma=0.004, preserve_length=False)
>>> bool(np.abs(out - xi - true).mean() < 0.3 * np.abs(noisy - xi - true).mean())
True
"""

from __future__ import annotations

import numba
import numpy as np
from scipy.ndimage import gaussian_filter

__all__ = ["smooth_strand_motion", "restore_lengths"]

_MAX_VOXELS = 8_000_000     # 128 MB of float32 (4 channels)


@numba.njit(cache=True, nogil=True)
def _splat(pts, val, w, origin, h, grid):
    """Trilinear splat of w·val (4th channel: w) at pts into grid (X, Y, Z, 4)."""
    nx, ny, nz = grid.shape[0], grid.shape[1], grid.shape[2]
    for p in range(pts.shape[0]):
        if w[p] <= 0.0:
            continue
        fx = (pts[p, 0] - origin[0]) / h
        fy = (pts[p, 1] - origin[1]) / h
        fz = (pts[p, 2] - origin[2]) / h
        ix, iy, iz = int(np.floor(fx)), int(np.floor(fy)), int(np.floor(fz))
        ax, ay, az = fx - ix, fy - iy, fz - iz
        for dx in range(2):
            wx = ax if dx else 1.0 - ax
            for dy in range(2):
                wy = ay if dy else 1.0 - ay
                for dz in range(2):
                    wz = az if dz else 1.0 - az
                    x, y, z = ix + dx, iy + dy, iz + dz
                    if x < 0 or y < 0 or z < 0 or x >= nx or y >= ny or z >= nz:
                        continue
                    ww = wx * wy * wz * w[p]
                    for c in range(3):
                        grid[x, y, z, c] += ww * val[p, c]
                    grid[x, y, z, 3] += ww


@numba.njit(cache=True, nogil=True)
def _gather(pts, origin, h, grid, out):
    """Trilinear sample of grid (X, Y, Z, 4) at pts → out (P, 4)."""
    nx, ny, nz = grid.shape[0], grid.shape[1], grid.shape[2]
    for p in range(pts.shape[0]):
        fx = (pts[p, 0] - origin[0]) / h
        fy = (pts[p, 1] - origin[1]) / h
        fz = (pts[p, 2] - origin[2]) / h
        ix, iy, iz = int(np.floor(fx)), int(np.floor(fy)), int(np.floor(fz))
        ax, ay, az = fx - ix, fy - iy, fz - iz
        for c in range(4):
            out[p, c] = 0.0
        for dx in range(2):
            wx = ax if dx else 1.0 - ax
            for dy in range(2):
                wy = ay if dy else 1.0 - ay
                for dz in range(2):
                    wz = az if dz else 1.0 - az
                    x, y, z = ix + dx, iy + dy, iz + dz
                    if x < 0 or y < 0 or z < 0 or x >= nx or y >= ny or z >= nz:
                        continue
                    ww = wx * wy * wz
                    for c in range(4):
                        out[p, c] += ww * grid[x, y, z, c]


@numba.njit(cache=True, nogil=True)
def _restore_lengths(rest, X, out):
    N, K = rest.shape[0], rest.shape[1]
    for s in range(N):
        for c in range(3):
            out[s, 0, c] = X[s, 0, c]
        for i in range(K - 1):
            L = 0.0
            d = 0.0
            for c in range(3):
                L += (rest[s, i + 1, c] - rest[s, i, c]) ** 2
                d += (X[s, i + 1, c] - out[s, i, c]) ** 2
            L, d = np.sqrt(L), np.sqrt(d)
            for c in range(3):
                e = X[s, i + 1, c] - out[s, i, c]
                # a collapsed segment keeps its direction at t
                u = e / d if d > 1e-12 else (rest[s, i + 1, c] - rest[s, i, c]) / max(L, 1e-12)
                out[s, i + 1, c] = out[s, i, c] + L * u


def restore_lengths(rest, strands) -> np.ndarray:
    """Strands with the segment lengths of ``rest`` (follow-the-leader from the root).

    Parameters
    ----------
    rest : (N, K, 3) float, strands whose segment lengths to keep.
    strands : (N, K, 3) float, strands to correct; each root stays, each segment keeps its
        direction and gets its rest length.

    Returns
    -------
    (N, K, 3) float64.
    """
    rest = np.ascontiguousarray(rest, np.float64)
    X = np.ascontiguousarray(strands, np.float64)
    if rest.shape != X.shape or rest.ndim != 3 or rest.shape[2] != 3:
        raise ValueError(f"rest and strands must both be (N, K, 3), got {rest.shape}, {X.shape}")
    out = np.empty_like(X)
    _restore_lengths(rest, X, out)
    return out


def smooth_strand_motion(strands, moved, confidence, sigma: float = 0.004,
                         fixed_root: bool = False, preserve_length: bool = True,
                         cells_per_sigma: float = 1.5) -> np.ndarray:
    """Predicted strands whose displacements are averaged over 3D neighbours (module docstring).

    Parameters
    ----------
    strands : (N, K, 3) float, the strands at t, world metres.
    moved : (N, K, 3) float, their predictions at t′, metres.
    confidence : (N, K) float ≥ 0, weight of each particle's displacement (0: it only
        receives its neighbours' motion).
    sigma : float, metres, the Gaussian's standard deviation (0 = return ``moved``).
    fixed_root : keep each root's displacement as it is (a hard root constraint).
    preserve_length : restore the segment lengths of ``strands`` afterwards.
    cells_per_sigma : voxel size is ``sigma / cells_per_sigma`` (at most 8M voxels).

    Returns
    -------
    (N, K, 3) float64 strands at t′. Particles with no confident neighbour within ~3σ keep
    their own displacement.
    """
    xi = np.asarray(strands, np.float64)
    X = np.asarray(moved, np.float64)
    c = np.asarray(confidence, np.float64)
    if xi.shape != X.shape or xi.ndim != 3 or xi.shape[2] != 3 or c.shape != xi.shape[:2]:
        raise ValueError(f"strands and moved must be (N, K, 3) and confidence (N, K); got "
                         f"{xi.shape}, {X.shape}, {c.shape}")
    if sigma < 0 or not np.all(np.isfinite(c)) or np.any(c < 0):
        raise ValueError("sigma must be >= 0 metres and confidence finite and >= 0")
    if sigma == 0 or xi.size == 0:
        return X.copy()
    pts = np.ascontiguousarray(xi.reshape(-1, 3))
    disp = np.ascontiguousarray((X - xi).reshape(-1, 3))
    pad = 3.0 * sigma
    lo, hi = pts.min(0) - pad, pts.max(0) + pad
    # voxels of sigma / cells_per_sigma; coarser where the extent is very large (memory)
    h = max(sigma / cells_per_sigma, float(np.prod(hi - lo) / _MAX_VOXELS) ** (1 / 3))
    shape = tuple(int(v) for v in np.ceil((hi - lo) / h).astype(int) + 2)
    grid = np.zeros((*shape, 4), np.float32)
    _splat(pts, disp, np.ascontiguousarray(c.ravel()), lo, h, grid)
    for ch in range(4):
        grid[..., ch] = gaussian_filter(grid[..., ch], sigma / h, mode="constant", truncate=3.0)
    acc = np.empty((len(pts), 4), np.float64)
    _gather(pts, lo, h, grid, acc)
    den = acc[:, 3]
    ok = den > 1e-9 * max(float(den.max()), 1e-300)
    out = disp.copy()
    out[ok] = acc[ok, :3] / den[ok, None]
    out = xi + out.reshape(xi.shape)
    if fixed_root:
        out[:, 0] = X[:, 0]
    if preserve_length:
        out = restore_lengths(xi, out)
    return out
