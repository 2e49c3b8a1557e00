"""From a folder of per-view videos and a calibration to a capture folder: ``dynhair new-capture``.

Input:

* ``VIDEOS/`` — one video per view (``cam00.mp4``, any FFmpeg container), or one folder of
  numbered frames per view (``cam00/0000.png`` …); the name (file stem or folder) is the
  view's name.
* ``cameras.json`` — the views and their cameras, as the ``views`` list of a
  ``capture.json`` (what ``dynhair calibrate`` writes); a whole ``capture.json`` works too.
* the head: ``--head head.obj --scalp scalp.json`` (a scan, in the calibration's world
  frame at the first frame), or ``--template-head`` (the project's template placed on the
  chessboard on the face, :mod:`.head_fit`).
* optionally the chessboard (``--board 6x4 --square 0.012``) and painted hair masks
  (``--masks DIR`` holding ``<view>_<frame>.png``).

Output ``CAPTURE/``: ``capture.json``, ``views/`` (the videos or frame folders, hard-linked
where the file system allows, else copied), ``head.obj``, ``scalp.json``, ``masks/`` and,
without a chessboard, ``head_motion.json`` holding the identity for every frame (a static
head: nothing else can tell the head's motion then). With a chessboard, head coordinates are
the world at frame 0, the board's corners there are ``corners_head``, and ``dynhair run``
tracks the head from it.

Every mismatch is reported at once (:class:`NewCaptureError`): a video without a camera, a
camera without a video, different frame counts or rates, a size that is not the camera's.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..capture.camera import Camera
from ..capture.views import VIDEO_SUFFIXES

_FRAME_FILE = re.compile(r"^(\d+)\.(png|jpg|jpeg|tif|tiff|exr)$", re.IGNORECASE)


class NewCaptureError(ValueError):
    """The inputs do not make a capture; ``problems`` lists each one with its fix."""

    def __init__(self, problems: list[str]):
        self.problems = list(problems)
        super().__init__("cannot build the capture:\n" + "\n".join(f"  - {p}" for p in problems))


@dataclass(frozen=True)
class ViewInput:
    """One view's frames: ``path`` (video file or frame folder), ``frames`` (pattern relative
    to the folder, None for a video), ``num_frames``, ``size`` (W, H), ``fps`` (None for
    frame folders)."""

    name: str
    path: Path
    pattern: str | None
    num_frames: int
    size: tuple[int, int]
    fps: float | None


def read_cameras_json(path) -> dict[str, Camera]:
    """``cameras.json`` (a list of ``{"name", "camera"}``, or an object with ``"views"``) →
    ``{name: Camera}``; NewCaptureError naming the file and entry when malformed."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as e:
        raise NewCaptureError([f"{path}: not a readable JSON file ({e})"]) from None
    views = doc.get("views") if isinstance(doc, dict) else doc
    if not isinstance(views, list) or not views:
        raise NewCaptureError([f"{path}: expected a list of views [{{\"name\": ..., \"camera\": "
                               "{...}}, ...] (the views of a capture.json)"])
    cams, problems = {}, []
    for i, v in enumerate(views):
        try:
            cams[str(v["name"])] = Camera.from_dict(v["camera"])
        except (KeyError, TypeError, ValueError) as e:
            problems.append(f"{path}: views[{i}] needs a name and a camera (width, height, K, "
                            f"dist, R, t): {type(e).__name__}: {e}")
    if problems:
        raise NewCaptureError(problems)
    return cams


def _video_fps(path: Path) -> float | None:
    import av

    with av.open(str(path)) as c:
        rate = c.streams.video[0].average_rate if c.streams.video else None
    return float(rate) if rate else None


def scan_views(folder) -> tuple[dict[str, ViewInput], list[str]]:
    """The views in ``folder``: ``({name: ViewInput}, problems)``."""
    from ..capture.video import open_frames

    folder = Path(folder)
    if not folder.is_dir():
        raise NewCaptureError([f"{folder}: not a folder (give the folder holding one video, or "
                               "one folder of frames, per view)"])
    found, problems = {}, []
    for p in sorted(folder.iterdir()):
        try:
            if p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES:
                src, pattern, fps = open_frames(p), None, _video_fps(p)
            elif p.is_dir():
                numbered = [f for f in p.iterdir() if _FRAME_FILE.match(f.name)]
                if not numbered:
                    continue
                digits = {len(_FRAME_FILE.match(f.name).group(1)) for f in numbered}
                suffixes = {f.suffix for f in numbered}
                if len(digits) != 1 or len(suffixes) != 1:
                    problems.append(f"{p}: frames must be numbered with one width and one "
                                    "suffix (0000.png, 0001.png, ...)")
                    continue
                pattern = f"%0{digits.pop()}d{suffixes.pop()}"
                src, fps = open_frames(str(p / pattern)), None
            else:
                continue
            if p.stem in found:
                problems.append(f"{p}: a second input for view {p.stem!r}")
                continue
            found[p.stem] = ViewInput(p.stem, p, pattern, src.num_frames, tuple(src.size), fps)
        except (OSError, ValueError) as e:
            problems.append(f"{p}: cannot read it ({e})")
    return found, problems


def check_views(views: dict[str, ViewInput], cameras: dict[str, Camera], fps=None) -> list[str]:
    """Every mismatch between the views found and the calibration, each with its fix."""
    problems = []
    for name in sorted(set(views) - set(cameras)):
        problems.append(f"{views[name].path}: no camera {name!r} in the calibration (rename the "
                        f"file to one of {', '.join(sorted(cameras))}, or remove it)")
    for name in sorted(set(cameras) - set(views)):
        problems.append(f"camera {name!r} has no video (add {name}.mp4 or a folder {name}/ of "
                        "frames, or drop the camera from cameras.json)")
    common = sorted(set(views) & set(cameras))
    for name in common:
        v, c = views[name], cameras[name]
        if v.size != (c.width, c.height):
            problems.append(f"{v.path}: frames are {v.size[0]}×{v.size[1]} but camera {name!r} "
                            f"was calibrated at {c.width}×{c.height} (record and calibrate at "
                            "one size)")
    counts = {views[n].num_frames for n in common}
    if len(counts) > 1:
        problems.append("views have different frame counts (" + ", ".join(
            f"{n}: {views[n].num_frames}" for n in common) + "): trim them to the same "
            "synchronised frames")
    rates = {round(views[n].fps, 3) for n in common if views[n].fps}
    if fps is None and len(rates) > 1:
        problems.append("videos have different frame rates (" + ", ".join(
            f"{n}: {views[n].fps:g}" for n in common if views[n].fps) + "): record at one "
            "rate, or give --fps")
    if fps is None and not rates and common:
        problems.append("frame folders carry no frame rate: give --fps")
    return problems


def _link(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    if src.is_dir():
        dst.mkdir(exist_ok=True)
        for f in sorted(src.iterdir()):
            if _FRAME_FILE.match(f.name):
                _link(f, dst / f.name)
        return
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def _painted_masks(folder, names) -> tuple[dict, list[str]]:
    masks, problems = {}, []
    for p in sorted(Path(folder).glob("*.png")):
        m = re.match(r"^(.+)_(\d+)$", p.stem)
        if not m or m.group(1) not in names:
            problems.append(f"{p}: name painted masks <view>_<frame>.png with a view of the "
                            f"calibration ({', '.join(sorted(names))})")
            continue
        masks.setdefault(m.group(1), {})[int(m.group(2))] = p
    return masks, problems


def hair_masks_from_painted(images: list, training: list) -> list:
    """Hair masks (H, W) bool of ``images`` (V (H, W, 3) uint8 RGB) from the GMM classifier
    of :mod:`dynhair.preprocess.background` trained on ``training``, a list of painted
    ``(image, mask)`` pairs."""
    from dynhair.preprocess.background import segment_hair, train_hair_classifier

    clf = train_hair_classifier([im for im, _ in training], [m for _, m in training])
    return [segment_hair(img, clf) for img in images]


def new_capture(videos, cameras_json, out, *, head=None, scalp=None, template_head=False,
                board=None, masks=None, fps=None, overwrite=False, fit_report=None) -> Path:
    """Build a capture folder (module docstring) and return its path.

    Parameters
    ----------
    videos : folder of per-view videos or frame folders.
    cameras_json : the calibration (``dynhair calibrate``'s output).
    out : the capture folder to write (must not exist unless ``overwrite``).
    head, scalp : a head mesh and its scalp vertices, world metres at frame 0; or
    template_head : True to place the template on the chessboard (needs ``board``).
    board : ``{"inner_corners": [cols, rows], "square": metres}`` of the face-mounted board.
    masks : folder of painted hair masks ``<view>_<frame>.png`` (1–3 are enough).
    fps : frame rate, overriding the videos' (needed for frame folders).
    fit_report : optional ``callable(str)`` told how the template was placed and how well
        it fits (:func:`~.hull_fit.head_fit_line`).
    """
    from ..capture.format import read_mask, write_capture_json
    from ..capture.head import (
        read_obj,
        read_scalp_json,
        write_head_motion_json,
        write_obj,
        write_scalp_json,
    )
    from ..capture.load import load_capture
    from ..capture.video import open_frames

    out = Path(out)
    cameras = read_cameras_json(cameras_json)
    views, problems = scan_views(videos)
    problems += check_views(views, cameras, fps)
    if template_head == (head is not None):
        problems.append("give either --head head.obj --scalp scalp.json or --template-head")
    if head is not None and scalp is None:
        problems.append("--head needs --scalp scalp.json (the scalp's vertex indices)")
    if template_head and board is None:
        problems.append("--template-head is placed on the chessboard on the face: give --board "
                        "COLSxROWS --square METRES")
    painted, mask_problems = _painted_masks(masks, set(cameras)) if masks else ({}, [])
    problems += mask_problems
    if out.exists() and not overwrite:
        problems.append(f"{out} exists: choose another folder or pass --overwrite")
    if problems:
        raise NewCaptureError(problems)
    names = sorted(views)
    num_frames = views[names[0]].num_frames
    rate = float(fps) if fps else next(v.fps for v in views.values() if v.fps)
    cams = [cameras[n] for n in names]
    sources = {n: open_frames(views[n].path if views[n].pattern is None
                              else str(views[n].path / views[n].pattern)) for n in names}
    first = {n: sources[n].read(0) for n in names}

    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    entries = []
    for n in names:
        v = views[n]
        if v.pattern is None:
            dst = out / "views" / f"{n}{v.path.suffix.lower()}"
            entries.append({"name": n, "camera": cameras[n], "video": dst})
        else:
            dst = out / "views" / n
            entries.append({"name": n, "camera": cameras[n], "frames": dst / v.pattern})
        _link(v.path, dst)
    mask_files = {}
    for view, frames in painted.items():
        for f, p in frames.items():
            _link(p, out / "masks" / p.name)
            mask_files.setdefault(view, {})[f] = f"masks/{p.name}"

    chessboard = board_corners = parting = None
    if template_head:
        from .head_fit import fit_template_head

        hair = None
        if painted:
            training = [(sources[v].read(f), read_mask(p)) for v, frames in painted.items()
                        for f, p in frames.items()]
            hair = hair_masks_from_painted([first[n] for n in names], training)
        fit = fit_template_head(cams, [first[n] for n in names], hair, board)
        board_corners = fit.board_corners
        vertices, faces, scalp_idx = fit.head.vertices, fit.head.faces, fit.head.scalp_vertices
        parting = fit.head.parting_line
    else:
        try:
            vertices, faces = read_obj(head)
            scalp_idx = read_scalp_json(scalp)
        except (OSError, ValueError) as e:
            raise NewCaptureError([f"{head} / {scalp}: {e}"]) from None
    write_obj(out / "head.obj", vertices, faces)
    write_scalp_json(out / "scalp.json", scalp_idx)
    head_motion = None
    if board is not None:
        if board_corners is None:
            from .head_fit import board_corners_world

            board_corners = board_corners_world(cams, [first[n] for n in names], board)
        chessboard = {"inner_corners": list(board["inner_corners"]),
                      "square": float(board["square"]), "corners_head": board_corners}
    else:
        eye = np.broadcast_to(np.eye(3), (num_frames, 3, 3))
        head_motion = write_head_motion_json(out / "head_motion.json", eye,
                                             np.zeros((num_frames, 3)))
    write_capture_json(out, fps=rate, num_frames=num_frames, views=entries,
                       head={"mesh": "head.obj", "scalp_vertices": "scalp.json",
                             "parting_line": parting},
                       head_motion=head_motion, chessboard=chessboard, masks=mask_files or None)
    cap = load_capture(out)  # the folder must be one dynhair accepts
    if template_head and fit_report is not None:
        from .hull_fit import head_fit_line

        line = head_fit_line(cap)
        fit_report(f"template head placed by the chessboard ({fit.board_views} views)"
                   + (f"; {line}" if line else ""))
    return out
