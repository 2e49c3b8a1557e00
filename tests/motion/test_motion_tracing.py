"""Tracing motion paths: known trajectories are followed to sub-pixel accuracy."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from motion_slice_samples import line_slice_image, match_paths  # noqa: E402

from dynhair.motion.detector import slice_directions, slice_ridges  # noqa: E402
from dynhair.motion.tracing import trace_slice  # noqa: E402

T, W = 60, 200
t = np.arange(T)
TRAJECTORIES = [30.0 + 0.8 * t,                                  # straight, moving right
                110.0 + 6.0 * np.sin(2 * np.pi * t / 60.0),      # sinusoidal (gentle curvature)
                185.0 - 0.4 * t]                                 # straight, moving left


def test_straight_and_sinusoidal_trajectories_are_followed_within_half_a_pixel():
    img = line_slice_image(TRAJECTORIES, W, seed=4)
    dx, ridge = slice_ridges(img)
    default = trace_slice(dx, ridge)[0]  # lobe = 1.5 lets a few 2-frame lobe fragments through
    assert (np.diff(default) == T).sum() == len(TRAJECTORIES) and np.diff(default).max() == T
    assert np.all(np.diff(default)[np.diff(default) < T] <= 3)
    offsets, ts, xs, conf = trace_slice(dx, ridge, lobe=3.0)
    assert len(offsets) - 1 == len(TRAJECTORIES)  # one path each: no side-lobe copies, no noise paths
    for (i, _, err), c in zip(match_paths(offsets, ts, xs, TRAJECTORIES), TRAJECTORIES):
        a, b = offsets[i], offsets[i + 1]
        assert b - a == T  # the whole sequence
        assert np.array_equal(ts[a:b], t)
        inner = err[1:-1]  # the first / last frame see the slice border (symmetric padding)
        assert inner.max() < 0.5, inner.max()
        assert err.max() < 1.0
    assert ts.dtype == np.int32 and xs.dtype == np.float32
    assert np.all((conf > 0.3) & (conf <= 1.0))


def test_aliased_line_is_one_path():
    c = 15.0 + 3.0 * t[:40]
    img = line_slice_image([c], 160, amplitude=0.6, background=0.2, line_sigma=0.6, seed=5)
    dx, ridge = slice_ridges(img)
    offsets, ts, xs, _ = trace_slice(dx, ridge)
    assert offsets[1] == 40 and np.all(np.diff(offsets)[1:] <= 3)  # at most lobe fragments besides
    assert np.abs(xs[:40] - c)[1:-1].max() < 0.5
    offsets, ts, xs, _ = trace_slice(dx, ridge, lobe=3.0)
    assert len(offsets) == 2 and offsets[1] == 40


def test_crossing_paths_stop_instead_of_jumping():
    a = 20.0 + 1.0 * t[:40]
    b = 60.0 - 1.0 * t[:40]  # crosses a at t = 20
    img = line_slice_image([a, b], 80, seed=6)
    dx, ridge = slice_ridges(img)
    offsets, ts, xs, _ = trace_slice(dx, ridge)
    long_paths = 0
    for i in range(len(offsets) - 1):
        s, e = offsets[i], offsets[i + 1]
        assert np.all(np.abs(np.diff(xs[s:e])) < 2.5)  # no jumps between strands
        if e - s >= 10:  # the real trajectories (short ones come from the lines' overlap)
            err = np.minimum(np.abs(xs[s:e] - a[ts[s:e]]), np.abs(xs[s:e] - b[ts[s:e]]))
            assert np.median(err) < 0.5
            long_paths += 1
    assert long_paths >= 4  # each line before and after the crossing


def test_ridge_is_the_signed_unclipped_confidence():
    img = line_slice_image([TRAJECTORIES[0]], 120, seed=7)
    dx, ridge = slice_ridges(img)
    dx2, conf = slice_directions(img)
    np.testing.assert_array_equal(dx, dx2)
    np.testing.assert_allclose(np.minimum(np.abs(ridge), 1), conf)
    assert ridge.max() > 1.0 and ridge.min() < -0.3  # line tops above 1, side lobes negative


def test_single_pixel_detections_make_no_path_and_threshold_is_strict():
    conf = np.zeros((5, 10), np.float32)
    conf[2, 4] = 1.0  # isolated: a path of length 1 is discarded
    offsets, ts, xs, _ = trace_slice(np.zeros_like(conf), conf)
    assert len(offsets) == 1 and len(ts) == 0
    conf[:, 6] = 0.3  # exactly the threshold: not above it
    assert len(trace_slice(np.zeros_like(conf), conf)[1]) == 0
    with pytest.raises(ValueError, match="both be"):
        trace_slice(np.zeros((4, 4)), np.zeros((4, 5)))
