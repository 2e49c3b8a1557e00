"""Stages: a named per-item function, its config, inputs, outputs and granularity.

A :class:`Stage` describes one step of the reconstruction. The pipeline calls its
function once per *item*; the stage's *granularity* says what an item is:

=============== ================================ ===================
granularity     one task per                     item directory name
=============== ================================ ===================
``capture``     the whole capture                ``capture``
``view``        camera view                      ``cam00``
``frame``       frame index                      ``f000012``
``view_frame``  (view, frame) pair               ``cam00_f000012``
=============== ================================ ===================

The per-item function has the signature ``func(item, config, ctx, out)``:

- ``item`` : :class:`Item`, which view and/or frame to process;
- ``config`` : the stage's frozen dataclass (or ``None``);
- ``ctx`` : :class:`dynhair.pipeline.context.StageContext`, opens the capture and
  the outputs of upstream stages by name, lazily, from disk;
- ``out`` : :class:`pathlib.Path`, an empty directory to write the item's files into.

It returns nothing: its results are the files it writes. The function must be
a module-level function (importable as ``module:function``) so that any worker
process or cluster node can import it; tasks carry that reference, the item,
the config and paths, never arrays.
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
    "canonical_config_json",
    "enumerate_items",
    "resolve_function",
    "function_reference",
    "stage_key",
    "topological_order",
]

CAPTURE_INPUT = "capture"
_SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


class Granularity(str, enum.Enum):
    """What one task of a stage covers."""

    CAPTURE = "capture"
    VIEW = "view"
    FRAME = "frame"
    VIEW_FRAME = "view_frame"


@dataclasses.dataclass(frozen=True)
class Item:
    """One unit of work of a stage: a view and/or a frame, or neither (whole capture).

    Parameters
    ----------
    view : str or None
        View name from ``capture.json`` (``None`` unless the granularity is
        ``view`` or ``view_frame``).
    frame : int or None
        Frame index, from 0 (``None`` unless the granularity is ``frame`` or
        ``view_frame``).

    Examples
    --------
    >>> Item(view="cam00", frame=12).name
    'cam00_f000012'
    >>> Item().name
    'capture'
    """

    view: str | None = None
    frame: int | None = None

    @property
    def name(self) -> str:
        """Directory name of the item inside ``RUN/<stage>/``."""
        if self.view is None and self.frame is None:
            return "capture"
        if self.frame is None:
            return self.view
        frame = f"f{self.frame:06d}"
        return frame if self.view is None else f"{self.view}_{frame}"

    @property
    def granularity(self) -> Granularity:
        if self.view is None:
            return Granularity.CAPTURE if self.frame is None else Granularity.FRAME
        return Granularity.VIEW if self.frame is None else Granularity.VIEW_FRAME

    def __str__(self) -> str:
        return self.name


def enumerate_items(granularity: Granularity | str, views: Sequence[str], frames: int) -> list[Item]:
    """All items of a stage, in a stable order (views, then frames).

    Parameters
    ----------
    granularity : Granularity or str
    views : sequence of str
        View names of the capture, in ``capture.json`` order.
    frames : int
        Number of frames T of the capture.

    Returns
    -------
    list of Item

    Examples
    --------
    >>> [i.name for i in enumerate_items("view_frame", ["a", "b"], 2)]
    ['a_f000000', 'a_f000001', 'b_f000000', 'b_f000001']
    """
    g = Granularity(granularity)
    if g is Granularity.CAPTURE:
        return [Item()]
    if g is Granularity.VIEW:
        return [Item(view=v) for v in views]
    if g is Granularity.FRAME:
        return [Item(frame=t) for t in range(frames)]
    return [Item(view=v, frame=t) for v in views for t in range(frames)]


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
        ``"capture"``, ``"view"``, ``"frame"`` or ``"view_frame"``.
    version : int
        Bump when the function's results change for the same config: it enters
        the cache key, so old outputs are recomputed.
    """

    name: str
    func: Callable | str
    config: Any = None
    inputs: tuple[str, ...] = (CAPTURE_INPUT,)
    outputs: tuple[str, ...] = ()
    granularity: Granularity | str = Granularity.FRAME
    version: int = 1

    def __post_init__(self):
        if not isinstance(self.name, str) or not _SAFE_NAME.match(self.name) or self.name == CAPTURE_INPUT:
            raise ValueError(
                f"stage name {self.name!r} must be letters, digits, '.', '_' or '-' "
                f"(and not {CAPTURE_INPUT!r}); it names the folder RUN/<name>/"
            )
        object.__setattr__(self, "granularity", Granularity(self.granularity))
        object.__setattr__(self, "inputs", tuple(self.inputs))
        object.__setattr__(self, "outputs", tuple(self.outputs))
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


def stage_key(stage: Stage, upstream_keys: dict[str, str], capture_fingerprint: str) -> str:
    """Cache key of a stage: sha256 hex over everything its results depend on.

    Parameters
    ----------
    stage : Stage
    upstream_keys : dict of str to str
        Keys of the stages named in ``stage.inputs``.
    capture_fingerprint : str
        :func:`dynhair.pipeline.cache.capture_fingerprint` of the capture.
    """
    payload = {
        "stage": stage.name,
        "version": stage.version,
        "func": stage.func_ref,
        "granularity": stage.granularity.value,
        "config": canonical_config_json(stage.config),
        "upstream": {name: upstream_keys[name] for name in sorted(stage.upstream)},
        "capture": capture_fingerprint,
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
