"""§4.1 motion paths: slices of the spatio-temporal volume, the hybrid direction detector,
tracing, flat storage and the query index.

Modules
-------
slices    row / column / arbitrary-line slices of frames in memory
blockmatch 1D block matching (eq. 1), averaged over neighbouring frame pairs
detector  1D block matching (eq. 1) + Gabor response at that direction (eq. 2) → dx, confidence
response  the eq.-2 kernel rotated to a per-pixel path direction (numba kernel table)
tracing   polylines along the direction field, re-centred on the confidence ridge
paths     :class:`MotionPaths`, the per-view container and its ``paths.npz`` format
index     :class:`PathIndex`: paths within r px of many (x, y, t) queries, and their positions at t ± Δ
extract   :class:`MotionPathsConfig` and :func:`extract_view_paths`: every slice of a view

The ``paths`` pipeline stage and its readers are in :mod:`dynhair.stages.motion`, pictures
like the paper's Figs. 5–6 in :mod:`dynhair.figures.paths`, §4.2 (strand prediction along
the paths) in :mod:`dynhair.predict`, and which strand points each view sees in
:mod:`dynhair.geometry.visibility`.

Example: all of it on one slice

>>> import numpy as np
>>> T, W = 16, 80
>>> x = np.arange(W)
>>> img = 0.2 + 0.6 * np.exp(-0.5 * ((x[None] - (20 + 3.0 * np.arange(T))[:, None]) / 0.7) ** 2)
>>> dx, ridge = slice_ridges(img)             # 3 px per frame: temporally aliased for a Gabor bank
>>> offsets, t, xs, c = trace_slice(dx, ridge)  # signed ridge: side lobes are not traced
>>> len(offsets) - 1, len(t)
(1, 16)
"""

from .detector import block_match, direction_response, path_angle, slice_directions, slice_ridges
from .extract import MotionPathsConfig, extract_view_paths, trace_slice_paths
from .index import PathIndex, PathMatches, PathQuery
from .paths import MotionPaths
from .slices import col_slice, line_slice, row_slice
from .tracing import smooth_paths, trace_slice

__all__ = [
    "MotionPaths", "MotionPathsConfig", "PathIndex", "PathMatches", "PathQuery", "block_match",
    "col_slice", "direction_response", "extract_view_paths", "line_slice",
    "path_angle", "row_slice", "slice_directions", "slice_ridges", "smooth_paths", "trace_slice",
    "trace_slice_paths",
]
