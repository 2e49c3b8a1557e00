"""§5 over a whole sequence: ribbons → warped ribbons → per-frame strands → length correction
→ EM → the dynamic strands, streamed and resumable.

:func:`reconstruct_sequence` is the spacetime stage's work, as a function of arrays and
callables (no pipeline, no capture). It runs in passes over the frames, each pass keeping
only a window of frames in memory and checkpointing into a work folder, so a killed run
resumes where it stopped:

1. **per frame** t (§5.1–§5.2): ribbons of t − 2..t + 2 (a sliding window), the neighbours'
   warped to t (:func:`dynhair.spacetime.warping.warp_ribbons`), the direction and distance
   fields and one strand from every root (:func:`dynhair.spacetime.frame.frame_strands`,
   warm-started from t − 1's field); the same from t's own ribbons alone for the per-frame
   baseline. The direction field goes to ``work/fields/f<t>.npz`` (the EM reads it back one
   frame at a time), the grown strands to ``work/grown*.npy`` (memory-mapped).
2. **length correction** (§5.2): each strand's mean length over the sequence; longer frames
   trimmed (:func:`dynhair.spacetime.lengths.trim_strands`); every strand then resampled to
   ``points`` points evenly by arc length (``work/s0.npy``; the baseline to its store).
3. **EM** (§5.3): :func:`dynhair.spacetime.em.optimize_sequence`, one iteration at a time,
   each checkpointed (``work/em_*.npy`` and ``work/state.json``: energies, valid).
4. the result is streamed into the ``dynhair-dynamic-strands/1`` store
   (:class:`dynhair.export.store.DynamicStrandsWriter`, resumable: only missing frames are
   written again).

A pass whose checkpoint is complete is skipped; ``work/state.json`` holds a hash of the
parameters, and a work folder made with other parameters is discarded.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from .em import EMParams, make_warp, optimize_sequence
from .frame import GrowParams, frame_strands
from .grid import VoxelGrid
from .lengths import preferred_lengths, strand_lengths, trim_strands
from .warping import RibbonSet, warp_ribbons

__all__ = ["SpacetimeParams", "SequenceInputs", "reconstruct_sequence"]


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
    """

    grow: GrowParams = GrowParams()
    em: EMParams = EMParams()
    warp_deltas: tuple = (-2, -1, 1, 2)
    warp_min_paths: int = 5
    warp_whole_ribbon: bool = True
    warp_points: int = 12
    points: int = 32
    visibility: bool = True
    baseline: bool = True
    hull: bool = True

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
        return strand_visibility(self.cameras, strands, head, self.head_faces)


def _atomic_save_npz(path: Path, **arrays) -> None:
    tmp = path.with_name(f".{path.stem}.tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, path)


def _write_state(path: Path, state: dict) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(state, indent=1))
    os.replace(tmp, path)


def _memmap(path: Path, shape, fill=np.nan, dtype=np.float32):
    """An ``.npy`` memory map of ``shape``: reopened if it exists with that shape, else new."""
    if path.exists():
        m = np.load(path, mmap_mode="r+")
        if m.shape == tuple(shape) and m.dtype == dtype:
            return m
        del m
    m = np.lib.format.open_memmap(path, mode="w+", dtype=dtype, shape=tuple(shape))
    m[...] = fill
    return m


def _resample_valid(strands, valid, k: int) -> np.ndarray:
    """(N, K', 3) strands with ``valid`` leading points → (N, k, 3), NaN where valid < 2."""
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


def reconstruct_sequence(inputs: SequenceInputs, work_dir, strands_path,
                         baseline_path=None, params: SpacetimeParams = SpacetimeParams(),
                         log: Callable | None = None, tag: str = "") -> dict:
    """§5 on a sequence: the dynamic strands, streamed and resumable (module docstring).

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
    dict: ``seconds`` per step (``warp``, ``fields``, ``grow``, ``lengths``, ``e_step``,
    ``m_step``, ``write``, in total over the sequence), ``em`` (energies, changes,
    iterations), ``warp`` (isocurves tried and kept per Δ, summed), ``grown`` (share of
    strands that grew ≥ 2 points, final and baseline), ``frames``, ``strands``.

    References
    ----------
    Xu et al. 2014, §5.1–§5.3.
    """
    from ..export.store import DynamicStrandsWriter, commit_store, partial_store_path

    say = log or (lambda _m: None)
    work = Path(work_dir)
    work.mkdir(parents=True, exist_ok=True)
    state_file = work / "state.json"
    # the roots are part of what a checkpoint depends on: another root subset (--strands)
    # with the same parameters must not resume from these arrays
    roots_digest = hashlib.sha256(np.ascontiguousarray(inputs.roots_head, np.float64)
                                  .tobytes()).hexdigest()[:16]
    digest = f"{params.digest()}:{tag}:roots={roots_digest}"
    state = json.loads(state_file.read_text()) if state_file.exists() else {}
    if state.get("digest") != digest:
        shutil.rmtree(work)
        work.mkdir(parents=True)
        for store in (strands_path, baseline_path):
            for p in ((store, partial_store_path(store)) if store is not None else ()):
                if Path(p).exists():
                    shutil.rmtree(p)
        state = {"digest": digest, "frames_done": [], "seconds": {}, "warp": {},
                 "em": {"energies": [], "changes": []}}
    (work / "fields").mkdir(exist_ok=True)
    T = int(inputs.num_frames)
    t0 = int(inputs.first_frame)
    roots_head = np.asarray(inputs.roots_head, np.float64)
    dirs_head = np.asarray(inputs.root_dirs_head, np.float64)
    N, Kg, K = len(roots_head), int(params.grow.max_points), int(params.points)
    secs = state["seconds"]

    def add(name, s):
        secs[name] = secs.get(name, 0.0) + s

    vis = inputs.visibility if params.visibility else None
    # ---------------------------------------------------------------- pass 1: per frame
    grown = _memmap(work / "grown.npy", (T, N, Kg, 3))
    grown_valid = _memmap(work / "grown_valid.npy", (T, N), 0, np.int16)
    base = base_valid = None
    if params.baseline:
        base = _memmap(work / "base.npy", (T, N, Kg, 3))
        base_valid = _memmap(work / "base_valid.npy", (T, N), 0, np.int16)
    done = set(state["frames_done"])
    window: dict[int, RibbonSet] = {}
    prev_field = prev_base = None
    reach = max([abs(int(d)) for d in params.warp_deltas] or [0])
    for t in range(T):
        if t in done:
            prev_field = None
            continue
        clock = time.perf_counter()
        at = t0 + t                                    # the capture's frame number
        for f in [f for f in window if f < at - reach]:
            del window[f]
        for f in range(max(t0, at - reach), min(t0 + T, at + reach + 1)):
            if f not in window:
                window[f] = inputs.ribbons(f)
        hull = inputs.hull(at) if params.hull and inputs.hull is not None else None
        add("io", time.perf_counter() - clock)
        clock = time.perf_counter()
        if params.warp_deltas:
            rib, stats = warp_ribbons(window, at, inputs.cameras, inputs.path_indices,
                                      deltas=params.warp_deltas,
                                      min_paths=params.warp_min_paths,
                                      whole_ribbon=params.warp_whole_ribbon,
                                      points_per_curve=params.warp_points, visibility=vis,
                                      head_motion=inputs.head_motion, return_stats=True)
            for d, n in stats.tried.items():
                w = state["warp"].setdefault(str(d), [0, 0])
                w[0] += n
                w[1] += stats.kept[d]
        else:
            rib = window[at]
        add("warp", time.perf_counter() - clock)
        R, Th = inputs.head_pose(at)
        roots = roots_head @ R.T + Th
        dirs = dirs_head @ R.T
        head_v = None if inputs.head_vertices is None else inputs.head_vertices @ R.T + Th
        fs = frame_strands(rib.points, rib.offsets, roots, dirs, head_v, inputs.head_faces,
                           params.grow, prev_field, ribbon_confidence=rib.confidence,
                           hull=hull)
        add("fields", fs.seconds.get("grid", 0) + fs.seconds.get("direction", 0)
            + fs.seconds.get("distance", 0))
        add("grow", fs.seconds.get("grow", 0))
        prev_field = fs
        if params.baseline:
            own = window[at]
            fb = frame_strands(own.points, own.offsets, roots, dirs, head_v, inputs.head_faces,
                               params.grow, prev_base, ribbon_confidence=own.confidence,
                               hull=hull)
            add("baseline", sum(fb.seconds.values()))
            prev_base = fb
            base[t] = fb.strands
            base_valid[t] = fb.valid
        clock = time.perf_counter()
        _atomic_save_npz(work / "fields" / f"f{t:06d}.npz", origin=fs.grid.origin,
                         voxel=fs.grid.voxel, shape=np.asarray(fs.grid.shape),
                         direction=fs.direction.astype(np.float16))
        grown[t] = fs.strands
        grown_valid[t] = fs.valid
        grown.flush()
        grown_valid.flush()
        if base is not None:
            base.flush()
            base_valid.flush()
        state["frames_done"].append(t)
        _write_state(state_file, state)
        add("io", time.perf_counter() - clock)
        say(f"frame {at}: {rib.num_curves} isocurves ({int((rib.source != 0).sum())} warped), "
            f"{int((fs.valid >= 2).sum())}/{N} strands grown")

    # ---------------------------------------------------------------- pass 2: lengths
    def corrected(pos, valid, out_path):
        clock = time.perf_counter()
        lengths = np.stack([strand_lengths(pos[t], valid[t]) for t in range(T)])
        pref = preferred_lengths(lengths)
        s0 = _memmap(out_path, (T, N, K, 3))
        for t in range(T):
            trimmed, v = trim_strands(pos[t], valid[t], pref)
            s0[t] = _resample_valid(trimmed, v, K)
        s0.flush()
        add("lengths", time.perf_counter() - clock)
        return s0

    if not state.get("lengths_done"):
        s0 = corrected(grown, grown_valid, work / "s0.npy")
        if params.baseline:
            corrected(base, base_valid, work / "base_s0.npy")
        state["lengths_done"] = True
        _write_state(state_file, state)
    s0 = np.load(work / "s0.npy", mmap_mode="r")

    # ---------------------------------------------------------------- pass 3: EM
    def field_at(t):
        with np.load(work / "fields" / f"f{t:06d}.npz") as z:
            g = VoxelGrid(z["origin"], float(z["voxel"]), tuple(z["shape"]))
            return g, z["direction"].astype(np.float32)

    warp_at = make_warp(inputs.cameras, inputs.path_indices, head_motion=inputs.head_motion,
                        visibility=vis)

    def warp(strands, t_from, t_to, roots_to):    # the EM counts frames from 0 = t0
        return warp_at(strands, t0 + t_from, t0 + t_to, roots_to)

    def roots_world(t):
        return inputs.roots_world(t0 + t)
    em = state["em"]
    bufs = [work / "em_a.npy", work / "em_b.npy"]
    valid_file = work / "em_valid.npy"

    def finite(seq):                       # (T, N) one frame at a time (streams)
        return np.stack([np.isfinite(np.asarray(seq[t])).all(axis=(1, 2)) for t in range(T)])

    valid = np.load(valid_file) if valid_file.exists() and em["energies"] else finite(s0)
    one = replace(params.em, max_iterations=1, min_iterations=1)
    while not em.get("done"):
        it = len(em["energies"])
        src = s0 if it == 0 else np.load(bufs[(it - 1) % 2], mmap_mode="r")
        dst = _memmap(bufs[it % 2], (T, N, K, 3))
        res = optimize_sequence(src, roots_world, field_at, warp, dst, one,
                                valid=valid, log=say)
        dst.flush()
        del dst
        valid = res.valid
        for k in ("e_step", "m_step"):
            add(k, res.seconds[k])
        em["energies"].append(res.energies[0])
        em["changes"].append(res.changes[0])
        with open(valid_file.with_name(".em_valid.tmp"), "wb") as fh:
            np.save(fh, valid)
        os.replace(valid_file.with_name(".em_valid.tmp"), valid_file)
        es = em["energies"]
        stalled = len(es) >= 2 and es[-2] - es[-1] <= params.em.tolerance * abs(es[-2])
        if (len(es) >= params.em.max_iterations
                or (len(es) >= params.em.min_iterations and stalled)):
            em["done"] = True
        _write_state(state_file, state)
    final = np.load(bufs[(len(em["energies"]) - 1) % 2], mmap_mode="r")
    valid = np.load(valid_file)

    # ---------------------------------------------------------------- pass 4: stores
    clock = time.perf_counter()
    attrs = {"producer": "dynhair.spacetime", "first_frame": t0, "params": json.loads(json.dumps(asdict(params),
                                                                             default=str))}

    def write(path, seq, ok, what):
        # written beside its final name and renamed into place once complete: a killed
        # run leaves no store there that looks finished, and the rerun resumes the frames
        if state.get("written", {}).get(what) and Path(path).exists():
            return
        tmp = partial_store_path(path)
        with DynamicStrandsWriter(tmp, T, N, K, roots_head, inputs.fps,
                                  {**attrs, "what": what}, resume=True) as w:
            for t in w.missing_frames:
                pos = np.asarray(seq[t], np.float32).copy()
                v = np.where(ok[t], K, 0).astype(np.int16)
                pos[~ok[t]] = np.nan
                w.write_frame(int(t), pos, v)
        commit_store(tmp, path)
        state.setdefault("written", {})[what] = True
        _write_state(state_file, state)

    write(strands_path, final, valid, "final")
    if params.baseline and baseline_path is not None:
        b = np.load(work / "base_s0.npy", mmap_mode="r")
        write(baseline_path, b, finite(b), "per_frame")
    add("write", time.perf_counter() - clock)
    _write_state(state_file, state)
    return {"seconds": dict(secs), "seconds_per_frame": {k: v / T for k, v in secs.items()},
            "em": {"energies": em["energies"], "changes": em["changes"],
                   "iterations": len(em["energies"])},
            "warp": state["warp"], "frames": T, "strands": N, "points": K,
            "grown": float(np.asarray(grown_valid).astype(np.int64).__ge__(2).mean()),
            "valid": float(valid.mean())}
