"""`dynhair new-capture`: a tiny synthetic capture rebuilt from its own videos, its cameras
and the template head; and the errors for inputs that do not make a capture."""

import json
import shutil

import numpy as np
import pytest
from scipy.spatial import cKDTree

from dynhair.capture import load_capture, write_video
from dynhair.capture.head import head_to_world
from dynhair.newcapture.assemble import NewCaptureError, new_capture
from dynhair.synth import make_capture


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    """A tiny synthetic capture, its views as lossless videos, and its cameras.json."""
    base = tmp_path_factory.mktemp("newcap")
    cap_dir = make_capture(base / "synth", preset="tiny", seed=1, progress=False, workers=1,
                           views=3, frames=3)
    cap = load_capture(cap_dir)
    videos = base / "videos"
    videos.mkdir()
    for v in cap.views:
        write_video(videos / f"{v.name}.mkv", v.source.iter_frames(), fps=cap.fps, lossless=True)
    doc = json.loads((cap_dir / "capture.json").read_text())
    (base / "cameras.json").write_text(json.dumps(doc["views"]))
    return cap, videos, base / "cameras.json", base


def test_rebuilt_capture_loads_and_its_head_lands_on_the_gt_head(rig):
    cap, videos, cameras, base = rig
    out = new_capture(videos, cameras, base / "rebuilt", template_head=True,
                      board={"inner_corners": [6, 4], "square": cap.chessboard["square"]},
                      masks=cap.root / "masks")
    new = load_capture(out)
    assert new.view_names == cap.view_names and new.num_frames == cap.num_frames
    assert new.fps == pytest.approx(cap.fps)
    assert np.array_equal(new.view("cam01").source.read(2), cap.view("cam01").source.read(2))
    assert sum(len(m) for m in new.masks.values()) == sum(len(m) for m in cap.masks.values())
    # head coordinates of the rebuilt capture are the world at frame 0
    R, t = cap.head_pose(0)
    gt = cKDTree(head_to_world(cap.head.vertices.astype(np.float64), R, t))
    d, _ = gt.query(new.head.vertices[new.head.vertices[:, 2] > -0.11])
    assert np.median(d) < 0.003 and np.percentile(d, 90) < 0.006
    corners_gt = head_to_world(np.asarray(cap.chessboard["corners_head"]), R, t)
    assert np.abs(np.asarray(new.chessboard["corners_head"]) - corners_gt).max() < 0.003
    assert 0.2 < len(new.head.scalp_vertices) / len(new.head.vertices) < 0.6


def test_without_a_board_the_head_is_static_and_a_given_head_is_kept(rig):
    cap, videos, cameras, base = rig
    out = new_capture(videos, cameras, base / "given", head=cap.root / "head.obj",
                      scalp=cap.root / "scalp.json")
    new = load_capture(out)
    assert new.chessboard is None and new.head_motion.num_frames == cap.num_frames
    assert np.allclose(new.head_motion.R, np.eye(3)) and np.allclose(new.head_motion.t, 0)
    assert np.array_equal(new.head.scalp_vertices, cap.head.scalp_vertices)


def test_every_mismatch_is_reported_at_once(rig, tmp_path):
    cap, videos, cameras, base = rig
    bad = tmp_path / "videos"
    shutil.copytree(videos, bad)
    (bad / "cam02.mkv").unlink()                                      # a camera without video
    shutil.copy(bad / "cam00.mkv", bad / "cam07.mkv")                 # a video without camera
    frames = list(cap.view("cam01").source.iter_frames())
    write_video(bad / "cam01.mkv", frames[:2], fps=cap.fps, lossless=True)   # fewer frames
    with pytest.raises(NewCaptureError) as e:
        new_capture(bad, cameras, tmp_path / "out", head=cap.root / "head.obj",
                    scalp=cap.root / "scalp.json")
    text = str(e.value)
    assert "cam07.mkv: no camera 'cam07'" in text
    assert "camera 'cam02' has no video" in text
    assert "different frame counts" in text
    assert not (tmp_path / "out").exists()


def test_a_size_other_than_the_calibration_is_an_error(rig, tmp_path):
    cap, videos, cameras, base = rig
    views = json.loads(cameras.read_text())
    views[0]["camera"]["width"] *= 2
    views[0]["camera"]["K"][0][2] *= 2
    (tmp_path / "cameras.json").write_text(json.dumps(views))
    with pytest.raises(NewCaptureError, match="was calibrated at 640×240"):
        new_capture(videos, tmp_path / "cameras.json", tmp_path / "out", template_head=True)


def test_cli_builds_the_capture_and_info_reports_the_head_fit(rig, tmp_path):
    from typer.testing import CliRunner

    from dynhair.cli import app

    cap, videos, cameras, base = rig
    runner = CliRunner()
    res = runner.invoke(app, ["new-capture", str(videos), "--cameras", str(cameras), "-o",
                              str(tmp_path / "cap"), "--head", str(cap.root / "head.obj"),
                              "--scalp", str(cap.root / "scalp.json"), "--masks",
                              str(cap.root / "masks")])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["info", str(tmp_path / "cap"), "-q"])
    assert res.exit_code == 0, res.output
    assert "head fit" in res.output and "mm median" in res.output
    res = runner.invoke(app, ["new-capture", str(videos), "--cameras", str(cameras), "-o",
                              str(tmp_path / "cap2"), "--template-head", "--board", "6-4",
                              "--square", "0.012"])
    assert res.exit_code == 2 and "COLSxROWS" in res.output
