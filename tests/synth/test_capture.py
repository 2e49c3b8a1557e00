"""The assembled synthetic capture: valid format, deterministic, GT consistent with the images."""

import hashlib
import json

import cv2
import numpy as np
import pytest

from dynhair.capture import load_capture, read_gt_visibility
from dynhair.synth import make_capture
from dynhair.synth.capture import sample_times
from dynhair.synth.presets import SynthConfig, get_preset

TINY = dict(views=3, frames=3, strands=400, width=160, height=120)


def _digest(root):
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.is_file() and p.suffix in (".png", ".npz", ".json", ".obj") and p.name != "synth.json":
            h.update(p.relative_to(root).as_posix().encode())
            h.update(p.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth") / "cap"
    make_capture(root, preset="tiny", seed=3, progress=False, workers=1, **TINY)
    return root


def test_capture_is_valid_and_complete(tiny):
    cap = load_capture(tiny)
    assert cap.num_frames == 3 and len(cap.views) == 3
    gt = cap.load_ground_truth()
    assert gt.shape[:2] == (3, 400) and np.isfinite(gt).all()
    assert cap.head_motion is not None and len(cap.head_motion.R) == 3
    assert cap.chessboard["inner_corners"] == [6, 4]
    assert (tiny / "contact_sheet.png").exists()
    assert all((tiny / "previews" / f"{v}.mp4").stat().st_size > 0 for v in cap.view_names)
    assert not list(tiny.parent.glob("cap.partial-*"))  # built elsewhere, renamed at the end
    info = json.loads((tiny / "synth.json").read_text())
    assert info["simulation"]["max_length_error"] < 0.01


def test_first_frame_shows_the_rest_pose(tiny):
    R, t = load_capture(tiny).head_pose(0)
    assert np.allclose(R, np.eye(3), atol=1e-5) and np.allclose(t, 0, atol=1e-6)


def test_roots_follow_the_head(tiny):
    cap = load_capture(tiny)
    rest = np.load(tiny / "gt" / "rest_strands.npz")["roots"]
    gt = cap.load_ground_truth()
    for f in range(cap.num_frames):
        R, t = cap.head_pose(f)
        assert np.abs(gt[f, :, 0] - (rest @ R.T + t)).max() < 1e-4


def test_visible_gt_points_fall_on_rendered_hair(tiny):
    cap = load_capture(tiny)
    gt = cap.load_ground_truth()
    shares = []
    for v in cap.views:
        vis = read_gt_visibility(tiny, v.name)
        assert vis.shape == gt.shape[:3]
        for f in range(cap.num_frames):
            uv, _ = v.camera.project(gt[f].reshape(-1, 3))
            px = np.round(uv[vis[f].ravel()]).astype(int)
            cov = cv2.imread(str(tiny / "gt" / "masks" / v.name / f"{f:04d}.png"), 0)
            shares.append(np.mean(cov[px[:, 1], px[:, 0]] > 0))
    assert np.mean(shares) > 0.9
    # and not everything is visible: the head and nearer hair occlude
    assert 0.02 < np.mean([read_gt_visibility(tiny, v).mean() for v in cap.view_names]) < 0.9


@pytest.mark.slow  # two more syntheses of the tiny capture
def test_same_seed_same_capture_other_seed_differs(tiny, tmp_path):
    again = tmp_path / "again"
    make_capture(again, preset="tiny", seed=3, progress=False, workers=2, **TINY)
    assert _digest(again) == _digest(tiny)
    other = tmp_path / "other"
    make_capture(other, preset="tiny", seed=4, progress=False, workers=1, **TINY)
    assert _digest(other) != _digest(tiny)


def test_refuses_to_overwrite(tiny):
    with pytest.raises(FileExistsError, match="overwrite"):
        make_capture(tiny, preset="tiny", progress=False)


@pytest.mark.slow  # 12-view 640x480 synthesis; preprocess tests detect rendered boards
def test_chessboard_detected_in_front_view(tmp_path):
    root = tmp_path / "board"
    make_capture(root, preset="tiny", seed=0, progress=False, workers=1, views=12, frames=1,
                 strands=300, width=640, height=480)
    cap = load_capture(root)
    found = 0
    for name in (cap.view_names[0], cap.view_names[-1]):  # ±45° from the face
        img = cv2.cvtColor(cap.view(name).source.read(0), cv2.COLOR_RGB2GRAY)
        ok, _ = cv2.findChessboardCorners(img, (6, 4))
        found += ok
    assert found >= 1


def test_sample_times_strictly_increase_with_open_shutter():
    cfg = SynthConfig(frames=4, blur_samples=5, shutter=1.0)
    t = sample_times(cfg)
    assert len(t) == 20 and np.all(np.diff(t) > 0)
    assert np.allclose(t[2::5], cfg.lead_in_s + np.arange(4) / cfg.fps)  # middle = frame time


def test_config_errors_are_clear():
    with pytest.raises(ValueError, match="blur_samples"):
        get_preset("demo").with_overrides(blur_samples=2)
    with pytest.raises(ValueError, match="unknown synth option"):
        get_preset("demo").with_overrides(colour="red")
    with pytest.raises(ValueError, match="unknown preset"):
        get_preset("nope")
