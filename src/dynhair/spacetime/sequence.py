"""§5 over a whole sequence: ribbons → warped ribbons → per-frame strands → length correction
→ EM → the dynamic strands, resumable.

:func:`reconstruct_sequence` is §5 as a function of arrays and callables (no pipeline, no
capture), for library users: a short local driver over the per-frame steps of
:mod:`dynhair.spacetime.steps` — the same functions the pipeline's ``spacetime_*`` stages
run as frame tasks on a cluster (:mod:`dynhair.stages.spacetime`). Each step's result for
a frame goes to one file of the work folder, written atomically, so a killed run resumes
where it stopped:

1. ``work/grow/f<t>.npz`` per frame (:func:`~dynhair.spacetime.steps.grow_frame`: the
   neighbours' ribbons warped to t, the fields, the grown strands; ``work/base/`` the
   per-frame baseline);
2. ``work/lengths.npz``: each strand's preferred length (§5.2);
3. ``work/em/p00_f<t>.npz``: S_0 (:func:`~dynhair.spacetime.steps.initial_strands`), then
   ``p<i>_f<t>.npz`` per EM iteration i (:func:`~dynhair.spacetime.steps.em_frame_pass`);
   iteration i − 2's files are deleted once iteration i is complete (two iterations on
   disk at most);
4. the result streamed into the ``dynhair-dynamic-strands/1`` store
   (:class:`dynhair.export.store.DynamicStrandsWriter`, resumable: only missing frames are
   written again).

``work/state.json`` holds a hash of the parameters, the tag and the roots; a work folder
made with others is discarded.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .em import EMParams
from .frame import GrowParams
from .lengths import preferred_lengths
from .regrow import RegrowParams, preferred_with_regrown, reference_frame, regrown_of
from .steps import (
    EMFrame,
    GrownFrame,
    corrected_strands,
    em_frame_pass,
    grow_frame,
    initial_strands,
)
from .warping import RibbonSet

__all__ = ["SpacetimeParams", "SequenceInputs", "reconstruct_sequence", "sequence_summary",
           "write_store"]


@dataclass(frozen=True)
class SpacetimeParams:
    """Parameters of §5 over a sequence.

    Attributes
    ----------
    grow : GrowParams, §5.1–§5.2 per frame (voxel, step, d_bound, K of the grown strands).
    em : EMParams, §5.3.
    warp_deltas : ribbon-warping offsets (paper: −2, −1, 1, 2; () = no warping).
    warp_min_paths : fewest intersecting paths per isocurve (paper: 5).
    warp_whole_ribbon : keep a warped ribbon only if all its isocurves have them (paper).
    warp_points : points per warped isocurve.
    points : K of the output strands (evenly spaced by arc length, root to tip).
    visibility : use hair/head occlusion (``visibility`` callable of the inputs) when
        collecting paths, for the warps of §5.1 and §5.3.
    baseline : also write the per-frame baseline (own ribbons only, no warping, no EM).
    hull : let strands grow in the visual hull of the hair masks too (``inputs.hull``).
    visibility_refresh_m : an EM iteration recomputes its strands' visibility only once they
        have moved this far (mean over strands, metres, summed over the iterations since it
        was last computed); below it, the next iteration reads the stored one.
    warm_start : the E-step's warps start from frame t's current strands (when
        :func:`dynhair.predict.predict.predict_strands` takes ``start=``).
    regrow : RegrowParams of the second growing pass (:mod:`dynhair.spacetime.regrow`, on
        the reference frame, carried to the others), or None: the field-grown strands only.
    """

    grow: GrowParams = GrowParams()
    em: EMParams = EMParams()
    warp_deltas: tuple = (-2, -1, 1, 2)
    warp_min_paths: int = 5
    warp_whole_ribbon: bool = True
    warp_points: int = 12
    points: int = 32
    visibility: bool = True
    baseline: bool = False
    hull: bool = True
    visibility_refresh_m: float = 0.001
    warm_start: bool = True
    regrow: RegrowParams | None = RegrowParams()

    def digest(self) -> str:
        text = json.dumps(asdict(self), sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass
class SequenceInputs:
    """What :func:`reconstruct_sequence` reads, as callables (nothing loaded up front).

    Attributes
    ----------
    num_frames : int, T (frames ``first_frame`` … ``first_frame + T - 1`` of the capture).
    ribbons : ``ribbons(t) -> RibbonSet``, frame t's directed ribbons.
    (Every callable and the path indices take the capture's frame numbers ``t``; the
    checkpoints and the output store count from 0 = ``first_frame``.)
    roots_head : (N, 3) float, scalp roots in head coordinates, metres.
    root_dirs_head : (N, 3) float, their unit growth directions, head coordinates.
    head_pose : ``head_pose(t) -> (R (3, 3), T (3,))`` head → world.
    cameras : list of Camera (the views' order).
    path_indices : list (per view) of PathIndex or [PathIndex per slice direction].
    head_vertices : (V, 3) float head mesh, head coordinates (or None).
    head_faces : (F, 3) int (or None).
    fps : float.
    hull : ``hull(t) -> HairHull`` (:class:`dynhair.spacetime.hull.HairHull`, the frame's
        hair masks) or None.
    first_frame : int, the capture's frame number of the first frame.
    hair_fibres : float or None, how many fibres the whole hair has: a subset of N strands
        then occludes as the whole hair (each drawn ``hair_fibres / N`` fibres wide,
        :func:`dynhair.geometry.visibility.strand_visibility`); None: one fibre each.
    """

    num_frames: int
    ribbons: Callable
    roots_head: np.ndarray
    root_dirs_head: np.ndarray
    head_pose: Callable
    cameras: list
    path_indices: list
    head_vertices: np.ndarray | None = None
    head_faces: np.ndarray | None = None
    fps: float = 120.0
    hull: Callable | None = None
    first_frame: int = 0
    extra: dict = field(default_factory=dict)
    hair_fibres: float | None = None

    def head_motion(self, t_from: int, t_to: int):
        """(R, T) moving a point on the head from frame ``t_from`` to ``t_to``, world."""
        R0, T0 = self.head_pose(t_from)
        R1, T1 = self.head_pose(t_to)
        R = R1 @ R0.T
        return R, T1 - R @ T0

    def roots_world(self, t: int) -> np.ndarray:
        R, T = self.head_pose(t)
        return self.roots_head @ R.T + T

    def visibility(self, strands, t: int) -> np.ndarray:
        """(V, N, K) bool: which points each view sees at frame t (hair and head occlusion)."""
        from ..geometry.visibility import strand_visibility

        head = None
        if self.head_vertices is not None:
            R, T = self.head_pose(t)
            head = self.head_vertices @ R.T + T
        return strand_visibility(self.cameras, strands, head, self.head_faces,
                                 hair_fibres=self.hair_fibres)


def _write_state(path: Path, state: dict) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(state, indent=1))
    os.replace(tmp, path)


def _open_work(work: Path, digest: str, stores) -> dict:
    """The work folder's state, the folder (and the stores) cleared if made otherwise."""
    from ..export.store import partial_store_path

    state_file = work / "state.json"
    state = json.loads(state_file.read_text()) if state_file.exists() else {}
    if state.get("digest") != digest:
        shutil.rmtree(work, ignore_errors=True)
        for store in (s for s in stores if s is not None):
            for p in (store, partial_store_path(store)):
                if Path(p).exists():
                    shutil.rmtree(p)
        state = {"digest": digest, "seconds": {}}
    for sub in ("grow", "base", "em"):
        (work / sub).mkdir(parents=True, exist_ok=True)
    _write_state(state_file, state)
    return state


def reconstruct_sequence(inputs: SequenceInputs, work_dir, strands_path,
                         baseline_path=None, params: SpacetimeParams = SpacetimeParams(),
                         log: Callable | None = None, tag: str = "") -> dict:
    """§5 on a sequence: the dynamic strands, resumable (module docstring).

    Parameters
    ----------
    inputs : SequenceInputs.
    work_dir : path, checkpoints (kept between runs; remove when done).
    strands_path : path, the output ``.zarr`` store (``dynhair-dynamic-strands/1``,
        T × N × ``params.points``).
    baseline_path : path or None, the per-frame baseline's store.
    params : SpacetimeParams.
    log : callable ``log(str)`` or None.
    tag : str, identifies the inputs (e.g. the upstream stages' cache keys): checkpoints
        made with another tag or other parameters are discarded, and so are the stores.

    Returns
    -------
    dict (:func:`sequence_summary`): ``seconds`` per step (``warp``, ``fields``, ``grow``,
    ``lengths``, ``e_step``, ``m_step``, ``visibility``, ``write``, in total over the
    sequence, as computed: a resumed run counts the resumed steps' seconds again),
    ``seconds_per_frame``, ``em`` (per iteration: energies, changes, terms; iterations),
    ``warp`` (isocurves tried and kept per Δ, summed), ``grown``, ``valid``, ``frames``,
    ``strands``, ``points``.

    References
    ----------
    Xu et al. 2014, §5.1–§5.3.
    """
    say = log or (lambda _m: None)
    work = Path(work_dir)
    roots_digest = hashlib.sha256(np.ascontiguousarray(inputs.roots_head, np.float64)
                                  .tobytes()).hexdigest()[:16]
    state = _open_work(work, f"{params.digest()}:{tag}:roots={roots_digest}",
                       (strands_path, baseline_path))
    T, t0 = int(inputs.num_frames), int(inputs.first_frame)
    frames = range(t0, t0 + T)
    secs = state["seconds"]

    def add(times: dict):
        for k, v in times.items():
            secs[k] = secs.get(k, 0.0) + v
        _write_state(work / "state.json", state)

    # 1. per frame: warp the neighbours' ribbons, fields, grow
    reach = max([abs(int(d)) for d in params.warp_deltas] or [0])
    window: dict[int, RibbonSet] = {}
    warp_cache: dict = {}              # each source frame's isocurves and visibility, once
    for t in frames:
        path = work / "grow" / f"f{t:06d}.npz"
        if path.exists():
            continue
        for f in [f for f in window if f < t - reach]:
            del window[f]
        for f in range(max(t0, t - reach), min(t0 + T, t + reach + 1)):
            if f not in window:
                window[f] = inputs.ribbons(f)
        grown, base, times = grow_frame(inputs, t, params, window, warp_cache)
        if base is not None:
            base.save(work / "base" / f"f{t:06d}.npz")
        grown.save(path)
        add(times)
        say(f"frame {t}: {int((grown.valid >= 2).sum())}/{len(grown.valid)} strands grown")
    # 2. preferred lengths; 3. S_0
    clock = time.perf_counter()
    summaries = [GrownFrame.load(work / "grow" / f"f{t:06d}.npz", strands=False, field=False)
                 for t in frames]               # lengths, valid counts and warp counts only
    ref = reference_frame(t0, T)
    regrown = (regrown_of(GrownFrame.load(work / "grow" / f"f{ref:06d}.npz", field=False), ref)
               if params.regrow is not None else None)
    pref = preferred_with_regrown(preferred_lengths(np.stack([g.lengths for g in summaries])),
                                  regrown)
    for t in frames:
        path = work / "em" / f"p00_f{t:06d}.npz"
        if not path.exists():
            grown = GrownFrame.load(work / "grow" / f"f{t:06d}.npz", field=False)
            initial_strands(inputs, t, grown, pref, params, regrown).save(path)
    add({"lengths": time.perf_counter() - clock})
    # 4. EM, one iteration (pass) at a time over every frame
    deltas = [int(d) for d in params.em.deltas]
    for p in range(1, params.em.max_iterations + 1):
        def em_file(q, t):
            return work / "em" / f"p{q:02d}_f{t:06d}.npz"

        todo = [t for t in frames if not em_file(p, t).exists()]
        prev = {}
        for t in todo:
            for f in [f for f in prev if f < t + min(deltas)]:
                del prev[f]
            for f in (t + d for d in deltas if t0 <= t + d < t0 + T):
                if f not in prev:
                    prev[f] = EMFrame.load(em_file(p - 1, f))
            grown = GrownFrame.load(work / "grow" / f"f{t:06d}.npz", strands=False)
            res, times = em_frame_pass(inputs, t, prev, (grown.grid, grown.direction),
                                       params, p)
            res.save(em_file(p, t))
            add(times)
        for t in (frames if p >= 2 else ()):
            em_file(p - 2, t).unlink(missing_ok=True)    # superseded: iteration p is complete
        if todo:
            e = [EMFrame.load(em_file(p, t)).history[-1] for t in frames]
            say(f"EM iteration {p}: energy {sum(h['energy'] for h in e):.6g} m² (before the "
                f"M-step {sum(h.get('before', 0.0) for h in e):.6g}), E-step spread "
                f"{sum(h['spread'] for h in e):.6g} m², mean change "
                f"{1000 * np.mean([h['change'] for h in e]):.3f} mm, "
                f"{sum(h['converged'] for h in e)}/{T} frames converged")
    last = [EMFrame.load(work / "em" / f"p{params.em.max_iterations:02d}_f{t:06d}.npz")
            for t in frames]
    # 5. the stores
    clock = time.perf_counter()
    attrs = {"producer": "dynhair.spacetime", "first_frame": t0,
             "params": json.loads(json.dumps(asdict(params), default=str))}
    write_store(strands_path, [lambda i=i: (last[i].strands, last[i].valid) for i in range(T)],
                inputs.roots_head, inputs.fps, {**attrs, "what": "final"})
    if params.baseline and baseline_path is not None:
        bpref = preferred_lengths(np.stack([GrownFrame.load(work / "base" / f"f{t:06d}.npz",
                                                            strands=False).lengths
                                            for t in frames]))

        def base_frame(t):
            return corrected_strands(GrownFrame.load(work / "base" / f"f{t:06d}.npz"), bpref,
                                     params.points)

        write_store(baseline_path, [lambda t=t: base_frame(t) for t in frames],
                    inputs.roots_head, inputs.fps, {**attrs, "what": "per_frame"})
    add({"write": time.perf_counter() - clock})
    grown_share = float(np.mean([(g.valid >= 2).mean() for g in summaries]))
    return sequence_summary(secs, [e.history for e in last], [g.warp for g in summaries],
                            grown_share, [e.valid for e in last], int(params.points))


def write_store(path, frames: list, roots_head, fps: float, attrs: dict,
                fresh: bool = False) -> None:
    """Write ``frames`` (callables ``() -> ((N, K, 3) strands, (N,) bool valid)``, frame 0
    first) into a ``dynhair-dynamic-strands/1`` store at ``path``: written beside its final
    name and renamed into place once complete, so a killed write leaves nothing there that
    looks finished, and the next call resumes the missing frames. A complete store at
    ``path`` is kept, unless ``fresh`` (then it and any partial store are written anew)."""
    from ..export.store import DynamicStrandsWriter, commit_store, partial_store_path

    if fresh:
        for p in (Path(path), partial_store_path(path)):
            if p.exists():
                shutil.rmtree(p)
    if Path(path).exists():
        return
    T = len(frames)
    pos0, _ = frames[0]()
    N, K = pos0.shape[:2]
    tmp = partial_store_path(path)
    with DynamicStrandsWriter(tmp, T, N, K, np.asarray(roots_head, np.float64), fps, attrs,
                              resume=True) as w:
        for t in w.missing_frames:
            pos, ok = frames[int(t)]()
            pos = np.asarray(pos, np.float32).copy()
            pos[~ok] = np.nan
            w.write_frame(int(t), pos, np.where(ok, K, 0).astype(np.int16))
    commit_store(tmp, path)


def sequence_summary(seconds: dict, histories: list, warp: list, grown: float, valid: list,
                     points: int) -> dict:
    """The summary of §5 (what ``read_spacetime_summary``'s callers read).

    Parameters
    ----------
    seconds : ``{step: seconds}`` summed over the frames.
    histories : per frame, :attr:`~dynhair.spacetime.steps.EMFrame.history` of its last
        iteration (one entry per EM iteration).
    warp : per frame, ``{Δ: [tried, kept]}``.
    grown : share of strands that grew ≥ 2 points.
    valid : per frame, (N,) bool of the final strands.
    points : K.

    ``em``'s lists (``energies``, ``changes``, ``terms``) hold one entry per EM iteration
    that ran, ``iterations`` of them: up to the last pass in which some frame was not a
    copy of its input (a frame whose window has converged copies it); ``passes`` counts
    the passes, copies included (``EMParams.max_iterations``).
    """
    T = len(histories)
    passes = max((len(h) for h in histories), default=0)
    per_pass = [[h[i] for h in histories if len(h) > i] for i in range(passes)]
    # the iterations that ran: up to the last pass in which a frame was not a copy
    moving = [i for i, hs in enumerate(per_pass) if not all(e["converged"] for e in hs)]
    per_it = per_pass[:(max(moving) + 1) if moving else 0]
    warp_sum: dict = {}
    for w in warp:
        for d, (tried, kept) in w.items():
            s = warp_sum.setdefault(str(d), [0, 0])
            s[0] += tried
            s[1] += kept
    terms = [{k: float(sum(e.get(k, 0.0) for e in hs)) for k in
              ("energy", "before", "eq7", "direction", "data", "ribbon", "spread", "start")}
             for hs in per_it]
    for tm, hs in zip(terms, per_it):
        tm["converged_frames"] = int(sum(e["converged"] for e in hs))
        tm["visibility_refreshed"] = int(sum(e["refreshed"] for e in hs))
        tm["kept"] = int(sum(e.get("kept", 0) for e in hs))
    n = len(valid[0]) if valid else 0
    return {"seconds": dict(seconds),
            "seconds_per_frame": {k: v / max(T, 1) for k, v in seconds.items()},
            "em": {"energies": [t["energy"] for t in terms],
                   "changes": [float(np.mean([e["change"] for e in hs])) for hs in per_it],
                   "terms": terms,
                   "iterations": len(per_it), "passes": passes},
            "warp": warp_sum, "frames": T, "strands": n, "points": points,
            "grown": grown, "valid": float(np.mean([v.mean() for v in valid])) if valid else 0.0}
