"""From a recording to calibrated cameras: detect → per camera → chain → bundle adjust.

:func:`calibrate_recording` is what ``dynhair calibrate`` runs; :func:`write_cameras_json`
writes its result as the ``views`` list of a ``capture.json`` (``[{"name", "camera"}]``),
ready to be pasted into a capture (add each view's ``"video"`` or ``"frames"``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..capture._files import write_json
from ..capture.camera import Camera
from .board import BOARD_HINT, Board, find_board
from .bundle import Observations, RigState, bundle_adjust, residuals
from .detect import Detections, detect_recording
from .intrinsics import (
    MIN_SIGHTINGS,
    CalibrationError,
    calibrate_single,
    distortion_flags,
    viewing_angles,
)
from .poses import board_poses, chain_cameras, reference_frame, to_board_world, view_graph
from .recording import RecordingError, open_recording
from .report import camera_report

# after a first adjustment, corners farther than this many times the median reprojection
# error (≈ 3σ of a 2-D Gaussian's norm), and at least MIN_OUTLIER_PX, are dropped and the
# rig adjusted again: a corner OpenCV misplaced on a grazing view must not pull the rig
OUTLIER_MEDIANS = 3.5
MIN_OUTLIER_PX = 0.3
# sightings of the board more edge-on than this are left out (OpenCV's corners there are
# off by tenths of a pixel to pixels: on the synthetic rig 24 % of the corners seen at
# 65–75° are more than 0.3 px off, none below 45°); a view keeps at least MIN_SIGHTINGS
MAX_VIEW_ANGLE_DEG = 65.0


@dataclass(frozen=True)
class Calibration:
    """The calibrated rig.

    Attributes
    ----------
    names : view names; cameras : one :class:`Camera` per view (world = the board in
        ``report["world_frame"]``, see :mod:`.poses`).
    frames : (F,) frames with a board pose; board_R, board_t : (F, 3, 3), (F, 3) board →
        world.
    report : the per-camera table (:func:`~.report.camera_report`) plus ``rms_px``,
        ``corners``, ``frames``, ``world_frame``, ``bundle`` (solver info or None).
    """

    names: list[str]
    cameras: list[Camera]
    frames: np.ndarray
    board_R: np.ndarray
    board_t: np.ndarray
    report: dict


def _check_found(det: Detections, board: Board) -> None:
    empty = [f"{n} ({k} frames looked at)" for n, k, v in
             zip(det.names, det.frames_looked, range(len(det.names))) if not det.of_view(v)]
    if empty:
        desc = (f"a {board.squares[0]}x{board.squares[1]} ChArUco board ({board.dictionary}, "
                f"{board.square_mm:g} mm squares, {board.marker_mm:g} mm markers)"
                if board.kind == "charuco" else
                f"a chessboard with {board.squares[0]}x{board.squares[1]} inner corners")
        raise CalibrationError(f"no board found in view(s) {', '.join(empty)}; looked for "
                               f"{desc}. If that is not your board, {BOARD_HINT}; otherwise "
                               "check that these views saw the board")


def _observations(det: Detections, frames: np.ndarray, board: Board) -> Observations:
    index = {int(f): k for k, f in enumerate(frames)}
    s = det.sightings
    return Observations(np.concatenate([np.full(len(x.ids), x.view) for x in s]),
                        np.concatenate([np.full(len(x.ids), index[x.frame]) for x in s]),
                        np.concatenate([board.corners[x.ids] for x in s]),
                        np.concatenate([x.uv for x in s]))


def _drop_grazing(det: Detections, singles, board: Board, max_angle_deg: float):
    """The detections without the sightings seen more edge-on than ``max_angle_deg``
    (each view keeps its MIN_SIGHTINGS least grazing ones), and how many each view lost."""
    kept, lost = [], []
    for v, single in enumerate(singles):
        own = det.of_view(v)
        angle = viewing_angles(single, board)
        keep = angle <= max_angle_deg
        if keep.sum() < MIN_SIGHTINGS:
            keep = np.zeros(len(own), bool)
            keep[np.argsort(angle)[:MIN_SIGHTINGS]] = True
        kept += [s for s, k in zip(own, keep) if k]
        lost.append(int(np.sum(~keep)))
    return Detections(det.names, det.sizes, det.frames_looked, kept), lost


def solve_rig(det: Detections, board: Board, model: str = "k1k2p", world_frame: int | None = None,
              bundle: bool = True, max_angle_deg: float = MAX_VIEW_ANGLE_DEG) -> Calibration:
    """Calibrate the rig from detected corners (the steps after detection).

    Parameters
    ----------
    det : :func:`~.detect.detect_recording`'s result.
    board : the board.
    model : distortion model (:data:`~.intrinsics.DISTORTION_MODELS`).
    world_frame : the frame whose board pose is the world (None: the one most views saw).
    bundle : False keeps each camera's own OpenCV intrinsics and the chained poses (the
        per-camera baseline), True refines everything jointly.
    max_angle_deg : sightings of the board more edge-on than this are left out.
    """
    _check_found(det, board)
    singles = [calibrate_single(det.of_view(v), board, det.sizes[v], model, name)
               for v, name in enumerate(det.names)]
    det, grazing = _drop_grazing(det, singles, board, max_angle_deg)
    singles = [calibrate_single(det.of_view(v), board, det.sizes[v], model, name)
               if grazing[v] else singles[v] for v, name in enumerate(det.names)]
    R, t, _ = chain_cameras(singles, det.names)
    frames, Rb, tb, per_frame = board_poses(singles, R, t)
    ref = reference_frame(frames, per_frame, world_frame)
    R, t, Rb, tb = to_board_world(R, t, Rb, tb, ref)
    state = RigState(np.array([s.K for s in singles]), np.array([s.dist for s in singles]),
                     R, t, Rb, tb)
    obs = obs_all = _observations(det, frames, board)
    info = None
    if bundle:
        state, info = bundle_adjust(state, obs, ref, model)
        err = residuals(state, obs)
        keep = err <= max(OUTLIER_MEDIANS * np.median(err), MIN_OUTLIER_PX)
        obs = Observations(obs.cam[keep], obs.board[keep], obs.X[keep], obs.uv[keep])
        state, info = bundle_adjust(state, obs, ref, model)
        info["outliers"] = int(np.sum(~keep))
    err_all = residuals(state, obs_all)
    err = residuals(state, obs)
    V = len(det.names)
    rms = [float(np.sqrt(np.mean(err[obs.cam == v] ** 2))) for v in range(V)]
    shared = view_graph(singles)
    seen_by = np.bincount(np.concatenate([s.frames for s in singles]), minlength=frames.max() + 1)
    with_others = [int(np.sum(seen_by[s.frames] > 1)) for s in singles]
    report = camera_report(det.names, [len(s.frames) for s in singles], det.frames_looked,
                           shared, with_others, rms)
    report.update(rms_px=float(np.sqrt(np.mean(err ** 2))), corners=int(len(err)),
                  rms_all_px=float(np.sqrt(np.mean(err_all ** 2))),
                  outliers=int(len(err_all) - len(err)),
                  frames=int(len(frames)), world_frame=int(frames[ref]), bundle=info,
                  distortion_model=model, board=board.to_dict(),
                  max_view_angle_deg=max_angle_deg)
    for row, n in zip(report["views"], grazing):
        row["grazing"] = n
    cameras = [Camera(w, h, state.K[v], state.R[v], state.t[v], state.dist[v])
               for v, (w, h) in enumerate(det.sizes)]
    return Calibration(list(det.names), cameras, frames, state.Rb, state.tb, report)


def calibrate_recording(recording, board: Board | None = None, *, step: int = 1,
                        model: str = "k1k2p", world_frame: int | None = None,
                        bundle: bool = True, progress: bool = True,
                        workers: int = 2) -> Calibration:
    """Calibrate a rig from a recording of a board moved through it.

    Parameters
    ----------
    recording : folder of per-view videos or image folders, or a capture folder
        (:mod:`.recording`).
    board : the board; None reads ``RECORDING/board.json``.
    step : look at every ``step``-th frame.
    model, world_frame, bundle : see :func:`solve_rig`.
    progress : a progress bar over detection; workers : detection threads.

    Returns
    -------
    :class:`Calibration`.

    Raises
    ------
    BoardError, RecordingError, CalibrationError, FrameReadError
        With a message naming the view or file and what to change.
    """
    distortion_flags(model)  # an unknown model fails before the detection, not after
    if int(step) < 1:
        raise RecordingError(f"step {step}: look at every step-th frame, step ≥ 1")
    board = find_board(recording, board)
    views = open_recording(recording)
    det = detect_recording(views, board, step=step, progress=progress, workers=workers)
    return solve_rig(det, board, model, world_frame, bundle)


def write_cameras_json(path, calibration: Calibration) -> Path:
    """Write ``[{"name": ..., "camera": {...}}, ...]`` (capture.json's ``views``, without the
    frames) to ``path``; the report goes beside it as ``<stem>.report.json``."""
    path = Path(path)
    write_json(path, [{"name": n, "camera": c.to_dict()}
                      for n, c in zip(calibration.names, calibration.cameras)])
    write_json(path.with_name(path.stem + ".report.json"), calibration.report)
    return path
