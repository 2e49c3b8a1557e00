"""Load a capture folder: validate it (every problem at once), then build the :class:`Capture`.

Above :mod:`.format` (what a capture is) and :mod:`.validate` (the checks, which build its
parts), so that the format does not import its own validation.
"""

from __future__ import annotations

from pathlib import Path

from .format import Capture
from .validate import CaptureError, inspect_capture

__all__ = ["load_capture"]


def load_capture(path, check_frames: str = "first", progress=None) -> Capture:
    """Validate and load a capture folder (or its ``capture.json``).

    Parameters
    ----------
    path : capture folder or its ``capture.json``.
    check_frames : ``"first"`` decodes the first and last frame of each view; ``"all"`` also
        reads the header of every frame (size, readable, not truncated).
    progress : optional ``progress(done, total)`` callback, called as frames are checked (see
        :func:`~dynhair.capture.validate.inspect_capture`).

    Returns
    -------
    Capture

    Raises
    ------
    CaptureError
        (a ``ValueError``) listing every problem found, each with file and fix.
    """
    problems, parts = inspect_capture(path, check_frames, progress)
    if problems:
        raise CaptureError(problems, parts.get("root", Path(path)))
    return Capture(**parts)
