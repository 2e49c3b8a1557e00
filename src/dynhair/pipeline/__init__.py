"""Stage pipeline: on-disk cache, resume after a crash, local or Dask execution.

The reconstruction is a chain of :class:`Stage` objects (see
:mod:`dynhair.pipeline.stage`); :func:`run_pipeline` runs them over a capture
into a run folder, one task per capture, sequence, view, frame or (view, frame),
optionally reading a window of frames t − k … t + k and iterated over passes.

What ``RUN/`` contains
----------------------
::

    RUN/
      run.json                 capture path and fingerprint, stages in order, their keys
      .lock                    held while a run is going (released by the OS on any exit)
      <stage>/
        manifest.json          key, config, inputs, per-item status / files / hashes; timings under "timing"
        <item>/                outputs of one item: capture | sequence | cam00 | f000012 | cam00_f000012,
                               p03_f000012 for pass 3 of a multi-pass stage
          <files>              whatever the stage writes (.npz, .npy, .zarr, .json, ...), no timings
          .done.json           done-marker: key, inputs hash, content hash and sizes of the files, timing
        <item>.error.txt       full traceback of a failed item (removed once it succeeds)

Open the outputs directly: ``np.load("RUN/ribbons/f000012/ribbons.npz")``;
``manifest.json`` says which items exist and how long each took.

How resume works
----------------
Each stage has a cache key: sha256 over its name, version, function, canonical
config JSON, the keys of its upstream stages and a cheap fingerprint of the
capture (``capture.json`` content plus the size and mtime of every file). An
item is done when ``RUN/<stage>/<item>/.done.json`` exists with that key, with
the current *inputs hash* (the content hashes of the upstream items it reads:
its view, its frame or window of frames, its previous pass) and its files have
the recorded sizes. So an upstream item recomputed to new bytes invalidates
exactly the items that read it, and one recomputed to the same bytes nothing.
Items are written into ``.tmp-<item>-<uuid>/`` and moved into place with
``os.replace`` before the marker is written (fsync'd) last, so killing a run
at any moment — Ctrl-C, ``SIGKILL``, a lost node —
loses at most the items in flight. Running the same command again removes
stale ``.tmp-*`` folders and computes only the missing items. Changing a
stage's config (or version, or the capture) changes its key and the keys of
every stage downstream, so exactly those are recomputed. ``force=True``
(``--force``) recomputes the selected stages regardless.

How to point at a cluster
-------------------------
Start a scheduler and workers on machines that share a filesystem with the
capture and run folders (same paths) and have ``dynhair`` installed::

    dask scheduler                       # prints tcp://HOST:8786
    dask worker tcp://HOST:8786          # on each node
    dynhair run CAPTURE -o RUN --scheduler tcp://HOST:8786

``--scheduler local-cluster`` starts a :class:`distributed.LocalCluster` on this
machine; without ``--scheduler`` a thread pool of ``--workers N`` (default: all
CPUs) runs the tasks. Tasks carry a ``module:function`` reference, the item, the
config and paths, never arrays; every executor writes the same files.

Examples
--------
A stage function lives at module level of an importable module (workers import it)::

    # mypackage/noise.py
    @dataclasses.dataclass(frozen=True)
    class NoiseConfig:
        seed: int = 0

    def write_noise(item, config, ctx, out):
        rng = np.random.default_rng([config.seed, item.frame])
        np.save(out / "x.npy", rng.random(100, dtype=np.float32))

    stage = Stage("noise", write_noise, NoiseConfig(seed=1), outputs=("x.npy",), granularity="frame")
    summary = run_pipeline("capture/", "RUN/", [stage])          # computes f000000 ... f(T-1)
    summary = run_pipeline("capture/", "RUN/", [stage])          # all cached: summary["noise"].skipped == T
"""

from .cache import CaptureIndex, capture_fingerprint, inputs_hash, read_capture_index
from .context import StageContext
from .executor import (
    DaskExecutor,
    ItemResult,
    ItemTask,
    LocalExecutor,
    available_cpus,
    execute_item,
    make_executor,
)
from .runner import (
    PipelineError,
    RunSummary,
    StageFailed,
    StageSummary,
    read_manifest,
    run_pipeline,
)
from .stage import (
    Granularity,
    Item,
    Stage,
    UndeclaredInputError,
    canonical_config_json,
    enumerate_items,
    item_dependencies,
    stage_key,
    window_frames,
)

__all__ = [
    "CaptureIndex",
    "DaskExecutor",
    "Granularity",
    "Item",
    "ItemResult",
    "ItemTask",
    "LocalExecutor",
    "PipelineError",
    "RunSummary",
    "Stage",
    "StageContext",
    "StageFailed",
    "StageSummary",
    "UndeclaredInputError",
    "available_cpus",
    "canonical_config_json",
    "capture_fingerprint",
    "enumerate_items",
    "execute_item",
    "inputs_hash",
    "item_dependencies",
    "make_executor",
    "read_capture_index",
    "read_manifest",
    "run_pipeline",
    "stage_key",
    "window_frames",
]
