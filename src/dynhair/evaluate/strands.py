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

from ..strands import resample_polylines_every
from .geometry import THRESHOLDS, PrecisionRecall, match_oriented, polyline_tangents

__all__ = ["StrandScores", "per_frame_ceiling", "resample_polylines_every", "ribbon_support",
           "score_sequence", "score_strands"]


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
                  spacing_m: float = 0.001, thresholds=THRESHOLDS,
                  max_queries: int | None = 100_000, seed: int = 0) -> StrandScores:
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
    max_queries : int or None
        Precision is estimated on a random subset of at most this many reconstructed points
        (matched against all GT points) and recall on as many GT points (against all
        reconstructed points): unbiased, ±0.3 % at 100k, and a 13.5k-strand frame (3.4M GT
        points at 1 mm) scores in seconds. None: every point.
    seed : int
        Seed of the subsets.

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
    rng = np.random.default_rng(seed)

    def subset(n):
        if max_queries is None or n <= max_queries:
            return np.arange(n)
        return np.sort(rng.choice(n, int(max_queries), replace=False))

    ip = subset(len(pp))
    ig_all = subset(len(gp))
    seen_idx = np.flatnonzero(seen)
    ig_seen = seen_idx[subset(len(seen_idx))]
    thresholds = tuple(tuple(x) for x in thresholds)
    hit_p = match_oriented(pp[ip], pt[ip], gp, gtan, thresholds)          # precision
    both = np.union1d(ig_all, ig_seen)
    hit_g = match_oriented(gp[both], gtan[both], pp, pt, thresholds)      # recall
    sel_all = np.searchsorted(both, ig_all)
    sel_seen = np.searchsorted(both, ig_seen)
    tab = {}
    for signed in (True, False):
        col = 0 if signed else 1
        for key, sel in ((False, sel_all), (True, sel_seen)):
            num_gt = int(seen.sum()) if key else len(gp)
            rows = []
            for k, (d, a) in enumerate(thresholds):
                prec = float(hit_p[:, k, col].mean()) if len(ip) else 0.0
                rec = float(hit_g[sel, k, col].mean()) if len(sel) and len(pp) else 0.0
                f1 = 2 * prec * rec / (prec + rec) if prec + rec > 0 else 0.0
                rows.append(PrecisionRecall(d, a, prec, rec, f1, len(pp), num_gt))
            tab[signed, key] = rows
    return StrandScores(tab[True, False], tab[False, False], tab[True, True], tab[False, True],
                        len(s), int((v >= 2).sum()), float(seen.mean()) if len(seen) else 0.0)


def ribbon_support(strands, valid, ribbon_points, *, near_m: float = 0.002,
                   band_m: float = 0.010, spacing_m: float = 0.001, gt_strands=None,
                   dist_m: float = 0.003, angle_deg: float = 30.0,
                   max_queries: int | None = 100_000, seed: int = 0) -> dict:
    """How much of the strands' length the frame's ribbons support: measured vs inferred.

    §5 grows strands through the direction field, which is diffused from the ribbons into
    the visual hull of the hair masks: a strand point within ``near_m`` of a ribbon point
    follows what §3 measured; farther, it is inferred (``band_m``: the distance within which
    §5.2 grows on the interior distance alone; beyond it, only the hull lets it grow).

    Parameters
    ----------
    strands : (N, K, 3) float, metres; valid : (N,) int, valid leading points.
    ribbon_points : (P, 3) float, metres, the frame's ribbon points (§3's, not the warped).
    near_m, band_m : the two distances, metres.
    spacing_m : resampling of the strands, metres (shares are of length).
    gt_strands : (M, K', 3) float or None: with GT, also the precision of each part at
        ``dist_m`` / ``angle_deg`` (signed tangents, against all GT points).
    max_queries, seed : a random subset of strand samples scored (as :func:`score_strands`).

    Returns
    -------
    dict: ``near`` (share of strand length within ``near_m`` of a ribbon point), ``band``
    (within ``band_m``, not near), ``hull`` (beyond ``band_m``), ``length_m`` (total), and with
    GT ``precision_near``, ``precision_inferred`` (band + hull; NaN for an empty part).

    Examples
    --------
    >>> z = np.linspace(0, -0.1, 11)
    >>> s = np.stack([np.zeros(11), np.zeros(11), z], 1)[None]
    >>> zr = np.linspace(0, -0.05, 51)                    # ribbons on the root half, 1 mm off
    >>> rib = np.stack([np.full(51, 0.001), np.zeros(51), zr], 1)
    >>> r = ribbon_support(s, [11], rib)
    >>> round(r["near"], 1), round(r["band"] + r["hull"], 1)
    (0.5, 0.5)
    """
    from scipy.spatial import cKDTree

    x = np.asarray(strands, np.float64)
    v = np.clip(np.asarray(valid, np.int64).reshape(-1), 0, x.shape[1])
    mask = np.arange(x.shape[1])[None] < v[:, None]
    pts, off, _ = resample_polylines_every(x[mask], np.concatenate([[0], np.cumsum(v)]),
                                           spacing_m)
    out = {"near": 0.0, "band": 0.0, "hull": 0.0, "length_m": 0.0}
    if len(pts) == 0:
        return out
    rng = np.random.default_rng(seed)
    pick = (np.arange(len(pts)) if max_queries is None or len(pts) <= max_queries
            else np.sort(rng.choice(len(pts), int(max_queries), replace=False)))
    rib = np.asarray(ribbon_points, np.float64).reshape(-1, 3)
    d = (cKDTree(rib).query(pts[pick], distance_upper_bound=band_m)[0] if len(rib)
         else np.full(len(pick), np.inf))
    near, band = d <= near_m, (d > near_m) & (d <= band_m)
    out.update(near=float(near.mean()), band=float(band.mean()),
               hull=float(1.0 - near.mean() - band.mean()),
               length_m=float(len(pts) - (len(off) - 1)) * spacing_m)
    if gt_strands is not None:
        g = np.asarray(gt_strands, np.float64)
        gp, go, _ = resample_polylines_every(g.reshape(-1, 3), np.arange(len(g) + 1) * g.shape[1],
                                             spacing_m)
        hit = match_oriented(pts[pick], polyline_tangents(pts, off)[pick], gp,
                             polyline_tangents(gp, go), ((dist_m, angle_deg),))[:, 0, 0]
        out["precision_near"] = float(hit[near].mean()) if near.any() else float("nan")
        out["precision_inferred"] = float(hit[~near].mean()) if (~near).any() else float("nan")
    return out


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


def _gt_root_frame(capture, gt0, frame):
    """GT roots and first-segment directions of one frame, in head coordinates."""
    R, t = capture.head_pose(frame)
    roots = (gt0[:, 0].astype(np.float64) - t) @ R
    d = (gt0[:, 1] - gt0[:, 0]).astype(np.float64) @ R
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    return roots, d


def per_frame_ceiling(capture, frames=None, *, roots: str = "scalp", root_dirs: str = "geodesic",
                      ribbons: str = "gt", num_roots=None, params=None, seed: int = 0,
                      ribbon_options=None, length_correction: bool = True) -> dict:
    """The per-frame §5.2 baseline grown from GT ribbons, scored against GT (issue 17 item 9).

    Parameters
    ----------
    capture : dynhair.capture.Capture or path
        A capture with ground truth (synthetic or Blender).
    frames : sequence of int, optional
        Frames to run (default all), in order (each warm-starts the next's field).
    roots : ``"scalp"`` or ``"gt"``
        ``"scalp"``: ``num_roots`` blue-noise roots on the scalp (the ``scalp_roots`` stage;
        default as many as GT strands); ``"gt"`` (oracle): the GT strands' roots.
    root_dirs : ``"geodesic"`` or ``"gt"``
        §5.1's root directions, or (oracle, needs ``roots="gt"``) the GT first segments.
    ribbons : ``"gt"`` or ``"all"``
        The GT ribbons stand-in (2-view hair, pieces, noise), or (oracle) every GT strand
        whole and exact.
    num_roots : int, optional
        Roots for ``roots="scalp"``.
    params : dynhair.spacetime.frame.GrowParams, optional
        Growing parameters.
    seed : int
        Seed of the roots and the ribbons' noise.
    ribbon_options : dict, optional
        Keyword arguments of :func:`dynhair.synth.gt_ribbons.gt_ribbons`.
    length_correction : bool
        Also score after §5.2's length correction over the frames run.

    Returns
    -------
    dict
        ``frames``: per frame ``scores`` (:meth:`StrandScores.as_dict`), ``f1_seen_3mm``
        (signed), ``seconds`` per step, ``ribbon_points``; ``f1_seen_3mm_corrected`` per
        frame when ``length_correction``; ``root_dir_error_deg`` (median, against the GT
        first segments, ``roots="gt"`` only); ``peak_rss_mb``.
    """
    import resource

    from ..capture import load_capture
    from ..preprocess.scalp import sample_scalp_roots
    from ..spacetime.frame import GrowParams, frame_strands
    from ..spacetime.lengths import correct_lengths
    from ..spacetime.roots import root_directions
    from ..synth.gt_ribbons import gt_ribbons, views_seeing

    cap = load_capture(capture) if not hasattr(capture, "views") else capture
    params = GrowParams() if params is None else params
    frames = list(range(cap.num_frames)) if frames is None else [int(f) for f in frames]
    head = cap.head
    rng = np.random.default_rng(seed)
    gt0 = cap.load_ground_truth(frames[0], frames[0] + 1)[0]
    out = {"capture": str(cap.root), "frames": [], "roots": roots, "root_dirs": root_dirs,
           "ribbons": ribbons}
    if roots == "scalp":
        n = len(gt0) if num_roots is None else int(num_roots)
        r_head, normals, face = sample_scalp_roots(head.vertices, head.faces,
                                                   head.scalp_vertices, n, seed=seed)
        if root_dirs != "geodesic":
            raise ValueError("root_dirs='gt' needs roots='gt'")
        d_head = root_directions(head.vertices, head.faces, r_head, normals, head.parting_line,
                                 face_index=face)
    elif roots == "gt":
        r_head, d_gt = _gt_root_frame(cap, gt0, frames[0])
        from scipy.spatial import cKDTree

        tri = head.vertices[head.faces].astype(np.float64)
        fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-20)
        face = cKDTree(tri.mean(1)).query(r_head)[1]
        geo = root_directions(head.vertices, head.faces, r_head, fn[face], head.parting_line,
                              face_index=face)
        ang = np.degrees(np.arccos(np.clip((geo * d_gt).sum(1), -1, 1)))
        out["root_dir_error_deg"] = float(np.median(ang))
        d_head = d_gt if root_dirs == "gt" else geo
    else:
        raise ValueError(f"roots must be 'scalp' or 'gt', got {roots!r}")
    prev = None
    strands_all, valid_all, gts, seens = [], [], [], []
    for f in frames:
        gt = cap.load_ground_truth(f, f + 1)[0]
        seen = views_seeing(cap, f, gt)
        if ribbons == "gt":
            p, o, _, conf = gt_ribbons(gt, seen, rng, **(ribbon_options or {}))
        elif ribbons == "all":
            p, o = gt.reshape(-1, 3), np.arange(len(gt) + 1) * gt.shape[1]
            conf = None
        else:
            raise ValueError(f"ribbons must be 'gt' or 'all', got {ribbons!r}")
        R, t = cap.head_pose(f)
        fs = frame_strands(p, o, r_head @ R.T + t, d_head @ R.T,
                           head.vertices.astype(np.float64) @ R.T + t, head.faces, params,
                           prev, ribbon_confidence=conf)
        prev = fs
        sc = score_strands(fs.strands, fs.valid, gt, seen)
        out["frames"].append({"frame": f, "scores": sc.as_dict(),
                              "f1_seen_3mm": sc.at(0.003, signed=True, seen=True).f1,
                              "f1_seen_3mm_unsigned": sc.at(0.003, signed=False, seen=True).f1,
                              "f1_all_3mm": sc.at(0.003, signed=True, seen=False).f1,
                              "seconds": fs.seconds, "ribbon_points": int(len(p)),
                              "grown": sc.num_grown, "mean_valid": float(fs.valid.mean()),
                              "grid": list(fs.grid.shape)})
        if length_correction:
            strands_all.append(fs.strands)
            valid_all.append(fs.valid)
            gts.append(gt)
            seens.append(seen)
    if length_correction and frames:
        corrected = correct_lengths(np.stack(valid_all))
        for i, rec in enumerate(out["frames"]):
            sc = score_strands(strands_all[i], corrected[i], gts[i], seens[i])
            rec["f1_seen_3mm_corrected"] = sc.at(0.003, signed=True, seen=True).f1
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return out
