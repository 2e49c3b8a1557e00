"""Tests for dynhair.geometry.triangulate."""

import numpy as np

from dynhair.capture import Camera
from dynhair.geometry.triangulate import triangulate_points


def test_triangulation_recovers_points_from_two_views():
    cams = [Camera.look_at(eye, [0, 0, 0], [0, -1, 0], 160, 120, 40.0)
            for eye in ([0, 0, -0.5], [0.4, 0.0, -0.3], [0, 0.4, -0.3])]
    rng = np.random.default_rng(0)
    X = rng.uniform(-0.03, 0.03, (50, 3))
    uv = np.stack([c.project(X)[0] for c in cams])
    valid = np.ones((3, 50), bool)
    valid[1:, :5] = False                                # seen by one view only
    valid[2, 5:10] = False                               # two views
    out, ok = triangulate_points(cams, uv, valid)
    assert not ok[:5].any() and np.isnan(out[:5]).all()
    np.testing.assert_allclose(out[5:], X[5:], atol=1e-9)
