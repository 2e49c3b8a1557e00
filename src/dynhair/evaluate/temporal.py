"""Temporal quality of dynamic strands against ground truth: jitter, identity, motion.

All functions take dense arrays ``(T, N, K, 3)`` world metres (NaN where a strand does not
exist in a frame); reconstructed and GT strands need not have the same N or K.

* :func:`jitter` — mean ‖x(t+1) − 2x(t) + x(t−1)‖ per strand point (the mean second
  temporal difference), and :func:`jitter_ratio` the reconstruction's over GT's. Points are
  compared by index, so strands should be evenly resampled (the §5 output is).
* :func:`identity_share` — match each strand to a GT strand at the first frame; then, over
  time, its distance to that same GT strand against its distance to whichever GT strand is
  nearest in that frame; a strand keeps its identity when the first is within ``factor`` ×
  (1.5) the second on average.
* :func:`motion_error` — the frame-to-frame motion of the reconstructed strand points
  against the GT motion of the GT point nearest each of them, as a share of no motion
  (the figure of issue 5, :mod:`dynhair.evaluate.prediction`, for a whole sequence).

The distance between a strand and a GT strand is the mean, over the strand's points, of the
distance to the GT polyline resampled every ``gt_spacing`` (1 mm) — one-sided, so a trimmed
strand is not penalised for the GT's missing tip.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from scipy.spatial import cKDTree

from ..strands import resample_polylines

__all__ = ["jitter", "jitter_ratio", "identity_share", "motion_error", "IdentityResult",
           "evaluate_sequence",
           "strand_distances"]


def _dense(a, what: str) -> np.ndarray:
    x = np.asarray(a, np.float64)
    if x.ndim != 4 or x.shape[3] != 3:
        raise ValueError(f"{what} must be (T, N, K, 3) world metres, got shape {x.shape}")
    return x


def jitter(strands) -> float:
    """Mean second temporal difference ‖x(t+1) − 2x(t) + x(t−1)‖ per strand point, metres.

    Parameters
    ----------
    strands : (T, N, K, 3) float, metres; NaN points are skipped. T ≥ 3.

    Returns
    -------
    float, metres (NaN if no point exists in three consecutive frames).

    Examples
    --------
    >>> x = np.zeros((4, 1, 2, 3)); x[:, :, :, 0] = np.arange(4)[:, None, None] * 0.01
    >>> round(jitter(x), 12)           # uniform motion: no jitter
    0.0
    >>> x[2, ..., 1] += 0.001; round(jitter(x), 6)       # second differences 1 and 2 mm
    0.0015
    """
    x = _dense(strands, "strands")
    if len(x) < 3:
        raise ValueError(f"jitter needs T >= 3 frames, got {len(x)}")
    acc = np.linalg.norm(x[2:] - 2 * x[1:-1] + x[:-2], axis=-1)
    ok = np.isfinite(acc)
    return float(acc[ok].mean()) if ok.any() else float("nan")


def jitter_ratio(strands, gt) -> float:
    """:func:`jitter` of ``strands`` over that of ``gt`` (1: as smooth as the real hair)."""
    return jitter(strands) / jitter(gt)


def _gt_dense_points(gt_frame, spacing: float):
    """GT strands of one frame resampled every ~``spacing`` → (points (G, 3), strand (G,))."""
    g = np.asarray(gt_frame, np.float64)
    n, k = g.shape[:2]
    length = np.nanmax(np.linalg.norm(np.diff(g, axis=1), axis=2).sum(1)) if n else 0.0
    kk = int(max(k, min(400, np.ceil(length / spacing) + 1)))
    dense = resample_polylines(g.reshape(-1, 3), np.arange(n + 1) * k, kk)
    return dense.reshape(-1, 3).astype(np.float64), np.repeat(np.arange(n), kk), kk


def strand_distances(strands, gt_frame, gt_ids=None, gt_spacing: float = 0.001,
                     candidates: int = 8):
    """Distances of each strand to GT strands in one frame.

    Parameters
    ----------
    strands : (N, K, 3) float, metres (strands with NaN are skipped: distance NaN).
    gt_frame : (M, K', 3) float, metres, the GT strands of the same frame.
    gt_ids : (N,) int or None; given, also the distance of strand i to GT strand
        ``gt_ids[i]``.
    gt_spacing : metres, GT resampling step.
    candidates : nearest GT points per strand point whose strands are tried as "nearest".

    Returns
    -------
    nearest : (N,) float64, distance to the nearest GT strand (among the candidates), m.
    nearest_id : (N,) int64, that GT strand (−1 for skipped strands).
    tracked : (N,) float64, distance to ``gt_ids`` (only with ``gt_ids``; else None).
    """
    s = np.asarray(strands, np.float64)
    n, k = s.shape[:2]
    ok = np.isfinite(s).all(axis=(1, 2))
    pts, owner, kk = _gt_dense_points(gt_frame, gt_spacing)
    tree = cKDTree(pts)
    nearest = np.full(n, np.nan)
    nearest_id = np.full(n, -1, np.int64)
    tracked = None if gt_ids is None else np.full(n, np.nan)
    idx = np.flatnonzero(ok)
    if len(idx) == 0:
        return nearest, nearest_id, tracked
    q = s[idx].reshape(-1, 3)
    _, nn = tree.query(q, k=min(candidates, len(pts)))
    nn = nn.reshape(len(idx), -1)
    cand = np.unique(np.stack([np.repeat(np.arange(len(idx)), nn.shape[1]),
                               owner[nn.ravel()]], 1), axis=0)        # (pairs, 2)
    if gt_ids is not None:
        own = np.stack([np.arange(len(idx)), np.asarray(gt_ids)[idx]], 1)
        cand = np.unique(np.concatenate([cand, own]), axis=0)
    gt3 = pts.reshape(-1, kk, 3)
    dist = _pair_distances(s[idx], gt3, cand[:, 0].copy(), cand[:, 1].copy())
    order = np.lexsort((dist, cand[:, 0]))
    first = np.r_[True, np.diff(cand[order, 0]) != 0]
    best = order[first]
    nearest[idx[cand[best, 0]]] = dist[best]
    nearest_id[idx[cand[best, 0]]] = cand[best, 1]
    if gt_ids is not None:
        mine = cand[:, 1] == np.asarray(gt_ids)[idx[cand[:, 0]]]
        tracked[idx[cand[mine, 0]]] = dist[mine]
    return nearest, nearest_id, tracked


@numba.njit(cache=True, parallel=True)
def _pair_distances(strands, gt, a, b):
    """For each pair p: mean over the K points of strand a[p] of the distance to the
    nearest point of GT polyline b[p] ((N, K, 3), (M, K', 3), (P,), (P,) → (P,))."""
    out = np.empty(len(a))
    K, G = strands.shape[1], gt.shape[1]
    for p in numba.prange(len(a)):
        total = 0.0
        for i in range(K):
            x, y, z = strands[a[p], i, 0], strands[a[p], i, 1], strands[a[p], i, 2]
            best = np.inf
            for j in range(G):
                dx = x - gt[b[p], j, 0]
                dy = y - gt[b[p], j, 1]
                dz = z - gt[b[p], j, 2]
                d = dx * dx + dy * dy + dz * dz
                if d < best:
                    best = d
            total += np.sqrt(best)
        out[p] = total / K
    return out


@dataclass(frozen=True)
class IdentityResult:
    """Identity persistence.

    Attributes
    ----------
    share : float, strands whose mean tracked error ≤ factor × mean nearest error.
    tracked_mm, nearest_mm : float, mean distances over strands and frames, millimetres.
    matched : (N,) int64, the GT strand each strand was matched to at the first frame.
    kept : (N,) bool, per strand.
    """

    share: float
    tracked_mm: float
    nearest_mm: float
    matched: np.ndarray
    kept: np.ndarray


def identity_share(strands, gt, factor: float = 1.5, gt_spacing: float = 0.001,
                   frames=None) -> IdentityResult:
    """Share of strands that stay the same hair (tracked error within ``factor`` × nearest).

    Parameters
    ----------
    strands : (T, N, K, 3) float, metres, strand i the same id in every frame.
    gt : (T, M, K', 3) float, metres, GT strands (same frames).
    factor : float, tolerance on the ratio (1.5).
    gt_spacing : metres, GT resampling step for the distances.
    frames : sequence of int or None, frames scored (default all); the match is made at
        the first of them.

    Returns
    -------
    IdentityResult (strands that exist in no scored frame count as not kept).
    """
    x = _dense(strands, "strands")
    g = _dense(gt, "GT strands")
    if len(x) != len(g):
        raise ValueError(f"strands have {len(x)} frames, GT {len(g)}: give the same frames")
    frames = list(range(len(x))) if frames is None else [int(f) for f in frames]
    N = x.shape[1]
    _, matched, _ = strand_distances(x[frames[0]], g[frames[0]], gt_spacing=gt_spacing)
    tr_sum, nn_sum, cnt = np.zeros(N), np.zeros(N), np.zeros(N)
    for t in frames:
        ids = np.where(matched >= 0, matched, 0)
        near, _, tracked = strand_distances(x[t], g[t], ids, gt_spacing)
        ok = np.isfinite(near) & np.isfinite(tracked) & (matched >= 0)
        tr_sum[ok] += tracked[ok]
        nn_sum[ok] += near[ok]
        cnt[ok] += 1
    has = cnt > 0
    kept = has & (tr_sum <= factor * nn_sum + 1e-12)
    return IdentityResult(float(kept.mean()) if N else float("nan"),
                          1000 * float(tr_sum[has].sum() / cnt[has].sum()) if has.any() else np.nan,
                          1000 * float(nn_sum[has].sum() / cnt[has].sum()) if has.any() else np.nan,
                          matched, kept)


def motion_error(strands, gt, frames=None, max_distance: float = 0.005) -> dict:
    """Frame-to-frame motion of the strands against GT motion, and against no motion.

    For each strand point x(t) (existing at t and t + 1) the GT point nearest to it at t
    (within ``max_distance``) gives the true motion g(t + 1) − g(t); the error is
    ‖(x(t + 1) − x(t)) − (g(t + 1) − g(t))‖, and no motion's ‖g(t + 1) − g(t)‖.

    Parameters
    ----------
    strands : (T, N, K, 3) float, metres.
    gt : (T, M, K', 3) float, metres.
    frames : sequence of int or None, the frames t (t + 1 must exist; default all).
    max_distance : metres, points farther than this from every GT point are not scored.

    Returns
    -------
    dict: ``error_mm`` and ``no_motion_mm`` (means), ``share`` (error / no motion: the
    figure to compare with issue 5's ≤ 40 %), ``scored`` (share of points scored).

    Examples
    --------
    >>> g = np.zeros((2, 1, 3, 3)); g[1] += 0.01
    >>> motion_error(g, g)["share"]
    0.0
    """
    x = _dense(strands, "strands")
    g = _dense(gt, "GT strands")
    frames = range(len(x) - 1) if frames is None else [int(f) for f in frames]
    err, zero, scored, total = [], [], 0, 0
    for t in frames:
        a, b = x[t].reshape(-1, 3), x[t + 1].reshape(-1, 3)
        ok = np.isfinite(a).all(1) & np.isfinite(b).all(1)
        total += int(np.isfinite(a).all(1).sum())
        ga, gb = g[t].reshape(-1, 3), g[t + 1].reshape(-1, 3)
        gok = np.isfinite(ga).all(1) & np.isfinite(gb).all(1)
        tree = cKDTree(ga[gok])
        d, j = tree.query(a[ok], distance_upper_bound=max_distance)
        hit = np.isfinite(d)
        gi = np.flatnonzero(gok)[j[hit]]
        true = gb[gi] - ga[gi]
        mine = (b[ok] - a[ok])[hit]
        err.append(np.linalg.norm(mine - true, axis=1))
        zero.append(np.linalg.norm(true, axis=1))
        scored += int(hit.sum())
    e = np.concatenate(err) if err else np.zeros(0)
    z = np.concatenate(zero) if zero else np.zeros(0)
    if len(e) == 0:
        return {"error_mm": np.nan, "no_motion_mm": np.nan, "share": np.nan, "scored": 0.0}
    return {"error_mm": 1000 * float(e.mean()), "no_motion_mm": 1000 * float(z.mean()),
            "share": float(e.mean() / z.mean()) if z.mean() > 0 else np.nan,
            "scored": scored / max(total, 1)}


def evaluate_sequence(capture, strand_sets, frames=None, dist_m: float = 0.003) -> dict:
    """Score §5 outputs against the capture's GT, e.g. the final result and the per-frame
    baseline side by side.

    Parameters
    ----------
    capture : Capture with ground truth, or its folder.
    strand_sets : dict of name → :class:`dynhair.strands.DynamicStrands` (or anything with
        ``positions (T, N, K, 3)`` and ``valid (T, N)``), e.g. what
        :func:`dynhair.stages.spacetime.read_strands` returns for a run.
    frames : frames scored for F1 (default all), counted from the sets' first frame
        (their ``attrs["first_frame"]``, a run over part of the capture).
    dist_m : the F1 threshold reported as ``f1`` (with its angle from
        :data:`dynhair.evaluate.geometry.THRESHOLDS`; 3 mm ↔ 30°).

    Returns
    -------
    dict per name: ``f1``, ``precision``, ``recall`` (means over frames, signed, recall of the
    GT hair two views see), ``jitter_ratio``, ``identity`` (share), ``tracked_mm``,
    ``nearest_mm``, ``motion`` (:func:`motion_error`), ``valid`` (share of strands that exist);
    and ``gt_jitter_mm``.
    """
    from ..capture import load_capture
    from ..synth.gt_ribbons import views_seeing
    from .strands import score_strands

    if not hasattr(capture, "views"):
        capture = load_capture(capture)
    # a run over --frames A:B: the stores' frame 0 is the capture's frame A
    firsts = {int(getattr(ds, "attrs", {}).get("first_frame", 0)) for ds in strand_sets.values()}
    if len(firsts) > 1:
        raise ValueError(f"the strand sets start at different capture frames {sorted(firsts)}")
    first = firsts.pop() if firsts else 0
    n = min((ds.positions.shape[0] for ds in strand_sets.values()), default=None)
    gt = capture.load_ground_truth(first, None if n is None else first + n).astype(np.float64)
    T = len(gt)
    frames = list(range(T)) if frames is None else [int(f) for f in frames]
    seen = {t: views_seeing(capture, first + t, gt[t]) for t in frames}
    out = {"gt_jitter_mm": 1000 * jitter(gt) if T >= 3 else None}
    for name, ds in strand_sets.items():
        x = np.asarray(ds.positions, np.float64)
        valid = np.asarray(ds.valid)
        scores = [score_strands(x[t], valid[t], gt[t], seen[t]).at(dist_m, signed=True,
                                                                    seen=True)
                  for t in frames]
        ident = identity_share(x, gt)
        out[name] = {"f1": float(np.mean([s.f1 for s in scores])),
                     "precision": float(np.mean([s.precision for s in scores])),
                     "recall": float(np.mean([s.recall for s in scores])),
                     "jitter_ratio": jitter_ratio(x, gt) if T >= 3 else None,
                     "identity": ident.share, "tracked_mm": ident.tracked_mm,
                     "nearest_mm": ident.nearest_mm, "motion": motion_error(x, gt),
                     "valid": float((valid > 0).mean())}
    return out


_STORE_LABELS = {"strands.zarr": "final (EM)", "strands_per_frame.zarr": "per-frame baseline"}


def format_sequence_table(results: dict) -> str:
    """Markdown table of :func:`evaluate_sequence`'s result, one row per strand set.

    Examples
    --------
    >>> row = {"f1": 0.7, "precision": 0.8, "recall": 0.6, "jitter_ratio": 1.2,
    ...        "identity": 0.95, "motion": {"share": 0.3}}
    >>> print(format_sequence_table({"gt_jitter_mm": 0.2, "strands.zarr": row}).splitlines()[2])
    | final (EM) | 0.70 | 0.80 | 0.60 | 1.20 | 95 % | 30 % |
    """
    rows = {k: r for k, r in results.items() if isinstance(r, dict) and "f1" in r}
    support = any("ribbon_support" in r for r in rows.values())
    lines = ["| strands | F1 | precision | recall (seen by 2 views) | jitter / GT | "
             "identity kept | motion error / no motion |"
             + (" length near ribbons (P) | inferred (P) |" if support else ""),
             "|---|---|---|---|---|---|---|" + ("---|---|" if support else "")]
    for name, r in rows.items():
        jit = r.get("jitter_ratio")
        line = (f"| {_STORE_LABELS.get(name, name)} | {r['f1']:.2f} | {r['precision']:.2f} "
                f"| {r['recall']:.2f} | {'n/a' if jit is None else f'{jit:.2f}'} | "
                f"{100 * r['identity']:.0f} % | {100 * r['motion']['share']:.0f} % |")
        if support:
            s = r.get("ribbon_support") or {}
            line += (f" {100 * s['near']:.0f} % ({s.get('precision_near', float('nan')):.2f}) | "
                     f"{100 * (1 - s['near']):.0f} % "
                     f"({s.get('precision_inferred', float('nan')):.2f}) |" if s else " | |")
        lines.append(line)
    return "\n".join(lines)
