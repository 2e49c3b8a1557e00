"""Rig calibration from a recording of a board moved through it (``dynhair calibrate``).

One concept per module, in the order the command runs them:

* :mod:`.board` — the board (ChArUco or chessboard), its corners, ``board.json``;
* :mod:`.recording` — the views of a recording folder (videos, image folders, a capture);
* :mod:`.detect` — corners in every frame (OpenCV, sub-pixel);
* :mod:`.intrinsics` — each camera alone (``cv2.calibrateCamera``);
* :mod:`.poses` — the cameras chained over the view graph, the board poses, the world frame;
* :mod:`.bundle` — one joint bundle adjustment of everything;
* :mod:`.report` — per camera RMS, sightings, weak links;
* :mod:`.solve` — the steps together, and ``cameras.json``;
* :mod:`.compare` — against true cameras (synthetic recordings), after one similarity.

See docs/calibration.md.
"""

from .board import Board, BoardError, board_from_options
from .intrinsics import CalibrationError
from .recording import RecordingError
from .solve import Calibration, calibrate_recording, solve_rig, write_cameras_json

__all__ = ["Board", "BoardError", "Calibration", "CalibrationError", "RecordingError",
           "board_from_options", "calibrate_recording", "solve_rig", "write_cameras_json"]
