"""The registry of reconstruction stages that ``dynhair run`` executes.

:func:`default_stages` returns the pipeline's :class:`dynhair.pipeline.Stage`
objects with their default configs, in any order (the runner sorts them by
their inputs). Each module that implements a step of the reconstruction adds
its stage here; see :mod:`dynhair.pipeline.stage` for what a stage function
receives and writes.
"""

from __future__ import annotations

from dynhair.pipeline.stage import Stage

__all__ = ["default_stages"]


def default_stages() -> list[Stage]:
    """Stages run by ``dynhair run``, with default configs.

    Returns
    -------
    list of Stage
        §3 preprocessing (chessboard corners, head tracking, hair masks, scalp roots);
        later steps of the paper add theirs here as they land.
    """
    from dynhair.motion.stage import motion_stages
    from dynhair.preprocess.stages import preprocess_stages

    stages: list[Stage] = [*preprocess_stages(), *motion_stages()]
    # §3 ribbons read the line-aware MVS's oriented points: registered once that stage is
    from dynhair.static.stage import ribbons_stages

    if any(s.name == "hair_points" for s in stages):
        stages += ribbons_stages()
    return stages
