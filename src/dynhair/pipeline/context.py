"""What a stage function sees: the capture and the upstream items it may read, from disk.

A :class:`StageContext` holds only paths and names, so it pickles cheaply to
worker processes and cluster nodes. Nothing is loaded until asked for:
``ctx.capture()`` loads the capture (once per worker process) and
``ctx.input("ribbons")`` is the path of the matching item folder of the
upstream stage ``ribbons``, whose files the function opens itself (``np.load``,
``zarr.open``, ... — lazily, chunk by chunk where that matters).

The context knows which upstream items the current item depends on (the rule
and the ``window`` of :mod:`dynhair.pipeline.stage`) and refuses any other with
:class:`~dynhair.pipeline.stage.UndeclaredInputError`: the runner caches an item
under the content of exactly those items, so reading more would go stale silently.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path

from .stage import (
    Granularity,
    Item,
    UndeclaredInputError,
    depends_on,
    frame_span,
    item_dependencies,
    window_frames,
)

__all__ = ["StageContext", "UpstreamInfo"]


@dataclass(frozen=True)
class UpstreamInfo:
    """A stage as seen from a task that reads it: its folder, granularity and passes.

    Attributes
    ----------
    name : str
        Stage name.
    dir : Path
        ``RUN/<name>/``.
    granularity : Granularity
        What one of its items covers.
    key : str
        Its cache key.
    passes : int
        Its number of passes; readers downstream see the last one.
    """

    name: str
    dir: Path
    granularity: Granularity
    key: str
    passes: int = 1

    def folder(self, item: Item) -> Path:
        """``RUN/<name>/<item>/`` of a (pass-less) item at the stage's last pass."""
        return self.dir / item.in_pass(self.passes if self.passes > 1 else None).name


@functools.lru_cache(maxsize=4)
def _load_capture_cached(path: str, fingerprint: str):
    from dynhair.capture import load_capture  # lazy: the pipeline itself does not need it

    return load_capture(path)


def _window_text(item: Item, window: int, frames: int) -> str:
    ts = window_frames(item, window, frames)
    if item.frame is None or not len(ts):
        return "its view" if item.view is not None else "every item"
    span = f"frames {ts[0]}..{ts[-1]}" if len(ts) > 1 else f"frame {ts[0]}"
    return f"{span} (window={window})" + (f" of view {item.view}" if item.view is not None else "")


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
        Number of frames T of the capture.
    upstream : dict of str to UpstreamInfo
        The stages named in the stage's inputs.
    item : Item
        The item this task computes (with its pass, for a multi-pass stage).
    window : int
        The stage's window half-width k in frames.
    all_views : bool
        The stage's ``all_views``: a view item may read every view of its upstream stages.
    own : UpstreamInfo or None
        The running stage itself (read by :meth:`previous`), for a multi-pass stage.
    run_frames : range or None
        The frames this stage runs when a run covers part of the capture
        (``dynhair run --frames A:B``: ``range(A, B)``); None: all T (:attr:`frame_range`).
    """

    stage: str
    run_dir: Path
    capture_path: Path
    capture_fingerprint: str
    views: tuple[str, ...]
    frames: int
    upstream: dict[str, UpstreamInfo] = field(default_factory=dict)
    item: Item = Item()
    window: int = 0
    all_views: bool = False
    own: UpstreamInfo | None = None
    run_frames: range | None = None

    def capture(self):
        """The capture, loaded with :func:`dynhair.capture.load_capture` (cached per process)."""
        return _load_capture_cached(str(self.capture_path), self.capture_fingerprint)

    @property
    def pass_index(self) -> int:
        """Pass p = 1 … n of the current item (1 for a single-pass stage)."""
        return self.item.pass_index or 1

    @property
    def frame_range(self) -> range:
        """The frames this stage runs: the whole capture, or the run's ``--frames A:B``
        (capture frame numbers; a capture or view item covers exactly these)."""
        return frame_span(self.frames if self.run_frames is None else self.run_frames)

    @property
    def window_frames(self) -> range:
        """Frames t − k … t + k of the current item, clipped (all frames for an item without one)."""
        return window_frames(self.item, self.window, self.frame_range)

    def _upstream(self, stage: str) -> UpstreamInfo:
        try:
            return self.upstream[stage]
        except KeyError:
            hint = " (its own previous pass is ctx.previous(...))" if stage == self.stage else ""
            raise UndeclaredInputError(
                f"stage {self.stage!r} did not declare {stage!r} among its inputs "
                f"(declared: {sorted(self.upstream)}); add it to Stage.inputs{hint}"
            ) from None

    def input_items(self, stage: str) -> list[Item]:
        """The items of an upstream stage the current item may read, in order (views, then frames).

        Every item of the upstream stage for a ``capture`` or ``sequence`` item;
        the window's frames for a windowed item.
        """
        info = self._upstream(stage)
        return item_dependencies(self.item, self.window, info.granularity, self.views,
                                 self.frame_range,
                                 self.all_views)

    def _check(self, stage: str, info: UpstreamInfo, item: Item) -> None:
        if item.pass_index is not None:
            raise UndeclaredInputError(
                f"stage {self.stage!r} item {self.item}: pass {item.pass_index} of {stage!r} asked for; "
                "downstream stages read the last pass only (pass items without pass_index)"
            )
        if item.granularity is not info.granularity:
            raise UndeclaredInputError(
                f"stage {self.stage!r} item {self.item}: {stage!r} is a {info.granularity.value} stage, "
                f"it has no item {item.name!r}"
            )
        bad_frame = item.frame is not None and item.frame not in self.frame_range
        if bad_frame or (item.view is not None and item.view not in self.views):
            raise UndeclaredInputError(f"stage {self.stage!r}: {stage!r} has no item {item.name!r} in this capture")
        if not depends_on(self.item, self.window, item, self.all_views):
            raise UndeclaredInputError(
                f"stage {self.stage!r} item {self.item.in_pass(None)} reads {stage!r} item {item.name}, "
                f"outside what it declared: {_window_text(self.item, self.window, self.frame_range)}; "
                "widen Stage.window or read within it"
            )

    def input(self, stage: str, item: Item | None = None) -> Path:
        """Folder ``RUN/<stage>/<item>/`` of an upstream stage's item.

        Parameters
        ----------
        stage : str
            Upstream stage name (must be among this stage's inputs).
        item : Item, optional
            Which upstream item (without a pass: a multi-pass stage is read at
            its last pass). If omitted, it is derived from the current item:
            the same item when the granularities match, the single item of a
            ``capture`` or ``sequence`` stage, the view of a ``view`` stage, or
            the frame of a ``frame`` stage.

        Returns
        -------
        Path
            Existing folder of the finished upstream item.

        Raises
        ------
        UndeclaredInputError
            If the stage is not among the inputs, or the item is outside what
            the current item depends on (another view, a frame outside the window).
        """
        info = self._upstream(stage)
        if item is None:
            item = self._matching_item(info, self.item)
        self._check(stage, info, item)
        folder = info.folder(item)
        if not folder.is_dir():
            raise FileNotFoundError(f"{folder}: upstream item {item.name!r} of stage {stage!r} is missing")
        return folder

    def previous(self, item: Item | None = None) -> Path:
        """Folder of an item of the previous pass of this stage (pass p − 1 for pass p).

        Parameters
        ----------
        item : Item, optional
            Which item (without a pass); default the current one. It must lie
            within the stage's window, like any input.

        Raises
        ------
        UndeclaredInputError
            In pass 1 or a single-pass stage (there is no previous pass), or
            for an item outside the window.
        """
        if self.own is None or self.pass_index < 2:
            raise UndeclaredInputError(
                f"stage {self.stage!r} item {self.item}: pass {self.pass_index} has no previous pass "
                "(pass 1 reads the stage's inputs; declare passes=n to iterate)"
            )
        item = self.item.in_pass(None) if item is None else item
        self._check(self.stage, self.own, item)
        folder = self.own.dir / item.in_pass(self.pass_index - 1).name
        if not folder.is_dir():
            raise FileNotFoundError(f"{folder}: pass {self.pass_index - 1} of item {item} is missing")
        return folder

    @staticmethod
    def _matching_item(info: UpstreamInfo, like: Item) -> Item:
        g = info.granularity
        if g is Granularity.CAPTURE:
            return Item()
        if g is Granularity.SEQUENCE:
            return Item(sequence=True)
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
