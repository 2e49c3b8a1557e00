"""Pictures of motion-path extraction, like the paper's Figs. 5–6.

:func:`plot_slice_figure` puts four panels side by side, each ``scale`` times enlarged
(nearest neighbour, so pixels stay visible), time down, position along the slice across:

1. the slice image;
2. the direction field in pseudo-colour (hue = path angle ``atan2(1, dx)`` via
   :func:`dynhair.orient.orientation_to_color`; brightness = confidence, so unreliable
   directions fade to black, as in Fig. 6b–d), with a hue wheel (:func:`hue_wheel`) as
   its legend in the top-right corner;
3. the confidence map (grey, with the sigma threshold's contour in red);
4. the traced paths over the dimmed slice (one colour per path).

:func:`slice_figure_for_view` cuts the slice from a capture view, runs the detector and the
tracer with a :class:`~dynhair.motion.extract.MotionPathsConfig` and draws the figure;
:func:`slice_through_hair` picks which view and row to draw.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dynhair.motion.detector import path_angle, slice_ridges

__all__ = ["SliceChoice", "hue_wheel", "plot_slice_figure", "slice_figure_for_view",
           "slice_through_hair"]


def _to_rgb8(slice_image) -> np.ndarray:
    a = np.asarray(slice_image)
    if a.ndim == 2:
        a = np.repeat(a[:, :, None], 3, axis=2)
    if np.issubdtype(a.dtype, np.floating):
        a = np.clip(a * 255.0 + 0.5, 0, 255)
    return a[:, :, :3].astype(np.uint8)


def _direction_colors(dx, confidence) -> np.ndarray:
    from dynhair.orient import orientation_to_color

    return orientation_to_color(path_angle(dx), np.clip(confidence, 0.0, 1.0))


def hue_wheel(size: int) -> np.ndarray:
    """The legend of the direction panel: a disc whose colour at angle ``a`` (image axes, x
    right, y down; here x along the slice, t down) is the colour of a path at that angle,
    brightness rising from the centre as confidence does; white outside the disc.

    Parameters
    ----------
    size : int, side of the square picture, pixels.

    Returns
    -------
    (size, size, 3) uint8 RGB.

    >>> w = hue_wheel(21)
    >>> w.shape, w[0, 0].tolist(), bool((w[10, 20] == w[10, 0]).all())  # undirected: a ≡ a + π
    ((21, 21, 3), [255, 255, 255], True)
    """
    from dynhair.orient import orientation_to_color

    c = (size - 1) / 2.0
    y, x = np.mgrid[0:size, 0:size] - c
    r = np.hypot(x, y) / max(c, 1e-9)
    wheel = orientation_to_color(np.arctan2(y, x) % np.pi, np.clip(r, 0.0, 1.0))
    wheel[r > 1.0] = 255
    return wheel


@dataclass(frozen=True)
class SliceChoice:
    """The view and image row the slice figure shows (see :func:`slice_through_hair`).

    Attributes
    ----------
    view : view name.
    row : image row y, pixels.
    columns : ``(x0, x1)`` pixel columns the path samples on hair span on that row.
    paths : number of motion paths with a sample on hair on that row.
    mean_length : samples on hair on that row per such path (frames).
    """

    view: str
    row: int
    columns: tuple[int, int]
    paths: int
    mean_length: float


def slice_through_hair(samples: Mapping[str, tuple], hair: Mapping[str, np.ndarray | None]
                       ) -> SliceChoice | None:
    """The row with the most horizontal motion-path samples on hair, over every view.

    Counting only samples on hair (a mask of one frame, e.g. the run's hair mask of the
    middle frame) keeps the chessboard's, the skin's and the neck's paths from picking the
    row, so long paths through the hair win (paper Figs. 5–6 show a slice through hair).

    Parameters
    ----------
    samples : view name → ``(rows, path, x)``: (M,) int image row of each horizontal path
        sample, (M,) int path id, (M,) float position along the row, pixels
        (:class:`~dynhair.motion.paths.MotionPaths` ``slice``, ``path``, ``x``).
    hair : view name → (H, W) bool hair mask, or None (every sample of the view counts).

    Returns
    -------
    SliceChoice, or None when no view has a sample on hair.

    Examples
    --------
    >>> rows, path, x = np.array([3, 3, 3, 7]), np.array([0, 0, 1, 2]), np.array([1., 2., 5., 4.])
    >>> slice_through_hair({"cam00": (rows, path, x)}, {"cam00": None})
    SliceChoice(view='cam00', row=3, columns=(1, 5), paths=2, mean_length=1.5)
    >>> slice_through_hair({"cam00": (rows[:0], path[:0], x[:0])}, {}) is None
    True
    """
    best: tuple | None = None
    for name, (rows, path, x) in samples.items():
        rows, path, x = np.asarray(rows, np.int64), np.asarray(path), np.asarray(x, np.float64)
        if rows.size == 0:
            continue
        mask = hair.get(name)
        if mask is not None and mask.shape[0] > rows.max():
            xi = np.clip(np.round(x).astype(np.int64), 0, mask.shape[1] - 1)
            on_hair = mask[np.clip(rows, 0, mask.shape[0] - 1), xi]
        else:
            on_hair = np.ones(rows.shape, bool)
        if not on_hair.any():
            continue
        per_row = np.bincount(rows[on_hair])
        r = int(np.argmax(per_row))
        if best is None or per_row[r] > best[0]:
            on = (rows == r) & on_hair
            n = len(np.unique(path[on]))
            best = (int(per_row[r]), SliceChoice(
                name, r, (int(np.floor(x[on].min())), int(np.ceil(x[on].max()))), n,
                float(per_row[r]) / max(n, 1)))
    return None if best is None else best[1]


def plot_slice_figure(slice_image, dx, confidence, paths_on_slice, path, *, sigma: float = 0.3,
                      scale: int = 3, title: str | None = None) -> Path:
    """Draw the four-panel slice figure and save it as a PNG.

    Parameters
    ----------
    slice_image : (T, W) or (T, W, 3) slice, RGB, uint8 or float in [0, 1].
    dx : (T, W) float, shift to the next frame, pixels.
    confidence : (T, W) float in [0, 1].
    paths_on_slice : ``(offsets (N + 1,), t (M,), x (M,))`` paths of this slice (as returned
        by :func:`dynhair.motion.tracing.trace_slice` or ``MotionPaths.on_slice``).
    path : output file (``.png``).
    sigma : float, the tracing threshold (drawn as a contour on the confidence panel).
    scale : int >= 1, enlargement.
    title : optional text drawn above the panels.

    Returns
    -------
    Path of the written PNG.
    """
    import cv2

    img = _to_rgb8(slice_image)
    T, W = img.shape[:2]
    dx = np.asarray(dx, np.float32)
    conf = np.clip(np.asarray(confidence, np.float32), 0.0, 1.0)
    if dx.shape != (T, W) or conf.shape != (T, W):
        raise ValueError(f"dx and confidence must be (T, W) = {(T, W)}, got {dx.shape} and {conf.shape}")
    s = max(1, int(scale))

    def big(a):
        return cv2.resize(a, (W * s, T * s), interpolation=cv2.INTER_NEAREST)

    panel_img = big(img)
    panel_dir = big(_direction_colors(dx, conf))
    d = min(64, panel_dir.shape[0] // 3, panel_dir.shape[1] // 3)
    if d >= 15:  # the hue-wheel legend, top right, on a white square
        panel_dir[2:d + 2, -d - 2:-2] = hue_wheel(d)
    grey = (conf * 255).astype(np.uint8)
    panel_conf = big(np.repeat(grey[:, :, None], 3, axis=2))
    above = big((conf > sigma).astype(np.uint8))
    edges = cv2.morphologyEx(above, cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)) > 0
    panel_conf[edges] = (255, 40, 40)
    panel_paths = (big(img).astype(np.float32) * 0.45).astype(np.uint8)
    offsets, t, x = (np.asarray(a) for a in paths_on_slice)
    rng = np.random.default_rng(0)
    for i in range(len(offsets) - 1):
        a, b = int(offsets[i]), int(offsets[i + 1])
        pts = np.stack([(x[a:b] + 0.5) * s, (t[a:b] + 0.5) * s], axis=1)
        colour = tuple(int(c) for c in rng.integers(80, 256, 3))
        cv2.polylines(panel_paths, [np.round(pts * 4).astype(np.int32)], False, colour, 1,
                      lineType=cv2.LINE_AA, shift=2)
    panels = [panel_img, panel_dir, panel_conf, panel_paths]
    labels = ["slice (t down, x across)", "direction (hue) x confidence", f"confidence, > {sigma} in red",
              f"{len(offsets) - 1} traced paths"]

    def labelled(panel, text):
        band = np.full((18, panel.shape[1], 3), 255, np.uint8)
        cv2.putText(band, text, (3, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        return np.concatenate([band, panel], axis=0)

    panels = [labelled(p, t_) for p, t_ in zip(panels, labels)]
    if d < 15 and panels[1].shape[1] >= 200:  # short slices: the legend goes into the label band
        panels[1][1:17, 180:196] = hue_wheel(16)
    wide = W > 2 * T  # short slices (few frames): stack the panels; tall ones side by side
    gap = np.full((6, W * s, 3) if wide else (panels[0].shape[0], 6, 3), 255, np.uint8)
    parts = [panels[0], gap, panels[1], gap, panels[2], gap, panels[3]]
    figure = np.concatenate(parts, axis=0 if wide else 1)
    if title:
        band = np.full((20, figure.shape[1], 3), 255, np.uint8)
        cv2.putText(band, title, (3, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
        figure = np.concatenate([band, figure], axis=0)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), cv2.cvtColor(figure, cv2.COLOR_RGB2BGR)):
        raise OSError(f"could not write {path} (is the folder writable and the suffix .png?)")
    return path


def slice_figure_for_view(source, index: int, path, config=None, *, direction: str = "horizontal",
                          t0: int = 0, t1: int | None = None, crop=None, scale: int = 3,
                          title: str | None = None) -> Path:
    """Cut slice ``index`` (row, or column for ``direction="vertical"``) from a view and draw it.

    Parameters
    ----------
    source : FrameSource of the view (``capture.views[i].source``).
    index : int, row y (horizontal) or column x (vertical).
    path : output PNG.
    config : MotionPathsConfig or None (defaults).
    t0, t1 : frame range.
    crop : None or (a, b), draw only positions ``a..b-1`` along the slice (the detector and
        tracer still see the whole slice).
    scale, title : as :func:`plot_slice_figure`.

    Returns
    -------
    Path of the PNG.
    """
    from dynhair.motion.blockmatch import block_match_band
    from dynhair.motion.extract import MotionPathsConfig
    from dynhair.motion.slices import slice_axis
    from dynhair.motion.tracing import trace_slice

    config = config or MotionPathsConfig()
    axis = slice_axis(direction)
    extent = source.size[1] if axis == "row" else source.size[0]
    h = int(config.patch_rows)  # the same detector as the paths stage: 2D patch over neighbouring slices
    lo, hi = max(0, index - h), min(extent, index + h + 1)
    band = np.stack([source.read_slice(i, t0, t1, axis=axis) for i in range(lo, hi)], axis=1)
    sl = band[:, index - lo]
    dx, _ = block_match_band(band, h, config.radius, config.max_shift, config.temporal_support,
                             rows=(index - lo, index - lo + 1), color=config.color)
    dx, ridge = slice_ridges(sl, config.radius, config.max_shift, config.gabor_sigma, config.gabor_lambda,
                             color=config.color, polarity=config.polarity, percentile=config.percentile,
                             min_contrast=config.min_contrast, refine=config.refine, dx=dx[:, 0])
    offsets, t, x, _ = trace_slice(dx, ridge, config.sigma, recenter=config.recenter, lobe=config.lobe,
                                   min_length=config.min_length, smooth=config.smooth, fuse=config.fuse)
    conf = np.minimum(np.abs(ridge), 1.0)
    if crop is not None:  # cut the panels, keep the path samples inside, split paths at the edges
        a, b = int(crop[0]), int(crop[1])
        sl, dx, conf = sl[:, a:b], dx[:, a:b], conf[:, a:b]
        path_id = np.repeat(np.arange(len(offsets) - 1), np.diff(offsets))
        keep = (x >= a) & (x <= b - 1)
        t, x, path_id = t[keep], x[keep] - a, path_id[keep]
        brk = np.r_[True, (path_id[1:] != path_id[:-1]) | (t[1:] != t[:-1] + 1)] if len(t) else np.zeros(0, bool)
        offsets = np.r_[np.flatnonzero(brk), len(t)]
    return plot_slice_figure(sl, dx, conf, (offsets, t, x), path, sigma=config.sigma,
                             scale=scale, title=title)
