"""COLMAP text import/export: w-first quaternions, world-to-camera poses, +0.5 pixel centres."""

import json

import cv2
import numpy as np
import pytest

from dynhair.capture import (
    Camera,
    ColmapError,
    load_capture,
    read_colmap_cameras,
    validate_capture,
    write_colmap_cameras,
)
from dynhair.capture.colmap import quaternion_to_rotation, rotation_to_quaternion
from dynhair.capture.testing import make_tiny_capture


def write_model(folder, cameras_lines, images_lines):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "cameras.txt").write_text("# Camera list\n" + "\n".join(cameras_lines) + "\n")
    (folder / "images.txt").write_text("# Image list\n" + "\n".join(images_lines) + "\n")
    return folder


def test_hand_checked_example(tmp_path):
    c, s = np.cos(np.pi / 4), np.sin(np.pi / 4)  # 90° about z, w first
    write_model(tmp_path, ["1 PINHOLE 640 480 500 510 320 240"],
                [f"7 {c} 0 0 {s} 0.1 -0.2 2.0 1 cam_a.jpg", "100.0 200.0 -1 5 5 3"])
    cam = read_colmap_cameras(tmp_path)["cam_a"]
    np.testing.assert_allclose(cam.R, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(cam.K, [[500, 0, 319.5], [0, 510, 239.5], [0, 0, 1]])
    np.testing.assert_allclose(cam.t, [0.1, -0.2, 2.0])
    # (0.2, 0.1, 0.5) lands on the optical axis at depth 2.5; (0.7, 0.1, 0.5) 0.5 m below it
    uv, depth = cam.project(np.array([[0.2, 0.1, 0.5], [0.7, 0.1, 0.5]]))
    np.testing.assert_allclose(uv, [[319.5, 239.5], [319.5, 239.5 + 510 * 0.2]])
    np.testing.assert_allclose(depth, [2.5, 2.5])


def test_models_and_blank_points_lines(tmp_path):
    write_model(tmp_path, [
        "1 SIMPLE_PINHOLE 100 80 90 50 40",
        "2 SIMPLE_RADIAL 100 80 90 50 40 -0.1",
        "3 RADIAL 100 80 90 50 40 -0.1 0.02",
        "4 OPENCV 100 80 90 95 50 40 -0.1 0.02 0.001 -0.002",
        "5 FULL_OPENCV 100 80 90 95 50 40 -0.1 0.02 0.001 -0.002 0.003 0 0 0",
    ], [f"{i} 1 0 0 0 0 0 1 {i} v{i}.png\n" for i in range(1, 6)])  # empty POINTS2D lines
    cams = read_colmap_cameras(tmp_path)
    assert sorted(cams) == ["v1", "v2", "v3", "v4", "v5"]
    np.testing.assert_allclose(cams["v1"].K[[0, 1, 0, 1], [0, 1, 2, 2]], [90, 90, 49.5, 39.5])
    np.testing.assert_allclose(cams["v2"].dist, [-0.1, 0, 0, 0, 0])
    np.testing.assert_allclose(cams["v3"].dist, [-0.1, 0.02, 0, 0, 0])
    np.testing.assert_allclose(cams["v4"].dist, [-0.1, 0.02, 0.001, -0.002, 0])
    np.testing.assert_allclose(cams["v5"].dist, [-0.1, 0.02, 0.001, -0.002, 0.003])
    assert cams["v4"].K[1, 1] == 95


def test_round_trip_and_projection_matches_opencv(tmp_path):
    rng = np.random.default_rng(3)
    cams = {}
    for i, dist in enumerate([None, [-0.2, 0.05, 0.001, -0.002, 0], [-0.2, 0.05, 0, 0, 0.01]]):
        eye = rng.normal(size=3)
        eye *= 1.5 / np.linalg.norm(eye)
        c = Camera.look_at(eye, [0, 0, 0], [0, 0, 1], 720, 540, 50, dist=dist)
        K = c.K.copy()
        K[0, 2] += 3.25  # an off-centre principal point
        cams[f"cam{i:02d}"] = Camera(c.width, c.height, K, c.R, c.t, c.dist)
    write_colmap_cameras(tmp_path, cams)
    assert (tmp_path / "points3D.txt").exists()
    back = read_colmap_cameras(tmp_path)
    assert list(back) == list(cams)
    X = rng.uniform(-0.2, 0.2, (50, 3))
    for name, cam in cams.items():
        b = back[name]
        np.testing.assert_allclose(b.K, cam.K, atol=1e-9)
        np.testing.assert_allclose(b.R, cam.R, atol=1e-12)
        np.testing.assert_allclose(b.t, cam.t, atol=1e-12)
        np.testing.assert_allclose(b.dist, cam.dist, atol=1e-15)
        rvec, _ = cv2.Rodrigues(b.R)
        ref, _ = cv2.projectPoints(X, rvec, b.t, b.K, b.dist)
        np.testing.assert_allclose(b.project(X)[0], ref.reshape(-1, 2), atol=1e-6)
    text = (tmp_path / "cameras.txt").read_text()
    assert " PINHOLE " in text and " OPENCV " in text and " FULL_OPENCV " in text
    # written principal point is COLMAP's (+0.5)
    first = [line for line in text.splitlines() if line.startswith("1 ")][0].split()
    assert float(first[6]) == pytest.approx(cams["cam00"].K[0, 2] + 0.5)


def test_quaternion_round_trip():
    rng = np.random.default_rng(0)
    for q in rng.normal(size=(200, 4)):
        q /= np.linalg.norm(q)
        q = q if q[0] >= 0 else -q
        R = quaternion_to_rotation(q)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(rotation_to_quaternion(R), q, atol=1e-9)


@pytest.mark.parametrize("cams, images, match", [
    (["1 OPENCV_FISHEYE 10 10 5 5 5 5 0 0 0 0"], ["1 1 0 0 0 0 0 0 1 a.png", ""], "not supported"),
    (["1 PINHOLE 10 10 5 5 5"], ["1 1 0 0 0 0 0 0 1 a.png", ""], "has 4 parameters"),
    (["1 FULL_OPENCV 10 10 5 5 5 5 0 0 0 0 0 0.1 0 0"], ["1 1 0 0 0 0 0 0 1 a.png", ""], "k4"),
    (["1 PINHOLE 10 10 5 5 5 5"], ["1 1 0 0 0 0 0 0 2 a.png", ""], "camera id 2"),
    (["1 PINHOLE 10 10 5 5 5 5"], ["1 1 0 0 0 0 0 0 1 a.png", "", "2 1 0 0 0 0 0 0 1 x/a.jpg", ""],
     "two images have the stem"),
    (["1 PINHOLE 10 10 5 5 5 5"], ["1 1 0 0 0 0 0 1 a.png", ""], "line 2: expected"),
])
def test_errors_name_file_and_line(tmp_path, cams, images, match):
    write_model(tmp_path, cams, images)
    with pytest.raises(ColmapError, match=match):
        read_colmap_cameras(tmp_path)


def test_missing_model_files(tmp_path):
    with pytest.raises(ColmapError, match="cameras.txt: missing"):
        read_colmap_cameras(tmp_path)


def test_capture_with_colmap_cameras(tmp_path):
    direct = load_capture(make_tiny_capture(tmp_path / "a", views=3, frames=3))
    via = load_capture(make_tiny_capture(tmp_path / "b", views=3, frames=3, colmap=True,
                                         distortion=True))
    assert via.colmap is not None
    for a, b in zip(direct.views, via.views):
        np.testing.assert_allclose(b.camera.K, a.camera.K, atol=1e-9)
        np.testing.assert_allclose(b.camera.R, a.camera.R, atol=1e-12)
        np.testing.assert_allclose(b.camera.dist, [-0.05, 0.01, 0, 0, 0])
    # a view whose name matches no COLMAP image is reported
    path = tmp_path / "b" / "capture.json"
    doc = json.loads(path.read_text())
    doc["views"][1]["name"] = "side"
    doc.pop("masks")
    path.write_text(json.dumps(doc))
    problems = validate_capture(tmp_path / "b")
    assert len(problems) == 1 and "'side'" in problems[0].message
    assert problems[0].file == "colmap/images.txt"
