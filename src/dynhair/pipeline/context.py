"""What a stage function sees: the capture and upstream outputs, by name, from disk.

A :class:`StageContext` holds only paths and names, so it pickles cheaply to
worker processes and cluster nodes. Nothing is loaded until asked for:
``ctx.capture()`` loads the capture (once per worker process) and
``ctx.input("ribbons")`` is the path of the matching item folder of the
upstream stage ``ribbons``, whose files the function opens itself (``np.load``,
``zarr.open``, ... — lazily, chunk by chunk where that matters).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path

from .stage import Granularity, Item, enumerate_items

__all__ = ["StageContext", "UpstreamInfo"]


@dataclass(frozen=True)
class UpstreamInfo:
    """An upstream stage as seen from a downstream task: its folder and granularity."""

    name: str
    dir: Path
    granularity: Granularity
    key: str


@functools.lru_cache(maxsize=4)
def _load_capture_cached(path: str, fingerprint: str):
    from dynhair.capture import load_capture  # lazy: the pipeline itself does not need it

    return load_capture(path)


@dataclass(frozen=True)
class StageContext:
    """Read access for one stage task.

    Attributes
    ----------
    stage : str
        Name of the running stage.
    run_dir : Path
        The run folder ``RUN/``.
    capture_path : Path
        The capture folder.
    capture_fingerprint : str
        Cheap fingerprint of the capture (cache key of the in-process capture cache).
    views : tuple of str
        View names of the capture, in order.
    frames : int
        Number of frames T.
    upstream : dict of str to UpstreamInfo
        The stages named in the stage's inputs.
    item : Item
        The item this task computes.
    """

    stage: str
    run_dir: Path
    capture_path: Path
    capture_fingerprint: str
    views: tuple[str, ...]
    frames: int
    upstream: dict[str, UpstreamInfo] = field(default_factory=dict)
    item: Item = Item()

    def capture(self):
        """The capture, loaded with :func:`dynhair.capture.load_capture` (cached per process)."""
        return _load_capture_cached(str(self.capture_path), self.capture_fingerprint)

    def _upstream(self, stage: str) -> UpstreamInfo:
        try:
            return self.upstream[stage]
        except KeyError:
            raise KeyError(
                f"stage {self.stage!r} did not declare {stage!r} among its inputs "
                f"(declared: {sorted(self.upstream)}); add it to Stage.inputs"
            ) from None

    def input_items(self, stage: str) -> list[Item]:
        """All items of an upstream stage, in order (views, then frames)."""
        return enumerate_items(self._upstream(stage).granularity, self.views, self.frames)

    def input(self, stage: str, item: Item | None = None) -> Path:
        """Folder ``RUN/<stage>/<item>/`` of an upstream stage's item.

        Parameters
        ----------
        stage : str
            Upstream stage name (must be among this stage's inputs).
        item : Item, optional
            Which upstream item. If omitted, it is derived from the current item
            ``self.item``: the same item when the granularities match, the single
            item of a ``capture`` stage, the view of a ``view`` stage, or the frame
            of a ``frame`` stage.

        Returns
        -------
        Path
            Existing folder of the finished upstream item.
        """
        info = self._upstream(stage)
        if item is None:
            item = self._matching_item(info, self.item)
        folder = info.dir / item.name
        if not folder.is_dir():
            raise FileNotFoundError(f"{folder}: upstream item {item.name!r} of stage {stage!r} is missing")
        return folder

    @staticmethod
    def _matching_item(info: UpstreamInfo, like: Item) -> Item:
        g = info.granularity
        if g is Granularity.CAPTURE:
            return Item()
        if g is Granularity.VIEW and like.view is not None:
            return Item(view=like.view)
        if g is Granularity.FRAME and like.frame is not None:
            return Item(frame=like.frame)
        if g is Granularity.VIEW_FRAME and like.view is not None and like.frame is not None:
            return Item(view=like.view, frame=like.frame)
        raise ValueError(
            f"no single item of {g.value}-stage {info.name!r} matches item {like}; pass item= explicitly "
            "or iterate over ctx.input_items(...)"
        )
