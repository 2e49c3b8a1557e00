import numpy as np
import pytest

from dynhair.spacetime.lengths import (
    correct_lengths,
    preferred_lengths,
    strand_lengths,
    trim_strands,
)


def test_correct_lengths_trims_only_frames_longer_than_the_mean():
    rng = np.random.default_rng(1)
    valid = rng.integers(1, 60, (12, 50))
    out = correct_lengths(valid)
    pref = np.floor((valid - 1).mean(0) + 0.5) + 1
    assert out.dtype == np.int16
    longer = valid > pref
    assert np.all(out[~longer] == valid[~longer])
    assert np.all(out[longer] == np.broadcast_to(pref, valid.shape)[longer])


def test_min_valid_leaves_failed_frames_out_of_the_mean():
    valid = np.array([[1], [21], [31]])
    assert correct_lengths(valid).ravel().tolist() == [1, 18, 18]
    assert correct_lengths(valid, min_valid=2).ravel().tolist() == [1, 21, 26]


def test_trim_strands_cuts_at_the_preferred_arc_length():
    rng = np.random.default_rng(2)
    steps = rng.normal(size=(3, 5, 19, 3))
    steps *= 0.003 / np.linalg.norm(steps, axis=-1, keepdims=True)
    s = np.concatenate([np.zeros((3, 5, 1, 3)), np.cumsum(steps, axis=2)], 2)   # (T, N, K, 3)
    valid = rng.integers(2, 21, (3, 5))
    lg = strand_lengths(s, valid)
    np.testing.assert_allclose(lg, (valid - 1) * 0.003, rtol=1e-6)
    pref = preferred_lengths(lg)
    out, nv = trim_strands(s, valid, pref)
    new = strand_lengths(out, nv)
    np.testing.assert_allclose(new, np.minimum(lg, pref[None]), atol=1e-6)
    same = lg <= pref[None] + 1e-12
    assert np.all(nv[same] == valid[same])
    np.testing.assert_allclose(out[same], s[same], atol=1e-6)
    t, i = np.argwhere(~same)[0]
    assert np.all(out[t, i, nv[t, i]:] == out[t, i, nv[t, i] - 1])
    with pytest.raises(ValueError, match="valid"):
        trim_strands(s, valid[0], pref)
