"""The stage adapters: the reconstruction steps as pipeline stages, and readers of what they write.

Each module here wraps the array functions of one part of the paper as
:class:`dynhair.pipeline.Stage` objects, says in its docstring which files its stages
write under ``RUN/<stage>/<item>/``, and offers typed readers of them
(:mod:`.preprocess`: ``read_corners``, ``read_head_track``, ``read_mask``, ``read_roots``, …;
:mod:`.motion`: ``read_paths``, ``read_view_paths``, ``read_path_stats``;
:mod:`.evaluation`: ``read_evaluation``). Above this package (``bench``, ``report``,
``cli``) nothing spells a run-folder file name, and below it nothing imports the pipeline.

:func:`default_stages` returns what ``dynhair run`` executes, in any order (the runner
sorts them by their inputs); :func:`run_stages` runs stages for callers that do not deal
with executors; see :mod:`dynhair.pipeline.stage` for what a stage function receives and
writes.
"""

from __future__ import annotations

import json
from pathlib import Path

from dynhair.motion.extract import MotionPathsConfig
from dynhair.pipeline import RunSummary, run_pipeline
from dynhair.pipeline.runner import MANIFEST_NAME
from dynhair.pipeline.stage import Stage

from .motion import motion_stages
from .preprocess import HairClassifierConfig, preprocess_stages
from .ribbons import ribbons_stages
from .spacetime import spacetime_stages
from .static import mvs_stages

__all__ = ["default_stages", "has_stage_output", "read_item_count", "read_item_seconds",
           "read_stage_timings", "run_stages", "stage_names"]


def default_stages(paths: MotionPathsConfig | None = None,
                   hair_classifier: HairClassifierConfig | None = None, *,
                   ribbons: str | None = None, spacetime=None) -> list[Stage]:
    """Stages run by ``dynhair run``, with default configs unless given.

    Parameters
    ----------
    paths : config of the §4.1 ``paths`` stage (default :class:`MotionPathsConfig()`).
    hair_classifier : config of the ``hair_classifier`` stage (default
        :class:`~dynhair.stages.preprocess.HairClassifierConfig()`).
    ribbons : whether and from what §5 grows strands: None (no §5: the default while the
        §3 ribbons from images are below their bar), ``"real"`` (the §3 ``ribbons`` stage;
        ``dynhair run --ribbons real``) or ``"gt"`` (the ``gt_ribbons`` stand-in cut from the
        GT strands, synthetic captures only; ``dynhair run --ribbons gt``).
    spacetime : config of the ``spacetime`` stage (default
        :class:`~dynhair.stages.spacetime.SpacetimeConfig()`).

    Returns
    -------
    list of Stage
        §3 preprocessing (chessboard corners, head tracking, hair classifier and masks,
        scalp roots), §4.1 motion paths, §3's oriented hair points (orientation maps,
        line-stereo depth maps, fused points) and directed ribbons, and §5 as ``ribbons`` says.
    """
    pre = preprocess_stages() if hair_classifier is None else preprocess_stages(hair_classifier)
    mot = motion_stages() if paths is None else motion_stages(paths)
    stages = [*pre, *mot, *mvs_stages(), *ribbons_stages()]
    if ribbons not in (None, "real", "gt"):
        raise ValueError(f"ribbons={ribbons!r}: use None, 'real' (the §3 ribbons stage) or 'gt'")
    if ribbons is not None:
        stages += spacetime_stages(ribbons, spacetime)
    return stages


def stage_names(stages=None) -> list[str]:
    """Names of ``stages`` (default: :func:`default_stages`), in their order."""
    return [s.name for s in (default_stages() if stages is None else stages)]


def run_stages(capture, run, stages=None, *, executor=None, only=None, force: bool = False,
               progress: bool = True, frames: range | None = None) -> RunSummary:
    """Run ``stages`` (default :func:`default_stages`) over a capture into ``run``, resuming.

    Parameters
    ----------
    capture : capture folder.
    run : run folder (created; reused to resume).
    stages : list of Stage, or None for :func:`default_stages`.
    executor : LocalExecutor or DaskExecutor, or None (local threads, closed at the end).
    only : names of the stages to run (plus the stages they need), or None for all.
    force : recompute the selected stages even if cached.
    progress : show progress bars.
    frames : the capture's frames to run (``dynhair run --frames A:B``), or None for all.

    Returns
    -------
    RunSummary
    """
    return run_pipeline(capture, run, default_stages() if stages is None else stages,
                        executor=executor, only=only, force=force, progress=progress,
                        frames=frames)


def has_stage_output(run, stage: str) -> bool:
    """Whether stage ``stage`` has written anything in the run folder ``run``."""
    return (Path(run) / stage).is_dir()


def _manifest_items(run, stage: str) -> dict:
    manifest = Path(run) / stage / MANIFEST_NAME
    if not manifest.is_file():
        raise FileNotFoundError(f"{manifest}: stage {stage!r} has not run in {run}")
    return json.loads(manifest.read_text())["items"]


def read_item_seconds(run, stage: str) -> float:
    """Compute seconds summed over the items of one stage of a run (from its manifest: the
    time the items took when computed, even when this run found them cached)."""
    items = _manifest_items(run, stage)
    return float(sum((it.get("timing") or {}).get("seconds", 0.0) for it in items.values()))


def read_item_count(run, stage: str) -> int:
    """Number of items (view·frame, frame, …) one stage of a run has (from its manifest)."""
    return len(_manifest_items(run, stage))


def read_stage_timings(run) -> dict[str, dict]:
    """Seconds of every stage that has run in ``run``, from the manifests: ``{stage:
    {"item_seconds": compute seconds summed over its items (when they were computed, even if
    this run found them cached), "wall_seconds": the last run's wall time of the stage,
    "items": item count}}``, in the order ``run.json`` lists the stages (others after)."""
    run = Path(run)
    try:
        order = [s["name"] for s in json.loads((run / "run.json").read_text())["stages"]]
    except (OSError, ValueError, KeyError, TypeError):
        order = []
    names = order + sorted(p.parent.name for p in run.glob(f"*/{MANIFEST_NAME}")
                           if p.parent.name not in order)
    out = {}
    for name in names:
        path = run / name / MANIFEST_NAME
        if not path.is_file():
            continue
        doc = json.loads(path.read_text())
        items = doc.get("items", {})
        out[name] = {"item_seconds": float(sum((it.get("timing") or {}).get("seconds") or 0.0
                                               for it in items.values())),
                     "wall_seconds": float((doc.get("timing") or {}).get("wall_seconds") or 0.0),
                     "items": len(items)}
    return out
