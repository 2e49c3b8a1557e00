"""Frames of one view: image sequences and video files behind one interface.

A :class:`FrameSource` gives ``num_frames``, ``size`` ``(W, H)``, ``read(t) -> (H, W, 3)
uint8 RGB``, sequential ``iter_frames(t0, t1)`` and ``read_slice(index, t0, t1, axis)``
(row ``y`` of every frame ``t0..t1-1`` → ``(t1-t0, W, 3)``; ``axis="col"`` gives column
``x`` → ``(t1-t0, H, 3)``). Two implementations:

* :class:`ImageSequence` — a printf pattern such as ``views/cam00/%04d.png``; anything
  OpenCV reads (PNG, JPG, TIFF, EXR where the OpenCV build has OpenEXR). 16-bit images are
  scaled to 8 bits, float images (linear light) are encoded to sRGB, alpha is dropped.
* :class:`~dynhair.capture.video.VideoFile` — any container/codec FFmpeg decodes, with
  exact random access (see :mod:`dynhair.capture.video`).

Memory: a source holds at most one decoded frame (``H·W·3`` bytes) plus, for video, the
index (8 bytes per frame) and FFmpeg's decoder state. ``read_slice`` returns
``(t1-t0)·W·3`` bytes and decodes every frame in the range once. For many slices of the
same view use :mod:`dynhair.capture.slices`.

Examples
--------
>>> import numpy as np, tempfile, pathlib, cv2
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> for t in range(3):
...     _ = cv2.imwrite(str(d / f"{t:04d}.png"), np.full((8, 6, 3), 10 * t, np.uint8))
>>> seq = ImageSequence(d / "%04d.png")
>>> seq.num_frames, seq.size, int(seq.read(2)[0, 0, 0]), seq.read_slice(7, axis="row").shape
(3, (6, 8), 20, (3, 6, 3))
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")  # must precede the first EXR read
import cv2  # noqa: E402

VIDEO_SUFFIXES = (".mp4", ".mkv", ".mov", ".avi", ".webm", ".m4v", ".mxf", ".nut")


class FrameReadError(OSError):
    """A frame could not be read or decoded (the message names the file)."""


@runtime_checkable
class FrameSource(Protocol):
    """Random and sequential access to the frames of one view."""

    @property
    def num_frames(self) -> int: ...

    @property
    def size(self) -> tuple[int, int]: ...

    def read(self, t: int) -> np.ndarray: ...

    def iter_frames(self, t0: int = 0, t1: int | None = None) -> Iterator[np.ndarray]: ...

    def read_slice(self, index: int, t0: int = 0, t1: int | None = None,
                   axis: str = "row") -> np.ndarray: ...


def check_range(t0: int, t1: int | None, num_frames: int) -> tuple[int, int]:
    """Resolve ``t1=None`` to ``num_frames`` and check ``0 <= t0 <= t1 <= num_frames``."""
    t1 = num_frames if t1 is None else int(t1)
    t0 = int(t0)
    if not 0 <= t0 <= t1 <= num_frames:
        raise IndexError(f"frame range [{t0}, {t1}) outside [0, {num_frames})")
    return t0, t1


def slice_from_frames(source: FrameSource, index: int, t0: int = 0, t1: int | None = None,
                      axis: str = "row") -> np.ndarray:
    """Row (``axis="row"``) or column (``"col"``) ``index`` of frames ``t0..t1-1``.

    Decodes each frame once, keeps one line of it. Returns ``(t1-t0, W, 3)`` for rows,
    ``(t1-t0, H, 3)`` for columns, uint8.
    """
    t0, t1 = check_range(t0, t1, source.num_frames)
    w, h = source.size
    if axis not in ("row", "col"):
        raise ValueError(f'axis must be "row" or "col", got {axis!r}')
    n = h if axis == "row" else w
    if not 0 <= index < n:
        raise IndexError(f"{axis} {index} outside [0, {n})")
    out = np.empty((t1 - t0, w if axis == "row" else h, 3), np.uint8)
    for i, frame in enumerate(source.iter_frames(t0, t1)):
        out[i] = frame[index] if axis == "row" else frame[:, index]
    return out


# ---------------------------------------------------------------------- image sequences
def to_rgb8(img: np.ndarray | None, path) -> np.ndarray:
    """An OpenCV ``imread(IMREAD_UNCHANGED)`` result → (H, W, 3) uint8 RGB."""
    if img is None:
        hint = ""
        if Path(path).suffix.lower() == ".exr" and not cv2.haveImageReader(str(path)):
            hint = " (this OpenCV build has no OpenEXR; convert the frames to 16-bit PNG or TIFF)"
        raise FrameReadError(f"{path}: cannot read image{hint}")
    if img.ndim == 2:
        img = img[:, :, None]
    if img.shape[2] >= 3:
        img = img[:, :, 2::-1]  # BGR(A) → RGB, alpha dropped
    else:
        img = np.repeat(img[:, :, :1], 3, axis=2)
    if img.dtype == np.uint8:
        return np.ascontiguousarray(img)
    if img.dtype == np.uint16:
        return ((img.astype(np.uint32) + 128) // 257).astype(np.uint8)
    if np.issubdtype(img.dtype, np.floating):
        x = np.clip(np.nan_to_num(img.astype(np.float32)), 0.0, 1.0)
        srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
        return (srgb * 255 + 0.5).astype(np.uint8)
    raise FrameReadError(f"{path}: unsupported pixel type {img.dtype}")


def read_image(path) -> np.ndarray:
    """Read one image file → (H, W, 3) uint8 RGB; raises :class:`FrameReadError`."""
    return to_rgb8(cv2.imread(str(path), cv2.IMREAD_UNCHANGED), path)


def image_size(path) -> tuple[int, int]:
    """``(W, H)`` of an image file, from its header where Pillow can read it."""
    try:
        from PIL import Image

        with Image.open(path) as im:
            return im.size
    except Exception:  # formats Pillow lacks (EXR): decode fully
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is None:
            to_rgb8(None, path)  # raises with the right message
        return img.shape[1], img.shape[0]


def count_sequence_frames(pattern: str, limit: int = 10_000_000) -> int:
    """Number of consecutive files ``pattern % 0, pattern % 1, ...`` that exist.

    Lists the folder once when only the file name varies, so a 1200-frame view costs one
    ``scandir``.
    """
    first, second = pattern % 0, pattern % 1
    folder = os.path.dirname(first)
    if os.path.dirname(second) == folder:
        try:
            names = set(os.listdir(folder or "."))
        except OSError:
            return 0
        exists = lambda i: os.path.basename(pattern % i) in names  # noqa: E731
    else:
        exists = lambda i: os.path.exists(pattern % i)  # noqa: E731
    n = 0
    while n < limit and exists(n):
        n += 1
    return n


class ImageSequence:
    """Frames ``pattern % t`` for ``t`` in ``0..num_frames-1``.

    Parameters
    ----------
    pattern : str
        printf pattern with one integer field, e.g. ``/data/cap/views/cam00/%04d.png``.
    num_frames : int, optional
        Counted from the files on disk when omitted.
    """

    def __init__(self, pattern, num_frames: int | None = None):
        self.pattern = str(pattern)
        try:
            self.pattern % 0
        except (TypeError, ValueError) as e:
            raise ValueError(f"frame pattern {self.pattern!r} needs one integer field "
                             f"like %04d: {e}") from None
        self._num_frames = count_sequence_frames(self.pattern) if num_frames is None else int(num_frames)
        self._size: tuple[int, int] | None = None

    def __repr__(self):
        return f"ImageSequence({self.pattern!r}, num_frames={self._num_frames})"

    def frame_path(self, t: int) -> Path:
        return Path(self.pattern % int(t))

    @property
    def num_frames(self) -> int:
        return self._num_frames

    @property
    def size(self) -> tuple[int, int]:
        """``(W, H)`` from the header of frame 0."""
        if self._size is None:
            self._size = image_size(self.frame_path(0))
        return self._size

    def read(self, t: int) -> np.ndarray:
        """(H, W, 3) uint8 RGB of frame ``t``."""
        if not 0 <= t < self._num_frames:
            raise IndexError(f"frame {t} outside [0, {self._num_frames})")
        return read_image(self.frame_path(t))

    def iter_frames(self, t0: int = 0, t1: int | None = None) -> Iterator[np.ndarray]:
        t0, t1 = check_range(t0, t1, self._num_frames)
        for t in range(t0, t1):
            yield self.read(t)

    def read_slice(self, index: int, t0: int = 0, t1: int | None = None,
                   axis: str = "row") -> np.ndarray:
        return slice_from_frames(self, index, t0, t1, axis)
