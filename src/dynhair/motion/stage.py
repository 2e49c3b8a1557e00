"""The ``paths`` pipeline stage: motion paths of every view (§4.1).

One task per view. The view's slices are streamed band by band (all frames of a few rows
at a time, never the whole video), each slice goes through the hybrid detector
(:func:`dynhair.motion.detector.slice_ridges`) and the tracer
(:func:`dynhair.motion.tracing.trace_slice`), and the paths are written as::

    RUN/paths/<view>/paths.npz            horizontal slices (format: dynhair.motion.paths)
    RUN/paths/<view>/paths_vertical.npz   vertical slices, only with direction="both" / "vertical"
    RUN/paths/<view>/stats.json           {"paths", "samples", "mean_length", "seconds", ...}

With ``direction="vertical"`` the vertical paths are in ``paths.npz`` (its ``direction``
says so). Read them back with :func:`load_view_paths`.

Memory: ``rows_per_band · T · W · 3`` bytes of frames (set by ``memory_mb``) plus per-slice
work arrays (~60 bytes per slice pixel). Decoding: the view is decoded once per band, so
long videos with many bands are first copied into a temporary
:class:`~dynhair.capture.slices.SliceVolume` (one decode) when that saves passes
(``slice_volume="auto"``: more than 8 bands).
"""

from __future__ import annotations

import json
import math
import shutil
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..pipeline.stage import Item, Stage
from .detector import slice_ridges
from .paths import MotionPaths
from .slices import DIRECTIONS
from .tracing import trace_slice

__all__ = ["MotionPathsConfig", "extract_view_paths", "load_view_paths", "motion_stages",
           "paths_stage", "trace_slice_paths"]

_FILES = {"horizontal": "paths.npz", "vertical": "paths_vertical.npz"}


@dataclass(frozen=True)
class MotionPathsConfig:
    """Parameters of §4.1 (defaults: the paper's where it gives them).

    Attributes
    ----------
    sigma : confidence threshold for tracing (paper: 0.3).
    radius : 1D block-matching half-window r, pixels (3, see :mod:`dynhair.motion.detector`).
    max_shift : largest motion searched, pixels per frame (10).
    temporal_support : frame pairs either side of ``t`` whose eq.-1 costs are averaged along
        each candidate trajectory (1; 0 = eq. 1 alone), see :mod:`dynhair.motion.blockmatch`.
    gabor_sigma, gabor_lambda : eq. 2's sigma_u = sigma_v and lambda, pixels (paper: 2, 4).
    direction : "horizontal" (the paper's choice), "vertical" or "both".
    color : block-match on RGB (eq. 1) rather than luma.
    polarity : Gabor response "abs" (bright and dark strands), "bright" or "dark".
    min_contrast : confidence normalisation floor, as a line contrast in [0, 1].
    refine : one outlier-removal pass (Chai et al. 2012 style).
    recenter : pixels searched for the confidence ridge at each tracing step.
    min_length : fewest frames a kept path spans (>= 2).
    smooth : passes of ``[1, 2, 1] / 4`` along each traced path (1; 0 = raw ridge positions),
        see :func:`dynhair.motion.tracing.smooth_paths`.
    memory_mb : frames kept in memory per band, MB (sets the rows per band).
    slice_volume : "auto", "always" or "never": copy the view to a temporary on-disk
        slice cache first (one decode instead of one per band).
    """

    sigma: float = 0.3
    radius: int = 3
    max_shift: int = 10
    temporal_support: int = 1
    gabor_sigma: float = 2.0
    gabor_lambda: float = 4.0
    direction: str = "horizontal"
    color: bool = True
    polarity: str = "abs"
    min_contrast: float = 0.1
    refine: bool = True
    recenter: int = 1
    min_length: int = 2
    smooth: int = 1
    memory_mb: int = 256
    slice_volume: str = "auto"

    def __post_init__(self):
        problems = []
        if self.direction not in (*DIRECTIONS, "both"):
            problems.append(f'direction={self.direction!r}: use "horizontal", "vertical" or "both"')
        if not 0.0 <= self.sigma < 1.0:
            problems.append(f"sigma={self.sigma}: a confidence threshold in [0, 1) (paper: 0.3)")
        if self.temporal_support < 0:
            problems.append(f"temporal_support={self.temporal_support}: an integer >= 0 (frame pairs)")
        if self.radius < 1 or self.max_shift < 1:
            problems.append(f"radius={self.radius}, max_shift={self.max_shift}: both integers >= 1 (pixels)")
        if self.gabor_sigma <= 0 or self.gabor_lambda <= 0:
            problems.append("gabor_sigma and gabor_lambda must be positive (paper: 2, 4 px)")
        if self.polarity not in ("abs", "bright", "dark"):
            problems.append(f'polarity={self.polarity!r}: use "abs", "bright" or "dark"')
        if self.slice_volume not in ("auto", "always", "never"):
            problems.append(f'slice_volume={self.slice_volume!r}: use "auto", "always" or "never"')
        if self.min_length < 2 or self.recenter < 0 or self.memory_mb < 1 or self.smooth < 0:
            problems.append("need min_length >= 2, recenter >= 0, memory_mb >= 1, smooth >= 0")
        if problems:
            raise ValueError("invalid motion-path config: " + "; ".join(problems))

    @property
    def directions(self) -> tuple[str, ...]:
        return DIRECTIONS if self.direction == "both" else (self.direction,)


def trace_slice_paths(slice_image, config: MotionPathsConfig = MotionPathsConfig()):
    """Detector + tracing on one slice.

    Parameters
    ----------
    slice_image : (T, W[, C]) slice (uint8 or float in [0, 1]).
    config : MotionPathsConfig.

    Returns
    -------
    offsets (N + 1,) int64, t (M,) int32, x (M,) float32, confidence (M,) float32 — see
    :func:`dynhair.motion.tracing.trace_slice`.
    """
    dx, ridge = slice_ridges(slice_image, config.radius, config.max_shift, config.gabor_sigma,
                             config.gabor_lambda, color=config.color, polarity=config.polarity,
                             min_contrast=config.min_contrast, refine=config.refine,
                             temporal_support=config.temporal_support)
    return trace_slice(dx, ridge, config.sigma, recenter=config.recenter, min_length=config.min_length,
                       smooth=config.smooth)


def _iter_slices(source, direction, band, t0, t1):
    from dynhair.capture.slices import iter_col_slices, iter_row_slices

    if direction == "horizontal":
        for y0, block in iter_row_slices(source, band, t0, t1):
            for j in range(block.shape[1]):
                yield y0 + j, block[:, j]
    else:
        for x0, block in iter_col_slices(source, band, t0, t1):
            for j in range(block.shape[2]):
                yield x0 + j, block[:, :, j]


def extract_view_paths(source, config: MotionPathsConfig = MotionPathsConfig(), direction: str = "horizontal",
                       t0: int = 0, t1: int | None = None, progress=None) -> MotionPaths:
    """Motion paths of every slice of one view, streamed band by band.

    Parameters
    ----------
    source : FrameSource (``capture.views[i].source``) or SliceVolume.
    config : MotionPathsConfig.
    direction : "horizontal" (rows) or "vertical" (columns).
    t0, t1 : frame range; path frames are reported in the source's frame numbers.
    progress : None or callable ``progress(done_slices, total_slices)``.

    Returns
    -------
    MotionPaths with ``width, height = source.size`` and ``num_frames = source.num_frames``.
    """
    if direction not in DIRECTIONS:
        raise ValueError(f'direction must be "horizontal" or "vertical", got {direction!r}')
    w, h = source.size
    n_frames = source.num_frames
    t1 = n_frames if t1 is None else int(t1)
    T = t1 - int(t0)
    if T < 2:
        return MotionPaths.empty(direction, w, h, n_frames)
    along, count = (w, h) if direction == "horizontal" else (h, w)
    band = max(1, min(count, int(config.memory_mb * 2 ** 20 // max(T * along * 3, 1))))
    passes = math.ceil(count / band)
    tmp = None
    try:
        from dynhair.capture.slices import SliceVolume

        if not isinstance(source, SliceVolume) and (
                config.slice_volume == "always" or (config.slice_volume == "auto" and passes > 8)):
            tmp = Path(tempfile.mkdtemp(prefix="dynhair-slices-"))
            layout = "row" if direction == "horizontal" else "col"
            source = SliceVolume.build(source, tmp / "volume.zarr", layouts=(layout,))
        parts = {k: [] for k in ("slice", "t", "x", "confidence", "length")}
        for done, (index, sl) in enumerate(_iter_slices(source, direction, band, t0, t1)):
            offsets, t, x, conf = trace_slice_paths(sl, config)
            if len(t):
                parts["slice"].append(np.full(len(t), index, np.int32))
                parts["t"].append(t + np.int32(t0))
                parts["x"].append(x)
                parts["confidence"].append(conf)
                parts["length"].append(np.diff(offsets))
            if progress is not None:
                progress(done + 1, count)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    if not parts["t"]:
        return MotionPaths.empty(direction, w, h, n_frames)
    lengths = np.concatenate(parts["length"])
    path = np.repeat(np.arange(len(lengths), dtype=np.int64), lengths)
    return MotionPaths(path, *(np.concatenate(parts[k]) for k in ("slice", "t", "x", "confidence")),
                       direction=direction, width=w, height=h, num_frames=n_frames)


def _stats(paths: MotionPaths, seconds: float) -> dict:
    lengths = paths.lengths()
    return {"paths": int(paths.num_paths), "samples": int(paths.num_samples),
            "mean_length": float(lengths.mean()) if len(lengths) else 0.0,
            "max_length": int(lengths.max()) if len(lengths) else 0,
            "samples_per_frame": float(paths.num_samples / max(paths.num_frames, 1)),
            "seconds": round(seconds, 3)}


def paths_stage(item: Item, config: MotionPathsConfig, ctx, out: Path) -> None:
    """Pipeline function of the ``paths`` stage (granularity ``view``)."""
    cap = ctx.capture()
    source = cap.view(item.view).source
    stats = {"view": item.view, "config": asdict(config)}
    total = 0.0
    for i, direction in enumerate(config.directions):
        start = time.perf_counter()
        paths = extract_view_paths(source, config, direction)
        seconds = time.perf_counter() - start
        total += seconds
        name = "paths.npz" if i == 0 else _FILES[direction]
        paths.save(out / name)
        stats[direction] = {"file": name, **_stats(paths, seconds)}
    first = stats[config.directions[0]]
    stats.update({k: first[k] for k in ("paths", "samples", "mean_length")})
    stats.update({"seconds": round(total, 3), "frames": int(source.num_frames),
                  "width": int(source.size[0]), "height": int(source.size[1])})
    (out / "stats.json").write_text(json.dumps(stats, indent=2))


def load_view_paths(folder, direction: str | None = None) -> MotionPaths:
    """Paths of one view from its stage folder ``RUN/paths/<view>``.

    ``direction=None`` reads ``paths.npz`` (the first direction traced); "horizontal" or
    "vertical" picks that direction's file.
    """
    folder = Path(folder)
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


def motion_stages(config: MotionPathsConfig = MotionPathsConfig()) -> list[Stage]:
    """The §4.1 stage(s) with the given config."""
    outputs = ["paths.npz", "stats.json"]
    if config.direction == "both":
        outputs.append(_FILES["vertical"])
    return [Stage("paths", paths_stage, config, outputs=tuple(outputs), granularity="view")]
