"""The camera model of :mod:`dynhair.capture.camera` as numba kernels, for code that projects
millions of points (the renderer, the visibility) or one point at a time inside a solver
(§4.2's Gauss–Newton).

The distortion, its Jacobian and the pixel mapping are *compiled from* the plain functions
of :mod:`dynhair.capture.camera` (:func:`~dynhair.capture.camera.distort_normalized`,
:func:`~dynhair.capture.camera.distortion_jacobian`,
:func:`~dynhair.capture.camera.normalized_to_pixel`), so there is one implementation of the
model and :meth:`Camera.project` gives the same pixels (tested on distorted cameras).

* :func:`project_points` — world points → pixels and depth, float32 out, with a sub-pixel
  offset (the renderer's jitter);
* :func:`pack_cameras` / :func:`project_packed` — cameras as rows of a float64 array, and
  one point's pixel and ``d(u, v)/d(X)`` in a numba kernel.

Examples
--------
>>> import numpy as np
>>> from dynhair.capture import Camera
>>> cam = Camera.look_at([0, -1, 0], [0, 0, 0], [0, 0, 1], 64, 48, 40.0, dist=[-0.1, 0, 0, 0, 0])
>>> X = np.array([[0.05, 0.0, 0.02]])
>>> uv, z = project_points(X.astype(np.float32), cam.R, cam.t, cam.K, cam.dist, 0.0, 0.0)
>>> bool(np.allclose(uv, cam.project(X)[0], atol=1e-4))
True
"""

from __future__ import annotations

import numba
import numpy as np
from numba import prange

from dynhair.capture.camera import distort_normalized, distortion_jacobian, normalized_to_pixel

__all__ = ["pack_cameras", "project_packed", "project_points"]

_distort = numba.njit(cache=True, inline="always")(distort_normalized)
_jacobian = numba.njit(cache=True, inline="always")(distortion_jacobian)
_to_pixel = numba.njit(cache=True, inline="always")(normalized_to_pixel)


@numba.njit(parallel=True, cache=True)
def project_points(points, R, t, K, dist, offset_u, offset_v):
    """World points → pixels, like ``Camera.project`` but in float32 and with a pixel offset.

    Parameters
    ----------
    points : (P, 3) float32, world metres.
    R : (3, 3) float64, world → camera rotation.
    t : (3,) float64, world → camera translation, metres.
    K : (3, 3) float64, intrinsics.
    dist : (5,) float64, ``k1, k2, p1, p2, k3``.
    offset_u : float, added to the pixel x (sub-pixel jitter).
    offset_v : float, added to the pixel y.

    Returns
    -------
    uv : (P, 2) float32 pixels.
    depth : (P,) float32 camera z in metres (≤ 0 behind).
    """
    n = points.shape[0]
    uv = np.empty((n, 2), np.float32)
    depth = np.empty(n, np.float32)
    k1, k2, p1, p2, k3 = dist[0], dist[1], dist[2], dist[3], dist[4]
    distorted = (k1 != 0) or (k2 != 0) or (p1 != 0) or (p2 != 0) or (k3 != 0)
    for i in prange(n):
        X, Y, Z = points[i, 0], points[i, 1], points[i, 2]
        xc = R[0, 0] * X + R[0, 1] * Y + R[0, 2] * Z + t[0]
        yc = R[1, 0] * X + R[1, 1] * Y + R[1, 2] * Z + t[1]
        zc = R[2, 0] * X + R[2, 1] * Y + R[2, 2] * Z + t[2]
        zs = zc if abs(zc) > 1e-12 else 1e-12
        x = xc / zs
        y = yc / zs
        if distorted:
            x, y = _distort(x, y, k1, k2, p1, p2, k3)
        u, v = _to_pixel(x, y, K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1])
        uv[i, 0] = u + offset_u
        uv[i, 1] = v + offset_v
        depth[i] = zc
    return uv, depth


def pack_cameras(cameras) -> np.ndarray:
    """Cameras → rows for the numba kernels.

    Parameters
    ----------
    cameras : sequence of V Cameras.

    Returns
    -------
    (V, 22) float64 rows ``[fx, fy, cx, cy, skew, R (9), t (3), k1, k2, p1, p2, k3]``.
    """
    rows = []
    for c in cameras:
        K = c.K
        rows.append(np.r_[K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1], c.R.ravel(), c.t, c.dist])
    return np.asarray(rows, np.float64).reshape(-1, 22)


@numba.njit(cache=True, nogil=True)
def project_packed(X, cam, v, out_uv, jac, want_jac):
    """Project one world point into view ``v`` of packed cameras, with its Jacobian.

    Parameters
    ----------
    X : (3,) float64, world metres.
    cam : (V, 22) float64, :func:`pack_cameras`.
    v : int, the view.
    out_uv : (2,) float64, receives the pixel.
    jac : (2, 3) float64, receives ``d(u, v) / d(X, Y, Z)`` (pixels per metre) when
        ``want_jac``.
    want_jac : bool.
    """
    c = cam[v]
    xc = c[5] * X[0] + c[6] * X[1] + c[7] * X[2] + c[14]
    yc = c[8] * X[0] + c[9] * X[1] + c[10] * X[2] + c[15]
    zc = c[11] * X[0] + c[12] * X[1] + c[13] * X[2] + c[16]
    if abs(zc) < 1e-12:
        zc = 1e-12
    x = xc / zc
    y = yc / zc
    k1, k2, p1, p2, k3 = c[17], c[18], c[19], c[20], c[21]
    xd, yd = _distort(x, y, k1, k2, p1, p2, k3)
    fx, fy, cx, cy, sk = c[0], c[1], c[2], c[3], c[4]
    out_uv[0], out_uv[1] = _to_pixel(xd, yd, fx, fy, cx, cy, sk)
    if not want_jac:
        return
    a00, a01, a11 = _jacobian(x, y, k1, k2, p1, p2, k3)
    # d(u, v) / d(x, y)
    b00 = fx * a00 + sk * a01
    b01 = fx * a01 + sk * a11
    b10 = fy * a01
    b11 = fy * a11
    # d(x, y) / d(xc, yc, zc) = [[1/z, 0, -x/z], [0, 1/z, -y/z]]
    iz = 1.0 / zc
    for col in range(3):
        dxc = c[5 + col]
        dyc = c[8 + col]
        dzc = c[11 + col]
        dx = (dxc - x * dzc) * iz
        dy = (dyc - y * dzc) * iz
        jac[0, col] = b00 * dx + b01 * dy
        jac[1, col] = b10 * dx + b11 * dy
