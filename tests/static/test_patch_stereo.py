"""Slanted-patch photometric stereo (dynhair.static.patch_stereo), its SGM aggregation
(dynhair.static.sgm) and the Wei lift of orientations (dynhair.static.lift) on a drawn scene."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from line_scene import make_scene  # noqa: E402

from dynhair.static.lift import lift_directions  # noqa: E402
from dynhair.static.mvs import MVSParams, stack_views  # noqa: E402
from dynhair.static.patch_stereo import (  # noqa: E402
    PatchStereoParams,
    bandpass,
    patch_cost,
    patch_depth_map,
    sgm_depth_map,
)
from dynhair.static.sgm import sgm_aggregate, sgm_depths  # noqa: E402

PARAMS = PatchStereoParams(iterations=4, window_radius=3, window_step=1, neighbors=4)


@pytest.fixture(scope="module")
def scene():
    cams, images, masks, curves, gd, gdir = make_scene()
    # isolated 1-2 px curves: the field's own 1.5 px smoothing (see test_mvs.py)
    return cams, images, masks, curves, gd, gdir, stack_views(
        cams, images, masks, params=MVSParams(orientation_smooth_px=1.5))


def test_patch_depth_map_recovers_depth(scene):
    cams, _, _, _, gd, _, stack = scene
    dm = patch_depth_map(stack, cams, 2, [0, 0, 0], None, PARAMS)
    ok = dm.valid & np.isfinite(gd[2]) & (dm.cost <= 0.3)
    assert ok.sum() > 200
    err = np.abs(dm.depth[ok] - gd[2][ok])
    assert np.median(err) < 0.002 and (err < 0.003).mean() > 0.6   # 0.5 mm pixels
    ys, xs = np.nonzero(ok)
    uv, z = cams[2].project(dm.points[ys, xs])
    assert np.allclose(uv, np.stack([xs, ys], 1), atol=1e-3)


def test_patch_cost_is_lower_at_the_true_depth(scene):
    cams, _, _, _, gd, _, stack = scene
    ys, xs = np.nonzero(np.isfinite(gd[2]) & (stack.conf[2] > 0.3))
    pick = np.random.default_rng(0).permutation(len(xs))[:40]
    xs, ys = xs[pick], ys[pick]
    z = gd[2][ys, xs].astype(float)
    at = patch_cost(stack, 2, [1, 3], cams[2], xs, ys, z, np.zeros(len(z)), PARAMS)
    off = patch_cost(stack, 2, [1, 3], cams[2], xs, ys, z + 0.01, np.zeros(len(z)), PARAMS)
    assert np.all((at >= 0) & (at <= 1)) and np.median(at) < np.median(off)


def test_sgm_depth_map_recovers_depth(scene):
    cams, _, _, _, gd, _, stack = scene
    dm = sgm_depth_map(stack, cams, 2, [0, 0, 0], None, PARAMS, label_step_m=0.0005,
                       tilts_deg=(-40, 0, 40))
    ok = dm.valid & np.isfinite(gd[2]) & (dm.cost <= 0.3)
    assert ok.sum() > 200
    assert np.median(np.abs(dm.depth[ok] - gd[2][ok])) < 0.002


def test_sgm_smooths_a_noisy_label():
    cost = np.tile(np.array([1.0, 0.0, 1.0, 1.0], np.float32), (5, 1))
    cost[2] = [1.0, 1.0, 1.0, 0.9]                       # one pixel prefers label 3, weakly
    index = np.arange(5).reshape(1, 5)
    _, k = sgm_depths(sgm_aggregate(cost, index, 0.05, 0.5), 0.0, 1.0)
    assert k.tolist() == [1, 1, 1, 1, 1]
    _, k0 = sgm_depths(sgm_aggregate(cost, index, 0.0, 0.0), 0.0, 1.0)
    assert k0[2] == 3                                     # no penalties: each pixel alone
    with pytest.raises(ValueError, match="p1 <= p2"):
        sgm_aggregate(cost, index, 0.5, 0.1)


def test_lift_recovers_gt_directions(scene):
    cams, _, _, curves, gd, gdir, stack = scene
    ok = np.isfinite(gd[2])
    ys, xs = np.nonzero(ok)
    pts = cams[2].unproject(np.stack([xs, ys], 1).astype(float), gd[2][ys, xs])
    d, n = lift_directions(pts, stack)
    used = n >= 3
    dot = np.abs(np.sum(d[used] * gdir[2][ys, xs][used], 1))
    assert used.mean() > 0.3 and np.median(dot) > np.cos(np.radians(15))


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError, match="window_radius"):
        PatchStereoParams(window_radius=0)
    with pytest.raises(ValueError, match="min_views"):
        lift_directions(np.zeros((1, 3)), None, min_views=1)
    assert bandpass(np.ones((8, 8)), (0, 0)).dtype == np.float32


def test_auto_takes_the_patch_stereo_on_a_dense_rig(scene):
    from dynhair.static.depth import hair_depth_map as depth_map
    from dynhair.static.mvs import baseline_deg

    cams, _, _, _, gd, _, stack = scene
    assert 19 < baseline_deg(cams, [0, 0, 0], 2, 1) < 21        # the scene's views: 20° apart
    auto = depth_map(stack, cams, 2, [0, 0, 0], None, MVSParams(iterations=1))
    patch = depth_map(stack, cams, 2, [0, 0, 0], None, MVSParams(stereo="patch", iterations=1))
    np.testing.assert_array_equal(auto.depth, patch.depth)
    assert np.nanmax(auto.cost) <= MVSParams().patch_max_cost
    line = depth_map(stack, cams, 2, [0, 0, 0], None,
                     MVSParams(iterations=1, patch_max_baseline_deg=10))
    assert not np.array_equal(np.isfinite(line.depth), np.isfinite(auto.depth))
    with pytest.raises(ValueError, match="stereo"):
        MVSParams(stereo="sgm")
