"""Writing and loading capture folders, the head, ground truth, masks, describe_capture."""

import json

import numpy as np
import pytest

from dynhair.capture import (
    Capture,
    CaptureError,
    Head,
    HeadMotion,
    describe_capture,
    head_to_world,
    load_capture,
    read_head_motion_json,
    read_obj,
    read_scalp_json,
    write_capture_json,
    write_head_motion_json,
    write_obj,
    write_scalp_json,
)
from dynhair.capture.testing import make_tiny_capture
from shared_data import SHARED_DATA, needs_shared

BLENDER_DEV = SHARED_DATA / "blender_dev"


def test_tiny_capture_round_trip(tmp_path):
    root = make_tiny_capture(tmp_path, views=3, frames=5, size=(40, 30))
    cap = load_capture(root)
    assert isinstance(cap, Capture)
    assert cap.fps == 120 and cap.num_frames == 5 and cap.view_names == ["cam00", "cam01", "cam02"]
    assert cap.duration == pytest.approx(5 / 120)
    v = cap.view("cam01")
    assert v.camera.width == 40 and v.source.size == (40, 30)
    f3 = v.source.read(3)
    assert f3.shape == (30, 40, 3) and f3.dtype == np.uint8 and f3[0, 0, 0] == 3
    # frames are the shifted texture: frame 4 is frame 1 rolled by 3 (away from pixel 0,0)
    np.testing.assert_array_equal(np.roll(v.source.read(1), 3, axis=1)[1:], v.source.read(4)[1:])
    with pytest.raises(KeyError, match="cam00, cam01, cam02"):
        cap.view("nope")
    assert cap.head.vertices.dtype == np.float32 and cap.head.vertices.shape == (162, 3)
    assert np.all(cap.head.scalp_points[:, 2] > 0.02) and cap.head.parting_line.shape == (6, 3)
    R, t = cap.head_pose(2)
    np.testing.assert_allclose(np.degrees(np.arccos((np.trace(R) - 1) / 2)), 4.0)
    # a point riding on the head, carried from frame 1 to 3 by the relative motion
    (R1, t1), (R3, t3) = cap.head_pose(1), cap.head_pose(3)
    on_head = np.array([0.01, -0.02, 0.05])
    Rr, Tr = cap.head_motion_between(1, 3)
    np.testing.assert_allclose(Rr @ (R1 @ on_head + t1) + Tr, R3 @ on_head + t3, atol=1e-12)
    assert cap.chessboard["inner_corners"] == [4, 3]
    gt = cap.load_ground_truth()
    assert gt.shape == (5, 4, 5, 3) and gt.dtype == np.float32
    assert cap.load_ground_truth(1, 3).shape == (2, 4, 5, 3)
    m = cap.load_mask("cam00", 0)
    assert m.shape == (30, 40) and m.dtype == bool and 0 < m.mean() < 0.5
    with pytest.raises(KeyError, match="cam00:0"):
        cap.load_mask("cam01", 0)


def test_video_capture_loads_same_frames(tmp_path):
    png = load_capture(make_tiny_capture(tmp_path / "png", views=2, frames=4))
    mkv = load_capture(make_tiny_capture(tmp_path / "mkv", views=2, frames=4, video=True))
    for a, b in zip(png.views, mkv.views):
        for t in (3, 0, 2):
            np.testing.assert_array_equal(a.source.read(t), b.source.read(t))


def test_write_capture_json_paths_and_atomicity(tmp_path):
    root = make_tiny_capture(tmp_path, views=1, frames=2)
    doc = json.loads((root / "capture.json").read_text())
    assert doc["head_motion"] == "head_motion.json"  # absolute paths made relative
    assert doc["masks"] == {"cam00": {"0": "masks/cam00_0000.png"}}
    assert not [p for p in root.iterdir() if p.name.startswith(".")]  # no temp files left
    with pytest.raises(ValueError, match="exactly one"):
        write_capture_json(root, fps=30, num_frames=2, views=[{"name": "a"}],
                           head={"mesh": "head.obj", "scalp_vertices": "scalp.json"})
    # extra keys are kept and reported as unknown by describe
    write_capture_json(root, fps=120, num_frames=2,
                       views=[{k: v for k, v in doc["views"][0].items()}],
                       head={"mesh": "head.obj", "scalp_vertices": "scalp.json"},
                       extra={"notes": "take 3"})
    cap = load_capture(root)
    assert cap.extra == {"notes": "take 3"} and cap.head.parting_line.shape == (0, 3)
    assert "notes" in describe_capture(cap)


def test_obj_keeps_vertex_order_across_uv_seams(tmp_path):
    (tmp_path / "seam.obj").write_text(
        "v 0 0 0\nv 9 9 9\nv 1 0 0\nv 1 1 0\nv 0 1 0\n"
        "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvt .5 .5\n"
        "f 1/5 3/4 4/3 5/2\nf 4/1 3/2 2/3\n")
    v, f = read_obj(tmp_path / "seam.obj")
    np.testing.assert_array_equal(v[:, 0], [0, 9, 1, 1, 0])  # unreferenced and seam vertices kept
    np.testing.assert_array_equal(f, [[0, 2, 3], [3, 4, 0], [3, 2, 1]])
    write_obj(tmp_path / "out.obj", v, f)
    v2, f2 = read_obj(tmp_path / "out.obj")
    np.testing.assert_array_equal(v2, v)
    np.testing.assert_array_equal(f2, f)
    with pytest.raises(ValueError, match="cannot read mesh|no vertices"):
        (tmp_path / "bad.obj").write_text("hello\n")
        read_obj(tmp_path / "bad.obj")


def test_head_files_round_trip(tmp_path):
    write_scalp_json(tmp_path / "s.json", np.array([3, 1, 4]))
    np.testing.assert_array_equal(read_scalp_json(tmp_path / "s.json"), [3, 1, 4])
    rng = np.random.default_rng(0)
    R = np.stack([np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(4)])
    t = rng.normal(size=(4, 3))
    write_head_motion_json(tmp_path / "m.json", R, t)
    m = read_head_motion_json(tmp_path / "m.json")
    np.testing.assert_array_equal(m.R, R)
    np.testing.assert_array_equal(m.t, t)
    p = rng.normal(size=(5, 3)).astype(np.float32)
    w = m.to_world(p, 2)
    assert w.dtype == np.float32
    np.testing.assert_allclose(w, p @ R[2].T + t[2], rtol=1e-5, atol=1e-6)
    assert head_to_world(p.astype(np.float64), R[0], t[0]).dtype == np.float64
    np.testing.assert_array_equal(HeadMotion.identity(3).R[1], np.eye(3))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        head_to_world(np.zeros((3, 2)), np.eye(3), np.zeros(3))
    h = Head(np.zeros((4, 3)), [[0, 1, 2]], [1, 2])
    assert h.parting_line.shape == (0, 3) and h.scalp_points.shape == (2, 3)


def test_describe_lists_what_is_missing(tmp_path):
    full = describe_capture(make_tiny_capture(tmp_path / "a", views=2, frames=3))
    assert "missing" not in full
    bare = describe_capture(make_tiny_capture(
        tmp_path / "b", views=2, frames=3, video=True, masks=False, head_motion=False,
        chessboard=False, ground_truth=False, distortion=True))
    for needle in ("2 MKV videos", "distortion   yes: cam00, cam01", "3 frames at 120 fps",
                   "GMM hair segmentation needs 1–3 painted hair masks",
                   "head is assumed static", "no ground truth → no evaluation"):
        assert needle in bare, bare
    tracked = describe_capture(make_tiny_capture(tmp_path / "c", views=1, frames=2,
                                                 head_motion=False))
    assert "tracked from the chessboard" in tracked
    with pytest.raises(CaptureError):
        describe_capture(tmp_path / "nothing")


@needs_shared(BLENDER_DEV)
def test_blender_dev_loads_clean():
    cap = load_capture(BLENDER_DEV)
    assert cap.num_frames == 16 and len(cap.views) == 6
    text = describe_capture(cap)
    assert "6 views" in text and "16 frames" in text and "384×288" in text
    assert "missing" not in text
    gt = cap.load_ground_truth(0, 2)  # stored as float16
    assert gt.dtype == np.float32 and gt.shape[0] == 2 and gt.shape[3] == 3
    assert cap.load_mask("cam03", 0).shape == (288, 384)
    frame = cap.views[5].source.read(15)
    assert frame.shape == (288, 384, 3)  # RGBA PNGs come back RGB
    assert len(cap.head.scalp_vertices) > 0 and cap.head_motion.num_frames == 16
