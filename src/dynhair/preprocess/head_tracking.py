"""Head rigid motion from a chessboard on the face (§3 "Head, scalp, and hair roots").

Stages, each usable alone:

* :func:`detect_chessboard` — inner corners in one image (OpenCV), or None.
* :func:`orient_corners` — settle the 180° order ambiguity of a detection with the known
  3D layout and a pose prior; also gives that view's PnP pose.
* :func:`track_head` — head → world pose per frame from the detections of all views: per-view
  PnP candidates, multi-view robust refinement of the reprojection error, slerp over frames
  where no view sees the board, optional temporal smoothing.
* :func:`track_head_images` — the whole stage from images: corners where OpenCV finds them,
  model-based alignment (:mod:`dynhair.preprocess.board_alignment`) where hair hides them.
* :func:`head_pose_error` — rotation (deg) and translation (mm) error against ground truth.

Poses are head → world, ``X_world = R @ X_head + t`` (metres); float64 because they feed solvers.
At rest head coordinates are world coordinates, so the default prior is the identity.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation, Slerp

from dynhair.capture.camera import Camera
from dynhair.preprocess.board_alignment import align_board


@dataclass(frozen=True)
class HeadTrack:
    """Head → world motion over T frames.

    R : (T, 3, 3) float64; t : (T, 3) float64 metres; rms_px : (T,) float64 corner reprojection
    RMS over the views used (nan where no corners were used); num_views : (T,) int views used;
    ok : (T,) bool, False where the pose was interpolated / extrapolated, not measured.
    """

    R: np.ndarray
    t: np.ndarray
    rms_px: np.ndarray
    num_views: np.ndarray
    ok: np.ndarray

    def __len__(self) -> int:
        return len(self.t)


def check_head_inputs(chessboard, head_motion) -> str:
    """Which source gives the head motion: ``"head_motion"`` if given, else ``"chessboard"``.

    Raises ValueError with the fix when the capture has neither.
    """
    if head_motion is not None:
        return "head_motion"
    if chessboard is not None and chessboard.get("corners_head") is not None:
        return "chessboard"
    raise ValueError("capture has no chessboard and no head_motion.json: add one of them "
                     "(\"chessboard\": {\"inner_corners\": [6, 4], \"square\": m, "
                     "\"corners_head\": [[x, y, z], ...]} or \"head_motion\": "
                     "\"head_motion.json\" in capture.json, see DESIGN.md)")


# ---------------------------------------------------------------------------- detection
_SB_FLAGS = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_ACCURACY
_CLASSIC_FLAGS = (cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
                  | cv2.CALIB_CB_FAST_CHECK)


def _grid_homography_rms(corners, inner_corners) -> float:
    """RMS (px) of the best homography from the ideal corner grid to ``corners``: a real
    board's corners lie on one (lens distortion aside); hair texture mistaken for a board
    does not."""
    cols, rows = inner_corners
    grid = np.stack(np.meshgrid(np.arange(cols), np.arange(rows)), -1).reshape(-1, 2)
    H, _ = cv2.findHomography(grid.astype(np.float64), corners.astype(np.float64), 0)
    if H is None:
        return np.inf
    proj = cv2.perspectiveTransform(grid.reshape(-1, 1, 2).astype(np.float64), H).reshape(-1, 2)
    return float(np.sqrt(np.mean(np.sum((proj - corners) ** 2, axis=1))))


def detect_chessboard(image, inner_corners=(6, 4), scales=(1.0,),
                      max_grid_rms_px: float = 1.0):
    """Inner corners of a chessboard in one image.

    Tries ``cv2.findChessboardCornersSB`` then ``cv2.findChessboardCorners`` + ``cornerSubPix``
    at each scale in turn (upsampling, e.g. ``scales=(1, 2)``, can help boards whose squares
    are under ~10 px, at 4x the cost). Detections whose corners do not lie on a homography of
    the corner grid within ``max_grid_rms_px`` are rejected (false positives on hair).
    Cost when nothing is found: about 0.1 s at 384x288 and 0.6 s at 1280x720 per scale.

    Parameters
    ----------
    image : (H, W, 3) uint8 RGB or (H, W) uint8 gray.
    inner_corners : (cols, rows) inner corners.
    scales : image scales to try, in order.
    max_grid_rms_px : planarity check threshold, pixels of the original image.

    Returns
    -------
    corners : (cols*rows, 2) float32 pixels (OpenCV centre convention), row by row in OpenCV's
        order (possibly rotated by 180°, see :func:`orient_corners`), or None if not found.
    """
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim not in (2, 3):
        raise ValueError(f"image must be (H, W, 3) or (H, W) uint8, got {img.shape} {img.dtype}")
    gray = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY) if img.ndim == 3 else img
    size = tuple(int(n) for n in inner_corners)
    for s in scales:
        g = gray if s == 1 else cv2.resize(gray, None, fx=s, fy=s, interpolation=cv2.INTER_CUBIC)
        found, corners = cv2.findChessboardCornersSB(g, size, flags=_SB_FLAGS)
        if not found:
            found, corners = cv2.findChessboardCorners(g, size, flags=_CLASSIC_FLAGS)
            if found:
                crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.01)
                corners = cv2.cornerSubPix(g, np.ascontiguousarray(corners, np.float32),
                                           (5, 5), (-1, -1), crit)
        if found:
            # OpenCV 5 returns (N, 2), 4.x (N, 1, 2); map back to original pixel centres
            c = np.asarray(corners, dtype=np.float32).reshape(-1, 2)
            c = ((c + 0.5) / s - 0.5).astype(np.float32)
            if _grid_homography_rms(c, size) <= max_grid_rms_px:
                return c
    return None


# ---------------------------------------------------------------------------- geometry
def _head_to_world(rvec, tvec, cam: Camera):
    """Head → camera (from PnP) composed with camera → world."""
    Rc = cv2.Rodrigues(np.asarray(rvec, np.float64))[0]
    return cam.R.T @ Rc, cam.R.T @ (np.asarray(tvec, np.float64).ravel() - cam.t)


def _reprojection_rms(corners, corners_head, cam: Camera, R, t) -> float:
    uv, _ = cam.project(np.asarray(corners_head, np.float64) @ R.T + t)
    return float(np.sqrt(np.mean(np.sum((uv - corners) ** 2, axis=1))))


def _angle_deg(Ra, Rb) -> float:
    return float(np.degrees(np.linalg.norm(Rotation.from_matrix(Ra @ Rb.T).as_rotvec())))


def orient_corners(corners, corners_head, camera: Camera, R_prior=None):
    """Choose between a detection's order and its 180° reversal.

    A board whose pattern is symmetric under a half turn (odd × odd squares, e.g. 7 × 5 for
    6 × 4 inner corners) fits both orders equally well, so reprojection alone cannot decide:
    the order whose PnP pose lies closer to the prior rotation wins (default prior: identity,
    the rest pose, i.e. an upright head); with a clear difference in reprojection error the
    better-fitting order wins.

    Parameters
    ----------
    corners : (M, 2) float pixels from :func:`detect_chessboard`.
    corners_head : (M, 3) float head metres.
    camera : the view's Camera.
    R_prior : (3, 3) head → world prior rotation, or None for the identity.

    Returns
    -------
    corners : (M, 2) float32, reordered to match ``corners_head``.
    R : (3, 3), t : (3,) float64 head → world from this view alone; rms_px : float.
    """
    c = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
    P = np.asarray(corners_head, dtype=np.float64)
    if len(c) != len(P):
        raise ValueError(f"{len(c)} detected corners but {len(P)} in corners_head")
    R_prior = np.eye(3) if R_prior is None else np.asarray(R_prior, np.float64)
    cands = []
    for order in (c, c[::-1]):
        ok, rvec, tvec = cv2.solvePnP(P, order, camera.K, camera.dist, flags=cv2.SOLVEPNP_IPPE)
        if not ok:
            continue
        R, t = _head_to_world(rvec, tvec, camera)
        cands.append((order, R, t, _reprojection_rms(order, P, camera, R, t)))
    if not cands:
        raise ValueError("solvePnP failed on the detected corners (degenerate detection)")
    best_rms = min(cd[3] for cd in cands)
    fitting = [cd for cd in cands if cd[3] <= 2.0 * best_rms + 0.5]
    order, R, t, rms = min(fitting, key=lambda cd: _angle_deg(cd[1], R_prior))
    return order.astype(np.float32), R, t, rms


def refine_pose(observations, cameras, corners_head, R0, t0, loss: str = "soft_l1",
                f_scale_px: float = 1.0):
    """Head → world pose minimising the reprojection error of the corners in all given views.

    Parameters
    ----------
    observations : dict {view index: (M, 2) float pixels, ordered like corners_head}.
    cameras : list of Camera.
    corners_head : (M, 3) float head metres.
    R0 : (3, 3), t0 : (3,) starting pose.
    loss, f_scale_px : robust loss of ``scipy.optimize.least_squares`` and its scale (pixels).

    Returns
    -------
    R : (3, 3), t : (3,) float64; rms_px : float over all views.
    """
    P = np.asarray(corners_head, dtype=np.float64)
    views = sorted(observations)
    obs = np.concatenate([np.asarray(observations[v], np.float64).reshape(-1, 2) for v in views])

    def residuals(x):
        X = P @ Rotation.from_rotvec(x[:3]).as_matrix().T + x[3:]
        return np.concatenate([cameras[v].project(X)[0] for v in views]).ravel() - obs.ravel()

    x0 = np.r_[Rotation.from_matrix(R0).as_rotvec(), np.asarray(t0, np.float64)]
    fit = least_squares(residuals, x0, loss=loss, f_scale=f_scale_px, x_scale="jac")
    R = Rotation.from_rotvec(fit.x[:3]).as_matrix()
    return R, fit.x[3:].copy(), float(np.sqrt(np.mean(fit.fun.reshape(-1, 2) ** 2) * 2))


# ---------------------------------------------------------------------------- over time
def fill_missing_poses(R, t, ok):
    """Interpolate poses where ``ok`` is False: slerp / linear between the nearest measured
    frames, held constant before the first and after the last.

    R : (T, 3, 3), t : (T, 3), ok : (T,) bool with at least one True. Returns new (R, t).
    """
    ok = np.asarray(ok, bool)
    if not ok.any():
        raise ValueError("no frame has a measured head pose to interpolate from")
    frames = np.flatnonzero(ok)
    T = len(ok)
    q = np.clip(np.arange(T), frames[0], frames[-1]).astype(np.float64)
    R_out = np.asarray(R, np.float64).copy()
    if len(frames) == 1:
        R_out[:] = R[frames[0]]
    else:
        R_out = Slerp(frames, Rotation.from_matrix(R[frames]))(q).as_matrix()
    t_out = np.stack([np.interp(q, frames, np.asarray(t, np.float64)[frames, k])
                      for k in range(3)], axis=1)
    return R_out, t_out


def smooth_poses(R, t, sigma_frames: float):
    """Gaussian temporal smoothing of a pose sequence (quaternions sign-aligned, renormalised).

    R : (T, 3, 3), t : (T, 3); sigma_frames : Gaussian sigma in frames (0 = unchanged).
    """
    if sigma_frames <= 0:
        return np.asarray(R, np.float64).copy(), np.asarray(t, np.float64).copy()
    q = Rotation.from_matrix(R).as_quat()
    q *= np.sign(np.sum(q * q[:1], axis=1, keepdims=True) + 1e-12)  # one hemisphere
    q = gaussian_filter1d(q, sigma_frames, axis=0, mode="nearest")
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return (Rotation.from_quat(q).as_matrix(),
            gaussian_filter1d(np.asarray(t, np.float64), sigma_frames, axis=0, mode="nearest"))


def _init_pose(init):
    if init is None:
        return np.eye(3), np.zeros(3)
    R, t = init
    return np.asarray(R, np.float64).reshape(3, 3), np.asarray(t, np.float64).reshape(3)


def track_head(detections, cameras, corners_head, init=None, smooth_sigma: float = 0.0,
               max_rms_px: float = 3.0) -> HeadTrack:
    """Head → world pose per frame from chessboard corners seen in any views.

    Parameters
    ----------
    detections : per view, None (never detected) or (T, M, 2) float pixels with NaN in frames
        where the board was not found (raw :func:`detect_chessboard` output; order is settled
        here).
    cameras : list of Camera, one per view.
    corners_head : (M, 3) float head metres.
    init : (R (3, 3), t (3,)) prior for the first frame and the order ambiguity; default the
        rest pose (identity). Later frames use the previous measured pose.
    smooth_sigma : Gaussian temporal smoothing in frames (0 = off).
    max_rms_px : views whose corners reproject worse than this after refinement are dropped
        (wrong detections) and the pose refined again.

    Returns
    -------
    HeadTrack; frames without any detection are interpolated and flagged ``ok=False``.
    Raises ValueError when no view sees the board in any frame.
    """
    if len(detections) != len(cameras):
        raise ValueError(f"{len(detections)} detection arrays for {len(cameras)} cameras")
    T = next((len(d) for d in detections if d is not None), 0)
    if T == 0:
        raise ValueError("the chessboard was not detected in any view: check inner_corners, "
                         "or use track_head_images (model-based alignment needs no corners)")
    P = np.asarray(corners_head, dtype=np.float64)
    R_all, t_all = np.tile(np.eye(3), (T, 1, 1)), np.zeros((T, 3))
    rms, nviews, ok = np.full(T, np.nan), np.zeros(T, int), np.zeros(T, bool)
    R_prior, _ = _init_pose(init)
    for f in range(T):
        obs, cands = {}, []
        for v, det in enumerate(detections):
            if det is None or not np.all(np.isfinite(det[f])):
                continue
            c, R, t, r = orient_corners(det[f], P, cameras[v], R_prior)
            obs[v] = c
            cands.append((r, R, t))
        if not obs:
            continue
        _, R, t = min(cands, key=lambda cd: cd[0])
        R, t, r = refine_pose(obs, cameras, P, R, t)
        per_view = {v: _reprojection_rms(c, P, cameras[v], R, t) for v, c in obs.items()}
        good = {v: obs[v] for v, e in per_view.items() if e <= max_rms_px}
        if good and len(good) < len(obs):
            R, t, r = refine_pose(good, cameras, P, R, t)
        if not good:
            continue
        R_all[f], t_all[f], rms[f], nviews[f], ok[f] = R, t, r, len(good), True
        R_prior = R
    if not ok.any():
        raise ValueError(f"no chessboard detection reprojects within {max_rms_px} px in any "
                         "frame: check corners_head and the camera calibration")
    R_all, t_all = fill_missing_poses(R_all, t_all, ok)
    R_all, t_all = smooth_poses(R_all, t_all, smooth_sigma)
    return HeadTrack(R_all, t_all, rms, nviews, ok)


def track_head_images(frames, cameras, corners_head, inner_corners=(6, 4), init=None,
                      detections=None, min_corner_views: int = 2,
                      min_correlation: float = 0.3, smooth_sigma: float = 0.0) -> HeadTrack:
    """The head-tracking stage from images.

    Frames where OpenCV finds the board in at least ``min_corner_views`` views take the
    corner-based pose (:func:`track_head`); the others are aligned with the board model
    (:func:`~dynhair.preprocess.board_alignment.align_board`) starting from the corner pose,
    or a constant-velocity prediction from the previous frames (``init`` for the first).

    Parameters
    ----------
    frames : sequence over T frames of sequences over views of (H, W, 3) uint8 RGB images
        (or None for a missing image); may be lazy (only ``len`` and indexing are used).
    cameras : list of Camera.
    corners_head : (cols*rows, 3) float head metres; inner_corners : (cols, rows).
    init : (R, t) head → world pose at frame 0 within about half a board square; default the
        rest pose (identity).
    min_correlation : a model-aligned frame counts as measured (``ok``) when the median
        image/template correlation of its views reaches this.
    detections : per view (T, M, 2) float corners with NaN where not found, or None for a
        view; default: run :func:`detect_chessboard` on every image here (the pipeline may
        run it per (view, frame) in parallel and pass the result). Pass ``[None] * V`` for
        model-based alignment only.
    min_corner_views : frames with corners in at least this many views use the corner pose.
    smooth_sigma : Gaussian temporal smoothing in frames (0 = off).

    Returns
    -------
    HeadTrack (``rms_px`` nan in model-aligned frames).
    """
    T, V = len(frames), len(cameras)
    P = np.asarray(corners_head, dtype=np.float64)
    if detections is None:
        detections = [np.full((T, len(P), 2), np.nan, np.float32) for _ in range(V)]
        for f in range(T):
            for v, img in enumerate(frames[f]):
                c = None if img is None else detect_chessboard(img, inner_corners)
                if c is not None and len(c) == len(P):
                    detections[v][f] = c
    det = [np.full((T, len(P), 2), np.nan) if d is None else np.asarray(d, np.float64)
           for d in detections]
    corner_track = None
    if any(np.isfinite(d).all(axis=(1, 2)).any() for d in det):
        try:
            corner_track = track_head(det, cameras, P, init=init)
        except ValueError:  # only wrong detections: rely on model alignment
            corner_track = None
    views_per_frame = sum(np.isfinite(d).all(axis=(1, 2)).astype(int) for d in det)
    R_all, t_all = np.tile(np.eye(3), (T, 1, 1)), np.zeros((T, 3))
    rms, nviews, ok = np.full(T, np.nan), np.zeros(T, int), np.zeros(T, bool)
    history = [_init_pose(init)]
    for f in range(T):
        if corner_track is not None and views_per_frame[f] >= min_corner_views \
                and corner_track.ok[f]:
            R, t = corner_track.R[f], corner_track.t[f]
            rms[f], nviews[f], ok[f] = corner_track.rms_px[f], corner_track.num_views[f], True
        else:
            if corner_track is not None and corner_track.ok[f]:
                R0, t0 = corner_track.R[f], corner_track.t[f]
            elif len(history) >= 2 and f >= 2:  # constant velocity from the last two frames
                (Ra, ta), (Rb, tb) = history[-2], history[-1]
                R0, t0 = Rb @ Ra.T @ Rb, 2 * tb - ta
            else:
                R0, t0 = history[-1]
            try:
                fit = align_board(frames[f], cameras, P, R0, t0, inner_corners)
            except ValueError:
                fit = None
            if fit is not None and np.median(fit.correlation) >= min_correlation:
                R, t = fit.R, fit.t
                nviews[f], ok[f] = len(fit.views), True
            else:
                R, t = R0, t0
        R_all[f], t_all[f] = R, t
        history.append((R, t))
    if ok.any():
        R_all, t_all = fill_missing_poses(R_all, t_all, ok)
    R_all, t_all = smooth_poses(R_all, t_all, smooth_sigma)
    return HeadTrack(R_all, t_all, rms, nviews, ok)


def head_pose_error(R_est, t_est, R_gt, t_gt):
    """Per-frame pose error.

    R_est, R_gt : (T, 3, 3); t_est, t_gt : (T, 3) metres.

    Returns
    -------
    rot_err_deg : (T,) float64 angle of ``R_est @ R_gtᵀ``; trans_err_mm : (T,) float64
    distance between the head origins, millimetres.

    Examples
    --------
    >>> R = np.eye(3)[None]
    >>> rot, mm = head_pose_error(R, np.zeros((1, 3)), R, np.full((1, 3), 0.001))
    >>> float(rot[0]), round(float(mm[0]), 3)
    (0.0, 1.732)
    """
    R_est, R_gt = np.asarray(R_est, np.float64), np.asarray(R_gt, np.float64)
    rel = Rotation.from_matrix(np.einsum("tij,tkj->tik", R_est, R_gt))
    rot = np.degrees(np.linalg.norm(rel.as_rotvec().reshape(-1, 3), axis=1))
    trans = 1000.0 * np.linalg.norm(np.asarray(t_est, np.float64) - np.asarray(t_gt, np.float64),
                                    axis=-1)
    return rot, trans
