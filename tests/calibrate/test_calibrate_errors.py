"""Bad input to ``dynhair calibrate`` gets a message naming the view or file and a fix."""

import json

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from dynhair.calibrate import BoardError, CalibrationError, RecordingError, solve_rig
from dynhair.calibrate.board import Board, board_from_options
from dynhair.calibrate.detect import Detections, Sighting, detect_corners, detect_recording
from dynhair.calibrate.recording import open_recording
from dynhair.capture.video import write_video
from dynhair.capture.views import FrameReadError
from dynhair.cli import app
from dynhair.synth.calibration import BOARD, board_poses, render_board
from dynhair.synth.presets import get_preset
from dynhair.synth.rig import rig_cameras

runner = CliRunner()


def _frames(view: int, n: int = 3, size=(320, 240)):
    """A few rendered board frames of one view of the demo-sized rig, uint8 grey."""
    cams = rig_cameras(get_preset("calibration").with_overrides(views=6, width=size[0],
                                                                 height=size[1]), 0)
    R, t = board_poses(24, 1)
    tex, origin = BOARD.texture(3.0)
    tex = tex.astype(np.float32) / 255
    out = [render_board(cams[view], R[f], t[f], tex, origin, 3000.0) for f in range(n)]
    return [np.clip(g * 255, 0, 255).astype(np.uint8) for g in out]


def _image_folder(root, name, frames):
    (root / name).mkdir(parents=True)
    for k, g in enumerate(frames):
        cv2.imwrite(str(root / name / f"{k:04d}.png"), g)


def test_no_board_found_names_the_view_and_the_frames_looked_at(tmp_path):
    _image_folder(tmp_path, "camA", [np.full((240, 320), 90, np.uint8)] * 3)
    _image_folder(tmp_path, "camB", [np.full((240, 320), 90, np.uint8)] * 3)
    det = detect_recording(open_recording(tmp_path), BOARD, progress=False)
    with pytest.raises(CalibrationError, match=r"no board found in view\(s\) camA \(3 frames "
                                               r"looked at\), camB .*--squares"):
        solve_rig(det, BOARD)


def test_view_never_seen_with_the_others_is_named():
    rng = np.random.default_rng(0)
    ids = np.arange(24)

    def sighting(v, f):
        return Sighting(v, f, ids, rng.uniform(0, 300, (24, 2)))

    # cam02 saw the board only in frames the others did not
    s = [sighting(v, f) for v in (0, 1) for f in range(6)] + [sighting(2, f) for f in range(10, 16)]
    det = Detections(["cam00", "cam01", "cam02"], [(320, 240)] * 3, [16] * 3, s)
    with pytest.raises(CalibrationError, match="never seen by these views in the same frame as "
                                               "the others: cam02"):
        solve_rig(det, BOARD)


def test_too_few_sightings_is_named():
    s = [Sighting(v, f, np.arange(24), np.zeros((24, 2))) for v in (0, 1) for f in range(2)]
    det = Detections(["a", "b"], [(320, 240)] * 2, [9, 9], s)
    with pytest.raises(CalibrationError, match="view a: the board was found in 2 frame"):
        solve_rig(det, BOARD)


def test_frames_of_different_sizes_in_a_view(tmp_path):
    frames = _frames(1)
    _image_folder(tmp_path, "cam00", frames)
    _image_folder(tmp_path, "cam01", frames)
    cv2.imwrite(str(tmp_path / "cam01" / "0002.png"), cv2.resize(frames[2], (160, 120)))
    with pytest.raises(RecordingError, match="view cam01: frame 2 is 160x120, frame 0 is 320x240"):
        detect_recording(open_recording(tmp_path), BOARD, progress=False)


def test_unreadable_frame_names_the_file(tmp_path):
    _image_folder(tmp_path, "cam00", _frames(1, 2))
    _image_folder(tmp_path, "cam01", _frames(1, 2))
    (tmp_path / "cam01" / "0001.png").write_bytes(b"not a png")
    with pytest.raises(FrameReadError, match=r"view cam01, frame 1: .*0001.png"):
        detect_recording(open_recording(tmp_path), BOARD, progress=False)


def test_folder_of_videos_is_a_recording(tmp_path):
    frames = [np.repeat(g[:, :, None], 3, axis=2) for g in _frames(2, 3)]
    for name in ("left", "right"):
        write_video(tmp_path / f"{name}.mkv", frames, fps=30, lossless=True)
    det = detect_recording(open_recording(tmp_path), BOARD, progress=False)
    assert det.names == ["left", "right"] and det.frames_looked == [3, 3]
    assert len(det.of_view(0)) == len(det.of_view(1)) > 0


def test_recording_problems(tmp_path):
    with pytest.raises(RecordingError, match="no such folder"):
        open_recording(tmp_path / "missing")
    _image_folder(tmp_path, "only", _frames(0, 1))
    with pytest.raises(RecordingError, match="found 1 view"):
        open_recording(tmp_path)


def test_board_options():
    with pytest.raises(BoardError, match="--square-mm is needed"):
        board_from_options(squares="7x5", marker_mm=30)
    with pytest.raises(BoardError, match="one even and one odd"):
        board_from_options(chessboard="8x6", square_mm=20)
    with pytest.raises(BoardError, match="COLUMNSxROWS"):
        board_from_options(squares="seven", square_mm=50, marker_mm=37)
    with pytest.raises(BoardError, match="unknown ArUco dictionary"):
        Board.charuco((7, 5), 50, 37, "DICT_9X9_1")
    with pytest.raises(BoardError, match="give one of"):
        board_from_options(squares="7x5", chessboard="9x6", square_mm=20)


def test_cli_without_a_board_description_says_how_to_give_one(tmp_path):
    _image_folder(tmp_path, "a", _frames(0, 1))
    _image_folder(tmp_path, "b", _frames(1, 1))
    res = runner.invoke(app, ["calibrate", str(tmp_path), "-o", str(tmp_path / "c.json")])
    assert res.exit_code == 2
    assert "no board described" in res.output and "--chessboard 9x6" in res.output


def test_chessboard_corners_keep_their_order_when_the_board_is_turned():
    board = Board.chessboard((9, 6), square_mm=20)
    tex, origin = board.texture(px_per_mm=1.0, margin_squares=1.0)
    tex = cv2.GaussianBlur(tex, (0, 0), 0.7)
    ids, uv = detect_corners(tex, board)
    assert np.allclose(uv[0], [origin, origin], atol=0.3)
    h, w = tex.shape
    ids2, uv2 = detect_corners(np.ascontiguousarray(tex[::-1, ::-1]), board)
    assert np.allclose(uv2[0], [w - 1 - origin, h - 1 - origin], atol=0.3)   # the same corner
    assert json.dumps(board.to_dict()) == json.dumps(Board.from_dict(board.to_dict()).to_dict())


def test_bad_step_and_distortion_model_fail_before_detection(tmp_path):
    from dynhair.calibrate import calibrate_recording

    with pytest.raises(RecordingError, match="step ≥ 1"):
        calibrate_recording(tmp_path, BOARD, step=0)
    with pytest.raises(CalibrationError, match="distortion model 'k9'"):
        calibrate_recording(tmp_path, BOARD, model="k9")
