"""Motion-path benchmark: motion paths vs OpenCV optical flow on captures with ground truth.

:func:`motion_benchmark` computes motion paths for every view of each capture it is given
(the synthetic condition captures of :mod:`dynhair.synth.conditions`, a Blender render, …),
scores paths, Farneback, DIS and "no motion" on the same query points
(:func:`dynhair.evaluate.motion_eval.evaluate_motion`), times paths against DIS on one view,
and renders the figures as Markdown (:func:`format_motion_table`). It builds no capture:
the caller (``dynhair bench``) does, with :func:`dynhair.synth.conditions.build_condition_captures`.
"""
from __future__ import annotations

import json
import os
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from .motion_eval import METHODS, evaluate_motion


def compute_paths(capture, views=None, **config) -> dict:
    """Motion paths of every view of a capture → ``{view: [PathIndex per direction]}``.

    Runs the ``paths`` stage's own function (:func:`dynhair.motion.extract_view_paths`:
    detector + tracing on every row — and with ``direction="both"`` column — slice) on each
    view; ``config`` overrides :class:`dynhair.motion.MotionPathsConfig` fields.
    """
    from ..motion import MotionPathsConfig, PathIndex, extract_view_paths

    cfg = MotionPathsConfig(**config)
    views = capture.view_names if views is None else list(views)
    return {v: [PathIndex.build(extract_view_paths(capture.view(v).source, cfg, d))
                for d in cfg.directions] for v in views}


@contextmanager
def single_thread():
    """Run numba and OpenCV on one thread (per-core speed), restoring them afterwards."""
    import cv2
    import numba

    nb, cv = numba.get_num_threads(), cv2.getNumThreads()
    numba.set_num_threads(1)
    cv2.setNumThreads(1)
    try:
        yield
    finally:
        numba.set_num_threads(nb)
        cv2.setNumThreads(cv)


def time_paths_vs_dis(source, paths_fn=None, frames: int | None = None,
                      paths_config=None) -> dict:
    """Frames per second on one core: motion paths (detector + tracing) vs DIS (medium).

    Parameters
    ----------
    source : FrameSource of one view (frames are read and converted before timing).
    paths_fn : ``(FrameSource) -> anything``; default
        :func:`dynhair.motion.extract_view_paths` for each direction of ``paths_config``.
    paths_config : dict of :class:`dynhair.motion.MotionPathsConfig` overrides.
    frames : use the first ``frames`` frames (default all).

    Returns
    -------
    ``{"frames", "size", "paths_fps", "dis_fps", "farneback_fps", "dis_over_paths"}`` on
    frames already decoded, and, reading the frames from ``source`` inside the clock for
    both (as a run does), ``paths_read_fps``, ``dis_read_fps`` (the §4.2 target source
    :class:`dynhair.motion.flow.DenseFlow`: each frame read and converted once) and
    ``dis_over_paths_read``.
    """
    from ..motion.flow import DenseFlow
    from . import flow

    n = source.num_frames if frames is None else min(frames, source.num_frames)
    rgb = np.stack([source.read(t) for t in range(n)])
    grey = [flow.to_grey(f) for f in rgb]
    if paths_fn is None:
        from ..motion import MotionPathsConfig, extract_view_paths

        cfg = MotionPathsConfig(**(paths_config or {}))

        def paths_fn(src):
            return [extract_view_paths(src, cfg, d) for d in cfg.directions]
    mem = _InMemorySource(rgb)
    with single_thread():
        paths_fn(_InMemorySource(rgb[:3]))       # compile / warm up outside the clock
        flow.flow_fields(grey[:2], "dis")
        clock = time.perf_counter()
        paths_fn(mem)
        t_paths = time.perf_counter() - clock
        clock = time.perf_counter()
        flow.flow_fields(grey, "dis")
        t_dis = time.perf_counter() - clock
        clock = time.perf_counter()
        flow.flow_fields(grey, "farneback")
        t_fb = time.perf_counter() - clock
        clock = time.perf_counter()
        paths_fn(_FirstFrames(source, n))
        t_paths_read = time.perf_counter() - clock
        clock = time.perf_counter()
        dense = DenseFlow(source, max_cached=2)
        for t in range(n - 1):
            dense.flow(t, t + 1)
        t_dis_read = time.perf_counter() - clock
    # DIS makes n - 1 flows for n frames; count frames processed as n for both
    return {"frames": n, "size": list(mem.size), "paths_fps": n / t_paths, "dis_fps": n / t_dis,
            "farneback_fps": n / t_fb, "dis_over_paths": t_paths / t_dis,
            "paths_read_fps": n / t_paths_read, "dis_read_fps": n / t_dis_read,
            "dis_over_paths_read": t_paths_read / t_dis_read}


class _FirstFrames:
    """The first ``n`` frames of a FrameSource (reads go to the source)."""

    def __init__(self, source, n: int):
        self.source, self.n = source, int(n)

    @property
    def num_frames(self) -> int:
        return self.n

    @property
    def size(self) -> tuple[int, int]:
        return self.source.size

    def read(self, t: int) -> np.ndarray:
        return self.source.read(t)

    def iter_frames(self, t0: int = 0, t1: int | None = None):
        yield from self.source.iter_frames(t0, self.n if t1 is None else min(t1, self.n))

    def read_slice(self, index: int, t0: int = 0, t1: int | None = None, axis: str = "row"):
        return self.source.read_slice(index, t0, self.n if t1 is None else min(t1, self.n), axis)


class _InMemorySource:
    """A FrameSource over an in-memory (F, H, W, 3) uint8 array (timing without disk)."""

    def __init__(self, frames):
        self.frames = frames

    @property
    def num_frames(self) -> int:
        return len(self.frames)

    @property
    def size(self) -> tuple[int, int]:
        return int(self.frames.shape[2]), int(self.frames.shape[1])

    def read(self, t: int) -> np.ndarray:
        return self.frames[t]

    def iter_frames(self, t0: int = 0, t1: int | None = None):
        yield from self.frames[t0:t1]

    def read_slice(self, index: int, t0: int = 0, t1: int | None = None, axis: str = "row"):
        f = self.frames[t0:t1]
        return f[:, index] if axis == "row" else f[:, :, index]


def motion_benchmark(workdir, captures, quick: bool = False, deltas=(1, 2, 3),
                     max_points: int = 4000, paths_config=None, paths_fn=None, seed: int = 0,
                     progress=None) -> dict:
    """Compute paths on every capture, score every method, time paths vs DIS.

    Parameters
    ----------
    workdir : folder for the results (``motion_benchmark.json``).
    captures : ``{name: capture folder}`` of captures with GT, in table order (e.g.
        :func:`dynhair.synth.conditions.build_condition_captures` and a Blender render).
    quick : fewer query points (a smoke run of the whole benchmark).
    deltas : frame offsets Δ.
    max_points : query points per view.
    paths_config : dict of :class:`dynhair.motion.MotionPathsConfig` overrides (e.g.
        ``{"direction": "both"}``).
    paths_fn : ``(capture) -> {view: PathIndex}``; default :func:`compute_paths` with
        ``paths_config``.
    seed : int.
    progress : optional ``callable(str)`` told what runs now.

    Returns
    -------
    ``{"conditions": {name: evaluate_motion result + "paths_seconds"}, "speed": {...},
    "table": Markdown}``; also written to ``workdir/motion_benchmark.json``.
    """
    from ..capture import load_capture

    say = progress or (lambda msg: None)
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    roots = {k: Path(v) for k, v in captures.items()}
    paths_fn = paths_fn or (lambda c: compute_paths(c, **(paths_config or {})))
    results = {}
    for name, root in roots.items():
        cap = load_capture(root)
        say(f"{name}: motion paths")
        clock = time.perf_counter()
        index = paths_fn(cap)
        paths_s = time.perf_counter() - clock
        say(f"{name}: scoring paths, Farneback, DIS")
        res = evaluate_motion(cap, index, deltas=deltas,
                              max_points=max_points // (4 if quick else 1), seed=seed)
        res["paths_seconds"] = round(paths_s, 3)
        res["capture"] = str(root)
        results[name] = res
    speed = {}
    first = next(iter(roots.values()), None)
    if first is not None:
        say("timing motion paths vs DIS on one view")
        cap = load_capture(first)
        speed = time_paths_vs_dis(cap.views[0].source, paths_config=paths_config)
        speed["capture"] = str(first)
        speed["view"] = cap.views[0].name
    out = {"conditions": results, "speed": speed}
    out["table"] = format_motion_table(out)
    (workdir / "motion_benchmark.json").write_text(json.dumps(out, indent=1, default=_json))
    return out


def _json(x):
    if isinstance(x, (np.integer, np.floating)):
        return x.item()
    if isinstance(x, Path):
        return os.fspath(x)
    raise TypeError(f"not JSON serialisable: {type(x)}")


def _fmt(x, digits=2) -> str:
    return "–" if x is None or not np.isfinite(x) else f"{x:.{digits}f}"


def _get(d, delta):
    """Look a Δ up in a dict whose keys may be ints or (after JSON) strings."""
    return d.get(delta, d.get(str(delta)))


def format_motion_table(results) -> str:
    """Markdown tables of :func:`motion_benchmark` (or ``{"conditions": {name:
    evaluate_motion result}}``): per condition and Δ, each method's coverage, median and
    p90 point-to-curve error on its own covered points and on the common points, and the
    median point-to-point error; then the speed line."""
    conds = results.get("conditions", results)
    lines = ["| condition | Δ | GT motion px (median) | method | coverage | curve px median | "
             "curve px p90 | common: curve median | common: curve p90 | moving: curve median | "
             "moving: curve p90 | moving n | point px median |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, res in conds.items():
        for delta in res["deltas"]:
            gm = _get(res["gt_motion_px"], delta)["median"]
            for m in [m for m in METHODS if m in res["methods"]]:
                r = res["methods"][m]
                cov, cu, cc, mv, pt = (_get(r["coverage"], delta), _get(r["curve"], delta),
                                       _get(r["curve_common"], delta),
                                       _get(r["curve_moving"], delta), _get(r["point"], delta))
                lines.append(f"| {name} | {delta} | {_fmt(gm)} | {m} | {_fmt(100 * cov, 1)} % | "
                             f"{_fmt(cu['median'])} | {_fmt(cu['p90'])} | {_fmt(cc['median'])} | "
                             f"{_fmt(cc['p90'])} | {_fmt(mv['median'])} | {_fmt(mv['p90'])} | "
                             f"{mv['n']} | {_fmt(pt['median'])} |")
    counts = "; ".join(f"{n}: {r['num_points']} points, {len(r['views'])} views, "
                       f"{len(r['frames'])} query frames, common coverage Δ=1 "
                       f"{_fmt(100 * _get(r['common_coverage'], r['deltas'][0]), 1)} %, moving "
                       f"≥ {r['moving_px']:g} px at Δ=1 "
                       f"{_fmt(100 * _get(r['moving_share'], r['deltas'][0]), 1)} %"
                       for n, r in conds.items())
    out = ("\n".join(lines) + "\n\ncurve = point-to-curve error (px) on the points each method "
           "covers; common = on the points every method covers; moving = common points whose "
           "GT displacement is ≥ the moving threshold; point = point-to-point error.\n"
           f"\nQuery points: {counts}.\n")
    sp = results.get("speed") or {}
    if sp:
        out += (f"\nSpeed, one core, view {sp.get('view')} ({sp['size'][0]}×{sp['size'][1]}, "
                f"{sp['frames']} frames): motion paths {_fmt(sp['paths_fps'])} frames/s, "
                f"DIS {_fmt(sp['dis_fps'])} frames/s, Farneback {_fmt(sp['farneback_fps'])} "
                f"frames/s; paths take {_fmt(sp['dis_over_paths'], 1)}× DIS's time.\n")
        if "paths_read_fps" in sp:
            out += (f"Reading the frames inside the clock for both: motion paths "
                    f"{_fmt(sp['paths_read_fps'])} frames/s, DIS (the §4.2 flow targets) "
                    f"{_fmt(sp['dis_read_fps'])} frames/s; paths take "
                    f"{_fmt(sp['dis_over_paths_read'], 1)}× DIS's time.\n")
    return out
