"""A calibration recording: the synchronised views of a board moved through the rig.

``RECORDING`` is one of

* a capture folder (``capture.json``): its views' videos or image sequences;
* a folder of per-view videos (``cam00.mp4``, ...; any suffix in
  :data:`~dynhair.capture.views.VIDEO_SUFFIXES`): the view is named by the file stem;
* a folder of per-view image folders (``cam00/0000.png``, ...): the view is named by the
  folder, its frames are the folder's images in name order.

Frame ``t`` of every view must show the same instant (a synchronised rig); views with
different frame counts are used up to their own end.

Examples
--------
>>> import numpy as np, tempfile, pathlib, cv2
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> for v in ("camA", "camB"):
...     (d / v).mkdir()
...     for t in range(2):
...         _ = cv2.imwrite(str(d / v / f"{t:03d}.png"), np.zeros((4, 6, 3), np.uint8))
>>> [(name, src.num_frames, src.size) for name, src in open_recording(d)]
[('camA', 2, (6, 4)), ('camB', 2, (6, 4))]
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ..capture.video import VideoFile, open_frames
from ..capture.views import VIDEO_SUFFIXES, FrameReadError, read_image, slice_from_frames

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".exr")


class RecordingError(ValueError):
    """A recording folder that cannot be read as synchronised views."""


class ImageFolder:
    """The images of one folder, in name order, as a frame source.

    Parameters
    ----------
    folder : path holding the view's images (any of :data:`IMAGE_SUFFIXES`).
    view : the view's name, for error messages.
    """

    def __init__(self, folder, view: str | None = None):
        self.folder = Path(folder)
        self.view = view or self.folder.name
        self.files = sorted(p for p in self.folder.iterdir()
                            if p.suffix.lower() in IMAGE_SUFFIXES and not p.name.startswith("."))
        self._size: tuple[int, int] | None = None

    def __repr__(self):
        return f"ImageFolder({str(self.folder)!r}, {len(self.files)} images)"

    @property
    def num_frames(self) -> int:
        return len(self.files)

    @property
    def size(self) -> tuple[int, int]:
        if self._size is None:
            self._size = self.read(0).shape[1::-1]
        return self._size

    def read(self, t: int) -> np.ndarray:
        """(H, W, 3) uint8 RGB of image ``t``; :class:`FrameReadError` naming the view."""
        try:
            return read_image(self.files[t])
        except FrameReadError as e:
            raise FrameReadError(f"view {self.view}, frame {t}: {e}") from None

    def iter_frames(self, t0: int = 0, t1: int | None = None) -> Iterator[np.ndarray]:
        for t in range(t0, self.num_frames if t1 is None else t1):
            yield self.read(t)

    def read_slice(self, index: int, t0: int = 0, t1: int | None = None, axis: str = "row"):
        return slice_from_frames(self, index, t0, t1, axis)


def _capture_views(root: Path) -> list[tuple[str, object]]:
    path = root / "capture.json"
    try:
        doc = json.loads(path.read_text())
        entries = doc["views"]
        out = []
        for v in entries:
            where = v.get("video", v.get("frames"))
            if where is None:
                raise KeyError(f"view {v.get('name')!r} has neither 'video' nor 'frames'")
            src = open_frames(root / where)
            src.view = v["name"]  # VideoFile and ImageSequence name the view in their errors
            out.append((str(v["name"]), src))
        return out
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
        raise RecordingError(f"{path}: cannot read the views ({e})") from None


def open_recording(recording) -> list[tuple[str, object]]:
    """The views of a recording folder, in name order.

    Returns
    -------
    list of ``(view name, FrameSource)``.

    Raises
    ------
    RecordingError
        The folder is missing, holds no views, or a view has no frames.
    """
    root = Path(recording)
    if not root.is_dir():
        raise RecordingError(f"{root}: no such folder (give the folder holding one video or "
                             "one image folder per view)")
    if (root / "capture.json").is_file():
        views = _capture_views(root)
    else:
        views = []
        for p in sorted(root.iterdir()):
            if p.name.startswith("."):
                continue
            if p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES:
                views.append((p.stem, VideoFile(p, view=p.stem)))
            elif p.is_dir():
                folder = ImageFolder(p)
                if folder.num_frames:
                    views.append((p.name, folder))
    if len(views) < 2:
        raise RecordingError(f"{root}: found {len(views)} view(s); a recording needs at least "
                             "two: one video (cam00.mp4, ...) or one folder of images per "
                             "view, or a capture.json")
    for name, src in views:
        try:
            n = src.num_frames
        except FrameReadError as e:
            raise RecordingError(f"view {name}: {e}") from None
        if n == 0:
            raise RecordingError(f"view {name}: no frames")
    return views
