"""``dynhair calibrate`` on synthetic recordings: the cameras within the issue's tolerances,
after one similarity of the whole rig (issue 31)."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from dynhair.calibrate import calibrate_recording, solve_rig, write_cameras_json
from dynhair.calibrate.board import find_board
from dynhair.calibrate.compare import compare_cameras, read_cameras
from dynhair.calibrate.detect import detect_recording
from dynhair.calibrate.recording import open_recording
from dynhair.calibrate.report import format_report
from dynhair.capture.camera import Camera
from dynhair.cli import app
from dynhair.synth import make_capture
from dynhair.synth.presets import get_preset
from dynhair.synth.rig import rig_cameras

runner = CliRunner()


def assert_within_issue_tolerances(cal, truth_json):
    cmp = compare_cameras(cal.names, cal.cameras, *read_cameras(truth_json))
    assert cmp["focal_pct"]["max"] <= 0.5, cmp
    assert cmp["rotation_deg"]["max"] <= 0.3, cmp
    assert cmp["centre_mm"]["max"] <= 3.0, cmp
    assert cmp["centre_mm"]["median"] <= 1.0, cmp
    assert cal.report["rms_px"] <= 0.3
    assert all(r["rms_px"] <= 0.3 for r in cal.report["views"])
    assert abs(cmp["scale"] - 1) < 2e-3   # the board's size gives the scale
    return cmp


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """8 of the rig's views at 640×480, 40 board poses (a few seconds)."""
    root = tmp_path_factory.mktemp("calib") / "rec"
    make_capture(root, preset="calibration", views=8, frames=40, progress=False)
    return root


@pytest.fixture(scope="module")
def small_detections(small):
    board = find_board(small)
    return board, detect_recording(open_recording(small), board, progress=False)


@pytest.fixture(scope="module")
def small_calibration(small_detections):
    return solve_rig(*small_detections[::-1])


def test_recovers_the_rig(small, small_calibration):
    assert small_calibration.names == [f"cam{i:02d}" for i in range(8)]
    assert_within_issue_tolerances(small_calibration, small / "capture.json")
    assert small_calibration.report["bundle"]["converged"]


def test_joint_adjustment_beats_opencv_per_camera(small, small_detections, small_calibration):
    board, det = small_detections
    alone = solve_rig(det, board, bundle=False)
    truth = read_cameras(small / "capture.json")
    joint = compare_cameras(small_calibration.names, small_calibration.cameras, *truth)
    single = compare_cameras(alone.names, alone.cameras, *truth)
    for key in ("focal_pct", "rotation_deg", "centre_mm"):
        assert joint[key]["max"] < single[key]["max"]


def test_world_is_the_board_in_the_reference_frame(small, small_calibration):
    rep = small_calibration.report
    k = int(np.flatnonzero(small_calibration.frames == rep["world_frame"])[0])
    assert np.allclose(small_calibration.board_R[k], np.eye(3))
    assert np.allclose(small_calibration.board_t[k], 0)
    gt = json.loads((small / "gt" / "board_poses.json").read_text())
    # true board → world of that frame maps the calibrated world onto the true one
    Rb, tb = np.array(gt["R"][rep["world_frame"]]), np.array(gt["t"][rep["world_frame"]])
    truth = read_cameras(small / "capture.json")[1]
    centres = np.array([c.center for c in small_calibration.cameras]) @ Rb.T + tb
    assert np.abs(centres - [c.center for c in truth]).max() < 3e-3


def test_cameras_json_is_the_views_list_of_a_capture(small_calibration, tmp_path):
    path = write_cameras_json(tmp_path / "cameras.json", small_calibration)
    views = json.loads(path.read_text())
    assert [v["name"] for v in views] == small_calibration.names
    assert set(views[0]) == {"name", "camera"}
    cam = Camera.from_dict(views[0]["camera"])
    assert np.allclose(cam.K, small_calibration.cameras[0].K)
    report = json.loads((tmp_path / "cameras.report.json").read_text())
    assert {r["name"] for r in report["views"]} == set(small_calibration.names)
    assert all(r["sightings"] > 5 and not r["weak"] for r in report["views"])


def test_cli_writes_cameras_and_prints_the_report(small, tmp_path):
    out = tmp_path / "cameras.json"
    res = runner.invoke(app, ["calibrate", str(small), "-o", str(out), "--quiet", "--step", "2",
                              "--truth", str(small / "capture.json")])
    assert res.exit_code == 0, res.output
    assert "RMS" in res.output and "centre mm" in res.output and "cam07" in res.output
    assert len(json.loads(out.read_text())) == 8
    assert (tmp_path / "cameras.report.json").is_file()


def test_calibration_preset_films_the_capture_presets_cameras():
    """--preset calibration with another preset's views, size and seed: its very cameras."""
    for preset, seed in (("demo", 0), ("demo", 3), ("standard", 1)):
        cfg = get_preset(preset)
        rig = get_preset("calibration").with_overrides(views=cfg.views, width=cfg.width,
                                                       height=cfg.height,
                                                       distortion=cfg.distortion)
        for a, b in zip(rig_cameras(cfg, seed), rig_cameras(rig, seed), strict=True):
            assert a.to_dict() == b.to_dict()


def test_calibration_recording_writes_its_true_cameras(small):
    cfg = get_preset("calibration").with_overrides(views=8, frames=40)
    names, cams = read_cameras(small / "capture.json")
    assert [c.to_dict() for c in cams] == [c.to_dict() for c in rig_cameras(cfg, 0)]
    assert json.loads((small / "board.json").read_text())["type"] == "charuco"


@pytest.mark.slow  # the issue's bar on the whole 21-view rig (~1 min on one core)
def test_recovers_the_paper_rig(tmp_path):
    root = tmp_path / "rec"
    make_capture(root, preset="calibration", progress=False)
    cal = calibrate_recording(root, progress=False)
    assert len(cal.cameras) == 21
    assert_within_issue_tolerances(cal, root / "capture.json")


def test_weakly_connected_view_is_flagged(small_detections):
    board, det = small_detections
    from dynhair.calibrate.detect import Detections

    own = det.of_view(7)
    others = {s.frame for s in det.sightings if s.view != 7}
    shared = [s for s in own if s.frame in others][:5]   # cam07 keeps 5 shared frames
    alone = [s for s in own if s.frame not in others]
    kept = [s for s in det.sightings if s.view != 7] + shared + alone
    cal = solve_rig(Detections(det.names, det.sizes, det.frames_looked, kept), board)
    assert cal.report["weak"] == ["cam07"]
    assert "weakly connected" in format_report(cal.report)


def test_world_frame_can_be_chosen(small_detections, small_calibration):
    board, det = small_detections
    frame = int(small_calibration.frames[3])
    cal = solve_rig(det, board, world_frame=frame)
    assert cal.report["world_frame"] == frame
    k = int(np.flatnonzero(cal.frames == frame)[0])
    assert np.allclose(cal.board_R[k], np.eye(3)) and np.allclose(cal.board_t[k], 0)
    # the same rig, in another frame
    cmp = compare_cameras(cal.names, cal.cameras, small_calibration.names,
                          small_calibration.cameras)
    assert cmp["centre_mm"]["max"] < 0.05 and cmp["rotation_deg"]["max"] < 0.01
    with pytest.raises(ValueError, match="no view saw the board in that frame"):
        solve_rig(det, board, world_frame=10_000)
