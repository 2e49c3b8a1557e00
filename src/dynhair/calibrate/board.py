"""The calibration board: what it looks like, where its corners are, ``board.json``.

Two kinds of board:

* **ChArUco** (the default, recommended): a chessboard of ``squares = (columns, rows)``
  squares with an ArUco marker in every white square. Corners are identified by id, so
  a board seen partly, or at the edge of a view, still gives corners, and every view
  labels them the same way.
* **chessboard**: ``inner_corners = (columns, rows)`` inner corners; the whole board
  must be visible. One count must be even and the other odd, so the board is not
  symmetric under a half turn and every view orders its corners the same way.

Board coordinates (metres): origin at the first inner corner, x along a row of
corners, y down the columns, z into the board (x × y); the printed side faces −z.
A ChArUco board's corner ``i`` is OpenCV's ``getChessboardCorners()[i]``; the board's
outer corner square at the origin is black.

``board.json`` (in the recording folder, or ``--board PATH``)::

    {"type": "charuco", "squares": [7, 5], "square_mm": 50, "marker_mm": 37,
     "dictionary": "DICT_4X4_50"}
    {"type": "chessboard", "inner_corners": [9, 6], "square_mm": 25}

Examples
--------
>>> b = Board.charuco((7, 5), square_mm=50, marker_mm=37)
>>> b.corners.shape, b.corners[1].tolist()
((24, 3), [0.05, 0.0, 0.0])
>>> Board.from_dict(b.to_dict()) == b
True
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

BOARD_FILE = "board.json"
BOARD_HINT = ("describe the board with --squares 7x5 --square-mm 50 --marker-mm 37 "
              "--dictionary DICT_4X4_50 (ChArUco), --chessboard 9x6 --square-mm 25, or a "
              "board.json in the recording folder")


class BoardError(ValueError):
    """A board description that cannot be used (the message says what to change)."""


@dataclass(frozen=True)
class Board:
    """A planar calibration target.

    Attributes
    ----------
    kind : ``"charuco"`` or ``"chessboard"``.
    squares : (columns, rows) of squares (ChArUco) or of inner corners (chessboard).
    square_mm : side of one square, millimetres.
    marker_mm : side of an ArUco marker, millimetres (ChArUco only; 0 for chessboards).
    dictionary : OpenCV ArUco dictionary name, e.g. ``"DICT_4X4_50"`` (ChArUco only).
    """

    kind: str
    squares: tuple[int, int]
    square_mm: float
    marker_mm: float = 0.0
    dictionary: str = "DICT_4X4_50"

    def __post_init__(self):
        object.__setattr__(self, "squares", (int(self.squares[0]), int(self.squares[1])))
        c, r = self.squares
        if self.kind not in ("charuco", "chessboard"):
            raise BoardError(f"board type {self.kind!r}: use 'charuco' or 'chessboard'")
        if not self.square_mm > 0:
            raise BoardError(f"square size {self.square_mm} mm: give the printed square's side "
                             "in millimetres (--square-mm)")
        if self.kind == "charuco":
            if c < 2 or r < 2 or c * r < 6:
                raise BoardError(f"ChArUco board {c}x{r} squares is too small (e.g. 7x5)")
            if not 0 < self.marker_mm < self.square_mm:
                raise BoardError(f"marker size {self.marker_mm} mm must be between 0 and the "
                                 f"square size {self.square_mm} mm (--marker-mm)")
            import cv2

            if not hasattr(cv2.aruco, self.dictionary):
                raise BoardError(f"unknown ArUco dictionary {self.dictionary!r} (e.g. "
                                 "DICT_4X4_50, DICT_5X5_100, DICT_6X6_250)")
            n_markers = (c * r) // 2
            if n_markers > int(self.dictionary.rsplit("_", 1)[-1]):
                raise BoardError(f"{c}x{r} squares need {n_markers} markers, more than "
                                 f"{self.dictionary} holds")
        else:
            if c < 3 or r < 3 or c == r or (c + r) % 2 == 0:
                raise BoardError(f"chessboard with {c}x{r} inner corners: use one even and one "
                                 "odd count (e.g. 9x6), so that no view sees it turned by half "
                                 "a turn")

    # ------------------------------------------------------------------ build
    @classmethod
    def charuco(cls, squares, square_mm: float, marker_mm: float,
                dictionary: str = "DICT_4X4_50") -> Board:
        return cls("charuco", tuple(squares), float(square_mm), float(marker_mm), dictionary)

    @classmethod
    def chessboard(cls, inner_corners, square_mm: float) -> Board:
        return cls("chessboard", tuple(inner_corners), float(square_mm))

    @classmethod
    def from_dict(cls, d: dict) -> Board:
        """From the ``board.json`` object (see the module docstring)."""
        kind = d.get("type", "charuco")
        try:
            if kind == "chessboard":
                return cls.chessboard(d["inner_corners"], d["square_mm"])
            return cls.charuco(d["squares"], d["square_mm"], d["marker_mm"],
                               d.get("dictionary", "DICT_4X4_50"))
        except (KeyError, TypeError, IndexError) as e:
            raise BoardError(f"board description {d}: missing or bad field {e}") from None

    def to_dict(self) -> dict:
        if self.kind == "chessboard":
            return {"type": "chessboard", "inner_corners": list(self.squares),
                    "square_mm": self.square_mm}
        return {"type": "charuco", "squares": list(self.squares), "square_mm": self.square_mm,
                "marker_mm": self.marker_mm, "dictionary": self.dictionary}

    # --------------------------------------------------------------- geometry
    @property
    def inner_corners(self) -> tuple[int, int]:
        """(columns, rows) of inner corners."""
        c, r = self.squares
        return (c - 1, r - 1) if self.kind == "charuco" else (c, r)

    @property
    def corners(self) -> np.ndarray:
        """(N, 3) float64 inner-corner positions in board coordinates (metres), corner id
        order: row by row, ``id = row · columns + column``."""
        nc, nr = self.inner_corners
        ii, jj = np.meshgrid(np.arange(nc), np.arange(nr))
        s = self.square_mm / 1000.0
        return np.stack([ii.ravel() * s, jj.ravel() * s, np.zeros(nc * nr)], axis=1)

    @property
    def size_m(self) -> tuple[float, float]:
        """(width, height) in metres of the squares area (chessboard: with one square
        around the inner corners)."""
        c, r = self.squares if self.kind == "charuco" else (self.squares[0] + 1,
                                                            self.squares[1] + 1)
        return c * self.square_mm / 1000.0, r * self.square_mm / 1000.0

    def opencv_board(self):
        """The ``cv2.aruco.CharucoBoard`` (ChArUco boards only)."""
        import cv2

        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard(self.squares, self.square_mm / 1000.0,
                                      self.marker_mm / 1000.0, d)

    def texture(self, px_per_mm: float, margin_squares: float = 0.5) -> tuple[np.ndarray, float]:
        """The printed board as a grey image (for rendering synthetic recordings).

        Returns
        -------
        image : (H, W) uint8, white paper around the squares, ``margin_squares`` wide.
        origin_px : the texture pixel coordinate (x = y) of the board origin (first inner
            corner), OpenCV pixel-centre convention; board point (X, Y) metres is at
            texture pixel ``origin_px + 1000 · px_per_mm · (X, Y)``.
        """
        w_m, h_m = self.size_m
        w, h = round(w_m * 1000 * px_per_mm), round(h_m * 1000 * px_per_mm)
        if self.kind == "charuco":
            squares = self.opencv_board().generateImage((w, h), marginSize=0, borderBits=1)
        else:
            cells = (np.add.outer(np.arange(self.squares[1] + 1), np.arange(self.squares[0] + 1))
                     % 2 == 0)
            squares = np.where(cells, 0, 255).astype(np.uint8)
            squares = np.kron(squares, np.ones((h // cells.shape[0], w // cells.shape[1]),
                                               np.uint8))
        m = round(margin_squares * self.square_mm * px_per_mm)
        image = np.pad(squares, m, constant_values=255)
        return image, m + self.square_mm * px_per_mm - 0.5


def read_board_json(path) -> Board:
    """A :class:`Board` from a ``board.json`` file; :class:`BoardError` naming the file."""
    path = Path(path)
    try:
        return Board.from_dict(json.loads(path.read_text()))
    except OSError as e:
        raise BoardError(f"{path}: cannot read ({e.strerror or e})") from None
    except json.JSONDecodeError as e:
        raise BoardError(f"{path}: not valid JSON ({e})") from None
    except BoardError as e:
        raise BoardError(f"{path}: {e}") from None


def write_board_json(path, board: Board) -> Path:
    from ..capture._files import write_json

    return write_json(path, board.to_dict())


def find_board(recording, board: Board | None = None) -> Board:
    """The board given, else the recording's ``board.json``; a clear error otherwise."""
    if board is not None:
        return board
    path = Path(recording) / BOARD_FILE
    if path.is_file():
        return read_board_json(path)
    raise BoardError(f"{recording}: no board described and no {BOARD_FILE} there; {BOARD_HINT}")


def _pair(text: str, option: str) -> tuple[int, int]:
    try:
        a, b = text.lower().split("x")
        return int(a), int(b)
    except ValueError:
        raise BoardError(f"{option} {text!r}: use COLUMNSxROWS, e.g. 7x5") from None


def board_from_options(board_json=None, squares: str | None = None,
                       square_mm: float | None = None, marker_mm: float | None = None,
                       dictionary: str = "DICT_4X4_50",
                       chessboard: str | None = None) -> Board | None:
    """The board the command line describes (``--board``, ``--squares``, ``--chessboard``),
    or None when it describes none (then the recording's ``board.json`` is read).

    Examples
    --------
    >>> board_from_options(squares="7x5", square_mm=50, marker_mm=37).inner_corners
    (6, 4)
    >>> board_from_options(chessboard="9x6", square_mm=25).kind
    'chessboard'
    """
    given = [x is not None for x in (board_json, squares, chessboard)]
    if sum(given) > 1:
        raise BoardError("give one of --board, --squares (ChArUco) or --chessboard")
    if board_json is not None:
        return read_board_json(board_json)
    if squares is None and chessboard is None:
        return None
    if square_mm is None:
        raise BoardError("--square-mm is needed with --squares or --chessboard (the printed "
                         "square's side in millimetres)")
    if chessboard is not None:
        return Board.chessboard(_pair(chessboard, "--chessboard"), square_mm)
    if marker_mm is None:
        raise BoardError("--marker-mm is needed with --squares (the printed ArUco marker's "
                         "side in millimetres)")
    return Board.charuco(_pair(squares, "--squares"), square_mm, marker_mm, dictionary)
