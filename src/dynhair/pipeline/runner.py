"""Run stages over a capture into a run folder, with caching and resume.

``run_pipeline(capture, RUN, stages)`` orders the stages by their inputs,
computes each stage's cache key, skips the items already done under that key
and the current content of the upstream items they read, and sends the others
to an executor, one stage (one pass of a multi-pass stage) at a time. See
:mod:`dynhair.pipeline` for the layout of ``RUN/`` and how resume works, and
:mod:`dynhair.pipeline.stage` for windows, sequence items and passes.

``RUN/<stage>/manifest.json`` is reproducible: two identical runs from scratch
write identical manifests except under the ``"timing"`` keys (per item and for
the stage), which hold every wall-clock, CPU and memory figure; the content
hashes cover the item files only.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import time
import uuid
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from .cache import (
    MARKER_NAME,
    TMP_PREFIX,
    capture_fingerprint,
    content_hash,
    inputs_hash,
    read_capture_index,
    read_marker,
    remove_tree,
)
from .context import StageContext, UpstreamInfo
from .executor import ItemResult, ItemTask, LocalExecutor, execute_item
from .stage import (
    Item,
    Stage,
    canonical_config_json,
    frame_span,
    item_dependencies,
    stage_key,
    topological_order,
)

__all__ = ["PipelineError", "RunSummary", "StageFailed", "StageSummary", "read_manifest", "run_pipeline"]

MANIFEST_NAME = "manifest.json"
RUN_FILE = "run.json"
LOCK_FILE = ".lock"


class PipelineError(RuntimeError):
    """A pipeline could not run (bad stages, locked run folder, ...)."""


class StageFailed(PipelineError):
    """Some items of a stage failed; the others' finished work is kept.

    Attributes
    ----------
    stage : str
    failures : list of (str, str)
        (item name, traceback summary) per failed item.
    """

    def __init__(self, stage: str, stage_dir: Path, n_items: int, failures: list[tuple[str, str]]):
        self.stage, self.failures = stage, failures
        lines = [
            f"stage {stage!r} failed on {len(failures)} of {n_items} items "
            "(finished items are kept; fix the cause and run again to resume):"
        ]
        for item, summary in failures[:10]:
            lines.append(f"  - item {item}: " + summary.replace("\n", "\n    "))
        if len(failures) > 10:
            lines.append(f"  ... and {len(failures) - 10} more")
        lines.append(f"full tracebacks: {stage_dir}/<item>.error.txt")
        super().__init__("\n".join(lines))


@dataclass
class StageSummary:
    """What happened to one stage in a run.

    Attributes
    ----------
    name, key : str
    dir : Path
        ``RUN/<stage>/``.
    items : int
        Items of the stage.
    computed, skipped, failed : int
        Items computed now, found done (cache hits), failed now.
    seconds : float
        Wall-clock seconds spent on the stage in this run.
    """

    name: str
    key: str
    dir: Path
    items: int
    computed: int = 0
    skipped: int = 0
    failed: int = 0
    seconds: float = 0.0


@dataclass
class RunSummary:
    """Result of :func:`run_pipeline`: where the outputs are and what was done."""

    run_dir: Path
    capture: Path
    stages: list[StageSummary] = field(default_factory=list)

    def __getitem__(self, name: str) -> StageSummary:
        for s in self.stages:
            if s.name == name:
                return s
        raise KeyError(name)

    def __str__(self) -> str:
        lines = [f"run folder {self.run_dir} (capture {self.capture})"]
        for s in self.stages:
            lines.append(
                f"  {s.name:<20} {s.items:>6} items  {s.computed:>6} computed  {s.skipped:>6} cached  "
                f"{s.seconds:8.2f} s  -> {s.dir}"
            )
        return "\n".join(lines)


def _write_json_atomic(path: Path, obj) -> None:
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    with open(tmp, "w") as f:
        json.dump(obj, f, indent=1, sort_keys=True)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


@contextlib.contextmanager
def _run_lock(run_dir: Path):
    """Exclusive lock on ``RUN/.lock``; released by the OS even on SIGKILL."""
    fd = os.open(run_dir / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise PipelineError(
                f"{run_dir} is in use by another dynhair run (or by its leftover workers); "
                "wait for it to finish or use another -o folder"
            ) from None
        yield
    finally:
        os.close(fd)


def _item_done(item_dir: Path, key: str, verify: bool) -> dict | None:
    """The marker if the item is done under ``key`` (files present, same sizes)."""
    marker = read_marker(item_dir)
    if marker is None or marker.get("key") != key:
        return None
    if marker.get("pruned"):        # a superseded pass of a prune_passes stage: no files
        return marker
    files = marker.get("files", {})
    for rel, size in files.items():
        p = item_dir / rel
        if not p.is_file() or p.stat().st_size != size:
            return None
    if verify and content_hash(item_dir)[0] != marker.get("content_hash"):
        return None
    return marker


def _prune_item(item_dir: Path) -> dict:
    """Delete a superseded pass item's files, keeping its marker (marked ``pruned``: its
    content hash still identifies what the next pass read). Returns the new marker."""
    marker = read_marker(item_dir) or {}
    if marker.get("pruned"):
        return marker
    marker = {**marker, "pruned": True}
    tmp = item_dir / f"{MARKER_NAME}.pruned.tmp"
    tmp.write_text(json.dumps(marker, indent=1, sort_keys=True))
    os.replace(tmp, item_dir / MARKER_NAME)          # marked first: a kill leaves no half item
    for entry in item_dir.iterdir():
        if entry.name != MARKER_NAME:
            remove_tree(entry)
    return marker


def _prepare_stage_dir(stage_dir: Path, items: list[Item], key: str, verify: bool, force: bool,
                       every: list[Item] | None = None) -> dict[str, dict]:
    """Clean a stage folder; return the markers of items done under ``key`` (inputs not yet checked).

    Removes stale ``.tmp-*`` folders, items of another key or without a marker,
    and items that are no longer part of the stage (e.g. fewer frames or passes); items of
    ``every`` (the stage's items over the whole capture) outside ``items`` (a run over part
    of the frames) are left as they are.
    Whether a returned item is still valid also depends on its inputs hash, which
    the caller checks once the upstream items are final.
    """
    stage_dir.mkdir(parents=True, exist_ok=True)
    wanted = {it.name for it in items}
    kept = {it.name for it in every or ()} - wanted
    done: dict[str, dict] = {}
    for entry in sorted(stage_dir.iterdir()):
        name = entry.name
        if name.startswith(TMP_PREFIX):
            remove_tree(entry)
        elif entry.is_dir() and name in kept:
            continue
        elif entry.is_dir():
            marker = None if force or name not in wanted else _item_done(entry, key, verify)
            if marker is None:
                remove_tree(entry)
            else:
                done[name] = marker
        elif (name.endswith(".error.txt") and name[: -len(".error.txt")] not in wanted
              and name[: -len(".error.txt")] not in kept):
            entry.unlink()
    return done


def _make_progress(enabled: bool):
    if not enabled:
        return contextlib.nullcontext(None)
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(
        TextColumn("[bold]{task.description:<18}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=Console(stderr=True),
    )


def _select(ordered: list[Stage], only: Sequence[str] | None) -> list[Stage]:
    """Stages named in ``only`` plus every stage they need, in order."""
    if only is None:
        return ordered
    by_name = {s.name: s for s in ordered}
    unknown = [n for n in only if n not in by_name]
    if unknown:
        raise PipelineError(f"unknown stage(s) {unknown}; the stages are {[s.name for s in ordered]}")
    needed: set[str] = set()
    todo = list(only)
    while todo:
        n = todo.pop()
        if n not in needed:
            needed.add(n)
            todo.extend(by_name[n].upstream)
    return [s for s in ordered if s.name in needed]


def run_pipeline(
    capture_path: str | os.PathLike,
    run_dir: str | os.PathLike,
    stages: Iterable[Stage],
    *,
    executor=None,
    only: Sequence[str] | None = None,
    force: bool = False,
    progress: bool = True,
    verify: bool = False,
    frames: range | None = None,
) -> RunSummary:
    """Run stages over a capture, resuming from what ``run_dir`` already holds.

    Parameters
    ----------
    capture_path : path
        Capture folder (``dynhair-capture/1``) or its ``capture.json``.
    run_dir : path
        Run folder ``RUN/``; created if missing.
    stages : iterable of Stage
        In any order; they are sorted by their inputs.
    executor : LocalExecutor or DaskExecutor, optional
        Default: a :class:`LocalExecutor` with one thread per CPU (closed at the
        end; an executor passed in is left open for reuse).
    only : sequence of str, optional
        Run only these stages and the upstream stages they need (whose finished
        items are reused).
    force : bool
        Recompute every item of the stages in ``only`` (all stages if ``only``
        is ``None``), even those already done.
    progress : bool
        Show a rich progress bar per stage on stderr.
    verify : bool
        Re-hash the files of finished items instead of checking sizes only.
    frames : range, optional
        Run only frames ``frames.start`` … ``frames.stop - 1`` of the capture (numbered
        as in the capture; ``dynhair run --frames A:B``). Frame items keep their capture
        frame number, so a later run over an overlapping range reuses the ones it shares;
        frame items outside the range are left as they are. Stages marked
        ``whole_capture`` run over every frame regardless; capture, sequence and view
        items of the other stages are keyed by the range (:func:`stage_key`).

    Returns
    -------
    RunSummary

    Raises
    ------
    StageFailed
        When items of a stage fail (after the stage's other items finished;
        later stages are not run).
    PipelineError
        On unknown stage names or a run folder in use by another run.
    ValueError
        On a missing or malformed ``capture.json``.
    """
    ordered = topological_order(stages)
    selected = _select(ordered, only)
    forced = {s.name for s in selected} if only is None else set(only)
    index = read_capture_index(capture_path)
    whole = range(index.frames)
    if frames is not None:
        frames = frame_span(frames)
        if frames.stop > index.frames:
            raise PipelineError(f"frames {frames.start}:{frames.stop} run past the capture's "
                                f"{index.frames} frames (0:{index.frames}); use a range inside it")
    span = whole if frames is None or frames == whole else frames
    partial = span != whole
    named = {s.name: s for s in ordered}
    for s in ordered:
        bad = [u for u in s.upstream if s.whole_capture and not named[u].whole_capture]
        if partial and bad:
            raise PipelineError(f"stage {s.name!r} runs over the whole capture but reads "
                                f"{bad}, which follow the frame range; mark them whole_capture")
    fingerprint = capture_fingerprint(index.root)
    run_dir = Path(run_dir).expanduser().resolve()
    run_dir.mkdir(parents=True, exist_ok=True)
    summary = RunSummary(run_dir=run_dir, capture=index.root)

    keys: dict[str, str] = {}
    stage_frames = {s.name: whole if s.whole_capture else span for s in ordered}
    for s in ordered:
        ranged = partial and not s.whole_capture and not s.granularity.has_frame
        keys[s.name] = stage_key(s, {u: keys[u] for u in s.upstream}, fingerprint,
                                 frames=span if ranged else None)
    by_name = {s.name: s for s in ordered}

    own_executor = executor is None
    if own_executor:
        executor = LocalExecutor()
    try:
        with _run_lock(run_dir), _make_progress(progress) as bars:
            _write_json_atomic(
                run_dir / RUN_FILE,
                {
                    "capture": str(index.root),
                    "capture_fingerprint": fingerprint,
                    "frames": [span.start, span.stop],
                    "stages": [
                        {"name": s.name, "key": keys[s.name], "inputs": list(s.inputs),
                         "granularity": s.granularity.value, "window": s.window, "passes": s.passes}
                        for s in ordered
                    ],
                    "updated_at": time.time(),
                },
            )
            hashes: dict[str, dict[str, str]] = {}  # stage -> item (last pass) -> content hash
            for s in selected:
                job = _StageJob(s, keys, by_name, index, fingerprint, run_dir, hashes,
                                stage_frames[s.name])
                summary.stages.append(job.run(executor, bars, force=s.name in forced and force, verify=verify))
    finally:
        if own_executor:
            executor.close()
    return summary


@dataclass
class _StageJob:
    """One stage of a run: its items, their inputs hashes, the passes in order."""

    stage: Stage
    keys: dict[str, str]
    by_name: dict[str, Stage]
    index: object  # CaptureIndex
    fingerprint: str
    run_dir: Path
    hashes: dict[str, dict[str, str]]
    frames: range  # the frames this stage runs (the capture's, or a run's range)

    def _inputs_hash(self, item: Item, own: dict[str, str]) -> str:
        """Inputs hash of ``item``: upstream items it depends on, and its previous pass."""
        st, views, frames = self.stage, self.index.views, self.frames
        entries = []
        for u in st.upstream:
            table = self.hashes[u]
            for dep in item_dependencies(item, st.window, self.by_name[u].granularity, views, frames,
                                         st.all_views):
                entries.append((u, dep.name, table[dep.name]))
        if (item.pass_index or 1) > 1:
            for dep in item_dependencies(item, st.window, st.granularity, views, frames, st.all_views):
                name = dep.in_pass(item.pass_index - 1).name
                entries.append((st.name, name, own[name]))
        return inputs_hash(entries)

    def _reads_pruned(self, item: Item, markers: dict) -> bool:
        """Whether ``item`` (to be computed) reads a pruned item of its previous pass."""
        st = self.stage
        if not st.prune_passes or (item.pass_index or 1) < 2:
            return False
        deps = item_dependencies(item, st.window, st.granularity, self.index.views, self.frames,
                                 st.all_views)
        return any(markers.get(d.in_pass(item.pass_index - 1).name, ({}, ""))[0].get("pruned")
                   for d in deps)

    def run(self, executor, bars, *, force: bool, verify: bool) -> StageSummary:
        t0 = time.perf_counter()
        stage, run_dir, index = self.stage, self.run_dir, self.index
        key = self.keys[stage.name]
        stage_dir = run_dir / stage.name
        items = stage.items(index.views, self.frames)
        every = stage.items(index.views, index.frames)   # items of other ranges are kept
        candidates = _prepare_stage_dir(stage_dir, items, key, verify, force, every)
        result = StageSummary(stage.name, key, stage_dir, len(items))
        upstream = {
            u: UpstreamInfo(u, run_dir / u, self.by_name[u].granularity, self.keys[u], self.by_name[u].passes)
            for u in stage.upstream
        }
        own_info = UpstreamInfo(stage.name, stage_dir, stage.granularity, key, stage.passes)
        base_ctx = dict(
            stage=stage.name,
            run_dir=run_dir,
            capture_path=index.root,
            capture_fingerprint=self.fingerprint,
            views=index.views,
            frames=index.frames,
            run_frames=None if self.frames == range(index.frames) else self.frames,
            upstream=upstream,
            window=stage.window,
            all_views=stage.all_views,
            own=own_info if stage.passes > 1 else None,
        )
        func_ref = stage.func_ref
        bar = bars.add_task(stage.name, total=len(items)) if bars is not None else None
        passes = [None] if stage.passes == 1 else list(range(1, stage.passes + 1))
        for attempt in (0, 1):
            own: dict[str, str] = {}  # item name (with pass) -> content hash
            markers: dict[str, tuple[dict, str]] = {}  # item name -> (marker, "cached" | "computed")
            results: dict[str, ItemResult] = {}
            failures: list[tuple[str, str]] = []
            restart = False
            for p in passes:
                tasks = []
                for it in (i for i in items if i.pass_index == p):
                    ih = self._inputs_hash(it, own)
                    marker = candidates.get(it.name)
                    usable = not (marker or {}).get("pruned") or p != passes[-1]
                    if marker is not None and marker.get("inputs_hash") == ih and usable:
                        markers[it.name] = (marker, "cached")
                        own[it.name] = marker["content_hash"]
                        if bar is not None and attempt == 0:
                            bars.advance(bar)
                        continue
                    if marker is not None:  # done under an older content of its inputs: never trusted
                        remove_tree(stage_dir / it.name)
                    if self._reads_pruned(it, markers):
                        restart = True      # its previous pass's files are gone: start over
                        break
                    ctx = StageContext(**base_ctx, item=it)
                    tasks.append(ItemTask(func_ref, stage.name, key, it, stage.config, stage.outputs,
                                          stage_dir, ctx, ih))
                if restart:
                    break
                for r in executor.run(execute_item, tasks) if tasks else ():
                    results[r.item.name] = r
                    marker = read_marker(stage_dir / r.item.name) if r.ok else None
                    if marker is not None:
                        markers[r.item.name] = (marker, "computed")
                        own[r.item.name] = marker["content_hash"]
                    else:
                        failures.append((r.item.name, r.error or "its done-marker is missing after commit"))
                    if bar is not None:
                        bars.advance(bar)
                if failures:
                    break  # later passes need this one complete
                if stage.prune_passes and p is not None and p >= 2:
                    for it in (i for i in items if i.pass_index == p - 1):
                        markers[it.name] = (_prune_item(stage_dir / it.name), markers[it.name][1])
            if not restart:
                break
            for it in items:            # attempt 1 recomputes every pass from pass 1
                remove_tree(stage_dir / it.name)
            candidates = {}
        result.skipped = sum(1 for _, status in markers.values() if status == "cached")
        result.computed = sum(1 for _, status in markers.values() if status == "computed")
        result.failed = len(failures)
        result.seconds = time.perf_counter() - t0
        _write_manifest(stage, key, self.keys, stage_dir, items, markers, results, result.seconds)
        if failures:
            failures.sort()
            raise StageFailed(stage.name, stage_dir, len(items), failures)
        last = stage.passes if stage.passes > 1 else None
        self.hashes[stage.name] = {it.in_pass(None).name: own[it.name] for it in items if it.pass_index == last}
        return result


def read_manifest(run_dir: str | os.PathLike, stage: str) -> dict:
    """``RUN/<stage>/manifest.json`` as a dict (see :func:`run_pipeline`).

    Raises
    ------
    FileNotFoundError
        If the stage has not run in that folder.
    """
    path = Path(run_dir) / stage / MANIFEST_NAME
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no manifest; run the stage {stage!r} into {run_dir} first")
    return json.loads(path.read_text())


def _write_manifest(stage, key, keys, stage_dir, items, markers, results, wall_seconds) -> None:
    """``RUN/<stage>/manifest.json``: key, config, per-item files and hashes; timings under "timing"."""
    entries = {}
    for it in items:
        if it.name not in markers:
            r = results.get(it.name)
            entries[it.name] = {"status": "failed" if r is not None else "missing",
                                **({"error": r.error} if r is not None else {})}
            continue
        marker, status = markers[it.name]
        entries[it.name] = {
            "status": status,
            "files": marker.get("files"),
            "content_hash": marker.get("content_hash"),
            "inputs_hash": marker.get("inputs_hash"),
            "timing": marker.get("timing", {}),
        }
    ok = [e for e in entries.values() if e["status"] in ("computed", "cached")]
    seconds = [e["timing"]["seconds"] for e in ok if e["timing"].get("seconds") is not None]
    _write_json_atomic(
        stage_dir / MANIFEST_NAME,
        {
            "stage": stage.name,
            "version": stage.version,
            "function": stage.func_ref,
            "granularity": stage.granularity.value,
            "window": stage.window,
            "passes": stage.passes,
            "key": key,
            "config": json.loads(canonical_config_json(stage.config)),
            "inputs": list(stage.inputs),
            "upstream_keys": {u: keys[u] for u in stage.upstream},
            "outputs": list(stage.outputs),
            "complete": len(ok) == len(items),
            "n_items": len(items),
            "totals": {"bytes": sum(sum((e["files"] or {}).values()) for e in ok)},
            "timing": {
                "wall_seconds": round(wall_seconds, 6),
                "item_seconds": round(sum(seconds), 6),
                "mean_item_seconds": round(sum(seconds) / len(seconds), 6) if seconds else None,
                "peak_rss_mb": max((e["timing"].get("peak_rss_mb") or 0 for e in ok), default=None),
            },
            "items": entries,
        },
    )
