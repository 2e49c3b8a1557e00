"""The one camera model: numba kernels (dynhair.geometry.projection) and Camera agree."""

from pathlib import Path

import numpy as np
import pytest

import dynhair
from dynhair.capture import Camera
from dynhair.geometry.projection import pack_cameras, project_packed, project_points

DISTORTIONS = ([0, 0, 0, 0, 0], [-0.2, 0.05, 0.001, -0.002, 0.01], [0.1, -0.3, -0.003, 0.002, 0.2])


def _cameras():
    cams = [Camera.look_at([0.3 * i, -1.0, 0.1], [0, 0, 0], [0, 0, 1], 320, 240, 50.0, dist=d)
            for i, d in enumerate(DISTORTIONS)]
    K = cams[1].K.copy()
    K[0, 1] = 0.7                                       # a skewed one too
    return cams + [Camera(320, 240, K, cams[1].R, cams[1].t, DISTORTIONS[1])]


@pytest.fixture(scope="module")
def points():
    return np.random.default_rng(0).uniform(-0.15, 0.15, (500, 3))


def test_kernels_project_as_the_camera_does(points):
    cams = _cameras()
    packed = pack_cameras(cams)
    for v, cam in enumerate(cams):
        uv, z = cam.project(points)
        kuv, kz = project_points(points.astype(np.float32), cam.R, cam.t, cam.K, cam.dist,
                                 0.25, -0.5)
        np.testing.assert_allclose(kuv, uv + [0.25, -0.5], atol=2e-4)   # float32 points
        np.testing.assert_allclose(kz, z, rtol=1e-6)
        one, jac = np.zeros(2), np.zeros((2, 3))
        for n in range(0, len(points), 50):
            project_packed(points[n], packed, v, one, jac, True)
            np.testing.assert_allclose(one, uv[n], rtol=0, atol=1e-9)


def test_jacobian_is_the_derivative_of_the_projection(points):
    cams = _cameras()
    packed = pack_cameras(cams)
    h = 1e-7
    for v, cam in enumerate(cams):
        J = cam.project_jacobian(points)
        fd = np.stack([(cam.project(points + h * e)[0] - cam.project(points - h * e)[0]) / (2 * h)
                       for e in np.eye(3)], axis=-1)
        np.testing.assert_allclose(J, fd, rtol=1e-5, atol=1e-3)
        one, jac = np.zeros(2), np.zeros((2, 3))
        for n in range(0, len(points), 50):
            project_packed(points[n], packed, v, one, jac, True)
            np.testing.assert_allclose(jac, J[n], rtol=1e-10, atol=1e-8)


def test_undistortion_inverts_the_distortion(points):
    for cam in _cameras():
        uv, _ = cam.project(points)
        xn = cam.pixel_to_normalized(uv)
        Xc = cam.world_to_camera(points)
        np.testing.assert_allclose(xn, Xc[:, :2] / Xc[:, 2:], atol=1e-9)


def test_the_distortion_is_written_once():
    """No module but capture/camera.py spells the Brown–Conrady polynomial."""
    root = Path(dynhair.__file__).parent
    spelled = [p.relative_to(root).as_posix() for p in root.rglob("*.py")
               if "r2 * (k2 + r2 * k3)" in p.read_text()]
    assert spelled == ["capture/camera.py"]
