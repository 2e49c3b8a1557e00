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


def default_stages(ribbons: str = "real", spacetime=None) -> list[Stage]:
    """Stages run by ``dynhair run``, with default configs.

    Parameters
    ----------
    ribbons : str
        Where §5 takes its directed ribbons: ``"real"`` (the §3 ``ribbons`` stage; §5 is
        included once that stage is registered) or ``"gt"`` (the ``gt_ribbons`` stand-in from
        the GT strands, synthetic captures only; ``dynhair run --ribbons gt``).
    spacetime : SpacetimeConfig or None
        Config of the ``spacetime`` stage (default :class:`dynhair.spacetime.stage.SpacetimeConfig`).

    Returns
    -------
    list of Stage
        §3 preprocessing (chessboard corners, head tracking, hair masks, scalp roots),
        §4.1 motion paths, and §5 (``gt_ribbons``, ``spacetime``) as above.
    """
    from dynhair.motion.stage import motion_stages
    from dynhair.preprocess.stages import preprocess_stages
    from dynhair.spacetime.stage import spacetime_stages

    stages: list[Stage] = [*preprocess_stages(), *motion_stages()]
    if ribbons not in ("real", "gt"):
        raise ValueError(f"ribbons={ribbons!r}: use 'real' (the §3 ribbons stage) or 'gt'")
    if ribbons == "gt" or any(s.name == "ribbons" for s in stages):
        stages += spacetime_stages(ribbons, spacetime)
    return stages
