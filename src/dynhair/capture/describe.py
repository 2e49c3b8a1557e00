"""A human-readable summary of a capture, for ``dynhair info CAPTURE``.

Examples
--------
>>> import tempfile, pathlib
>>> from dynhair.capture.testing import make_tiny_capture
>>> root = make_tiny_capture(pathlib.Path(tempfile.mkdtemp()), views=2, frames=3, masks=False)
>>> text = describe_capture(root)
>>> "2 views" in text and "64×48" in text and "painted masks" in text
True
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np

from .format import Capture, ground_truth_header
from .load import load_capture
from .video import VideoFile
from .views import ImageSequence


def _kind(source) -> str:
    if isinstance(source, VideoFile):
        return f"{source.path.suffix.lstrip('.').upper()} video"
    if isinstance(source, ImageSequence):
        return f"{Path(source.pattern).suffix.lstrip('.').upper()} sequence"
    return type(source).__name__


def _rel(cap: Capture, p) -> str:
    try:
        return Path(p).relative_to(cap.root).as_posix()
    except ValueError:
        return str(p)


def describe_capture(capture_or_path, check_frames: str = "first", progress=None) -> str:
    """Summarise views, frames, resolution, fps, duration, distortion, head, and what is
    missing with its consequence for the pipeline. Loads (and validates) a path first,
    with ``check_frames`` and ``progress`` as :func:`~dynhair.capture.load_capture`."""
    cap = capture_or_path if isinstance(capture_or_path, Capture) \
        else load_capture(capture_or_path, check_frames, progress)
    views = cap.views
    lines = [f"capture {cap.root}  (dynhair-capture/1)"]

    def row(label: str, text: str) -> None:
        lines.append(f"  {label:<13}{text}")

    names = [v.name for v in views]
    shown = ", ".join(names) if len(names) <= 8 else f"{names[0]} … {names[-1]}"
    kinds = Counter(_kind(v.source) for v in views)
    row("views", f"{len(views)} views ({shown}); "
        + ", ".join(f"{n} {k}{'s' if n > 1 else ''}" for k, n in kinds.items()))
    row("frames", f"{cap.num_frames} frames at {cap.fps:g} fps = {cap.duration:.3g} s")
    sizes = Counter((v.camera.width, v.camera.height) for v in views)
    row("resolution", "; ".join(f"{w}×{h}" + (f" ({n} views)" if len(sizes) > 1 else "")
                                for (w, h), n in sizes.items()))
    distorted = [v.name for v in views if v.camera.has_distortion]
    row("distortion", "yes: " + ", ".join(distorted) if distorted else "no (ideal pinhole)")
    centres = np.array([v.camera.center for v in views])
    head_centre = cap.head.vertices.mean(0)
    d = np.linalg.norm(centres - head_centre, axis=1)
    row("cameras", f"{d.min():.3g}–{d.max():.3g} m from the head's centre")

    head = cap.head
    ext = np.ptp(head.vertices, axis=0)
    row("head mesh", f"{len(head.vertices)} vertices, {len(head.faces)} triangles, "
        f"{ext[0]:.3g} × {ext[1]:.3g} × {ext[2]:.3g} m")
    row("scalp", f"{len(head.scalp_vertices)} vertices "
        f"({100 * len(head.scalp_vertices) / len(head.vertices):.0f}% of the mesh)")
    row("parting line", f"{len(head.parting_line)} points" if len(head.parting_line) else "none")
    missing = []
    if cap.head_motion is not None:
        m = cap.head_motion
        cos = np.clip((np.trace(m.R, axis1=1, axis2=2) - 1) / 2, -1, 1)
        row("head motion", f"given, {m.num_frames} frames, up to "
            f"{np.degrees(np.arccos(cos)).max():.3g}° and "
            f"{1000 * np.linalg.norm(m.t - m.t[0], axis=1).max():.3g} mm from frame 0")
    elif cap.chessboard is not None:
        row("head motion", "not given")
        missing.append("no head_motion → head motion will be tracked from the chessboard")
    else:
        row("head motion", "not given")
        missing.append("no head_motion and no chessboard → the head is assumed static")
    if cap.chessboard is not None:
        c, r = cap.chessboard["inner_corners"]
        row("chessboard", f"{c}×{r} inner corners, {1000 * cap.chessboard['square']:.3g} mm squares")
    elif cap.head_motion is not None:
        row("chessboard", "none (head motion is given)")
    n_masks = sum(len(m) for m in cap.masks.values())
    if n_masks:
        row("masks", f"{n_masks} painted: " + ", ".join(
            f"{v} frame {t}" for v, frames in cap.masks.items() for t in sorted(frames)))
    else:
        row("masks", "none")
        missing.append("no painted masks → GMM hair segmentation needs 1–3 painted hair masks "
                       '("masks": {"cam00": {"0": "masks/cam00_0000.png"}})')
    if cap.ground_truth is not None:
        shape, dtype = ground_truth_header(cap.ground_truth)
        row("ground truth", f"{_rel(cap, cap.ground_truth)}: {shape[1]} strands × {shape[2]} "
            f"points × {shape[0]} frames ({dtype})")
    else:
        row("ground truth", "none")
        missing.append("no ground truth → no evaluation against ground truth")
    if cap.colmap is not None:
        row("calibration", f"COLMAP text model {_rel(cap, cap.colmap)}")
    if cap.extra:
        row("other keys", ", ".join(sorted(cap.extra)) + " (not part of the format: typos?)")
    if missing:
        lines.append("  missing:")
        lines.extend(f"    - {m}" for m in missing)
    return "\n".join(lines)
