"""1D block matching (eq. 1) with temporal support, and the temporal smoothing of traced paths."""

import numpy as np
import pytest

from dynhair.motion.blockmatch import block_match, block_match_band
from dynhair.motion.extract import MotionPathsConfig
from dynhair.motion.tracing import fuse_displacements, smooth_paths, trace_slice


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


def test_trace_slice_fuse_and_smooth_options():
    T, W = 10, 40
    conf = np.zeros((T, W), np.float32)
    xs = 10 + np.array([0, 1, 1, 2, 3, 3, 4, 5, 5, 6])       # integer ridges of a 0.6 px/frame line
    conf[np.arange(T), xs] = 1.0
    dx = np.ones((T, W), np.float32) * 0.6
    raw = trace_slice(dx, conf, fuse=0, smooth=0)[2]
    np.testing.assert_array_equal(raw, xs.astype(np.float32))
    smooth = trace_slice(dx, conf, fuse=0, smooth=1)[2]
    np.testing.assert_allclose(smooth, smooth_paths(np.array([0, T]), raw))
    fused = trace_slice(dx, conf)[2]                            # default: fused with the shifts
    np.testing.assert_allclose(fused, fuse_displacements(np.array([0, T]), np.arange(T), raw, dx, 10.0))
    truth = 10.0 + 0.6 * np.arange(T) + np.mean(xs - 10.0 - 0.6 * np.arange(T))
    assert np.abs(fused - truth).max() < 0.5 * np.abs(raw - truth).max()  # the steps follow dx


def test_fuse_displacements_weights_ridges_against_shifts():
    rng = np.random.default_rng(2)
    offsets = np.array([0, 20, 21, 40])                          # a one-sample path in the middle
    t = np.r_[np.arange(20), [3], np.arange(19)]
    truth = np.r_[5.0 + 0.8 * np.arange(20), [7.0], 50.0 - 0.5 * np.arange(19)]
    dx = np.zeros((20, 64), np.float32)
    dx[:, :30] = 0.8                                             # the first path's region
    dx[:, 30:] = -0.5
    ridge = truth + rng.normal(0, 0.3, len(truth))
    before = ridge.copy()
    np.testing.assert_allclose(fuse_displacements(offsets, t, ridge, dx, 0.0), ridge, atol=1e-5)
    out = fuse_displacements(offsets, t, ridge, dx, 10.0)
    assert np.array_equal(ridge, before)
    assert out[20] == np.float32(ridge[20])                     # nothing to fuse with
    for a, b in ((0, 20), (21, 40)):
        assert np.abs(np.diff(out[a:b]) - np.diff(truth[a:b])).max() < 0.1
        assert np.std(out[a:b] - truth[a:b]) < 0.5 * np.std(ridge[a:b] - truth[a:b])
    with pytest.raises(ValueError, match="sample frames"):
        fuse_displacements(offsets, t + 5, ridge, dx)


def test_band_patch_beats_row_window_on_noisy_texture():
    # fine vertical texture moving 1.5 px/frame, with heavy per-frame noise (like a render's
    # sampling noise on sub-pixel hair): the 5-row patch averages the noise away
    rng = np.random.default_rng(4)
    T, R, W, v = 10, 9, 96, 1.5
    tex = rng.random(400).astype(np.float32)
    xs = np.arange(W)[None, :] - v * np.arange(T)[:, None] + 100
    rows = np.interp(xs, np.arange(400), tex).astype(np.float32)   # (T, W), same in every row
    band = np.repeat(rows[:, None], R, axis=1) + rng.normal(0, 0.12, (T, R, W)).astype(np.float32)
    before = band.copy()
    one, _ = block_match_band(band, 0, rows=(4, 5))
    patch, cost = block_match_band(band, 2, rows=(4, 5))
    assert np.array_equal(band, before) and patch.shape == cost.shape == (T, 1, W)
    inner = np.s_[1:-1, 0, 15:-15]
    err1 = np.abs(one[inner] - v)
    err5 = np.abs(patch[inner] - v)
    assert np.median(err5) < 0.6 * np.median(err1)
    assert np.mean(err5 < 0.5) > 0.8 and np.mean(err5 < 0.5) > np.mean(err1 < 0.5) + 0.05
    d1, _ = block_match(band[:, 4], color=False)                  # block_match = the 1-row band
    np.testing.assert_allclose(d1, one[:, 0])
    with pytest.raises(ValueError, match="rows"):
        block_match_band(band, 2, rows=(5, 3))


def test_extract_view_paths_same_across_band_borders():
    # the patch rows read across band borders (halo rows), so the band size changes nothing
    from dynhair.evaluate.motion_bench import _InMemorySource
    from dynhair.motion.extract import extract_view_paths

    rng = np.random.default_rng(1)
    T, H, W = 8, 24, 1024
    tex = rng.random(1100)
    xs = np.arange(W)[None, :] - 1.2 * np.arange(T)[:, None] + 50
    img = np.interp(xs, np.arange(1100), tex)[:, None, :] * (0.6 + 0.4 * np.linspace(0, 1, H))[None, :, None]
    frames = np.repeat((img * 255).astype(np.uint8)[..., None], 3, axis=3)
    small = MotionPathsConfig(memory_mb=1)   # 1 MB / (T · W · 16 B) - 2 · 2 halo rows = 4-row bands
    one = extract_view_paths(_InMemorySource(frames), MotionPathsConfig())
    many = extract_view_paths(_InMemorySource(frames), small)
    assert one.num_samples > 100
    for k in ("slice", "t", "x"):
        np.testing.assert_array_equal(getattr(one, k), getattr(many, k))
    assert small.patch_rows == 2
