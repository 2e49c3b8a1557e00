"""Pictures of §5's strands: drawn over an input frame, one colour per strand id.

The colour of strand ``i`` depends only on ``i`` (a golden-ratio walk around the hue wheel),
so the same hair keeps its colour from frame to frame: a strand whose identity drifts shows up
as a colour that wanders across the hair in :func:`strands_overlay_video`.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

__all__ = ["strand_colours", "draw_strands", "strands_overlay_video"]

_BINS = 32          # distinct colours


def strand_colours(ids) -> np.ndarray:
    """RGB colour of each strand id: (N,) int → (N, 3) uint8, stable across frames.

    Examples
    --------
    >>> strand_colours([0, 1, 0]).tolist()[0] == strand_colours([0]).tolist()[0]
    True
    """
    bins = _colour_bin(np.asarray(ids, np.int64))
    return _palette()[bins]


def _colour_bin(ids: np.ndarray) -> np.ndarray:
    return (np.floor(((ids * 0.6180339887) % 1.0) * _BINS)).astype(np.int64) % _BINS


def _palette() -> np.ndarray:
    hsv = np.stack([np.arange(_BINS) * 180 // _BINS, np.full(_BINS, 230), np.full(_BINS, 255)],
                   1).astype(np.uint8)[None]
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0]


def draw_strands(image, camera, positions, valid=None, *, ids=None, thickness: int = 1,
                 dim: float = 0.5) -> np.ndarray:
    """Strands drawn over a frame, coloured by strand id (:func:`strand_colours`).

    Parameters
    ----------
    image : (H, W, 3) uint8 RGB (or (H, W) grey), the view's frame.
    camera : dynhair.capture.Camera of that view.
    positions : (N, K, 3) float, world metres, root first (NaN points are skipped).
    valid : (N,) int, number of valid leading points of each strand (default: the finite ones).
    ids : (N,) int, strand ids for the colours (default ``arange(N)``).
    thickness : line width, pixels.
    dim : the image is multiplied by this so that the strands stand out.

    Returns
    -------
    (H, W, 3) uint8 RGB.

    Examples
    --------
    >>> from dynhair.capture import Camera
    >>> cam = Camera.look_at([0, -0.5, 0], [0, 0, 0], [0, 0, 1], 64, 48, 40.0)
    >>> s = np.stack([np.linspace(-0.02, 0.02, 5), np.zeros(5), np.zeros(5)], 1)[None]
    >>> img = draw_strands(np.zeros((48, 64, 3), np.uint8), cam, s)
    >>> bool(img[24].any()), bool(img[0].any())
    (True, False)
    """
    img = np.asarray(image)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    if img.ndim != 3 or img.shape[2] < 3:
        raise ValueError(f"image must be (H, W, 3) RGB or (H, W) grey, got {img.shape}")
    x = np.asarray(positions, np.float64)
    if x.ndim != 3 or x.shape[2] != 3:
        raise ValueError(f"positions must be (N, K, 3) world metres, got {x.shape}")
    N, K = x.shape[:2]
    out = np.ascontiguousarray((img[..., :3].astype(np.float32) * dim).astype(np.uint8))
    if N == 0:
        return out
    finite = np.isfinite(x).all(-1)
    n_valid = finite.sum(1) if valid is None else np.minimum(np.asarray(valid, np.int64), K)
    uv, z = camera.project(x.reshape(-1, 3))
    uv, z = uv.reshape(N, K, 2), z.reshape(N, K)
    keep = (np.arange(K)[None] < n_valid[:, None]) & finite & (z > 0)
    bins = _colour_bin(np.arange(N) if ids is None else np.asarray(ids, np.int64))
    pal = _palette()
    pix = np.round(np.nan_to_num(uv) * 4).astype(np.int32)          # 2 bits of sub-pixel
    drawn = keep.sum(1) >= 2
    depth = np.where(keep, z, 0.0).sum(1) / np.maximum(keep.sum(1), 1)
    # far strands first so that near ones cover them (a figure, not a hot path: one
    # polyline call per strand keeps the occlusion order)
    for i in np.flatnonzero(drawn)[np.argsort(-depth[drawn], kind="stable")]:
        cv2.polylines(out, [pix[i][keep[i]]], False, tuple(int(c) for c in pal[bins[i]]),
                      int(thickness), cv2.LINE_8, shift=2)
    return out


def strands_overlay_video(capture, strands, view: str, out, *, frames=None,
                          thickness: int = 1) -> Path:
    """A video of one view with the strands of every frame drawn over it.

    Parameters
    ----------
    capture : dynhair.capture.Capture.
    strands : :class:`dynhair.strands.DynamicStrands` (``positions (T, N, K, 3)``, ``valid
        (T, N)``), e.g. from :func:`dynhair.stages.spacetime.read_strands`.
    view : the view's name.
    out : output ``.mp4`` path (written atomically).
    frames : frames to draw (default: all of the strands' frames).
    thickness : line width, pixels.

    Returns
    -------
    Path of the video.
    """
    from ..capture.video import write_video

    v = capture.view(view)
    T = strands.positions.shape[0]
    frames = range(T) if frames is None else [int(f) for f in frames]

    def pictures():
        for t in frames:
            yield draw_strands(v.source.read(t), v.camera, np.asarray(strands.positions[t]),
                               np.asarray(strands.valid[t]), thickness=thickness)

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_video(out, pictures(), fps=min(float(capture.fps), 30.0))
    return out
