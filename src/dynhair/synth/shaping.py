"""Shaping strands against the head: push them out of it, walk them in equal segments.

Shared by the procedural hairstyles (:mod:`.hairstyle`) and the artist grooms
(:mod:`.grooms`), which both end a strand's life here: below both, so that neither imports
the other to get them.
"""

from __future__ import annotations

import numba
import numpy as np

from dynhair.synth.sdf import sample_sdf

__all__ = ["push_out", "resample_equal_segments"]


def push_out(strands, sdf, clearance: float = 0.003, ramp: float = 0.012) -> np.ndarray:
    """Move strands out of a head, keeping the root and every segment's length.

    Parameters
    ----------
    strands : (N, K, 3) float, root first (metres).
    sdf : SDFGrid of the head.
    clearance : float, distance kept from the surface (metres), reached ``ramp`` metres
        along the strand (the root itself stays where it is, on the scalp).

    Returns
    -------
    (N, K, 3) float32, a new array.
    """
    p = np.ascontiguousarray(np.asarray(strands, np.float32))
    if p.ndim != 3 or p.shape[2] != 3:
        raise ValueError(f"strands must be (N, K, 3), got {p.shape}")
    out = np.empty_like(p)
    _push_out(p, float(clearance), float(ramp), sdf.values, np.asarray(sdf.origin, np.float64),
              float(sdf.spacing), out)
    return out


def resample_equal_segments(polylines, lengths, k: int) -> np.ndarray:
    """Walk each polyline in ``k - 1`` straight chords of exactly ``length / (k - 1)``.

    Unlike arc-length resampling (chords shorter than the arc on bends), every segment of
    the result has the same length, and the strand's polyline length is ``length``.
    If a polyline runs out, the walk continues along its last segment.

    Parameters
    ----------
    polylines : (N, M, 3) float, dense polylines (root first), M ≥ 2.
    lengths : (N,) float, target polyline length of each strand (metres).
    k : int ≥ 2, points per output strand.

    Returns
    -------
    (N, k, 3) float32; the first point of each strand is kept.
    """
    p = np.asarray(polylines, np.float32)
    if p.ndim != 3 or p.shape[2] != 3 or p.shape[1] < 2:
        raise ValueError(f"polylines must be (N, M ≥ 2, 3), got {p.shape}")
    lengths = np.broadcast_to(np.asarray(lengths, np.float64), (len(p),))
    out = np.empty((len(p), int(k), 3), np.float32)
    _chord_walk(np.ascontiguousarray(p), np.ascontiguousarray(lengths) / (k - 1), out)
    return out


# ------------------------------------------------------------------ numba kernels
@numba.njit(cache=True, fastmath=True)
def _smoothstep(x):
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


@numba.njit(cache=True, fastmath=True)
def _step_outside(px, py, pz, vx, vy, vz, seg, c, values, origin, spacing):
    """The point ``seg`` from ``p`` along direction ``v``, turned until it keeps clearance
    ``c`` from the surface: the inward part of ``v`` is removed, then an outward part
    added, so even a step straight into the head slides along it (down if it can)."""
    nv = np.sqrt(vx * vx + vy * vy + vz * vz)
    vx, vy, vz = vx / max(nv, 1e-12), vy / max(nv, 1e-12), vz / max(nv, 1e-12)
    qx, qy, qz = px + seg * vx, py + seg * vy, pz + seg * vz
    for _ in range(8):
        d, nx, ny, nz = sample_sdf(values, origin, spacing, qx, qy, qz)
        if d >= c - 1e-5:
            break
        # First turn the step tangent; only if that is not enough, climb by the deficit
        # (doing both at once overshoots and makes the strand zig-zag along the surface).
        inward = vx * nx + vy * ny + vz * nz
        lift = -inward if inward < -1e-3 else min((c - d) / seg, 1.0)
        vx, vy, vz = vx + lift * nx, vy + lift * ny, vz + lift * nz
        nv = np.sqrt(vx * vx + vy * vy + vz * vz)
        if nv < 1e-3:  # head-on: slide downhill along the surface, g - (g·n) n
            vx, vy, vz = nz * nx, nz * ny, nz * nz - 1.0
            nv = np.sqrt(vx * vx + vy * vy + vz * vz)
            if nv < 1e-6:
                vx, vy, vz, nv = 1.0, 0.0, 0.0, 1.0
        vx, vy, vz = vx / nv, vy / nv, vz / nv
        qx, qy, qz = px + seg * vx, py + seg * vy, pz + seg * vz
    return qx, qy, qz


@numba.njit(cache=True, parallel=True, fastmath=True)
def _push_out(p, clear0, ramp, values, origin, spacing, out):
    """Follow the strand from the root, keeping every segment's length: each point is
    pushed out of the SDF to a clearance ramping up from 0 and put back at its segment
    length from the (already moved) previous point, so a deflection bends the strand
    instead of stretching it."""
    for i in numba.prange(p.shape[0]):
        out[i, 0, 0], out[i, 0, 1], out[i, 0, 2] = p[i, 0, 0], p[i, 0, 1], p[i, 0, 2]
        s = 0.0
        for k in range(1, p.shape[1]):
            ex = p[i, k, 0] - p[i, k - 1, 0]
            ey = p[i, k, 1] - p[i, k - 1, 1]
            ez = p[i, k, 2] - p[i, k - 1, 2]
            seg = np.sqrt(ex * ex + ey * ey + ez * ez)
            s += seg
            c = clear0 * _smoothstep(s / ramp)
            ax, ay, az = out[i, k - 1, 0], out[i, k - 1, 1], out[i, k - 1, 2]
            vx, vy, vz = p[i, k, 0] - ax, p[i, k, 1] - ay, p[i, k, 2] - az
            if vx * vx + vy * vy + vz * vz < 1e-24:  # coincident: keep the source direction
                vx, vy, vz = ex, ey, ez
            if seg <= 0.0:
                out[i, k, 0], out[i, k, 1], out[i, k, 2] = ax, ay, az
                continue
            qx, qy, qz = _step_outside(ax, ay, az, vx, vy, vz, seg, c, values, origin, spacing)
            out[i, k, 0], out[i, k, 1], out[i, k, 2] = qx, qy, qz


@numba.njit(cache=True, parallel=True, fastmath=True)
def _chord_walk(p, h, out):
    m = p.shape[1]
    for i in numba.prange(p.shape[0]):
        cx, cy, cz = float(p[i, 0, 0]), float(p[i, 0, 1]), float(p[i, 0, 2])
        out[i, 0, 0], out[i, 0, 1], out[i, 0, 2] = cx, cy, cz
        seg = 0  # current point lies on segment seg → seg+1, inside the sphere's start
        hh = h[i] * h[i]
        for k in range(1, out.shape[1]):
            while True:
                bx, by, bz = p[i, seg + 1, 0], p[i, seg + 1, 1], p[i, seg + 1, 2]
                if (bx - cx) ** 2 + (by - cy) ** 2 + (bz - cz) ** 2 >= hh or seg + 2 >= m:
                    break
                seg += 1
            ax, ay, az = p[i, seg, 0], p[i, seg, 1], p[i, seg, 2]
            ex, ey, ez = bx - ax, by - ay, bz - az
            fx, fy, fz = ax - cx, ay - cy, az - cz
            qa = max(ex * ex + ey * ey + ez * ez, 1e-30)
            qb = fx * ex + fy * ey + fz * ez
            qc = fx * fx + fy * fy + fz * fz - hh
            # exit point of the sphere |x - c| = h along a + t e (t may pass 1 at the end)
            t = (-qb + np.sqrt(max(qb * qb - qa * qc, 0.0))) / qa
            cx, cy, cz = ax + t * ex, ay + t * ey, az + t * ez
            out[i, k, 0], out[i, k, 1], out[i, k, 2] = cx, cy, cz
