"""Motion-path slices (§4.1): one image line followed over time.

A *horizontal* slice is row ``y`` of frames ``t0..t1-1``: an image ``(T, W[, C])`` with time
``t`` down the rows and ``x`` across the columns (the paper's Fig. 5b). A *vertical* slice
is column ``x``: ``(T, H[, C])`` with ``y`` across. A strand crossing the line leaves a
trajectory on the slice; its slope is the strand's motion along the line, in pixels per
frame. :func:`line_slice` samples any straight line (bilinear), for strands that run
nearly parallel to rows and columns.

Getting many slices of a view without decoding the whole video into memory is
:mod:`dynhair.capture.slices`'s job (``iter_row_slices``, ``iter_col_slices``,
``SliceVolume``); the functions here cut slices from arrays already in memory.

Examples
--------
>>> import numpy as np
>>> frames = np.arange(2 * 3 * 4, dtype=np.uint8).reshape(2, 3, 4)   # (T, H, W) grey
>>> row_slice(frames, 1).tolist()
[[4, 5, 6, 7], [16, 17, 18, 19]]
>>> col_slice(frames, 0).shape
(2, 3)
>>> line_slice(frames, (0, 1), (3, 1)).tolist() == row_slice(frames, 1).astype(np.float32).tolist()
True
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["DIRECTIONS", "col_slice", "line_slice", "row_slice", "slice_to_float", "slice_axis"]

DIRECTIONS = ("horizontal", "vertical")


def slice_axis(direction: str) -> str:
    """``"horizontal"`` → ``"row"``, ``"vertical"`` → ``"col"`` (the capture's slice axis names)."""
    if direction == "horizontal":
        return "row"
    if direction == "vertical":
        return "col"
    raise ValueError(f'slice direction must be "horizontal" or "vertical", got {direction!r}')


def _check_frames(frames) -> np.ndarray:
    a = np.asarray(frames)
    if a.ndim not in (3, 4) or (a.ndim == 4 and a.shape[3] not in (1, 3)):
        raise ValueError(f"frames must be (T, H, W) grey or (T, H, W, 3) colour, got shape {a.shape}")
    return a


def row_slice(frames, y: int) -> np.ndarray:
    """Row ``y`` of every frame.

    Parameters
    ----------
    frames : (T, H, W) or (T, H, W, C) array, any dtype.
    y : int, row index in [0, H).

    Returns
    -------
    (T, W) or (T, W, C) array (a copy), same dtype: ``out[t, x] == frames[t, y, x]``.
    """
    a = _check_frames(frames)
    if not 0 <= y < a.shape[1]:
        raise IndexError(f"row {y} outside [0, {a.shape[1]})")
    return a[:, y].copy()


def col_slice(frames, x: int) -> np.ndarray:
    """Column ``x`` of every frame: (T, H) or (T, H, C), ``out[t, y] == frames[t, y, x]``."""
    a = _check_frames(frames)
    if not 0 <= x < a.shape[2]:
        raise IndexError(f"column {x} outside [0, {a.shape[2]})")
    return a[:, :, x].copy()


def line_slice(frames, start, end, num: int | None = None) -> np.ndarray:
    """Slice along an arbitrary straight line, bilinear, borders replicated.

    Parameters
    ----------
    frames : (T, H, W) or (T, H, W, C) array.
    start, end : (x, y) image coordinates in pixels of the line's end points (inclusive).
    num : int or None, samples along the line; default ``round(length) + 1`` (1 px spacing).

    Returns
    -------
    (T, num) or (T, num, C) float32: ``out[t, i]`` is frame ``t`` at
    ``start + i / (num - 1) * (end - start)``.
    """
    a = _check_frames(frames)
    p0 = np.asarray(start, np.float64).reshape(2)
    p1 = np.asarray(end, np.float64).reshape(2)
    if num is None:
        num = int(round(float(np.hypot(*(p1 - p0))))) + 1
    if num < 2:
        raise ValueError(f"a line slice needs at least 2 samples, got num={num}")
    s = np.linspace(0.0, 1.0, num)
    x = p0[0] + s * (p1[0] - p0[0])
    y = p0[1] + s * (p1[1] - p0[1])
    H, W = a.shape[1:3]
    x = np.clip(x, 0, W - 1)
    y = np.clip(y, 0, H - 1)
    x0 = np.minimum(np.floor(x).astype(np.int64), W - 2) if W > 1 else np.zeros(num, np.int64)
    y0 = np.minimum(np.floor(y).astype(np.int64), H - 2) if H > 1 else np.zeros(num, np.int64)
    fx = (x - x0).astype(np.float32)
    fy = (y - y0).astype(np.float32)
    x1 = np.minimum(x0 + 1, W - 1)
    y1 = np.minimum(y0 + 1, H - 1)
    if a.ndim == 4:
        fx, fy = fx[:, None], fy[:, None]
    v00 = a[:, y0, x0].astype(np.float32)
    v01 = a[:, y0, x1].astype(np.float32)
    v10 = a[:, y1, x0].astype(np.float32)
    v11 = a[:, y1, x1].astype(np.float32)
    top = v00 + fx * (v01 - v00)
    bottom = v10 + fx * (v11 - v10)
    return (top + fy * (bottom - top)).astype(np.float32)


@numba.njit(cache=True, nogil=True)
def _luma_u8(a, out):
    """BT.601 luma in [0, 1] of (T, W, 3) uint8 into (T, W, 1) float32 (no float RGB copy)."""
    wr, wg, wb = np.float32(0.299 / 255.0), np.float32(0.587 / 255.0), np.float32(0.114 / 255.0)
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            out[i, j, 0] = wr * np.float32(a[i, j, 0]) + wg * np.float32(a[i, j, 1]) + wb * np.float32(a[i, j, 2])


def slice_to_float(slice_image, color: bool = True) -> np.ndarray:
    """A slice of any dtype → new contiguous float32 ``(T, W, C)`` array, integers scaled to [0, 1].

    Parameters
    ----------
    slice_image : (T, W) grey or (T, W, C) colour array (uint8, uint16 or float).
    color : bool, keep the channels (False: ITU-R BT.601 luma, C = 1).

    Returns
    -------
    (T, W, C) float32, C = 1 for grey input or ``color=False``.
    """
    a = np.asarray(slice_image)
    if a.ndim == 2:
        a = a[:, :, None]
    if a.ndim != 3 or a.shape[2] not in (1, 3, 4):
        raise ValueError(f"a slice must be (T, W) grey or (T, W, 3) colour, got shape {np.shape(slice_image)}")
    if a.shape[2] == 4:
        a = a[:, :, :3]
    if a.dtype == np.uint8 and a.shape[2] == 3 and not color:  # the common case, in one pass
        out = np.empty(a.shape[:2] + (1,), np.float32)
        _luma_u8(a, out)
        return out
    if np.issubdtype(a.dtype, np.integer):
        out = a.astype(np.float32) * np.float32(1.0 / np.iinfo(a.dtype).max)
    elif np.issubdtype(a.dtype, np.floating) or a.dtype == bool:
        out = a.astype(np.float32)
    else:
        raise TypeError(f"a slice must be numeric, got dtype {a.dtype}")
    if not color and out.shape[2] == 3:
        out = out @ np.array([0.299, 0.587, 0.114], np.float32)
        out = out[:, :, None]
    if not np.all(np.isfinite(out)):
        raise ValueError("slice contains NaN or inf")
    return np.ascontiguousarray(out)
