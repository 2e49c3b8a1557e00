"""Pipeline adapters of §5: the ``gt_ribbons`` stand-in and the ``spacetime_*`` stages.

Outputs under ``RUN/``::

    gt_ribbons/f<frame:06d>/ribbons.npz   points (P,3), offsets (C+1,), ribbon (C,), confidence (P,)
    spacetime_grow/f<frame>/grown.npz     grown strands (CSR), lengths, direction field, warp
                                          counts (baseline.npz: the per-frame baseline's)
    spacetime_lengths/sequence/lengths.npz  preferred length per strand (§5.2)
    spacetime_init/f<frame>/strands.npz   S_0: trimmed, resampled strands and their visibility
    spacetime_em/p<i>_f<frame>/strands.npz  EM iteration i of the frame (strands, packed
                                          visibility, per-iteration terms); only the last
                                          two iterations keep their files
    spacetime/capture/summary.json        seconds per step, EM terms per iteration, warping
                                          counts, peak memory
    strands.zarr                          dynhair-dynamic-strands/1: the final N × T strands
                                          (attrs ``first_frame``: the capture frame of its
                                          frame 0, for a run over ``--frames A:B``)
    strands_per_frame.zarr                the per-frame baseline (own ribbons, no warping, no
                                          EM; only with ``--baseline``)

``gt_ribbons`` (one task per frame, synthetic / GT captures only) cuts the GT strands that two
views see into directed pieces a few cm long with ~1 mm noise
(:func:`dynhair.synth.gt_ribbons.gt_ribbons`), the ceiling for the real §3 ribbons.

§5 is split into frame tasks that any executor spreads over its workers (a Dask cluster
included), each one step of :mod:`dynhair.spacetime.steps` for one frame:
``spacetime_grow`` (frame, window = the warp reach 2) reads the ribbons of the stage named
by the config (``"ribbons"`` or ``"gt_ribbons"``), the motion paths, the head tracking, the
scalp roots and the hair masks (the frame's visual hull), and grows frame t's strands;
``spacetime_lengths`` (one sequence item, N numbers per frame) the preferred lengths;
``spacetime_init`` (frame) S_0; ``spacetime_em`` (frame, window 3, one pass per EM
iteration: pass i of frame t reads pass i − 1 of t − 3 … t + 3) the E- and M-step; a frame
whose window has converged copies its input. ``spacetime`` writes the stores (beside their
final names, renamed into place when complete) and the summary. Every item is cached and
resumable on its own, so a killed run (or a lost worker) recomputes only the items that
were not finished.
"""

from __future__ import annotations

import json
import shutil
import threading
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from dynhair.pipeline.stage import Item, Stage
from dynhair.spacetime.em import EMParams
from dynhair.spacetime.frame import GrowParams
from dynhair.spacetime.regrow import RegrowParams
from dynhair.spacetime.sequence import SequenceInputs, SpacetimeParams
from dynhair.spacetime.warping import load_ribbons
from dynhair.stages.preprocess import load_head_track, load_mask, load_roots

__all__ = ["GTRibbonsConfig", "SpacetimeConfig", "gt_ribbons_stage", "spacetime_stage",
           "spacetime_stages"]

MOTION_SOURCES = ("paths", "flow", "both")
STAGE_GROW, STAGE_LENGTHS, STAGE_INIT, STAGE_EM = ("spacetime_grow", "spacetime_lengths",
                                                   "spacetime_init", "spacetime_em")
GROWN, BASELINE, LENGTHS, EM_FILE = "grown.npz", "baseline.npz", "lengths.npz", "strands.npz"
RIBBON_SOURCES = {"real": "ribbons", "gt": "gt_ribbons", "ribbons": "ribbons",
                  "gt_ribbons": "gt_ribbons"}


@dataclass(frozen=True)
class GTRibbonsConfig:
    """The GT-ribbons stand-in (issue 17): pieces ``piece_m`` long, ``noise_m`` RMS noise,
    of the GT hair ``min_views`` views see; seeded per frame (``seed + frame``)."""

    piece_m: float = 0.03
    noise_m: float = 0.001
    min_views: int = 2
    seed: int = 0


@dataclass(frozen=True)
class SpacetimeConfig:
    """Config of the ``spacetime`` stage.

    Attributes
    ----------
    ribbons : ``"ribbons"`` (the §3 stage) or ``"gt_ribbons"`` (the stand-in).
    strands : roots used (a seeded subset of the scalp roots; 0 = the count that fits the
        views' resolution, :func:`dynhair.spacetime.budget.default_strand_count`: every root
        at the paper's 1280×720).
    points : K of the output strands.
    seed : subset seed.
    grow : GrowParams (§5.1–§5.2).
    em : EMParams (§5.3).
    warp_deltas, warp_min_paths : §5.1 ribbon warping (paper: ±1, ±2; 5 paths).
    visibility : occlusion-aware path collection for the warps.
    baseline : also write ``RUN/strands_per_frame.zarr`` (a measurement, not the product:
        ``dynhair run --baseline``).
    hull : strands may grow in each frame's visual hull of the hair masks too.
    hull_dilate_px, hull_min_views : the hull's mask dilation (pixels) and the views that
        must see a point as hair (:meth:`dynhair.spacetime.hull.HairHull.from_views`).
    visibility_refresh_m, warm_start : as :class:`~dynhair.spacetime.sequence.SpacetimeParams`.
    hair_fibres : how many fibres the whole hair has, so that the strands grown (a subset)
        occlude as the whole hair in the warps' visibility
        (:attr:`~dynhair.spacetime.sequence.SequenceInputs.hair_fibres`); 0: one fibre per
        strand.
    regrow : the second growing pass (:mod:`dynhair.spacetime.regrow`) on the middle frame of
        the run, or None.
    motion : §4.2 target source of the warps and the E-step: ``"paths"`` (the §4.1 motion
        paths of the ``paths`` stage, the paper's), ``"flow"`` (each view's DIS flow,
        :class:`dynhair.motion.flow.DenseFlow`) or ``"both"``.
    """

    ribbons: str = "ribbons"
    strands: int = 0
    points: int = 32
    seed: int = 0
    grow: GrowParams = GrowParams()
    em: EMParams = EMParams()
    warp_deltas: tuple = (-2, -1, 1, 2)
    warp_min_paths: int = 5
    visibility: bool = True
    baseline: bool = False
    motion: str = "both"
    hull: bool = True
    hull_dilate_px: int = 2
    hull_min_views: int = 3
    visibility_refresh_m: float = 0.001
    warm_start: bool = True
    hair_fibres: int = 0
    regrow: RegrowParams | None = RegrowParams()

    def __post_init__(self):
        if self.motion not in MOTION_SOURCES:
            raise ValueError(f"spacetime motion={self.motion!r}: use one of {MOTION_SOURCES}")
        if self.ribbons not in ("ribbons", "gt_ribbons"):
            raise ValueError(f"spacetime ribbons={self.ribbons!r}: use 'ribbons' (the §3 stage) "
                             f"or 'gt_ribbons' (the GT stand-in, synthetic captures)")
        if self.strands < 0 or self.points < 2:
            raise ValueError(f"spacetime needs strands >= 0 and points >= 2, got "
                             f"{self.strands}, {self.points}")

    def params(self) -> SpacetimeParams:
        return SpacetimeParams(grow=self.grow, em=self.em, warp_deltas=tuple(self.warp_deltas),
                               warp_min_paths=self.warp_min_paths, points=self.points,
                               visibility=self.visibility, baseline=self.baseline,
                               hull=self.hull, visibility_refresh_m=self.visibility_refresh_m,
                               warm_start=self.warm_start, regrow=self.regrow)


def gt_ribbons_stage(item: Item, config: GTRibbonsConfig, ctx, out: Path) -> None:
    """Pipeline function of ``gt_ribbons`` (granularity ``frame``)."""
    from dynhair.static.ribbons import Ribbons, write_ribbons
    from dynhair.synth.gt_ribbons import gt_ribbons, views_seeing

    cap = ctx.capture()
    if cap.ground_truth is None:
        raise ValueError(f"{cap.root / 'capture.json'}: no ground_truth; --ribbons gt needs a "
                         f"synthetic (or GT-annotated) capture, use --ribbons real")
    strands = cap.load_ground_truth(item.frame, item.frame + 1)[0]
    seen = views_seeing(cap, item.frame, strands)
    rng = np.random.default_rng(config.seed + 7919 * item.frame)
    pts, off, rib, conf = gt_ribbons(strands, seen, rng, piece_m=config.piece_m,
                                     noise_m=config.noise_m, min_views=config.min_views)
    write_ribbons(out / "ribbons.npz", Ribbons(pts, off, rib, conf))


def _path_indices(ctx, views, motion: str = "both"):
    """Per view, the §4.2 target sources: path indexes and/or the view's DIS flow."""
    from dynhair.motion import PathIndex
    from dynhair.motion.flow import DenseFlow

    from .motion import read_view_paths

    cap = ctx.capture()
    flows = flow_cache_dir(ctx)
    out = []
    for v in views:
        sources = ([PathIndex.build(p) for p in read_view_paths(ctx.run_dir, v)]
                   if motion in ("paths", "both") else [])
        if motion in ("flow", "both"):
            sources.append(DenseFlow(cap.view(v).source, cache_dir=flows / v))
        out.append(sources)
    return out


def flow_cache_dir(ctx) -> Path:
    """Where §5's items share each view's DIS flows (``RUN/.spacetime_flows/<capture
    fingerprint>/<view>``): every E-step item needs the flows of its window in every pass, so
    each pair is computed once per run and read after (3.6 ms against 44 ms at 640×480). It is
    a cache, not a result: the final ``spacetime`` item removes it (float16 flows of a long
    720p capture would take ~3.7 MB per view·frame·direction)."""
    return (Path(ctx.run_dir) / ".spacetime_flows"
            / (getattr(ctx, "capture_fingerprint", "") or "capture")[:16])


def spacetime_roots(ctx, config: SpacetimeConfig):
    """(roots (N, 3), growth directions (N, 3)) in head coordinates: a seeded subset of the
    scalp roots, ``config.strands`` of them (0: the default count for the views)."""
    from dynhair.spacetime.budget import default_strand_count
    from dynhair.spacetime.roots import root_directions

    cap = ctx.capture()
    scalp = load_roots(ctx.input("scalp_roots"))
    roots, normals = scalp.roots.astype(np.float64), scalp.normals.astype(np.float64)
    face = scalp.face_index
    # strands = 0: the count that fits the views' resolution (dynhair.spacetime.budget)
    count = config.strands or default_strand_count(
        len(roots), [(cap.view(v).camera.width, cap.view(v).camera.height)
                     for v in cap.view_names])
    if count < len(roots):
        pick = np.sort(np.random.default_rng(config.seed).choice(len(roots), count,
                                                                 replace=False))
        roots, normals = roots[pick], normals[pick]
        face = None if face is None else face[pick]
    head = cap.head
    dirs = root_directions(head.vertices, head.faces, roots, normals, head.parting_line,
                           face_index=face)
    return roots, dirs.astype(np.float64)


def spacetime_inputs(ctx, config: SpacetimeConfig, *, roots=None,
                     path_indices=None) -> SequenceInputs:
    """The :class:`SequenceInputs` of a run folder (ribbons, paths, head track, roots).

    ``roots`` (:func:`spacetime_roots`) and ``path_indices`` (per view, the §4.2 target
    sources) are computed unless given."""
    cap = ctx.capture()
    roots, dirs = spacetime_roots(ctx, config) if roots is None else roots
    head = cap.head
    track = load_head_track(ctx.input("head_tracking"))
    R, t = track.R.astype(np.float64), track.t.astype(np.float64)
    stage = config.ribbons
    frames = ctx.frame_range
    views = cap.view_names
    cameras = [cap.view(v).camera for v in views]
    head_v = head.vertices.astype(np.float64)

    def ribbons(f):
        return load_ribbons(ctx.input(stage, Item(frame=f)) / "ribbons.npz")

    def hull(f):
        from dynhair.spacetime.hull import HairHull

        masks = [load_mask(ctx.input("hair_masks", Item(view=v, frame=f))) for v in views]
        return HairHull.from_views(cameras, masks, head_v @ R[f].T + t[f], head.faces,
                                   dilate_px=config.hull_dilate_px,
                                   min_views=config.hull_min_views)

    return SequenceInputs(len(frames), ribbons, roots, dirs,
                          lambda f: (R[f], t[f]), cameras,
                          (_path_indices(ctx, views, config.motion) if path_indices is None
                           else path_indices), head_v,
                          head.faces, cap.fps,
                          hull=hull if config.hull else None, first_frame=frames.start,
                          hair_fibres=float(config.hair_fibres) or None)


_INPUTS_CACHE: dict = {}
_INPUTS_LOCK = threading.Lock()
_THREAD_FLOWS = threading.local()


def _thread_flows(ctx, views, key) -> list:
    """This thread's DIS flow of every view (:class:`dynhair.motion.flow.DenseFlow`), kept
    for its next items: one shared object computes one flow at a time (its lock: OpenCV's
    DIS and the frame decoder are not thread-safe, and two frame items calling one from two
    threads crashed), so each thread has its own and computes side by side. The threads
    (and processes, and Dask workers) share the flows through :func:`flow_cache_dir`."""
    from dynhair.motion.flow import DenseFlow

    held = getattr(_THREAD_FLOWS, "held", None)
    if held is None or held[0] != key:
        cap = ctx.capture()
        flows = flow_cache_dir(ctx)
        _THREAD_FLOWS.held = held = (key, [DenseFlow(cap.view(v).source, cache_dir=flows / v)
                                           for v in views])
    return held[1]


def _cached_inputs(ctx, config: SpacetimeConfig, paths: bool = True) -> SequenceInputs:
    """:func:`spacetime_inputs` of this item: the roots and the path indices are kept per
    process for the items that follow (a worker runs many frames; both are read-only), the
    DIS flows (with their cache) per thread; the ribbons and hull callables read through
    this item's ``ctx``."""
    key = (str(ctx.run_dir), tuple(sorted((k, u.key) for k, u in ctx.upstream.items()
                                          if k in ("scalp_roots", "paths"))),
           repr(config), paths)
    views = ctx.capture().view_names
    with _INPUTS_LOCK:
        if key not in _INPUTS_CACHE:
            if len(_INPUTS_CACHE) >= 2:
                _INPUTS_CACHE.pop(next(iter(_INPUTS_CACHE)))
            indices = (_path_indices(ctx, views, "paths") if paths and config.motion != "flow"
                       else [[] for _ in views])
            _INPUTS_CACHE[key] = (spacetime_roots(ctx, config), indices)
        roots, indices = _INPUTS_CACHE[key]
    if paths and config.motion != "paths":
        indices = [[*p, f] for p, f in zip(indices, _thread_flows(ctx, views, key))]
    return spacetime_inputs(ctx, config, roots=roots, path_indices=indices if paths else [])


def _one_blas_thread(func):
    """Run a §5 item with one BLAS thread: a multi-threaded BLAS sums in an order that
    depends on its thread count, and the items' bytes must not depend on the worker
    (a Dask worker and a local thread give identical strands). The executor runs items
    side by side instead."""
    import functools

    @functools.wraps(func)
    def run(*args):
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1, user_api="blas"):
            return func(*args)
    return run


@_one_blas_thread
def spacetime_grow_stage(item: Item, config: SpacetimeConfig, ctx, out: Path) -> dict:
    """``spacetime_grow`` (frame, window = the warp reach): §5.1–§5.2 of one frame."""
    from dynhair.spacetime.steps import grow_frame

    inputs = _cached_inputs(ctx, config)
    ribbons = {f: inputs.ribbons(f) for f in ctx.window_frames}
    grown, base, secs = grow_frame(inputs, item.frame, config.params(), ribbons)
    grown.save(out / GROWN)
    if base is not None:
        base.save(out / BASELINE)
    return secs


def spacetime_lengths_stage(item: Item, config: SpacetimeConfig, ctx, out: Path) -> dict:
    """``spacetime_lengths`` (sequence): §5.2's preferred length of every strand."""
    import time

    from dynhair.spacetime.lengths import preferred_lengths
    from dynhair.spacetime.regrow import (
        preferred_with_regrown,
        reference_frame,
        regrown_of,
        save_regrown,
    )
    from dynhair.spacetime.steps import GrownFrame

    clock = time.perf_counter()
    folders = [ctx.input(STAGE_GROW, it) for it in ctx.input_items(STAGE_GROW)]
    arrays = {}
    for name, file in (("preferred", GROWN), ("baseline", BASELINE))[:2 if config.baseline else 1]:
        arrays[name] = preferred_lengths(np.stack([
            GrownFrame.load(f / file, strands=False, field=False).lengths for f in folders]))
    if config.regrow is not None:     # the reference frame's second pass, for every S_0
        ref = reference_frame(ctx.frame_range.start, len(ctx.frame_range))
        regrown = regrown_of(GrownFrame.load(ctx.input(STAGE_GROW, Item(frame=ref)) / GROWN,
                                             field=False), ref)
        arrays["preferred"] = preferred_with_regrown(arrays["preferred"], regrown)
        arrays.update(save_regrown(regrown))
    np.savez(out / LENGTHS, **arrays)
    return {"lengths": time.perf_counter() - clock}


@_one_blas_thread
def spacetime_init_stage(item: Item, config: SpacetimeConfig, ctx, out: Path) -> dict:
    """``spacetime_init`` (frame): S_0 of one frame (trimmed, resampled, its visibility)."""
    import time

    from dynhair.spacetime.steps import GrownFrame, initial_strands

    clock = time.perf_counter()
    from dynhair.spacetime.regrow import load_regrown

    inputs = _cached_inputs(ctx, config, paths=False)
    with np.load(ctx.input(STAGE_LENGTHS) / LENGTHS) as z:
        pref = z["preferred"]
        regrown = load_regrown(z)
    grown = GrownFrame.load(ctx.input(STAGE_GROW) / GROWN, field=False)
    initial_strands(inputs, item.frame, grown, pref, config.params(), regrown).save(
        out / EM_FILE)
    return {"lengths": time.perf_counter() - clock}


@_one_blas_thread
def spacetime_em_stage(item: Item, config: SpacetimeConfig, ctx, out: Path) -> dict:
    """``spacetime_em`` (frame, window 3, one pass per EM iteration): §5.3 of one frame."""
    from dynhair.spacetime.steps import EMFrame, GrownFrame, em_frame_pass

    inputs = _cached_inputs(ctx, config)
    t = item.frame
    frames = [t + int(d) for d in config.em.deltas if t + int(d) in ctx.frame_range]
    if ctx.pass_index == 1:
        sources = {f: EMFrame.load(ctx.input(STAGE_INIT, Item(frame=f)) / EM_FILE)
                   for f in frames}
    else:
        sources = {f: EMFrame.load(ctx.previous(Item(frame=f)) / EM_FILE) for f in frames}
    grown = GrownFrame.load(ctx.input(STAGE_GROW) / GROWN, strands=False)
    res, secs = em_frame_pass(inputs, t, sources, (grown.grid, grown.direction),
                              config.params(), ctx.pass_index)
    res.save(out / EM_FILE)
    return secs


def spacetime_stage(item: Item, config: SpacetimeConfig, ctx, out: Path) -> None:
    """Pipeline function of ``spacetime`` (capture): the stores and the summary of §5."""
    import resource
    import time

    from dynhair.pipeline.runner import read_manifest
    from dynhair.spacetime.sequence import sequence_summary, write_store
    from dynhair.spacetime.steps import EMFrame, GrownFrame, corrected_strands

    clock = time.perf_counter()
    run = Path(ctx.run_dir)
    frames = list(ctx.frame_range)
    cap = ctx.capture()
    roots = spacetime_roots(ctx, config)[0]
    em_dirs = [ctx.input(STAGE_EM, Item(frame=t)) for t in frames]
    grow_dirs = [ctx.input(STAGE_GROW, Item(frame=t)) for t in frames]
    params = config.params()
    attrs = {"producer": "dynhair.spacetime", "first_frame": frames[0],
             "params": json.loads(json.dumps(asdict(params), default=str))}

    def final(i):
        e = EMFrame.load(em_dirs[i] / EM_FILE)
        return e.strands, e.valid

    write_store(run / STRAND_STORES[0], [lambda i=i: final(i) for i in range(len(frames))],
                roots, cap.fps, {**attrs, "what": "final"}, fresh=True)
    if not config.baseline and (run / STRAND_STORES[1]).exists():
        shutil.rmtree(run / STRAND_STORES[1])       # another run's: not of these strands
    if config.baseline:
        with np.load(ctx.input(STAGE_LENGTHS) / LENGTHS) as z:
            pref = z["baseline"]

        def base(i):
            return corrected_strands(GrownFrame.load(grow_dirs[i] / BASELINE), pref,
                                     config.points)

        write_store(run / STRAND_STORES[1], [lambda i=i: base(i) for i in range(len(frames))],
                    roots, cap.fps, {**attrs, "what": "per_frame"}, fresh=True)
    seconds, peak = {}, 0.0
    for stage in (STAGE_GROW, STAGE_LENGTHS, STAGE_INIT, STAGE_EM):
        for entry in read_manifest(run, stage)["items"].values():
            timing = entry.get("timing") or {}
            peak = max(peak, timing.get("peak_rss_mb") or 0.0)
            for k, v in timing.items():
                if k not in ("seconds", "cpu_seconds", "peak_rss_mb", "finished_at"):
                    seconds[k] = seconds.get(k, 0.0) + v
    seconds["write"] = time.perf_counter() - clock
    last = [EMFrame.load(d / EM_FILE) for d in em_dirs]
    grown = [GrownFrame.load(d / GROWN, strands=False, field=False) for d in grow_dirs]
    summary = sequence_summary(seconds, [e.history for e in last], [g.warp for g in grown],
                               float(np.mean([(g.valid >= 2).mean() for g in grown])),
                               [e.valid for e in last], config.points)
    summary["peak_rss_mb"] = max(peak, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
    summary["config"] = json.loads(json.dumps(asdict(config), default=str))
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=float))
    shutil.rmtree(run / ".spacetime_flows", ignore_errors=True)    # §5 is done with them


def spacetime_stages(ribbons: str = "real", config: SpacetimeConfig | None = None,
                     gt_config: GTRibbonsConfig = GTRibbonsConfig()) -> list[Stage]:
    """The §5 stages, reading ``ribbons`` ("real": the §3 stage ``ribbons``; "gt": the
    ``gt_ribbons`` stand-in, which is then included): ``spacetime_grow`` (frame, window =
    the warp reach), ``spacetime_lengths`` (sequence), ``spacetime_init`` (frame),
    ``spacetime_em`` (frame, window = the E-step reach, one pass per EM iteration, superseded
    passes pruned) and ``spacetime`` (the stores and the summary)."""
    try:
        source = RIBBON_SOURCES[ribbons]
    except KeyError:
        raise ValueError(f"ribbons={ribbons!r}: use 'real' or 'gt'") from None
    config = replace(config or SpacetimeConfig(), ribbons=source)
    reach = max([abs(int(d)) for d in config.warp_deltas] or [0])
    em_reach = max(abs(int(d)) for d in config.em.deltas)
    poses = ("head_tracking", "scalp_roots")
    stages = []
    if source == "gt_ribbons":
        stages.append(Stage("gt_ribbons", gt_ribbons_stage, gt_config, outputs=("ribbons.npz",),
                            granularity="frame"))
    stages += [
        Stage(STAGE_GROW, spacetime_grow_stage, config,
              inputs=("capture", source, "paths", *poses, "hair_masks"), outputs=(GROWN,),
              granularity="frame", window=reach),
        Stage(STAGE_LENGTHS, spacetime_lengths_stage, config, inputs=(STAGE_GROW,),
              outputs=(LENGTHS,), granularity="sequence"),
        Stage(STAGE_INIT, spacetime_init_stage, config,
              inputs=("capture", STAGE_GROW, STAGE_LENGTHS, *poses), outputs=(EM_FILE,),
              granularity="frame"),
        Stage(STAGE_EM, spacetime_em_stage, config,
              inputs=("capture", STAGE_INIT, STAGE_GROW, source, "paths", *poses),
              outputs=(EM_FILE,),
              granularity="frame", window=em_reach, passes=config.em.max_iterations,
              prune_passes=True),
        Stage("spacetime", spacetime_stage, config,
              inputs=("capture", STAGE_GROW, STAGE_LENGTHS, STAGE_EM, *poses),
              outputs=("summary.json",), granularity="capture"),
    ]
    return stages


__all__ += ["spacetime_inputs", "EMParams", "GrowParams", "STRAND_STORES", "read_strands",
            "read_spacetime_summary"]


STRAND_STORES = ("strands.zarr", "strands_per_frame.zarr")   # final, per-frame baseline


def read_spacetime_summary(run) -> dict:
    """What the ``spacetime`` stage wrote about its run (``seconds_per_frame`` of each §5 step,
    ``em`` energies and changes per iteration, ``warp`` counts, ``peak_rss_mb``, ``config``)."""
    path = Path(run) / "spacetime" / "capture" / "summary.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: the spacetime stage has not finished in {run} "
                                "(`dynhair run CAPTURE -o RUN --ribbons real|gt`)")
    return json.loads(path.read_text())


def read_strands(run) -> dict:
    """The §5 strand stores of a run, by name: ``{"strands.zarr": DynamicStrands,
    "strands_per_frame.zarr": ...}`` (final result and per-frame baseline; missing ones
    are left out).

    Parameters
    ----------
    run : path
        The run folder ``RUN/``.
    """
    from dynhair.export.store import open_dynamic_strands

    return {name: open_dynamic_strands(Path(run) / name) for name in STRAND_STORES
            if (Path(run) / name).exists()}


def strands_report_section(capture, run_dir, report_dir, view: str | None = None,
                           score_frames: int = 3, figures: str = "") -> str:
    """Markdown section for the report: the §5 strands over an input view, overlay videos of
    every view, and, with GT, the final result against the per-frame baseline.

    Parameters
    ----------
    capture : Capture (or its path).
    run_dir : run folder with ``strands.zarr`` (and ``strands_per_frame.zarr``).
    report_dir : folder the report is written to; pictures and videos go to
        ``report_dir/figures`` (``strands_<view>.png``, ``strands_<view>.mp4``), linked
        relative to it.
    view : view of the picture (default: the middle view).
    score_frames : frames scored for F1 (spread over the sequence; jitter, identity and
        motion use every frame).
    figures : subfolder of ``report_dir`` for pictures and videos ("" = ``report_dir``).

    Returns
    -------
    str
        The section (empty when the run has no strands).
    """
    from dynhair.capture import load_capture
    from dynhair.figures.strands import draw_strands, strands_overlay_video

    cap = load_capture(capture) if isinstance(capture, (str, Path)) else capture
    stores = read_strands(run_dir)
    final = stores.get(STRAND_STORES[0])
    if final is None:
        return ""
    link = f"{figures}/" if figures else ""
    out_dir = Path(report_dir) / figures
    T, N = final.positions.shape[:2]
    view = cap.view_names[len(cap.view_names) // 2] if view is None else view
    frames = sorted({0, T // 2, T - 1})
    v = cap.view(view)
    first = int(getattr(final, "attrs", {}).get("first_frame", 0))   # a --frames A:B run
    tiles = [draw_strands(v.source.read(first + t), v.camera, np.asarray(final.positions[t]),
                          np.asarray(final.valid[t])) for t in frames]
    png = out_dir / f"strands_{view}.png"
    png.parent.mkdir(parents=True, exist_ok=True)
    import cv2

    cv2.imwrite(str(png), cv2.cvtColor(np.hstack(tiles), cv2.COLOR_RGB2BGR))
    videos = [strands_overlay_video(cap, final, name, out_dir / f"strands_{name}.mp4")
              for name in cap.view_names]
    lines = ["## Strands (§5)", "",
             f"{N} strands × {T} frames, each grown from a fixed scalp root, warped and "
             "averaged over its neighbouring frames (EM of §5.3). "
             f"Output: `{Path(run_dir) / STRAND_STORES[0]}` (`dynhair export` writes USD, "
             "`.hair`, …).", "",
             f"![strands over {view}]({link}{png.name})", "",
             f"View {view}, frames {', '.join(map(str, frames))}: one colour per strand id, so "
             "the same hair keeps its colour from frame to frame. Videos of every view: "
             + ", ".join(f"[{p.stem.removeprefix('strands_')}]({link}{p.name})" for p in videos) + ".",
             ""]
    # the evaluation stage's coverage of the hair masks (stages.evaluation reads this
    # module's stores, so its file is read here by name rather than imported)
    scores = Path(run_dir) / "evaluation" / Item().name / "evaluation.json"
    coverage = json.loads(scores.read_text()).get("coverage") if scores.is_file() else None
    if coverage:
        from dynhair.evaluate.coverage import format_coverage_table

        lines += [format_coverage_table(coverage), "",
                  f"Without ground truth: per view, the share of hair-mask pixels within "
                  f"{coverage['radius_px']:g} px of a projected strand (coverage) and the share "
                  f"of projected strand points inside the mask (containment; points behind the "
                  f"head not counted), over {len(coverage['frames'])} frames; "
                  f"{100 * coverage.get('grown', float('nan')):.1f} % of the strands grown.", ""]
    if cap.ground_truth is not None and T >= 3:
        from dynhair.evaluate.temporal import evaluate_sequence, format_sequence_table

        # the evaluation stage's scores when it ran (the demo); scored here otherwise
        res = json.loads(scores.read_text()).get("strands") if scores.is_file() else None
        if res:
            pick = res.pop("frames")
        else:
            pick = np.unique(np.linspace(0, T - 1, max(int(score_frames), 1)).round().astype(int))
            res = evaluate_sequence(cap, stores, frames=pick)
        lines += [format_sequence_table(res)]
        lines += ["", f"At 3 mm / 30° (signed tangents), frames {', '.join(map(str, pick))}; "
                  "jitter = mean second temporal difference of the points, as a ratio to the "
                  "GT's; identity = strands whose error to the GT strand matched at frame 0 "
                  "stays within 1.5× the error to the nearest GT strand.", ""]
    return "\n".join(lines)


__all__ += ["strands_report_section", "run_folder_inputs"]


class _RunFolder:
    """What :func:`dynhair.stages.spacetime.spacetime_inputs` reads of a stage context, for a
    finished run folder outside the runner: the capture, the run folder, its frames and the
    upstream items' folders (``RUN/<stage>/<item>``)."""

    def __init__(self, capture, run, frames: range):
        from dynhair.capture import load_capture

        self._cap = load_capture(capture)
        self.run_dir = Path(run)
        self.frame_range = frames

    def capture(self):
        return self._cap

    def input(self, stage: str, item=None) -> Path:
        return self.run_dir / stage / (item or Item()).name


def run_folder_inputs(capture, run, frames: range, config=None) -> SequenceInputs:
    """The §5 :class:`~dynhair.spacetime.sequence.SequenceInputs` of a run folder whose
    upstream stages (``paths``, the ribbons stage of ``config``, ``head_tracking``,
    ``scalp_roots``, ``hair_masks``) are done, as the spacetime stages build them."""
    return spacetime_inputs(_RunFolder(capture, run, frames), config or SpacetimeConfig())
