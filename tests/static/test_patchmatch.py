"""The PatchMatch driver shared by the line and patch stereos (dynhair.static.patchmatch)."""

from __future__ import annotations

import sys
from pathlib import Path

import numba
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from line_scene import make_scene  # noqa: E402

from dynhair.static.mvs import MVSParams, depth_map, stack_views  # noqa: E402
from dynhair.static.patch_stereo import PatchStereoParams, patch_depth_map  # noqa: E402
from dynhair.static.patchmatch import patchmatch  # noqa: E402


@numba.njit
def _toy_cost(p, z, tilt, args):
    z_true, t_true = args
    return (z - z_true[p]) ** 2 + 1e-4 * (tilt - t_true[p]) ** 2


@numba.njit
def _keep(q, p, depth, tilt, xn, e1, e2, max_tilt):
    return depth[q], tilt[q]


@numba.njit
def _toy_search(xs, ys, index, lo, hi, z_true, t_true, iterations, seed):
    P = xs.shape[0]
    z = np.zeros((P, 2))
    e = np.zeros((P, 3))
    return patchmatch(_toy_cost, _keep, (z_true, t_true), xs, ys, index, z, e, e, lo, hi, 1.0,
                      iterations, 3, seed)


def _toy(iterations, seed):
    ys, xs = np.nonzero(np.ones((12, 16), bool))
    index = np.arange(len(xs)).reshape(12, 16)
    z_true = 0.5 + 0.001 * xs                               # a slanted plane, 1 mm per pixel
    return _toy_search(xs, ys, index, np.full(len(xs), 0.4), np.full(len(xs), 0.7), z_true,
                       np.zeros(len(xs)), iterations, seed), z_true


def test_driver_converges_and_is_deterministic():
    (z0, _, c0), _ = _toy(0, 1)
    (z, t, c), z_true = _toy(4, 1)
    assert np.all(c <= c0)                                   # a sweep never loses a pixel
    assert np.median(np.abs(z - z_true)) < 0.004 < np.median(np.abs(z0 - z_true))
    (z2, t2, c2), _ = _toy(4, 1)
    assert np.array_equal(z, z2) and np.array_equal(t, t2) and np.array_equal(c, c2)
    (z3, _, _), _ = _toy(4, 2)
    assert not np.array_equal(z, z3)


# both stereos' maps of view 2 of the line scene as 572969b (the two copies of the search
# this driver replaced) gave them: sums over the valid pixels (1553 each)
BEFORE = {"line": (912.7396848797798, 132.50779781417805, 285.16268318891525),
          "patch": (908.0593462586403, 42.41249073932704, 303.34369351761416)}


@pytest.fixture(scope="module")
def scene():
    params = MVSParams(min_confidence=0.1, n_orientations=36, iterations=4, stereo="line",
                       orientation_smooth_px=1.5)
    cams, images, masks, *_ = make_scene()
    return cams, params, stack_views(cams, images, masks, params=params)


def test_both_stereos_give_the_maps_they_gave_before_the_driver(scene):
    cams, params, stack = scene
    maps = {"line": depth_map(stack, cams, 2, [0, 0, 0], None, params),
            "patch": patch_depth_map(stack, cams, 2, [0, 0, 0], None, PatchStereoParams(
                iterations=4, window_radius=3, window_step=1, neighbors=4))}
    for name, dm in maps.items():
        assert dm.valid.sum() == 1553
        got = [np.nansum(a.astype(np.float64)) for a in (dm.depth, dm.tilt, dm.cost)]
        assert np.allclose(got, BEFORE[name], rtol=1e-12, atol=0), name
