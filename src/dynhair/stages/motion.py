"""The ``paths`` stage (§4.1): motion paths of every view, and the readers of what it writes.

One task per view (:func:`dynhair.motion.extract.extract_view_paths` over all its slices).
It writes::

    RUN/paths/<view>/paths.npz            the first slice direction traced (format:
                                          dynhair.motion.paths; README "Motion paths on disk")
    RUN/paths/<view>/paths_vertical.npz   vertical slices, only with direction="both"
    RUN/paths/<view>/stats.json           {"paths", "samples", "mean_length", ...} (no timings:
                                          seconds per view are in RUN/paths/manifest.json,
                                          read with read_paths_seconds)

With ``direction="vertical"`` the vertical paths are in ``paths.npz`` (its ``direction``
says so). Read them with :func:`read_paths` (one direction), :func:`read_view_paths`
(every direction traced) and :func:`read_path_stats`; nothing else spells these names.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path

from dynhair.motion.extract import MotionPathsConfig, extract_view_paths
from dynhair.motion.paths import MotionPaths
from dynhair.motion.slices import DIRECTIONS
from dynhair.pipeline.runner import read_manifest
from dynhair.pipeline.stage import Item, Stage

__all__ = ["PATHS", "has_paths", "motion_stages", "paths_stage", "read_path_stats",
           "read_paths", "read_paths_seconds", "read_view_paths"]

PATHS = "paths"     # the stage's name (its folder under RUN/)
_FILES = {"horizontal": "paths.npz", "vertical": "paths_vertical.npz"}


def _stats(paths: MotionPaths) -> dict:
    lengths = paths.lengths()
    return {"paths": int(paths.num_paths), "samples": int(paths.num_samples),
            "mean_length": float(lengths.mean()) if len(lengths) else 0.0,
            "max_length": int(lengths.max()) if len(lengths) else 0,
            "samples_per_frame": float(paths.num_samples / max(paths.num_frames, 1))}


def paths_stage(item: Item, config: MotionPathsConfig, ctx, out: Path) -> dict[str, float]:
    """Pipeline function of the ``paths`` stage (granularity ``view``).

    Returns the seconds of each direction (``{"horizontal_seconds": ...}``), which the
    pipeline keeps in the manifest: the files hold results only, so identical runs give
    identical content hashes.
    """
    cap = ctx.capture()
    source = cap.view(item.view).source
    stats = {"view": item.view, "config": asdict(config)}
    timings = {}
    for i, direction in enumerate(config.directions):
        start = time.perf_counter()
        frames = ctx.frame_range          # `dynhair run --frames A:B`: those frames only
        paths = extract_view_paths(source, config, direction, frames.start, frames.stop)
        timings[f"{direction}_seconds"] = time.perf_counter() - start
        name = "paths.npz" if i == 0 else _FILES[direction]
        paths.save(out / name)
        stats[direction] = {"file": name, **_stats(paths)}
    first = stats[config.directions[0]]
    stats.update({k: first[k] for k in ("paths", "samples", "mean_length")})
    stats.update({"frames": int(source.num_frames), "width": int(source.size[0]),
                  "height": int(source.size[1])})
    (out / "stats.json").write_text(json.dumps(stats, indent=2))
    return timings


def _view_folder(run, view: str) -> Path:
    return Path(run) / PATHS / Item(view=view).name


def has_paths(run) -> bool:
    """Whether the run folder holds output of the ``paths`` stage."""
    return (Path(run) / PATHS).is_dir()


def read_paths(run, view: str, direction: str | None = None) -> MotionPaths:
    """Motion paths of one view, as the ``paths`` stage wrote them.

    Parameters
    ----------
    run : the run folder ``RUN``.
    view : view name.
    direction : None reads ``paths.npz`` (the first direction traced); "horizontal" or
        "vertical" picks that direction's file.

    Returns
    -------
    MotionPaths

    Raises
    ------
    FileNotFoundError
        When the view (or that direction) has no paths; says which command makes them.
    """
    folder = _view_folder(run, view)
    if not (folder / "paths.npz").is_file():
        raise FileNotFoundError(f"{folder / 'paths.npz'}: no motion paths for view {view!r}; "
                                "run the paths stage on this run folder first "
                                "(`dynhair paths CAPTURE -o RUN`)")
    if direction is None:
        return MotionPaths.load(folder / "paths.npz")
    main = MotionPaths.load(folder / "paths.npz")
    if main.direction == direction:
        return main
    other = folder / _FILES[direction]
    if direction not in DIRECTIONS or other.name == "paths.npz" or not other.is_file():
        raise FileNotFoundError(f"{folder}: no {direction} motion paths (run the paths stage "
                                f"with direction='{direction}' or 'both')")
    return MotionPaths.load(other)


def read_view_paths(run, view: str) -> list[MotionPaths]:
    """Every slice direction traced for ``view``: ``[paths.npz]`` or, with
    ``direction="both"``, ``[horizontal, vertical]``."""
    first = read_paths(run, view)
    out = [first]
    if first.direction != "vertical" and (_view_folder(run, view) / _FILES["vertical"]).is_file():
        out.append(read_paths(run, view, "vertical"))
    return out


def read_path_stats(run, view: str) -> dict:
    """The ``stats.json`` of one view (counts, mean length, config), or ``{}``."""
    f = _view_folder(run, view) / "stats.json"
    return json.loads(f.read_text()) if f.is_file() else {}


def read_paths_seconds(run) -> dict[str, float]:
    """Seconds the ``paths`` stage spent on each view (from its manifest), by view name.

    Parameters
    ----------
    run : path
        The run folder ``RUN/``.
    """
    items = read_manifest(run, PATHS)["items"]
    return {view: e["timing"]["seconds"] for view, e in items.items()
            if (e.get("timing") or {}).get("seconds") is not None}


def motion_stages(config: MotionPathsConfig = MotionPathsConfig()) -> list[Stage]:
    """The §4.1 stage(s) with the given config."""
    outputs = ["paths.npz", "stats.json"]
    if config.direction == "both":
        outputs.append(_FILES["vertical"])
    return [Stage(PATHS, paths_stage, config, outputs=tuple(outputs), granularity="view")]
