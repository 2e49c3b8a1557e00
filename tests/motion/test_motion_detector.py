"""Hybrid direction detector (§4.1): block matching, rotated Gabor, normalisation, refinement."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from motion_slice_samples import line_slice_image  # noqa: E402

from dynhair.motion.detector import (  # noqa: E402
    block_match,
    direction_response,
    normalize_slice_confidence,
    path_angle,
    refine_directions,
    slice_directions,
)


def test_block_match_recovers_subpixel_shift_of_texture():
    rng = np.random.default_rng(1)
    base = np.convolve(rng.random(400), np.ones(3) / 3, mode="same")
    xs = np.arange(120, dtype=np.float64)
    T, shift = 10, 2.4
    rows = [np.interp(xs - shift * t + 100, np.arange(400), base) for t in range(T)]
    img = np.stack([np.stack([r, r * 0.5, 1 - r], -1) for r in rows]).astype(np.float32)
    dx, cost = block_match(img, radius=3, max_shift=10)
    inner = dx[:, 20:100]
    assert dx.shape == cost.shape == (T, 120) and dx.dtype == np.float32
    assert np.median(np.abs(inner - shift)) < 0.15
    assert np.mean(np.abs(inner - shift) < 0.5) > 0.95
    assert np.all(cost >= 0)


def test_block_match_does_not_modify_input_and_checks_args():
    img = np.random.default_rng(0).random((5, 30)).astype(np.float32)
    before = img.copy()
    block_match(img)
    assert np.array_equal(img, before)
    with pytest.raises(ValueError, match="radius"):
        block_match(img, radius=0)
    with pytest.raises(ValueError, match="at least 2 frames"):
        block_match(img[:1])


def test_table_response_matches_orient_response_at():
    rng = np.random.default_rng(2)
    grey = rng.random((20, 48)).astype(np.float32)
    dx = rng.uniform(-10, 10, (20, 48)).astype(np.float32)
    fast = direction_response(grey, dx, method="table")      # kernels cut at 2.5 sigma
    exact = direction_response(grey, dx, method="steerable")  # full 3-sigma kernels, exact angles
    assert np.max(np.abs(fast - exact)) < 0.03 * np.max(exact)
    assert np.corrcoef(fast.ravel(), exact.ravel())[0, 1] > 0.999


def test_path_angle_convention():
    # still strand -> vertical line on the slice (pi/2); moving right -> toward +x
    np.testing.assert_allclose(path_angle(np.array([0.0, 1.0, -1.0, 3.0])),
                               [np.pi / 2, np.pi / 4, 3 * np.pi / 4, np.arctan2(1, 3)], rtol=1e-6)


@pytest.mark.parametrize("speed", [3.0, 8.0])
def test_aliased_thin_line_is_tracked_by_the_hybrid_detector(speed):
    """A thin line jumping ``speed`` px per frame: its slice trajectory is a row of broken dots."""
    T, W = 30, 300
    c = 20.0 + speed * np.arange(T)
    img = line_slice_image([c], W, amplitude=0.6, background=0.2, line_sigma=0.6)
    dx, conf = slice_directions(img)
    on = np.rint(c).astype(int)
    t = np.arange(T)
    np.testing.assert_allclose(dx[t, on], speed, atol=0.2)
    assert conf[t, on].min() > 0.5
    if speed == 8.0:  # a Gabor bank alone misreads the broken trajectory (the paper's Fig. 6b)
        from dynhair.orient import orientation_field

        theta, _ = orientation_field(img, refine_passes=0)
        dx_bank = 1.0 / np.tan(theta[t[3:-3], on[3:-3]])
        assert np.median(np.abs(dx_bank - speed)) > 1.0


def test_confidence_normalisation_and_floor():
    raw = np.zeros((10, 10), np.float32)
    raw[2, :] = np.linspace(0, 5, 10)
    conf = normalize_slice_confidence(raw, percentile=100)
    assert conf.max() == pytest.approx(1.0) and conf.min() == 0.0
    weak = normalize_slice_confidence(raw * 1e-3, percentile=100, floor=1.0)
    assert weak.max() < 0.01  # only noise-sized responses: not stretched to 1
    unclipped = normalize_slice_confidence(raw, percentile=50, clip=False)
    assert unclipped.max() > 1.0


def test_noise_only_slice_has_low_confidence():
    img = 0.5 + np.random.default_rng(3).normal(0, 0.01, (30, 100)).astype(np.float32)
    _, conf = slice_directions(img)
    assert np.mean(conf > 0.3) < 0.01


def test_refinement_drops_a_direction_outlier():
    dx = np.full((9, 20), 2.0, np.float32)
    conf = np.zeros((9, 20), np.float32)
    t = np.arange(9)
    conf[t, 2 + 2 * t] = 1.0
    dx[4, 10] = -5.0  # disagrees with its path
    out = refine_directions(dx, conf)
    assert out[4, 10] == 0.0
    assert np.all(out[t[t != 4], 2 + 2 * t[t != 4]] == 1.0)
    assert conf[4, 10] == 1.0  # input untouched
