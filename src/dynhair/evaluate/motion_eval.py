"""Score motion paths and optical flow against a capture's GT strand motion (§4).

:func:`evaluate_motion` samples query points (GT strand points visible at ``t`` and at every
``t + Δ``) in each view, asks every method where each point is at ``t + Δ`` and scores the
answers with :mod:`dynhair.evaluate.motion` (point-to-curve error, point-to-point error,
coverage). Methods, all on the *same* query points:

* ``"paths"`` — motion paths (§4.1): the path index queried at the point's pixel in frame
  ``t``; no path within ``radius`` px, or a path that ends before ``t + Δ`` → not covered;
* ``"farneback"``, ``"dis"`` — OpenCV optical flow chained over consecutive frames
  (:mod:`dynhair.evaluate.flow`);
* ``"zero"`` — the point does not move: the floor any tracker must beat.

Errors are reported on the points each method covers, and on the *common* points that every
method in the comparison covers (the fair comparison when coverages differ).
"""

from __future__ import annotations

import time

import numpy as np

from dynhair.geometry.visibility import hair_visibility

from ..capture.ground_truth import has_gt_visibility, read_gt_visibility
from ..capture.load import load_capture
from ..motion import PathIndex
from . import flow as _flow
from .motion import GroundTruthMotion, gt_motion_2d, score_predictions, summarize_errors

METHODS = ("paths", "farneback", "dis", "zero")


def load_view_visibility(capture, view: str, frames, strands=None) -> np.ndarray:
    """GT visibility of ``frames`` in ``view`` → (F, N, K) bool.

    Synthetic captures carry it (:func:`dynhair.capture.ground_truth.read_gt_visibility`,
    unpacked only for the asked frames); otherwise it is computed from the GT strands and the head with
    :func:`dynhair.geometry.visibility.hair_visibility` (the renderer's definition: where the hair
    becomes half opaque, from the strands and the head).

    Parameters
    ----------
    capture : Capture with ground truth.
    view : view name; frames : F frame numbers.
    strands : (F, N, K, 3) float GT strands of those frames, if already loaded.
    """
    frames = [int(f) for f in frames]
    if has_gt_visibility(capture):
        return read_gt_visibility(capture, view, frames)
    cam = capture.view(view).camera
    out = []
    for i, f in enumerate(frames):
        s = capture.load_ground_truth(f, f + 1)[0] if strands is None else strands[i]
        R, t = capture.head_pose(f)
        head = capture.head.vertices.astype(np.float64) @ R.T + t
        out.append(hair_visibility(cam, s, head, capture.head.faces))
    return np.stack(out)


def evaluate_motion(capture, paths=None, deltas=(1, 2, 3), max_points: int = 4000,
                    views=None, frames=None, max_frames: int = 6, methods=METHODS,
                    radius: float = 2.0, transport: bool = True, moving_px: float = 1.0,
                    seed: int = 0) -> dict:
    """Coverage and errors of motion paths and optical flow against GT motion.

    Parameters
    ----------
    capture : :class:`dynhair.capture.Capture` with ground truth (or a path to one).
    paths : ``{view: MotionPaths or PathIndex, or a list of them (one per slice direction:
        the nearest path of all answers)}`` (a run folder's:
        ``{v: dynhair.stages.motion.read_view_paths(run, v)}``), or None (then ``"paths"``
        is dropped).
    deltas : positive frame offsets Δ.
    max_points : query points per view (split over the query frames), seeded subset.
    views : view names (default all; with ``paths`` given as a dict, its keys).
    frames : query frames ``t`` (default ``max_frames`` evenly spread over
        ``0 .. T - 1 - max Δ``).
    methods : subset of :data:`METHODS`.
    radius : float, px, how near a motion path must pass to a query pixel.
    transport : bool, predict ``query + (path at t+Δ − path at t)`` (the query point carried
        by the path's motion); False: the path's own position at ``t + Δ`` on its slice row,
        up to ``radius`` px off the query (what §4.2 uses, with paths that cross the strand).
    moving_px : float, px; errors are also summarised on the common points whose GT
        displacement is at least this (``curve_moving``): near the roots hair hardly moves,
        and there "no motion" is trivially right.
    seed : int.

    Returns
    -------
    dict: ``deltas``, ``views``, ``frames``, ``num_points``, ``gt_motion_px`` ({Δ: summary of
    the GT displacement}), ``methods`` ({method: {"coverage": {Δ: share}, "curve": {Δ:
    summary}, "point": {Δ: summary}, "curve_common": {Δ: summary}, "point_common": ...,
    "curve_moving": ..., "seconds": float}}), ``common_coverage`` ({Δ: share covered by
    every method}), ``moving_share`` ({Δ: share of query points moving ≥ ``moving_px``});
    a summary is ``{"median", "p90", "mean", "n"}`` in pixels.
    """
    if not hasattr(capture, "views"):
        capture = load_capture(capture)
    if capture.ground_truth is None:
        raise ValueError(f"capture {capture.root} has no ground truth (gt/strands.npz); motion "
                         "can only be scored on synthetic or GT-annotated captures")
    deltas = tuple(sorted(int(d) for d in deltas))
    dmax = max(deltas)
    methods = [m for m in methods if m != "paths" or paths is not None]
    unknown = sorted(set(methods) - set(METHODS))
    if unknown:
        raise ValueError(f"unknown method(s) {unknown}; use {METHODS}")
    if capture.num_frames <= dmax:
        raise ValueError(f"capture has {capture.num_frames} frames; Δ up to {dmax} needs more")
    if views is None:
        views = list(paths) if isinstance(paths, dict) else capture.view_names
    if frames is None:
        last = capture.num_frames - 1 - dmax
        frames = np.unique(np.linspace(0, last, min(max_frames, last + 1)).round().astype(int))
    frames = [int(f) for f in frames]
    need = sorted({f + d for f in frames for d in (0, *deltas)})
    gt_all = capture.load_ground_truth(need[0], need[-1] + 1)

    errors = {m: {"curve": [], "point": []} for m in methods}
    seconds = dict.fromkeys(methods, 0.0)
    gt_disp = []
    for vi, name in enumerate(views):
        view = capture.view(name)
        vis = dict(zip(need, load_view_visibility(capture, name, need,
                                                  gt_all[[f - need[0] for f in need]])))
        index = _path_index(paths, name) if "paths" in methods else None
        flows = _FlowCache(view.source)
        per_frame = max(1, max_points // len(frames))
        for fi, t in enumerate(frames):
            win = gt_all[[t + d - need[0] for d in range(dmax + 1)]]
            vwin = np.stack([vis.get(t + d, np.zeros(win.shape[1:3], bool))
                             for d in range(dmax + 1)])
            gt = gt_motion_2d(view.camera, win, vwin, t=t, deltas=deltas, max_points=per_frame,
                              seed=seed + 1000 * vi + fi)
            if gt.num_points == 0:
                continue
            gt_disp.append(np.linalg.norm(gt.target - gt.uv[:, None], axis=2))
            for m in methods:
                clock = time.perf_counter()
                pred = _predict(m, gt, deltas, index, flows, radius, transport)
                seconds[m] += time.perf_counter() - clock
                s = score_predictions(pred, gt)
                errors[m]["curve"].append(s["curve"])
                errors[m]["point"].append(s["point"])
    out = _aggregate(errors, seconds, gt_disp, deltas, views, frames, radius, moving_px)
    out["transport"] = bool(transport)
    return out


def _aggregate(errors, seconds, gt_disp, deltas, views, frames, radius, moving_px) -> dict:
    d = len(deltas)
    cat = {m: {k: (np.concatenate(v) if v else np.zeros((0, d), np.float32))
               for k, v in e.items()} for m, e in errors.items()}
    disp = np.concatenate(gt_disp) if gt_disp else np.zeros((0, d), np.float32)
    n = len(disp)
    common = np.ones((n, d), bool)
    for m in cat:
        common &= np.isfinite(cat[m]["curve"])
    moving = common & (disp >= moving_px)
    out_m = {}
    for m, e in cat.items():
        cov = np.isfinite(e["curve"])
        out_m[m] = {
            "coverage": {dl: float(cov[:, i].mean()) if n else float("nan")
                         for i, dl in enumerate(deltas)},
            "curve": {dl: summarize_errors(e["curve"][:, i]) for i, dl in enumerate(deltas)},
            "point": {dl: summarize_errors(e["point"][:, i]) for i, dl in enumerate(deltas)},
            "curve_common": {dl: summarize_errors(e["curve"][common[:, i], i])
                             for i, dl in enumerate(deltas)},
            "point_common": {dl: summarize_errors(e["point"][common[:, i], i])
                             for i, dl in enumerate(deltas)},
            "curve_moving": {dl: summarize_errors(e["curve"][moving[:, i], i])
                             for i, dl in enumerate(deltas)},
            "seconds": round(seconds[m], 3)}
    return {"deltas": list(deltas), "views": list(views), "frames": list(frames),
            "radius": radius, "num_points": n,
            "gt_motion_px": {dl: summarize_errors(disp[:, i]) for i, dl in enumerate(deltas)},
            "common_coverage": {dl: float(common[:, i].mean()) if n else float("nan")
                                for i, dl in enumerate(deltas)},
            "moving_px": moving_px,
            "moving_share": {dl: float((disp[:, i] >= moving_px).mean()) if n else float("nan")
                             for i, dl in enumerate(deltas)},
            "methods": out_m}


def _predict(method: str, gt: GroundTruthMotion, deltas, index, flows, radius,
             transport: bool) -> np.ndarray:
    """(P, D, 2) predicted positions of the query points at ``t + Δ`` (NaN = none)."""
    p = gt.num_points
    if method == "zero":
        return np.repeat(gt.uv[:, None], len(deltas), axis=1)
    if method == "paths":
        best = np.full((p, len(deltas), 2), np.nan, np.float32)
        best_offset = np.full((p, len(deltas)), np.inf, np.float32)
        for idx in index:   # one index per slice direction: the nearest path reaching t+Δ wins
            pos, offset = _path_predictions(idx, gt, tuple(deltas), radius, transport)
            better = offset < best_offset
            best[better], best_offset[better] = pos[better], offset[better]
        return best
    chained = _flow.chain_flows(flows.get(method, gt.t, max(deltas)), gt.uv)
    return chained[:, [d - 1 for d in deltas]]


def _path_predictions(idx, gt: GroundTruthMotion, deltas, radius, transport):
    """``(P, D, 2)`` positions at ``t + Δ`` and ``(P, D)`` query-to-path distances (inf: none)
    from one path index: for each Δ the nearest path within ``radius`` that reaches
    ``t + Δ`` (:meth:`PathMatches.nearest_reaching`). Objects with only ``query`` (another
    path source) answer with their nearest path."""
    p, t = gt.num_points, np.full(gt.num_points, gt.t, np.int32)
    if not hasattr(idx, "query_all"):
        q = idx.query(gt.uv[:, 0], gt.uv[:, 1], t, deltas=deltas, radius=radius)
        pos = np.asarray(q.positions, np.float32)
        if pos.shape != (p, len(deltas), 2):
            raise ValueError(f"query returned positions {pos.shape}, expected ({p}, {len(deltas)}, 2)")
        anchor = getattr(q, "anchor", None)
        if transport and anchor is not None:
            pos = pos + (gt.uv - np.asarray(anchor, np.float32))[:, None]
        offset = np.asarray(getattr(q, "offset", np.zeros(p)), np.float32)
        return pos, np.where(np.isfinite(pos[..., 0]), offset[:, None], np.inf)
    m = idx.query_all(gt.uv[:, 0], gt.uv[:, 1], t, deltas=deltas, radius=radius)
    pick = m.nearest_reaching()
    ok = pick >= 0
    if not ok.any():
        return np.full((p, len(deltas), 2), np.nan, np.float32), np.full((p, len(deltas)), np.inf, np.float32)
    k = np.where(ok, pick, 0)
    pos = np.where(ok[..., None], m.positions[k, np.arange(len(deltas))], np.nan)
    if transport:
        # carry the query point by the path's displacement rather than report the path's
        # own position on its slice (up to `radius` px from the query)
        pos = pos + (gt.uv[:, None] - idx.paths.image_xy(m.sample[k]))  # only the matched samples
    return pos.astype(np.float32), np.where(ok, m.distance[k], np.inf).astype(np.float32)


class _FlowCache:
    """Forward flows of one view, each consecutive pair computed once; grey frames cached."""

    def __init__(self, source):
        self.source = source
        self.grey: dict[int, np.ndarray] = {}
        self.flows: dict[tuple[str, int], np.ndarray] = {}
        self.dis = None

    def _frame(self, t: int) -> np.ndarray:
        if t not in self.grey:
            self.grey[t] = _flow.to_grey(self.source.read(t))
        return self.grey[t]

    def get(self, method: str, t: int, steps: int) -> np.ndarray:
        """(steps, H, W, 2) flows ``t → t+1``, …, ``t+steps-1 → t+steps``."""
        for key in [k for k in self.flows if k[1] < t]:  # query frames come in order
            del self.flows[key]
        for f in [f for f in self.grey if f < t]:
            del self.grey[f]
        out = []
        for f in range(t, t + steps):
            key = (method, f)
            if key not in self.flows:
                a, b = self._frame(f), self._frame(f + 1)
                if method == "dis":
                    self.dis = self.dis or _flow.make_dis("medium")
                    self.flows[key] = _flow.dis_flow(a, b, dis=self.dis)
                else:
                    self.flows[key] = _flow.farneback_flow(a, b)
            out.append(self.flows[key])
        return np.stack(out)


def _path_index(paths, view: str) -> list:
    """Queryable path indexes for ``view`` (one per slice direction) from a
    ``{view: PathIndex | MotionPaths | list of them}`` mapping."""
    if not isinstance(paths, dict):
        raise TypeError(f"paths must be {{view: MotionPaths | PathIndex | [one per direction]}}, "
                        f"got {type(paths).__name__}; read a run folder's paths with "
                        "dynhair.stages.motion.read_view_paths")
    obj = paths.get(view)
    if obj is None:
        raise KeyError(f"no motion paths for view {view!r}; have {sorted(paths)}")
    objs = list(obj) if isinstance(obj, (list, tuple)) else [obj]
    # a dense flow (dynhair.motion.flow.DenseFlow, with its ``advect``) passes as it is
    return [o if hasattr(o, "query") or hasattr(o, "advect") else PathIndex.build(o)
            for o in objs]
