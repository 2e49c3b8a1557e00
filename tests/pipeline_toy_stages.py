"""Toy-but-real stages for the pipeline tests (importable by subprocesses and workers).

``noise`` (per view and frame) writes seeded random arrays, ``frame_mean`` (per
frame) averages the views of a frame, ``total`` (per capture) reduces all
frames. Every call of ``noise`` appends its item name to the file named by
``$TOY_CALL_LOG`` (if set), so tests can tell which items were recomputed;
``$TOY_FAIL_FRAMES`` (comma-separated) makes ``noise`` raise on those frames
and ``$TOY_SLEEP`` (seconds) slows each ``noise`` item down, both without
changing the cache key.

Run as a script to execute the pipeline in a separate process::

    TOY_SLEEP=0.1 python tests/pipeline_toy_stages.py CAPTURE RUN [--workers N]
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


def _log_call(name: str) -> None:
    log = os.environ.get("TOY_CALL_LOG")
    if log:
        with open(log, "a") as f:
            f.write(name + "\n")


def noise(item: Item, config: NoiseConfig, ctx, out: Path) -> None:
    _log_call(item.name)
    fail = {int(t) for t in os.environ.get("TOY_FAIL_FRAMES", "").split(",") if t}
    if item.frame in fail:
        raise ValueError(f"toy failure at frame {item.frame}")
    time.sleep(float(os.environ.get("TOY_SLEEP", "0")))
    rng = np.random.default_rng([config.seed, ctx.views.index(item.view), item.frame])
    np.save(out / "x.npy", rng.standard_normal(config.n).astype(np.float32))


def frame_mean(item: Item, config, ctx, out: Path) -> None:
    xs = [np.load(ctx.input("noise", Item(view=v, frame=item.frame)) / "x.npy") for v in ctx.views]
    np.save(out / "mean.npy", np.mean(np.stack(xs), axis=0, dtype=np.float32))


def total(item: Item, config: TotalConfig, ctx, out: Path) -> None:
    means = np.stack([np.load(ctx.input("frame_mean", it) / "mean.npy") for it in ctx.input_items("frame_mean")])
    np.save(out / "total.npy", (config.scale * means.sum(axis=0)).astype(np.float32))
    (out / "stats.json").write_text(json.dumps({"frames": len(means), "max": float(means.max())}))


def toy_stages(seed: int = 0, scale: float = 1.0) -> list[Stage]:
    return [
        Stage("total", total, TotalConfig(scale), inputs=("frame_mean",), outputs=("total.npy", "stats.json"),
              granularity="capture"),
        Stage("noise", noise, NoiseConfig(seed=seed), outputs=("x.npy",), granularity="view_frame"),
        Stage("frame_mean", frame_mean, None, inputs=("noise",), outputs=("mean.npy",), granularity="frame"),
    ]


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
    args = ap.parse_args(argv)
    with LocalExecutor(args.workers) as ex:
        run_pipeline(args.capture, args.run, toy_stages(), executor=ex, progress=False)
    return 0


if __name__ == "__main__":
    # import ourselves by name: stage functions must not live in __main__
    sys.path.insert(0, str(Path(__file__).parent))
    import pipeline_toy_stages

    sys.exit(pipeline_toy_stages.main())
