"""The light index of a capture that the pipeline lists items from: view names, frame count.

It reads ``capture.json`` only (no validation of the files it names), so that a run can
list its items and fingerprint the capture before, or without, loading every view. It is
part of the capture package (the one place that knows the format); the pipeline imports it.

Examples
--------
>>> import tempfile, pathlib
>>> from dynhair.capture.testing import make_tiny_capture
>>> idx = read_capture_index(make_tiny_capture(pathlib.Path(tempfile.mkdtemp()), views=2, frames=3))
>>> idx.views, idx.frames
(('cam00', 'cam01'), 3)
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

__all__ = ["CaptureIndex", "capture_json_path", "read_capture_index"]


@dataclass(frozen=True)
class CaptureIndex:
    """What the runner needs from a capture to list items.

    Attributes
    ----------
    root : Path
        Capture folder (absolute).
    views : tuple of str
        View names, in ``capture.json`` order.
    frames : int
        Number of frames T.
    """

    root: Path
    views: tuple[str, ...]
    frames: int


def capture_json_path(capture_path: str | os.PathLike) -> Path:
    """The ``capture.json`` of a capture folder (or the file itself), absolute."""
    path = Path(capture_path).expanduser().resolve()
    return path if path.is_file() else path / "capture.json"


def read_capture_index(capture_path: str | os.PathLike) -> CaptureIndex:
    """Read view names and frame count from ``capture.json`` (no full validation).

    Parameters
    ----------
    capture_path : path
        Capture folder, or its ``capture.json``.

    Raises
    ------
    ValueError
        If ``capture.json`` is missing, not JSON, or lacks ``frames`` / ``views[].name``.
    """
    cj = capture_json_path(capture_path)
    if not cj.is_file():
        raise ValueError(f"{cj}: no capture.json here; point at a dynhair-capture/1 folder")
    try:
        doc = json.loads(cj.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{cj}: not readable JSON ({exc})") from exc
    problems = []
    frames = doc.get("frames") if isinstance(doc, dict) else None
    if not isinstance(frames, int) or isinstance(frames, bool) or frames < 1:
        problems.append("'frames' must be a positive integer (the number of frames)")
    views = doc.get("views") if isinstance(doc, dict) else None
    names: list[str] = []
    if not isinstance(views, list) or not views:
        problems.append("'views' must be a non-empty list of {'name': ..., ...}")
    else:
        for i, v in enumerate(views):
            name = v.get("name") if isinstance(v, dict) else None
            if not isinstance(name, str) or not name or "/" in name or name.startswith("."):
                problems.append(f"views[{i}].name must be a plain non-empty name (it names folders)")
            else:
                names.append(name)
        if len(set(names)) != len(names):
            problems.append("view names must be unique")
    if problems:
        raise ValueError(f"{cj}:\n  - " + "\n  - ".join(problems))
    return CaptureIndex(root=cj.parent, views=tuple(names), frames=frames)
