"""The GT stand-in for the line-aware MVS's oriented points."""

import numpy as np
import pytest

from dynhair.capture import Camera
from dynhair.synth.hair_points import standin_hair_points


def _scene():
    cams = [Camera.look_at([x, -0.5, 0], [0, 0, 0], [0, 0, 1], 160, 120, 40.0) for x in (-0.2, 0, 0.2)]
    z = np.linspace(0.05, -0.05, 30)
    strands = np.stack([np.stack([np.full(30, 0.01 * i), np.zeros(30), z], 1) for i in range(4)])
    vis = np.ones((3, 4, 30), bool)
    vis[1:, 3] = False                        # strand 3: one view only
    return strands, vis, cams


def test_points_follow_the_seen_strands_with_the_asked_noise():
    strands, vis, cams = _scene()
    pts = standin_hair_points(strands, vis, cams, noise_m=0.001, outlier_fraction=0, seed=1)
    x = pts.points[:, 0]
    assert np.all(np.abs(x - 0.03) > 0.004)                      # nothing from strand 3
    err = np.abs(x - np.round(x / 0.01) * 0.01)
    assert 0.0003 < np.sqrt(np.mean(err ** 2)) < 0.0009          # ~1 mm RMS over 3 axes
    assert abs(np.mean(pts.tangents[:, 2] > 0) - 0.5) < 0.1        # signs random
    assert np.all(np.abs(pts.tangents[:, 2]) > 0.95)
    per_view = np.bincount(pts.view, minlength=3)
    # about a point per pixel of strand in each view: a 10 cm strand spans ~25 px here
    assert np.all(per_view > 3 * 20) and np.all(per_view < 3 * 60)


def test_outliers_and_bad_input():
    strands, vis, cams = _scene()
    clean = standin_hair_points(strands, vis, cams, outlier_fraction=0)
    noisy = standin_hair_points(strands, vis, cams, outlier_fraction=0.1)
    assert len(noisy) == len(clean) + round(0.1 * len(clean))
    assert noisy.confidence[len(clean):].max() < 0.5 <= clean.confidence.min()
    with pytest.raises(ValueError, match="visibility"):
        standin_hair_points(strands, vis[:2], cams)
    with pytest.raises(ValueError, match="strands"):
        standin_hair_points(strands[0], vis, cams)
