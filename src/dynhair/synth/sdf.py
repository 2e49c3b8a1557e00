"""Signed distance grids: the collision and growth geometry of a head.

A head (ours, a groom's bust, or the Blender capture's ``head.obj``) is turned once into
a regular grid of signed distances in head coordinates (negative inside). Hair growth and
the strand simulation query it with trilinear interpolation inside numba kernels, so any
head works the same way.

Examples
--------
>>> import numpy as np
>>> g = SDFGrid.from_function(lambda p: np.linalg.norm(p, axis=-1) - 0.1,
...                           lo=[-0.2] * 3, hi=[0.2] * 3, spacing=0.005)
>>> d, n = g.query(np.array([[0.15, 0.0, 0.0]]))
>>> round(float(d[0]), 3), np.round(n[0], 1).tolist()
(0.05, [1.0, 0.0, 0.0])
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np


@dataclass(frozen=True)
class SDFGrid:
    """Signed distance samples on a regular grid.

    Attributes
    ----------
    values : (Nx, Ny, Nz) float32, metres, negative inside the solid.
    origin : (3,) float64, position of ``values[0, 0, 0]`` (metres).
    spacing : float, grid step (metres).
    """

    values: np.ndarray
    origin: np.ndarray
    spacing: float

    @classmethod
    def from_function(cls, sdf, lo, hi, spacing: float) -> SDFGrid:
        """Sample ``sdf((..., 3) points) -> (...) distances`` over the box ``[lo, hi]``."""
        lo = np.asarray(lo, np.float64)
        hi = np.asarray(hi, np.float64)
        n = np.ceil((hi - lo) / spacing).astype(int) + 1
        axes = [lo[i] + spacing * np.arange(n[i]) for i in range(3)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
        return cls(np.ascontiguousarray(sdf(grid), dtype=np.float32), lo, float(spacing))

    @classmethod
    def from_mesh(cls, vertices, faces, spacing: float = 0.004, pad: float = 0.05) -> SDFGrid:
        """Signed distance of a closed (or nearly closed) triangle mesh.

        Inside/outside from a voxel flood fill (robust to small holes closed by the grid),
        distance from the Euclidean distance transform, so it is approximate to ~spacing.
        """
        from scipy import ndimage

        v = np.asarray(vertices, np.float64)
        f = np.asarray(faces, np.int64)
        lo, hi = v.min(0) - pad, v.max(0) + pad
        n = np.ceil((hi - lo) / spacing).astype(int) + 1
        # Rasterise the surface: sample each triangle densely enough to hit every voxel.
        tri = v[f]
        edge = np.max(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2), axis=1)
        steps = np.maximum(2, np.ceil(edge / (0.5 * spacing)).astype(int))
        surface = np.zeros(n, bool)
        for s in np.unique(steps):
            sel = tri[steps == s]
            a, b = np.meshgrid(np.linspace(0, 1, s), np.linspace(0, 1, s), indexing="ij")
            keep = (a + b) <= 1
            a, b = a[keep], b[keep]
            pts = (sel[:, None, 0] * (1 - a - b)[None, :, None] + sel[:, None, 1] * a[None, :, None]
                   + sel[:, None, 2] * b[None, :, None]).reshape(-1, 3)
            idx = np.clip(np.round((pts - lo) / spacing).astype(int), 0, n - 1)
            surface[idx[:, 0], idx[:, 1], idx[:, 2]] = True
        surface = ndimage.binary_dilation(surface)
        outside = ~surface
        labels, _ = ndimage.label(outside)
        outside = labels == labels[0, 0, 0]
        inside = ~outside
        d_out = ndimage.distance_transform_edt(~inside) * spacing
        d_in = ndimage.distance_transform_edt(inside) * spacing
        values = np.where(inside, -d_in, d_out) - 0.5 * spacing
        return cls(values.astype(np.float32), lo, float(spacing))

    def query(self, points) -> tuple[np.ndarray, np.ndarray]:
        """Distances and unit gradients at points.

        Parameters
        ----------
        points : (N, 3) float, head coordinates (metres).

        Returns
        -------
        d : (N,) float64 signed distance (outside the grid: distance to the box edge value).
        normal : (N, 3) float64 unit gradient (outward normal near the surface).
        """
        p = np.ascontiguousarray(np.asarray(points, np.float64).reshape(-1, 3))
        d = np.empty(len(p))
        g = np.empty((len(p), 3))
        _query_many(self.values, self.origin, self.spacing, p, d, g)
        return d, g


@numba.njit(cache=True, fastmath=True)
def sample_sdf(values, origin, spacing, x, y, z):
    """Trilinear SDF and its gradient at one point (numba; for use inside kernels).

    Returns ``(d, gx, gy, gz)`` with the gradient normalised (zero if degenerate).
    Points outside the grid are clamped to it.
    """
    nx, ny, nz = values.shape
    fx = min(max((x - origin[0]) / spacing, 0.0), nx - 1.000001)
    fy = min(max((y - origin[1]) / spacing, 0.0), ny - 1.000001)
    fz = min(max((z - origin[2]) / spacing, 0.0), nz - 1.000001)
    i, j, k = int(fx), int(fy), int(fz)
    u, v, w = fx - i, fy - j, fz - k
    c000 = values[i, j, k]
    c100 = values[i + 1, j, k]
    c010 = values[i, j + 1, k]
    c110 = values[i + 1, j + 1, k]
    c001 = values[i, j, k + 1]
    c101 = values[i + 1, j, k + 1]
    c011 = values[i, j + 1, k + 1]
    c111 = values[i + 1, j + 1, k + 1]
    c00 = c000 * (1 - u) + c100 * u
    c10 = c010 * (1 - u) + c110 * u
    c01 = c001 * (1 - u) + c101 * u
    c11 = c011 * (1 - u) + c111 * u
    c0 = c00 * (1 - v) + c10 * v
    c1 = c01 * (1 - v) + c11 * v
    d = c0 * (1 - w) + c1 * w
    gx = ((c100 - c000) * (1 - v) * (1 - w) + (c110 - c010) * v * (1 - w)
          + (c101 - c001) * (1 - v) * w + (c111 - c011) * v * w)
    gy = ((c010 - c000) * (1 - u) * (1 - w) + (c110 - c100) * u * (1 - w)
          + (c011 - c001) * (1 - u) * w + (c111 - c101) * u * w)
    gz = c1 - c0
    nrm = np.sqrt(gx * gx + gy * gy + gz * gz)
    if nrm > 1e-12:
        gx /= nrm
        gy /= nrm
        gz /= nrm
    else:
        gx = gy = gz = 0.0
    return d, gx, gy, gz


@numba.njit(cache=True, parallel=True)
def _query_many(values, origin, spacing, p, d_out, g_out):
    for n in numba.prange(p.shape[0]):
        d, gx, gy, gz = sample_sdf(values, origin, spacing, p[n, 0], p[n, 1], p[n, 2])
        d_out[n] = d
        g_out[n, 0] = gx
        g_out[n, 1] = gy
        g_out[n, 2] = gz
