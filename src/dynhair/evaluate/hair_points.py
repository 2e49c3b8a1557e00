"""Scores of §3's oriented hair points (line stereo, before linking) against GT strands.

Precision (against every GT point) and recall (of the GT points that two or more views see,
and of all GT points) at the HairGS thresholds of :data:`dynhair.evaluate.geometry.THRESHOLDS`,
tangents unsigned. The GT strands are resampled to at most ``step_m`` between points (recall
needs GT denser than half the distance threshold); each resampled point takes the visibility
of its nearer original vertex. Without GT visibility (captures rendered elsewhere) it is
computed from the geometry with :func:`dynhair.geometry.visibility.strand_visibility`.
"""

from __future__ import annotations

import numpy as np

from .geometry import THRESHOLDS, precision_recall

__all__ = ["densify_strands", "score_hair_points"]


def densify_strands(strands, step_m: float = 0.001):
    """Resample strands so consecutive points are at most ``step_m`` apart.

    Parameters
    ----------
    strands : (N, K, 3) float, world metres.
    step_m : float, metres.

    Returns
    -------
    points : (M, 3) float32; tangents : (M, 3) float32 unit, root → tip;
    source : (M,) int64 flat index ``n * K + k`` of the nearer original vertex.

    Examples
    --------
    >>> s = np.array([[[0, 0, 0], [0.003, 0, 0]]], float)
    >>> p, t, src = densify_strands(s, 0.001)
    >>> len(p), src.tolist()
    (4, [0, 0, 1, 1])
    """
    s = np.asarray(strands, np.float64)
    if s.ndim != 3 or s.shape[2] != 3 or s.shape[1] < 2:
        raise ValueError(f"strands must be (N, K >= 2, 3) world metres, got {s.shape}")
    if step_m <= 0:
        raise ValueError(f"step_m must be > 0 metres, got {step_m}")
    n, k = s.shape[:2]
    seg = s[:, 1:] - s[:, :-1]                                   # (N, K-1, 3)
    length = np.linalg.norm(seg, axis=2)
    sub = np.maximum(np.ceil(length / step_m - 1e-6).astype(np.int64), 1).reshape(-1)
    seg_id = np.repeat(np.arange(n * (k - 1)), sub)
    start = np.cumsum(sub) - sub
    frac = (np.arange(len(seg_id)) - start[seg_id]) / sub[seg_id]
    si, sk = np.divmod(seg_id, k - 1)
    pts = s[si, sk] + frac[:, None] * seg[si, sk]
    tang = seg[si, sk] / np.maximum(length[si, sk], 1e-12)[:, None]
    # the strands' last vertices
    last = s[:, -1]
    pts = np.concatenate([pts, last])
    tang = np.concatenate([tang, seg[:, -1] / np.maximum(length[:, -1:], 1e-12)])
    src = np.concatenate([si * k + sk + (frac >= 0.5), np.arange(n) * k + k - 1])
    return pts.astype(np.float32), tang.astype(np.float32), src


def score_hair_points(points, tangents, gt_strands, visibility=None, step_m: float = 0.001,
                      thresholds=THRESHOLDS, min_views: int = 2, recall_all: bool = True) -> dict:
    """Precision / recall of oriented points against one frame's GT strands.

    Parameters
    ----------
    points : (P, 3) float, world metres; tangents : (P, 3) float unit (sign ignored).
    gt_strands : (N, K, 3) float, world metres.
    visibility : None or (V, N, K) bool, which GT vertices each view sees.
    step_m : float, GT resampling step, metres.
    thresholds : sequence of (metres, degrees).
    min_views : int, "seen" GT points are those at least this many views see.
    recall_all : bool, also score recall over every GT point (False: one pass fewer, and
        ``recall_all`` is NaN where visibility is given).

    Returns
    -------
    dict: ``{"num_points", "num_gt", "seen_share", "<mm>mm_<deg>deg": {"precision",
    "recall_seen", "recall_all", "f1_seen"}}`` (recall_seen is recall_all without visibility).
    """
    gp, gt_t, src = densify_strands(gt_strands, step_m)
    seen = None
    if visibility is not None:
        vis = np.asarray(visibility, bool)
        if vis.shape[1:] != np.shape(gt_strands)[:2]:
            raise ValueError(f"visibility {vis.shape} must be (V, N, K) for strands "
                             f"{np.shape(gt_strands)}")
        seen = vis.reshape(len(vis), -1).sum(0)[src] >= min_views
    out = {"num_points": int(len(points)), "num_gt": int(len(gp)),
           "seen_share": float(seen.mean()) if seen is not None else 1.0}
    for d, a in thresholds:
        if seen is None or recall_all:
            r_all = precision_recall(points, tangents, gp, gt_t, dist_m=d, angle_deg=a)
        r_seen = (precision_recall(points, tangents, gp, gt_t, dist_m=d, angle_deg=a,
                                   gt_weight=seen) if seen is not None else r_all)
        if seen is not None and not recall_all:
            r_all = r_seen.__class__(**{**r_seen.as_dict(), "recall": float("nan")})
        f1 = (2 * r_all.precision * r_seen.recall / (r_all.precision + r_seen.recall)
              if r_all.precision + r_seen.recall > 0 else 0.0)
        out[f"{round(d * 1000)}mm_{round(a)}deg"] = {
            "precision": round(r_all.precision, 4), "recall_seen": round(r_seen.recall, 4),
            "recall_all": round(r_all.recall, 4), "f1_seen": round(f1, 4)}
    return out
