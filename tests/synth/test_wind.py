"""Wind field: calm start, determinism, divergence-free, spatial variation on the set scale."""

import numpy as np
import pytest

from dynhair.synth.wind import Wind, wind_field


def test_calm_at_start_then_mean_flow():
    field = wind_field(Wind(speed=4.0, direction=(0, 1, 0), turbulence=0.0, gust=0.0), seed=1)
    p = np.random.default_rng(0).uniform(-0.1, 0.1, (50, 3))
    np.testing.assert_array_equal(field.velocity(p, 0.0), 0.0)
    np.testing.assert_allclose(field.velocity(p, 2.0), np.tile([0.0, 4.0, 0.0], (50, 1)),
                               atol=1e-9)


def test_same_seed_same_wind_other_seed_other_wind():
    p = np.random.default_rng(0).uniform(-0.1, 0.1, (20, 3))
    a = wind_field(Wind(), seed=5).velocity(p, 1.3)
    b = wind_field(Wind(), seed=5).velocity(p, 1.3)
    c = wind_field(Wind(), seed=6).velocity(p, 1.3)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0.1


def test_modes_are_divergence_free():
    field = wind_field(Wind(), seed=2)
    p = np.random.default_rng(1).uniform(-0.1, 0.1, (30, 3))
    h = 1e-5
    div = np.zeros(len(p))
    for axis in range(3):
        e = np.zeros(3)
        e[axis] = h
        div += (field.velocity(p + e, 1.0)[:, axis] - field.velocity(p - e, 1.0)[:, axis]) / (2 * h)
    grad_scale = Wind().speed * Wind().turbulence * 2 * np.pi / Wind().length_scale
    assert np.abs(div).max() < 1e-4 * grad_scale


def test_spatial_variation_follows_length_scale():
    """Points a few mm apart feel nearly the same wind; points a wavelength apart do not."""
    field = wind_field(Wind(length_scale=0.04, gust=0.0), seed=3)
    p = np.random.default_rng(2).uniform(-0.1, 0.1, (400, 3))
    u = field.velocity(p, 1.0)
    near = np.linalg.norm(field.velocity(p + [0.002, 0, 0], 1.0) - u, axis=1).mean()
    far = np.linalg.norm(field.velocity(p + [0.03, 0, 0], 1.0) - u, axis=1).mean()
    assert far > 4 * near
    assert np.linalg.norm(u.mean(0) - field.mean) < 0.3 * np.linalg.norm(field.mean)


def test_bad_wind_is_explained():
    with pytest.raises(ValueError, match="direction"):
        Wind(direction=(0, 0, 0))
    with pytest.raises(ValueError, match="length_scale"):
        Wind(length_scale=0.0)
