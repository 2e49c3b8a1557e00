"""Per-frame scores of grown strands against the GT strands (§5, issue 17 item 9).

Arrays in, scores out (no pipeline): a frame's strands ``(N, K, 3)`` with their ``valid``
counts against the GT strands ``(M, K', 3)`` of that frame and how many views see each GT
point. Both are resampled every ``spacing_m`` (1 mm, half the tightest threshold, as
:func:`dynhair.evaluate.geometry.precision_recall` asks) and scored with its point-and-tangent
test at 2 mm / 20°, 3 mm / 30° and 4 mm / 40°:

* **signed** (directed: the strand grows root → tip like the GT) and **unsigned** tangents;
* recall over **all** the GT hair, and over the hair **two views see** (``min_views``; the
  part the ribbons can reconstruct). Precision is always against all GT points.

Strands with fewer than 2 valid points (roots that did not grow) carry no geometry and are
left out of the points scored; :attr:`StrandScores.num_grown` counts the rest.

Examples
--------
>>> z = np.linspace(0, -0.1, 21)
>>> gt = np.stack([np.zeros(21), np.zeros(21), z], 1)[None]
>>> pred = gt[:, :11] + [0.0005, 0, 0]                      # the root half, 0.5 mm off
>>> sc = score_strands(pred, [11], gt, np.full((1, 21), 2))
>>> round(sc.at(0.003, signed=True).precision, 2), round(sc.at(0.003, signed=True).recall, 1)
(1.0, 0.5)
>>> round(score_strands(pred[:, ::-1], [11], gt).at(0.003, signed=True).precision, 2)
0.0
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import THRESHOLDS, PrecisionRecall, polyline_tangents, precision_recall_table

__all__ = ["StrandScores", "resample_polylines_every", "score_sequence", "score_strands"]


def resample_polylines_every(points, offsets, spacing_m: float):
    """Resample ragged polylines every ``spacing_m`` of arc length (ends kept).

    Parameters
    ----------
    points : (P, 3) float array
        Vertices, metres.
    offsets : (C+1,) int array
        CSR offsets; polylines of fewer than 2 points are dropped.
    spacing_m : float
        Spacing, metres.

    Returns
    -------
    points : (Q, 3) float64
        Samples: 0, spacing, 2·spacing, … along each polyline, and its last vertex.
    offsets : (C'+1,) int64
        CSR offsets of the kept polylines.
    vertex : (Q,) int64
        Index into ``points`` of the input vertex nearest (along the polyline) to each sample.

    Examples
    --------
    >>> p, o, v = resample_polylines_every(np.array([[0, 0, 0], [0, 0, 0.0025]]), [0, 2], 0.001)
    >>> p[:, 2].round(4).tolist(), v.tolist()
    ([0.0, 0.001, 0.002, 0.0025], [0, 0, 1, 1])
    """
    p = np.asarray(points, np.float64).reshape(-1, 3)
    o = np.asarray(offsets, np.int64)
    cnt = np.diff(o)
    keep = np.flatnonzero(cnt >= 2)
    if len(keep) == 0 or spacing_m <= 0:
        return np.zeros((0, 3)), np.zeros(1, np.int64), np.zeros(0, np.int64)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)          # across polylines too: unused
    cum = np.concatenate([[0.0], np.cumsum(seg)])            # global arc at every vertex
    start, end = o[keep], o[keep + 1] - 1
    length = cum[end] - cum[start]
    n = np.floor(length / spacing_m + 1e-9).astype(np.int64) + 1
    extra = length - (n - 1) * spacing_m > 1e-9 * (1 + length)        # add the last vertex
    total = n + extra
    sid = np.repeat(np.arange(len(keep)), total)
    first = np.concatenate([[0], np.cumsum(total)[:-1]])
    local = np.arange(total.sum()) - first[sid]
    arc = np.minimum(local * spacing_m, length[sid])
    garc = cum[start[sid]] + arc
    j = np.searchsorted(cum, garc, side="right") - 1
    j = np.clip(j, start[sid], end[sid] - 1)
    c0, c1 = cum[j], cum[j + 1]
    w = np.clip(np.where(c1 > c0, (garc - c0) / np.where(c1 > c0, c1 - c0, 1.0), 0.0), 0, 1)
    out = p[j] + w[:, None] * (p[j + 1] - p[j])
    vertex = j + (w >= 0.5)
    return out, np.concatenate([[0], np.cumsum(total)]).astype(np.int64), vertex


@dataclass(frozen=True)
class StrandScores:
    """One frame's scores at every threshold.

    Attributes
    ----------
    all_signed, all_unsigned : list of PrecisionRecall
        Recall over all GT points; tangents with / without their sign.
    seen_signed, seen_unsigned : list of PrecisionRecall
        Recall over the GT points ``min_views`` or more views see.
    num_strands : int
        Strands scored (N).
    num_grown : int
        Of them, strands with ≥ 2 valid points.
    seen_fraction : float
        Share of the (resampled) GT points that ``min_views`` views see.
    """

    all_signed: list
    all_unsigned: list
    seen_signed: list
    seen_unsigned: list
    num_strands: int
    num_grown: int
    seen_fraction: float

    def at(self, dist_m: float = 0.003, *, signed: bool = True, seen: bool = True
           ) -> PrecisionRecall:
        """The scores at the threshold whose distance is ``dist_m``."""
        table = {(True, True): self.seen_signed, (False, True): self.seen_unsigned,
                 (True, False): self.all_signed, (False, False): self.all_unsigned}
        for r in table[(bool(signed), bool(seen))]:
            if abs(r.dist_m - dist_m) < 1e-9:
                return r
        raise KeyError(f"no scores at {dist_m} m")

    def as_dict(self) -> dict:
        return {"all_signed": [r.as_dict() for r in self.all_signed],
                "all_unsigned": [r.as_dict() for r in self.all_unsigned],
                "seen_signed": [r.as_dict() for r in self.seen_signed],
                "seen_unsigned": [r.as_dict() for r in self.seen_unsigned],
                "num_strands": self.num_strands, "num_grown": self.num_grown,
                "seen_fraction": self.seen_fraction}


def score_strands(strands, valid, gt_strands, gt_seen_by=None, *, min_views: int = 2,
                  spacing_m: float = 0.001, thresholds=THRESHOLDS) -> StrandScores:
    """Precision / recall / F1 of one frame's strands against its GT strands.

    Parameters
    ----------
    strands : (N, K, 3) float array
        Reconstructed strands, world metres, root first.
    valid : (N,) int array
        Valid leading points of each.
    gt_strands : (M, K', 3) float array
        GT strands of the same frame, world metres, root first.
    gt_seen_by : (M, K') int array, optional
        Views seeing each GT point (or a bool "seen" mask); None: the "seen" scores equal the
        "all" ones.
    min_views : int
        Views that must see a GT point for the "seen" recall.
    spacing_m : float
        Resampling of both, metres.
    thresholds : sequence of (metres, degrees)
        The thresholds.

    Returns
    -------
    StrandScores

    References
    ----------
    Nam et al. 2019 (LPMVS) / HairGS point-and-tangent protocol; issue 17 item 9.
    """
    s = np.asarray(strands, np.float64)
    if s.ndim != 3 or s.shape[2] != 3:
        raise ValueError(f"strands must be (N, K, 3), got {s.shape}")
    v = np.clip(np.asarray(valid, np.int64).reshape(-1), 0, s.shape[1])
    if len(v) != len(s):
        raise ValueError(f"valid has {len(v)} entries for {len(s)} strands")
    g = np.asarray(gt_strands, np.float64)
    if g.ndim != 3 or g.shape[2] != 3:
        raise ValueError(f"gt_strands must be (M, K', 3), got {g.shape}")
    k = s.shape[1]
    mask = np.arange(k)[None] < v[:, None]
    pp, po, _ = resample_polylines_every(s[mask], np.concatenate([[0], np.cumsum(v)]),
                                         spacing_m)
    pt = polyline_tangents(pp, po)
    kg = g.shape[1]
    gp, go, gv = resample_polylines_every(g.reshape(-1, 3), np.arange(len(g) + 1) * kg,
                                          spacing_m)
    gtan = polyline_tangents(gp, go)
    if gt_seen_by is None:
        seen = np.ones(len(gp), bool)
    else:
        sb = np.asarray(gt_seen_by)
        if sb.shape != g.shape[:2]:
            raise ValueError(f"gt_seen_by {sb.shape} must be (M, K') = {g.shape[:2]}")
        sb = sb.reshape(-1)
        seen = (sb if sb.dtype == bool else sb >= min_views)[gv]
    tab = {}
    for signed in (True, False):
        tab[signed, False] = precision_recall_table(pp, pt, gp, gtan, signed=signed,
                                                    thresholds=thresholds)
        tab[signed, True] = precision_recall_table(pp, pt, gp, gtan, signed=signed,
                                                   gt_weight=seen, thresholds=thresholds)
    return StrandScores(tab[True, False], tab[False, False], tab[True, True], tab[False, True],
                        len(s), int((v >= 2).sum()), float(seen.mean()) if len(seen) else 0.0)


def score_sequence(strands, valid, gt_strands, gt_seen_by=None, **options
                   ) -> list[StrandScores]:
    """:func:`score_strands` for every frame of ``(T, N, K, 3)`` strands and ``(T, N)`` valid
    against ``(T, M, K', 3)`` GT (and ``(T, M, K')`` views seeing it, or None)."""
    t = len(strands)
    if len(valid) != t or len(gt_strands) != t:
        raise ValueError(f"strands, valid and gt_strands need the same T, got {t}, "
                         f"{len(valid)}, {len(gt_strands)}")
    return [score_strands(strands[i], valid[i], gt_strands[i],
                          None if gt_seen_by is None else gt_seen_by[i], **options)
            for i in range(t)]
