"""Visibility from geometry: a subset of the strands occludes as the hair it stands for."""

import numpy as np
import pytest

from dynhair.capture import Camera
from dynhair.geometry.visibility import hair_visibility, strand_visibility


def _veil_and_strand(n_front=400, seed=0):
    """``n_front`` vertical fibres spread over 2 cm, 20 cm before the origin, and one strand
    5 cm behind them (seen by a camera 1 m away)."""
    rng = np.random.default_rng(seed)
    z = np.linspace(0.02, -0.02, 9)
    x = rng.uniform(-0.01, 0.01, n_front)
    front = np.stack([np.repeat(x[:, None], 9, 1), np.full((n_front, 9), -0.2),
                      np.repeat(z[None], n_front, 0)], 2)
    back = np.stack([np.zeros(9), np.full(9, -0.15), z], 1)[None]
    return front, back


def test_a_subset_of_the_hair_hides_what_the_whole_hair_hides_when_it_stands_for_it():
    cam = Camera.look_at([0, -1.0, 0], [0, 0, 0], [0, 0, 1], 160, 120, 40.0)
    front, back = _veil_and_strand()
    whole = hair_visibility(cam, np.concatenate([front, back]))[-1]
    assert not whole[1:-1].any()                   # the whole veil hides the strand behind
    few = np.concatenate([front[:20], back])
    assert hair_visibility(cam, few)[-1].mean() > 0.5      # 20 thin fibres hide little
    stands_for = hair_visibility(cam, few, fibres_per_strand=400 / 20)
    assert not stands_for[-1, 1:-1].any()
    assert stands_for[:20].mean() > 0.9            # the front strands themselves stay seen
    # strand_visibility's hair_fibres gives the same per-strand share
    both = strand_visibility([cam, cam], few, hair_fibres=400)
    assert both.shape == (2, 21, 9) and np.array_equal(both[0], stands_for)
    assert np.array_equal(strand_visibility([cam], few, hair_fibres=10)[0],
                          hair_visibility(cam, few))       # never thinner than one fibre


def test_bad_fibre_counts_are_refused():
    cam = Camera.look_at([0, -1.0, 0], [0, 0, 0], [0, 0, 1], 160, 120, 40.0)
    front, _ = _veil_and_strand(4)
    with pytest.raises(ValueError, match="fibres_per_strand"):
        hair_visibility(cam, front, fibres_per_strand=0.5)
    with pytest.raises(ValueError, match="not both"):
        strand_visibility([cam], front, hair_fibres=100, fibres_per_strand=3)
