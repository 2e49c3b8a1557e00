"""The depth ladder's pieces: GT splatting, per-view scores, the table, argument errors."""

import numpy as np
import pytest

from dynhair.capture import Camera
from dynhair.evaluate.depth_ladder import (
    DESIGNS,
    depth_ladder,
    format_ladder_table,
    fusion_sweep,
    gt_zbuffer,
    per_view_depth,
)
from dynhair.static.mvs import DepthMap


def _camera():
    return Camera.look_at([0.0, 0.0, -1.0], [0.0, 0.0, 0.0], [0.0, -1.0, 0.0], 64, 48, 40.0)


def test_gt_zbuffer_keeps_the_nearest_point_or_the_one_nearest_a_surface():
    cam = _camera()
    # two points on the same pixel's ray, 2 cm apart, with different tangents
    near = cam.unproject(np.array([[32.0, 24.0]]), np.array([0.99]))[0]
    far = cam.unproject(np.array([[32.0, 24.0]]), np.array([1.01]))[0]
    pts, tan = np.stack([far, near]), np.array([[1.0, 0, 0], [0, 1.0, 0]])
    gz, gd = gt_zbuffer(cam, pts, tan)
    assert gz[24, 32] == pytest.approx(0.99) and gd[24, 32].tolist() == [0, 1, 0]
    assert np.isinf(gz[0, 0]) and not gd[0, 0].any()          # no point falls there
    surface = np.full((48, 64), 1.012)
    gz, gd = gt_zbuffer(cam, pts, tan, surface)
    assert gz[24, 32] == pytest.approx(1.01) and gd[24, 32].tolist() == [1, 0, 0]


def test_per_view_depth_counts_misses_and_directions():
    h, w = 4, 5
    depth = np.full((h, w), np.nan, np.float32)
    direction = np.full((h, w, 3), np.nan, np.float32)
    depth[0, :4] = [1.0, 1.001, 1.01, 1.0]            # two within 3 mm, one 10 mm off, one ok
    direction[0, :4] = [[1, 0, 0], [0, 1, 0], [1, 0, 0], [1, 0, 0]]
    cost = np.where(np.isfinite(depth), 0.0, np.nan).astype(np.float32)
    dm = DepthMap(0, depth, np.zeros((h, w, 3), np.float32), direction, cost, cost.copy())
    surface_z = np.ones((h, w))
    surface_dir = np.zeros((h, w, 3))
    surface_dir[..., 0] = 1.0
    sel = np.zeros((h, w), bool)
    sel[0, :] = True                                  # 5 pixels, one without a hypothesis
    r = per_view_depth(dm, surface_z, surface_dir, sel)
    assert r["pixels"] == 5 and r["coverage"] == 0.8 and r["within_3mm"] == 0.6
    assert r["dir_30deg"] == pytest.approx(2 / 3, abs=1e-3)
    assert r["median_err_mm"] == pytest.approx(0.5, abs=0.01)


def test_table_and_bad_arguments():
    res = {"capture": "/x/cap", "views": 6, "size": [384, 288], "masks": "gtproj",
           "reference_views": [3, 5, 1], "orientation_err_deg": [7.9, None],
           "designs": {"a_lift": {"per_view": {3: {"within_3mm": 0.13}, 5: {"within_3mm": 0.15}},
                                  "mean": {"within_3mm": 0.14, "median_err_mm": 15.6,
                                           "coverage": 1.0, "dir_30deg": None},
                                  "fused_precision": 0.726, "fused_recall_seen": 0.075,
                                  "cpu_s_per_view": 0.04}}}
    table = format_ladder_table([res])
    assert "| cap (6, 384×288, gtproj) | 3,5,1 | 7.9 (–) | a_lift | 0.13 / 0.15 | **0.140** |" \
        in table and "| 0.726 | 0.075 | 0.04 |" in table
    assert set(DESIGNS) >= {"a", "a_lift", "b", "c", "c_lift", "d", "ceiling"}
    with pytest.raises(ValueError, match="unknown depth-ladder design"):
        depth_ladder("/nonexistent", designs=("e",))
    with pytest.raises(ValueError, match="min_views:depth_tol_m"):
        fusion_sweep([], [], None, None, ["3:0.003"])
