"""Motion paths of one view, stored flat (§4.1), and their file format.

File format: ``RUN/paths/<view>/paths.npz`` (and ``paths_vertical.npz`` when the stage
also traces vertical slices), written with :func:`numpy.savez_compressed`, readable with
numpy alone (``np.load(f)``), no pickles. One *sample* is one path at one frame; all
per-sample arrays have the same length M and are sorted by path, then frame::

    path        (M,) int64    path id, unique within the file (ids 0..N-1, in start order)
    slice       (M,) int32    the slice: row y for horizontal slices, column x for vertical
    t           (M,) int32    frame index (from 0); consecutive frames within a path
    x           (M,) float32  sub-pixel position along the slice, pixels: the image x of
                              a horizontal slice, the image y of a vertical one
    confidence  (M,) float32  detector confidence at the sample, in (sigma, 1]
    direction   ()   str      "horizontal" or "vertical"
    width       ()   int64    image width W of the view, pixels
    height      ()   int64    image height H of the view, pixels
    num_frames  ()   int64    frames T of the view the paths were traced on

So the image position of a sample is ``(x, slice)`` for horizontal slices and
``(slice, x)`` for vertical ones. A path never changes slice. Example, without dynhair::

    d = np.load("RUN/paths/cam00/paths.npz")
    ends = np.flatnonzero(np.diff(d["path"])) + 1          # path boundaries
    first = np.split(np.stack([d["x"], d["slice"]], 1), ends)[0]   # (L, 2) image x, y

:class:`MotionPaths` is the in-memory container (same arrays, plus CSR ``offsets``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .slices import DIRECTIONS

__all__ = ["MotionPaths", "FORMAT_ARRAYS"]

FORMAT_ARRAYS = ("path", "slice", "t", "x", "confidence")


@dataclass(frozen=True, eq=False)
class MotionPaths:
    """Motion paths of one view and slice direction, flat (one row per path sample).

    Parameters
    ----------
    path : (M,) int64, path id per sample, non-decreasing (samples grouped by path).
    slice : (M,) int32, row y (horizontal) or column x (vertical).
    t : (M,) int32, frame; ``t[i + 1] == t[i] + 1`` within a path.
    x : (M,) float32, position along the slice, pixels.
    confidence : (M,) float32.
    direction : "horizontal" or "vertical".
    width, height : int, image size of the view, pixels.
    num_frames : int, frames T.

    Attributes
    ----------
    offsets : (N + 1,) int64, path ``i`` is samples ``offsets[i]:offsets[i + 1]``.

    Examples
    --------
    >>> p = MotionPaths.from_lists([(3, 0, [1.0, 2.0, 3.5]), (5, 1, [7.0, 7.0])], width=10, height=8, num_frames=4)
    >>> p.num_paths, p.lengths().tolist(), p.image_xy()[2].tolist()
    (2, [3, 2], [3.5, 3.0])
    """

    path: np.ndarray
    slice: np.ndarray
    t: np.ndarray
    x: np.ndarray
    confidence: np.ndarray
    direction: str = "horizontal"
    width: int = 0
    height: int = 0
    num_frames: int = 0
    offsets: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        arrays = {"path": np.int64, "slice": np.int32, "t": np.int32, "x": np.float32,
                  "confidence": np.float32}
        lengths = set()
        for name, dtype in arrays.items():
            a = np.asarray(getattr(self, name))
            if a.ndim != 1:
                raise ValueError(f"motion paths: {name!r} must be 1-D (one value per sample), got shape {a.shape}")
            object.__setattr__(self, name, a.astype(dtype, copy=False))
            lengths.add(len(a))
        if len(lengths) != 1:
            raise ValueError("motion paths: 'path', 'slice', 't', 'x' and 'confidence' must have equal "
                             f"lengths, got {[len(getattr(self, n)) for n in arrays]}")
        if self.direction not in DIRECTIONS:
            raise ValueError(f"motion paths: direction must be one of {DIRECTIONS}, got {self.direction!r}")
        for name in ("width", "height", "num_frames"):
            object.__setattr__(self, name, int(getattr(self, name)))
        p, t = self.path, self.t
        if len(p) and np.any(np.diff(p) < 0):
            raise ValueError("motion paths: samples must be grouped by path (non-decreasing 'path')")
        starts = np.flatnonzero(np.r_[True, p[1:] != p[:-1]]) if len(p) else np.zeros(0, np.int64)
        offsets = np.r_[starts, len(p)].astype(np.int64)
        same = p[1:] == p[:-1]
        if np.any(same & (np.diff(t) != 1)) or np.any(same & (self.slice[1:] != self.slice[:-1])):
            raise ValueError("motion paths: within a path, frames must be consecutive (t, t+1, ...) "
                             "and the slice must not change")
        extent = self.height if self.direction == "horizontal" else self.width
        if len(p) and extent and (self.slice.min() < 0 or self.slice.max() >= extent):
            raise ValueError(f"motion paths: slice index outside [0, {extent})")
        if len(p) and self.num_frames and (t.min() < 0 or t.max() >= self.num_frames):
            raise ValueError(f"motion paths: frame outside [0, {self.num_frames})")
        offsets.setflags(write=False)
        object.__setattr__(self, "offsets", offsets)

    # ------------------------------------------------------------------ construction
    @classmethod
    def empty(cls, direction="horizontal", width=0, height=0, num_frames=0) -> MotionPaths:
        z = np.zeros(0)
        return cls(z, z, z, z, z, direction, width, height, num_frames)

    @classmethod
    def from_lists(cls, paths, direction="horizontal", width=0, height=0, num_frames=0) -> MotionPaths:
        """From ``[(slice, t_start, positions), ...]`` (slow, for tests and small data)."""
        ids, sl, ts, xs = [], [], [], []
        for i, (s, t0, pos) in enumerate(paths):
            pos = np.asarray(pos, np.float32)
            ids.append(np.full(len(pos), i))
            sl.append(np.full(len(pos), s))
            ts.append(t0 + np.arange(len(pos)))
            xs.append(pos)
        if not ids:
            return cls.empty(direction, width, height, num_frames)
        x = np.concatenate(xs)
        return cls(np.concatenate(ids), np.concatenate(sl), np.concatenate(ts), x,
                   np.ones(len(x), np.float32), direction, width, height, num_frames)

    @classmethod
    def concatenate(cls, parts, direction="horizontal", width=0, height=0, num_frames=0) -> MotionPaths:
        """Join path sets of the same view, renumbering ids ``0..N-1`` in order."""
        parts = [p for p in parts if len(p.path)]
        if not parts:
            return cls.empty(direction, width, height, num_frames)
        ids, base = [], 0
        for p in parts:
            starts = np.r_[False, p.path[1:] != p.path[:-1]]
            ids.append(base + np.cumsum(starts))
            base += p.num_paths
        cat = lambda name: np.concatenate([getattr(p, name) for p in parts])  # noqa: E731
        return cls(np.concatenate(ids), cat("slice"), cat("t"), cat("x"), cat("confidence"),
                   direction, width, height, num_frames)

    # ------------------------------------------------------------------ properties
    @property
    def num_paths(self) -> int:
        """Number of paths N."""
        return len(self.offsets) - 1

    @property
    def num_samples(self) -> int:
        """Number of samples M (path × frame)."""
        return len(self.path)

    def lengths(self) -> np.ndarray:
        """(N,) int64 samples (frames) per path."""
        return np.diff(self.offsets)

    def start_frames(self) -> np.ndarray:
        """(N,) int32 first frame of each path."""
        return self.t[self.offsets[:-1]]

    def image_xy(self, samples=None) -> np.ndarray:
        """(M, 2) float32 image position (x, y) of every sample, pixels; or (S..., 2) of the
        samples at the indices ``samples`` only."""
        along = self.x if samples is None else self.x[samples]
        across = (self.slice if samples is None else self.slice[samples]).astype(np.float32)
        cols = (along, across) if self.direction == "horizontal" else (across, along)
        return np.stack(cols, axis=-1)

    def on_slice(self, index: int):
        """The paths of slice ``index``: ``(offsets (n + 1,), t (m,), x (m,))``, for figures."""
        keep = self.slice == index
        sub_path = self.path[keep]
        starts = np.flatnonzero(np.r_[True, sub_path[1:] != sub_path[:-1]]) if len(sub_path) else np.zeros(0, int)
        return np.r_[starts, len(sub_path)].astype(np.int64), self.t[keep], self.x[keep]

    # ------------------------------------------------------------------ files
    def save(self, path) -> Path:
        """Write the ``.npz`` described in the module docstring; returns its path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, path=self.path, slice=self.slice, t=self.t, x=self.x,
                            confidence=self.confidence, direction=np.str_(self.direction),
                            width=np.int64(self.width), height=np.int64(self.height),
                            num_frames=np.int64(self.num_frames))
        return path

    @classmethod
    def load(cls, path) -> MotionPaths:
        """Read a file written by :meth:`save` (checked: equal lengths, grouping, ranges)."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no motion-path file here (run the 'paths' stage first)")
        with np.load(path, allow_pickle=False) as d:
            missing = [k for k in (*FORMAT_ARRAYS, "direction", "width", "height", "num_frames") if k not in d]
            if missing:
                raise ValueError(f"{path}: not a motion-path file, missing arrays {missing}")
            try:
                return cls(d["path"], d["slice"], d["t"], d["x"], d["confidence"], str(d["direction"]),
                           int(d["width"]), int(d["height"]), int(d["num_frames"]))
            except ValueError as exc:
                raise ValueError(f"{path}: {exc}") from None
