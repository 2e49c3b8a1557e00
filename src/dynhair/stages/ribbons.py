"""The ``ribbons`` pipeline stage: directed hair ribbons of every frame (§3).

One task per frame. It reads the frame's oriented points (``RUN/hair_points/<frame>/points.npz``,
:func:`dynhair.static.points.read_oriented_points`), the head pose of the frame
(``RUN/head_tracking/capture/head_track.npz``), the scalp roots (``RUN/scalp_roots/capture/
roots.npz``, head coordinates) and the head mesh, runs
:func:`dynhair.static.direction.build_ribbons` and writes::

    RUN/ribbons/<frame>/ribbons.npz   points, offsets, ribbon, confidence (dynhair.static.ribbons)
    RUN/ribbons/<frame>/stats.json    points in, curves, ribbons, length, cut energy, flips, seconds

(``<frame>`` is the pipeline's frame item name, ``f000012``.) Read them back with
:func:`load_frame_ribbons`.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from dynhair.pipeline.stage import Item, Stage
from dynhair.stages.preprocess import load_head_track, load_roots
from dynhair.static.direction import RibbonsConfig, build_ribbons
from dynhair.static.points import read_oriented_points
from dynhair.static.ribbons import Ribbons, read_ribbons, write_ribbons

__all__ = ["RIBBONS", "evaluate_run_ribbons", "load_frame_ribbons", "ribbon_frames",
           "ribbons_report_section", "ribbons_stage", "ribbons_stages"]


def _head_inputs(ctx, frame: int):
    """(roots (M, 3) world, head vertices (V, 3) world) at ``frame``."""
    track = load_head_track(ctx.input("head_tracking"))
    if frame >= len(track.R):
        raise ValueError(f"{ctx.input('head_tracking')}: head tracking has {len(track.R)} "
                         f"frames, frame {frame} asked for (re-run the head_tracking stage)")
    R, t, ok = track.R[frame], track.t[frame], bool(track.ok[frame])
    roots = load_roots(ctx.input("scalp_roots")).roots.astype(np.float64)
    if not ok or not np.all(np.isfinite(R)):
        return None, None                      # no pose: only gravity and contacts decide
    head = ctx.capture().head
    return roots @ R.T + t, head.vertices.astype(np.float64) @ R.T + t


def ribbons_stage(item: Item, config: RibbonsConfig, ctx, out: Path) -> None:
    """Pipeline function of the ``ribbons`` stage (granularity ``frame``)."""
    start = time.perf_counter()
    points_file = ctx.input("hair_points") / "points.npz"
    if not points_file.is_file():
        raise FileNotFoundError(f"{points_file}: the hair_points stage wrote no points.npz "
                                "(re-run it with --force)")
    points = read_oriented_points(points_file)
    roots, head = _head_inputs(ctx, int(item.frame))
    ribbons, info = build_ribbons(points, roots, head, config)
    write_ribbons(out / "ribbons.npz", ribbons)
    info.update({"frame": int(item.frame), "head_pose": roots is not None,
                 "seconds": round(time.perf_counter() - start, 3), "config": asdict(config)})
    (out / "stats.json").write_text(json.dumps(info, indent=2))


def load_frame_ribbons(run_dir, frame: int) -> Ribbons:
    """The ribbons the stage wrote for ``frame`` (``RUN/ribbons/<frame>/ribbons.npz``)."""
    return read_ribbons(Path(run_dir) / "ribbons" / Item(frame=int(frame)).name / "ribbons.npz")


def ribbons_stages(config: RibbonsConfig = RibbonsConfig()) -> list[Stage]:
    """The §3 ``ribbons`` stage with the given config (needs a ``hair_points`` stage)."""
    return [Stage("ribbons", ribbons_stage, config,
                  inputs=("capture", "hair_points", "head_tracking", "scalp_roots"),
                  outputs=("ribbons.npz", "stats.json"), granularity="frame")]


RIBBONS = "ribbons"     # the stage's name (its folder under RUN/)


def ribbon_frames(run) -> list[int]:
    """Frames of a run that have ribbons (sorted)."""
    folder = Path(run) / RIBBONS
    return sorted(int(p.parent.name[1:]) for p in folder.glob("f*/ribbons.npz"))


def evaluate_run_ribbons(capture, run_dir, frames=None) -> list[dict]:
    """Score the ``ribbons`` stage's output (and its ``hair_points``) frame by frame.

    Parameters
    ----------
    capture : Capture with ground truth (or its path).
    run_dir : the run folder with ``ribbons/`` (and ``hair_points/`` if the points are to be
        scored too).
    frames : frames to score (default: every frame with ribbons).

    Returns
    -------
    list of dict, one per frame: ``{"frame", "ribbons": {...}, "points": {...}}`` as
    :func:`dynhair.evaluate.ribbons.score_ribbons`.
    """
    from dynhair.capture import load_capture
    from dynhair.evaluate.ribbons import gt_frame, score_ribbons

    from .static import read_hair_points

    cap = load_capture(capture) if isinstance(capture, (str, Path)) else capture
    frames = ribbon_frames(run_dir) if frames is None else frames
    if not frames:
        raise FileNotFoundError(f"{Path(run_dir) / RIBBONS}: no ribbons in this run (run "
                                "`dynhair run` with the ribbons stage first)")
    rows = []
    for f in frames:
        rib = load_frame_ribbons(run_dir, int(f))
        try:
            pts = read_hair_points(run_dir, int(f))
        except FileNotFoundError:
            pts = None
        strands, vis = gt_frame(cap, int(f))
        rows.append({"frame": int(f), **score_ribbons(rib, strands, vis, pts)})
    return rows


def ribbons_report_section(capture, run_dir, report_dir, frame: int | None = None,
                           view: str | None = None, figures: str = "") -> str:
    """Markdown section for the demo report: a Fig. 3-style picture and, with GT, the scores.

    Parameters
    ----------
    capture : Capture (or its path).
    run_dir : run folder with ``ribbons/``.
    report_dir : folder the report is written to; the picture goes to
        ``report_dir/figures/ribbons_<view>_f<frame>.png`` and is linked relative to it.
    frame : frame to show (default: the first frame with ribbons).
    view : view to draw over (default: the middle view).
    figures : subfolder of ``report_dir`` for the picture ("" = ``report_dir`` itself).

    Returns
    -------
    str
        The section (empty when the run has no ribbons).
    """
    from dynhair.capture import load_capture
    from dynhair.evaluate.ribbons import format_ribbons_table, ribbon_figure

    cap = load_capture(capture) if isinstance(capture, (str, Path)) else capture
    frames = ribbon_frames(run_dir)
    if not frames:
        return ""
    frame = frames[0] if frame is None else int(frame)
    view = cap.view_names[len(cap.view_names) // 2] if view is None else view
    link = f"{figures}/" if figures else ""
    png = Path(report_dir) / f"{link}ribbons_{view}_f{frame:04d}.png"
    ribbon_figure(cap, load_frame_ribbons(run_dir, frame), frame, view, out=png)
    lines = ["## Directed hair ribbons (§3)", "",
             f"![ribbons of frame {frame} over {view}]({link}{png.name})", "",
             "Isocurves coloured root (red) → tip (yellow), as in the paper's Fig. 3.", ""]
    if cap.ground_truth is not None:
        rows = evaluate_run_ribbons(cap, run_dir, frames=[frame])
        lines += [format_ribbons_table(rows, cap.root.name), ""]
    return "\n".join(lines)
