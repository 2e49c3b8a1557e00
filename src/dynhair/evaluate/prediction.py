"""Score §4.2 multi-view strand prediction against ground truth, next to two baselines.

:func:`evaluate_prediction` takes GT strands at frame t of a synthetic capture, predicts them
to t + Δ with :func:`dynhair.predict.predict.predict_strands` (motion paths of every view,
GT visibility), and scores the 3D point error against GT at t + Δ (mm), together with

* ``zero`` — no motion (ξ_t′ = ξ_t), the floor any predictor must beat;
* ``dis`` — OpenCV DIS flow (preset medium) chained over |Δ| consecutive frames (backward
  flows for Δ < 0), each particle's 2D position advected in every view where it is visible
  at t, then triangulated (linear least squares, ≥ 2 views); particles seen by fewer than two
  views keep their position (counted in ``dis_coverage``);
* ``oracle`` — the same prediction as ``paths``, on *perfect* motion paths: the exact row
  crossings (and column crossings, where the paths have column slices) of the sampled GT
  strands where they are visible (:func:`strand_crossing_paths`), tracked from
  ``min(t, t + Δ)`` to ``max(t, t + Δ)``. It is the solver's ceiling: the gap between
  ``paths`` and ``oracle`` is what better motion paths could still gain. (Only the sampled
  strands' crossings: the others changed nothing measurable and made the solve 10× slower.)

Metrics per method and Δ: mean and 90th percentile of ‖x̂ − x_gt‖ (``point``) over every
particle of the sampled strands, the same over the particles of strands the paths support
(``point_supported``), and the distance to the GT polyline (``curve``: what image motion can
observe — sliding along the strand is invisible, the barber pole of §4).

What limits any predictor on a capture, from its GT alone, is measured by
:mod:`dynhair.evaluate.prediction_limits`.

:func:`strand_crossing_paths` makes *oracle* motion paths from GT strands (where each strand
crosses each image row, tracked over frames) — for tests and the speed measurement
(:func:`prediction_speed`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numba
import numpy as np

from ..geometry.triangulate import triangulate_points

__all__ = ["PredictionSample", "evaluate_prediction", "format_prediction_table",
           "prediction_sample", "prediction_speed", "prediction_speed_frame", "share_of_no_motion",
           "solver_convergence",
           "strand_crossing_paths", "target_sources", "with_flow"]

METHODS = ("paths", "zero", "dis")  # and "oracle" on request: ~10× the cost of "paths"


# ----------------------------------------------------------------------------- oracle paths
@numba.njit(cache=True)
def _crossing_pass(uv, height, seg_ok, strand, row, x, fill):
    """Count (``fill`` False) or write the row crossings of the polylines; returns the count."""
    N, K = uv.shape[0], uv.shape[1]
    k = 0
    for s in range(N):
        for j in range(K - 1):
            if not seg_ok[s, j]:
                continue
            y0, y1 = uv[s, j, 1], uv[s, j + 1, 1]
            lo = max(int(np.ceil(min(y0, y1))), 0)
            hi = min(int(np.floor(max(y0, y1))), height - 1)
            if hi >= lo and y0 != y1:
                for r in range(lo, hi + 1):
                    if r == y1 and j < K - 2:     # a shared vertex on a row counts once
                        continue
                    if fill:
                        strand[k] = s
                        row[k] = r
                        x[k] = uv[s, j, 0] + (r - y0) / (y1 - y0) * (uv[s, j + 1, 0] - uv[s, j, 0])
                    k += 1
    return k


def _crossings(uv, height, seg_ok):
    """Where each polyline crosses integer rows: (strand, row, x) sorted by strand, row."""
    uv = np.ascontiguousarray(uv, np.float64)
    seg_ok = np.ascontiguousarray(seg_ok, np.bool_)
    none_i, none_x = np.empty(0, np.int64), np.empty(0, np.float64)
    n = _crossing_pass(uv, int(height), seg_ok, none_i, none_i, none_x, False)
    strand, row, x = np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n, np.float64)
    _crossing_pass(uv, int(height), seg_ok, strand, row, x, True)
    return strand, row, x


@numba.njit(cache=True)
def _track(akey, ax, bkey, bx, max_shift):
    out = np.full(len(akey), np.nan)
    for i in range(len(akey)):
        if not np.isfinite(ax[i]):
            continue
        lo = np.searchsorted(bkey, akey[i])
        best = max_shift
        while lo < len(bkey) and bkey[lo] == akey[i]:
            d = abs(bx[lo] - ax[i])
            if d <= best:
                best = d
                out[i] = bx[lo]
            lo += 1
    return out


def strand_crossing_paths(uv, width: int, height: int, max_shift: float = 10.0, visible=None,
                          direction: str = "horizontal"):
    """Oracle motion paths: each strand's crossing of each image row (or column), tracked.

    A path starts at every crossing in frame 0 and follows, frame by frame, the nearest
    crossing of the same strand with the same row (within ``max_shift`` px); it is what a
    perfect §4.1 tracer would trace if every strand were visible.

    Parameters
    ----------
    uv : (F, N, K, 2) float, projected strands of F consecutive frames (from 0), pixels.
    width, height : int, image size, pixels.
    max_shift : float, px per frame.
    visible : (N, K) bool or None; paths start only on segments visible (both ends) in
        frame 0, as a tracer sees only the front hair.
    direction : ``"horizontal"`` (row slices) or ``"vertical"`` (column slices: the row
        crossings of the transposed image).

    Returns
    -------
    MotionPaths (``direction``, ``num_frames = F``).
    """
    from ..motion.paths import MotionPaths

    if direction not in ("horizontal", "vertical"):
        raise ValueError(f'direction={direction!r}: use "horizontal" or "vertical"')
    uv = np.asarray(uv, np.float64)
    along, slices = (width, height) if direction == "horizontal" else (height, width)
    if direction == "vertical":
        uv = uv[..., ::-1]
    F, N, K = uv.shape[:3]
    every = np.ones((N, K - 1), np.bool_)
    seg0 = every if visible is None else np.asarray(visible, bool)[:, :-1] & np.asarray(visible, bool)[:, 1:]
    s0, r0, x0 = _crossings(uv[0], int(slices), seg0)
    key0 = s0 * slices + r0
    xs = np.full((len(key0), F), np.nan)
    xs[:, 0] = x0
    for f in range(1, F):
        s1, r1, x1 = _crossings(uv[f], int(slices), every)
        key1 = s1 * slices + r1
        order = np.argsort(key1, kind="stable")
        xs[:, f] = _track(key0, xs[:, f - 1], key1[order], x1[order], float(max_shift))
    inside = np.isfinite(xs) & (xs > -0.5) & (xs < along - 0.5)
    alive = np.cumprod(inside, axis=1).astype(bool)
    length = alive.sum(1)
    keep = length >= 2
    xs, r0, alive, length = xs[keep], r0[keep], alive[keep], length[keep]
    path = np.repeat(np.arange(len(xs)), length)
    t = np.nonzero(alive)[1]
    return MotionPaths(path, np.repeat(r0, length), t, xs[alive], np.ones(len(path), np.float32),
                       direction, int(width), int(height), F)


def _oracle_index(camera, gt_all, visible, t: int, delta: int, num_frames: int,
                  directions=("horizontal", "vertical")) -> list:
    """PathIndexes (one per slice direction) of :func:`strand_crossing_paths` of the GT
    strands ``gt_all (T, N, K, 3)`` where they are visible in this view at t (``visible (N,
    K)``), tracked over frames ``min(t, t + Δ) .. max(t, t + Δ)`` (for Δ < 0 the paths start
    at t + Δ on the segments visible at t: an approximation of a few frames). Column paths
    are the row crossings of the transposed image."""
    from ..motion import PathIndex
    from ..motion.paths import MotionPaths
    from .motion import project_strands

    t0, t1 = min(t, t + delta), max(t, t + delta)
    uv = np.stack([project_strands(camera, gt_all[f])[0] for f in range(t0, t1 + 1)])
    out = []
    for direction in directions:
        mp = strand_crossing_paths(uv, camera.width, camera.height, visible=visible,
                                   direction=direction)
        out.append(PathIndex.build(MotionPaths(mp.path, mp.slice, mp.t + t0, mp.x,
                                               mp.confidence, direction, mp.width, mp.height,
                                               num_frames)))
    return out


# ----------------------------------------------------------------------------- flow baseline
class _Flows:
    """DIS flows of one view, each ordered pair of consecutive frames computed once."""

    def __init__(self, source):
        from . import flow

        self.source, self.flow = source, flow
        self.grey, self.cache, self.dis = {}, {}, flow.make_dis("medium")

    def _g(self, t):
        if t not in self.grey:
            self.grey[t] = self.flow.to_grey(self.source.read(t))
        return self.grey[t]

    def steps(self, t, delta):
        """(|Δ|, H, W, 2) flows t → t ± 1 → … → t + Δ."""
        step = 1 if delta > 0 else -1
        out = []
        for f in range(t, t + delta, step):
            key = (f, f + step)
            if key not in self.cache:
                self.cache[key] = self.flow.dis_flow(self._g(f), self._g(f + step), dis=self.dis)
            out.append(self.cache[key])
        return np.stack(out)


def _flow_warp(strands, t, delta, cams, flows, vis):
    """(N, K, 3) strands at t advected by chained DIS flow in every view and triangulated."""
    from . import flow as _flow

    N, K = strands.shape[:2]
    pts = strands.reshape(-1, 3)
    uv_all, ok_all = [], []
    for v, cam in enumerate(cams):
        uv, z = cam.project(pts)
        ok = vis[v].reshape(-1) & (z > 1e-6)
        moved = np.full((len(pts), 2), np.nan)
        if ok.any():
            moved[ok] = _flow.chain_flows(flows[v].steps(t, delta), uv[ok].astype(np.float32))[:, -1]
        uv_all.append(moved)
        ok_all.append(ok & np.isfinite(moved[:, 0]))
    X, good = triangulate_points(cams, np.stack(uv_all), np.stack(ok_all))
    X[~good] = pts[~good]
    return X.reshape(N, K, 3), good.reshape(N, K)


def with_flow(capture, paths=None, views=None) -> dict:
    """§4.2 target sources with each view's DIS flow: ``{view: [*paths[view], DenseFlow]}``
    (``paths`` None: the flow alone), for :func:`evaluate_prediction` and
    :func:`dynhair.predict.predict.predict_strands`."""
    from ..motion.flow import DenseFlow
    from .motion_eval import _path_index

    views = list(paths) if isinstance(paths, dict) else (views or capture.view_names)
    return {v: ([] if paths is None else _path_index(paths, v))
            + [DenseFlow(capture.view(v).source)] for v in views}


def target_sources(capture, paths, motion: str = "both") -> dict:
    """The §4.2 target sources of each view for ``motion`` = ``"paths"`` (``paths`` as
    given), ``"flow"`` (each view's DIS flow alone) or ``"both"`` (:func:`with_flow`), as
    the spacetime stage's ``motion`` chooses them."""
    if motion == "paths":
        return paths
    if motion == "flow":
        return with_flow(capture, None, views=list(paths) if isinstance(paths, dict) else None)
    if motion == "both":
        return with_flow(capture, paths)
    raise ValueError(f"motion={motion!r}: use 'paths', 'flow' or 'both'")


# ----------------------------------------------------------------------------- evaluation
def _curve_distance(points, curves) -> np.ndarray:
    """(N, K) distance of points (N, K, 3) to polylines (N, K', 3), same strand."""
    a, b = curves[:, None, :-1], curves[:, None, 1:]          # (N, 1, K'-1, 3)
    p = points[:, :, None]                                    # (N, K, 1, 3)
    e = b - a
    u = np.clip(np.sum((p - a) * e, -1) / np.maximum(np.sum(e * e, -1), 1e-20), 0, 1)
    return np.linalg.norm(a + u[..., None] * e - p, axis=-1).min(axis=2)


def _summary(err_mm) -> dict:
    e = np.asarray(err_mm, np.float64).ravel()
    e = e[np.isfinite(e)]
    if not len(e):
        return {"mean": float("nan"), "p90": float("nan"), "n": 0}
    return {"mean": float(e.mean()), "p90": float(np.percentile(e, 90)), "n": int(len(e))}


def evaluate_prediction(capture, paths, deltas=(-3, -2, -1, 1, 2, 3), max_strands: int = 2000,
                        frames=None, max_frames: int = 2, params=None, methods=METHODS,
                        roots: str = "free", seed: int = 0) -> dict:
    """3D error of multi-view motion-path prediction vs no motion and triangulated DIS flow.

    Parameters
    ----------
    capture : Capture with ground truth (or its folder).
    paths : ``{view: PathIndex | MotionPaths | [one per slice direction]}`` (e.g.
        :func:`dynhair.evaluate.motion_bench.compute_paths`, or a run folder's
        ``{v: dynhair.stages.motion.read_view_paths(run, v)}``).
    deltas : frame offsets Δ (negative ones read the paths backwards).
    max_strands : GT strands scored per query frame (seeded subset).
    frames : query frames t (default ``max_frames`` spread over those with every t + Δ).
    max_frames : int.
    params : :class:`dynhair.predict.predict.PredictionParams` or None (defaults).
    methods : subset of ``("paths", "oracle", "zero", "dis")`` (default: all but the oracle,
        whose dense perfect paths make it ~30 s per frame and Δ for 2000 strands × 8 views).
    roots : ``"free"`` (no root constraint) or ``"head"``: the root of each predicted strand
        is held at its position moved by the head's rigid motion from t to t + Δ
        (``capture.head_motion_between``), as §5.3's E-step holds it, and the parts no two
        views see move with the head (``head_motion`` of
        :func:`dynhair.predict.predict.predict_strands`); the baselines are unchanged.
    seed : int.

    Returns
    -------
    dict: ``deltas``, ``frames``, ``views``, ``num_strands``, ``points_per_strand``,
    ``methods`` ({method: {"point": {Δ: {"mean", "p90", "n"}}, "point_supported": (strands
    with ≥ 1 path), "point_located": (particles that ≥ 2 views see at t), "curve": ...}}) in
    millimetres, ``supported_share`` ({Δ: share of strands with ≥ 1
    path}), ``dis_coverage`` ({Δ: share of particles triangulated}), ``seconds`` ({method:
    s}), ``strands_per_second`` (prediction incl. target collection, all cores).
    """
    from dynhair.predict.predict import PredictionParams, predict_strands

    from ..capture import load_capture
    from .motion_eval import _path_index, load_view_visibility

    if not hasattr(capture, "views"):
        capture = load_capture(capture)
    if capture.ground_truth is None:
        raise ValueError(f"capture {capture.root} has no ground truth (gt/strands.npz); "
                         "prediction can only be scored on synthetic or GT-annotated captures")
    if roots not in ("free", "head"):
        raise ValueError(f"roots={roots!r}: use 'free' or 'head'")
    unknown = sorted(set(methods) - {"paths", "oracle", "zero", "dis"})
    if unknown:
        raise ValueError(f"unknown method(s) {unknown}; use paths, oracle, zero or dis")
    params = params or PredictionParams()
    deltas = tuple(sorted(int(d) for d in deltas if int(d) != 0))
    lo, hi = max(0, -min(min(deltas), 0)), capture.num_frames - 1 - max(max(deltas), 0)
    if hi < lo:
        raise ValueError(f"capture has {capture.num_frames} frames: too few for Δ in {deltas}")
    if frames is None:
        frames = np.unique(np.linspace(lo, hi, min(max_frames, hi - lo + 1)).round().astype(int))
    frames = [int(f) for f in frames]
    views = list(paths) if isinstance(paths, dict) else capture.view_names
    cams = [capture.view(v).camera for v in views]
    # the oracle reads the slice directions of the paths (rows, or rows and columns)
    index = ({v: _path_index(paths, v) for v in views}
             if {"paths", "oracle"} & set(methods) else None)
    flows = [_Flows(capture.view(v).source) for v in views] if "dis" in methods else None
    gt_all = capture.load_ground_truth()
    N, K = gt_all.shape[1:3]
    rng = np.random.default_rng(seed)
    pick = np.sort(rng.choice(N, size=min(max_strands, N), replace=False))
    err = {m: {k: {d: [] for d in deltas}
               for k in ("point", "point_supported", "point_located", "curve")}
           for m in methods}
    supported, dis_cov = {d: [] for d in deltas}, {d: [] for d in deltas}
    seconds = dict.fromkeys(methods, 0.0)
    n_pred = 0
    for t in frames:
        vis = np.stack([load_view_visibility(capture, v, [t])[0][pick] for v in views])
        located = vis.sum(0) >= 2           # particles two views see at t (where 3D is known)
        xi = gt_all[t, pick].astype(np.float64)
        for d in deltas:
            gt = gt_all[t + d, pick].astype(np.float64)
            preds = {}
            sup = None
            fix, head = False, None
            if roots == "head":
                head = capture.head_motion_between(t, t + d)
                fix = xi[:, 0] @ head[0].T + head[1]
            if "paths" in methods:
                clock = time.perf_counter()
                preds["paths"], sup = predict_strands(xi, t, t + d, cams, [index[v] for v in views],
                                                      vis, params, fix_root=fix,
                                                      head_motion=head)
                seconds["paths"] += time.perf_counter() - clock
                n_pred += len(xi)
                supported[d].append(sup > 0)
            if "oracle" in methods:
                orc = [_oracle_index(cam, gt_all[:, pick], vis[vi], t, d, capture.num_frames,
                                     [i.paths.direction for i in index[views[vi]]
                                      if hasattr(i, "paths")] or ["horizontal", "vertical"])
                       for vi, cam in enumerate(cams)]
                preds["oracle"], _ = predict_strands(xi, t, t + d, cams, orc, vis, params,
                                                     fix_root=fix, head_motion=head)
            if "zero" in methods:
                preds["zero"] = xi
            if "dis" in methods:
                clock = time.perf_counter()
                preds["dis"], good = _flow_warp(xi, t, d, cams, flows, vis)
                seconds["dis"] += time.perf_counter() - clock
                dis_cov[d].append(good.ravel())
            for m, p in preds.items():
                pe = 1000 * np.linalg.norm(np.asarray(p, np.float64) - gt, axis=2)
                err[m]["point"][d].append(pe.ravel())
                err[m]["point_located"][d].append(pe[located])
                err[m]["curve"][d].append(1000 * _curve_distance(np.asarray(p, np.float64), gt).ravel())
                if sup is not None:
                    err[m]["point_supported"][d].append(pe[sup > 0].ravel())
    cat = lambda xs: np.concatenate(xs) if xs else np.zeros(0)  # noqa: E731
    out = {"deltas": list(deltas), "frames": frames, "views": [str(v) for v in views],
           "roots": roots,
           "num_strands": int(len(pick)), "points_per_strand": int(K),
           "methods": {m: {k: {d: _summary(cat(v[d])) for d in deltas} for k, v in e.items()}
                       for m, e in err.items()},
           "supported_share": {d: float(cat(supported[d]).mean()) if supported[d] else None
                               for d in deltas},
           "dis_coverage": {d: float(cat(dis_cov[d]).mean()) if dis_cov[d] else None
                            for d in deltas},
           "seconds": seconds,
           "strands_per_second": n_pred / seconds["paths"] if seconds.get("paths") else None}
    return out


def format_prediction_table(results: dict, name: str = "") -> str:
    """Markdown table of :func:`evaluate_prediction` (or ``{name: result}``): per Δ and
    method, mean / p90 point error (mm), on supported strands, and curve error."""
    many = results if "methods" not in results else {name or "capture": results}
    lines = ["| capture | Δ | method | point mean mm | point p90 mm | supported: mean | "
             "supported: p90 | curve mean mm | curve p90 mm | vs zero (mean) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    f = lambda x: "–" if x is None or not np.isfinite(x) else f"{x:.2f}"  # noqa: E731
    for cname, res in many.items():
        for d in res["deltas"]:
            for m, r in res["methods"].items():
                p, ps, c = _get(r["point"], d), _get(r["point_supported"], d), _get(r["curve"], d)
                ratio = share_of_no_motion(res, m, d)
                lines.append(f"| {cname} | {d} | {m} | {f(p['mean'])} | {f(p['p90'])} | "
                             f"{f(ps['mean'])} | {f(ps['p90'])} | {f(c['mean'])} | {f(c['p90'])} | "
                             f"{f(100 * ratio)} % |")
    notes = []
    for cname, res in many.items():
        sh = ", ".join(f"Δ={d}: {100 * _get(res['supported_share'], d):.0f} %"
                       for d in res["deltas"] if _get(res["supported_share"], d) is not None)
        sps = res.get("strands_per_second")
        notes.append(f"{cname}: {res['num_strands']} strands × {res['points_per_strand']} points, "
                     f"{len(res['views'])} views, frames {res['frames']}; strands with ≥ 1 path "
                     f"{sh}" + (f"; {sps:.0f} strands/s" if sps else ""))
    return "\n".join(lines) + "\n\n" + "\n".join(notes) + "\n"


def _get(d, key):
    return d.get(key, d.get(str(key))) if isinstance(d, dict) else None


def share_of_no_motion(result: dict, method: str, delta: int, subset: str = "point") -> float:
    """Mean point error of ``method`` at Δ as a share of the no-motion method's (NaN without
    a ``zero`` method); ``result`` from :func:`evaluate_prediction` (or its JSON).
    ``subset="point_located"``: over the particles that two or more views see at t only."""
    point = lambda m: _get(_get(result["methods"].get(m, {}), subset) or {}, delta)  # noqa: E731
    p, z = point(method), point("zero")
    return p["mean"] / z["mean"] if p and z and z["mean"] > 0 else float("nan")


# ----------------------------------------------------------------------------- speed
def prediction_speed_frame(n_strands: int = 10000, points: int = 25, views: int = 12,
                           size=(640, 480), seed: int = 0, path_fraction: float = 0.02) -> dict:
    """The synthetic frame :func:`prediction_speed` times (its docstring says how it is made).

    Returns
    -------
    ``{"f0": (N, K, 3), "f1": (N, K, 3)`` float64 strands at frames 0 and 1 (metres),
    ``"cameras"``: [Camera] × views, ``"paths"``: [PathIndex] × views, ``"visibility"``:
    (views, N, K) bool at frame 0}.
    """
    from dynhair.geometry.visibility import hair_visibility

    from ..capture import Camera
    from ..motion import MotionPaths, PathIndex

    rng = np.random.default_rng(seed)
    w, h = size
    d = rng.normal(size=(n_strands, 3))
    d[:, 1] = -np.abs(d[:, 1])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    s = np.linspace(0, 1, points)[None, :, None]
    down = np.array([0.0, 1.0, 0.0])                     # world y down, like image y
    wave = 0.01 * np.sin(6 * s + rng.uniform(0, 6, (n_strands, 1, 1)))
    f0 = 0.09 * d[:, None] + 0.25 * s * (0.4 * d[:, None] + down) + wave * np.array([1.0, 0, 0])
    ang = np.radians(3.0)
    Ry = np.array([[np.cos(ang), 0, np.sin(ang)], [0, 1, 0], [-np.sin(ang), 0, np.cos(ang)]])
    f1 = f0 @ Ry.T + 0.004 * s * rng.normal(size=(n_strands, 1, 3))
    import trimesh

    head = trimesh.creation.icosphere(subdivisions=3, radius=0.085)
    head_v, head_f = np.asarray(head.vertices), np.asarray(head.faces)
    cams = [Camera.look_at([0.7 * np.sin(a), 0.1, -0.7 * np.cos(a)], [0, 0.1, 0], [0, -1, 0], w, h, 40.0)
            for a in np.linspace(-np.pi * 0.75, np.pi * 0.75, views)]
    idx, vis = [], []
    for c in cams:
        uv = np.stack([c.project(f.reshape(-1, 3))[0].reshape(n_strands, points, 2) for f in (f0, f1)])
        vis.append(hair_visibility(c, f0, head_v, head_f))
        mp = strand_crossing_paths(uv, w, h, visible=vis[-1])
        keep = np.repeat(rng.random(mp.num_paths) < path_fraction, mp.lengths())
        mp = MotionPaths(np.cumsum(np.r_[0, np.diff(mp.path[keep])] != 0), mp.slice[keep],
                         mp.t[keep], mp.x[keep], mp.confidence[keep], mp.direction, w, h,
                         mp.num_frames)
        idx.append(PathIndex.build(mp))
    return {"f0": f0, "f1": f1, "cameras": cams, "paths": idx, "visibility": np.stack(vis)}


def prediction_speed(n_strands: int = 10000, points: int = 25, views: int = 12,
                     size=(640, 480), seed: int = 0, threads: int | None = 1,
                     params=None, path_fraction: float = 0.02) -> dict:
    """Strands predicted per second for a synthetic frame (oracle paths from every strand).

    A hair-like cloud of ``n_strands`` strands (0.25 m long, hanging from a 9 cm sphere, the
    "head") is seen by ``views`` cameras on a ring; frame 1 is frame 0 rotated 3° about the
    vertical axis plus a per-strand sway; the paths of each view are
    :func:`strand_crossing_paths` of the strands it sees (visibility from
    :func:`dynhair.geometry.visibility.hair_visibility`), which is also the visibility passed
    to the prediction; a seeded ``path_fraction`` of those paths is kept (every visible
    strand crosses every row it spans — far denser than traced paths: 0.02 gives ~73
    targets per strand over 12 views at 10 000 strands, the order of the real captures'
    ~50 over 8 views; :func:`prediction_speed_frame`). Times
    :func:`dynhair.predict.predict.predict_strands` from 0 to 1 (after a warm-up call).

    Returns
    -------
    ``{"strands", "points", "views", "threads", "seconds", "strands_per_second",
    "per_core", "targets_per_strand", "error_mm", "zero_error_mm", "iterations_mean",
    "iterations_p90"}`` (iterations: the solver's linear solves per strand with targets).
    """
    import numba as nb

    from dynhair.predict.predict import PredictionParams, predict_strands

    fr = prediction_speed_frame(n_strands, points, views, size, seed, path_fraction)
    f0, f1, cams, idx, vis = fr["f0"], fr["f1"], fr["cameras"], fr["paths"], fr["visibility"]
    params = params or PredictionParams()
    old = nb.get_num_threads()
    info: dict = {}
    try:
        if threads:
            nb.set_num_threads(min(threads, nb.config.NUMBA_NUM_THREADS))
        predict_strands(f0[:50], 0, 1, cams, idx, vis[:, :50], params)     # compile / warm up
        clock = time.perf_counter()
        pred, sup = _predict_with_info(predict_strands, f0, cams, idx, vis, params, info)
        sec = time.perf_counter() - clock
        used = nb.get_num_threads()
    finally:
        nb.set_num_threads(old)
    err0 = np.linalg.norm(f0 - f1, axis=2).mean() * 1000
    err = np.linalg.norm(pred - f1, axis=2).mean() * 1000
    it = info.get("iterations")
    it = it[sup > 0] if it is not None and (sup > 0).any() else None
    return {"strands": n_strands, "points": points, "views": views, "threads": used,
            "seconds": sec, "strands_per_second": n_strands / sec,
            "per_core": n_strands / sec / used, "targets_per_strand": float(sup.mean()),
            "error_mm": float(err), "zero_error_mm": float(err0),
            "iterations_mean": None if it is None else float(it.mean()),
            "iterations_p90": None if it is None else float(np.percentile(it, 90))}


def _predict_with_info(predict, f0, cams, idx, vis, params, info):
    """``predict(f0, 0, 1, ...)`` with ``solver_info=info`` where ``predict`` takes it (a
    former commit's does not: :mod:`dynhair.evaluate.prediction_former` swaps it in)."""
    try:
        return predict(f0, 0, 1, cams, idx, vis, params, solver_info=info)
    except TypeError as e:
        if "solver_info" not in str(e):
            raise
        return predict(f0, 0, 1, cams, idx, vis, params)


def solver_convergence(n_strands: int = 2000, views: int = 8, params=None, noise_mm: float = 0.5,
                       warm_iterations=(1, 2, 3, 5), seed: int = 0) -> dict:
    """How the §4.2 solver converges on the frame of :func:`prediction_speed`.

    Cold start (``start=None``): the per-strand energy and step histories, whether the energy
    fell at every accepted step, and the linear solves used. Warm start: from the cold
    solution plus ``noise_mm`` Gaussian noise per coordinate, the mean error to frame 1 with
    ``max_iterations`` = each of ``warm_iterations``, against the cold start's. The solver
    alone (coherence and length restoring off), so the figures are the solver's.

    Returns
    -------
    dict: ``"iterations_mean"``, ``"iterations_p90"``, ``"converged_share"`` (stopped before
    ``max_iterations``), ``"monotone_share"`` (strands whose energy never rose),
    ``"energy_ratio"`` (mean E after accepted step k / E at the start, per k),
    ``"step_px"`` (median step of accepted step k, px), ``"cold_error_mm"``,
    ``"zero_error_mm"``, ``"warm"`` ({iterations: {"error_mm", "iterations_mean"}}).
    """
    from dataclasses import replace

    from dynhair.predict.predict import PredictionParams, predict_strands

    fr = prediction_speed_frame(n_strands, 25, views, seed=seed)
    f0, f1, cams, idx, vis = fr["f0"], fr["f1"], fr["cameras"], fr["paths"], fr["visibility"]
    params = replace(params or PredictionParams(), coherence_sigma=0.0, restore_lengths=False)
    info: dict = {}
    cold, sup = predict_strands(f0, 0, 1, cams, idx, vis, params, solver_info=info)
    has = sup > 0
    it = info["iterations"][has]
    E, step = info["energy"][has], info["step"][has]
    st = info["stage"][has]
    dE = np.diff(E, axis=1)
    same = st[:, 1:] == st[:, :-1]                   # within one robust stage (one energy)
    monotone = ~np.any((dE > 0) & same, axis=1)      # NaN compares False
    ratio = E / E[:, :1]
    err = lambda p: float(np.linalg.norm(np.asarray(p, np.float64)[has] - f1[has], axis=2).mean() * 1000)  # noqa: E731
    rng = np.random.default_rng(seed + 1)
    start = cold + rng.normal(0, noise_mm / 1000, cold.shape)
    warm = {}
    for k in warm_iterations:
        wi: dict = {}
        p, _ = predict_strands(f0, 0, 1, cams, idx, vis, replace(params, max_iterations=int(k)),
                               start=start, solver_info=wi)
        warm[int(k)] = {"error_mm": err(p), "iterations_mean": float(wi["iterations"][has].mean())}
    cols = E.shape[1]
    return {"strands": int(has.sum()), "iterations_mean": float(it.mean()),
            "iterations_p90": float(np.percentile(it, 90)),
            "converged_share": float((it < params.max_iterations).mean()),
            "monotone_share": float(monotone.mean()),
            "energy_ratio": [float(np.nanmean(ratio[:, k])) if np.isfinite(ratio[:, k]).any()
                             else None for k in range(cols)],
            "step_px": [float(np.nanmedian(step[:, k])) if np.isfinite(step[:, k]).any()
                        else None for k in range(step.shape[1])],
            "cold_error_mm": err(cold), "start_error_mm": err(start),
            "zero_error_mm": err(f0), "warm": warm}


# ----------------------------------------------------------------------------- one picture
@dataclass(frozen=True)
class PredictionSample:
    """A few GT strands predicted from t to t + Δ, for a picture
    (:func:`dynhair.figures.prediction.draw_prediction`).

    Attributes
    ----------
    view : the view they were chosen in (at least half visible there at t).
    frame, delta : t and Δ.
    start : (D, K, 3) float64 GT strands at t, world metres.
    truth : (D, K, 3) float64 the same strands at t + Δ.
    predicted : (D, K, 3) float64 where the motion paths put them.
    zero_mm, paths_mm : mean 3D point error of the D strands with no motion and predicted.
    """

    view: str
    frame: int
    delta: int
    start: np.ndarray
    truth: np.ndarray
    predicted: np.ndarray
    zero_mm: float
    paths_mm: float


def prediction_sample(capture, paths, view: str, frame: int, delta: int = 1, draw: int = 40,
                      predict: int = 1500, seed: int = 0, params=None) -> PredictionSample:
    """Predict GT strands that ``view`` sees at ``frame`` to ``frame + delta`` (§4.2), as the
    evaluation does (root held on the head), and keep ``draw`` of them for a picture.

    Parameters
    ----------
    capture : Capture with ground truth (strands and visibility).
    paths : ``{view: PathIndex | MotionPaths | [...]}``.
    view : the view the strands are chosen in.
    frame : t.
    delta : Δ.
    draw : strands kept (seeded, among those at least half visible in ``view``).
    predict : strands predicted together (the kept ones among them; the spatial coherence of
        :func:`dynhair.predict.predict.predict_strands` needs their neighbours).
    seed : int.
    params : :class:`dynhair.predict.predict.PredictionParams` or None.

    Returns
    -------
    PredictionSample
    """
    from dynhair.predict.predict import PredictionParams, predict_strands

    from .motion_eval import _path_index, load_view_visibility

    views = list(paths) if isinstance(paths, dict) else capture.view_names
    if view not in views:
        raise KeyError(f"view {view!r} has no motion paths; have {views}")
    t1 = frame + delta
    if not (0 <= frame < capture.num_frames and 0 <= t1 < capture.num_frames):
        raise ValueError(f"frames {frame} and {t1} must lie in [0, {capture.num_frames})")
    lo = min(frame, t1)                            # read only the frames between t and t + Δ
    span = capture.load_ground_truth(lo, max(frame, t1) + 1)
    gt_t, gt_t1 = span[frame - lo], span[t1 - lo]
    vis = np.stack([load_view_visibility(capture, v, [frame])[0] for v in views])
    here = vis[views.index(view)]
    rng = np.random.default_rng(seed)
    seen = np.flatnonzero(here.mean(1) >= 0.5)
    if not len(seen):
        raise ValueError(f"no strand is half visible in {view} at frame {frame}")
    chosen = np.sort(rng.choice(seen, size=min(predict, len(seen)), replace=False))
    shown = np.sort(rng.choice(len(chosen), size=min(draw, len(chosen)), replace=False))
    xi = gt_t[chosen].astype(np.float64)
    head = capture.head_motion_between(frame, t1)
    roots = xi[:, 0] @ head[0].T + head[1]
    cams = [capture.view(v).camera for v in views]
    pred, _ = predict_strands(xi, frame, t1, cams, [_path_index(paths, v) for v in views],
                              vis[:, chosen], params or PredictionParams(), fix_root=roots,
                              head_motion=head)
    truth = gt_t1[chosen].astype(np.float64)
    pred = np.asarray(pred, np.float64)
    err = lambda a: float(1000 * np.linalg.norm(a[shown] - truth[shown], axis=2).mean())  # noqa: E731
    return PredictionSample(view, int(frame), int(delta), xi[shown], truth[shown], pred[shown],
                            err(xi), err(pred))
