"""1D block matching (eq. 1) with temporal support, and the temporal smoothing of traced paths."""

import numpy as np
import pytest

from dynhair.motion.blockmatch import block_match
from dynhair.motion.stage import MotionPathsConfig
from dynhair.motion.tracing import smooth_paths, trace_slice


def _brute_force_eq1(img, r, S):
    """Literal eq. 1 (borders replicated): best integer shift and its SSD, rows 0..T-2."""
    T, W = img.shape
    pad = np.pad(img, ((0, 0), (r + S, r + S)), mode="edge")
    shift = np.zeros((T - 1, W), int)
    cost = np.zeros((T - 1, W))
    for t in range(T - 1):
        for x in range(W):
            a = pad[t, x + S:x + S + 2 * r + 1]
            c = [((a - pad[t + 1, x + S + s:x + S + s + 2 * r + 1]) ** 2).sum() for s in range(-S, S + 1)]
            order = np.argsort(np.abs(np.arange(-S, S + 1)), kind="stable")
            best = order[np.argmin(np.asarray(c)[order])]
            shift[t, x], cost[t, x] = best - S, c[best]
    return shift, cost


def test_zero_support_is_literal_eq1():
    img = np.random.default_rng(0).random((6, 40)).astype(np.float32)
    dx, cost = block_match(img, radius=2, max_shift=4, temporal_support=0)
    shift, ref = _brute_force_eq1(img, 2, 4)
    inner = slice(6, 34)  # away from the replicated borders, where exact ties are common
    np.testing.assert_allclose(cost[:-1, inner], ref[:, inner], rtol=1e-4)
    assert np.all(np.abs(dx[:-1, inner] - shift[:, inner]) <= 0.5)  # sub-pixel stays within half a pixel


def _moving_texture(T, W, speed, noise, seed):
    rng = np.random.default_rng(seed)
    base = np.convolve(rng.random(W + 40 + int(speed * T)), np.ones(2) / 2, mode="same")
    xs = np.arange(W, dtype=np.float64)
    rows = [np.interp(xs - speed * t + 20 + speed * T, np.arange(len(base)), base) for t in range(T)]
    return (np.stack(rows) + rng.normal(0, noise, (T, W))).astype(np.float32)


def test_temporal_support_removes_false_matches_on_noisy_texture():
    img = _moving_texture(20, 200, 1.3, 0.12, seed=3)
    right = {}
    for k in (0, 1, 2):
        dx, _ = block_match(img, radius=3, max_shift=10, temporal_support=k)
        right[k] = float(np.mean(np.abs(dx[:, 20:180] - 1.3) < 0.5))
    assert right[1] > right[0] + 0.1, right
    assert right[2] >= right[1] - 0.02, right


def test_temporal_support_keeps_aliased_motion_and_the_last_row():
    img = _moving_texture(12, 160, 6.0, 0.0, seed=4)  # 6 px per frame
    dx, _ = block_match(img, temporal_support=1)
    assert np.median(np.abs(dx[:, 30:130] - 6.0)) < 0.2
    assert np.median(np.abs(dx[-1, 30:130] - 6.0)) < 0.3  # the last row continues the motion
    with pytest.raises(ValueError, match="temporal_support"):
        block_match(img, temporal_support=-1)
    with pytest.raises(ValueError, match="temporal_support"):
        MotionPathsConfig(temporal_support=-1)


def test_smooth_paths_keeps_lines_and_ends_and_reduces_noise():
    rng = np.random.default_rng(5)
    offsets = np.array([0, 30, 32, 60])
    t = np.r_[np.arange(30), np.arange(2), np.arange(28)]
    truth = np.r_[5.0 + 0.7 * t[:30], [1.0, 2.0], 40.0 - 0.3 * t[32:]].astype(np.float32)
    np.testing.assert_allclose(smooth_paths(offsets, truth), truth, atol=1e-5)  # straight: unchanged
    noisy = truth + rng.normal(0, 0.2, len(truth)).astype(np.float32)
    before = noisy.copy()
    out = smooth_paths(offsets, noisy)
    assert np.array_equal(noisy, before)  # input untouched
    assert np.array_equal(out[[0, 29, 30, 31, 32, 59]], noisy[[0, 29, 30, 31, 32, 59]])  # ends kept
    step = lambda v: np.diff(v[:30])  # noqa: E731
    assert np.std(step(out) - 0.7) < 0.5 * np.std(step(noisy) - 0.7)
    with pytest.raises(ValueError, match="offsets"):
        smooth_paths(np.array([0, 5]), noisy)


def test_trace_slice_smooth_zero_gives_raw_ridge_positions():
    T, W = 10, 40
    conf = np.zeros((T, W), np.float32)
    xs = 10 + np.array([0, 1, 1, 2, 3, 3, 4, 5, 5, 6])
    conf[np.arange(T), xs] = 1.0
    dx = np.ones((T, W), np.float32) * 0.6
    raw = trace_slice(dx, conf, smooth=0)[2]
    smooth = trace_slice(dx, conf)[2]
    np.testing.assert_array_equal(raw, xs.astype(np.float32))
    np.testing.assert_allclose(smooth, smooth_paths(np.array([0, T]), raw))
    assert not np.array_equal(raw, smooth)
