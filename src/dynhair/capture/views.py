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
from dataclasses import dataclass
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


# ---------------------------------------------------------------------- frame headers
@dataclass(frozen=True)
class FrameHeader:
    """What a frame file's header says, read without decoding the pixels.

    Attributes
    ----------
    width, height : int, pixels.
    format : str, ``"PNG"``, ``"JPEG"``, ``"EXR"`` or the format name Pillow gives.
    complete : bool, True when the file's end was checked as well (PNG ``IEND`` chunk,
        JPEG end-of-image marker, the last EXR scanline chunk inside the file); False for
        formats only their decoder can check (TIFF, tiled or multi-part EXR, ...).
    """

    width: int
    height: int
    format: str
    complete: bool


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_IEND = b"IEND\xaeB`\x82"
_EXR_MAGIC = b"\x76\x2f\x31\x01"
_EXR_LINES_PER_CHUNK = {0: 1, 1: 1, 2: 1, 3: 16, 4: 32, 5: 16, 6: 32, 7: 32, 8: 32, 9: 256}
_TAIL = 1024  # bytes searched for an end marker (writers may pad after it)


def _start(data: bytes) -> str:
    return repr(data[:12])[1:] if data else "(empty file)"


def _png_header(head: bytes, tail: bytes) -> FrameHeader:
    if len(head) < 33 or head[12:16] != b"IHDR":
        raise ValueError("not a PNG file (no IHDR chunk after the signature)")
    w, h = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    if _PNG_IEND not in tail:
        raise ValueError("truncated PNG (no IEND chunk at the end of the file)")
    return FrameHeader(w, h, "PNG", True)


def _jpeg_header(f, size: int, tail: bytes) -> FrameHeader:
    f.seek(2)
    while True:  # walk the marker segments up to the first start-of-frame
        marker = f.read(4)
        if len(marker) < 4 or marker[0] != 0xFF:
            raise ValueError("truncated or corrupt JPEG (no frame header)")
        kind, length = marker[1], int.from_bytes(marker[2:4], "big")
        if length < 2:  # a segment's length counts its own two bytes
            raise ValueError("corrupt JPEG (a marker segment shorter than its length field)")
        if 0xC0 <= kind <= 0xCF and kind not in (0xC4, 0xC8, 0xCC):
            sof = f.read(5)
            if len(sof) < 5:
                raise ValueError("truncated JPEG (frame header cut off)")
            h, w = int.from_bytes(sof[1:3], "big"), int.from_bytes(sof[3:5], "big")
            break
        f.seek(length - 2, os.SEEK_CUR)
    if b"\xff\xd9" not in tail:
        raise ValueError("truncated JPEG (no end-of-image marker at the end of the file)")
    return FrameHeader(w, h, "JPEG", True)


def _exr_header(f, size: int) -> FrameHeader:
    f.seek(4)
    flags = int.from_bytes(f.read(4), "little")
    window = compression = None
    while True:  # attributes: name\0 type\0 int32 size, value; an empty name ends them
        name = b""
        while (c := f.read(1)) not in (b"\0", b""):
            name += c
        if c == b"":
            raise ValueError("truncated EXR (header cut off)")
        if not name:
            break
        kind = b""
        while (c := f.read(1)) not in (b"\0", b""):
            kind += c
        n = int.from_bytes(f.read(4), "little")
        if n > size - f.tell():  # before reading: f.read(n) would allocate n bytes
            raise ValueError("truncated or corrupt EXR (an attribute runs past the end)")
        value = f.read(n)
        if len(value) < n:
            raise ValueError("truncated EXR (header cut off)")
        if name == b"dataWindow" and n == 16:
            window = np.frombuffer(value, "<i4")
        elif name == b"compression" and n == 1:
            compression = value[0]
    if window is None:
        raise ValueError("corrupt EXR (no dataWindow in the header)")
    w, h = int(window[2] - window[0] + 1), int(window[3] - window[1] + 1)
    if flags & 0x1A00 or compression not in _EXR_LINES_PER_CHUNK:  # tiled, deep, multi-part
        return FrameHeader(w, h, "EXR", False)
    chunks = -(-h // _EXR_LINES_PER_CHUNK[compression])
    if w < 1 or h < 1 or 8 * chunks > size - f.tell():
        raise ValueError(f"truncated or corrupt EXR (dataWindow {w}×{h} does not fit the file)")
    table = f.read(8 * chunks)
    if len(table) < 8 * chunks:
        raise ValueError("truncated EXR (offset table cut off)")
    offsets = np.frombuffer(table, "<u8")
    last = int(offsets.max())
    if offsets.min() == 0 or last + 8 > size:
        raise ValueError("truncated EXR (scanline chunks missing)")
    f.seek(last + 4)
    if last + 8 + int.from_bytes(f.read(4), "little") > size:
        raise ValueError("truncated EXR (the last scanline chunk is cut off)")
    return FrameHeader(w, h, "EXR", True)


def read_frame_header(path) -> FrameHeader:
    """Size and format of an image file from its header, and whether its end is there.

    Cheap enough to run on every frame of a capture before any work (a few hundred bytes
    read per file, no decoding): PNG (signature, ``IHDR`` size, ``IEND`` at the end), JPEG
    (start-of-frame size, end-of-image marker), scanline EXR (``dataWindow``, offset table,
    last chunk inside the file); other formats through Pillow's lazy header parser.

    Parameters
    ----------
    path : str or Path, an image file.

    Returns
    -------
    FrameHeader

    Raises
    ------
    FrameReadError
        ``"<path>: <why>"`` when the file is missing, empty, truncated or not an image.

    Examples
    --------
    >>> import numpy as np, tempfile, pathlib, cv2
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "f.png"
    >>> _ = cv2.imwrite(str(p), np.zeros((8, 6, 3), np.uint8))
    >>> read_frame_header(p)
    FrameHeader(width=6, height=8, format='PNG', complete=True)
    >>> _ = p.write_bytes(p.read_bytes()[:-20])
    >>> read_frame_header(p)
    Traceback (most recent call last):
    ...
    dynhair.capture.views.FrameReadError: ...: truncated PNG (no IEND chunk at the end of the file)
    """
    try:
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            head = f.read(64)
            f.seek(max(0, size - _TAIL))
            tail = f.read(_TAIL)
            try:
                if head.startswith(_PNG_SIGNATURE):
                    return _png_header(head, tail)
                if head.startswith(b"\xff\xd8\xff"):
                    return _jpeg_header(f, size, tail)
                if head.startswith(_EXR_MAGIC):
                    return _exr_header(f, size)
            except ValueError as e:
                raise FrameReadError(f"{path}: {e}") from None
    except FrameReadError:
        raise
    except FileNotFoundError:
        raise FrameReadError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise FrameReadError(f"{path}: is a folder, not an image") from None
    except OSError as e:
        raise FrameReadError(f"{path}: cannot read ({e.strerror or e})") from None
    suffix = Path(path).suffix.lower()
    if suffix in (".png", ".jpg", ".jpeg", ".exr"):
        raise FrameReadError(f"{path}: not a {suffix[1:].upper()} file (it starts with "
                             f"{_start(head)})")
    try:
        from PIL import Image

        with Image.open(path) as im:
            return FrameHeader(int(im.size[0]), int(im.size[1]), str(im.format), False)
    except Exception:
        pass
    if cv2.haveImageReader(str(path)):  # formats only OpenCV reads (Radiance .hdr, ...)
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is not None:
            return FrameHeader(img.shape[1], img.shape[0], suffix[1:].upper(), True)
    raise FrameReadError(f"{path}: not an image (it starts with {_start(head)})") from None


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


def _png_chunks_problem(data: bytes) -> str | None:
    """Why a PNG's chunk structure is broken (a chunk cut off, a CRC mismatch), or None.

    One pass of ``zlib.crc32`` over the file (GB/s), a loop over its chunks (tens to a few
    hundred per frame), so libpng never sees a damaged file (it would print to stderr).
    """
    import zlib

    view = memoryview(data)
    pos, n = 8, len(data)
    while pos + 12 <= n:
        length = int.from_bytes(view[pos:pos + 4], "big")
        kind = bytes(view[pos + 4:pos + 8])
        end = pos + 12 + length
        if end > n:
            return f"truncated PNG (the {kind.decode('latin-1')} chunk at byte {pos} is cut off)"
        if zlib.crc32(view[pos + 4:end - 4]) != int.from_bytes(view[end - 4:end], "big"):
            return f"corrupt PNG (CRC error in the {kind.decode('latin-1')} chunk at byte {pos})"
        if kind == b"IEND":
            return None
        pos = end
    return "truncated PNG (no IEND chunk)"


def decode_image(path) -> np.ndarray:
    """Decode an image file as OpenCV's ``IMREAD_UNCHANGED`` does (BGR(A), any depth).

    The header and end of the file are checked first (:func:`read_frame_header`), and a
    PNG's chunk CRCs, so a truncated or damaged PNG, a truncated JPEG or a text file named
    ``.png`` raises a one-line :class:`FrameReadError` instead of reaching libpng/libjpeg,
    which print to stderr (and libjpeg silently returns a half-grey frame for a truncated
    JPEG). A JPEG damaged inside its data can still make libjpeg print a warning.
    """
    if not os.path.isfile(path):
        raise FrameReadError(f"{path}: cannot read image (no such file)")
    header = read_frame_header(path)
    if header.format == "PNG":  # check every chunk's CRC, then decode the same bytes
        try:
            data = Path(path).read_bytes()
        except OSError as e:
            raise FrameReadError(f"{path}: cannot read ({e.strerror or e})") from None
        why = _png_chunks_problem(data)
        if why:
            raise FrameReadError(f"{path}: {why}")
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    else:
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        to_rgb8(None, path)  # raises with the right message
    return img


def read_image(path) -> np.ndarray:
    """Read one image file → (H, W, 3) uint8 RGB; raises :class:`FrameReadError`."""
    return to_rgb8(decode_image(path), path)


def image_size(path) -> tuple[int, int]:
    """``(W, H)`` of an image file from its header (:func:`read_frame_header`)."""
    h = read_frame_header(path)
    return h.width, h.height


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
    size : (int, int), optional
        ``(W, H)`` every frame must have (the camera's); :meth:`read` then refuses a frame
        of another size with a :class:`FrameReadError` instead of returning it.
    view : str, optional
        The view's name, for error messages.
    """

    def __init__(self, pattern, num_frames: int | None = None, size: tuple[int, int] | None = None,
                 view: str | None = None):
        self.pattern = str(pattern)
        try:
            self.pattern % 0
        except (TypeError, ValueError) as e:
            raise ValueError(f"frame pattern {self.pattern!r} needs one integer field "
                             f"like %04d: {e}") from None
        self._num_frames = count_sequence_frames(self.pattern) if num_frames is None else int(num_frames)
        self._expect = None if size is None else (int(size[0]), int(size[1]))
        self._size: tuple[int, int] | None = self._expect
        self.view = view

    def __repr__(self):
        return f"ImageSequence({self.pattern!r}, num_frames={self._num_frames})"

    def frame_path(self, t: int) -> Path:
        return Path(self.pattern % int(t))

    @property
    def num_frames(self) -> int:
        return self._num_frames

    @property
    def size(self) -> tuple[int, int]:
        """``(W, H)``: the size given, else from the header of frame 0."""
        if self._size is None:
            self._size = image_size(self.frame_path(0))
        return self._size

    def _where(self, t: int) -> str:
        return f"view {self.view}, frame {t}" if self.view else f"frame {t}"

    def read(self, t: int) -> np.ndarray:
        """(H, W, 3) uint8 RGB of frame ``t``.

        Raises :class:`FrameReadError` naming the view, frame, file and a fix when the
        file is missing, truncated, not an image, or not of the size given.
        """
        if not 0 <= t < self._num_frames:
            raise IndexError(f"frame {t} outside [0, {self._num_frames})")
        path = self.frame_path(t)
        try:
            img = read_image(path)
        except FrameReadError as e:
            why = str(e)[len(f"{path}: "):] if str(e).startswith(f"{path}: ") else str(e)
            raise FrameReadError(f"{self._where(t)}: {path}: {why} (fix: re-export the frame; "
                                 "`dynhair info CAPTURE` checks every frame)") from None
        if self._expect is not None and (img.shape[1], img.shape[0]) != self._expect:
            w, h = self._expect
            raise FrameReadError(f"{self._where(t)}: {path} is {img.shape[1]}x{img.shape[0]}, "
                                 f"the camera {w}x{h} (fix: re-render the frame at {w}x{h}; "
                                 "`dynhair info CAPTURE` checks every frame)")
        return img

    def iter_frames(self, t0: int = 0, t1: int | None = None) -> Iterator[np.ndarray]:
        t0, t1 = check_range(t0, t1, self._num_frames)
        for t in range(t0, t1):
            yield self.read(t)

    def read_slice(self, index: int, t0: int = 0, t1: int | None = None,
                   axis: str = "row") -> np.ndarray:
        return slice_from_frames(self, index, t0, t1, axis)
