"""Self-shadowing of hair and head: a coarse extinction grid and its light transmittance.

Hair scatters light many times, and what makes a real head of hair look like hair is that
the inner and under layers are darker than the outer ones. We approximate it the way
deep opacity maps do, on a regular grid in world space:

1. **Extinction** ``σ (1/m)``: every hair segment is splatted (trilinearly) with
   ``σ = extinction · width · length / voxel_volume``, i.e. the expected optical depth per
   metre of a path through the hair at that density (``extinction`` is the share of the
   light a fibre blocks where the path crosses it; hair is translucent, so < 1). The head
   surface is splatted as a thin shell of optical depth ``head_tau`` so it casts shadows
   too (on the hair below and behind it, and hair casts shadows on the skin).
2. **Transmittance** toward each directional light, ``T = exp(−∫ σ ds)`` along the ray from
   each node to the light, by sweeping the grid slice by slice from the light side
   (each slice reuses the optical depth of the previous one).
3. **Ambient occlusion**: the mean of the transmittance along the six axis directions
   (exclusive prefix sums of σ), so hair deep in the volume gets less ambient light too.

Points (hair or skin) then look these up trilinearly. The grid is built once per frame
from the frame's central sub-sample: shadows move far less than a hair's width during a
shutter interval.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numba import prange

MAX_GRID = 160  # nodes per axis; the voxel grows if a scene would need more


@dataclass(frozen=True)
class ShadowGrid:
    """Transmittance samples on a regular grid.

    Attributes
    ----------
    values : (Nx, Ny, Nz, L + 1) float32 in [0, 1], transmittance toward each of the L
        lights, then ambient occlusion.
    origin : (3,) float64, world position of node ``[0, 0, 0]`` (metres).
    spacing : float, node spacing (metres).
    """

    values: np.ndarray
    origin: np.ndarray
    spacing: float

    def sample(self, points) -> np.ndarray:
        """(P, 3) world points → (P, L + 1) float32 transmittance (1 outside the grid)."""
        pts = np.ascontiguousarray(points, dtype=np.float32).reshape(-1, 3)
        return sample_grid(self.values, self.origin.astype(np.float64), float(self.spacing), pts)


@numba.njit(cache=True)
def _splat(grid, origin, h, x, y, z, w):
    fx = (x - origin[0]) / h
    fy = (y - origin[1]) / h
    fz = (z - origin[2]) / h
    nx, ny, nz = grid.shape
    if not (fx >= 0 and fy >= 0 and fz >= 0 and fx < nx - 1 and fy < ny - 1 and fz < nz - 1):
        return
    i, j, k = int(fx), int(fy), int(fz)
    u, v, s = fx - i, fy - j, fz - k
    grid[i, j, k] += w * (1 - u) * (1 - v) * (1 - s)
    grid[i + 1, j, k] += w * u * (1 - v) * (1 - s)
    grid[i, j + 1, k] += w * (1 - u) * v * (1 - s)
    grid[i + 1, j + 1, k] += w * u * v * (1 - s)
    grid[i, j, k + 1] += w * (1 - u) * (1 - v) * s
    grid[i + 1, j, k + 1] += w * u * (1 - v) * s
    grid[i, j + 1, k + 1] += w * (1 - u) * v * s
    grid[i + 1, j + 1, k + 1] += w * u * v * s


@numba.njit(cache=True)
def _splat_hair(grid, origin, h, strands, weight):
    """Each point carries half of each adjacent segment's length × ``weight``.

    Segments are about a voxel long, so splatting their ends is smooth enough.
    """
    n, k = strands.shape[0], strands.shape[1]
    for a in range(n):
        prev_half = 0.0
        for b in range(k):
            half = 0.0
            if b < k - 1:
                dx = strands[a, b + 1, 0] - strands[a, b, 0]
                dy = strands[a, b + 1, 1] - strands[a, b, 1]
                dz = strands[a, b + 1, 2] - strands[a, b, 2]
                half = 0.5 * math.sqrt(dx * dx + dy * dy + dz * dz)
            _splat(grid, origin, h, strands[a, b, 0], strands[a, b, 1], strands[a, b, 2],
                   weight * (prev_half + half))
            prev_half = half


@numba.njit(cache=True)
def _splat_surface(grid, origin, h, vertices, faces, weight):
    """Triangles sampled on a barycentric lattice finer than half a voxel, area-weighted."""
    for f in range(faces.shape[0]):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        e1x = vertices[b, 0] - vertices[a, 0]
        e1y = vertices[b, 1] - vertices[a, 1]
        e1z = vertices[b, 2] - vertices[a, 2]
        e2x = vertices[c, 0] - vertices[a, 0]
        e2y = vertices[c, 1] - vertices[a, 1]
        e2z = vertices[c, 2] - vertices[a, 2]
        cx = e1y * e2z - e1z * e2y
        cy = e1z * e2x - e1x * e2z
        cz = e1x * e2y - e1y * e2x
        area = 0.5 * math.sqrt(cx * cx + cy * cy + cz * cz)
        longest = math.sqrt(max(e1x * e1x + e1y * e1y + e1z * e1z, e2x * e2x + e2y * e2y + e2z * e2z,
                                (e2x - e1x) ** 2 + (e2y - e1y) ** 2 + (e2z - e1z) ** 2))
        m = max(1, int(math.ceil(longest / (0.5 * h))))
        count = (m + 1) * (m + 2) // 2
        w = weight * area / count
        for i in range(m + 1):
            for j in range(m + 1 - i):
                u = i / m
                v = j / m
                _splat(grid, origin, h, vertices[a, 0] + u * e1x + v * e2x,
                       vertices[a, 1] + u * e1y + v * e2y, vertices[a, 2] + u * e1z + v * e2z, w)


@numba.njit(parallel=True, cache=True)
def _sweep(sigma, h, la, lb, lc):
    """Transmittance toward direction (la, lb, lc) whose largest component is ``la``.

    Slices along axis 0 are visited from the light side; the optical depth of a node is
    that of the point one slice toward the light (bilinear in that slice) plus the
    trapezoid of σ over the step. O(nodes), at the price of a little lateral blur.
    """
    na, nb, nc = sigma.shape
    tau = np.zeros((na, nb, nc), np.float32)
    step = 1 if la > 0 else -1
    first = na - 1 if la > 0 else 0
    db = lb / abs(la)
    dc = lc / abs(la)
    ds = h / abs(la)
    for q in range(na):
        i = first - step * q
        prev = i + step
        for b in prange(nb):
            for c in range(nc):
                t_prev = 0.0
                s_prev = 0.0
                if 0 <= prev < na:
                    fb = b + db
                    fc = c + dc
                    if fb >= 0 and fc >= 0 and fb <= nb - 1 and fc <= nc - 1:
                        jb = min(int(fb), nb - 2)
                        jc = min(int(fc), nc - 2)
                        u = fb - jb
                        v = fc - jc
                        t_prev = ((1 - u) * ((1 - v) * tau[prev, jb, jc] + v * tau[prev, jb, jc + 1])
                                  + u * ((1 - v) * tau[prev, jb + 1, jc] + v * tau[prev, jb + 1, jc + 1]))
                        s_prev = ((1 - u) * ((1 - v) * sigma[prev, jb, jc] + v * sigma[prev, jb, jc + 1])
                                  + u * ((1 - v) * sigma[prev, jb + 1, jc] + v * sigma[prev, jb + 1, jc + 1]))
                tau[i, b, c] = t_prev + 0.5 * (sigma[i, b, c] + s_prev) * ds
    return np.exp(-tau)


def _transmittance(sigma: np.ndarray, h: float, direction: np.ndarray) -> np.ndarray:
    """(Nx, Ny, Nz) transmittance toward a unit ``direction``, via :func:`_sweep`."""
    a = int(np.argmax(np.abs(direction)))
    axes = [a] + [i for i in range(3) if i != a]
    sig = np.ascontiguousarray(np.transpose(sigma, axes))
    d = direction[axes]
    t = _sweep(sig, h, float(d[0]), float(d[1]), float(d[2]))
    return np.transpose(t, np.argsort(axes))


@numba.njit(parallel=True, cache=True)
def sample_grid(values, origin, h, points):
    """Trilinear lookup of ``values (Nx, Ny, Nz, C)`` at ``points (P, 3)``; 1 outside.

    Returns (P, C) float32.
    """
    nx, ny, nz, nc = values.shape
    out = np.ones((points.shape[0], nc), np.float32)
    for p in prange(points.shape[0]):
        fx = (points[p, 0] - origin[0]) / h
        fy = (points[p, 1] - origin[1]) / h
        fz = (points[p, 2] - origin[2]) / h
        if not (fx >= 0 and fy >= 0 and fz >= 0 and fx < nx - 1 and fy < ny - 1 and fz < nz - 1):
            continue
        a, b, c = int(fx), int(fy), int(fz)
        u, v, s = fx - a, fy - b, fz - c
        for ch in range(nc):
            out[p, ch] = ((1 - u) * ((1 - v) * ((1 - s) * values[a, b, c, ch] + s * values[a, b, c + 1, ch])
                                     + v * ((1 - s) * values[a, b + 1, c, ch] + s * values[a, b + 1, c + 1, ch]))
                          + u * ((1 - v) * ((1 - s) * values[a + 1, b, c, ch] + s * values[a + 1, b, c + 1, ch])
                                 + v * ((1 - s) * values[a + 1, b + 1, c, ch]
                                        + s * values[a + 1, b + 1, c + 1, ch])))
    return out


def _ambient_occlusion(sigma: np.ndarray, h: float) -> np.ndarray:
    """Mean transmittance along ±x, ±y, ±z from each node (own voxel counted half)."""
    total = np.zeros(sigma.shape, np.float64)
    for axis in range(3):
        forward = np.cumsum(sigma, axis=axis)  # inclusive sum toward −axis end ... +axis
        total_axis = np.take(forward, [-1], axis=axis)
        toward_plus = total_axis - forward + 0.5 * sigma
        toward_minus = forward - 0.5 * sigma
        total += np.exp(-toward_plus * h) + np.exp(-toward_minus * h)
    return (total / 6.0).astype(np.float32)


def build_shadow_grid(strands, head_vertices, head_faces, light_directions, *,
                      hair_width_m: float, extinction: float = 0.5, head_tau: float = 4.0,
                      voxel_m: float = 0.012) -> ShadowGrid:
    """Transmittance toward each light (and ambient occlusion) of hair and head.

    Parameters
    ----------
    strands : (N, K, 3) float32, world metres.
    head_vertices : (V, 3) float32 world metres; head_faces : (F, 3) int.
    light_directions : (L, 3) float, unit vectors from the scene toward each light.
    hair_width_m : float, fibre width in metres (as drawn).
    extinction : float ≥ 0, share of light one fibre blocks where a path crosses it
        (0 turns hair self-shadowing off).
    head_tau : float ≥ 0, optical depth of the head surface shell.
    voxel_m : float, grid spacing in metres (grown if the scene needs more than
        ``MAX_GRID`` nodes along an axis).

    Returns
    -------
    ShadowGrid with ``values (Nx, Ny, Nz, L + 1)``.
    """
    strands = np.ascontiguousarray(strands, dtype=np.float32)
    verts = np.ascontiguousarray(head_vertices, dtype=np.float32).reshape(-1, 3)
    faces = np.ascontiguousarray(head_faces, dtype=np.int64).reshape(-1, 3)
    dirs = np.asarray(light_directions, dtype=np.float64).reshape(-1, 3)
    pts = [strands.reshape(-1, 3), verts]
    pts = np.concatenate([p for p in pts if len(p)], axis=0) if any(len(p) for p in pts) else None
    if pts is None:
        return ShadowGrid(np.ones((2, 2, 2, len(dirs) + 1), np.float32), np.zeros(3), 1.0)
    h = float(voxel_m)
    lo = pts.min(0).astype(np.float64) - 2 * h
    hi = pts.max(0).astype(np.float64) + 2 * h
    h = max(h, float(np.max(hi - lo)) / (MAX_GRID - 1))
    dims = np.ceil((hi - lo) / h).astype(int) + 1
    sigma = np.zeros(tuple(dims), np.float32)
    if strands.size and extinction > 0:
        vol = h ** 3
        _splat_hair(sigma, lo, h, strands, np.float32(extinction * hair_width_m / vol))
    if len(faces) and head_tau > 0:
        _splat_surface(sigma, lo, h, verts, faces, np.float32(head_tau / h ** 3))
    values = np.empty(tuple(dims) + (len(dirs) + 1,), np.float32)
    for c, d in enumerate(dirs):
        values[..., c] = _transmittance(sigma, h, d / np.linalg.norm(d))
    values[..., -1] = _ambient_occlusion(sigma, h)
    return ShadowGrid(values, lo, h)
