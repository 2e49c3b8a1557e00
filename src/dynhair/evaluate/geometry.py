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

import numba
import numpy as np

__all__ = [
    "THRESHOLDS",
    "PrecisionRecall",
    "match_oriented",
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


@numba.njit(cache=True, parallel=True)
def _match_kernel(q, qt, pts, tan, start, origin, cell, dims, d2s, coss, out
                  ):  # pragma: no cover - compiled
    nt = d2s.shape[0]
    maxd2 = d2s.max()
    for m in numba.prange(q.shape[0]):
        cx = int(np.floor((q[m, 0] - origin[0]) / cell))
        cy = int(np.floor((q[m, 1] - origin[1]) / cell))
        cz = int(np.floor((q[m, 2] - origin[2]) / cell))
        left = 2 * nt
        for ix in range(max(cx - 1, 0), min(cx + 2, dims[0])):
            for iy in range(max(cy - 1, 0), min(cy + 2, dims[1])):
                for iz in range(max(cz - 1, 0), min(cz + 2, dims[2])):
                    c = (ix * dims[1] + iy) * dims[2] + iz
                    for j in range(start[c], start[c + 1]):
                        dx = pts[j, 0] - q[m, 0]
                        dy = pts[j, 1] - q[m, 1]
                        dz = pts[j, 2] - q[m, 2]
                        d2 = dx * dx + dy * dy + dz * dz
                        if d2 > maxd2:
                            continue
                        dot = tan[j, 0] * qt[m, 0] + tan[j, 1] * qt[m, 1] + tan[j, 2] * qt[m, 2]
                        for k in range(nt):
                            if d2 <= d2s[k]:
                                if dot >= coss[k] and not out[m, k, 0]:
                                    out[m, k, 0] = True
                                    left -= 1
                                if abs(dot) >= coss[k] and not out[m, k, 1]:
                                    out[m, k, 1] = True
                                    left -= 1
                        if left == 0:
                            break
                    if left == 0:
                        break
                if left == 0:
                    break
            if left == 0:
                break


def match_oriented(query, query_tangents, points, tangents, thresholds=THRESHOLDS
                   ) -> np.ndarray:
    """For every query point: does a point lie within each threshold, tangent within its angle?

    The test of :func:`precision_recall` (which calls it), for all thresholds and both
    tangent conventions in one pass: a uniform grid of cells as large as
    the largest distance, searched in numba with an early exit once every test has matched.

    Parameters
    ----------
    query : (Q, 3) float array
        Points to test, metres.
    query_tangents : (Q, 3) float array
        Their unit tangents.
    points : (P, 3) float array
        Points matched against, metres.
    tangents : (P, 3) float array
        Their unit tangents.
    thresholds : sequence of (metres, degrees)
        The thresholds.

    Returns
    -------
    (Q, len(thresholds), 2) bool
        ``[..., 0]``: matched with signed tangents, ``[..., 1]``: up to sign.

    Examples
    --------
    >>> p = np.array([[0, 0, 0.0]]); t = np.array([[1.0, 0, 0]])
    >>> match_oriented(p + [0.0025, 0, 0], -t, p, t).tolist()
    [[[False, False], [False, True], [False, True]]]
    """
    q = np.asarray(query, np.float64).reshape(-1, 3)
    qt = np.asarray(query_tangents, np.float64).reshape(-1, 3)
    p = np.asarray(points, np.float64).reshape(-1, 3)
    t = np.asarray(tangents, np.float64).reshape(-1, 3)
    th = np.asarray(thresholds, np.float64).reshape(-1, 2)
    out = np.zeros((len(q), len(th), 2), bool)
    if len(q) == 0 or len(p) == 0:
        return out
    cell = float(th[:, 0].max())
    origin = p.min(0) - cell
    dims = (np.floor((p.max(0) - origin) / cell).astype(np.int64) + 2)
    ijk = np.floor((p - origin) / cell).astype(np.int64)
    cid = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    order = np.argsort(cid, kind="stable")
    start = np.searchsorted(cid[order], np.arange(int(np.prod(dims)) + 1)).astype(np.int64)
    _match_kernel(q, qt, np.ascontiguousarray(p[order]), np.ascontiguousarray(t[order]), start,
                  origin, cell, dims, th[:, 0] ** 2, np.cos(np.deg2rad(th[:, 1])), out)
    return out


def _match(src_p, src_t, dst_p, dst_t, dist_m, angle_deg, signed) -> np.ndarray:
    """For every src point: is there a dst point within dist_m whose tangent agrees?"""
    return match_oriented(src_p, src_t, dst_p, dst_t, ((dist_m, angle_deg),))[:, 0, 0 if signed else 1]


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
    prec_hit = _match(pp, pt, gp, gt, dist_m, angle_deg, signed)
    if gt_weight is not None:
        keep = np.asarray(gt_weight, bool).reshape(-1)
        gp, gt = gp[keep], gt[keep]
    rec_hit = _match(gp, gt, pp, pt, dist_m, angle_deg, signed)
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
