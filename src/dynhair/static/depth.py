"""§3's hair_depth step: one reference view's depth and direction map, from the stereo that suits
the rig, with directions lifted from the views' 2D orientations.

* **depth**: ``MVSParams.stereo``: ``"auto"`` (default) takes the slanted-patch photometric
  PatchMatch (:func:`dynhair.static.patch_stereo.patch_depth_map`) for a reference view whose
  nearest neighbour is at most ``patch_max_baseline_deg`` away at the hair (a dense rig such as
  the paper's), the line-aware PatchMatch (:func:`dynhair.static.mvs.depth_map`) otherwise;
  ``"line"`` / ``"patch"`` force one. The patch stereo's hypotheses above ``patch_max_cost``
  are dropped.
* **direction**: ``MVSParams.directions``: ``"lift"`` (default) the least-squares intersection
  of the 2D orientation planes of every view that sees the point
  (:func:`dynhair.static.lift.lift_directions`, Wei et al. 2005; the hypothesis' line where
  fewer than two views do); ``"line"`` the hypothesis' own line.

Measured (docs/hair_points.md, the issue 23 depth ladder; four reference views, fused at
3 mm / 30°): lifting raises the fused recall on every capture (standard 0.22 → 0.33, the 21-view
rig 0.12 → 0.28, 6 views at 384×288 0.034–0.042 → 0.047–0.048); on the rig (neighbours 20–27°
apart) the patch stereo with lifted directions reaches 0.42, while on the captures whose
neighbours are 37° or more apart the line stereo's recall is the higher.
"""

from __future__ import annotations

import numpy as np

from .lift import lift_directions
from .mvs import DepthMap, MVSParams, ViewStack, baseline_deg, depth_map, select_neighbors
from .patch_stereo import PatchStereoParams, patch_depth_map

__all__ = ["hair_depth_map", "uses_patch_stereo"]


def uses_patch_stereo(cameras, center, reference: int, params: MVSParams = MVSParams()) -> bool:
    """Whether :func:`hair_depth_map` takes the patch stereo for this reference view.

    Examples
    --------
    >>> from dynhair.capture import Camera
    >>> cams = [Camera.look_at([np.sin(a), -np.cos(a), 0], [0, 0, 0], [0, 0, 1], 64, 48, 40)
    ...         for a in np.radians([0, 25, 50])]
    >>> uses_patch_stereo(cams, [0, 0, 0], 0), uses_patch_stereo(cams, [0, 0, 0], 0,
    ...                                                            MVSParams(stereo="line"))
    (True, False)
    """
    if params.stereo != "auto":
        return params.stereo == "patch"
    cams = list(cameras)
    nb = select_neighbors(cams, center, reference, 1, params.min_angle_deg, params.max_angle_deg)
    return bool(len(nb)) and baseline_deg(cams, center, reference, int(nb[0])) \
        <= params.patch_max_baseline_deg


def hair_depth_map(stack: ViewStack, cameras, reference: int, center, head_z=None,
                   params: MVSParams = MVSParams(), image=None) -> DepthMap:
    """The hair_depth step of one reference view (the stereo and the directions as the module
    doc says).

    Parameters
    ----------
    stack : ViewStack of the frame (:func:`dynhair.static.mvs.stack_views`).
    cameras : sequence of V Camera (the stack's order).
    reference : int, the reference view.
    center : (3,) float world metres, the hair's centre (the head's at the frame).
    head_z : None or (H, W) float, the reference view's head z-buffer, metres.
    params : MVSParams (``stereo``, ``patch_max_baseline_deg``, ``patch_max_cost``,
        ``directions``, and the chosen stereo's own fields).
    image : None or (V, H, W) float32, the patch stereo's band-passed grey stack
        (:func:`dynhair.static.patch_stereo.bandpass` of ``stack.gray`` with the default
        sigmas; computed when None: pass it to share it between reference views).

    Returns
    -------
    DepthMap: ``depth`` camera z metres, ``points`` world metres, ``direction`` unit world,
    ``cost`` in [0, 1] (the chosen stereo's), ``tilt`` the hypothesis' radians; NaN off it.
    """
    cams = list(cameras)
    if uses_patch_stereo(cams, center, reference, params):
        pp = PatchStereoParams(
            min_confidence=params.min_confidence, min_angle_deg=params.min_angle_deg,
            max_angle_deg=params.max_angle_deg, hull_samples=params.hull_samples,
            hull_radius_m=params.hull_radius_m, hull_head_occludes=params.hull_head_occludes,
            head_margin_m=params.head_margin_m, seed=params.seed)
        dm = patch_depth_map(stack, cams, reference, center, head_z, pp, image)
        drop = ~(dm.cost <= params.patch_max_cost)
        for a in (dm.depth, dm.points, dm.direction, dm.cost, dm.tilt):
            a[drop] = np.nan
    else:
        dm = depth_map(stack, cams, reference, center, head_z, params)
    if params.directions == "lift" and dm.valid.any():
        ok = dm.valid
        dm.direction[ok], _ = lift_directions(dm.points[ok], stack, fallback=dm.direction[ok])
    return dm
