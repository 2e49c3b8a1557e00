"""Video files as frame sources (PyAV), and writing videos.

:class:`VideoFile` reads any container/codec FFmpeg decodes. Random access is exact: a
packet index (the pts of every frame, and which are keyframes) is built once by demuxing
the file without decoding; ``read(t)`` seeks to the keyframe at or before frame ``t`` and
decodes forward to the frame whose pts is exactly ``t``'s (B-frames and open GOPs
included). Sequential reads continue decoding without seeking.

Memory: one decoded frame (``H·W·3`` bytes), the index (8 bytes per frame) and FFmpeg's
decoder state. Time: a jump decodes up to one GOP; sequential reads decode each frame once.

Examples
--------
>>> import numpy as np, tempfile, pathlib
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> frames = [np.full((8, 6, 3), 10 * i, np.uint8) for i in range(4)]
>>> write_video(d / "v.mkv", frames, fps=30, lossless=True)
4
>>> v = VideoFile(d / "v.mkv")
>>> v.num_frames, v.size, int(v.read(2)[0, 0, 0]), v.read_slice(3, 0, 4).shape
(4, (6, 8), 20, (4, 6, 3))
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from fractions import Fraction
from pathlib import Path

import numpy as np

from .views import VIDEO_SUFFIXES, FrameReadError, ImageSequence, check_range, slice_from_frames


class VideoFile:
    """Exact-frame access to a video file through PyAV.

    Not thread-safe (one decoder per object); picklable (the file is reopened lazily in
    the receiving process, so it can be shipped to Dask workers).

    Cost: opening demuxes the whole file once to index packet timestamps (I/O only, no
    decoding); ``read(t)`` after a jump decodes from the preceding keyframe, i.e. up to one
    GOP of frames; sequential reads decode each frame once.
    """

    def __init__(self, path, view: str | None = None):
        self.path = Path(path)
        self.view = view  # the view's name, for error messages
        self._container = None
        self._stream = None
        self._pts: np.ndarray | None = None      # (T,) int64 presentation timestamps
        self._key_frames: np.ndarray | None = None  # (G,) frame indices of keyframes
        self._decoder = None
        self._next = -1  # frame index the live decoder yields next
        self._header: tuple[int, int, int] | None = None  # (W, H, frames in header)

    def __repr__(self):
        return f"VideoFile({str(self.path)!r})"

    def __getstate__(self):
        return {"path": self.path, "_pts": self._pts, "_key_frames": self._key_frames,
                "_header": self._header, "view": self.view}

    def __setstate__(self, state):
        self.__init__(state["path"], state.get("view"))
        self._pts, self._key_frames = state["_pts"], state["_key_frames"]
        self._header = state["_header"]

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        """Close the file; a later read reopens it."""
        if self._container is not None:
            self._container.close()
        self._container = self._stream = self._decoder = None
        self._next = -1

    # ------------------------------------------------------------------ opening
    def _open(self):
        if self._container is None:
            import av

            if not self.path.is_file():
                raise FrameReadError(f"{self.path}: no such video file")
            try:
                self._container = av.open(str(self.path), mode="r")
            except (av.error.FFmpegError, OSError) as e:
                why = getattr(e, "strerror", None) or str(e)
                raise FrameReadError(f"{self.path}: cannot open video: {why}") from None
            if not self._container.streams.video:
                self._container.close()
                self._container = None
                raise FrameReadError(f"{self.path}: the file has no video stream")
            self._stream = self._container.streams.video[0]
            self._stream.thread_type = "AUTO"
            cc = self._stream.codec_context
            self._header = (int(cc.width), int(cc.height), int(self._stream.frames or 0))
        return self._container

    def _build_index(self):
        if self._pts is not None:
            return
        import av

        container = self._open()
        pts, keys = [], []
        try:
            for packet in container.demux(self._stream):
                if packet.size == 0:
                    continue
                ts = packet.pts if packet.pts is not None else packet.dts
                if ts is None:
                    raise FrameReadError(f"{self.path}: packets without timestamps; "
                                         "remux the video into .mkv or .mp4")
                pts.append(ts)
                keys.append(packet.is_keyframe)
        except av.error.FFmpegError as e:
            raise FrameReadError(f"{self.path}: corrupt video ({e})") from None
        if not pts:
            raise FrameReadError(f"{self.path}: the video stream has no frames")
        pts = np.asarray(pts, np.int64)
        keys = np.asarray(keys, bool)
        order = np.argsort(pts, kind="stable")
        self._pts = pts[order]
        self._key_frames = np.flatnonzero(keys[order])
        if self._key_frames.size == 0 or self._key_frames[0] != 0:
            self._key_frames = np.union1d([0], self._key_frames)
        self._decoder, self._next = None, -1  # demuxing consumed the stream

    @property
    def num_frames(self) -> int:
        """Frame count from the packet index (exact)."""
        self._build_index()
        return len(self._pts)

    @property
    def header_num_frames(self) -> int:
        """Frame count stored in the container header: cheap (no demuxing) but 0 when the
        container has none (Matroska) and not guaranteed exact; :attr:`num_frames` is."""
        self._open()
        return self._header[2]

    @property
    def size(self) -> tuple[int, int]:
        """``(W, H)`` of the coded frames."""
        if self._header is None:
            self._open()
        return self._header[:2]

    @property
    def frame_pts(self) -> np.ndarray:
        """(T,) int64 presentation timestamps (stream time base), frame order."""
        self._build_index()
        return self._pts.copy()

    @property
    def keyframes(self) -> np.ndarray:
        """(G,) int64 indices of the frames a decoder can start from."""
        self._build_index()
        return self._key_frames.copy()

    # ------------------------------------------------------------------ decoding
    def _next_frame(self):
        import av

        try:
            return next(self._decoder, None)
        except av.error.FFmpegError as e:
            raise FrameReadError(f"{self.path}: corrupt video ({e})") from None

    def _seek_decoder(self, t: int):
        """Position the decoder so the next decoded frame is at or before frame ``t``."""
        import av

        target = self._pts[t]
        k = int(np.searchsorted(self._key_frames, t, side="right")) - 1
        while True:
            start = self._pts[self._key_frames[max(k, 0)]]
            try:
                self._container.seek(int(start), stream=self._stream, backward=True,
                                     any_frame=False)
            except av.error.FFmpegError:
                self.close()  # some streams cannot seek: restart from the beginning
                self._open()
            self._decoder = self._container.decode(self._stream)
            first = self._next_frame()
            if first is not None and first.pts is not None and first.pts <= target:
                return first
            if k <= 0:
                # Seeking overshot even to the first keyframe: decode from the very start.
                self.close()
                self._open()
                self._decoder = self._container.decode(self._stream)
                return self._next_frame()
            k -= 1  # the demuxer landed after the target: try an earlier keyframe

    def _decode_frame(self, t: int):
        """The ``av.VideoFrame`` at index ``t``, exactly."""
        self._build_index()
        self._open()
        target = self._pts[t]
        prev_key = self._key_frames[np.searchsorted(self._key_frames, t, side="right") - 1]
        if self._decoder is not None and self._next >= 0 and prev_key <= self._next <= t:
            frame = self._next_frame()  # decoding forward is no slower than seeking
        else:
            frame = self._seek_decoder(t)
        while frame is not None and (frame.pts is None or frame.pts < target):
            frame = self._next_frame()
        if frame is None or frame.pts != target:
            self._decoder, self._next = None, -1
            got = "end of stream" if frame is None else f"pts {frame.pts}"
            raise FrameReadError(f"{self.path}: frame {t} (pts {target}) not decodable, "
                                 f"got {got}; the file may be truncated")
        self._next = t + 1
        return frame

    def read(self, t: int) -> np.ndarray:
        """(H, W, 3) uint8 RGB of frame ``t`` (exact, any frame)."""
        n = self.num_frames
        if not 0 <= t < n:
            raise IndexError(f"frame {t} outside [0, {n})")
        try:
            return self._decode_frame(int(t)).to_ndarray(format="rgb24")
        except FrameReadError as e:
            where = f"view {self.view}, frame {t}: " if self.view else ""
            raise FrameReadError(f"{where}{e} (fix: re-encode the video, e.g. ffmpeg -i IN "
                                 "-c:v libx264 -crf 12 OUT.mp4, or export an image "
                                 "sequence)") from None

    def iter_frames(self, t0: int = 0, t1: int | None = None) -> Iterator[np.ndarray]:
        """Frames ``t0..t1-1`` decoded sequentially (one seek at most)."""
        t0, t1 = check_range(t0, t1, self.num_frames)
        for t in range(t0, t1):
            yield self.read(t)

    def read_slice(self, index: int, t0: int = 0, t1: int | None = None,
                   axis: str = "row") -> np.ndarray:
        return slice_from_frames(self, index, t0, t1, axis)



def write_video(path, frames: Iterable[np.ndarray], fps: float, lossless: bool = False, *,
                crf: int = 18, gop: int | None = None) -> int:
    """Encode RGB frames to a video file, atomically.

    Parameters
    ----------
    path : str or Path
        ``.mp4``/``.mov`` (libx264) or ``.mkv``/``.avi`` (FFV1 when lossless).
    frames : iterable of (H, W, 3) uint8 RGB, all the same size.
    fps : float, frames per second.
    lossless : bool
        False: libx264 yuv420p, ``crf`` quality — for previews; odd sizes are padded by
        one replicated pixel (yuv420p needs even sizes). True: bit-exact RGB — FFV1 (bgr0)
        in ``.mkv``/``.avi``, libx264rgb ``qp=0`` in ``.mp4``/``.mov`` — for tests.
    gop : int, optional
        Keyframe interval; shorter makes random access cheaper, files larger.

    Returns
    -------
    Number of frames written.
    """
    import av

    path = Path(path)
    suffix = path.suffix.lower()
    if lossless and suffix in (".mkv", ".avi", ".nut"):
        codec, pix_fmt, options = "ffv1", "bgr0", {}
    elif lossless and suffix in (".mp4", ".mov", ".m4v"):
        codec, pix_fmt, options = "libx264rgb", "rgb24", {"qp": "0", "preset": "veryfast"}
    elif not lossless and suffix in (".mp4", ".mov", ".m4v", ".mkv"):
        codec, pix_fmt, options = "libx264", "yuv420p", {"crf": str(crf), "preset": "veryfast"}
    else:
        raise ValueError(f"{path}: unsupported video suffix {suffix!r} for lossless={lossless}; "
                         "use .mp4 or .mkv")
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")
    path.parent.mkdir(parents=True, exist_ok=True)
    n, size = 0, None
    container = av.open(str(tmp), mode="w")
    try:
        stream = None
        for frame in frames:
            a = np.asarray(frame)
            if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8:
                raise ValueError(f"frame {n}: expected (H, W, 3) uint8 RGB, got {a.shape} {a.dtype}")
            if size is None:
                size = a.shape[:2]
                stream = container.add_stream(codec, rate=Fraction(fps).limit_denominator(1001))
                stream.pix_fmt = pix_fmt
                stream.height = size[0] + (size[0] % 2 if pix_fmt == "yuv420p" else 0)
                stream.width = size[1] + (size[1] % 2 if pix_fmt == "yuv420p" else 0)
                if gop is not None:
                    stream.codec_context.gop_size = int(gop)
                stream.options = options
            elif a.shape[:2] != size:
                raise ValueError(f"frame {n}: size {a.shape[:2]} differs from frame 0's {size}")
            if (stream.height, stream.width) != a.shape[:2]:
                a = np.pad(a, ((0, stream.height - a.shape[0]), (0, stream.width - a.shape[1]),
                               (0, 0)), mode="edge")
            for packet in stream.encode(av.VideoFrame.from_ndarray(a, format="rgb24")):
                container.mux(packet)
            n += 1
        if stream is None:
            raise ValueError(f"{path}: no frames to write")
        for packet in stream.encode():
            container.mux(packet)
        container.close()
        os.replace(tmp, path)
    except BaseException:
        container.close()
        tmp.unlink(missing_ok=True)
        raise
    return n


def open_frames(location, num_frames: int | None = None):
    """A :class:`VideoFile` for a video path, else an :class:`~.views.ImageSequence` pattern.

    Parameters
    ----------
    location : path of a video file, or a printf pattern of numbered images.
    num_frames : frames of an image sequence (None: counted).

    Returns
    -------
    FrameSource
    """
    s = str(location)
    if "%" not in s and Path(s).suffix.lower() in VIDEO_SUFFIXES:
        return VideoFile(s)
    return ImageSequence(s, num_frames)
