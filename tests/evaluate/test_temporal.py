"""Temporal metrics: jitter ratio, identity persistence, motion against no motion."""

import numpy as np
import pytest

from dynhair.evaluate.temporal import identity_share, jitter, jitter_ratio, motion_error


def _seq(n=20, k=12, frames=6, seed=0):
    rng = np.random.default_rng(seed)
    s = np.linspace(0, 0.1, k)[None, :, None]
    roots = rng.uniform(-0.05, 0.05, (n, 1, 3))
    out = []
    for t in range(frames):
        d = np.array([0.1 * np.sin(0.3 * t), -1.0, 0.0])
        out.append(roots + s * d)
    return np.stack(out)


def test_jitter_ratio_of_gt_is_one_and_noise_raises_it():
    gt = _seq()
    assert jitter_ratio(gt, gt) == pytest.approx(1.0)
    noisy = gt + np.random.default_rng(1).normal(0, 0.001, gt.shape)
    assert jitter_ratio(noisy, gt) > 3
    with pytest.raises(ValueError, match="T >= 3"):
        jitter(gt[:2])


def test_identity_kept_by_gt_and_lost_by_swapping_strands():
    gt = _seq()
    assert identity_share(gt, gt).share == 1.0
    swapped = gt.copy()
    perm = np.random.default_rng(2).permutation(gt.shape[1])
    swapped[3:] = gt[3:, perm]                    # strands change identity from frame 3
    moved = perm != np.arange(gt.shape[1])
    res = identity_share(swapped, gt)
    assert not res.kept[moved].any() and res.kept[~moved].all()
    # a resampled, trimmed strand is still the same hair
    trimmed = gt[:, :, :8] + 0.0003
    assert identity_share(trimmed, gt).share == 1.0


def test_motion_error_is_zero_for_gt_and_one_for_no_motion():
    gt = _seq()
    assert motion_error(gt, gt)["share"] == pytest.approx(0.0, abs=1e-9)
    still = np.repeat(gt[:1], len(gt), 0)
    r = motion_error(still, gt, frames=[0])
    assert r["share"] == pytest.approx(1.0, abs=1e-6) and r["scored"] == 1.0
