import numpy as np
import pytest

from dynhair.spacetime.grid import VoxelGrid
from dynhair.spacetime.growing import grow_strands


def _straight(g, direction):
    v = np.zeros(g.shape + (3,), np.float32)
    v[...] = direction
    return v


def test_straight_field_grows_straight_strands_with_equal_steps():
    g = VoxelGrid(np.zeros(3), 0.003, (40, 10, 10))
    roots = np.array([[0.003, 0.01, 0.012], [0.006, 0.015, 0.02]])
    s, n = grow_strands(roots, [[1, 0, 0]] * 2, g, _straight(g, [2.0, 0, 0]),
                        np.zeros(g.shape, np.float32), step_m=0.003, max_points=20)
    assert n.tolist() == [20, 20] and s.shape == (2, 20, 3) and s.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(np.diff(s, axis=1), axis=2), 0.003, atol=1e-6)
    np.testing.assert_allclose(s[:, :, 1:], np.repeat(roots[:, None, 1:], 20, 1), atol=1e-6)


def test_helix_field_is_followed():
    r, pitch = 0.03, 0.2                                   # helix around z
    g = VoxelGrid(np.array([-0.04, -0.04, 0.0]), 0.002, (41, 41, 41))
    c = g.centers()
    v = np.stack([-c[..., 1], c[..., 0], np.full(c.shape[:3], pitch * r)], -1)
    s, n = grow_strands([[r, 0, 0.005]], [[0, 1, 0]], g, v.astype(np.float32),
                        np.zeros(g.shape, np.float32), step_m=0.001, max_points=60)
    assert n[0] == 60
    rad = np.linalg.norm(s[0, :, :2], axis=1)
    assert np.abs(rad - r).max() < 0.0015
    ang = np.unwrap(np.arctan2(s[0, :, 1], s[0, :, 0]))
    assert ang[-1] > 1.5                                    # went round ~90°
    np.testing.assert_allclose(s[0, :, 2] - 0.005, ang * pitch * r, atol=0.001)


def test_stops_at_d_bound_outside_the_hair():
    g = VoxelGrid(np.zeros(3), 0.003, (40, 6, 6))
    x = g.centers()[..., 0]
    dist = np.maximum(0.0, x - 0.03).astype(np.float32)   # hair for x <= 3 cm
    s, n = grow_strands([[0.0, 0.009, 0.009]], [[1, 0, 0]], g, _straight(g, [1, 0, 0]), dist,
                        d_bound_m=0.010, max_points=100)
    last = s[0, n[0] - 1, 0]
    assert 0.04 - 0.003 <= last <= 0.04 + 1e-6
    assert np.all(s[0, n[0]:] == s[0, n[0] - 1])           # the rest repeats the last point


def test_stops_at_a_sharp_turn_only_when_sharper_than_allowed():
    g = VoxelGrid(np.zeros(3), 0.003, (40, 40, 6))
    v = _straight(g, [1, 0, 0])
    v[10:] = [np.cos(np.radians(60)), np.sin(np.radians(60)), 0]
    dist = np.zeros(g.shape, np.float32)
    s, n = grow_strands([[0.0, 0.03, 0.009]], [[1, 0, 0]], g, v, dist, max_turn_deg=10,
                        max_points=30)
    assert n[0] < 30 and s[0, n[0] - 1, 0] <= 0.031
    s, n = grow_strands([[0.0, 0.03, 0.009]], [[1, 0, 0]], g, v, dist, max_turn_deg=90,
                        max_points=30)
    assert n[0] == 30 and s[0, -1, 1] > 0.04                # turned and went on
    # The first step is checked against the root direction.
    s, n = grow_strands([[0.0, 0.03, 0.009]], [[-1, 0, 0]], g, v, dist, max_points=30)
    assert n[0] == 1


def test_bad_shapes_are_refused():
    g = VoxelGrid(np.zeros(3), 0.003, (4, 4, 4))
    with pytest.raises(ValueError, match="grid"):
        grow_strands([[0, 0, 0]], [[1, 0, 0]], g, np.zeros((3, 4, 4, 3)), np.zeros(g.shape))
