"""The ``evaluation`` stage: every score of a run against the capture's ground truth, and the
pictures the report shows, computed once and written to disk (the report only reads them).

It is not one of :func:`dynhair.stages.default_stages` (a real capture has no ground truth
to score against): ``dynhair demo`` and ``dynhair evaluate --report`` add it with
:func:`evaluation_stages`. One task per capture; it writes::

    RUN/evaluation/capture/evaluation.json   {"preprocess": scores, "motion": ..., "prediction": ...,
                                              "limits": ..., "limits_text": str, "figures": {...}}
    RUN/evaluation/capture/motion_paths.png  one slice of one view (paper Figs. 5–6): the row with
                                             the most motion-path samples on hair
    RUN/evaluation/capture/prediction.png    GT strands predicted Δ = 3 frames ahead (with GT)

With the ``spacetime`` stage among its inputs (``evaluation_stages(strands=True)``) it also
writes ``"coverage"``: per view, the share of hair-mask pixels within 2 px of a projected
strand and the share of projected strand points inside the mask, their mean and worst view
(:func:`run_coverage`; no ground truth needed), and ``"ribbon_support"``: per strand store,
the share of strand length within 2 mm of the frame's ribbons (measured) and beyond
(inferred: the field's band, the hull only), with each part's precision under GT
(:func:`run_ribbon_support`; also under ``"strands"`` per store).

``motion`` and ``prediction`` are None when the capture has no ground truth; the scores are
those of :mod:`dynhair.evaluate.preprocess`, :func:`dynhair.evaluate.motion_eval.evaluate_motion`
(Δ = 1, paths / DIS / no motion), :func:`dynhair.evaluate.prediction.evaluate_prediction`
(Δ = 1, root held on the head) and :func:`dynhair.evaluate.prediction_limits.capture_limits`.
Read them with :func:`read_evaluation` and :func:`evaluation_figure`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dynhair.capture.ground_truth import read_gt_mask
from dynhair.pipeline.stage import Item, Stage

from .motion import PATHS, read_view_paths
from .preprocess import (
    CHESSBOARD,
    HAIR_CLASSIFIER,
    HAIR_MASKS,
    HEAD_TRACKING,
    PreprocessRun,
    read_mask,
)

__all__ = ["EVALUATION", "EvaluationConfig", "evaluation_figure", "evaluation_stage",
           "evaluation_stages", "read_evaluation", "run_coverage", "run_sequence_scores"]

EVALUATION = "evaluation"   # the stage's name (its folder under RUN/)
_FILE = "evaluation.json"
_FIGURES = ("motion_paths.png", "prediction.png")


@dataclass(frozen=True)
class EvaluationConfig:
    """How much of the run is scored (what the demo report shows).

    Attributes
    ----------
    motion_points : GT query points per view for the motion-path scores.
    prediction_strands : GT strands predicted per query frame (§4.2 scores).
    prediction_frames : query frames of the §4.2 scores.
    figure_delta : Δ of the prediction picture (3: the motion shows).
    motion : §4.2 target sources scored, as the spacetime stage's ``motion``: ``"both"``
        (paths + each view's DIS flow, its default), ``"paths"`` or ``"flow"``.
    coverage_frames : frames of the strands scored for coverage / containment (0 = all).
    strand_score_frames : frames of the strands scored for F1 against GT (spread over the
        sequence; jitter, identity and motion use every frame), written as ``"strands"``
        (the report reads them instead of scoring again).
    """

    motion_points: int = 2000
    prediction_strands: int = 500
    prediction_frames: int = 2
    figure_delta: int = 3
    motion: str = "both"
    coverage_frames: int = 0
    strand_score_frames: int = 3


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.integer, np.floating, np.bool_)):
        return x.item()
    return x


def _hair_of(cap, run: Path, view: str, frame: int) -> np.ndarray | None:
    """(H, W) bool hair of ``view`` at ``frame``: the run's mask, else the GT coverage, else
    None."""
    try:
        return read_mask(run, view, frame)
    except OSError:  # no hair_masks output for that item (FileNotFoundError) or unreadable
        cov = read_gt_mask(cap, view, frame)
        return None if cov is None else cov > 127


def _slice_figure(cap, run: Path, fallback_view: str, out: Path) -> dict:
    """The slice figure (paper Figs. 5–6) on the row with the most motion-path samples on hair
    (:func:`dynhair.figures.paths.slice_through_hair`, the run's hair mask of the middle
    frame), cropped to the columns they span; without paths on hair, the row of
    ``fallback_view`` crossing the most GT hair, else its middle row."""
    from dynhair.figures.paths import slice_figure_for_view, slice_through_hair

    mid = cap.num_frames // 2
    samples, hair = {}, {}
    for name in cap.view_names:
        try:
            horizontal = [p for p in read_view_paths(run, name) if p.direction == "horizontal"]
        except FileNotFoundError:
            continue
        if horizontal:
            p = horizontal[0]
            samples[name] = (p.slice, p.path, p.x)
            hair[name] = _hair_of(cap, run, name, mid)
    choice = slice_through_hair(samples, hair)
    if choice is not None:
        view, row, cols = choice.view, choice.row, choice.columns
    else:
        view, cols = fallback_view, None
        row = cap.view(view).camera.height // 2
        cov = read_gt_mask(cap, view, mid)
        if cov is not None and (cov > 0).any():
            row = int(np.argmax((cov > 0).sum(1)))
            on = np.flatnonzero(cov[row] > 0)
            cols = (int(on[0]), int(on[-1]))
    v = cap.view(view)
    crop = None if cols is None else (max(0, cols[0] - 10), min(v.camera.width, cols[1] + 11))
    slice_figure_for_view(v.source, row, out / "motion_paths.png", crop=crop,
                          scale=max(3, 600 // (crop[1] - crop[0]) if crop else 3),
                          title=f"{view} row {row}, frames 0-{cap.num_frames - 1}: slice, "
                                "direction, confidence, paths")
    return {"file": "motion_paths.png", "view": view, "row": row, "frames": cap.num_frames,
            "columns": None if cols is None else list(cols),
            "paths_on_hair": 0 if choice is None else choice.paths,
            "mean_length_on_hair": 0.0 if choice is None else choice.mean_length}


def evaluation_stage(item: Item, config: EvaluationConfig, ctx, out: Path) -> None:
    """Pipeline function of the ``evaluation`` stage (granularity ``capture``)."""
    from dynhair.evaluate.motion_eval import evaluate_motion
    from dynhair.evaluate.prediction import evaluate_prediction, prediction_sample, target_sources
    from dynhair.evaluate.prediction_limits import capture_limits, describe_limits
    from dynhair.evaluate.preprocess import evaluate_preprocessing
    from dynhair.figures.prediction import draw_prediction

    cap = ctx.capture()
    run = ctx.run_dir
    scores = evaluate_preprocessing(cap, PreprocessRun(run))
    facing = scores["chessboard"].get("facing_views") or cap.view_names[:1]
    back = cap.view_names[len(cap.view_names) // 2]
    doc = {"preprocess": scores, "views": {"facing": facing[0], "back": back},
           "motion": None, "prediction": None, "limits": None, "limits_text": None,
           "figures": {"motion_paths": _slice_figure(cap, run, facing[0], out)}}
    if cap.ground_truth is not None:
        paths = {v: read_view_paths(run, v) for v in cap.view_names}
        doc["motion"] = evaluate_motion(cap, paths, deltas=(1,), max_points=config.motion_points,
                                        methods=("paths", "dis", "zero"))
        sources = target_sources(cap, paths, config.motion)
        res = evaluate_prediction(cap, sources, deltas=(1,), max_frames=config.prediction_frames,
                                  max_strands=config.prediction_strands, roots="head")
        res["motion"] = config.motion
        doc["prediction"] = res
        doc["limits"] = capture_limits(cap, res["frames"])
        doc["limits_text"] = describe_limits(doc["limits"])
        t = min(cap.num_frames // 2, cap.num_frames - 1 - config.figure_delta)
        if t >= 0:
            s = prediction_sample(cap, sources, back, t, delta=config.figure_delta)
            draw_prediction(cap.view(back).camera, cap.view(back).source.read(t + s.delta), s,
                            out / "prediction.png")
            doc["figures"]["prediction"] = {"file": "prediction.png", "view": back, "frame": t,
                                            "delta": s.delta, "strands": len(s.start),
                                            "paths_mm": s.paths_mm, "zero_mm": s.zero_mm}
    if "spacetime" in ctx.upstream:
        try:
            doc["coverage"] = run_coverage(cap, run, config.coverage_frames)
        except FileNotFoundError as exc:          # no hair masks to score against
            doc["coverage"], doc["coverage_missing"] = None, str(exc)
        if cap.ground_truth is not None:
            doc["strands"] = run_sequence_scores(cap, run, config.strand_score_frames)
        doc["ribbon_support"] = run_ribbon_support(cap, run, config.strand_score_frames)
        for name, sup in (doc["ribbon_support"] or {}).items():
            if isinstance((doc.get("strands") or {}).get(name), dict):
                doc["strands"][name]["ribbon_support"] = sup
    (out / _FILE).write_text(json.dumps(_jsonable(doc), indent=1))


def run_coverage(cap, run, max_frames: int = 0) -> dict | None:
    """Coverage and containment of a run's ``strands.zarr`` in every view, against the
    run's hair masks (the GT coverage masks where the run has none), no ground truth needed
    (:func:`dynhair.evaluate.coverage.strand_coverage`).

    Parameters
    ----------
    cap : Capture.
    run : run folder.
    max_frames : frames scored, spread over the store (0 = every frame).

    Returns
    -------
    dict (``views``, ``mean``, ``worst``, ``frames``, ``radius_px``), or None when the run
    has no strands.
    """
    from dynhair.evaluate.coverage import strand_coverage
    from dynhair.static.mvs import head_depth

    from .preprocess import read_head_track
    from .spacetime import read_strands

    final = read_strands(run).get("strands.zarr")
    if final is None:
        return None
    first = int(getattr(final, "attrs", {}).get("first_frame", 0))
    T = final.num_frames
    pick = (np.arange(T) if not max_frames or max_frames >= T
            else np.unique(np.linspace(0, T - 1, max_frames).round().astype(int)))
    names = cap.view_names
    cams = [cap.view(v).camera for v in names]
    head_of = None
    try:
        track = read_head_track(run) if cap.head is not None else None
    except (FileNotFoundError, OSError):
        track = None
    if track is not None:
        verts = cap.head.vertices.astype(np.float64)

        def head_of(i, f):
            posed = verts @ track.R[f].T + track.t[f]
            return head_depth(cams[i], posed, cap.head.faces)

    def mask_of(view, f):
        m = _hair_of(cap, Path(run), view, f)
        if m is None:
            raise FileNotFoundError(f"{run}: no hair mask of view {view} at frame {f} (run the "
                                    "hair_masks stage) and no GT coverage mask in the capture")
        return m

    res = strand_coverage(cams, names, [(int(t), first + int(t)) for t in pick],
                          lambda t: final.positions[t], lambda t: final.valid[t], mask_of,
                          head_z_of=head_of)
    res["strands"] = int(final.num_strands)
    res["grown"] = float((np.asarray(final.valid) >= 2).mean())
    return res


def run_sequence_scores(cap, run, score_frames: int = 3) -> dict | None:
    """The §5 strands of a run against GT (:func:`dynhair.evaluate.temporal.evaluate_sequence`:
    F1 on ``score_frames`` frames spread over the sequence; jitter, identity and motion on
    every frame), with ``"frames"`` the frames F1 was scored on; None without strands."""
    from dynhair.evaluate.temporal import evaluate_sequence

    from .spacetime import read_strands

    stores = read_strands(run)
    if not stores:
        return None
    T = next(iter(stores.values())).positions.shape[0]
    if T < 3:
        return None
    pick = np.unique(np.linspace(0, T - 1, max(int(score_frames), 1)).round().astype(int))
    res = evaluate_sequence(cap, stores, frames=pick)
    res["frames"] = [int(f) for f in pick]
    return res


def run_ribbon_support(cap, run, score_frames: int = 3, near_m: float = 0.002) -> dict | None:
    """Per strand store of a run, the share of strand length near the frame's ribbons
    (measured) and beyond them (inferred: the field's band, the hull only), averaged over
    ``score_frames`` frames spread over the sequence
    (:func:`dynhair.evaluate.strands.ribbon_support`; with GT, each part's precision at
    3 mm / 30°). The ribbons are those §5 read (``ribbons`` or ``gt_ribbons``, from the
    run's spacetime summary). None without strands or ribbons."""
    from dynhair.evaluate.strands import ribbon_support
    from dynhair.spacetime.warping import load_ribbons

    from .spacetime import read_spacetime_summary, read_strands

    stores = read_strands(run)
    try:
        stage = read_spacetime_summary(run).get("config", {}).get("ribbons", "ribbons")
    except FileNotFoundError:
        stage = "ribbons"
    if not stores:
        return None
    out = {}
    for name, ds in stores.items():
        first = int(getattr(ds, "attrs", {}).get("first_frame", 0))
        T = ds.positions.shape[0]
        pick = np.unique(np.linspace(0, T - 1, max(int(score_frames), 1)).round().astype(int))
        rows = []
        for t in pick:
            path = Path(run) / stage / Item(frame=first + int(t)).name / "ribbons.npz"
            if not path.is_file():
                return None
            gt = (cap.load_ground_truth(first + int(t), first + int(t) + 1)[0]
                  if cap.ground_truth is not None else None)
            rows.append(ribbon_support(np.asarray(ds.positions[t]), np.asarray(ds.valid[t]),
                                       load_ribbons(path).points, near_m=near_m, gt_strands=gt))
        out[name] = {k: float(np.nanmean([r[k] for r in rows])) for k in rows[0]}
        out[name].update(near_m=near_m, frames=[int(t) for t in pick], ribbons=stage)
    return out


def evaluation_stages(config: EvaluationConfig = EvaluationConfig(), *,
                      strands: bool = False) -> list[Stage]:
    """The ``evaluation`` stage (it needs the preprocessing and ``paths`` stages; with
    ``strands``, the ``spacetime`` stage too, and it scores the strands' coverage)."""
    inputs = (CHESSBOARD, HEAD_TRACKING, HAIR_CLASSIFIER, HAIR_MASKS, PATHS)
    return [Stage(EVALUATION, evaluation_stage, config,
                  inputs=inputs + (("spacetime",) if strands else ()),
                  outputs=(_FILE,), granularity="capture")]


def read_evaluation(run) -> dict:
    """The ``evaluation.json`` of a run (see the module docstring); dict keys of Δ are str."""
    path = Path(run) / EVALUATION / Item().name / _FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path}: the run has not been evaluated; run "
                                f"`dynhair evaluate CAPTURE {run} --report DIR` first")
    return json.loads(path.read_text())


def evaluation_figure(run, name: str) -> Path | None:
    """Path of one picture the evaluation drew (``"motion_paths"``, ``"prediction"``), or
    None when it drew none (e.g. no ground truth)."""
    path = Path(run) / EVALUATION / Item().name / f"{name}.png"
    if f"{name}.png" not in _FIGURES:
        raise ValueError(f"unknown evaluation figure {name!r}; use motion_paths or prediction")
    return path if path.is_file() else None
