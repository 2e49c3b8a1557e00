"""Scores of oriented hair points against GT strands (dynhair.evaluate.hair_points)."""

import numpy as np
import pytest

from dynhair.evaluate.hair_points import densify_strands, score_hair_points


def _strands():
    s = np.linspace(0, 0.05, 11)
    a = np.stack([s, np.zeros(11), np.zeros(11)], 1)
    return np.stack([a, a + [0, 0.02, 0]])            # two parallel 5 cm strands, 2 cm apart


def test_densify_spacing_and_tangents():
    p, t, src = densify_strands(_strands(), 0.001)
    assert len(p) == 2 * 51
    first = p[src < 11]
    d = np.linalg.norm(np.diff(first[np.argsort(first[:, 0])], axis=0), axis=1)
    assert d.max() <= 0.001 + 1e-7
    assert np.allclose(t, [1, 0, 0])
    assert src.min() == 0 and src.max() == 21


def test_scores_follow_what_is_seen():
    gt = _strands()
    pts, tan, _ = densify_strands(gt[:1], 0.001)       # exactly the first strand
    vis = np.zeros((3, 2, 11), bool)
    vis[:2, 0] = True                                  # strand 0 seen by two views, 1 by none
    r = score_hair_points(pts + [0, 0.001, 0], tan, gt, vis)["3mm_30deg"]
    assert r["precision"] == 1.0 and r["recall_seen"] == 1.0 and r["recall_all"] == 0.5
    wrong = score_hair_points(pts, np.tile([0, 0, 1.0], (len(pts), 1)), gt, vis)["3mm_30deg"]
    assert wrong["precision"] == 0.0
    far = score_hair_points(pts + [0, 0.005, 0], tan, gt, vis)["3mm_30deg"]
    assert far["precision"] == 0.0 and far["recall_seen"] == 0.0


def test_bad_input():
    with pytest.raises(ValueError, match="strands must be"):
        densify_strands(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="visibility"):
        score_hair_points(np.zeros((1, 3)), np.ones((1, 3)), _strands(), np.zeros((2, 3, 3), bool))
