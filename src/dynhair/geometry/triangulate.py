"""Triangulation of points seen in several calibrated views (the one camera model's rays).

General multi-view geometry, used by the flow baseline of the §4.2 evaluation and open to
the §3 reconstruction: it lives below the algorithms and the evaluation.
"""

from __future__ import annotations

import numpy as np

__all__ = ["triangulate_points"]


def triangulate_points(cameras, uv, valid) -> tuple[np.ndarray, np.ndarray]:
    """Linear least-squares triangulation of P points from V views: the point nearest to
    the rays of the views that see it.

    Parameters
    ----------
    cameras : V Cameras (distortion is removed from the pixels first).
    uv : (V, P, 2) float pixels.
    valid : (V, P) bool, which views see each point (non-finite pixels are skipped too).

    Returns
    -------
    points : (P, 3) float64 world metres (NaN where < 2 valid views).
    ok : (P,) bool, triangulated from 2 or more views.

    Examples
    --------
    >>> import numpy as np
    >>> from dynhair.capture import Camera
    >>> cams = [Camera.look_at([x, -1.0, 0], [0, 0, 0], [0, 0, 1], 64, 48, 40.0) for x in (-0.3, 0.3)]
    >>> X = np.array([[0.01, 0.02, -0.03]])
    >>> uv = np.stack([c.project(X)[0] for c in cams])
    >>> P, ok = triangulate_points(cams, uv, np.ones((2, 1), bool))
    >>> bool(ok[0]), bool(np.allclose(P, X))
    (True, True)
    """
    V, P = uv.shape[:2]
    A = np.zeros((P, 3, 3))
    b = np.zeros((P, 3))
    n = np.zeros(P, np.int64)
    for v, cam in enumerate(cameras):
        m = valid[v] & np.all(np.isfinite(uv[v]), axis=1)
        if not m.any():
            continue
        xn = cam.pixel_to_normalized(uv[v][m])
        # ray direction in world; a point X on the ray satisfies (I - d dᵀ)(X - C) = 0
        d = np.concatenate([xn, np.ones((len(xn), 1))], 1) @ cam.R
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        proj = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
        A[m] += proj
        b[m] += proj @ cam.center
        n[m] += 1
    ok = n >= 2
    out = np.full((P, 3), np.nan)
    if ok.any():
        out[ok] = np.linalg.solve(A[ok], b[ok][..., None])[..., 0]
    return out, ok
