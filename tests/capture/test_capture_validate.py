"""One test per validation problem; every problem must name its file and a fix."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from dynhair.capture import CaptureError, load_capture, validate_capture, write_head_motion_json
from dynhair.capture.testing import make_tiny_capture


def edit(root: Path, fn) -> None:
    path = root / "capture.json"
    doc = json.loads(path.read_text())
    fn(doc)
    path.write_text(json.dumps(doc))


def only(problems, file=None, contains=None):
    """Assert exactly one problem, about ``file`` and mentioning ``contains``."""
    assert len(problems) == 1, "\n".join(map(str, problems))
    p = problems[0]
    if file is not None:
        assert p.file == file, str(p)
    if contains is not None:
        assert contains in p.message, str(p)
    assert p.fix
    return p


@pytest.fixture
def tiny(tmp_path):
    return make_tiny_capture(tmp_path / "cap", views=3, frames=5)


def test_clean_capture_validates(tiny):
    assert validate_capture(tiny) == []
    assert validate_capture(tiny / "capture.json") == []


def test_no_capture_json(tmp_path):
    only(validate_capture(tmp_path), "capture.json", "no capture.json")


def test_missing_mesh(tiny):
    (tiny / "head.obj").unlink()
    only(validate_capture(tiny), "head.obj", "missing")


def test_missing_scalp(tiny):
    (tiny / "scalp.json").unlink()
    only(validate_capture(tiny), "scalp.json", "missing")


def test_missing_frame(tiny):
    (tiny / "views/cam01/0003.png").unlink()
    p = only(validate_capture(tiny), "views/cam01/0003.png", "1 of 5 frames missing")
    assert "cam01" in p.message


def test_missing_video(tmp_path):
    root = make_tiny_capture(tmp_path, views=2, frames=4, video=True)
    (root / "views/cam01.mkv").unlink()
    only(validate_capture(root), "views/cam01.mkv", "missing")


def test_missing_mask(tiny):
    (tiny / "masks/cam00_0000.png").unlink()
    only(validate_capture(tiny), "masks/cam00_0000.png", "missing")


def test_missing_ground_truth(tiny):
    (tiny / "gt/strands.npz").unlink()
    only(validate_capture(tiny), "gt/strands.npz", "missing")


def test_views_disagree_without_frames_key(tiny):
    (tiny / "views/cam02/0004.png").unlink()
    edit(tiny, lambda d: d.pop("frames"))
    p = only(validate_capture(tiny), "capture.json", "different frame counts")
    assert "cam02 4" in p.message and "cam00 5" in p.message


def test_view_longer_than_frames(tiny):
    edit(tiny, lambda d: d.update(frames=4))
    problems = validate_capture(tiny)
    # every view has 5 frames, and head motion / GT have 5 too
    assert {p.file for p in problems} == {"views/cam00/%04d.png", "views/cam01/%04d.png",
                                          "views/cam02/%04d.png", "head_motion.json",
                                          "gt/strands.npz"}
    assert all("5" in p.message for p in problems)


def test_video_frame_count_mismatch(tmp_path):
    root = make_tiny_capture(tmp_path, views=2, frames=4, video=True, head_motion=False,
                             ground_truth=False)
    edit(root, lambda d: d.update(frames=6))
    problems = validate_capture(root)
    assert len(problems) == 2 and all("has 4 frames" in p.message for p in problems)


def test_image_size_differs_from_camera(tiny):
    for t in (0, 4):  # only first and last frames are sampled
        cv2.imwrite(str(tiny / f"views/cam01/{t:04d}.png"), np.zeros((20, 30, 3), np.uint8))
    only(validate_capture(tiny), "views/cam01/0000.png", "30x20 but the camera says 64x48")


def test_corrupt_image(tiny):
    (tiny / "views/cam00/0004.png").write_bytes(b"not a png")
    only(validate_capture(tiny), "views/cam00/0004.png", "cannot be read")


@pytest.mark.parametrize("value, expect", [
    ([[1, 0, 0], [0, float("nan"), 0], [0, 0, 1]], "non-finite"),
    ([[1, 0.2, 0], [0, 1, 0], [0, 0, 1]], "not orthonormal"),
    ([[1, 0, 0], [0, 1, 0], [0, 0, -1]], "reflection"),
    ([[1, 0, 0], [0, 1, 0]], "3x3"),
])
def test_bad_rotation(tiny, value, expect):
    # json cannot hold NaN portably; Python's json writes NaN, which json.load reads back
    edit(tiny, lambda d: d["views"][1]["camera"].update(R=value))
    p = only(validate_capture(tiny), "capture.json", expect)
    assert "views[1] (cam01).camera.R" in p.message


@pytest.mark.parametrize("K, expect", [
    ([[-100, 0, 32], [0, 100, 24], [0, 0, 1]], "non-positive focal length"),
    ([[100, 0, 32], [0, 0, 24], [0, 0, 1]], "non-positive focal length"),
    ([[100, 0, 32], [0, 100, 24]], "must be a 3x3 matrix, got (2, 3)"),
    ([[100, 0, 0], [0, 100, 0], [32, 24, 1]], "must have the form"),
    ([[100, 0, 0.5], [0, 100, 0.4], [0, 0, 1]], None),  # small but valid principal point
    ([[100, 0, 3200], [0, 100, 24], [0, 0, 1]], "outside the 64x48 image"),
])
def test_bad_intrinsics(tiny, K, expect):
    edit(tiny, lambda d: d["views"][0]["camera"].update(K=K))
    problems = validate_capture(tiny)
    if expect is None:
        assert problems == []
    else:
        only(problems, "capture.json", expect)


def test_bad_distortion_and_size(tiny):
    def f(d):
        d["views"][0]["camera"]["dist"] = [0.1] * 8
        d["views"][1]["camera"]["width"] = 0
    edit(tiny, f)
    problems = validate_capture(tiny)
    assert len(problems) == 2
    assert "dist" in problems[0].message and "width" in problems[1].message


def test_corrupt_video(tmp_path):
    root = make_tiny_capture(tmp_path, views=2, frames=4, video=True)
    (root / "views/cam00.mkv").write_bytes(b"\x1aE\xdf\xa3" + bytes(range(256)) * 8)
    only(validate_capture(root), "views/cam00.mkv", "unreadable video")


def test_truncated_video(tmp_path):
    root = make_tiny_capture(tmp_path, views=1, frames=30, video=True, head_motion=False,
                             ground_truth=False, masks=False)
    data = (root / "views/cam00.mkv").read_bytes()
    (root / "views/cam00.mkv").write_bytes(data[: len(data) // 2])
    p = only(validate_capture(root), "views/cam00.mkv")
    assert "frames" in p.message or "unreadable" in p.message


def test_corrupt_json_reports_line_and_column(tiny):
    lines = (tiny / "capture.json").read_text().splitlines()
    i = next(i for i, line in enumerate(lines) if '"fps"' in line)
    lines[i] = lines[i].replace("120", "120 120")  # a missing comma
    (tiny / "capture.json").write_text("\n".join(lines))
    col = lines[i].index("120 120") + 5
    only(validate_capture(tiny), "capture.json", f"invalid JSON at line {i + 1}, column {col}")


def test_corrupt_scalp_json(tiny):
    (tiny / "scalp.json").write_text('{"vertices": [1, 2,, 3]}')
    only(validate_capture(tiny), "scalp.json", "line 1, column 20")


def test_wrong_format(tiny):
    edit(tiny, lambda d: d.update(format="dynhair-capture/0"))
    only(validate_capture(tiny), "capture.json", "expected 'dynhair-capture/1'")


def test_scalp_out_of_range(tiny):
    (tiny / "scalp.json").write_text(json.dumps({"vertices": [0, 1, 162, -1]}))
    only(validate_capture(tiny), "scalp.json", "2 scalp indices out of range of the mesh's 162")


def test_head_motion_frame_count(tiny):
    write_head_motion_json(tiny / "head_motion.json", np.tile(np.eye(3), (3, 1, 1)),
                           np.zeros((3, 3)))
    only(validate_capture(tiny), "head_motion.json", "3 frames, the capture 5")


def test_head_motion_bad_rotation(tiny):
    R = np.tile(np.eye(3), (5, 1, 1))
    R[2] *= 2
    write_head_motion_json(tiny / "head_motion.json", R, np.zeros((5, 3)))
    only(validate_capture(tiny), "head_motion.json", "frame 2")


def test_ground_truth_frame_count(tiny):
    np.savez(tiny / "gt/strands.npz", strands=np.zeros((4, 2, 3, 3), np.float16))
    only(validate_capture(tiny), "gt/strands.npz", "4 frames, the capture 5")


def test_mask_problems(tiny):
    cv2.imwrite(str(tiny / "masks/cam00_0000.png"), np.zeros((10, 10), np.uint8))
    edit(tiny, lambda d: d["masks"].update(cam09={"0": "masks/x.png"}))
    problems = validate_capture(tiny)
    assert len(problems) == 2
    messages = " | ".join(p.message for p in problems)
    assert "'cam09', which is not a view" in messages and "mask is 10x10" in messages


def test_chessboard_corner_count(tiny):
    edit(tiny, lambda d: d["chessboard"].update(corners_head=[[0, 0, 0]] * 5))
    only(validate_capture(tiny), "capture.json", "must be 12 points")


def test_load_reports_every_problem_at_once(tiny):
    (tiny / "head.obj").unlink()
    (tiny / "views/cam02/0001.png").unlink()
    edit(tiny, lambda d: (d.update(format="x"), d["views"][0]["camera"].update(K=[[1]])))
    with pytest.raises(CaptureError) as info:
        load_capture(tiny)
    err = info.value
    assert isinstance(err, ValueError) and len(err.problems) == 4
    text = str(err)
    assert text.startswith("4 problems in capture")
    for needle in ("head.obj", "views/cam02/0001.png", "format", "K must be a 3x3", "fix:"):
        assert needle in text
