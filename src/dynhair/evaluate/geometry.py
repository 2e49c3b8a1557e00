"""Point-and-tangent precision / recall of reconstructed hair against ground-truth strands.

The protocol of HairGS and LPMVS (Nam et al. 2019): a reconstructed point *matches* if a GT
point lies within ``dist_m`` of it and the two tangents differ by at most ``angle_deg``;
precision is the share of reconstructed points that match, recall the share of GT points that
some reconstructed point matches (the same test, the other way round). Tangents are compared
sign-agnostic for undirected geometry (``signed=False``) and with their sign for directed
ribbons and strands (``signed=True``: is the direction of growth right?).

Used for the §3 ribbons and the §5 strands alike, so both are scored the same way.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial import cKDTree

__all__ = [
    "THRESHOLDS",
    "PrecisionRecall",
    "polyline_tangents",
    "precision_recall",
    "precision_recall_table",
]

#: (distance in metres, angle in degrees) pairs every report scores at.
THRESHOLDS = ((0.002, 20.0), (0.003, 30.0), (0.004, 40.0))


@dataclass(frozen=True)
class PrecisionRecall:
    """Scores at one threshold; ``f1`` is the harmonic mean (0 where both are 0)."""

    dist_m: float
    angle_deg: float
    precision: float
    recall: float
    f1: float
    num_pred: int
    num_gt: int

    def as_dict(self) -> dict:
        return asdict(self)


def polyline_tangents(points, offsets) -> np.ndarray:
    """Unit tangents of ragged polylines, central differences inside, one-sided at the ends.

    Parameters
    ----------
    points : (P, 3) float array
        Polyline vertices, metres.
    offsets : (C+1,) int array
        Polyline ``c`` is ``points[offsets[c]:offsets[c+1]]``, ordered (root → tip where the
        order means something).

    Returns
    -------
    (P, 3) float32
        Unit tangent at every vertex, pointing along the polyline's order; zero for a polyline
        of one point.

    Examples
    --------
    >>> t = polyline_tangents(np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0.]]), np.array([0, 3]))
    >>> t.round(3).tolist()
    [[1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    o = np.asarray(offsets, dtype=np.int64)
    n = len(p)
    if n == 0:
        return np.zeros((0, 3), np.float32)
    start = np.zeros(n, bool)
    end = np.zeros(n, bool)
    nonempty = o[1:] > o[:-1]
    start[o[:-1][nonempty]] = True
    end[o[1:][nonempty] - 1] = True
    idx = np.arange(n)
    nxt = np.where(end, idx, idx + 1)
    prv = np.where(start, idx, idx - 1)
    d = p[np.minimum(nxt, n - 1)] - p[np.maximum(prv, 0)]
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    return np.divide(d, norm, out=np.zeros_like(d), where=norm > 0).astype(np.float32)


def _match(src_p, src_t, dst_p, dst_t, dist_m, cos_min, signed, tree) -> np.ndarray:
    """For every src point: is there a dst point within dist_m whose tangent agrees?"""
    hit = np.zeros(len(src_p), bool)
    if len(src_p) == 0 or len(dst_p) == 0:
        return hit
    neighbours = tree.query_ball_point(src_p, dist_m, workers=-1)
    counts = np.fromiter((len(x) for x in neighbours), np.int64, len(neighbours))
    if counts.sum() == 0:
        return hit
    rows = np.repeat(np.arange(len(src_p)), counts)
    cols = np.concatenate([np.asarray(x, np.int64) for x in neighbours if x])
    dots = np.einsum("ij,ij->i", src_t[rows], dst_t[cols])
    ok = (dots if signed else np.abs(dots)) >= cos_min
    hit[rows[ok]] = True
    return hit


def precision_recall(pred_points, pred_tangents, gt_points, gt_tangents, *,
                     dist_m: float = 0.003, angle_deg: float = 30.0, signed: bool = False,
                     gt_weight=None) -> PrecisionRecall:
    """Precision, recall and F1 of oriented points against oriented GT points.

    Parameters
    ----------
    pred_points : (P, 3) float array
        Reconstructed points, world metres.
    pred_tangents : (P, 3) float array
        Their unit tangents.
    gt_points : (G, 3) float array
        Ground-truth strand points, world metres (sample the GT densely: at most about half
        ``dist_m`` apart, or recall is underestimated).
    gt_tangents : (G, 3) float array
        Their unit tangents, root → tip.
    dist_m : float
        Distance threshold, metres.
    angle_deg : float
        Angle threshold between tangents, degrees.
    signed : bool
        Compare tangents with their sign (directed geometry) instead of up to sign.
    gt_weight : (G,) bool array, optional
        Score recall only over these GT points (e.g. those two or more views see);
        precision is always against all GT points.

    Returns
    -------
    PrecisionRecall

    Examples
    --------
    >>> gt = np.stack([np.linspace(0, 0.1, 101), np.zeros(101), np.zeros(101)], 1)
    >>> tg = np.tile([1.0, 0, 0], (101, 1))
    >>> r = precision_recall(gt[:50] + [0, 0.001, 0], tg[:50], gt, tg)
    >>> round(r.precision, 2), round(r.recall, 2)
    (1.0, 0.51)
    >>> precision_recall(gt, -tg, gt, tg, signed=True).precision
    0.0
    """
    pp = np.asarray(pred_points, np.float64).reshape(-1, 3)
    pt = np.asarray(pred_tangents, np.float64).reshape(-1, 3)
    gp = np.asarray(gt_points, np.float64).reshape(-1, 3)
    gt = np.asarray(gt_tangents, np.float64).reshape(-1, 3)
    if len(pp) != len(pt) or len(gp) != len(gt):
        raise ValueError("points and tangents must have the same length "
                         f"(pred {len(pp)} vs {len(pt)}, gt {len(gp)} vs {len(gt)})")
    cos_min = float(np.cos(np.deg2rad(angle_deg)))
    gt_tree = cKDTree(gp) if len(gp) else None
    prec_hit = _match(pp, pt, gp, gt, dist_m, cos_min, signed, gt_tree)
    if gt_weight is not None:
        keep = np.asarray(gt_weight, bool).reshape(-1)
        gp, gt = gp[keep], gt[keep]
    pred_tree = cKDTree(pp) if len(pp) else None
    rec_hit = _match(gp, gt, pp, pt, dist_m, cos_min, signed, pred_tree)
    precision = float(prec_hit.mean()) if len(pp) else 0.0
    recall = float(rec_hit.mean()) if len(gp) else 0.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0
    return PrecisionRecall(dist_m, angle_deg, precision, recall, f1, len(pp), len(gp))


def precision_recall_table(pred_points, pred_tangents, gt_points, gt_tangents, *,
                           signed: bool = False, gt_weight=None,
                           thresholds=THRESHOLDS) -> list[PrecisionRecall]:
    """:func:`precision_recall` at each (metres, degrees) pair of ``thresholds``."""
    return [precision_recall(pred_points, pred_tangents, gt_points, gt_tangents, dist_m=d,
                             angle_deg=a, signed=signed, gt_weight=gt_weight)
            for d, a in thresholds]
