"""Spatio-temporal slices of a view without holding the whole sequence in memory.

A *row slice* is row ``y`` of frames ``t0..t1-1``: an image ``(T, W, 3)`` in which a hair
strand moving horizontally traces a path (§4.1). Two ways to get many of them:

* :func:`iter_row_slices` / :func:`iter_col_slices` — stream: decode the frames once per
  *band* of rows (columns) and keep only that band. Memory ``T·band·W·3`` bytes; decoding
  cost ``ceil(H / band)`` passes over the view. No disk.
* :class:`SliceVolume` — cache: decode the view once, sequentially, into an on-disk zarr
  array laid out so that one row (or column) over all frames is a cheap read. Building
  holds ``t_chunk`` frames (``t_chunk·H·W·3`` bytes: 88 MB for 32 frames of 720p); a
  ``row(y)`` read decompresses ``ceil(T / t_chunk)`` chunks of ``t_chunk·8·W·3`` bytes
  (eight rows — the read amplification is the chunk height). Disk: one compressed copy
  of the view per layout (``"row"``, ``"col"``); a 720p, 1200-frame view is 3.3 GB before
  compression.

Examples
--------
>>> import numpy as np, tempfile, pathlib
>>> from dynhair.capture.video import write_video, VideoFile
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> rng = np.random.default_rng(0)
>>> frames = rng.integers(0, 255, (6, 10, 8, 3), dtype=np.uint8)
>>> _ = write_video(d / "v.mkv", frames, fps=30, lossless=True)
>>> src = VideoFile(d / "v.mkv")
>>> [(y0, b.shape) for y0, b in iter_row_slices(src, 4)]
[(0, (6, 4, 8, 3)), (4, (6, 4, 8, 3)), (8, (6, 2, 8, 3))]
>>> vol = SliceVolume.build(src, d / "v.zarr", t_chunk=4)
>>> bool(np.array_equal(vol.row(3), frames[:, 3])), bool(np.array_equal(vol.col(5, 1, 4), frames[1:4, :, 5]))
(True, True)
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from .views import FrameSource, check_range

_LAYOUTS = ("row", "col")


def _iter_bands(source: FrameSource, band: int, t0: int, t1: int | None,
                axis: str, halo: int = 0, reuse: bool = False) -> Iterator[tuple[int, int, int, np.ndarray]]:
    t0, t1 = check_range(t0, t1, source.num_frames)
    band = int(band)
    if band < 1 or halo < 0:
        raise ValueError(f"need band >= 1 and halo >= 0, got {band}, {halo}")
    w, h = source.size
    extent = h if axis == "row" else w
    buffer = None
    for a0 in range(0, extent, band):
        a1 = min(a0 + band, extent)
        b0, b1 = max(0, a0 - halo), min(extent, a1 + halo)
        shape = (t1 - t0, b1 - b0, w, 3) if axis == "row" else (t1 - t0, h, b1 - b0, 3)
        if reuse and buffer is not None and buffer.size >= np.prod(shape):
            block = buffer.reshape(-1)[:np.prod(shape)].reshape(shape)
        else:  # fresh pages of a large array cost ~10 ns/pixel here: reuse them when allowed
            block = buffer = np.empty(shape, np.uint8)
        for i, frame in enumerate(source.iter_frames(t0, t1)):
            block[i] = frame[b0:b1] if axis == "row" else frame[:, b0:b1]
        yield a0, a1, a0 - b0, block


def iter_slice_bands(source: FrameSource, axis: str = "row", band: int = 16, halo: int = 0,
                     t0: int = 0, t1: int | None = None) -> Iterator[tuple[int, int, int, np.ndarray]]:
    """Bands of rows (or columns) with ``halo`` neighbours either side, for 2D patches.

    Yields
    ------
    a0, a1 : int, the band's rows (columns) ``a0..a1-1``.
    first : int, index of row ``a0`` in ``block`` (``min(halo, a0)``).
    block : (t1-t0, rows, W, 3) uint8 for ``axis="row"`` (rows ``a0 - first .. min(a1 + halo, H)``),
        (t1-t0, H, cols, 3) for ``axis="col"``. One buffer serves every band: the next band
        overwrites it, so copy what you keep.
    """
    if axis not in ("row", "col"):
        raise ValueError(f'axis must be "row" or "col", got {axis!r}')
    return _iter_bands(source, band, t0, t1, axis, int(halo), reuse=True)


def iter_row_slices(source: FrameSource, rows_per_band: int = 16, t0: int = 0,
                    t1: int | None = None) -> Iterator[tuple[int, np.ndarray]]:
    """Yield ``(y0, block)`` with ``block[:, j] ==`` row ``y0 + j`` of frames ``t0..t1-1``.

    Parameters
    ----------
    source : FrameSource
    rows_per_band : int
        Rows kept per pass. Memory ``(t1-t0)·rows_per_band·W·3`` bytes plus one frame;
        the view is decoded ``ceil(H / rows_per_band)`` times.

    Yields
    ------
    y0 : int, first row of the band.
    block : (t1-t0, band, W, 3) uint8 RGB (the last band may be shorter).
    """
    return ((a0, b) for a0, _, _, b in _iter_bands(source, rows_per_band, t0, t1, "row"))


def iter_col_slices(source: FrameSource, cols_per_band: int = 16, t0: int = 0,
                    t1: int | None = None) -> Iterator[tuple[int, np.ndarray]]:
    """As :func:`iter_row_slices` for columns: ``(x0, block (t1-t0, H, band, 3))``."""
    return ((a0, b) for a0, _, _, b in _iter_bands(source, cols_per_band, t0, t1, "col"))


class SliceVolume:
    """On-disk ``(T, H, W, 3)`` uint8 copy of one view, chunked for slice reads.

    Also a :class:`~dynhair.capture.views.FrameSource` (``read(t)`` decompresses the
    ``H / 8`` chunks holding frame ``t``: correct, but slower than the original source).

    Build with :meth:`build`, reopen with :meth:`open`. Arrays in the zarr group:
    ``row`` chunked ``(t_chunk, row_chunk, W, 3)`` and/or ``col`` chunked
    ``(t_chunk, H, row_chunk, 3)``.
    """

    def __init__(self, group):
        self._group = group
        self._arrays = {name: group[name] for name in _LAYOUTS if name in group}
        if not self._arrays:
            raise ValueError("not a SliceVolume: no 'row' or 'col' array")
        any_array = next(iter(self._arrays.values()))
        self._shape = tuple(any_array.shape)

    @classmethod
    def build(cls, source: FrameSource, path, *, t_chunk: int = 32, row_chunk: int = 8,
              layouts=_LAYOUTS, overwrite: bool = False) -> SliceVolume:
        """Decode ``source`` once, sequentially, into a zarr group at ``path``.

        Parameters
        ----------
        source : FrameSource
        path : folder to create (written under a temporary name, then renamed, so a
            half-built volume is never opened).
        t_chunk : frames per chunk; the build buffers this many frames.
        row_chunk : rows (``"row"`` layout) or columns (``"col"``) per chunk.
        layouts : which of ``("row", "col")`` to store.
        overwrite : replace an existing volume at ``path``.
        """
        import zarr

        layouts = tuple(layouts)
        if not layouts or any(name not in _LAYOUTS for name in layouts):
            raise ValueError(f"layouts must be a non-empty subset of {_LAYOUTS}, got {layouts}")
        path = Path(path)
        if path.exists():
            if not overwrite:
                raise FileExistsError(f"{path} exists; pass overwrite=True to rebuild it")
            shutil.rmtree(path)
        tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
        if tmp.exists():
            shutil.rmtree(tmp)
        n = source.num_frames
        w, h = source.size
        tc = max(1, min(int(t_chunk), n))
        group = zarr.open_group(str(tmp), mode="w")
        chunks = {"row": (tc, min(row_chunk, h), w, 3), "col": (tc, h, min(row_chunk, w), 3)}
        arrays = [group.create_array(name, shape=(n, h, w, 3), chunks=chunks[name],
                                     dtype="uint8") for name in layouts]
        try:
            buffer = np.empty((tc, h, w, 3), np.uint8)
            frames = source.iter_frames(0, n)
            for c0 in range(0, n, tc):
                c1 = min(c0 + tc, n)
                for i in range(c1 - c0):
                    buffer[i] = next(frames)
                for a in arrays:  # whole chunks: no read-modify-write
                    a[c0:c1] = buffer[: c1 - c0]
            group.attrs.update({"kind": "dynhair.SliceVolume", "num_frames": n,
                                "width": w, "height": h, "source": repr(source)})
            os.replace(tmp, path)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return cls.open(path)

    @classmethod
    def open(cls, path) -> SliceVolume:
        """Open a volume made by :meth:`build`."""
        import zarr

        path = Path(path)
        if not path.is_dir():
            raise FileNotFoundError(f"{path}: no SliceVolume here (build one first)")
        return cls(zarr.open_group(str(path), mode="r"))

    @property
    def num_frames(self) -> int:
        return self._shape[0]

    @property
    def size(self) -> tuple[int, int]:
        return self._shape[2], self._shape[1]

    @property
    def layouts(self) -> tuple[str, ...]:
        return tuple(self._arrays)

    def _array(self, preferred: str):
        return self._arrays.get(preferred) or next(iter(self._arrays.values()))

    def rows(self, y0: int, y1: int, t0: int = 0, t1: int | None = None) -> np.ndarray:
        """Rows ``y0..y1-1`` of frames ``t0..t1-1`` → (t1-t0, y1-y0, W, 3) uint8."""
        t0, t1 = check_range(t0, t1, self.num_frames)
        if not 0 <= y0 < y1 <= self._shape[1]:
            raise IndexError(f"rows [{y0}, {y1}) outside [0, {self._shape[1]})")
        return np.asarray(self._array("row")[t0:t1, y0:y1])

    def row(self, y: int, t0: int = 0, t1: int | None = None) -> np.ndarray:
        """Row ``y`` of frames ``t0..t1-1`` → (t1-t0, W, 3) uint8."""
        return self.rows(y, y + 1, t0, t1)[:, 0]

    def col(self, x: int, t0: int = 0, t1: int | None = None) -> np.ndarray:
        """Column ``x`` of frames ``t0..t1-1`` → (t1-t0, H, 3) uint8."""
        t0, t1 = check_range(t0, t1, self.num_frames)
        if not 0 <= x < self._shape[2]:
            raise IndexError(f"column {x} outside [0, {self._shape[2]})")
        return np.asarray(self._array("col")[t0:t1, :, x])

    def read(self, t: int) -> np.ndarray:
        """(H, W, 3) uint8 frame ``t``."""
        if not 0 <= t < self.num_frames:
            raise IndexError(f"frame {t} outside [0, {self.num_frames})")
        return np.asarray(self._array("row")[t])

    def iter_frames(self, t0: int = 0, t1: int | None = None) -> Iterator[np.ndarray]:
        t0, t1 = check_range(t0, t1, self.num_frames)
        for t in range(t0, t1):
            yield self.read(t)

    def read_slice(self, index: int, t0: int = 0, t1: int | None = None,
                   axis: str = "row") -> np.ndarray:
        if axis == "row":
            return self.row(index, t0, t1)
        if axis == "col":
            return self.col(index, t0, t1)
        raise ValueError(f'axis must be "row" or "col", got {axis!r}')
