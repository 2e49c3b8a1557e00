"""Spatial coherence of predicted motion: normalised convolution over 3D neighbours."""

import numpy as np
import pytest

from dynhair.predict.coherence import restore_lengths, smooth_strand_motion


def _patch(n=300, k=6, seed=0, width=0.01):
    rng = np.random.default_rng(seed)
    xi = np.zeros((n, k, 3))
    xi[..., 2] = np.linspace(0, 0.05, k)
    xi[..., :2] += rng.uniform(0, width, (n, 1, 2))
    return xi, rng


def test_noise_is_averaged_out_and_a_uniform_motion_kept():
    xi, rng = _patch()
    true = np.array([0.003, -0.001, 0.0])
    noisy = xi + true + rng.normal(0, 0.001, xi.shape)
    out = smooth_strand_motion(xi, noisy, np.ones(xi.shape[:2]), sigma=0.005, preserve_length=False)
    assert np.abs(out - xi - true).mean() < 0.25 * np.abs(noisy - xi - true).mean()
    clean = smooth_strand_motion(xi, xi + true, np.ones(xi.shape[:2]), sigma=0.005, preserve_length=False)
    np.testing.assert_allclose(clean - xi, np.broadcast_to(true, xi.shape), atol=1e-6)


def test_zero_confidence_particles_take_their_neighbours_motion():
    xi, _ = _patch()
    moved = xi + [0.002, 0.0, 0.0]
    conf = np.ones(xi.shape[:2])
    moved[:10] = xi[:10]                 # ten strands without support did not move ...
    conf[:10] = 0.0
    out = smooth_strand_motion(xi, moved, conf, sigma=0.005, preserve_length=False)
    np.testing.assert_allclose(out[:10] - xi[:10], 0.002 * np.eye(3)[0] + 0 * xi[:10], atol=1e-6)


def test_motion_far_apart_does_not_mix():
    xi, _ = _patch(n=100)
    far = xi + [0.5, 0.0, 0.0]           # a second patch half a metre away moves the other way
    both = np.concatenate([xi, far])
    moved = np.concatenate([xi + [0.0, 0.002, 0.0], far - [0.0, 0.002, 0.0]])
    out = smooth_strand_motion(both, moved, np.ones(both.shape[:2]), sigma=0.005, preserve_length=False)
    np.testing.assert_allclose(out, moved, atol=1e-9)


def test_roots_held_and_lengths_restored():
    xi, rng = _patch(n=50)
    moved = xi + rng.normal(0, 0.002, xi.shape)
    out = smooth_strand_motion(xi, moved, np.ones(xi.shape[:2]), sigma=0.004, fixed_root=True)
    np.testing.assert_array_equal(out[:, 0], moved[:, 0])
    seg = lambda s: np.linalg.norm(np.diff(s, axis=1), axis=2)  # noqa: E731
    np.testing.assert_allclose(seg(out), seg(xi), rtol=1e-9)


def test_sigma_zero_is_the_identity_and_bad_input_is_refused():
    xi, rng = _patch(n=20)
    moved = xi + rng.normal(0, 0.001, xi.shape)
    np.testing.assert_array_equal(smooth_strand_motion(xi, moved, np.ones((20, 6)), sigma=0), moved)
    with pytest.raises(ValueError, match="confidence"):
        smooth_strand_motion(xi, moved, np.ones((20, 5)))
    with pytest.raises(ValueError, match=">= 0"):
        smooth_strand_motion(xi, moved, -np.ones((20, 6)))
    with pytest.raises(ValueError, match="both"):
        restore_lengths(xi, moved[:, :3])


def test_a_very_large_extent_uses_coarser_voxels_not_more_memory():
    xi, _ = _patch(n=20)
    xi[10:] += [20.0, 20.0, 20.0]        # 20 m apart: 1.5 mm voxels would be ~10^13
    moved = xi + [0.001, 0.0, 0.0]
    out = smooth_strand_motion(xi, moved, np.ones((20, 6)), sigma=0.002, preserve_length=False)
    np.testing.assert_allclose(out, moved, atol=1e-6)
