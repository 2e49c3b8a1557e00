"""Readers of a capture's per-view ground truth beyond the strands: visibility and hair masks.

Synthetic captures (``dynhair synth``) carry, next to ``gt/strands.npz``::

    gt/visibility/<view>.npz   bits: packed (T, N*K) uint8 visibility; shape: [T, N, K]
    gt/masks/<view>/%04d.png   hair coverage, 8-bit (255 = pixel fully covered by hair)

This is the one place that knows those names: the evaluation, the report and the tests
read them through :func:`read_gt_visibility` and :func:`read_gt_mask`.

Examples
--------
>>> import tempfile, pathlib, numpy as np
>>> root = pathlib.Path(tempfile.mkdtemp())
>>> (root / "gt" / "visibility").mkdir(parents=True)
>>> vis = np.zeros((2, 3, 4), bool); vis[1, 2] = True
>>> np.savez(root / "gt" / "visibility" / "cam00.npz", shape=vis.shape,
...          bits=np.packbits(vis.reshape(2, -1), axis=1))
>>> has_gt_visibility(root), read_gt_visibility(root, "cam00", [1])[0, 2].tolist()
(True, [True, True, True, True])
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

__all__ = ["gt_mask_path", "has_gt_masks", "has_gt_visibility", "read_gt_mask",
           "read_gt_visibility"]


def _root(capture) -> Path:
    """A capture folder from a path or a :class:`~dynhair.capture.format.Capture`."""
    if isinstance(capture, (str, os.PathLike)):
        return Path(capture)
    return Path(capture.root)


def has_gt_visibility(capture) -> bool:
    """Whether the capture (folder or Capture) has per-point GT visibility."""
    return (_root(capture) / "gt" / "visibility").is_dir()


def has_gt_masks(capture, view: str | None = None) -> bool:
    """Whether the capture has GT hair-coverage masks (of ``view``, or of any view)."""
    d = _root(capture) / "gt" / "masks"
    return (d / view).is_dir() if view is not None else d.is_dir()


def read_gt_visibility(capture, view: str, frames=None) -> np.ndarray:
    """GT visibility of every strand point in ``view``.

    True where the point is in the image, in front of the camera and not hidden by the
    head or by nearer hair (:func:`dynhair.geometry.visibility.project_visible` over the
    renderer's depth).

    Parameters
    ----------
    capture : capture folder (path) or Capture.
    view : view name.
    frames : None (every frame) or F frame numbers (only those are unpacked).

    Returns
    -------
    (T, N, K) or (F, N, K) bool.

    Raises
    ------
    FileNotFoundError
        When the capture has no ``gt/visibility/<view>.npz``.
    """
    path = _root(capture) / "gt" / "visibility" / f"{view}.npz"
    if not path.exists():
        raise FileNotFoundError(f"{path}: no visibility ground truth (only synthetic captures "
                                "made by `dynhair synth` have it)")
    with np.load(path) as z:
        t, n, k = (int(x) for x in z["shape"])
        bits = z["bits"] if frames is None else z["bits"][[int(f) for f in frames]]
    return np.unpackbits(bits, axis=1, count=n * k).astype(bool).reshape(len(bits), n, k)


def gt_mask_path(capture, view: str, frame: int) -> Path:
    """Path of the GT hair-coverage mask of ``view`` at ``frame`` (it may not exist)."""
    return _root(capture) / "gt" / "masks" / view / f"{int(frame):04d}.png"


def read_gt_mask(capture, view: str, frame: int) -> np.ndarray | None:
    """GT hair coverage of ``view`` at ``frame``: (H, W) uint8 (255 = fully hair), or None
    when the capture has no such mask."""
    path = gt_mask_path(capture, view, frame)
    if not path.exists():
        return None
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise OSError(f"{path}: not a readable 8-bit image; regenerate the capture "
                      "(`dynhair synth`)")
    return img
