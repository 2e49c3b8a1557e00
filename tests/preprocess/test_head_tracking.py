"""Head tracking from a face-mounted chessboard (dynhair.preprocess.head_tracking)."""

import json

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dynhair.capture.camera import Camera
from dynhair.preprocess.board_alignment import align_board, board_frame
from dynhair.preprocess.head_tracking import (
    check_head_inputs,
    detect_chessboard,
    fill_missing_poses,
    head_pose_error,
    orient_corners,
    track_head,
    track_head_images,
)
from shared_data import SHARED_DATA, needs_shared

BLENDER_DEV = SHARED_DATA / "blender_dev"
COLS, ROWS, SQUARE = 6, 4, 0.012


def board_corners_head():
    """(24, 3) inner corners on the face (y = -0.098), row by row, like blender_dev."""
    x = (np.arange(COLS) - (COLS - 1) / 2) * SQUARE
    z = -(np.arange(ROWS) - (ROWS - 1) / 2) * SQUARE
    X, Z = np.meshgrid(x, z)
    return np.stack([X.ravel(), np.full(X.size, -0.098), Z.ravel()], 1)


def rig(n=3, width=640, height=480, dist=None):
    """Cameras in front of the face, spread over ±40° azimuth, 0.8 m away."""
    cams = []
    for k, az in enumerate(np.radians(np.linspace(-40, 40, n))):
        eye = [0.8 * np.sin(az), -0.8 * np.cos(az), 0.05 + 0.05 * k]
        cams.append(Camera.look_at(eye, [0, -0.05, 0], [0, 0, 1], width, height, 45,
                                   dist=dist))
    return cams


def motion(T):
    """Smooth head motion: a nod and a turn with some drift, head → world."""
    s = np.linspace(0, 1, T)
    rv = np.stack([0.25 * np.sin(2 * s), -0.15 * s, 0.1 * np.sin(3 * s)], 1)
    t = np.stack([0.01 * s, -0.005 * s, 0.02 * np.sin(2 * s)], 1)
    return Rotation.from_rotvec(rv).as_matrix(), t


def render_board(cam, R, t, ppsq=24, margin=1.0, seed=0):
    """(H, W, 3) uint8 image of the board (dark square before corner 0) posed by (R, t)."""
    C = board_corners_head()
    origin, u, v, _, sq = board_frame(C, (COLS, ROWS))
    n = COLS + 1 + 2 * margin, ROWS + 1 + 2 * margin
    tex = np.full((int(n[1] * ppsq), int(n[0] * ppsq)), 235, np.uint8)
    for r in range(ROWS + 1):
        for c in range(COLS + 1):
            if (r + c) % 2 == 0:
                y0, x0 = int((r + margin) * ppsq), int((c + margin) * ppsq)
                tex[y0:y0 + ppsq, x0:x0 + ppsq] = 25
    # texture pixel centre i ↔ board coordinate (i + 0.5) / ppsq - 1 - margin squares
    S = np.array([[1 / ppsq, 0, 0.5 / ppsq - 1 - margin],
                  [0, 1 / ppsq, 0.5 / ppsq - 1 - margin], [0, 0, 1]])
    Rc, tc = cam.R @ R, cam.R @ t + cam.t
    Hm = cam.K @ np.stack([Rc @ u * sq, Rc @ v * sq, Rc @ origin + tc], 1) @ S
    size = (cam.width, cam.height)
    warped = cv2.warpPerspective(tex, Hm, size, flags=cv2.INTER_AREA)
    cover = cv2.warpPerspective(np.ones_like(tex), Hm, size, flags=cv2.INTER_NEAREST)
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:cam.height, 0:cam.width]
    bg = 110 + 40 * np.sin(xx / 37.0) * np.cos(yy / 23.0)
    img = np.where(cover > 0, warped, bg) + rng.normal(0, 3, bg.shape)
    return np.repeat(np.clip(img, 0, 255).astype(np.uint8)[..., None], 3, axis=2)


def project_track(cams, R, t, noise_px, seed=0):
    C = board_corners_head()
    rng = np.random.default_rng(seed)
    return [np.stack([cam.project(C @ R[f].T + t[f])[0] for f in range(len(t))])
            + rng.normal(0, noise_px, (len(t), len(C), 2)) for cam in cams]


def test_synthetic_track_recovers_pose():
    """Known pose, corners through 3 cameras (one distorted), 0.3 px noise, some detections
    reported in reverse (180°) order: pose within 0.5° and 1 mm.

    720p as in the paper; the error is noise-limited (0 px noise → 0 error) and scales with
    1 / focal length: 640x480 gives about 0.5° max for the same 12 mm squares."""
    T = 8
    cams = rig(3, 1280, 720)
    cams[2] = Camera(cams[2].width, cams[2].height, cams[2].K, cams[2].R, cams[2].t,
                     [-0.1, 0.02, 0.001, -0.001, 0])
    R, t = motion(T)
    det = project_track(cams, R, t, noise_px=0.3)
    det[1][::2] = det[1][::2, ::-1]  # OpenCV's half-turn ambiguity
    det0 = [d.copy() for d in det]
    track = track_head(det, cams, board_corners_head())
    rot, trans = head_pose_error(track.R, track.t, R, t)
    assert track.ok.all() and (track.num_views == 3).all()
    assert rot.max() < 0.5 and trans.max() < 1.0, (rot, trans)
    assert np.nanmax(track.rms_px) < 1.0
    for a, b in zip(det, det0):
        np.testing.assert_array_equal(a, b)  # inputs untouched


def test_missing_frames_are_interpolated_and_flagged():
    T = 9
    cams = rig(2)
    R, t = motion(T)
    det = project_track(cams, R, t, noise_px=0.1)
    for d in det:
        d[4] = np.nan          # no view sees the board in frame 4
    det[1][6] = np.nan         # one view misses frame 6
    track = track_head(det, cams, board_corners_head(), smooth_sigma=0)
    assert list(track.ok) == [True] * 4 + [False] + [True] * 4
    assert track.num_views[6] == 1 and track.num_views[4] == 0
    rot, trans = head_pose_error(track.R, track.t, R, t)
    assert rot[4] < 1.0 and trans[4] < 2.0  # slerp of a smooth motion


def test_fill_missing_holds_ends():
    R, t = motion(5)
    ok = np.array([False, True, False, True, False])
    R2, t2 = fill_missing_poses(R, t, ok)
    np.testing.assert_allclose(R2[0], R[1]) and np.testing.assert_allclose(t2[4], t[3])
    with pytest.raises(ValueError, match="no frame"):
        fill_missing_poses(R, t, np.zeros(5, bool))


def test_detect_and_orient_rendered_board():
    """Rendered board: OpenCV corners sub-pixel and in the right order; the multi-view pose
    from them within 0.5° / 1 mm (a single view's PnP is much weaker: a few degrees)."""
    cams = rig(3)
    R, t = motion(6)
    C = board_corners_head()
    frames = (0, 5)
    det = [np.full((len(frames), len(C), 2), np.nan) for _ in cams]
    for v, cam in enumerate(cams):
        for k, f in enumerate(frames):
            corners = detect_chessboard(render_board(cam, R[f], t[f], seed=k), (COLS, ROWS))
            assert corners is not None and corners.shape == (24, 2)
            assert corners.dtype == np.float32
            oriented, Rv, tv, rms = orient_corners(corners, C, cam)
            truth = cam.project(C @ R[f].T + t[f])[0]
            assert np.abs(oriented - truth).max() < 0.5  # right order, sub-pixel
            assert _angle_deg(Rv, R[f]) < 10.0 and rms < 0.5
            det[v][k] = corners
    track = track_head(det, cams, C)
    rot, trans = head_pose_error(track.R, track.t, R[list(frames)], t[list(frames)])
    assert rot.max() < 0.5 and trans.max() < 1.0, (rot, trans)
    blank = np.full((240, 320, 3), 128, np.uint8)
    assert detect_chessboard(blank) is None


def _angle_deg(Ra, Rb):
    return np.degrees(np.linalg.norm(Rotation.from_matrix(Ra @ Rb.T).as_rotvec()))


def test_model_alignment_without_corners():
    """Board model fitted to images from a start 1.5° / 3 mm off: back within 0.3° / 0.5 mm."""
    cams = rig(3)
    R, t = motion(4)
    f = 3
    images = [render_board(cam, R[f], t[f], seed=k) for k, cam in enumerate(cams)]
    R0 = Rotation.from_rotvec([0.02, -0.015, 0.01]).as_matrix() @ R[f]
    t0 = t[f] + [0.002, -0.002, 0.0015]
    fit = align_board(images, cams, board_corners_head(), R0, t0)
    rot, trans = head_pose_error(fit.R[None], fit.t[None], R[f:f + 1], t[f:f + 1])
    assert rot[0] < 0.3 and trans[0] < 0.5, (rot, trans)
    assert fit.views == [0, 1, 2] and np.all(fit.correlation > 0.9)


def test_track_head_images_mixes_corners_and_model():
    """Frames 0 and 2 detected in all views → corner poses; frame 1 has the board only in one
    (other images missing) → model alignment from the corner prior; all within 0.5° / 1 mm."""
    cams = rig(3)
    R, t = motion(3)
    frames = [[render_board(cam, R[f], t[f], seed=f) for cam in cams] for f in range(3)]
    frames[1][0] = frames[1][2] = None
    track = track_head_images(frames, cams, board_corners_head(), (COLS, ROWS))
    rot, trans = head_pose_error(track.R, track.t, R, t)
    assert track.ok.all() and list(track.num_views) == [3, 1, 3]
    assert np.isfinite(track.rms_px[[0, 2]]).all() and np.isnan(track.rms_px[1])
    assert rot.max() < 0.5 and trans.max() < 1.0, (rot, trans)


def test_clear_errors():
    with pytest.raises(ValueError, match="no chessboard and no head_motion.json"):
        check_head_inputs(None, None)
    assert check_head_inputs({"corners_head": [[0, 0, 0]]}, None) == "chessboard"
    assert check_head_inputs(None, object()) == "head_motion"
    cams = rig(2)
    with pytest.raises(ValueError, match="not detected in any view"):
        track_head([None, None], cams, board_corners_head())
    with pytest.raises(ValueError, match="2 detection arrays for 3 cameras"):
        track_head([None, None], rig(3), board_corners_head())


def _blender_dev():
    doc = json.loads((BLENDER_DEV / "capture.json").read_text())
    cams = [Camera.from_dict(v["camera"]) for v in doc["views"]]
    gt = json.loads((BLENDER_DEV / doc["head_motion"]).read_text())["frames"]
    R_gt = np.array([g["R"] for g in gt])
    t_gt = np.array([g["t"] for g in gt])
    frames = [[cv2.imread(str(BLENDER_DEV / (v["frames"] % f)))[..., ::-1].copy()
               for v in doc["views"]] for f in range(doc["frames"])]
    return doc, cams, frames, R_gt, t_gt


@pytest.mark.slow  # Cycles capture; synthetic tracking tests cover the code
@needs_shared(BLENDER_DEV)
def test_blender_dev_head_track():
    """Cycles render: the fringe hides the board's inner corners, OpenCV finds the board in no
    frame of any view (checked in one frame here to stay fast); model alignment tracks it.
    Measured over all 16 frames: rotation error median 0.43°, max 0.57°; translation median
    1.5 mm, max 1.8 mm (0.6 mm median when cx, cy are shifted by -0.5 px, see report)."""
    doc, cams, frames, R_gt, t_gt = _blender_dev()
    C = np.asarray(doc["chessboard"]["corners_head"])
    inner = tuple(doc["chessboard"]["inner_corners"])
    found = [detect_chessboard(img, inner) is not None for img in frames[0]]
    assert not any(found)  # if this starts failing, the corner path is exercised: good news
    track = track_head_images(frames, cams, C, inner, detections=[None] * len(cams))
    rot, trans = head_pose_error(track.R, track.t, R_gt, t_gt)
    assert track.ok.all() and (track.num_views >= 2).all()
    assert np.median(rot) < 0.7 and rot.max() < 1.0, rot
    assert np.median(trans) < 2.5 and trans.max() < 3.0, trans
