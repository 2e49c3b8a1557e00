"""3D line directions of hair points lifted from the views' 2D orientation fields (Wei 2005).

A 3D line through ``X`` that projects onto view ``j``'s 2D orientation ``theta_j`` at ``X``'s
projection lies in the plane through ``j``'s camera centre that contains that image line; with
``n_j`` the plane's unit normal, the direction ``D`` minimising ``Σ_j c_j (n_j · D)²`` (``c_j``
the orientation confidence) is the eigenvector of ``Σ_j c_j n_j n_jᵀ`` with the smallest
eigenvalue: the least-squares intersection of the orientation planes of every view that sees the
point (inside the image and its hair mask, not behind the head).

References
----------
Wei, Ofek, Quan, Shum, *Modeling hair from multiple views*, SIGGRAPH 2005 (§4: 3D orientation
from the 2D orientations of several views); Xu et al. 2014 §3 (who lift the same way).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .mvs import NEAR, ViewStack, _project

__all__ = ["lift_directions"]


@numba.njit(cache=True)
def _lift(points, fallback, R, t, K, dist, size, mask, theta, conf, head_z, margin, min_conf,
          min_views):
    P = points.shape[0]
    out = np.empty((P, 3))
    used = np.zeros(P, np.int64)
    A = np.zeros((3, 3))
    for p in range(P):
        A[:, :] = 0.0
        wx, wy, wz = points[p, 0], points[p, 1], points[p, 2]
        n_used = 0
        for j in range(R.shape[0]):
            u, v, zc = _project(wx, wy, wz, R[j], t[j], K[j], dist[j])
            iu = int(math.floor(u + 0.5))
            iv = int(math.floor(v + 0.5))
            if zc < NEAR or iu < 0 or iv < 0 or iu >= size[j, 0] or iv >= size[j, 1]:
                continue
            if mask[j, iv, iu] == 0 or head_z[j, iv, iu] < zc - margin:
                continue
            c = conf[j, iv, iu]
            if c < min_conf:
                continue
            # camera-frame ray to X and to a point one pixel along the 2D orientation
            Rj = R[j]
            xc = Rj[0, 0] * wx + Rj[0, 1] * wy + Rj[0, 2] * wz + t[j, 0]
            yc = Rj[1, 0] * wx + Rj[1, 1] * wy + Rj[1, 2] * wz + t[j, 1]
            th = theta[j, iv, iu]
            fx, fy = K[j, 0, 0], K[j, 1, 1]
            ax, ay, az = xc / zc, yc / zc, 1.0
            bx = ax + math.cos(th) / fx
            by = ay + math.sin(th) / fy
            nx = ay * 1.0 - az * by
            ny = az * bx - ax * 1.0
            nz = ax * by - ay * bx
            # to world: R^T n
            mx = Rj[0, 0] * nx + Rj[1, 0] * ny + Rj[2, 0] * nz
            my = Rj[0, 1] * nx + Rj[1, 1] * ny + Rj[2, 1] * nz
            mz = Rj[0, 2] * nx + Rj[1, 2] * ny + Rj[2, 2] * nz
            nn = math.sqrt(mx * mx + my * my + mz * mz)
            if nn < 1e-15:
                continue
            mx, my, mz = mx / nn, my / nn, mz / nn
            A[0, 0] += c * mx * mx
            A[0, 1] += c * mx * my
            A[0, 2] += c * mx * mz
            A[1, 1] += c * my * my
            A[1, 2] += c * my * mz
            A[2, 2] += c * mz * mz
            n_used += 1
        used[p] = n_used
        if n_used < min_views:
            out[p, 0], out[p, 1], out[p, 2] = fallback[p, 0], fallback[p, 1], fallback[p, 2]
            continue
        A[1, 0], A[2, 0], A[2, 1] = A[0, 1], A[0, 2], A[1, 2]
        _, vecs = np.linalg.eigh(A)
        out[p, 0], out[p, 1], out[p, 2] = vecs[0, 0], vecs[1, 0], vecs[2, 0]
    return out, used


def lift_directions(points, stack: ViewStack, fallback=None, min_views: int = 2,
                    min_confidence: float = 0.05, head_margin_m: float = 0.002):
    """Least-squares intersection of the orientation planes of the views that see each point.

    Parameters
    ----------
    points : (P, 3) float, world metres.
    stack : ViewStack of the frame (``theta``, ``conf``, ``mask``, ``head_z`` are read).
    fallback : None or (P, 3) float unit directions kept where fewer than ``min_views`` views
        see a point (None: NaN there).
    min_views : int >= 2, views with a confident orientation a lift needs.
    min_confidence : float, a view's orientation confidence at the point must reach this.
    head_margin_m : float, a point more than this behind the head's surface in a view is
        occluded there, metres.

    Returns
    -------
    directions : (P, 3) float64 unit world directions (sign meaningless);
    views : (P,) int64 views that entered each lift.

    Examples
    --------
    >>> from dynhair.capture import Camera
    >>> from dynhair.static.mvs import stack_views
    >>> cams = [Camera.look_at([np.sin(a), -np.cos(a), 0], [0, 0, 0], [0, 0, 1], 64, 48, 40)
    ...         for a in (0.0, 0.6)]
    >>> img = np.zeros((48, 64), np.float32); m = np.ones((48, 64), bool)
    >>> th = [np.full((48, 64), np.pi / 2, np.float32)] * 2      # vertical lines in both
    >>> st = stack_views(cams, [img, img], [m, m], th, [np.ones((48, 64), np.float32)] * 2)
    >>> d, n = lift_directions([[0, 0, 0]], st)
    >>> np.round(np.abs(d[0]), 3).tolist(), n.tolist()
    ([0.0, 0.0, 1.0], [2])
    """
    if min_views < 2:
        raise ValueError(f"min_views={min_views}: a lift needs at least 2 views")
    p = np.ascontiguousarray(np.asarray(points, np.float64).reshape(-1, 3))
    fb = (np.full_like(p, np.nan) if fallback is None
          else np.ascontiguousarray(np.asarray(fallback, np.float64).reshape(-1, 3)))
    if len(fb) != len(p):
        raise ValueError(f"fallback has {len(fb)} directions for {len(p)} points")
    return _lift(p, fb, stack.R, stack.t, stack.K, stack.dist, stack.size, stack.mask,
                 stack.theta, stack.conf, stack.head_z, float(head_margin_m),
                 float(min_confidence), int(min_views))
