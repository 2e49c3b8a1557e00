"""Board corners in every frame of every view (OpenCV), to sub-pixel accuracy.

ChArUco boards: ``cv2.aruco.CharucoDetector`` finds the markers, interpolates the
chessboard corners between them and refines them; corners carry the board's ids, so a
partly seen board still counts. Chessboards: ``cv2.findChessboardCornersSB`` (whole board,
sub-pixel accurate by itself), reordered so that corner 0 is always next to the board's
black outer corner square (see :mod:`.board`).

A sighting needs :data:`MIN_CORNERS` corners over at least two rows and two columns (a
single line of corners does not fix a pose).

Examples
--------
>>> import numpy as np, cv2
>>> from dynhair.calibrate.board import Board
>>> board = Board.charuco((5, 4), square_mm=40, marker_mm=30)
>>> tex, _ = board.texture(px_per_mm=1.5)
>>> ids, uv = detect_corners(cv2.GaussianBlur(tex, (0, 0), 1.0), board, make_detector(board))
>>> len(ids), bool(np.allclose(uv[0], [89.5, 89.5], atol=0.3))   # 40 mm · 1.5 + 30 px margin
(12, True)
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numpy as np

from .board import Board
from .recording import RecordingError

MIN_CORNERS = 6
MAX_SHIFT = 0.5  # of the sub-pixel half-window


@dataclass(frozen=True)
class Sighting:
    """The board seen by one view in one frame.

    Attributes
    ----------
    view : int, index of the view in the recording.
    frame : int, frame index (the same instant in every view).
    ids : (n,) int, corner ids (rows of :attr:`Board.corners`).
    uv : (n, 2) float64, pixels (OpenCV centre convention).
    """

    view: int
    frame: int
    ids: np.ndarray
    uv: np.ndarray


@dataclass(frozen=True)
class Detections:
    """Every sighting of a recording, and what was looked at.

    Attributes
    ----------
    names : view names, in recording order.
    sizes : ``(W, H)`` of each view's frames.
    frames_looked : frames examined per view.
    sightings : list of :class:`Sighting`, ordered by view then frame.
    """

    names: list[str]
    sizes: list[tuple[int, int]]
    frames_looked: list[int]
    sightings: list[Sighting]

    def of_view(self, v: int) -> list[Sighting]:
        return [s for s in self.sightings if s.view == v]


def make_detector(board: Board):
    """The OpenCV detector for ``board`` (a ``CharucoDetector``; None for chessboards)."""
    if board.kind != "charuco":
        return None
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
    charuco = cv2.aruco.CharucoParameters()
    charuco.minMarkers = 1
    return cv2.aruco.CharucoDetector(board.opencv_board(), charuco, params)


def _spans_two_lines(ids: np.ndarray, board: Board) -> bool:
    cols = board.inner_corners[0]
    return len(np.unique(ids % cols)) >= 2 and len(np.unique(ids // cols)) >= 2


def _orient_chessboard(gray: np.ndarray, uv: np.ndarray, board: Board) -> np.ndarray:
    """Reverse the corner order if corner 0 is not next to the black outer square."""
    nc, nr = board.inner_corners
    g = uv.reshape(nr, nc, 2)
    ex, ey = g[0, 1] - g[0, 0], g[1, 0] - g[0, 0]
    outer = g[0, 0] - 0.5 * ex - 0.5 * ey       # centre of the outer square at corner 0
    beside = g[0, 0] + 0.5 * ex - 0.5 * ey      # its neighbour along the first row
    h, w = gray.shape

    def at(p):
        x, y = int(round(np.clip(p[0], 0, w - 1))), int(round(np.clip(p[1], 0, h - 1)))
        return float(gray[y, x])

    return uv[::-1].copy() if at(outer) > at(beside) else uv


def _subpixel_windows(uv: np.ndarray, ids: np.ndarray, board: Board) -> np.ndarray:
    """(n,) int half-window per corner for ``cornerSubPix``: 80 % of the white margin
    between the corner and the nearest marker, measured on the corner's shortest
    neighbouring square side in the image (the window must not reach a marker's edges,
    which would pull the corner), at least 2 px."""
    cols = board.inner_corners[0]
    key = {int(i): k for k, i in enumerate(ids)}
    side = np.full(len(ids), np.inf)
    for k, i in enumerate(ids):
        for j in (i - 1, i + 1, i - cols, i + cols):
            if j in key and (j // cols == i // cols or j % cols == i % cols):
                side[k] = min(side[k], np.linalg.norm(uv[key[j]] - uv[k]))
    if np.all(np.isinf(side)):
        side[:] = 10.0
    side[np.isinf(side)] = np.median(side[np.isfinite(side)])
    margin = 0.5 * (1 - board.marker_mm / board.square_mm)
    return np.maximum(np.floor(0.8 * margin * side), 2).astype(int)


def detect_corners(gray: np.ndarray, board: Board, detector=None):
    """Board corners in one grey image.

    Parameters
    ----------
    gray : (H, W) uint8.
    board : the board looked for.
    detector : from :func:`make_detector` (made here when None; pass one for speed).

    Returns
    -------
    ``(ids (n,) int, uv (n, 2) float64 pixels)``, or None when fewer than
    :data:`MIN_CORNERS` corners over two rows and two columns were found.
    """
    if board.kind == "charuco":
        detector = detector or make_detector(board)
        corners, ids, _, _ = detector.detectBoard(gray)
        if ids is None or len(ids) < MIN_CORNERS:
            return None
        ids = ids.ravel().astype(np.int64)
        uv = corners.reshape(-1, 2).astype(np.float32)
        criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-4)
        wins = _subpixel_windows(uv.astype(np.float64), ids, board)
        refined = uv.copy()
        for win in np.unique(wins):
            sel = wins == win
            refined[sel] = cv2.cornerSubPix(gray, uv[sel].reshape(-1, 1, 2), (int(win), int(win)),
                                            (-1, -1), criteria).reshape(-1, 2)
        # a corner that ran off (a foreshortened square, a blurred junction) keeps OpenCV's
        ran_off = np.linalg.norm(refined - uv, axis=1) > MAX_SHIFT * wins
        uv = np.where(ran_off[:, None], uv, refined).astype(np.float64)
    else:
        flags = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
        found, corners = cv2.findChessboardCornersSB(gray, board.inner_corners, flags=flags)
        if not found:
            return None
        uv = _orient_chessboard(gray, corners.reshape(-1, 2).astype(np.float64), board)
        ids = np.arange(len(uv), dtype=np.int64)
    order = np.argsort(ids)
    ids, uv = ids[order], uv[order]
    if not _spans_two_lines(ids, board):
        return None
    return ids, uv


def _detect_view(v: int, name: str, src, board: Board, step: int, advance) -> tuple:
    detector = make_detector(board)
    size, found, looked = None, [], 0
    for t in range(0, src.num_frames, step):
        rgb = src.read(t)
        if size is None:
            size = rgb.shape[1::-1]
        elif rgb.shape[1::-1] != size:
            raise RecordingError(f"view {name}: frame {t} is {rgb.shape[1]}x{rgb.shape[0]}, "
                                 f"frame 0 is {size[0]}x{size[1]}; every frame of a view must "
                                 "have one size (re-export the view at one size)")
        got = detect_corners(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), board, detector)
        if got is not None:
            found.append(Sighting(v, t, *got))
        looked += 1
        advance()
    return size, looked, found


def detect_recording(views, board: Board, step: int = 1, progress: bool = True,
                     workers: int = 2) -> Detections:
    """Detect the board in every ``step``-th frame of every view.

    Parameters
    ----------
    views : list of ``(name, FrameSource)`` (:func:`~.recording.open_recording`).
    board : the board.
    step : look at frames ``0, step, 2·step, ...`` (a long recording need not be read whole).
    progress : a rich progress bar on stderr.
    workers : threads, one view each at a time (OpenCV and FFmpeg release the GIL).

    Returns
    -------
    :class:`Detections`.
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    total = sum(len(range(0, src.num_frames, step)) for _, src in views)
    bar = Progress(TextColumn("[bold]{task.description:<18}"), BarColumn(), MofNCompleteColumn(),
                   TimeElapsedColumn(), disable=not progress)
    lock = threading.Lock()
    with bar:
        task = bar.add_task("detecting board", total=total)

        def advance():
            with lock:
                bar.advance(task, 1)

        with ThreadPoolExecutor(max(1, int(workers))) as pool:
            results = list(pool.map(lambda a: _detect_view(*a, board, step, advance),
                                    [(v, name, src) for v, (name, src) in enumerate(views)]))
    return Detections([n for n, _ in views], [r[0] for r in results], [r[1] for r in results],
                      [s for r in results for s in r[2]])
