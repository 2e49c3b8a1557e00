"""Toy-but-real stages for the pipeline tests (importable by subprocesses and workers).

``toy_stages``: ``noise`` (per view and frame) writes seeded random arrays,
``frame_mean`` (per frame) averages the views of a frame, ``total`` (per
capture) reduces all frames.

``window_stages`` adds the shapes §5 needs: ``smooth`` (per frame, ``window=1``)
averages ``frame_mean`` over frames t−1 … t+1; ``seq_bound`` (one ``sequence``
item, like §5.2 length correction) bounds ``|smooth|`` over the whole sequence
by an integer; ``relax`` (per frame, ``window=1``, ``passes=3``, like the §5.3 EM
iterations) starts from ``smooth / bound`` and then mixes that data term with
pass p−1 of frames t−1 … t+1; ``relax_total`` (per capture) sums the last pass.
:func:`relax_reference` computes the same numbers in plain numpy.

Every call of ``noise`` appends its item name to the file named by
``$TOY_CALL_LOG`` (if set), every call of another stage ``<stage>/<item>``, so
tests can tell which items were recomputed. Without changing any cache key:
``$TOY_FAIL_FRAMES`` (comma-separated) makes ``noise`` raise on those frames,
``$TOY_OFFSET_FRAMES`` makes it add 0.001 on those frames (a changed input),
``$TOY_SLEEP`` and ``$TOY_SLEEP_RELAX`` (seconds) slow each ``noise`` / ``relax``
item down.

Run as a script to execute the pipeline in a separate process::

    TOY_SLEEP=0.1 python tests/pipeline_toy_stages.py CAPTURE RUN [--workers N] [--window]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from dynhair.pipeline import Item, LocalExecutor, Stage, run_pipeline


@dataclasses.dataclass(frozen=True)
class NoiseConfig:
    seed: int = 0
    n: int = 4096


@dataclasses.dataclass(frozen=True)
class TotalConfig:
    scale: float = 1.0


def _env_frames(var: str) -> set[int]:
    return {int(t) for t in os.environ.get(var, "").split(",") if t}


def _log_call(name: str) -> None:
    log = os.environ.get("TOY_CALL_LOG")
    if log:
        with open(log, "a") as f:
            f.write(name + "\n")


def noise(item: Item, config: NoiseConfig, ctx, out: Path) -> None:
    _log_call(item.name)
    if item.frame in _env_frames("TOY_FAIL_FRAMES"):
        raise ValueError(f"toy failure at frame {item.frame}")
    time.sleep(float(os.environ.get("TOY_SLEEP", "0")))
    rng = np.random.default_rng([config.seed, ctx.views.index(item.view), item.frame])
    x = rng.standard_normal(config.n).astype(np.float32)
    if item.frame in _env_frames("TOY_OFFSET_FRAMES"):
        x += np.float32(0.001)
    np.save(out / "x.npy", x)


def frame_mean(item: Item, config, ctx, out: Path) -> None:
    _log_call(f"{ctx.stage}/{item.name}")
    xs = [np.load(ctx.input("noise", Item(view=v, frame=item.frame)) / "x.npy") for v in ctx.views]
    np.save(out / "mean.npy", np.mean(np.stack(xs), axis=0, dtype=np.float32))


def total(item: Item, config: TotalConfig, ctx, out: Path) -> None:
    _log_call(f"{ctx.stage}/{item.name}")
    means = np.stack([np.load(ctx.input("frame_mean", it) / "mean.npy") for it in ctx.input_items("frame_mean")])
    np.save(out / "total.npy", (config.scale * means.sum(axis=0)).astype(np.float32))
    (out / "stats.json").write_text(json.dumps({"frames": len(means), "max": float(means.max())}))


@dataclasses.dataclass(frozen=True)
class RelaxConfig:
    weight: float = 0.5  # of the data term, against the mean of the previous pass over the window


def smooth(item: Item, config, ctx, out: Path) -> None:
    """Mean of ``frame_mean`` over the window t−1 … t+1 (clipped); ``window.json`` lists its frames."""
    _log_call(f"{ctx.stage}/{item.name}")
    frames = [it.frame for it in ctx.input_items("frame_mean")]
    xs = [np.load(ctx.input("frame_mean", Item(frame=t)) / "mean.npy") for t in frames]
    np.save(out / "smooth.npy", np.mean(np.stack(xs), axis=0, dtype=np.float32))
    (out / "window.json").write_text(json.dumps(frames))


def seq_bound(item: Item, config, ctx, out: Path) -> None:
    """One whole-sequence item: the smallest integer bounding ``|smooth|`` in every frame."""
    _log_call(f"{ctx.stage}/{item.name}")
    peak = max(float(np.abs(np.load(ctx.input("smooth", it) / "smooth.npy")).max())
               for it in ctx.input_items("smooth"))
    np.save(out / "bound.npy", np.float32(np.ceil(peak)))


def relax(item: Item, config: RelaxConfig, ctx, out: Path) -> dict:
    """Pass 1: smooth / bound; pass p: weight · that + (1 − weight) · mean of pass p−1 over the window."""
    _log_call(f"{ctx.stage}/{item.name}")
    start = time.perf_counter()
    time.sleep(float(os.environ.get("TOY_SLEEP_RELAX", "0")))
    data = np.load(ctx.input("smooth") / "smooth.npy") / np.load(ctx.input("seq_bound") / "bound.npy")
    if ctx.pass_index == 1:
        x = data
    else:
        prev = np.stack([np.load(ctx.previous(Item(frame=t)) / "x.npy") for t in ctx.window_frames])
        x = config.weight * data + (1 - config.weight) * prev.mean(axis=0)
    np.save(out / "x.npy", x.astype(np.float32))
    return {"relax_seconds": time.perf_counter() - start}


def relax_total(item: Item, config, ctx, out: Path) -> None:
    _log_call(f"{ctx.stage}/{item.name}")
    xs = np.stack([np.load(ctx.input("relax", it) / "x.npy") for it in ctx.input_items("relax")])
    np.save(out / "total.npy", xs.sum(axis=0, dtype=np.float32))


def toy_stages(seed: int = 0, scale: float = 1.0) -> list[Stage]:
    return [
        Stage("total", total, TotalConfig(scale), inputs=("frame_mean",), outputs=("total.npy", "stats.json"),
              granularity="capture"),
        Stage("noise", noise, NoiseConfig(seed=seed), outputs=("x.npy",), granularity="view_frame"),
        Stage("frame_mean", frame_mean, None, inputs=("noise",), outputs=("mean.npy",), granularity="frame"),
    ]


def window_stages(seed: int = 0, weight: float = 0.5, passes: int = 3, prune: bool = False) -> list[Stage]:
    """:func:`toy_stages` plus a windowed, a sequence and an iterated stage (see the module docstring);
    ``prune``: ``relax`` keeps the files of its last two passes only (``Stage.prune_passes``)."""
    return toy_stages(seed) + [
        Stage("smooth", smooth, None, inputs=("frame_mean",), outputs=("smooth.npy", "window.json"),
              granularity="frame", window=1),
        Stage("seq_bound", seq_bound, None, inputs=("smooth",), outputs=("bound.npy",), granularity="sequence"),
        Stage("relax", relax, RelaxConfig(weight), inputs=("smooth", "seq_bound"), outputs=("x.npy",),
              granularity="frame", window=1, passes=passes, prune_passes=prune),
        Stage("relax_total", relax_total, None, inputs=("relax",), outputs=("total.npy",), granularity="capture"),
    ]


def relax_reference(noise: np.ndarray, weight: float = 0.5, passes: int = 3) -> list[np.ndarray]:
    """What ``window_stages`` computes, in plain numpy: ``relax`` per pass, shape (T, n) each.

    ``noise`` is (V, T, n): the ``noise`` arrays by view and frame.
    """
    mean = noise.mean(axis=0, dtype=np.float32)
    T = len(mean)
    win = [range(max(0, t - 1), min(T, t + 2)) for t in range(T)]
    smooth_ = np.stack([mean[list(w)].mean(axis=0, dtype=np.float32) for w in win])
    data = smooth_ / np.float32(np.ceil(np.abs(smooth_).max()))
    out = [data.astype(np.float32)]
    for _ in range(passes - 1):
        prev = out[-1]
        out.append((weight * data + (1 - weight) * np.stack([prev[list(w)].mean(axis=0) for w in win]))
                   .astype(np.float32))
    return out


def make_toy_capture(path: Path, views: int = 2, frames: int = 6) -> Path:
    """A capture.json with just what the runner lists items from."""
    path.mkdir(parents=True, exist_ok=True)
    doc = {"format": "dynhair-capture/1", "fps": 120, "units": "m", "frames": frames,
           "views": [{"name": f"cam{v:02d}"} for v in range(views)]}
    (path / "capture.json").write_text(json.dumps(doc))
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("capture")
    ap.add_argument("run")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--window", action="store_true", help="run window_stages() instead of toy_stages()")
    args = ap.parse_args(argv)
    with LocalExecutor(args.workers) as ex:
        run_pipeline(args.capture, args.run, window_stages() if args.window else toy_stages(), executor=ex,
                     progress=False)
    return 0


if __name__ == "__main__":
    # import ourselves by name: stage functions must not live in __main__
    sys.path.insert(0, str(Path(__file__).parent))
    import pipeline_toy_stages

    sys.exit(pipeline_toy_stages.main())
