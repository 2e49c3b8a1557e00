"""The visual hull of the hair masks lets strands fill the hair where the ribbons are sparse."""

import cv2
import numpy as np
from spacetime_samples import cameras, swinging_sequence

from dynhair.evaluate.coverage import view_coverage
from dynhair.spacetime.frame import GrowParams, frame_strands
from dynhair.spacetime.grid import VoxelGrid
from dynhair.spacetime.hull import HairHull


def _scene():
    gt = swinging_sequence(n=12, k=30, frames=1)[0]               # 10 cm strands along +y
    cams = cameras()
    masks = []
    for c in cams:
        m = np.zeros((c.height, c.width), np.uint8)
        uv = c.project(gt.reshape(-1, 3))[0].reshape(len(gt), -1, 2)
        cv2.polylines(m, [np.round(u).astype(np.int32) for u in uv], False, 1, 3)
        masks.append(m.astype(bool))
    return gt, cams, masks


def test_hull_holds_the_hair_and_carves_the_rest():
    gt, cams, masks = _scene()
    hull = HairHull.from_views(cams, masks, dilate_px=1, min_views=3)
    assert hull.contains(gt.reshape(-1, 3)).mean() > 0.95
    far = gt.reshape(-1, 3) + [0.1, 0.0, 0.0]                       # 10 cm to the side
    assert hull.contains(far).mean() < 0.05
    g = VoxelGrid.around(gt.reshape(-1, 3), voxel=0.003, margin=0.02)
    inside = hull.carve(g)
    assert 0 < inside.mean() < 0.4
    lo, hi = hull.bounds(gt[:, 0].mean(0), radius_m=0.2, voxel_m=0.01)
    assert np.all(lo <= gt.reshape(-1, 3).min(0)) and np.all(hi >= gt.reshape(-1, 3).max(0))


def test_strands_grow_into_the_hull_past_sparse_ribbons():
    gt, cams, masks = _scene()
    top = gt[:, :9]                                                   # ribbons: the top 3 cm
    offsets = np.arange(0, top.size // 3 + 1, 9)
    d0 = gt[:, 1] - gt[:, 0]
    d0 /= np.linalg.norm(d0, axis=1, keepdims=True)
    p = GrowParams(max_points=45, distance_method="euclidean", margin_m=0.01)
    plain = frame_strands(top.reshape(-1, 3), offsets, gt[:, 0], d0, params=p)
    hull = HairHull.from_views(cams, masks, dilate_px=1, min_views=3)
    filled = frame_strands(top.reshape(-1, 3), offsets, gt[:, 0], d0, params=p, hull=hull)
    length = [float(np.mean((fs.valid - 1) * p.step_m)) for fs in (plain, filled)]
    assert length[0] < 0.05 and length[1] > 0.08, length              # GT: 10 cm
    cov = [np.mean([view_coverage(c, m, fs.strands, fs.valid)[0] for c, m in zip(cams, masks)])
           for fs in (plain, filled)]
    inside = np.mean([view_coverage(c, m, filled.strands, filled.valid)[1]
                      for c, m in zip(cams, masks)])
    assert cov[1] > cov[0] + 0.2 and cov[1] > 0.8 and inside > 0.9, (cov, inside)
