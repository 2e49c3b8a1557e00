"""Motion paths of a whole view (§4.1): :class:`MotionPathsConfig` and :func:`extract_view_paths`.

The view's slices are streamed band by band (all frames of a few rows at a time, never the
whole video), each slice goes through the hybrid detector
(:func:`dynhair.motion.detector.slice_ridges`) and the tracer
(:func:`dynhair.motion.tracing.trace_slice`); the result is one :class:`MotionPaths` per
slice direction. The ``paths`` pipeline stage (:mod:`dynhair.stages.motion`) runs this on
every view and writes the files.

Memory: ``rows_per_band · T · W · 16`` bytes per band (frames, their luma, the shifts and
costs; set by ``memory_mb``) plus per-slice work arrays (~60 bytes per slice pixel).
Decoding: the view is decoded once per band, so
long videos with many bands are first copied into a temporary
:class:`~dynhair.capture.slices.SliceVolume` (one decode) when that saves passes
(``slice_volume="auto"``: more than 8 bands).
"""

from __future__ import annotations

import math
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .detector import slice_ridges
from .paths import MotionPaths
from .slices import DIRECTIONS
from .tracing import trace_slice

__all__ = ["MotionPathsConfig", "extract_view_paths", "trace_slice_paths"]


@dataclass(frozen=True)
class MotionPathsConfig:
    """Parameters of §4.1 (defaults: the paper's where it gives them).

    Attributes
    ----------
    sigma : confidence threshold for tracing (paper: 0.3).
    radius : block-matching half-window r along the slice, pixels (3, see
        :mod:`dynhair.motion.detector`).
    patch_rows : image rows either side of a slice's row in the block-matching patch
        (2: a 5 × 7 patch; 0 = eq. 1's 1D window), see :mod:`dynhair.motion.blockmatch`.
    max_shift : largest motion searched, pixels per frame (10).
    temporal_support : frame pairs either side of ``t`` whose eq.-1 costs are averaged along
        each candidate trajectory (1; 0 = eq. 1 alone), see :mod:`dynhair.motion.blockmatch`.
    gabor_sigma, gabor_lambda : eq. 2's sigma_u = sigma_v and lambda, pixels (paper: 2, 4).
    direction : "horizontal" (the paper's choice), "vertical" or "both".
    color : block-match on RGB rather than luma (False: as accurate here, ~3× faster).
    polarity : Gabor response "abs" (bright and dark strands), "bright" or "dark".
    percentile : the slice's robust maximum response that maps to confidence 1 (90).
    min_contrast : confidence normalisation floor, as a line contrast in [0, 1].
    refine : one outlier-removal pass (Chai et al. 2012 style).
    recenter : pixels searched for the confidence ridge at each tracing step.
    lobe : side-lobe test radius, pixels across the path (1.5; 0 = off), see
        :mod:`dynhair.motion.tracing`.
    min_length : fewest frames a kept path spans (>= 2).
    fuse : weight of the block-matching shifts against the ridge positions when the path
        positions are solved (10; 0 = raw ridges), :func:`dynhair.motion.tracing.fuse_displacements`.
    smooth : passes of ``[1, 2, 1] / 4`` along each traced path after that (0),
        see :func:`dynhair.motion.tracing.smooth_paths`.
    memory_mb : frames kept in memory per band, MB (sets the rows per band).
    slice_volume : "auto", "always" or "never": copy the view to a temporary on-disk
        slice cache first (one decode instead of one per band).
    """

    sigma: float = 0.3
    radius: int = 3
    patch_rows: int = 2
    max_shift: int = 10
    temporal_support: int = 1
    gabor_sigma: float = 2.0
    gabor_lambda: float = 4.0
    direction: str = "horizontal"
    color: bool = False
    polarity: str = "abs"
    percentile: float = 90.0
    min_contrast: float = 0.1
    refine: bool = True
    recenter: int = 1
    lobe: float = 1.5
    min_length: int = 2
    fuse: float = 10.0
    smooth: int = 0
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
        if self.patch_rows < 0:
            problems.append(f"patch_rows={self.patch_rows}: an integer >= 0 (rows either side)")
        if not 0.0 < self.percentile <= 100.0:
            problems.append(f"percentile={self.percentile}: in (0, 100]")
        if self.lobe < 0 or self.fuse < 0:
            problems.append(f"lobe={self.lobe}, fuse={self.fuse}: both >= 0")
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


def trace_slice_paths(slice_image, config: MotionPathsConfig = MotionPathsConfig(), dx=None):
    """Detector + tracing on one slice.

    Parameters
    ----------
    slice_image : (T, W[, C]) slice (uint8 or float in [0, 1]).
    config : MotionPathsConfig.
    dx : None or (T, W) float, block-matching shifts already computed for this slice (with
        the patch rows of :func:`dynhair.motion.blockmatch.block_match_band`); None matches
        the slice alone (1D window, ``config.patch_rows`` unused).

    Returns
    -------
    offsets (N + 1,) int64, t (M,) int32, x (M,) float32, confidence (M,) float32 — see
    :func:`dynhair.motion.tracing.trace_slice`.
    """
    dx, ridge = slice_ridges(slice_image, config.radius, config.max_shift, config.gabor_sigma,
                             config.gabor_lambda, color=config.color, polarity=config.polarity,
                             percentile=config.percentile, min_contrast=config.min_contrast,
                             refine=config.refine, temporal_support=config.temporal_support, dx=dx)
    return trace_slice(dx, ridge, config.sigma, recenter=config.recenter, lobe=config.lobe,
                       min_length=config.min_length, smooth=config.smooth, fuse=config.fuse)


def _iter_slices(source, direction, band, t0, t1, config):
    """``(index, slice (T, W, 3), dx (T, W))`` for every slice, matched band by band with
    ``config.patch_rows`` halo rows so that the patches cross band borders."""
    from dynhair.capture.slices import iter_slice_bands

    from .blockmatch import block_match_band

    h = int(config.patch_rows)
    axis = "row" if direction == "horizontal" else "col"
    for a0, a1, first, block in iter_slice_bands(source, axis, band, h, t0, t1):
        if axis == "col":
            block = block.transpose(0, 2, 1, 3)  # (T, columns, H, 3): slices along the last axis
        # sub-bands of 16 rows: work arrays small enough for the allocator to reuse (fresh
        # pages of ~100 MB arrays cost as much as the matching itself)
        for s0 in range(first, first + a1 - a0, 16):
            s1 = min(s0 + 16, first + a1 - a0)
            lo, hi = max(0, s0 - h), min(block.shape[1], s1 + h)
            dx, _ = block_match_band(block[:, lo:hi], h, config.radius, config.max_shift,
                                     config.temporal_support, rows=(s0 - lo, s1 - lo), color=config.color)
            for j in range(s1 - s0):
                yield a0 + s0 - first + j, block[:, s0 + j], dx[:, j]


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
    # per band pixel: 3 B of frames + 4 of float luma + 8 of shifts and costs (+ halo rows)
    fit = int(config.memory_mb * 2 ** 20 // max(T * along * 16, 1)) - 2 * config.patch_rows
    band = max(1, min(count, fit))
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
        for done, (index, sl, dx) in enumerate(_iter_slices(source, direction, band, t0, t1, config)):
            offsets, t, x, conf = trace_slice_paths(sl, config, dx)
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
