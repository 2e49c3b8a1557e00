"""Scoring directed ribbons against GT, and their picture."""

import numpy as np
import pytest

from dynhair.capture import Camera
from dynhair.evaluate.ribbons import dense_gt, draw_ribbons, score_ribbons
from dynhair.static.points import OrientedPoints
from dynhair.static.ribbons import Ribbons


def _gt():
    z = np.linspace(0, -0.1, 26)
    return np.stack([np.stack([np.full(26, 0.01 * i), np.zeros(26), z], 1) for i in range(3)])


def test_scores_tell_direction_and_coverage():
    gt = _gt()
    # two strands reconstructed, one of them backwards
    pts = np.concatenate([gt[0], gt[1][::-1]])
    s = score_ribbons(Ribbons(pts, [0, 26, 52], [0, 1], np.ones(52)), gt)["ribbons"]
    assert s["p@3mm"] == 1.0 and s["r@3mm"] == pytest.approx(2 / 3, abs=0.02)
    assert s["signed_p@3mm"] == pytest.approx(0.5, abs=0.03)
    assert s["direction_right"] == pytest.approx(0.5, abs=0.03)
    # 5 mm off: no match at 4 mm either
    far = score_ribbons(Ribbons(gt[0] + [0, 0.005, 0], [0, 26], [0], np.ones(26)), gt)["ribbons"]
    assert far["p@4mm"] == 0.0 and np.isnan(far["direction_right"])


def test_located_recall_and_the_points_before_linking():
    gt = _gt()
    vis = np.zeros((2, 3, 26), bool)
    vis[:, 0] = True                       # only strand 0 is seen by two views
    vis[0, 1] = True
    p, t, located = dense_gt(gt, vis)
    assert located.sum() == pytest.approx(len(p) / 3, abs=3)
    rib = Ribbons(gt[0], [0, 26], [0], np.ones(26))
    pts = OrientedPoints(gt[:2].reshape(-1, 3), np.tile([0, 0, 1.0], (52, 1)), np.ones(52))
    s = score_ribbons(rib, gt, vis, pts)
    assert s["ribbons"]["located_r@3mm"] == 1.0 and s["ribbons"]["r@3mm"] < 0.4
    assert s["points"]["p@3mm"] == 1.0 and s["points"]["num"] == 52
    with pytest.raises(ValueError, match="visibility"):
        dense_gt(gt, vis[:, :2])


def test_picture_is_red_at_the_root_and_yellow_at_the_tip():
    cam = Camera.look_at([0, -0.5, 0], [0, 0, 0], [0, 0, 1], 80, 60, 40.0)
    z = np.linspace(0.03, -0.03, 13)
    line = np.stack([np.zeros(13), np.zeros(13), z], 1)          # root on top
    img = draw_ribbons(np.full((60, 80, 3), 100, np.uint8), cam, Ribbons(line, [0, 13], [0], np.ones(13)))
    (root_uv, tip_uv), _ = cam.project(line[[0, -1]])
    r, tp = img[int(round(root_uv[1])), int(round(root_uv[0]))], img[int(round(tip_uv[1])), int(round(tip_uv[0]))]
    assert r.tolist()[0] == 255 and r[1] < 40 and tp[1] > 215 and tp[2] == 0
    assert img[0, 0].tolist() == [50, 50, 50]                      # the frame, darkened
    with pytest.raises(ValueError, match="image"):
        draw_ribbons(np.zeros((60, 80, 2)), cam, Ribbons(line, [0, 13], [0], np.ones(13)))
