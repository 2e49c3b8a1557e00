"""Check a capture folder and report every problem at once.

:func:`validate_capture` returns a list of :class:`Problem` (file, what is wrong, how to
fix it); :func:`~dynhair.capture.load.load_capture` raises :class:`CaptureError` with
all of them. Checked: ``capture.json`` syntax (line and column) and ``format``; fps and
frame count; every view's camera (K shape, positive focal lengths, principal point in the
image, finite orthonormal right-handed R, finite t, at most 5 distortion terms), its frames
(all files of an image sequence exist; a video opens, decodes its first and last frame),
the same frame count in every view and in ``frames``, the image size against the camera
(first and last frame only, so a 1200-frame view costs two reads; with
``check_frames="all"`` the header of every frame: size, a real image, not truncated —
what ``dynhair info`` and ``dynhair run`` do); the head mesh, scalp
indices in range, parting line; head motion (one finite rigid transform per frame);
chessboard; masks (view and frame exist, file readable, size); ground truth (shape
``(T, N, K, 3)`` read from the file header, T matching).

Examples
--------
>>> import tempfile, pathlib
>>> from dynhair.capture.testing import make_tiny_capture
>>> root = make_tiny_capture(pathlib.Path(tempfile.mkdtemp()), views=2, frames=3)
>>> validate_capture(root)
[]
>>> (root / "head.obj").unlink()
>>> [p.file for p in validate_capture(root)]
['head.obj']
"""


from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from .camera import Camera
from .checks import CaptureError, Problem, Report, json_file, strip_path
from .format import FORMAT, View
from .video import VideoFile
from .views import FrameReadError, ImageSequence, count_sequence_frames, read_frame_header

__all__ = ["CaptureError", "Problem", "inspect_capture", "validate_capture"]

_SHOWN = 5  # bad frames listed one by one per view and kind; the rest in one line
_KNOWN_KEYS = {"format", "fps", "units", "frames", "views", "head", "head_motion",
               "chessboard", "masks", "ground_truth", "colmap"}


def validate_capture(path, check_frames: str = "first", progress=None) -> list[Problem]:
    """All problems of the capture at ``path`` (folder or its ``capture.json``); ``[]`` if none.

    ``check_frames="all"`` reads every frame's header too (see :func:`inspect_capture`).
    """
    return inspect_capture(path, check_frames, progress)[0]



class _Inspector(Report):
    """Report plus the checks of views (sources, frame counts, image sizes)."""

    def view_source(self, v: dict, where: str):
        """(source, frame count, what to name in problems) or (None, None, None)."""
        has_frames, has_video = "frames" in v, "video" in v
        if has_frames == has_video:
            self.json_add(f"{where} needs exactly one of \"frames\" (image pattern) or "
                          "\"video\" (file)", 'add "frames": "views/NAME/%04d.png" or '
                          '"video": "views/NAME.mp4"')
            return None, None, None
        if has_frames:
            pattern = v["frames"]
            try:
                if not isinstance(pattern, str):
                    raise TypeError("not a string")
                pattern % 0
                ok = "%" in pattern and (pattern % 0) != (pattern % 1)
            except (TypeError, ValueError):
                ok = False
            if not ok:
                self.json_add(f"{where}.frames = {pattern!r} is not a printf pattern with one "
                              "integer field", 'write e.g. "views/cam00/%04d.png"')
                return None, None, None
            full = str(self.root / pattern)
            return ImageSequence(full, count_sequence_frames(full)), None, pattern
        video = v["video"]
        if not isinstance(video, str):
            self.json_add(f"{where}.video must be a path string", "give the video's path")
            return None, None, None
        path = self.root / video
        if not path.is_file():
            self.add(video, "video file is missing", "copy the video there or fix the path "
                     f"in {where}.video")
            return None, None, None
        src = VideoFile(path, view=v.get("name") if isinstance(v.get("name"), str) else None)
        try:
            n = src.num_frames  # exact (packet index); the index is kept for later reads
        except FrameReadError as e:
            self.add(video, f"unreadable video: {strip_path(e, path)}",
                     "re-encode it (e.g. ffmpeg -i IN -c:v libx264 -crf 12 OUT.mp4) or "
                     "export an image sequence")
            return None, None, None
        return src, n, video

    def check_frames(self, name: str, src, label: str, T: int) -> None:
        """Missing or extra frames against the frame count T."""
        if isinstance(src, ImageSequence):
            n = src.num_frames
            if n < T:
                missing = [t for t in range(n, T) if not Path(src.pattern % t).exists()]
                shown = ", ".join(self.rel(src.pattern % t) for t in missing[:3])
                more = f" and {len(missing) - 3} more" if len(missing) > 3 else ""
                self.add(self.rel(src.pattern % missing[0]),
                         f"view {name}: {len(missing)} of {T} frames missing ({shown}{more})",
                         f"render or copy the missing frames, or set frames to {n} if the "
                         "view is only that long")
            elif Path(src.pattern % T).exists():
                extra = count_sequence_frames(src.pattern) - T
                self.add(label, f"view {name} has {T + extra} frames, capture.json says "
                         f"frames: {T}", f"set frames to {T + extra} or remove the extra "
                         "frames (all views must have the same number)")
        elif src.num_frames != T:
            self.add(label, f"view {name} has {src.num_frames} frames, capture.json says "
                     f"frames: {T}", "trim the videos to the same synchronised range and set "
                     "frames to that length")

    def check_headers(self, name: str, src: ImageSequence, cam: Camera | None,
                      progress: Callable[[int], None] | None = None) -> bool:
        """Read the header of every frame (:func:`read_frame_header`: size, and that the file
        is a whole image); one problem per bad frame, the first few of each kind."""
        n = src.num_frames
        unreadable: list[tuple[int, str]] = []
        sizes: list[tuple[int, int, int]] = []
        for t in range(n):
            path = src.frame_path(t)
            try:
                h = read_frame_header(path)
            except FrameReadError as e:
                unreadable.append((t, strip_path(e, path)))
            else:
                if cam is not None and (h.width, h.height) != (cam.width, cam.height):
                    sizes.append((t, h.width, h.height))
            if progress is not None and (t % 32 == 31 or t == n - 1):
                progress(t % 32 + 1)
        for t, why in unreadable[:_SHOWN]:
            self.add(self.rel(src.frame_path(t)), f"view {name}, frame {t} cannot be read: {why}",
                     "re-export the frame; the file is corrupt, truncated or not an image")
        self._more(name, [t for t, _ in unreadable], "cannot be read", "re-export them")
        if cam is not None and sizes:
            w, h = cam.width, cam.height
            if len(sizes) == n:
                fix = ("fix width/height (and scale K with Camera.scaled if the images were "
                       "resized)")
            else:
                fix = f"re-render the frame at {w}x{h}; every frame of a view has the camera's size"
            for t, fw, fh in sizes[:_SHOWN]:
                self.add(self.rel(src.frame_path(t)), f"view {name}, frame {t} is {fw}x{fh} but "
                         f"the camera says {w}x{h}", fix)
            self._more(name, [t for t, _, _ in sizes], f"are not {w}x{h}", fix)
        return not unreadable and not sizes

    def _more(self, name: str, frames: list[int], what: str, fix: str) -> None:
        if len(frames) > _SHOWN:
            rest = frames[_SHOWN:]
            shown = ", ".join(map(str, rest[:10])) + (", …" if len(rest) > 10 else "")
            self.add(f"view {name}", f"{len(rest)} more frames {what} (frames {shown})", fix)

    def check_images(self, name: str, src, cam: Camera | None, label: str,
                     check_frames: str = "first",
                     progress: Callable[[int], None] | None = None) -> bool:
        """Decode the first and last frame and compare their size with the camera; with
        ``check_frames="all"`` read every frame's header first (image sequences; a video's
        stream size and exact frame count are checked either way)."""
        n = src.num_frames
        if n == 0:
            return False
        if check_frames == "all" and isinstance(src, ImageSequence):
            if not self.check_headers(name, src, cam, progress):
                return False
        for t in sorted({0, n - 1}):
            try:
                img = src.read(t)
            except FrameReadError as e:
                file = self.rel(src.frame_path(t)) if isinstance(src, ImageSequence) else label
                self.add(file, f"view {name}, frame {t} cannot be read: "
                         f"{strip_path(e, getattr(src, 'path', None))}",
                         "re-export the frame (the file is corrupt or not an image)")
                return False
            if cam is not None and (img.shape[1], img.shape[0]) != (cam.width, cam.height):
                file = self.rel(src.frame_path(t)) if isinstance(src, ImageSequence) else label
                self.add(file, f"view {name}, frame {t} is {img.shape[1]}x{img.shape[0]} but "
                         f"the camera says {cam.width}x{cam.height}",
                         "fix width/height (and scale K with Camera.scaled if the images were "
                         "resized)")
                return False
        return True

    # ---------------------------------------------------------------------- head

def inspect_capture(path, check_frames: str = "first",
                    progress: Callable[[int, int], None] | None = None
                    ) -> tuple[list[Problem], dict]:
    """Validate and parse: ``(problems, fields of Capture)``; fields are partial on problems.

    Parameters
    ----------
    path : the capture folder or its ``capture.json``.
    check_frames : ``"first"`` decodes the first and last frame of every view (two reads
        per view); ``"all"`` also reads the header of every frame of an image sequence
        (size, readable, not truncated: a few hundred bytes per file, no decoding).
    progress : callable ``(done, total)``, optional, called as frame headers are checked.
    """
    from .colmap import ColmapError, read_colmap_cameras

    if check_frames not in ("all", "first"):
        raise ValueError(f"check_frames = {check_frames!r}: use 'all' or 'first'")

    ins = _Inspector(path)
    parts: dict = {"root": ins.root}
    if not ins.json_path.is_file():
        ins.add("capture.json", f"no capture.json in {ins.root}",
                "point to the capture folder (the one holding capture.json)")
        return ins.problems, parts
    doc = json_file(ins, ins.json_path, "capture")
    if doc is None:
        return ins.problems, parts
    if not isinstance(doc, dict):
        ins.json_add("the top level must be an object", "see the capture format in the README")
        return ins.problems, parts

    if doc.get("format") != FORMAT:
        ins.json_add(f"format is {doc.get('format')!r}, expected {FORMAT!r}",
                     f'set "format": "{FORMAT}" (after converting the folder to this format)')
    fps = doc.get("fps")
    if not isinstance(fps, (int, float)) or isinstance(fps, bool) or not np.isfinite(fps) or fps <= 0:
        ins.json_add(f"fps = {fps!r} must be a positive number", 'set "fps": 120 (frames per second)')
        fps = None
    if doc.get("units", "m") != "m":
        ins.json_add(f"units = {doc['units']!r}; only metres are supported",
                     'convert the calibration, mesh and points to metres and set "units": "m"')
    T = doc.get("frames")
    if T is not None and (not isinstance(T, int) or isinstance(T, bool) or T < 1):
        ins.json_add(f"frames = {T!r} must be a positive integer", "set the number of frames")
        T = None
    declared = T

    colmap_cams: dict[str, Camera] | None = None
    if doc.get("colmap") is not None:
        cdir = ins.root / str(doc["colmap"])
        try:
            colmap_cams = read_colmap_cameras(cdir)
            parts["colmap"] = cdir
        except ColmapError as e:
            ins.add(ins.rel(cdir), strip_path(e, None).replace(str(ins.root) + "/", ""),
                    "fix the COLMAP text model (cameras.txt, images.txt)")

    views_doc = doc.get("views")
    views_info = []  # (name, camera, source, count, label)
    if not isinstance(views_doc, list) or not views_doc:
        ins.json_add("views must be a non-empty list", "add one entry per camera")
        views_doc = []
    names = set()
    cams: dict[str, Camera | None] = {}  # every named view, even one whose frames failed
    for i, v in enumerate(views_doc):
        where = f"views[{i}]"
        if not isinstance(v, dict):
            ins.json_add(f"{where} must be an object", 'give {"name", "camera", "frames"}')
            continue
        name = v.get("name")
        if not isinstance(name, str) or not name or "/" in name or name in names:
            ins.json_add(f"{where}.name = {name!r} must be a unique non-empty name without '/'",
                         "name the view, e.g. cam00")
            name = f"#{i}"
        names.add(name)
        where = f"views[{i}] ({name})"
        if v.get("camera") is not None:
            cam = ins.camera(v["camera"], f"{where}.camera")
        elif colmap_cams is not None:
            cam = colmap_cams.get(name)
            if cam is None:
                ins.add(ins.rel(ins.root / str(doc["colmap"])) + "/images.txt",
                        f"no COLMAP image has the stem {name!r} (images: "
                        f"{', '.join(sorted(colmap_cams)[:6])})",
                        "name the view like its COLMAP image or give its camera in capture.json")
        else:
            cam = None
            ins.json_add(f"{where} has no camera", 'add "camera": {...} or a top-level "colmap" '
                         "folder whose image names match the view names")
        cams[name] = cam
        src, n, label = ins.view_source(v, where)
        if src is not None:
            views_info.append((name, cam, src, src.num_frames if n is None else n, label))

    # frame counts: against "frames" when given, else all views must agree
    counts = {name: n for name, _, _, n, _ in views_info}
    if declared is None and counts:
        distinct = sorted(set(counts.values()))
        if len(distinct) > 1:
            ins.json_add("views have different frame counts: "
                         + ", ".join(f"{k} {c}" for k, c in counts.items()),
                         'trim them to the same synchronised range and set "frames"')
        T = distinct[-1] if len(distinct) == 1 else None
        if T == 0:
            T = None
    good_views = []
    total = sum(n for _, _, src, n, _ in views_info if isinstance(src, ImageSequence)) \
        if check_frames == "all" else 0
    done = [0]

    def advance(k: int) -> None:
        done[0] += k
        if progress is not None:
            progress(done[0], total)

    for name, cam, src, n, label in views_info:
        if T is not None:
            before = len(ins.problems)
            ins.check_frames(name, src, label, T)
            if len(ins.problems) > before:
                continue
        elif n == 0:
            ins.add(label, f"view {name} has no frames", "export frames 0, 1, ... there")
            continue
        if ins.check_images(name, src, cam, label, check_frames, advance) and cam is not None:
            good_views.append(View(name, cam, ImageSequence(
                src.pattern, T, size=(cam.width, cam.height), view=name)
                if isinstance(src, ImageSequence) else src))

    head = ins.head(doc.get("head"))
    motion = ins.head_motion(doc["head_motion"], T) if doc.get("head_motion") is not None else None
    board = ins.chessboard(doc["chessboard"]) if doc.get("chessboard") is not None else None
    masks = ins.masks(doc["masks"], cams, T) if doc.get("masks") is not None else {}
    gt = ins.ground_truth(doc["ground_truth"], T) if doc.get("ground_truth") is not None else None

    parts.update(fps=float(fps) if fps is not None else None, num_frames=T, views=good_views,
                 head=head, head_motion=motion, chessboard=board, masks=masks, ground_truth=gt,
                 extra={k: v for k, v in doc.items() if k not in _KNOWN_KEYS})
    return ins.problems, parts
