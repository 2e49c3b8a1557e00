"""Tests of the synthetic camera rig (dynhair.synth.rig)."""

from __future__ import annotations

import numpy as np
import pytest

from dynhair.synth.rig import camera_names, make_rig, rig_angles

TARGET = np.array([0.0, 0.0, -0.02])


def _angles(cams, target=TARGET):
    d = np.array([c.center for c in cams]) - target
    lon = np.degrees(np.arctan2(d[:, 0], d[:, 1]))  # 0 behind the head (+y), + toward +x
    lat = np.degrees(np.arcsin(d[:, 2] / np.linalg.norm(d, axis=1)))
    return lon, lat, np.linalg.norm(d, axis=1)


@pytest.mark.parametrize("n", [4, 8, 12, 21])
def test_cameras_look_at_target(n):
    cams = make_rig(num_views=n, seed=1)
    assert len(cams) == n
    for c in cams:
        uv, z = c.project(TARGET[None])
        assert np.allclose(uv[0], [(c.width - 1) / 2, (c.height - 1) / 2], atol=1e-6)
        assert 0.75 < z[0] < 0.85


def test_longitude_span_and_latitudes():
    cams = make_rig(num_views=12, latitude_range_deg=(-10, 35), seed=0)
    lon, lat, dist = _angles(cams)
    assert np.all(np.diff(lon) > 0)  # longitude order, no wrap through the face
    assert 265 < lon.max() - lon.min() < 275
    assert abs(lon[0] + 135) < 1.5 and abs(lon[-1] - 135) < 1.5  # face seen from ±45°
    assert lat.min() >= -10 - 1e-6 and lat.max() <= 35 + 1e-6
    assert len(np.unique(np.round(rig_angles(12)[1]))) == 2  # two latitude rings
    assert len(np.unique(np.round(rig_angles(21)[1]))) == 3
    assert np.allclose(dist, 0.8, rtol=0.03)


def test_first_and_last_views_see_the_face():
    # the face looks toward −y: the camera must be on the −y side
    cams = make_rig(num_views=12)
    for c in (cams[0], cams[-1]):
        assert c.center[1] < -0.3
        uv, z = c.project(np.array([[0.0, -0.098, 0.0]]))  # chessboard centre
        assert z[0] > 0 and c.in_image(uv, margin=20).all()


def test_head_and_hair_fill_the_frame():
    cam = make_rig(num_views=8, width=1280, height=720)[3]
    # a 0.5 m tall region (crown to shoulders) around the target fits in the frame
    top, bottom = TARGET + [0, 0, 0.25], TARGET - [0, 0, 0.25]
    uv, _ = cam.project(np.stack([top, bottom]))
    span = abs(uv[0, 1] - uv[1, 1])
    assert 0.6 * 720 < span < 720
    assert 800 < cam.K[0, 0] < 1100  # f ≈ 900 px at 720p


def test_distortion_passed_through_and_seed():
    dist = (-0.1, 0.02, 0.001, -0.001, 0.0)
    cams = make_rig(num_views=8, distortion=dist, seed=3)
    assert all(np.allclose(c.dist, dist) for c in cams)
    again = make_rig(num_views=8, distortion=dist, seed=3)
    other = make_rig(num_views=8, distortion=dist, seed=4)
    assert all(np.allclose(a.R, b.R) and np.allclose(a.t, b.t) for a, b in zip(cams, again))
    assert not all(np.allclose(a.t, b.t) for a, b in zip(cams, other))
    assert camera_names(3) == ["cam00", "cam01", "cam02"]


def test_bad_arguments():
    with pytest.raises(ValueError, match="num_views"):
        make_rig(num_views=22)
    with pytest.raises(ValueError, match="distortion"):
        make_rig(distortion=(0.1, 0.2))
    with pytest.raises(ValueError, match="latitude"):
        make_rig(latitude_range_deg=(40, 10))
