"""Line-aware stereo (dynhair.static.mvs) and fusion (dynhair.static.fusion) on a drawn scene."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from line_scene import make_scene  # noqa: E402

from dynhair.capture.camera import Camera  # noqa: E402
from dynhair.evaluate.geometry import precision_recall  # noqa: E402
from dynhair.static.depth import hair_depth_map  # noqa: E402
from dynhair.static.fusion import consistency_counts, fuse_depth_maps, reconstruct_hair_points  # noqa: E402
from dynhair.static.mvs import (  # noqa: E402
    DepthMap,
    MVSParams,
    depth_map,
    head_depth,
    hull_depth_range,
    select_neighbors,
    stack_views,
)

# a tiny scene: 4 sweeps; its views are 20° apart, where "auto" would take the patch stereo;
# its curves are isolated 1-2 px lines, which the captures' 5 px orientation smoothing would
# blur into the background, so the field's own 1.5 px
PARAMS = MVSParams(min_confidence=0.1, n_orientations=36, iterations=4, stereo="line",
                   orientation_smooth_px=1.5)


@pytest.fixture(scope="module")
def scene():
    cams, images, masks, curves, gd, gdir = make_scene()
    return cams, images, masks, curves, gd, gdir, stack_views(cams, images, masks, params=PARAMS)


def test_depth_map_recovers_depth_and_direction(scene):
    cams, _, _, _, gd, gdir, stack = scene
    dm = depth_map(stack, cams, 2, [0, 0, 0], None, PARAMS)
    ok = dm.valid & np.isfinite(gd[2]) & (dm.cost <= PARAMS.max_cost)
    assert ok.sum() > 200
    err = np.abs(dm.depth[ok] - gd[2][ok])
    dot = np.abs(np.sum(dm.direction[ok] * gdir[2][ok], -1))
    assert np.median(err) < 0.002                        # 2 mm at 0.6 m, 0.5 mm pixels
    assert (err < 0.003).mean() > 0.7
    assert (dot > np.cos(np.radians(20))).mean() > 0.6
    # the hair_depth step: the same search (PARAMS.stereo is "line"), directions lifted from
    # the views' orientations; on this scene of few crossing curves a point's projection often
    # lands on another curve, so a little below the line's
    lifted = hair_depth_map(stack, cams, 2, [0, 0, 0], None, PARAMS)
    assert np.allclose(lifted.depth[ok], dm.depth[ok])
    dot = np.abs(np.sum(lifted.direction[ok] * gdir[2][ok], -1))
    assert (dot > np.cos(np.radians(20))).mean() > 0.5
    with pytest.raises(ValueError, match="directions"):
        MVSParams(directions="up")
    # the line projects onto the pixel's own ray: unproject the depth, get the point
    ys, xs = np.nonzero(ok)
    uv, z = cams[2].project(dm.points[ys, xs])
    assert np.allclose(uv, np.stack([xs, ys], 1), atol=1e-3)
    assert np.allclose(z, dm.depth[ys, xs], atol=1e-5)


def test_fused_points_are_precise(scene):
    cams, images, masks, curves, *_ = scene
    tg = np.gradient(curves, axis=1)
    tg /= np.linalg.norm(tg, axis=-1, keepdims=True)
    line = reconstruct_hair_points(images, masks, cams, params=replace(PARAMS, directions="line"))
    r = precision_recall(line.points, line.tangents, curves.reshape(-1, 3), tg.reshape(-1, 3))
    assert r.precision > 0.85 and r.recall > 0.5
    # lifted directions (default): at a wrong depth two views' points get the same lifted
    # direction and pass the angle check together, so on these few crossing curves
    # precision falls (0.93 -> 0.78); on the captures recall rises more (docs/hair_points.md)
    pts = reconstruct_hair_points(images, masks, cams, params=PARAMS)
    r = precision_recall(pts.points, pts.tangents, curves.reshape(-1, 3), tg.reshape(-1, 3))
    assert r.precision > 0.7 and r.recall > 0.5
    assert pts.confidence.min() >= 0 and pts.confidence.max() <= 1
    assert set(np.unique(pts.view)) <= set(range(len(cams)))


def test_consistency_rejects_an_outlier(scene):
    cams, _, _, _, _, _, stack = scene
    maps = [depth_map(stack, cams, r, [0, 0, 0], None, PARAMS) for r in range(len(cams))]
    flat, _, _, _, _, n = consistency_counts(maps, cams, PARAMS)[0]
    # a hypothesis of view 0 that three views confirm, moved 2 cm along its ray
    i = np.flatnonzero(n >= 3)[0]
    y, x = np.divmod(flat[i], cams[0].width)
    dm = maps[0]
    depth, points = dm.depth.copy(), dm.points.copy()
    depth[y, x] += 0.02
    points[y, x] = cams[0].unproject([[x, y]], [depth[y, x]])[0]
    moved = DepthMap(0, depth, points, dm.direction, dm.cost, dm.tilt)
    flat2, _, _, _, _, n2 = consistency_counts([moved, *maps[1:]], cams, PARAMS)[0]
    assert n2[flat2 == flat[i]][0] == 1
    p = MVSParams(**{**PARAMS.__dict__, "voxel_m": 0.0})
    fused = fuse_depth_maps([moved, *maps[1:]], cams, p)
    assert np.linalg.norm(fused.points - points[y, x], axis=1).min() > 0.005
    fused0 = fuse_depth_maps(maps, cams, p)
    assert np.linalg.norm(fused0.points - dm.points[y, x], axis=1).min() < 0.003


def test_head_blocks_hypotheses_behind_it(scene):
    cams, _, _, _, gd, _, stack = scene
    cam = cams[2]
    # a big wall of two triangles 1 cm in front of the origin, facing camera 2
    f = -cam.center / np.linalg.norm(cam.center)
    a = np.cross(f, [0, 0, 1])
    a /= np.linalg.norm(a)
    b = np.cross(f, a)
    p0 = -0.01 * f
    verts = np.array([p0 + 0.5 * (sa * a + sb * b) for sa, sb in [(-1, -1), (1, -1), (1, 1), (-1, 1)]])
    hz = head_depth(cam, verts, np.array([[0, 1, 2], [0, 2, 3]]))
    assert np.isfinite(hz).all()
    dm = depth_map(stack, cams, 2, [0, 0, 0], hz, PARAMS)
    assert (dm.depth[dm.valid] <= hz[dm.valid] - PARAMS.head_margin_m + 1e-6).all()
    behind = dm.valid & np.isfinite(gd[2]) & (gd[2] > hz + 0.005)
    assert behind.sum() > 50                      # the wall hides hair the stereo would find


def test_hull_range_brackets_the_true_depth(scene):
    cams, _, _, _, gd, _, stack = scene
    ys, xs = np.nonzero(np.isfinite(gd[1]))
    lo, hi = hull_depth_range(cams[1], stack, 1, xs, ys, [0, 0, 0], 0.2, 200)
    z = gd[1][ys, xs]
    ok = np.isfinite(lo)
    assert ok.mean() > 0.95
    inside = (z[ok] >= lo[ok] - 0.003) & (z[ok] <= hi[ok] + 0.003)
    assert inside.mean() > 0.95
    assert np.median(hi[ok] - lo[ok]) < 0.2       # carved well below the 40 cm chord


def test_hull_keeps_hair_a_view_sees_behind_the_head(scene):
    cams, images, masks, _, gd, _, _ = scene
    # view 0 sees no hair: the head hides it (its z-buffer 5 cm from the camera everywhere)
    empty = [np.zeros_like(masks[0]), *masks[1:]]
    hz = [np.full(masks[0].shape, 0.05, np.float32),
          *[np.full(m.shape, np.inf, np.float32) for m in masks[1:]]]
    stack = stack_views(cams, images, empty, params=PARAMS, head_z=hz)
    ys, xs = np.nonzero(np.isfinite(gd[1]))
    lo, hi = hull_depth_range(cams[1], stack, 1, xs, ys, [0, 0, 0], 0.2, 200)
    z = gd[1][ys, xs]
    assert ((z >= lo - 0.003) & (z <= hi + 0.003)).mean() > 0.95
    lo2, hi2 = hull_depth_range(cams[1], stack, 1, xs, ys, [0, 0, 0], 0.2, 200,
                                head_occludes=False)
    # the empty mask alone carves the hair away (but where view 0 does not see)
    assert ((z >= lo2 - 0.003) & (z <= hi2 + 0.003)).mean() < 0.25


def test_fusion_window_finds_agreement_a_pixel_away(scene):
    cams, _, _, _, _, _, stack = scene
    maps = [depth_map(stack, cams, r, [0, 0, 0], None, PARAMS) for r in range(len(cams))]
    # every other pixel of the other views' maps dropped, as holes in a real map
    holed = [maps[0]]
    for dm in maps[1:]:
        cost = dm.cost.copy()
        cost[:, ::2] = np.nan
        holed.append(DepthMap(dm.view, dm.depth, dm.points, dm.direction, cost, dm.tilt))
    n0 = consistency_counts(holed, cams, MVSParams(**{**PARAMS.__dict__, "match_radius_px": 0}))[0][-1]
    p1 = MVSParams(**{**PARAMS.__dict__, "match_radius_px": 1})
    n1 = consistency_counts(holed, cams, p1)[0][-1]
    assert (n1 >= n0).all() and (n1 >= 2).mean() > (n0 >= 2).mean() + 0.1


def test_select_neighbors_by_angle():
    cams = [Camera.look_at([np.sin(a), -np.cos(a), 0], [0, 0, 0], [0, 0, 1], 64, 48, 40)
            for a in np.radians([0, 30, -10, 2, 100])]
    assert select_neighbors(cams, [0, 0, 0], 0, 3).tolist() == [2, 1]
    assert select_neighbors(cams, [0, 0, 0], 0, 1).tolist() == [2]


def test_bad_inputs(scene):
    cams, images, masks, *_ = scene
    with pytest.raises(ValueError, match="at least 2 views"):
        stack_views(cams[:1], images[:1], masks[:1])
    with pytest.raises(ValueError, match="one image and one mask"):
        stack_views(cams, images[:-1], masks)
    with pytest.raises(ValueError, match="must match the camera"):
        stack_views(cams, [im[:10] for im in images], masks)
    with pytest.raises(ValueError, match="best_k"):
        MVSParams(neighbors=2, best_k=3)
    with pytest.raises(ValueError, match="alpha"):
        MVSParams(alpha=1.5)
    stack = scene[-1]
    with pytest.raises(ValueError, match="head_z"):
        depth_map(stack, cams, 0, [0, 0, 0], np.zeros((3, 3)), PARAMS)
    with pytest.raises(ValueError, match="reference view"):
        depth_map(stack, cams, 9, [0, 0, 0], None, PARAMS)
    with pytest.raises(ValueError, match="head_faces"):
        head_depth(cams[0], np.zeros((3, 3)), np.array([[0, 1, 5]]))
