"""Each camera on its own: intrinsics, distortion and the board's pose in every sighting
(``cv2.calibrateCamera``, Zhang's method on the planar board).

This is the starting point of the joint bundle adjustment (:mod:`.bundle`), and on its own
the "OpenCV per camera" baseline. The distortion model is one of :data:`DISTORTION_MODELS`
(OpenCV's ``k1, k2, p1, p2, k3``; the coefficients a model leaves out stay 0), the skew 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .board import Board
from .detect import Sighting

# model → which of (k1, k2, p1, p2, k3) are estimated
DISTORTION_MODELS = {
    "none": (False, False, False, False, False),
    "k1": (True, False, False, False, False),
    "k1k2": (True, True, False, False, False),
    "k1k2p": (True, True, True, True, False),
    "full": (True, True, True, True, True),
}
MIN_SIGHTINGS = 4


class CalibrationError(ValueError):
    """The recording does not determine the cameras (the message says which view and why)."""


def distortion_flags(model: str) -> int:
    """``cv2.calibrateCamera`` flags that fix the coefficients ``model`` leaves out."""
    if model not in DISTORTION_MODELS:
        raise CalibrationError(f"distortion model {model!r}: use one of {list(DISTORTION_MODELS)}")
    k1, k2, p, _, k3 = DISTORTION_MODELS[model]
    flags = 0 if k1 else cv2.CALIB_FIX_K1
    flags |= 0 if k2 else cv2.CALIB_FIX_K2
    flags |= 0 if p else cv2.CALIB_ZERO_TANGENT_DIST
    flags |= 0 if k3 else cv2.CALIB_FIX_K3
    return flags


@dataclass(frozen=True)
class SingleCamera:
    """One camera calibrated alone.

    Attributes
    ----------
    K : (3, 3) intrinsics; dist : (5,) ``k1, k2, p1, p2, k3``.
    frames : (S,) int, the frames of its sightings.
    R, t : (S, 3, 3), (S, 3): board → camera in each sighting.
    rms : reprojection RMS in pixels over its corners.
    """

    K: np.ndarray
    dist: np.ndarray
    frames: np.ndarray
    R: np.ndarray
    t: np.ndarray
    rms: float


def calibrate_single(sightings: list[Sighting], board: Board, size: tuple[int, int],
                     model: str = "k1k2p", name: str = "") -> SingleCamera:
    """Calibrate one camera from its own sightings of the board.

    Parameters
    ----------
    sightings : the view's sightings (:attr:`~.detect.Detections.sightings` of one view).
    board : the board; size : ``(W, H)`` of the view's frames.
    model : a key of :data:`DISTORTION_MODELS`.
    name : the view's name, for errors.

    Raises
    ------
    CalibrationError
        Fewer than :data:`MIN_SIGHTINGS` sightings, or OpenCV cannot solve them.
    """
    if len(sightings) < MIN_SIGHTINGS:
        raise CalibrationError(f"view {name}: the board was found in {len(sightings)} frame(s); "
                               f"at least {MIN_SIGHTINGS} at different angles are needed "
                               "(move the board through more of this camera's view)")
    obj = [board.corners[s.ids].astype(np.float32) for s in sightings]
    img = [s.uv.astype(np.float32) for s in sightings]
    w, h = size
    f0 = 1.2 * max(w, h)
    K0 = np.array([[f0, 0, (w - 1) / 2], [0, f0, (h - 1) / 2], [0, 0, 1]])
    flags = distortion_flags(model) | cv2.CALIB_USE_INTRINSIC_GUESS
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    try:
        rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(obj, img, (w, h), K0, np.zeros(5),
                                                         flags=flags, criteria=criteria)
    except cv2.error as e:
        raise CalibrationError(f"view {name}: OpenCV could not calibrate from its "
                               f"{len(sightings)} sightings ({e.msg.strip()})") from None
    R = np.array([cv2.Rodrigues(r)[0] for r in rvecs])
    t = np.array([np.ravel(v) for v in tvecs])
    return SingleCamera(K, np.ravel(dist)[:5], np.array([s.frame for s in sightings]), R, t,
                        float(rms))


def viewing_angles(single: SingleCamera, board: Board) -> np.ndarray:
    """(S,) degrees between each sighting's line of sight to the board centre and the
    board's normal (0 = seen face on, 90 = edge on)."""
    centre = board.corners.mean(0)
    to_board = np.einsum("sij,j->si", single.R, centre) + single.t
    to_board /= np.linalg.norm(to_board, axis=1, keepdims=True)
    cos = np.abs(np.einsum("si,si->s", single.R[:, :, 2], to_board))
    return np.degrees(np.arccos(np.clip(cos, 0, 1)))
