"""Ground-truth 2D hair motion and the scores of motion predictions against it (§4).

For a view and a frame ``t``, the *query points* are GT strand points visible in ``t`` and
(the same point) in every ``t + Δ``; a method predicts where each one is in ``t + Δ``
(motion paths through the point's pixel, or chained optical flow), and is scored by

* **point-to-curve error** — distance in pixels from the prediction to the GT projected
  polyline of the *same* strand at ``t + Δ``. This is immune to the barber-pole ambiguity
  (§4, Fig. 4): a strand sliding along itself looks the same in the image, so its tangential
  motion cannot be seen and no image method can recover it; only the motion normal to the
  strand is observable. The distance to the whole curve counts exactly that component, and it
  is the quantity §4.2 minimises (Eq. 3 matches a motion-path end point to the *closest*
  point of the warped strand, not to a given particle).
* **point-to-point error** — distance to the same GT point at ``t + Δ`` (for reference; it
  charges the unobservable tangential motion too);
* **coverage** — share of the query points that get a prediction (a motion path within the
  query radius that reaches ``t + Δ``; flow always predicts unless the point leaves the image).

Functions: :func:`project_strands`, :func:`gt_motion_2d`, :func:`point_to_curve_distance`,
:func:`score_predictions`, :func:`summarize_errors`. The whole-capture evaluation is
:func:`dynhair.evaluate.motion_eval.evaluate_motion`.

Examples
--------
>>> import numpy as np
>>> curve = np.array([[[0, 0], [10, 0], [10, 10]]], np.float32)        # one polyline, 3 vertices
>>> pts = np.array([[5, 3], [12, 5], [-3, -4]], np.float32)
>>> point_to_curve_distance(pts, curve, np.zeros(3, np.int64)).tolist()
[3.0, 2.0, 5.0]
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np


def project_strands(camera, strands) -> tuple[np.ndarray, np.ndarray]:
    """Project dense strands into a camera.

    Parameters
    ----------
    camera : :class:`dynhair.capture.Camera`.
    strands : (N, K, 3) float, world metres.

    Returns
    -------
    uv : (N, K, 2) float32 pixels; depth : (N, K) float32 camera z, metres (≤ 0 behind).
    """
    s = np.asarray(strands)
    if s.ndim != 3 or s.shape[2] != 3:
        raise ValueError(f"strands must be (N, K, 3) world metres, got {s.shape}")
    uv, z = camera.project(s.reshape(-1, 3))
    n, k = s.shape[:2]
    return uv.astype(np.float32).reshape(n, k, 2), z.astype(np.float32).reshape(n, k)


@dataclass(frozen=True)
class GroundTruthMotion:
    """GT 2D motion of the query points of one view, frame ``t``, offsets ``deltas``.

    Attributes
    ----------
    t : int, the query frame; deltas : tuple of D frame offsets.
    strand, point : (P,) int64, GT strand index and point index along it.
    uv : (P, 2) float32 pixels at ``t`` (where the methods are queried).
    target : (P, D, 2) float32 pixels, the same GT point at ``t + Δ``.
    curve_strand : (M,) int64, the distinct strands of the query points.
    curves : (D, M, K, 2) float32 pixels, each such strand's whole projected polyline at ``t + Δ``.
    curve_index : (P,) int64, row of ``curve_strand`` for each query point.
    """

    t: int
    deltas: tuple
    strand: np.ndarray
    point: np.ndarray
    uv: np.ndarray
    target: np.ndarray
    curve_strand: np.ndarray
    curves: np.ndarray
    curve_index: np.ndarray

    @property
    def num_points(self) -> int:
        return int(len(self.strand))


def gt_motion_2d(camera, window, visible, t: int = 0, deltas=(1, 2, 3),
                 max_points: int | None = None, seed: int = 0) -> GroundTruthMotion:
    """GT 2D motion of visible strand points from frame ``t`` to ``t + Δ``.

    Parameters
    ----------
    camera : Camera of the view.
    window : (1 + max Δ, N, K, 3) float, GT strands of frames ``t .. t + max Δ``, world metres
        (``window[0]`` is frame ``t``, ``window[Δ]`` frame ``t + Δ``).
    visible : (1 + max Δ, N, K) bool, GT visibility of those points in this view.
    t : int, frame number of ``window[0]`` (recorded in the result).
    deltas : positive frame offsets, each ≤ ``len(window) - 1``.
    max_points : keep at most this many query points (uniform random subset, seeded).
    seed : int, for the subset.

    Returns
    -------
    :class:`GroundTruthMotion`; query points are the points visible at ``t`` and at every
    ``t + Δ`` (a point hidden in a target frame has no observable motion to predict).
    """
    window = np.asarray(window)
    visible = np.asarray(visible, bool)
    deltas = tuple(int(d) for d in deltas)
    if window.ndim != 4 or window.shape[3] != 3:
        raise ValueError(f"window must be (1 + max delta, N, K, 3), got {window.shape}")
    if visible.shape != window.shape[:3]:
        raise ValueError(f"visible must be {window.shape[:3]} like window, got {visible.shape}")
    if not deltas or min(deltas) < 1 or max(deltas) >= len(window):
        raise ValueError(f"deltas {deltas} must be ≥ 1 and < len(window) = {len(window)}")
    keep = visible[0].copy()
    for d in deltas:
        keep &= visible[d]
    strand, point = np.nonzero(keep)
    if max_points is not None and len(strand) > max_points:
        pick = np.sort(np.random.default_rng(seed).choice(len(strand), max_points, replace=False))
        strand, point = strand[pick], point[pick]
    curve_strand, curve_index = np.unique(strand, return_inverse=True)
    uv0, _ = project_strands(camera, window[0, curve_strand])
    curves = np.stack([project_strands(camera, window[d, curve_strand])[0] for d in deltas]) \
        if len(curve_strand) else np.zeros((len(deltas), 0, window.shape[2], 2), np.float32)
    uv = uv0[curve_index, point] if len(strand) else np.zeros((0, 2), np.float32)
    target = curves[:, curve_index, point].transpose(1, 0, 2) if len(strand) \
        else np.zeros((0, len(deltas), 2), np.float32)
    return GroundTruthMotion(int(t), deltas, strand.astype(np.int64), point.astype(np.int64),
                             np.ascontiguousarray(uv, np.float32),
                             np.ascontiguousarray(target, np.float32),
                             curve_strand.astype(np.int64), np.ascontiguousarray(curves),
                             curve_index.astype(np.int64))


def point_to_curve_distance(points, curves, curve_index) -> np.ndarray:
    """Distance from each point to its own polyline.

    Parameters
    ----------
    points : (P, 2) float pixels (NaN rows give NaN).
    curves : (M, K, 2) float pixels, M polylines of K vertices (segments with a NaN vertex
        are skipped).
    curve_index : (P,) int, the polyline of each point.

    Returns
    -------
    (P,) float32 pixels (NaN where the point is NaN or its curve has no valid segment).
    """
    pts = np.asarray(points, np.float32)
    cur = np.asarray(curves, np.float32)
    idx = np.asarray(curve_index, np.int64)
    if pts.ndim != 2 or pts.shape[1] != 2 or cur.ndim != 3 or cur.shape[2] != 2:
        raise ValueError(f"points must be (P, 2) and curves (M, K, 2), got {pts.shape}, {cur.shape}")
    if idx.shape != (len(pts),):
        raise ValueError(f"curve_index must be ({len(pts)},), got {idx.shape}")
    if len(idx) and (idx.min() < 0 or idx.max() >= len(cur)):
        raise ValueError(f"curve_index out of range for {len(cur)} curves")
    return _point_to_curve(np.ascontiguousarray(pts), np.ascontiguousarray(cur), idx)


@numba.njit(parallel=True, cache=True)
def _point_to_curve(pts, curves, idx):
    out = np.full(pts.shape[0], np.nan, np.float32)
    k = curves.shape[1]
    for i in numba.prange(pts.shape[0]):
        px, py = pts[i, 0], pts[i, 1]
        if not (np.isfinite(px) and np.isfinite(py)):
            continue
        c = idx[i]
        best = np.inf
        for j in range(max(k - 1, 1)):
            ax, ay = curves[c, j, 0], curves[c, j, 1]
            jb = min(j + 1, k - 1)  # a 1-vertex curve is a point
            bx, by = curves[c, jb, 0], curves[c, jb, 1]
            if not (np.isfinite(ax) and np.isfinite(ay) and np.isfinite(bx) and np.isfinite(by)):
                continue
            ex, ey = bx - ax, by - ay
            ll = ex * ex + ey * ey
            a = 0.0 if ll <= 0 else min(max(((px - ax) * ex + (py - ay) * ey) / ll, 0.0), 1.0)
            dx, dy = px - (ax + a * ex), py - (ay + a * ey)
            d2 = dx * dx + dy * dy
            if d2 < best:
                best = d2
        if best < np.inf:
            out[i] = np.sqrt(best)
    return out


def score_predictions(predicted, gt: GroundTruthMotion) -> dict:
    """Point-to-curve and point-to-point errors of predictions for one GT motion.

    Parameters
    ----------
    predicted : (P, D, 2) float pixels, the predicted position of each query point at
        ``t + deltas[d]``; NaN = no prediction (not covered).
    gt : GroundTruthMotion with the same P and D.

    Returns
    -------
    ``{"curve": (P, D) float32, "point": (P, D) float32}`` pixels, NaN where not predicted.
    """
    pred = np.asarray(predicted, np.float32)
    p, d = gt.num_points, len(gt.deltas)
    if pred.shape != (p, d, 2):
        raise ValueError(f"predictions must be (P, D, 2) = ({p}, {d}, 2), got {pred.shape}")
    curve = np.empty((p, d), np.float32)
    for i in range(d):
        curve[:, i] = point_to_curve_distance(pred[:, i], gt.curves[i], gt.curve_index)
    point = np.linalg.norm(pred - gt.target, axis=2).astype(np.float32)
    return {"curve": curve, "point": point}


def summarize_errors(err) -> dict:
    """Median, 90th percentile, mean and count of the finite values of ``err`` (pixels)."""
    x = np.asarray(err, np.float64).ravel()
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"median": float("nan"), "p90": float("nan"), "mean": float("nan"), "n": 0}
    return {"median": float(np.median(x)), "p90": float(np.percentile(x, 90)),
            "mean": float(x.mean()), "n": int(x.size)}
