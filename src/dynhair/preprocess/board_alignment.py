"""Model-based chessboard alignment: head pose from the board's appearance in all views.

Corner detectors (:func:`dynhair.preprocess.head_tracking.detect_chessboard`) need every inner
corner clearly visible. On a hair capture the fringe hangs in front of the face-mounted board and
hides most inner corners, so OpenCV finds nothing in most frames. This module instead fits the
*known* board pattern to the images: sample the board plane densely, predict each sample's colour
(dark or light square) and minimise, over the 6-DoF head pose, the robust difference between the
images and that template in every view that faces the board (per-view gain and offset solved in
closed form). Hair in front of the board is treated as outliers by the robust loss. It needs a
starting pose within about half a square (the previous frame's, or the user's rest alignment) and
refines coarse to fine (blurred images first) to widen the basin.

Board layout convention (same as ``capture.json``'s ``chessboard``): ``corners_head`` lists the
``cols x rows`` inner corners row by row, as ``cv2.findChessboardCorners`` reports them for an
upright front view; board axis u runs from corner 0 to corner 1, axis v from corner 0 to corner
``cols``. The squares extend one square beyond the inner corners on every side, and the square
diagonally before corner 0 is dark when ``first_square_dark``. The camera that sees the board's
front looks along ``u x v``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.ndimage import map_coordinates
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation


def board_frame(corners_head, inner_corners=(6, 4)):
    """Origin, unit axes and square size of the board from its inner corners.

    Parameters
    ----------
    corners_head : (cols*rows, 3) float, head metres, row by row.
    inner_corners : (cols, rows).

    Returns
    -------
    origin : (3,) corner 0; u, v : (3,) unit axes along a row / down a column;
    normal : (3,) unit front normal (points toward cameras that see the board);
    square : float, metres.
    """
    cols, rows = (int(n) for n in inner_corners)
    c = np.asarray(corners_head, dtype=np.float64)
    if c.shape != (cols * rows, 3):
        raise ValueError(f"corners_head must have shape ({cols * rows}, 3) for inner_corners "
                         f"{(cols, rows)}, got {c.shape}")
    grid = c.reshape(rows, cols, 3)
    du = (grid[:, -1] - grid[:, 0]).mean(0) / max(cols - 1, 1)
    dv = (grid[-1] - grid[0]).mean(0) / max(rows - 1, 1)
    square = 0.5 * (np.linalg.norm(du) + np.linalg.norm(dv))
    u, v = du / np.linalg.norm(du), dv / np.linalg.norm(dv)
    normal = -np.cross(u, v)
    return c[0].copy(), u, v, normal / np.linalg.norm(normal), float(square)


def board_samples(corners_head, inner_corners=(6, 4), samples_per_square: int = 6,
                  margin: float = 0.5, first_square_dark: bool = True):
    """Sample points on the board plane and their expected shade.

    Parameters
    ----------
    corners_head : (cols*rows, 3) float, head metres.
    inner_corners : (cols, rows).
    samples_per_square : samples along each side of a square.
    margin : width of the white border around the squares that is included, in squares
        (printed boards always have one; OpenCV's detector needs it too).
    first_square_dark : whether the corner square before corner 0 is dark.

    Returns
    -------
    points : (S, 3) float64 head metres.
    template : (S,) float32, -1 on dark squares and +1 on light squares and border.
    """
    cols, rows = (int(n) for n in inner_corners)
    origin, u, v, _, square = board_frame(corners_head, inner_corners)
    n = samples_per_square
    a = (np.arange(-round((1 + margin) * n), round((cols + margin) * n)) + 0.5) / n
    b = (np.arange(-round((1 + margin) * n), round((rows + margin) * n)) + 0.5) / n
    A, B = np.meshgrid(a, b)  # in squares, corner 0 at (0, 0)
    inside = (A > -1) & (A < cols) & (B > -1) & (B < rows)
    dark = ((np.floor(A + 1) + np.floor(B + 1)) % 2 == 0) == first_square_dark
    template = np.where(inside & dark, -1.0, 1.0).astype(np.float32).ravel()
    points = origin + (A.reshape(-1, 1) * u + B.reshape(-1, 1) * v) * square
    return points, template


@dataclass(frozen=True)
class BoardFit:
    """Result of :func:`align_board`.

    R : (3, 3) float64, t : (3,) float64 head → world; views : indices of the views used;
    correlation : (len(views),) float64 correlation of image and template in each used view
    (1 = perfect, ~0 = board not there).
    """

    R: np.ndarray
    t: np.ndarray
    views: list
    correlation: np.ndarray


def _prepare(image, sigma: float) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    g = img.astype(np.float32) / (255.0 if img.dtype == np.uint8 else 1.0)
    return cv2.GaussianBlur(g, (0, 0), sigma) if sigma > 0 else g


def facing_views(cameras, R, t, corners_head, inner_corners=(6, 4), min_cos: float = 0.25,
                 min_square_px: float = 2.5):
    """Indices of the cameras that see the board's front at pose (R, t), and its size in each.

    Returns
    -------
    views : list of int; square_px : (len(views),) float, projected square size in pixels.
    """
    origin, u, v, normal, square = board_frame(corners_head, inner_corners)
    centre = np.asarray(corners_head, dtype=np.float64).mean(0)
    cw, nw = R @ centre + t, R @ normal
    quad = np.stack([centre, centre + u * square, centre + v * square]) @ R.T + t
    views, sizes = [], []
    for i, cam in enumerate(cameras):
        to_cam = cam.center - cw
        cos = nw @ to_cam / np.linalg.norm(to_cam)
        uv, depth = cam.project(quad)
        size = 0.5 * (np.linalg.norm(uv[1] - uv[0]) + np.linalg.norm(uv[2] - uv[0]))
        if cos >= min_cos and np.all(depth > 0) and cam.in_image(uv[:1]).all() \
                and size >= min_square_px:
            views.append(i)
            sizes.append(size)
    return views, np.asarray(sizes)


def _residuals(x, grays, cams, P_world, centre, template):
    # pose update: rotation about the board centre (decouples tilt from shift), then shift
    dR = Rotation.from_rotvec(x[:3]).as_matrix()
    X = (P_world - centre) @ dR.T + centre + x[3:6]
    res = []
    basis = np.stack([np.ones_like(template), template], axis=1)
    for g, cam in zip(grays, cams):
        uv, _ = cam.project(X)
        val = map_coordinates(g, [uv[:, 1], uv[:, 0]], order=1, mode="nearest")
        ab, *_ = np.linalg.lstsq(basis, val, rcond=None)
        if ab[1] < 0:  # inverted contrast means a wrong fit, not a board: explain nothing
            ab = np.array([val.mean(), 0.0])
        res.append((val - basis @ ab) / max(val.std(), 1e-3))
    return np.concatenate(res)


def align_board(images, cameras, corners_head, R0, t0, inner_corners=(6, 4),
                first_square_dark: bool = True, samples_per_square: int = 6,
                blur_squares=(0.35, 0.15), min_cos: float = 0.25) -> BoardFit:
    """Refine the head pose so the board pattern matches every view at one frame.

    Parameters
    ----------
    images : per view, (H, W, 3) uint8 RGB or (H, W) gray image, or None (view skipped).
    cameras : list of Camera, same order.
    corners_head : (cols*rows, 3) float, head metres.
    R0 : (3, 3), t0 : (3,) head → world starting pose (within about half a square).
    blur_squares : Gaussian blur sigmas of the coarse-to-fine passes, in projected squares.
    min_cos : a view is used when the board's front faces it at least this much.

    Returns
    -------
    BoardFit; raises ValueError when no view faces the board at the starting pose.
    """
    R0 = np.asarray(R0, dtype=np.float64)
    t0 = np.asarray(t0, dtype=np.float64)
    views, sq_px = facing_views(cameras, R0, t0, corners_head, inner_corners, min_cos)
    views_sq = [(v, s) for v, s in zip(views, sq_px) if images[v] is not None]
    if not views_sq:
        raise ValueError("no view with an image faces the chessboard at the starting pose; "
                         "check the cameras and the initial head pose")
    P, template = board_samples(corners_head, inner_corners, samples_per_square,
                                first_square_dark=first_square_dark)
    centre = np.asarray(corners_head, dtype=np.float64).mean(0)
    R, t = R0.copy(), t0.copy()
    cams = [cameras[v] for v, _ in views_sq]
    for blur in blur_squares:
        grays = [_prepare(images[v], max(0.5, blur * s)) for v, s in views_sq]
        cw = R @ centre + t
        fit = least_squares(_residuals, np.zeros(6), args=(grays, cams, P @ R.T + t, cw,
                                                           template),
                            loss="soft_l1", f_scale=1.0, diff_step=1e-4,
                            x_scale=np.r_[[0.01] * 3, [0.001] * 3])
        dR = Rotation.from_rotvec(fit.x[:3]).as_matrix()
        R, t = dR @ R, dR @ (t - cw) + cw + fit.x[3:6]
    # correlation at the final pose on the fine images, to judge the fit
    X = P @ R.T + t
    corr = []
    for g, cam in zip(grays, cams):
        uv, _ = cam.project(X)
        val = map_coordinates(g, [uv[:, 1], uv[:, 0]], order=1, mode="nearest")
        corr.append(np.corrcoef(val, template)[0, 1] if val.std() > 1e-6 else 0.0)
    return BoardFit(R, t, [v for v, _ in views_sq], np.asarray(corr))
