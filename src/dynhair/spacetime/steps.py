"""The per-frame steps of §5, each a function of one frame and its neighbours' results.

§5 splits into steps whose work for frame t reads only frames near t, so that a pipeline
(or :func:`dynhair.spacetime.sequence.reconstruct_sequence`, locally) can run the frames of
one step in any order, on any machine:

1. :func:`grow_frame` (§5.1–§5.2): the ribbons of t − 2 … t + 2, the neighbours' warped to t,
   the direction and distance fields of t and one strand grown from every root. Each frame's
   field is solved from a cold start (no warm start from t − 1: that was the only sequential
   dependency of the step).
2. :func:`preferred_lengths` of :mod:`.lengths` over every frame's :attr:`GrownFrame.lengths`
   (§5.2: a whole-sequence step, but over N numbers per frame).
3. :func:`initial_strands`: frame t's grown strands trimmed to the preferred lengths and
   resampled to K points (S_0 of §5.3), with their visibility.
4. :func:`em_frame_pass` (§5.3), once per EM iteration: the E-step (the previous iteration's
   strands of t − 3 … t + 3 warped to t and averaged) and the M-step of frame t. It reads
   the visibility its sources stored instead of recomputing it, recomputes its own only when
   its strands moved more than ``visibility_refresh_m`` since it was last computed, and
   copies its input once its window has converged (every frame of t − 3 … t + 3 stalled in
   the previous iteration, after ``min_iterations``: its step lowered the EM objective by
   at most ``EMParams.tolerance`` of it, or moved less than ``EMParams.stop_change_m``).

Every step's result is a small dataclass with ``save`` / ``load`` to one ``.npz`` (no
pickles): these are the files of the pipeline items and of ``reconstruct_sequence``'s
work folder. Frames are the capture's frame numbers (``SequenceInputs`` callables' ``t``).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .em import (
    e_step_average,
    e_step_spread,
    gaussian_weights,
    m_step_energy,
    m_step_solve,
    m_step_terms,
    resample_uniform,
)
from .frame import frame_strands
from .grid import VoxelGrid
from .lengths import strand_lengths, trim_strands
from .regrow import reference_frame, regrow_frame

__all__ = ["GrownFrame", "EMFrame", "grow_frame", "corrected_strands", "initial_strands",
           "em_frame_pass",
           "pack_visibility", "unpack_visibility", "resample_valid"]


def _save_npz(path, **arrays) -> None:
    """``np.savez_compressed`` through a temporary name, renamed into place (a killed write
    leaves none). Compressed: a frame's float16 direction field is mostly zeros outside the
    hair (the demo's, 10.5 MB → 3.3 MB in 0.16 s, read back in 0.03 s)."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)


def pack_visibility(vis) -> dict:
    """(V, N, K) bool → ``{"vis_bits": uint8 packed, "vis_shape": (3,) int}`` (1 bit each)."""
    v = np.asarray(vis, bool)
    return {"vis_bits": np.packbits(v.reshape(-1)), "vis_shape": np.asarray(v.shape, np.int64)}


def unpack_visibility(bits, shape) -> np.ndarray:
    """Inverse of :func:`pack_visibility`: (V, N, K) bool."""
    shape = tuple(int(s) for s in shape)
    return np.unpackbits(np.asarray(bits, np.uint8), count=int(np.prod(shape))).astype(
        bool).reshape(shape)


def resample_valid(strands, valid, k: int) -> np.ndarray:
    """(N, K', 3) strands with ``valid`` leading points → (N, k, 3) float32 evenly by arc
    length, NaN where valid < 2."""
    from ..strands import resample_polylines

    n, kk = strands.shape[:2]
    v = np.clip(np.asarray(valid, np.int64), 0, kk)
    out = np.full((n, k, 3), np.nan, np.float32)
    ok = v >= 2
    if ok.any():
        s, vv = strands[ok], v[ok]
        mask = np.arange(kk)[None] < vv[:, None]
        out[ok] = resample_polylines(s[mask], np.r_[0, np.cumsum(vv)], k)
    return out


# ------------------------------------------------------------------------- step 1: grow
@dataclass
class GrownFrame:
    """One frame's grown strands and direction field (:func:`grow_frame`).

    Attributes
    ----------
    strands : (N, K_g, 3) float32, world metres; points past ``valid`` repeat the last.
    valid : (N,) int16, grown points per strand.
    lengths : (N,) float64, arc length of each strand's valid part, metres.
    grid : VoxelGrid of the field.
    direction : (X, Y, Z, 3) float16 direction field (what the M-step samples).
    warp : dict, ``{Δ: [isocurves tried, kept]}`` of the ribbon warps.
    regrown : (R,) int64, the strands the second growing pass replaced in this frame (the
        sequence's reference frame only, :mod:`dynhair.spacetime.regrow`); empty elsewhere.
    regrow_stats : dict, that pass's counts.
    """

    strands: np.ndarray
    valid: np.ndarray
    lengths: np.ndarray
    grid: VoxelGrid | None = None
    direction: np.ndarray | None = None
    warp: dict = field(default_factory=dict)
    regrown: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    regrow_stats: dict = field(default_factory=dict)

    def save(self, path) -> None:
        """One ``.npz``: the strands stored by their valid points only (CSR)."""
        v = np.asarray(self.valid, np.int64)
        keep = np.arange(self.strands.shape[1])[None] < v[:, None]
        arrays = {"points": self.strands[keep].astype(np.float32), "valid": self.valid,
                  "k": np.int64(self.strands.shape[1]), "lengths": self.lengths,
                  "warp": np.frombuffer(json.dumps(self.warp, sort_keys=True).encode(),
                                        np.uint8)}
        if len(self.regrown):
            arrays.update(regrown=np.asarray(self.regrown, np.int64), regrow_stats=np.frombuffer(
                json.dumps(self.regrow_stats, sort_keys=True).encode(), np.uint8))
        if self.grid is not None:
            arrays.update(origin=self.grid.origin, voxel=np.float64(self.grid.voxel),
                          shape=np.asarray(self.grid.shape), direction=self.direction)
        _save_npz(path, **arrays)

    @classmethod
    def load(cls, path, *, strands: bool = True, field: bool = True) -> GrownFrame:
        """Read a saved frame; ``strands=False`` / ``field=False`` skip those arrays."""
        with np.load(Path(path), allow_pickle=False) as z:
            valid = z["valid"]
            pos = None
            if strands:
                k, v = int(z["k"]), valid.astype(np.int64)
                pos = np.zeros((len(v), k, 3), np.float32)
                pos[np.arange(k)[None] < v[:, None]] = z["points"]
                last = np.minimum(np.arange(k)[None], np.maximum(v - 1, 0)[:, None])
                pos = pos[np.arange(len(v))[:, None], last]      # past valid: the last point
            grid = direction = None
            if field and "direction" in z.files:
                grid = VoxelGrid(z["origin"], float(z["voxel"]), tuple(int(s) for s in z["shape"]))
                direction = z["direction"]
            warp = json.loads(z["warp"].tobytes().decode()) if "warp" in z.files else {}
            regrown = z["regrown"] if "regrown" in z.files else np.zeros(0, np.int64)
            stats = (json.loads(z["regrow_stats"].tobytes().decode())
                     if "regrow_stats" in z.files else {})
            return cls(pos, valid, z["lengths"], grid, direction, warp, regrown, stats)


def grow_frame(inputs, t: int, params, ribbons: dict,
               warp_cache: dict | None = None) -> tuple[GrownFrame, GrownFrame | None, dict]:
    """§5.1–§5.2 of frame ``t``: warp the neighbours' ribbons to t, the fields, the strands.

    Parameters
    ----------
    inputs : SequenceInputs (cameras, path indices, roots, head pose, hull, visibility).
    t : int, the capture's frame number.
    params : SpacetimeParams.
    ribbons : ``{frame: RibbonSet}`` holding t and whichever of t ± 1 … reach exist.
    warp_cache : dict or None, kept by a caller that grows the frames of a sequence in
        order with the same RibbonSets: each source frame's resampled isocurves and their
        visibility are then computed once, not once per frame they are warped to
        (``cache`` of :func:`dynhair.spacetime.warping.warp_ribbons`).

    Returns
    -------
    grown : GrownFrame, from t's ribbons and the warped ones.
    baseline : GrownFrame from t's own ribbons only (``params.baseline``), else None.
    seconds : dict, ``warp``, ``fields``, ``grow``, ``baseline``, ``io`` (hull) seconds.
    """
    from .warping import warp_ribbons

    secs = {}
    clock = time.perf_counter()
    hull = inputs.hull(t) if params.hull and inputs.hull is not None else None
    secs["io"] = time.perf_counter() - clock
    clock = time.perf_counter()
    warp = {}
    if params.warp_deltas:
        vis = inputs.visibility if params.visibility else None
        rib, stats = warp_ribbons(ribbons, t, inputs.cameras, inputs.path_indices,
                                  deltas=params.warp_deltas, min_paths=params.warp_min_paths,
                                  whole_ribbon=params.warp_whole_ribbon,
                                  points_per_curve=params.warp_points, visibility=vis,
                                  head_motion=inputs.head_motion, return_stats=True,
                                  cache=warp_cache)
        warp = {str(d): [int(n), int(stats.kept[d])] for d, n in stats.tried.items()}
    else:
        rib = ribbons[t]
    secs["warp"] = time.perf_counter() - clock
    R, Th = inputs.head_pose(t)
    roots = np.asarray(inputs.roots_head, np.float64) @ R.T + Th
    dirs = np.asarray(inputs.root_dirs_head, np.float64) @ R.T
    head_v = None if inputs.head_vertices is None else inputs.head_vertices @ R.T + Th

    def grow(r, second_pass=False):
        fs = frame_strands(r.points, r.offsets, roots, dirs, head_v, inputs.head_faces,
                           params.grow, None, ribbon_confidence=r.confidence, hull=hull)
        strands, valid, ids, stats = fs.strands, fs.valid, np.zeros(0, np.int64), {}
        if second_pass:
            strands, valid, ids, stats = regrow_frame(fs, ribbons[t], roots, head_v,
                                                      inputs.head_faces, params)
        g = GrownFrame(strands, valid, strand_lengths(strands, valid), fs.grid,
                       fs.direction.astype(np.float16), warp, ids, stats)
        return g, fs.seconds

    clock = time.perf_counter()
    regrow_here = (getattr(params, "regrow", None) is not None
                   and t == reference_frame(inputs.first_frame, inputs.num_frames))
    grown, s = grow(rib, regrow_here)
    secs["fields"] = s.get("grid", 0) + s.get("direction", 0) + s.get("distance", 0)
    secs["grow"] = s.get("grow", 0)
    if regrow_here:
        secs["regrow"] = time.perf_counter() - clock - sum(s.values())
    base = None
    if params.baseline:
        base, s = grow(ribbons[t])
        base.grid = base.direction = None
        secs["baseline"] = sum(s.values())
    return grown, base, secs


# ------------------------------------------------------------------------- step 3: S_0
@dataclass
class EMFrame:
    """Frame t's strands after an EM iteration (or S_0), what the next iteration reads.

    Attributes
    ----------
    strands : (N, K, 3) float32, world metres, NaN where not ``valid``.
    valid : (N,) bool.
    visibility : (V, N, K) bool or None, which points each view sees, computed at strands
        that lie on average ``vis_moved`` metres (an upper bound) from ``strands``.
    vis_moved : float, metres.
    history : list of dict, per iteration so far: ``change`` (mean point displacement, m),
        ``energy`` (the EM objective J_t after the M-step under the iteration's warps:
        spread + eq. 7 + the ribbon term, m²), ``before`` (J_t of the previous strands
        under the same warps), ``eq7``, ``direction``, ``data``, ``ribbon``, ``spread``,
        ``start`` (m², as :class:`dynhair.spacetime.em.EMResult.terms`), ``kept``
        (strands that kept their previous estimate), ``converged``, ``refreshed``
        (visibility recomputed).
    """

    strands: np.ndarray
    valid: np.ndarray
    visibility: np.ndarray | None = None
    vis_moved: float = 0.0
    history: list = field(default_factory=list)

    @property
    def last_change(self) -> float:
        """Mean displacement of the last iteration (inf for S_0: nothing has converged)."""
        return float(self.history[-1]["change"]) if self.history else float("inf")

    def save(self, path) -> None:
        arrays = {"strands": np.asarray(self.strands, np.float32), "valid": self.valid,
                  "vis_moved": np.float64(self.vis_moved),
                  "history": np.frombuffer(json.dumps(self.history).encode(), np.uint8)}
        if self.visibility is not None:
            arrays.update(pack_visibility(self.visibility))
        _save_npz(path, **arrays)

    @classmethod
    def load(cls, path) -> EMFrame:
        with np.load(Path(path), allow_pickle=False) as z:
            vis = (unpack_visibility(z["vis_bits"], z["vis_shape"]) if "vis_bits" in z.files
                   else None)
            return cls(z["strands"], z["valid"].astype(bool), vis, float(z["vis_moved"]),
                       json.loads(z["history"].tobytes().decode()))


def _visibility(inputs, strands, valid, t) -> np.ndarray:
    """(V, N, K) visibility of the valid strands at frame t (False for the others)."""
    n, k = strands.shape[:2]
    out = np.zeros((len(inputs.cameras), n, k), bool)
    if valid.any():
        out[:, valid] = inputs.visibility(np.asarray(strands[valid], np.float64), t)
    return out


def corrected_strands(grown: GrownFrame, preferred, points: int):
    """§5.2's length correction of one frame: the grown strands trimmed to ``preferred``
    (N,) metres and resampled to ``points`` points by arc length. Returns (N, points, 3)
    float32 (NaN where a strand has < 2 points) and (N,) bool valid."""
    trimmed, v = trim_strands(grown.strands, grown.valid, preferred)
    s = resample_valid(trimmed, v, int(points))
    return s, np.isfinite(s).all(axis=(1, 2))


def initial_strands(inputs, t: int, grown: GrownFrame, preferred, params,
                    regrown: dict | None = None) -> EMFrame:
    """S_0 of frame t (§5.2–§5.3): :func:`corrected_strands` and their visibility at t.

    ``regrown`` (:func:`dynhair.spacetime.regrow.regrown_of`, the reference frame's second
    growing pass): those strands are the reference frame's, moved with the head to t."""
    if regrown is not None and len(regrown["ids"]):
        from .regrow import with_regrown

        grown = with_regrown(grown, regrown, inputs.head_motion(int(regrown["frame"]), t))
    s0, valid = corrected_strands(grown, preferred, params.points)
    vis = _visibility(inputs, s0, valid, t) if params.visibility else None
    return EMFrame(s0, valid, vis)


# ------------------------------------------------------------------------- step 4: EM
def frame_stalled(frame: EMFrame, em) -> bool:
    """Whether frame's last iteration has stalled: its step lowered the EM objective (the
    energy it logs, under that iteration's warps) by at most ``em.tolerance`` of it, or
    moved its strands less than ``em.stop_change_m`` on average."""
    if not frame.history:
        return False
    h = frame.history[-1]
    if h.get("converged"):
        return True
    if "before" in h and h["before"] - h["energy"] <= em.tolerance * abs(h["before"]):
        return True
    return frame.last_change < em.stop_change_m


def window_converged(sources: dict, pass_index: int, em) -> bool:
    """Whether every frame of the window has stalled (:func:`frame_stalled`) in the
    previous iteration, which is iteration ``pass_index − 1 >= em.min_iterations``."""
    if pass_index - 1 < em.min_iterations:
        return False
    return all(frame_stalled(s, em) for s in sources.values())


def em_frame_pass(inputs, t: int, sources: dict, field_of_t, params,
                  pass_index: int) -> tuple[EMFrame, dict]:
    """One EM iteration of frame ``t`` (§5.3): E-step over its window, then M-step.

    Parameters
    ----------
    inputs : SequenceInputs (cameras, path indices, roots, head pose, visibility).
    t : int, the capture's frame number.
    sources : ``{frame: EMFrame}``, the previous iteration (or S_0) of every frame of
        t + ``params.em.deltas`` inside the sequence (t included).
    field_of_t : (VoxelGrid, (X, Y, Z, 3) array), frame t's direction field.
    params : SpacetimeParams (``em``, ``visibility``, ``visibility_refresh_m``,
        ``warm_start``).
    pass_index : int, this iteration, from 1.

    Returns
    -------
    EMFrame (its ``history`` extended by this iteration), seconds (``e_step``, ``m_step``,
    ``visibility``).
    """
    from ..predict.predict import predict_strands

    em = params.em
    own = sources[t]
    secs = {"e_step": 0.0, "m_step": 0.0, "visibility": 0.0}
    if window_converged(sources, pass_index, em):
        entry = {**own.history[-1], "change": 0.0, "converged": True, "refreshed": False}
        return EMFrame(own.strands, own.valid, own.visibility, own.vis_moved,
                       own.history + [entry]), secs
    clock = time.perf_counter()
    N, K = own.strands.shape[:2]
    r = inputs.roots_world(t)
    deltas = [int(d) for d in em.deltas]
    w_all = gaussian_weights(deltas, em.sigma)
    use = [(d, w) for d, w in zip(deltas, w_all) if t + d in sources]
    stack = np.full((len(use), N, K, 3), np.nan)
    present = np.zeros((len(use), N), bool)
    for j, (d, _) in enumerate(use):
        src = sources[t + d]
        ok = src.valid.copy()
        if not ok.any():
            continue
        if d == 0:
            stack[j, ok] = src.strands[ok]
        else:
            stack[j, ok] = _warp(predict_strands, inputs, src, ok, t + d, t, r, own, params)
        present[j] = ok
    weights = [w for _, w in use]
    avg, filled = e_step_average(stack, weights, present)
    spread = e_step_spread(stack, weights, present, avg)[filled]
    secs["e_step"] = time.perf_counter() - clock
    clock = time.perf_counter()
    grid, fld = field_of_t
    fld = np.asarray(fld, np.float32)
    x = np.full((N, K, 3), np.nan)
    terms = {"energy": 0.0, "before": 0.0, "eq7": 0.0, "direction": 0.0, "data": 0.0,
             "ribbon": 0.0, "spread": 0.0, "start": 0.0, "kept": 0}
    if filled.any():
        x[filled], terms = _m_step_frame(inputs, t, avg[filled], spread, r[filled],
                                         own.strands[filled], own.valid[filled], grid, fld, em)
    both = filled & own.valid
    change = (float(np.linalg.norm(x[both] - own.strands[both], axis=2).mean())
              if both.any() else 0.0)
    secs["m_step"] = time.perf_counter() - clock
    clock = time.perf_counter()
    x = x.astype(np.float32)
    moved = own.vis_moved + change
    vis, refreshed = own.visibility, False
    if params.visibility and (moved > params.visibility_refresh_m or vis is None
                              or not np.array_equal(filled, own.valid)):
        vis, moved, refreshed = _visibility(inputs, x, filled, t), 0.0, True
    secs["visibility"] = time.perf_counter() - clock
    entry = {**terms, "change": change, "converged": False, "refreshed": refreshed,
             "strands": int(filled.sum())}
    return EMFrame(x, filled, vis, moved if params.visibility else 0.0,
                   own.history + [entry]), secs


def _m_step_frame(inputs, t: int, target, spread, roots, previous, had_previous, grid, fld,
                  em) -> tuple[np.ndarray, dict]:
    """The M-step of frame t's filled strands, judged by the EM objective.

    Each strand's objective under this iteration's warps is ``J = Σ_Δ w_Δ ‖x − ξ_{t+Δ,t}‖²
    = spread + ‖x − ξ*‖²``, plus eq. 7's direction term and the ribbon term (λ Σ ρ_i, with
    ``em.ribbon_weight`` > 0 and ``inputs.ribbons``). With ``em.descent`` a strand keeps its
    previous estimate where the M-step's result has a higher J, so the frame's J under the
    current warps never rises (``before`` ≥ ``energy``).

    Returns the (M, K, 3) strands and the terms summed over them (m²; ``kept`` counts the
    strands that kept their previous estimate)."""
    ribbons = None
    if em.ribbon_weight > 0 and getattr(inputs, "ribbons", None) is not None:
        from .ribbon_term import RibbonPoints

        ribbons = RibbonPoints.from_ribbons(inputs.ribbons(t), em.ribbon_term())
    # the strands alone: their energy is scored term by term just below
    x = m_step_solve(target, grid, fld, roots, em.alpha_direction, em.m_iterations,
                     ribbons=ribbons)
    new = m_step_terms(x, target, grid, fld, em.alpha_direction, ribbons=ribbons)
    total = new["total"] + spread
    before = total.copy()
    keep = np.zeros(len(x), bool)
    if had_previous.any():
        prev = np.asarray(previous[had_previous], np.float64)
        prev[:, 0] = roots[had_previous]
        old = m_step_terms(prev, target[had_previous], grid, fld, em.alpha_direction,
                           ribbons=ribbons)
        before[had_previous] = old["total"] + spread[had_previous]
    if em.descent and had_previous.any():
        worse = total[had_previous] > before[had_previous]
        keep[np.flatnonzero(had_previous)[worse]] = True
        x[keep] = prev[worse]
        for k in new:
            new[k][keep] = old[k][worse]
        total = np.minimum(total, before)
    start = m_step_energy(target, target, grid, fld, em.alpha_direction, ribbons=ribbons)
    terms = {"energy": float(total.sum()), "before": float(before.sum()),
             "eq7": float((new["direction"] + new["data"]).sum()),
             "direction": float(new["direction"].sum()), "data": float(new["data"].sum()),
             "ribbon": float(new["ribbon"].sum()), "spread": float(spread.sum()),
             "start": float(start.sum()), "kept": int(keep.sum())}
    return x, terms


def _warp(predict_strands, inputs, src: EMFrame, ok, t_from: int, t_to: int, roots_to,
          own: EMFrame, params) -> np.ndarray:
    """Strands ``src.strands[ok]`` of ``t_from`` warped to ``t_to`` (§4.2, roots held at
    ``roots_to[ok]``), resampled uniformly: (M, K, 3) float64."""
    from ..predict.predict import PredictionParams

    vis = None if src.visibility is None or not params.visibility else src.visibility[:, ok]
    head = inputs.head_motion(t_from, t_to)
    strands = np.asarray(src.strands[ok], np.float64)
    start = None
    if params.warm_start:
        # frame t's current strands where it has them, else the source moved with the head
        # (where the solve would start anyway)
        R, T = head
        start = strands @ np.asarray(R).T + np.asarray(T)
        mine = own.valid[ok]
        start[mine] = own.strands[ok][mine]
        start[:, 0] = roots_to[ok]
    out, _ = predict_strands(strands, t_from, t_to, inputs.cameras, inputs.path_indices, vis,
                             PredictionParams(max_iterations=params.em.warp_iterations),
                             fix_root=np.asarray(roots_to[ok], np.float64), head_motion=head,
                             start=start)
    res = resample_uniform(out)
    res[:, 0] = roots_to[ok]
    return res
