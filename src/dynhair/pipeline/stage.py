"""Stages: a named per-item function, its config, inputs, outputs, granularity, window, passes.

A :class:`Stage` describes one step of the reconstruction. The pipeline calls its
function once per *item*; the stage's *granularity* says what an item is:

=============== ====================================== =========================
granularity     one task per                           item directory name
=============== ====================================== =========================
``capture``     the whole capture                      ``capture``
``sequence``    the whole frame sequence (one pass)    ``sequence``
``view``        camera view                            ``cam00``
``frame``       frame index                            ``f000012``
``view_frame``  (view, frame) pair                     ``cam00_f000012``
*passes = n*    each of the above, once per pass p     ``p03_f000012``, ``p03_sequence``, ...
=============== ====================================== =========================

``capture`` and ``sequence`` items behave alike (one item that reads every
upstream item); ``sequence`` names a whole-sequence pass over frame data (§5.2
length correction), ``capture`` names work on the capture as a whole (head
tracking, a colour model).

What an item reads
------------------
An item depends on the upstream items that *match* it, and may read nothing else:
the same view where both have one, the same frame where both have one, every
view / frame where the item has none. ``window = k`` (``frame`` and
``view_frame`` stages) widens the frame match to t − k … t + k, clipped to the
sequence, e.g. the §5.3 E-step's Δ = −3 … 3 is ``window=3``:

========================= ========================= ===================================
item                      upstream granularity      items it may read
========================= ========================= ===================================
``f000012``, window 3     ``frame``                 ``f000009`` … ``f000015``
``f000012``, window 3     ``view_frame``            every view × ``f000009`` … ``f000015``
``cam00``                 ``view_frame``            ``cam00_f000000`` … ``cam00_f(T−1)``
any                       ``capture``/``sequence``  ``capture`` / ``sequence``
``capture``/``sequence``  any                       every item
========================= ========================= ===================================

The runner runs an item only once every item it depends on is done (today a
barrier: a stage, or a pass, starts when the previous one is complete), and the
item is cached under its stage key *and* the content hashes of exactly those
upstream items: recompute frame 13 of an upstream stage with new bytes and only
the windowed items that cover frame 13 recompute; recompute it with the same
bytes and nothing downstream does. :class:`~dynhair.pipeline.context.StageContext`
refuses to open any other item (:class:`UndeclaredInputError`), so a stage
cannot silently depend on more than it declared.

Iterated stages (``passes = n``)
--------------------------------
``Stage(..., granularity="frame", window=3, passes=10)`` runs the function n
times over all items: pass 1 reads the declared inputs; pass p > 1 also reads
pass p − 1 of itself, through ``ctx.previous(item)``, within the same window
(EM iteration p + 1 of frame t reads iteration p of frames t − 3 … t + 3, §5.3).
Every pass of every item is its own cached, resumable item (``p01_f000012`` …
``p10_f000012``); a pass starts when the previous pass is complete. Downstream
stages see only the last pass, under the plain item names (``ctx.input("em")``
is ``RUN/em/p10_f…``). ``passes`` is not part of the stage key and a pass must
not depend on n: raising ``passes`` from 10 to 15 reuses passes 1–10 and
computes 11–15 (lowering it drops the extra passes). There is no early stop:
a stage that converges before pass n writes its converged result again. A
whole-sequence step before the iterations (length correction) is a
``sequence`` stage that the iterated stage lists among its inputs.

``prune_passes=True`` bounds the disk an iterated stage takes: once pass p is
complete, the files of pass p − 1 are deleted (nothing reads them any more);
their markers stay, marked ``"pruned"``, so the content hashes that pass p's
cache entries name are still known and a resumed run skips the pruned passes.
At most two passes are on disk (the last complete one and the one running).
Should a pass need an item whose previous pass was pruned (its files were
lost, or ``passes`` was lowered below the last complete pass), the stage is
recomputed from pass 1.

The per-item function
---------------------
The function has the signature ``func(item, config, ctx, out)``:

- ``item`` : :class:`Item`, which view, frame and pass to process;
- ``config`` : the stage's frozen dataclass (or ``None``);
- ``ctx`` : :class:`dynhair.pipeline.context.StageContext`, opens the capture and
  the outputs of the upstream items it may read, lazily, from disk;
- ``out`` : :class:`pathlib.Path`, an empty directory to write the item's files into.

Its results are the files it writes; they are content-hashed, so they must not
hold timings or other run-to-run noise. It returns ``None`` or a dict of
timings (``{"horizontal_seconds": 1.8}``: names to numbers), which go to the
item's done-marker and the stage's ``manifest.json`` under ``"timing"``, beside
the wall, CPU and memory figures the runner measures itself. The function must
be a module-level function (importable as ``module:function``) so that any
worker process or cluster node can import it; tasks carry that reference, the
item, the config and paths, never arrays.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import importlib
import json
import math
import re
from collections.abc import Callable, Iterable, Sequence
from pathlib import PurePath
from typing import Any

__all__ = [
    "Granularity",
    "Item",
    "Stage",
    "UndeclaredInputError",
    "canonical_config_json",
    "depends_on",
    "enumerate_items",
    "item_dependencies",
    "resolve_function",
    "function_reference",
    "stage_key",
    "topological_order",
    "window_frames",
    "frame_span",
]

CAPTURE_INPUT = "capture"
_SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


class Granularity(str, enum.Enum):
    """What one task of a stage covers (see the module docstring's table)."""

    CAPTURE = "capture"
    SEQUENCE = "sequence"
    VIEW = "view"
    FRAME = "frame"
    VIEW_FRAME = "view_frame"

    @property
    def has_view(self) -> bool:
        """Whether items of this granularity name a view."""
        return self in (Granularity.VIEW, Granularity.VIEW_FRAME)

    @property
    def has_frame(self) -> bool:
        """Whether items of this granularity name a frame."""
        return self in (Granularity.FRAME, Granularity.VIEW_FRAME)


class UndeclaredInputError(LookupError):
    """A stage function asked for an input item outside what its stage declared."""


@dataclasses.dataclass(frozen=True)
class Item:
    """One unit of work of a stage: a view and/or a frame, or the whole capture / sequence.

    Parameters
    ----------
    view : str or None
        View name from ``capture.json`` (``None`` unless the granularity is
        ``view`` or ``view_frame``).
    frame : int or None
        Frame index, from 0 (``None`` unless the granularity is ``frame`` or
        ``view_frame``).
    pass_index : int or None
        Pass p = 1 … n of a stage with ``passes = n > 1``; ``None`` otherwise.
    sequence : bool
        The single item of a ``sequence`` stage (``view`` and ``frame`` are ``None``).

    Examples
    --------
    >>> Item(view="cam00", frame=12).name
    'cam00_f000012'
    >>> Item().name, Item(sequence=True).name
    ('capture', 'sequence')
    >>> Item(frame=12, pass_index=3).name
    'p03_f000012'
    """

    view: str | None = None
    frame: int | None = None
    pass_index: int | None = None
    sequence: bool = False

    def __post_init__(self):
        if self.sequence and (self.view is not None or self.frame is not None):
            raise ValueError(f"a sequence item has no view or frame (got view={self.view!r}, frame={self.frame!r})")
        if self.pass_index is not None and self.pass_index < 1:
            raise ValueError(f"pass_index counts from 1, got {self.pass_index}")

    @property
    def name(self) -> str:
        """Directory name of the item inside ``RUN/<stage>/``."""
        if self.view is None and self.frame is None:
            base = "sequence" if self.sequence else "capture"
        elif self.frame is None:
            base = self.view
        else:
            frame = f"f{self.frame:06d}"
            base = frame if self.view is None else f"{self.view}_{frame}"
        return base if self.pass_index is None else f"p{self.pass_index:02d}_{base}"

    @property
    def granularity(self) -> Granularity:
        if self.view is None:
            if self.frame is None:
                return Granularity.SEQUENCE if self.sequence else Granularity.CAPTURE
            return Granularity.FRAME
        return Granularity.VIEW if self.frame is None else Granularity.VIEW_FRAME

    def in_pass(self, pass_index: int | None) -> Item:
        """The same item in another pass (``None``: a single-pass stage's item)."""
        return dataclasses.replace(self, pass_index=pass_index)

    def __str__(self) -> str:
        return self.name


def enumerate_items(
    granularity: Granularity | str, views: Sequence[str], frames: int | range, passes: int = 1
) -> list[Item]:
    """All items of a stage, in a stable order (passes, then views, then frames).

    Parameters
    ----------
    granularity : Granularity or str
        What one item covers.
    views : sequence of str
        View names of the capture, in ``capture.json`` order.
    frames : int or range
        Number of frames T of the capture, or the frames run (``range(a, b)``: frames
        a … b − 1, see :func:`frame_span`).
    passes : int
        Passes n of the stage; with n > 1 every item exists once per pass.

    Returns
    -------
    list of Item

    Examples
    --------
    >>> [i.name for i in enumerate_items("view_frame", ["a", "b"], 2)]
    ['a_f000000', 'a_f000001', 'b_f000000', 'b_f000001']
    >>> [i.name for i in enumerate_items("frame", ["a"], 2, passes=2)]
    ['p01_f000000', 'p01_f000001', 'p02_f000000', 'p02_f000001']
    """
    g = Granularity(granularity)
    if g is Granularity.CAPTURE:
        base = [Item()]
    elif g is Granularity.SEQUENCE:
        base = [Item(sequence=True)]
    elif g is Granularity.VIEW:
        base = [Item(view=v) for v in views]
    elif g is Granularity.FRAME:
        base = [Item(frame=t) for t in frame_span(frames)]
    else:
        base = [Item(view=v, frame=t) for v in views for t in frame_span(frames)]
    if passes == 1:
        return base
    return [it.in_pass(p) for p in range(1, passes + 1) for it in base]


def frame_span(frames: int | range) -> range:
    """The frames a run covers: ``range(T)`` for a number of frames T, else the range itself
    (``dynhair run --frames A:B``: frames A … B − 1, numbered as in the capture).

    Examples
    --------
    >>> frame_span(3), frame_span(range(2, 5))
    (range(0, 3), range(2, 5))
    """
    if isinstance(frames, range):
        if frames.step != 1 or len(frames) == 0 or frames.start < 0:
            raise ValueError(f"frames {frames}: need a non-empty range of step 1 from >= 0")
        return frames
    return range(int(frames))


def window_frames(item: Item, window: int, frames: int | range) -> range:
    """Frames t − k … t + k of a frame item's window, clipped to the frames run
    (0 … T − 1, or the range).

    Parameters
    ----------
    item : Item
        The reading item; without a frame, its window is the whole sequence.
    window : int
        Half-width k of the window in frames (0: the item's own frame).
    frames : int or range
        Number of frames T, or the frames run (:func:`frame_span`).

    Returns
    -------
    range

    Examples
    --------
    >>> list(window_frames(Item(frame=1), 3, 10))
    [0, 1, 2, 3, 4]
    >>> window_frames(Item(), 3, 10)
    range(0, 10)
    """
    span = frame_span(frames)
    if item.frame is None:
        return span
    return range(max(span.start, item.frame - window), min(span.stop, item.frame + window + 1))


def depends_on(item: Item, window: int, upstream: Item, all_views: bool = False) -> bool:
    """Whether ``item`` (of a stage with ``window``) may read ``upstream`` (pass ignored).

    The rule of the module docstring: same view where both name one (any view with
    ``all_views``, e.g. multi-view stereo reading every view's mask at its frame), a frame
    within the window where both name one.

    Examples
    --------
    >>> depends_on(Item(frame=5), 1, Item(view="cam01", frame=6))
    True
    >>> depends_on(Item(view="cam00", frame=5), 1, Item(view="cam01", frame=5))
    False
    >>> depends_on(Item(view="cam00", frame=5), 0, Item(view="cam01", frame=5), all_views=True)
    True
    """
    if not all_views and item.view is not None and upstream.view is not None and item.view != upstream.view:
        return False
    if item.frame is not None and upstream.frame is not None and abs(item.frame - upstream.frame) > window:
        return False
    return True


def item_dependencies(
    item: Item, window: int, upstream: Granularity | str, views: Sequence[str],
    frames: int | range, all_views: bool = False,
) -> list[Item]:
    """The items of an upstream stage that ``item`` depends on, in order (views, then frames).

    Parameters
    ----------
    item : Item
        The reading item (its pass is ignored).
    window : int
        The reading stage's window half-width k.
    upstream : Granularity or str
        Granularity of the upstream stage.
    views : sequence of str
        View names of the capture.
    frames : int or range
        Number of frames T, or the frames run (:func:`frame_span`).
    all_views : bool
        The reading stage's ``all_views``: every view of the upstream, not only its own.

    Returns
    -------
    list of Item
        Upstream items without a pass (a multi-pass upstream is read at its last pass).

    Examples
    --------
    >>> [i.name for i in item_dependencies(Item(frame=0), 1, "view_frame", ["a", "b"], 5)]
    ['a_f000000', 'a_f000001', 'b_f000000', 'b_f000001']
    """
    g = Granularity(upstream)
    if not (g.has_view or g.has_frame):
        return enumerate_items(g, views, frames)
    vs = [item.view] if (g.has_view and item.view is not None and not all_views) else list(views)
    ts = window_frames(item, window, frames)
    if g is Granularity.VIEW:
        return [Item(view=v) for v in vs]
    if g is Granularity.FRAME:
        return [Item(frame=t) for t in ts]
    return [Item(view=v, frame=t) for v in vs for t in ts]


def function_reference(func: Callable | str) -> str:
    """``"module:qualname"`` of a module-level function, checked to import back.

    Raises
    ------
    ValueError
        If the function is a lambda, a closure or otherwise not importable by
        name (workers on other processes or machines could not run it).
    """
    if isinstance(func, str):
        resolve_function(func)
        return func
    module = getattr(func, "__module__", None)
    qualname = getattr(func, "__qualname__", None)
    if not module or not qualname or "<" in qualname or module == "__main__":
        raise ValueError(
            f"stage function {func!r} must be a module-level function of an importable "
            "module (not a lambda, closure or __main__ function) so that worker processes "
            "and cluster nodes can import it by name"
        )
    ref = f"{module}:{qualname}"
    if resolve_function(ref) is not func:
        raise ValueError(f"stage function {func!r} does not import back as {ref!r}")
    return ref


def resolve_function(ref: str) -> Callable:
    """Import ``"package.module:function"`` and return the function."""
    module_name, sep, qualname = ref.partition(":")
    if not sep or not module_name or not qualname:
        raise ValueError(f"function reference {ref!r} is not of the form 'module:function'")
    try:
        obj: Any = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"cannot import module {module_name!r} of stage function {ref!r}: {exc}") from exc
    for part in qualname.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise ValueError(f"module {module_name!r} has no {qualname!r} (stage function {ref!r})") from None
    if not callable(obj):
        raise ValueError(f"stage function {ref!r} is not callable")
    return obj


def _jsonable(value: Any) -> Any:
    """Plain JSON types from dataclass fields: tuples to lists, paths to str, enums to values."""
    if isinstance(value, enum.Enum):
        return _jsonable(value.value)
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, PurePath):
        return str(value)
    if isinstance(value, bool) or value is None or isinstance(value, (int, str)):
        return value
    if isinstance(value, float):
        if not math.isfinite(value):
            return repr(value)  # JSON has no inf/nan; keep them distinct in the key
        return value
    if hasattr(value, "item") and getattr(value, "shape", None) == ():
        return _jsonable(value.item())  # numpy scalar
    raise TypeError(
        f"config value {value!r} of type {type(value).__name__} has no canonical JSON form; "
        "use numbers, strings, bools, None, tuples, lists, dicts, enums or paths"
    )


def canonical_config_json(config: Any) -> str:
    """Canonical JSON of a stage config: sorted keys, no whitespace.

    Parameters
    ----------
    config : frozen dataclass instance or None

    Examples
    --------
    >>> @dataclasses.dataclass(frozen=True)
    ... class C:
    ...     sigma: float = 2.0
    ...     offsets: tuple = (-1, 1)
    >>> canonical_config_json(C())
    '{"offsets":[-1,1],"sigma":2.0}'
    """
    if config is None:
        return "null"
    if not (dataclasses.is_dataclass(config) and not isinstance(config, type)):
        raise TypeError(f"stage config must be a frozen dataclass instance or None, got {type(config).__name__}")
    return json.dumps(_jsonable(dataclasses.asdict(config)), sort_keys=True, separators=(",", ":"))


@dataclasses.dataclass(frozen=True)
class Stage:
    """One step of the pipeline.

    Parameters
    ----------
    name : str
        Stage name, also its directory ``RUN/<name>/`` (letters, digits, ``._-``).
    func : callable or str
        Module-level per-item function ``func(item, config, ctx, out) -> None``
        or its ``"module:function"`` reference.
    config : frozen dataclass instance or None
        Parameters; their canonical JSON enters the cache key. Its class, like
        the function, must be importable by workers (module level).
    inputs : tuple of str
        Names of upstream stages this one reads, and/or ``"capture"``.
    outputs : tuple of str
        Files (or directories, e.g. a ``.zarr`` store) each item must write
        into ``out``; checked after every item.
    granularity : Granularity or str
        ``"capture"``, ``"sequence"``, ``"view"``, ``"frame"`` or ``"view_frame"``.
    version : int
        Bump when the function's results change for the same config: it enters
        the cache key, so old outputs are recomputed.
    window : int
        Half-width k, in frames, of the window of upstream frames each item
        reads (t − k … t + k, clipped); ``frame`` and ``view_frame`` stages
        only. Part of the cache key.
    passes : int
        Run the function n times over all items, pass p reading pass p − 1 of
        itself (see the module docstring). Not part of the cache key.
    all_views : bool
        A view item reads every view of its upstream stages (at the frames of its
        window), not only its own: multi-view stereo needs the other views' masks
        and orientations at its frame. Part of the cache key when set.
    prune_passes : bool
        With ``passes > 1``: delete pass p − 1's files once pass p is complete (see the
        module docstring). Not part of the cache key.
    whole_capture : bool
        The stage runs over every frame of the capture whatever frames a run asks for
        (``run_pipeline(frames=range(a, b))``, ``dynhair run --frames A:B``): a stage whose
        items ignore the frames (a classifier trained once) or one whose result must not
        depend on the range, so that the frame items reading it are reused between ranges
        (the head pose, smoothed over the whole sequence). Its upstream stages must be
        whole-capture too.

    Examples
    --------
    >>> Stage("em", "dynhair.pipeline.stage:stage_key", granularity="frame", window=3, passes=10).passes
    10
    """

    name: str
    func: Callable | str
    config: Any = None
    inputs: tuple[str, ...] = (CAPTURE_INPUT,)
    outputs: tuple[str, ...] = ()
    granularity: Granularity | str = Granularity.FRAME
    version: int = 1
    window: int = 0
    passes: int = 1
    all_views: bool = False
    whole_capture: bool = False
    prune_passes: bool = False

    def __post_init__(self):
        if not isinstance(self.name, str) or not _SAFE_NAME.match(self.name) or self.name == CAPTURE_INPUT:
            raise ValueError(
                f"stage name {self.name!r} must be letters, digits, '.', '_' or '-' "
                f"(and not {CAPTURE_INPUT!r}); it names the folder RUN/<name>/"
            )
        object.__setattr__(self, "granularity", Granularity(self.granularity))
        object.__setattr__(self, "inputs", tuple(self.inputs))
        object.__setattr__(self, "outputs", tuple(self.outputs))
        for field_name in ("window", "passes", "version"):
            value = getattr(self, field_name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise TypeError(f"stage {self.name!r}: {field_name} must be an int, got {value!r}")
        if self.window < 0:
            raise ValueError(f"stage {self.name!r}: window must be >= 0 frames, got {self.window}")
        if self.window and not self.granularity.has_frame:
            raise ValueError(
                f"stage {self.name!r}: window={self.window} needs frame items; granularity "
                f"{self.granularity.value!r} has none (use 'frame' or 'view_frame', or window=0)"
            )
        if self.passes < 1:
            raise ValueError(f"stage {self.name!r}: passes must be >= 1, got {self.passes}")
        if self.name in self.inputs:
            raise ValueError(
                f"stage {self.name!r} lists itself among its inputs; to read its own previous "
                "pass use passes=n and ctx.previous(...)"
            )
        if self.config is not None and not (
            dataclasses.is_dataclass(self.config) and self.config.__dataclass_params__.frozen
        ):
            raise TypeError(f"stage {self.name!r}: config must be a frozen dataclass instance or None")
        canonical_config_json(self.config)  # fail now, not inside a worker
        function_reference(self.func)
        for out in self.outputs:
            if PurePath(out).is_absolute() or ".." in PurePath(out).parts:
                raise ValueError(f"stage {self.name!r}: output {out!r} must be a relative path inside the item folder")

    @property
    def func_ref(self) -> str:
        """``"module:function"`` reference that workers import."""
        return function_reference(self.func)

    @property
    def upstream(self) -> tuple[str, ...]:
        """Inputs that are stages (``inputs`` without ``"capture"``)."""
        return tuple(i for i in self.inputs if i != CAPTURE_INPUT)

    def items(self, views: Sequence[str], frames: int | range) -> list[Item]:
        """Every item of the stage, all passes (see :func:`enumerate_items`)."""
        return enumerate_items(self.granularity, views, frames, self.passes)

    def final_item(self, item: Item) -> Item:
        """The item as downstream stages read it: at the last pass."""
        return item.in_pass(self.passes if self.passes > 1 else None)


def stage_key(stage: Stage, upstream_keys: dict[str, str], capture_fingerprint: str,
              frames: range | None = None) -> str:
    """Cache key of a stage: sha256 hex over everything its results depend on.

    Parameters
    ----------
    stage : Stage
    upstream_keys : dict of str to str
        Keys of the stages named in ``stage.inputs``.
    capture_fingerprint : str
        :func:`dynhair.pipeline.cache.capture_fingerprint` of the capture.
    frames : range or None
        The frames of a run over part of the capture, for a stage whose items span frames
        (capture, sequence and view items: their results depend on the range; frame items
        do not, so they are shared between ranges); None: the whole capture.
    """
    payload = {
        "stage": stage.name,
        "version": stage.version,
        "func": stage.func_ref,
        "granularity": stage.granularity.value,
        "window": stage.window,
        **({"all_views": True} if stage.all_views else {}),
        "config": canonical_config_json(stage.config),
        "upstream": {name: upstream_keys[name] for name in sorted(stage.upstream)},
        "capture": capture_fingerprint,
        **({"frames": [frames.start, frames.stop]} if frames is not None else {}),
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def topological_order(stages: Iterable[Stage]) -> list[Stage]:
    """Stages ordered so that each comes after its inputs (stable otherwise).

    Raises
    ------
    ValueError
        On duplicate names, inputs naming no stage, or cycles.
    """
    stages = list(stages)
    by_name: dict[str, Stage] = {}
    for s in stages:
        if s.name in by_name:
            raise ValueError(f"two stages are named {s.name!r}")
        by_name[s.name] = s
    for s in stages:
        missing = [i for i in s.upstream if i not in by_name]
        if missing:
            raise ValueError(
                f"stage {s.name!r} reads {missing}, which are not among the stages {sorted(by_name)}"
            )
    ordered: list[Stage] = []
    state: dict[str, int] = {}  # 1 = visiting, 2 = done

    def visit(s: Stage, path: tuple[str, ...]):
        if state.get(s.name) == 2:
            return
        if state.get(s.name) == 1:
            raise ValueError(f"stages form a cycle: {' -> '.join(path + (s.name,))}")
        state[s.name] = 1
        for up in s.upstream:
            visit(by_name[up], path + (s.name,))
        state[s.name] = 2
        ordered.append(s)

    for s in stages:
        visit(s, ())
    return ordered
