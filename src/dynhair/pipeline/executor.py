"""Executors: run item tasks locally (threads or processes) or on a Dask cluster.

Every executor runs the same function, :func:`execute_item`, on the same
:class:`ItemTask` objects; a task holds a ``"module:function"`` reference, the
item, the config and paths — never arrays — and the worker writes the item's
files into the run folder itself. Results are those files, so the executor
cannot change them.

- :class:`LocalExecutor` — ``concurrent.futures`` on this machine,
  ``workers`` threads (default: the CPUs available to this process), or
  processes with ``processes=True`` (spawned, so that CPU-bound pure-Python
  stage code scales; NumPy, Numba and OpenCV kernels release the GIL and do
  well with threads).
- :class:`DaskExecutor` — ``dask.distributed``: ``DaskExecutor("tcp://host:8786")``
  connects to a running scheduler (start one with ``dask scheduler`` and
  ``dask worker tcp://host:8786`` on each node); ``DaskExecutor("local-cluster")``
  starts a :class:`distributed.LocalCluster` here. Workers must have
  ``dynhair`` installed and see the capture and run folders at the same paths
  (a shared filesystem).
"""

from __future__ import annotations

import os
import resource
import time
import traceback
import uuid
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor, ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .cache import commit_item, new_tmp_dir, remove_tree
from .context import StageContext
from .stage import Item, resolve_function

__all__ = [
    "DaskExecutor",
    "ItemResult",
    "ItemTask",
    "LocalExecutor",
    "available_cpus",
    "execute_item",
    "make_executor",
]


def available_cpus() -> int:
    """CPUs this process may run on (respects affinity masks and containers' cpusets)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


@dataclass(frozen=True)
class ItemTask:
    """Everything a worker needs to compute and commit one item (small, picklable).

    Attributes
    ----------
    func_ref : str
        ``"module:function"`` of the stage function.
    stage, key : str
        Stage name and cache key.
    item : Item
        The item to compute.
    config : frozen dataclass or None
        The stage's config.
    outputs : tuple of str
        Files the item must write.
    stage_dir : Path
        ``RUN/<stage>/``.
    context : StageContext
        What the function may read.
    inputs_hash : str
        :func:`dynhair.pipeline.cache.inputs_hash` of the upstream items it reads
        (recorded in the marker: the item is valid while they stay the same).
    """

    func_ref: str
    stage: str
    key: str
    item: Item
    config: Any
    outputs: tuple[str, ...]
    stage_dir: Path
    context: StageContext
    inputs_hash: str = ""


@dataclass(frozen=True)
class ItemResult:
    """Outcome of one task.

    Attributes
    ----------
    stage, item : str, Item
    ok : bool
    seconds : float
        Wall-clock seconds of the stage function.
    cpu_seconds : float
        CPU seconds of the worker thread during the function (Linux; else process).
    peak_rss_mb : float
        Peak resident memory of the worker *process* so far, MiB (shared by its threads).
    error : str or None
        Short traceback summary when ``ok`` is false; the full traceback is in
        ``RUN/<stage>/<item>.error.txt``.
    """

    stage: str
    item: Item
    ok: bool
    seconds: float = 0.0
    cpu_seconds: float = 0.0
    peak_rss_mb: float = 0.0
    error: str | None = None


_RUSAGE_THREAD = getattr(resource, "RUSAGE_THREAD", resource.RUSAGE_SELF)


def _cpu_time() -> float:
    ru = resource.getrusage(_RUSAGE_THREAD)
    return ru.ru_utime + ru.ru_stime


def _peak_rss_mb() -> float:
    # ru_maxrss is KiB on Linux
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def summarize_exception(exc: BaseException, frames: int = 3) -> str:
    """``Type: message`` plus the innermost ``frames`` frames, one line each."""
    # the runner's own frame says nothing about the failure
    tb = [f for f in traceback.extract_tb(exc.__traceback__) if f.filename != __file__][-frames:]
    where = [f"    at {Path(f.filename).name}:{f.lineno} in {f.name}" for f in tb]
    return "\n".join([f"{type(exc).__name__}: {exc}", *where])


def _reported_timings(value: Any, func_ref: str) -> dict[str, float]:
    """The stage function's return value as ``{name: number}`` timings (``None``: none)."""
    if value is None:
        return {}
    ok = isinstance(value, dict) and all(
        isinstance(k, str) and isinstance(v, (int, float)) and not isinstance(v, bool) for k, v in value.items()
    )
    if not ok:
        raise TypeError(
            f"{func_ref} returned {type(value).__name__} {value!r:.80}; a stage function returns None "
            "or a dict of timings {name: seconds} (results go into files)"
        )
    reserved = {"seconds", "cpu_seconds", "peak_rss_mb", "finished_at"} & set(value)
    if reserved:
        raise ValueError(f"{func_ref} returned timings named {sorted(reserved)}, which the runner measures itself")
    return {k: round(float(v), 6) for k, v in value.items()}


def execute_item(task: ItemTask) -> ItemResult:
    """Compute one item into a temporary folder and commit it atomically.

    Never raises for a failure of the stage function: the failure is returned
    (summary) and written to ``RUN/<stage>/<item>.error.txt`` (full traceback);
    the temporary folder is removed. The marker records the key, the inputs
    hash, the content hash of the files and, under ``"timing"``, the wall and
    CPU seconds, peak memory and the timings the function returned.
    """
    stage_dir = Path(task.stage_dir)
    name = task.item.name
    error_file = stage_dir / f"{name}.error.txt"
    tmp = new_tmp_dir(stage_dir, name)
    cpu0, t0 = _cpu_time(), time.perf_counter()
    try:
        func = resolve_function(task.func_ref)
        returned = func(task.item, task.config, task.context, tmp)
        seconds, cpu = time.perf_counter() - t0, _cpu_time() - cpu0
        reported = _reported_timings(returned, task.func_ref)
        missing = [o for o in task.outputs if not os.path.lexists(tmp / o)]
        if missing:
            raise RuntimeError(
                f"{task.func_ref} did not write the declared outputs {missing} for item {name!r} "
                f"(it wrote {sorted(p.name for p in tmp.iterdir())})"
            )
        rss = _peak_rss_mb()
        commit_item(
            tmp,
            stage_dir / name,
            {
                "stage": task.stage,
                "item": name,
                "key": task.key,
                "inputs_hash": task.inputs_hash,
                "timing": {
                    "seconds": round(seconds, 6),
                    "cpu_seconds": round(cpu, 6),
                    "peak_rss_mb": round(rss, 1),
                    "finished_at": round(time.time(), 3),
                    **reported,
                },
            },
        )
    except Exception as exc:  # report, keep the other items going
        remove_tree(tmp)
        full = "".join(traceback.format_exception(exc))
        try:
            error_file.write_text(f"stage {task.stage!r}, item {name!r}, key {task.key}\n\n{full}")
        except OSError:
            pass
        return ItemResult(task.stage, task.item, False, time.perf_counter() - t0, error=summarize_exception(exc))
    if error_file.exists():
        error_file.unlink()
    return ItemResult(task.stage, task.item, True, seconds, cpu, rss)


def _lost_result(task: ItemTask, exc: BaseException) -> ItemResult:
    """Result for a task whose worker died or could not run it."""
    return ItemResult(task.stage, task.item, False, error=f"worker lost: {summarize_exception(exc, frames=1)}")


class LocalExecutor:
    """Run tasks on this machine with a thread or process pool.

    Parameters
    ----------
    workers : int, optional
        Pool size; default :func:`available_cpus`.
    processes : bool
        Use spawned worker processes instead of threads.
    """

    def __init__(self, workers: int | None = None, *, processes: bool = False):
        if workers is not None and workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers = workers or available_cpus()
        self.processes = processes
        self._pool = None

    def _get_pool(self):
        if self._pool is None:
            if self.processes:
                import multiprocessing

                self._pool = ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"))
            else:
                self._pool = ThreadPoolExecutor(self.workers, thread_name_prefix="dynhair")
        return self._pool

    def run(self, fn: Callable[[ItemTask], ItemResult], tasks: Iterable[ItemTask]) -> Iterator[ItemResult]:
        """Submit every task; yield results as they complete."""
        pool = self._get_pool()
        futures: dict[Future, ItemTask] = {pool.submit(fn, t): t for t in tasks}
        try:
            for fut in as_completed(futures):
                try:
                    yield fut.result()
                except Exception as exc:  # e.g. BrokenProcessPool
                    yield _lost_result(futures[fut], exc)
        finally:
            for fut in futures:
                fut.cancel()

    def close(self):
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __repr__(self):
        return f"LocalExecutor(workers={self.workers}, processes={self.processes})"


class DaskExecutor:
    """Run tasks through ``dask.distributed``.

    Parameters
    ----------
    scheduler : str or distributed.Client
        ``"tcp://host:8786"`` (a running scheduler), ``"local-cluster"`` (start a
        :class:`distributed.LocalCluster` here), or an existing ``Client``
        (left open on :meth:`close`).
    n_workers : int, optional
        Workers of a ``"local-cluster"``; default :func:`available_cpus`.
    processes : bool
        Whether a ``"local-cluster"`` uses worker processes (default) or threads.
    """

    def __init__(self, scheduler: Any = "local-cluster", *, n_workers: int | None = None, processes: bool = True):
        import logging

        from distributed import Client, LocalCluster

        self._cluster = None
        self._own_client = True
        if isinstance(scheduler, Client):
            self.client, self._own_client = scheduler, False
        elif scheduler == "local-cluster":
            self._cluster = LocalCluster(
                n_workers=n_workers or available_cpus(),
                threads_per_worker=1,
                processes=processes,
                dashboard_address=None,
                silence_logs=logging.ERROR,
            )
            self.client = Client(self._cluster)
        else:
            try:
                self.client = Client(scheduler, timeout="20s")
            except (OSError, TimeoutError) as exc:
                raise ConnectionError(
                    f"cannot reach the Dask scheduler at {scheduler!r} ({exc}); start it with "
                    "'dask scheduler' and workers with 'dask worker ADDRESS', or use --scheduler local-cluster"
                ) from exc

    def run(self, fn: Callable[[ItemTask], ItemResult], tasks: Iterable[ItemTask]) -> Iterator[ItemResult]:
        """Submit every task to the cluster; yield results as they complete."""
        from distributed import as_completed as dask_as_completed

        batch = uuid.uuid4().hex[:8]
        futures = {}
        for t in tasks:
            fut = self.client.submit(fn, t, key=f"{t.stage}-{t.item.name}-{batch}", pure=False)
            futures[fut] = t
        try:
            for fut in dask_as_completed(list(futures)):
                try:
                    yield fut.result()
                except Exception as exc:  # KilledWorker, lost connection, ...
                    yield _lost_result(futures[fut], exc)
                fut.release()
        finally:
            for fut in futures:
                fut.cancel()

    def close(self):
        if self._own_client:
            self.client.close()
        if self._cluster is not None:
            self._cluster.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __repr__(self):
        return f"DaskExecutor({self.client.scheduler.address if self.client.scheduler else '?'})"


def make_executor(scheduler: str | None = None, workers: int | None = None, *, processes: bool = False):
    """Executor from command-line style options.

    Parameters
    ----------
    scheduler : str, optional
        ``None``: a :class:`LocalExecutor`; ``"local-cluster"`` or a scheduler
        address: a :class:`DaskExecutor`.
    workers : int, optional
        Local pool size, or the number of workers of a local cluster.
    processes : bool
        Local executor with processes instead of threads.
    """
    if scheduler:
        return DaskExecutor(scheduler, n_workers=workers)
    return LocalExecutor(workers, processes=processes)


