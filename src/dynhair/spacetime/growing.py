"""Strand growing (§5.2, eq. 5): every root follows the direction field, all strands at once.

``ξ(i) = ξ(i−1) + ε V(ξ(i−1))`` with ``V`` the direction field, trilinearly interpolated and
normalised (so every step is ε long), from ``ξ(0)`` = the root. A strand stops, keeping the
points before the stop, when

(i)   it leaves the hair volume: ``D(ξ(i)) > d_bound`` (the interior distance field), or the grid;
(ii)  the direction turns sharply: ``V(ξ(i))·V(ξ(i−1)) < cos(max_turn)`` (the paper's test is
      ``< 0``, i.e. ``max_turn_deg = 90``); the first step is compared with the root direction;
(iii) it reaches ``max_points`` points (the maximum length ``(max_points − 1) ε``);

or where the field vanishes. The strands are a dense ``(N, K, 3)`` array with ``valid (N,)``
leading points; points past ``valid`` repeat the last one (the layout of
:class:`dynhair.strands.DynamicStrands`). The loop over strands is a numba ``prange``.

Examples
--------
>>> from dynhair.spacetime.grid import VoxelGrid
>>> g = VoxelGrid(np.zeros(3), 0.003, (20, 5, 5))
>>> v = np.zeros(g.shape + (3,), np.float32); v[..., 0] = 1        # everything along +x
>>> s, n = grow_strands([[0.0, 0.006, 0.006]], [[1.0, 0, 0]], g, v,
...                     np.zeros(g.shape, np.float32), max_points=8)
>>> int(n[0]), s[0, -1].astype(float).round(4).tolist()
(8, [0.021, 0.006, 0.006])
"""

from __future__ import annotations

import numba
import numpy as np

from .grid import VoxelGrid

__all__ = ["grow_strands", "trace_field"]


@numba.njit(cache=True, inline="always")
def _lerp(values, x, y, z, ch):  # pragma: no cover - compiled
    nx, ny, nz = values.shape[0], values.shape[1], values.shape[2]
    x = min(max(x, 0.0), nx - 1.0)
    y = min(max(y, 0.0), ny - 1.0)
    z = min(max(z, 0.0), nz - 1.0)
    i0 = min(int(x), nx - 2) if nx > 1 else 0
    j0 = min(int(y), ny - 2) if ny > 1 else 0
    k0 = min(int(z), nz - 2) if nz > 1 else 0
    fx, fy, fz = x - i0, y - j0, z - k0
    i1, j1, k1 = min(i0 + 1, nx - 1), min(j0 + 1, ny - 1), min(k0 + 1, nz - 1)
    c00 = values[i0, j0, k0, ch] * (1 - fx) + values[i1, j0, k0, ch] * fx
    c10 = values[i0, j1, k0, ch] * (1 - fx) + values[i1, j1, k0, ch] * fx
    c01 = values[i0, j0, k1, ch] * (1 - fx) + values[i1, j0, k1, ch] * fx
    c11 = values[i0, j1, k1, ch] * (1 - fx) + values[i1, j1, k1, ch] * fx
    return (c00 * (1 - fy) + c10 * fy) * (1 - fz) + (c01 * (1 - fy) + c11 * fy) * fz


def grow_strands(roots, root_dirs, grid: VoxelGrid, direction, distance, *,
                 step_m: float = 0.003, d_bound_m: float = 0.010, max_turn_deg: float = 90.0,
                 max_points: int = 100) -> tuple[np.ndarray, np.ndarray]:
    """Grow one strand from every root along the direction field (§5.2, eq. 5).

    Parameters
    ----------
    roots : (N, 3) float array
        Root positions, world metres (this frame's head pose applied).
    root_dirs : (N, 3) float array
        Unit root directions, world (the first step's sharp-turn reference).
    grid : VoxelGrid
        The fields' grid.
    direction : (X, Y, Z, 3) float array
        Direction field (:func:`dynhair.spacetime.fields.direction_field`); normalised at lookup.
    distance : (X, Y, Z) float array
        Interior distance field D, metres (:func:`dynhair.spacetime.fields.interior_distance`).
    step_m : float
        Step ε, metres (paper: 3 mm).
    d_bound_m : float
        Stop where D exceeds it, metres (paper: 10 mm).
    max_turn_deg : float
        Stop where consecutive directions differ by more, degrees (paper: 90, ``V·V′ < 0``).
    max_points : int
        K, points per strand including the root (maximum length ``(K − 1) ε``).

    Returns
    -------
    strands : (N, K, 3) float32
        World metres, root first; points past ``valid`` repeat the last point.
    valid : (N,) int16
        Points grown per strand (≥ 1: the root).

    References
    ----------
    Xu et al. 2014 §5.2 "Strand growing", eq. 5.
    """
    r = np.asarray(roots, np.float64)
    d = np.asarray(root_dirs, np.float64)
    if r.ndim != 2 or r.shape[1] != 3 or d.shape != r.shape:
        raise ValueError(f"roots and root_dirs must both be (N, 3), got {r.shape}, {d.shape}")
    # growing is tracing forward from the roots with no stop voxels
    out, valid, _ = trace_field(r, d, grid, direction, distance, step_m=step_m,
                                d_bound_m=d_bound_m, max_turn_deg=max_turn_deg,
                                max_points=max_points)
    return out, valid


@numba.njit(cache=True, parallel=True)
def _trace(starts, dirs, origin, voxel, field, dist, stop, sign, step, d_bound, cos_turn,
           out, valid, reached):  # pragma: no cover - compiled
    n, k = out.shape[0], out.shape[1]
    nx, ny, nz = field.shape[0], field.shape[1], field.shape[2]
    for s in numba.prange(n):
        px, py, pz = starts[s, 0], starts[s, 1], starts[s, 2]
        out[s, 0, 0], out[s, 0, 1], out[s, 0, 2] = px, py, pz
        qx, qy, qz = dirs[s, 0], dirs[s, 1], dirs[s, 2]
        count = 1
        hit = False
        for i in range(1, k):
            gx = (px - origin[0]) / voxel
            gy = (py - origin[1]) / voxel
            gz = (pz - origin[2]) / voxel
            vx = sign * _lerp(field, gx, gy, gz, 0)
            vy = sign * _lerp(field, gx, gy, gz, 1)
            vz = sign * _lerp(field, gx, gy, gz, 2)
            norm = np.sqrt(vx * vx + vy * vy + vz * vz)
            if norm < 1e-6:
                break
            vx, vy, vz = vx / norm, vy / norm, vz / norm
            if vx * qx + vy * qy + vz * qz < cos_turn:
                break
            nxp, nyp, nzp = px + step * vx, py + step * vy, pz + step * vz
            hx = (nxp - origin[0]) / voxel
            hy = (nyp - origin[1]) / voxel
            hz = (nzp - origin[2]) / voxel
            if hx < 0 or hy < 0 or hz < 0 or hx > nx - 1 or hy > ny - 1 or hz > nz - 1:
                break
            if _lerp(dist, hx, hy, hz, 0) > d_bound:
                break
            px, py, pz = nxp, nyp, nzp
            qx, qy, qz = vx, vy, vz
            out[s, i, 0], out[s, i, 1], out[s, i, 2] = px, py, pz
            count += 1
            if stop[int(hx + 0.5), int(hy + 0.5), int(hz + 0.5)]:
                hit = True
                break
        for i in range(count, k):
            out[s, i, 0], out[s, i, 1], out[s, i, 2] = px, py, pz
        valid[s] = count
        reached[s] = hit


def trace_field(starts, start_dirs, grid: VoxelGrid, direction, distance, stop=None, *,
                backward: bool = False, step_m: float = 0.003, d_bound_m: float = 0.010,
                max_turn_deg: float = 90.0, max_points: int = 100
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Trace polylines along the direction field from arbitrary points, forward or backward.

    The stepping and the stops (i)–(iii) of :func:`grow_strands`, from ``starts`` instead of
    roots, along ``−V`` when ``backward`` (toward the roots), and one more stop: a trace ends
    on the first point that falls in a ``stop`` voxel (e.g. the scalp), and says so.

    Parameters
    ----------
    starts : (N, 3) float array
        Start points, world metres.
    start_dirs : (N, 3) float array
        Unit directions of the first step's sharp-turn test (the way the trace should go:
        for a backward trace, minus the growth direction there).
    grid, direction, distance : as :func:`grow_strands`.
    stop : (X, Y, Z) bool array, optional
        Voxels where a trace ends (its last point is the first one inside).
    backward : bool
        Follow ``−V`` instead of ``V``.
    step_m, d_bound_m, max_turn_deg, max_points : as :func:`grow_strands`.

    Returns
    -------
    points : (N, K, 3) float32
        World metres, start first; points past ``valid`` repeat the last point.
    valid : (N,) int16
        Points traced (≥ 1: the start).
    reached : (N,) bool
        Whether the trace ended in a ``stop`` voxel.

    Examples
    --------
    >>> g = VoxelGrid(np.zeros(3), 0.003, (20, 5, 5))
    >>> v = np.zeros(g.shape + (3,), np.float32); v[..., 0] = 1        # growth along +x
    >>> stop = np.zeros(g.shape, bool); stop[:2] = True                 # the "scalp" at x <= 3 mm
    >>> p, n, hit = trace_field([[0.03, 0.006, 0.006]], [[-1.0, 0, 0]], g, v,
    ...                         np.zeros(g.shape, np.float32), stop, backward=True)
    >>> int(n[0]), bool(hit[0]), round(float(p[0, n[0] - 1, 0]), 3)
    (10, True, 0.003)
    """
    r = np.asarray(starts, np.float64).reshape(-1, 3)
    d = np.asarray(start_dirs, np.float64).reshape(-1, 3)
    if d.shape != r.shape:
        raise ValueError(f"starts {r.shape} and start_dirs {d.shape} must both be (N, 3)")
    f = np.ascontiguousarray(direction, np.float32)
    dist = np.ascontiguousarray(distance, np.float32)
    if f.shape != grid.shape + (3,) or dist.shape != grid.shape:
        raise ValueError(f"direction {f.shape} and distance {dist.shape} must be "
                         f"{grid.shape + (3,)} and {grid.shape} (the grid)")
    st = (np.zeros(grid.shape, np.bool_) if stop is None
          else np.ascontiguousarray(stop, np.bool_))
    if st.shape != grid.shape:
        raise ValueError(f"stop {st.shape} must be the grid's {grid.shape}")
    if not (step_m > 0 and 1 <= max_points <= np.iinfo(np.int16).max):
        raise ValueError(f"need step_m > 0 and 1 <= max_points <= 32767, got {step_m}, "
                         f"{max_points}")
    d = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-30)
    out = np.empty((len(r), int(max_points), 3), np.float32)
    valid = np.empty(len(r), np.int16)
    reached = np.zeros(len(r), np.bool_)
    _trace(r, d, grid.origin, float(grid.voxel), f, dist[..., None], st,
           -1.0 if backward else 1.0, float(step_m), float(d_bound_m),
           float(np.cos(np.deg2rad(max_turn_deg))), out, valid, reached)
    return out, valid, reached
