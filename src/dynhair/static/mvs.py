"""Line-aware multi-view stereo of hair (§3's point cloud, after LPMVS, Nam et al. CVPR 2019).

The paper took its per-frame point cloud from PMVS; hair is better served by a stereo whose
unit is a short 3D *line* rather than a planar patch. For each reference view, every
confident hair pixel ``p`` (inside the hair mask, 2D orientation confidence above
:attr:`MVSParams.min_confidence`) gets a hypothesis of two numbers:

* ``depth`` : camera-frame z of the hair point on ``p``'s ray, metres;
* ``tilt`` : the 3D line lies in the plane through the camera centre that contains ``p``'s 2D
  orientation line (its projection *is* that line), so one angle is free:
  ``D = cos(tilt) e1 + sin(tilt) e2`` with ``e2`` the unit ray and ``e1`` the unit vector of
  that plane orthogonal to it (``tilt = 0``: parallel to the image plane).

Hypotheses start at random inside the visual hull of the hair masks (depths along the ray
whose projection falls in every other view's dilated mask, or behind the head there,
:func:`hull_depth_range`) and in
front of the head mesh (its z-buffer in the reference view, :func:`head_depth`), then improve
by PatchMatch: sequential sweeps (forward then backward raster order) that propagate each
causal neighbour's 3D line to ``p`` (the point of ``p``'s ray closest to that line and the
line's direction projected into ``p``'s plane) and random refinement with shrinking ranges.

The cost of a hypothesis in one neighbour view ``j`` (:func:`line_cost` documents it) mixes

* **orientation**: ``min(|angle(proj_j(D), theta_j)| / tau, 1)``, weighted by the orientation
  confidence ``c_j`` there (a view with no confident orientation gives the neutral 0.5);
* **photometric**: ``(1 - NCC) / 2`` of grey values sampled at the same 3D points in both
  views, a thin patch of ``2 line_half + 1`` samples along the line (and ``2 across + 1``
  rows across it, facing the reference camera, 1 px apart in the reference view);

and a view whose projection falls outside its hair mask costs 1. The hypothesis' cost is the
mean of its ``best_k`` lowest view costs among ``neighbors`` views chosen by baseline angle
(:func:`select_neighbors`), so views that do not see the point (occluded) drop out.
The hair_depth step (:func:`dynhair.static.depth.hair_depth_map`) runs this stereo on sparse
rigs and replaces its directions by the lift of the views' 2D orientations. Per-view maps are
fused by :func:`dynhair.static.fusion.fuse_depth_maps`.

References
----------
Xu et al. 2014, §3 (per-frame point cloud and ribbons); Nam, Wu, Kim, Beeler, Kim, Seitz,
*Strand-accurate multi-view hair capture*, CVPR 2019 (line-based PatchMatch MVS);
Bleyer, Rhemann, Rother, *PatchMatch Stereo*, BMVC 2011 (propagation and refinement).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from scipy import ndimage

from dynhair.capture.camera import distort_normalized, normalized_to_pixel
from dynhair.geometry.raster import NEAR, rasterize_triangles

from .patchmatch import patchmatch

__all__ = ["DepthMap", "MVSParams", "ViewStack", "baseline_deg", "depth_map", "head_depth",
           "hull_depth_range", "line_cost", "select_neighbors", "stack_views"]



@dataclass(frozen=True)
class MVSParams:
    """Parameters of the line-aware stereo and of the fusion (defaults measured in BENCHMARKS.md).

    Attributes
    ----------
    min_confidence : orientation confidence (of :func:`dynhair.orient.orientation_field`, in
        [0, 1]) a reference pixel needs to get a hypothesis (0.1). Standard synthetic capture
        (12 views, 640x480, 10k strands), fused points at 3 mm / 30° with these defaults:
        precision 0.857, recall of the 2-view-seen hair 0.401, 2.3 CPU s per view
        (docs/hair_points.md has all four captures).
    n_orientations, refine_passes, orientation_smooth_px : the orientation field's bank size,
        Chai refinement passes and final smoothing in pixels (36, 1, 5.0) when the maps are
        computed here (the ``hair_orientation`` stage's defaults).
    neighbors : neighbour views per reference view, chosen by baseline angle (4).
    best_k : the cost is the mean of this many lowest view costs (2).
    min_angle_deg, max_angle_deg : baseline angles (between the rays from the two camera
        centres to the hair centre) a neighbour may have, degrees (4, 80).
    alpha : weight of the orientation term; ``1 - alpha`` of the photometric one (0.5;
        1 = orientation only, 0 = photometric only).
    tau_deg : angle at which the orientation term saturates, degrees (20).
    line_half : samples either side of the point along the line (3: 7 samples).
    across : rows either side across the line in the photometric patch (1: 3 rows).
    step_px : spacing of the samples, pixels in the reference view (1).
    max_tilt_deg : largest |tilt| searched, degrees (80; 90 is a line along the ray).
    iterations : PatchMatch sweeps (3; even forward, odd backward).
    refine_steps : random perturbations per pixel and sweep, ranges halving (2).
    hull_samples : depths sampled along each ray when carving the visual hull (48; both
        ends are then refined by bisection).
    hull_radius_m : the hair lies within this distance of the head's centre, metres (0.45);
        bounds the depths carved.
    mask_dilate_px : hair masks are dilated by this many pixels before carving and before the
        in-mask test of the cost (2), so a mask a little too tight does not carve hair away.
    hull_head_occludes : carving, a point behind the head in a view is occluded there, not
        outside the hair (True); False carves it away (the hair mask alone).
    head_margin_m : a hypothesis stays this far in front of the head surface, metres (0.001).
    max_cost : pixels whose best cost exceeds this are dropped before fusion (0.5).
    depth_tol_m : fusion: a point agrees with another view's map when its depth there differs
        by at most this, metres (0.003).
    angle_tol_deg : ... and its direction by at most this, degrees (20).
    min_views : a fused point needs this many agreeing views, its own included (3).
    match_radius_px : fusion: the other view's hypotheses within this many pixels of the
        projection (a square window) are candidates, the agreeing one nearest in depth is
        taken (2; 0: only the pixel the point projects to). With perfect maps (the GT hair
        surface) on the standard capture, radius 1 lifts the recall of 2-view-seen hair
        from 0.81 to 0.90 (``scripts/ceiling_hair_points.py``).
    voxel_m : fused points are thinned to the most confident one per voxel of this size,
        metres (0.0005; 0 keeps all).
    stereo : which cost and search give the hair_depth step's depth
        (:func:`dynhair.static.depth.hair_depth_map`): ``"line"`` this module's line PatchMatch,
        ``"patch"`` the photometric PatchMatch of slanted square patches
        (:func:`dynhair.static.patch_stereo.patch_depth_map`, default parameters, hypotheses
        above ``patch_max_cost`` dropped), ``"auto"`` (default) the patch stereo where the
        reference view's nearest neighbour is at most ``patch_max_baseline_deg`` away, the line
        stereo elsewhere. The depth ladder (docs/hair_points.md): on the 21-view rig (20-27°
        apart) the patch stereo's fused recall is 0.42 against the line's 0.28 (directions
        lifted, four reference views); on every capture with neighbours 37° or more apart the
        line stereo's is higher.
    patch_max_baseline_deg : see ``stereo`` (30).
    patch_max_cost : the patch stereo's hypotheses above this cost are dropped (0.4: NCC
        below 0.2).
    directions : the direction each pixel's map reports: ``"lift"`` (default) the Wei 2005 lift
        of the 2D orientations of the views that see the point (the hypothesis' line where
        fewer than 2 do), ``"line"`` the hypothesis' line (an ablation; docs/hair_points.md).
    seed : random seed of the PatchMatch initialisation and refinement.
    """

    min_confidence: float = 0.1
    n_orientations: int = 36
    refine_passes: int = 1
    orientation_smooth_px: float = 5.0
    neighbors: int = 4
    best_k: int = 2
    min_angle_deg: float = 4.0
    max_angle_deg: float = 80.0
    alpha: float = 0.5
    tau_deg: float = 20.0
    line_half: int = 3
    across: int = 1
    step_px: float = 1.0
    max_tilt_deg: float = 80.0
    iterations: int = 3
    refine_steps: int = 2
    hull_samples: int = 48
    hull_radius_m: float = 0.45
    mask_dilate_px: int = 2
    hull_head_occludes: bool = True
    head_margin_m: float = 0.001
    max_cost: float = 0.5
    depth_tol_m: float = 0.003
    angle_tol_deg: float = 20.0
    min_views: int = 3
    match_radius_px: int = 2
    voxel_m: float = 0.0005
    stereo: str = "auto"
    patch_max_baseline_deg: float = 30.0
    patch_max_cost: float = 0.4
    directions: str = "lift"
    seed: int = 0

    def __post_init__(self):
        problems = []
        if not 0.0 <= self.min_confidence < 1.0:
            problems.append(f"min_confidence={self.min_confidence}: use [0, 1)")
        if self.neighbors < 1 or not 1 <= self.best_k <= self.neighbors:
            problems.append(f"neighbors={self.neighbors}, best_k={self.best_k}: need "
                            "1 <= best_k <= neighbors")
        if not 0.0 <= self.alpha <= 1.0:
            problems.append(f"alpha={self.alpha}: a weight in [0, 1]")
        if self.line_half < 1 or self.across < 0 or self.step_px <= 0:
            problems.append("need line_half >= 1, across >= 0, step_px > 0")
        if not 0 < self.max_tilt_deg < 90 or self.tau_deg <= 0:
            problems.append("need 0 < max_tilt_deg < 90 and tau_deg > 0 (degrees)")
        if self.iterations < 0 or self.refine_steps < 0 or self.hull_samples < 2:
            problems.append("need iterations >= 0, refine_steps >= 0, hull_samples >= 2")
        if self.depth_tol_m <= 0 or self.angle_tol_deg <= 0 or self.min_views < 1:
            problems.append("need depth_tol_m > 0 (m), angle_tol_deg > 0, min_views >= 1")
        if self.hull_radius_m <= 0 or self.voxel_m < 0 or self.mask_dilate_px < 0 \
                or self.match_radius_px < 0:
            problems.append("need hull_radius_m > 0, voxel_m >= 0, mask_dilate_px >= 0, "
                            "match_radius_px >= 0")
        if self.stereo not in ("auto", "line", "patch"):
            problems.append(f"stereo={self.stereo!r}: use 'auto', 'line' or 'patch'")
        if self.directions not in ("lift", "line"):
            problems.append(f"directions={self.directions!r}: use 'lift' or 'line'")
        if problems:
            raise ValueError("invalid MVSParams: " + "; ".join(problems))


@dataclass(frozen=True)
class ViewStack:
    """All views of one frame as stacked arrays, the form the numba kernels read.

    Attributes
    ----------
    R : (V, 3, 3) float64 world → camera rotations; t : (V, 3) float64 translations, metres.
    K : (V, 3, 3) float64 intrinsics; dist : (V, 5) float64 ``k1, k2, p1, p2, k3``.
    size : (V, 2) int64 ``(width, height)`` of each view, pixels.
    gray : (V, H, W) float32 luma in [0, 1] (padded to the largest view).
    mask : (V, H, W) uint8 hair mask, 1 = hair, dilated by ``mask_dilate_px``.
    theta : (V, H, W) float32 2D strand orientation in [0, pi), radians (x right, y down).
    conf : (V, H, W) float32 orientation confidence in [0, 1] (0 outside the mask).
    head_z : (V, H, W) float32 the head's camera z-buffer in each view, metres (``inf``
        where the head is not seen, everywhere when no head was given): hair behind the
        head in a view is occluded there, not outside its silhouette.
    """

    R: np.ndarray
    t: np.ndarray
    K: np.ndarray
    dist: np.ndarray
    size: np.ndarray
    gray: np.ndarray
    mask: np.ndarray
    theta: np.ndarray
    conf: np.ndarray
    head_z: np.ndarray

    @property
    def num_views(self) -> int:
        return len(self.R)


@dataclass(frozen=True)
class DepthMap:
    """One reference view's line stereo result, dense over its image.

    Attributes
    ----------
    view : int, index of the reference view.
    depth : (H, W) float32 camera-frame z, metres; NaN where no hypothesis.
    points : (H, W, 3) float32 world points, metres (NaN where none).
    direction : (H, W, 3) float32 unit 3D line directions, world (sign meaningless; NaN where none).
    cost : (H, W) float32 matching cost in [0, 1] (lower is better; NaN where none).
    tilt : (H, W) float32 tilt angle, radians (NaN where none).
    """

    view: int
    depth: np.ndarray
    points: np.ndarray
    direction: np.ndarray
    cost: np.ndarray
    tilt: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        """(H, W) bool, pixels with a hypothesis."""
        return np.isfinite(self.depth)


# --------------------------------------------------------------------------- inputs
def _gray(image) -> np.ndarray:
    a = np.asarray(image)
    if a.ndim == 3:
        a = a[..., :3].astype(np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)
    a = a.astype(np.float32)
    if np.issubdtype(np.asarray(image).dtype, np.integer):
        a = a / np.float32(np.iinfo(np.asarray(image).dtype).max)
    return a


def stack_views(cameras, images, masks, theta=None, conf=None,
                params: MVSParams = MVSParams(), head_z=None) -> ViewStack:
    """Stack one frame's views for the kernels, computing orientation fields where not given.

    Parameters
    ----------
    cameras : sequence of V :class:`dynhair.capture.camera.Camera`.
    images : sequence of V (H, W, 3) uint8 (or (H, W) grey) images.
    masks : sequence of V (H, W) bool/uint8 hair masks (nonzero = hair).
    theta, conf : None, or sequences of V (H, W) float orientation fields and confidences
        (:func:`dynhair.orient.orientation_field` with ``mask``); None computes them with
        ``params.n_orientations`` and ``params.refine_passes``.
    params : MVSParams (``mask_dilate_px``).
    head_z : None, or sequence of V (H, W) head z-buffers (:func:`head_depth`), metres.

    Returns
    -------
    ViewStack
    """
    cams = list(cameras)
    v = len(cams)
    if v < 2:
        raise ValueError(f"line stereo needs at least 2 views, got {v}")
    if len(images) != v or len(masks) != v:
        raise ValueError(f"got {v} cameras, {len(images)} images and {len(masks)} masks; "
                         "give one image and one mask per camera")
    hmax = max(c.height for c in cams)
    wmax = max(c.width for c in cams)
    gray = np.zeros((v, hmax, wmax), np.float32)
    mask = np.zeros((v, hmax, wmax), np.uint8)
    th = np.zeros((v, hmax, wmax), np.float32)
    cf = np.zeros((v, hmax, wmax), np.float32)
    hz = np.full((v, hmax, wmax), np.inf, np.float32)
    st = ndimage.generate_binary_structure(2, 1)
    for i, c in enumerate(cams):
        g = _gray(images[i])
        m = np.asarray(masks[i]) != 0
        if g.shape != (c.height, c.width) or m.shape != (c.height, c.width):
            raise ValueError(f"view {i}: image {g.shape} and mask {m.shape} must match the "
                             f"camera's (height, width) = ({c.height}, {c.width})")
        gray[i, :c.height, :c.width] = g
        if theta is None or conf is None:
            from dynhair.orient import orientation_field

            t_i, c_i = orientation_field(g, n_orientations=params.n_orientations,
                                         refine_passes=params.refine_passes, mask=m,
                                         smooth_sigma=params.orientation_smooth_px)
        else:
            t_i, c_i = np.asarray(theta[i], np.float32), np.asarray(conf[i], np.float32)
            if t_i.shape != m.shape or c_i.shape != m.shape:
                raise ValueError(f"view {i}: orientation {t_i.shape} / confidence {c_i.shape} "
                                 f"must be the mask's shape {m.shape}")
        th[i, :c.height, :c.width] = t_i
        cf[i, :c.height, :c.width] = np.where(m, c_i, 0)
        if params.mask_dilate_px:
            m = ndimage.binary_dilation(m, st, iterations=params.mask_dilate_px)
        mask[i, :c.height, :c.width] = m
        if head_z is not None:
            z_i = np.asarray(head_z[i], np.float32)
            if z_i.shape != (c.height, c.width):
                raise ValueError(f"view {i}: head_z {z_i.shape} must be the camera's (height, "
                                 f"width) = ({c.height}, {c.width})")
            hz[i, :c.height, :c.width] = z_i
    return ViewStack(np.stack([c.R for c in cams]), np.stack([c.t for c in cams]),
                     np.stack([c.K for c in cams]), np.stack([c.dist for c in cams]),
                     np.array([[c.width, c.height] for c in cams], np.int64), gray, mask, th, cf, hz)


def select_neighbors(cameras, center, reference: int, count: int, min_angle_deg: float = 4.0,
                     max_angle_deg: float = 80.0) -> np.ndarray:
    """Neighbour views of ``reference`` by baseline angle at the hair.

    The angle between the rays from two camera centres to ``center``: views under
    ``min_angle_deg`` (too little parallax) or over ``max_angle_deg`` (the hair looks too
    different) are skipped, the rest taken smallest angle first.

    Parameters
    ----------
    cameras : sequence of V Camera.
    center : (3,) float, world metres (e.g. the head's centre at that frame).
    reference : int, the reference view.
    count : int, at most this many neighbours.
    min_angle_deg, max_angle_deg : float, degrees.

    Returns
    -------
    (n,) int64 view indices, n <= count, nearest angle first.

    Examples
    --------
    >>> from dynhair.capture import Camera
    >>> cams = [Camera.look_at([np.sin(a), -np.cos(a), 0], [0, 0, 0], [0, 0, 1], 64, 48, 40)
    ...         for a in np.radians([0, 20, 40, 120])]
    >>> select_neighbors(cams, [0, 0, 0], 0, 5).tolist()
    [1, 2]
    """
    c = np.asarray(center, np.float64).reshape(3)
    rays = np.stack([cam.center - c for cam in cameras])
    rays /= np.maximum(np.linalg.norm(rays, axis=1, keepdims=True), 1e-12)
    ang = np.degrees(np.arccos(np.clip(rays @ rays[reference], -1.0, 1.0)))
    ok = (ang >= min_angle_deg) & (ang <= max_angle_deg)
    ok[reference] = False
    idx = np.flatnonzero(ok)
    return idx[np.argsort(ang[idx], kind="stable")][:count].astype(np.int64)


def head_depth(camera, head_vertices, head_faces) -> np.ndarray:
    """Z-buffer of the head mesh in one view: the depth of its nearest surface per pixel.

    Parameters
    ----------
    camera : Camera.
    head_vertices : (Vh, 3) float, world metres (the head posed at the frame).
    head_faces : (F, 3) int.

    Returns
    -------
    (H, W) float32 camera z, metres; ``inf`` where the head is not seen.
    """
    v = np.asarray(head_vertices, np.float64).reshape(-1, 3)
    f = np.asarray(head_faces, np.int64).reshape(-1, 3)
    if len(f) and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError(f"head_faces index vertices outside [0, {len(v)})")
    if len(f) == 0:
        return np.full((camera.height, camera.width), np.inf, np.float32)
    uv, z = camera.project(v)
    zbuf, _, _ = rasterize_triangles(uv, z, f, camera.width, camera.height)
    return zbuf


# --------------------------------------------------------------------------- numba core
# the camera model of dynhair.capture.camera, compiled (as dynhair.geometry.projection does)
_distort = numba.njit(cache=True, inline="always")(distort_normalized)
_to_pixel = numba.njit(cache=True, inline="always")(normalized_to_pixel)


@numba.njit(cache=True, inline="always")
def _project(x, y, z, R, t, K, dist):
    """World point → (u, v, zc) of one camera (OpenCV model with distortion)."""
    xc = R[0, 0] * x + R[0, 1] * y + R[0, 2] * z + t[0]
    yc = R[1, 0] * x + R[1, 1] * y + R[1, 2] * z + t[1]
    zc = R[2, 0] * x + R[2, 1] * y + R[2, 2] * z + t[2]
    if zc < NEAR:
        return -1e9, -1e9, zc
    a = xc / zc
    b = yc / zc
    k1, k2, p1, p2, k3 = dist[0], dist[1], dist[2], dist[3], dist[4]
    if k1 != 0.0 or k2 != 0.0 or p1 != 0.0 or p2 != 0.0 or k3 != 0.0:
        a, b = _distort(a, b, k1, k2, p1, p2, k3)      # the one camera model
    u, v = _to_pixel(a, b, K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1])
    return u, v, zc


@numba.njit(cache=True, inline="always")
def _bilinear(img, v, x, y, w, h):
    if not (x >= 0.0 and y >= 0.0 and x <= w - 1.0 and y <= h - 1.0):
        return -1.0
    x0 = min(int(x), w - 2)
    y0 = min(int(y), h - 2)
    fx = x - x0
    fy = y - y0
    return ((1 - fy) * ((1 - fx) * img[v, y0, x0] + fx * img[v, y0, x0 + 1])
            + fy * ((1 - fx) * img[v, y0 + 1, x0] + fx * img[v, y0 + 1, x0 + 1]))


@numba.njit(cache=True)
def _in_hull(x, y, w, views, first, R, t, K, dist, size, mask, head_z, occl):
    """-1 if a world point is in every other view's mask or behind the head there, else the
    position in ``views`` of a view that carves it; ``views[first]`` is tested first (the view
    that carved the ray's previous sample is likely to carve this one too)."""
    n = views.shape[0]
    for i in range(n):
        vi = (first + i) % n
        v = views[vi]
        u, vv, zc = _project(x, y, w, R[v], t[v], K[v], dist[v])
        iu = int(math.floor(u + 0.5))
        iv = int(math.floor(vv + 0.5))
        if zc < NEAR or iu < 0 or iv < 0 or iu >= size[v, 0] or iv >= size[v, 1]:
            continue  # not seen by this view: it does not carve
        if mask[v, iv, iu] == 0 and not (occl and head_z[v, iv, iu] < zc):
            return vi
    return -1


@numba.njit(cache=True)
def _hull_range(origin, dirs, z_lo, z_hi, n, views, R, t, K, dist, size, mask, head_z, occl):
    """Per ray: first and last sampled depth inside every other view's mask or behind the
    head there (NaN if none), each end refined by bisection to 1/64 of the sampling step."""
    P = dirs.shape[0]
    lo = np.full(P, np.nan, np.float32)
    hi = np.full(P, np.nan, np.float32)
    for p in range(P):
        step = (z_hi[p] - z_lo[p]) / (n - 1)
        first = 0
        for s in range(n):
            z = z_lo[p] + s * step  # z is the camera depth; dirs are scaled to unit camera z
            c = _in_hull(origin[0] + z * dirs[p, 0], origin[1] + z * dirs[p, 1],
                         origin[2] + z * dirs[p, 2], views, first, R, t, K, dist, size, mask,
                         head_z, occl)
            if c < 0:
                if np.isnan(lo[p]):
                    lo[p] = z
                hi[p] = z
            else:
                first = c
        if np.isnan(lo[p]):
            continue
        for end in range(2):
            inside = float(lo[p]) if end == 0 else float(hi[p])
            outside = inside - step if end == 0 else inside + step
            if outside < z_lo[p] or outside > z_hi[p]:
                continue
            for _ in range(6):
                z = 0.5 * (inside + outside)
                c = _in_hull(origin[0] + z * dirs[p, 0], origin[1] + z * dirs[p, 1],
                             origin[2] + z * dirs[p, 2], views, first, R, t, K, dist, size,
                             mask, head_z, occl)
                if c < 0:
                    inside = z
                else:
                    outside = z
                    first = c
            if end == 0:
                lo[p] = inside
            else:
                hi[p] = inside
    return lo, hi


@numba.njit(cache=True)
def _cost(p, z, tilt, xn, e1, e2, ref, nb, R, t, K, dist, size, gray, mask, theta, conf,
          alpha, tau, best_k, line_half, across, step_px, vals_r, vals_n, costs, samples):
    """Matching cost of one hypothesis (see :func:`line_cost`)."""
    ct = math.cos(tilt)
    st = math.sin(tilt)
    # camera-frame point and direction
    px, py, pz = xn[p, 0] * z, xn[p, 1] * z, z
    dx = ct * e1[p, 0] + st * e2[p, 0]
    dy = ct * e1[p, 1] + st * e2[p, 1]
    dz = ct * e1[p, 2] + st * e2[p, 2]
    # across: D x ray, unit
    nx = dy * e2[p, 2] - dz * e2[p, 1]
    ny = dz * e2[p, 0] - dx * e2[p, 2]
    nz = dx * e2[p, 1] - dy * e2[p, 0]
    nn = math.sqrt(nx * nx + ny * ny + nz * nz) + 1e-12
    nx, ny, nz = nx / nn, ny / nn, nz / nn
    Rr = R[ref]
    tr = t[ref]
    m = step_px * z / K[ref, 0, 0]  # metres per reference pixel at this depth
    # world samples: rows across, columns along
    ns = 0
    for b in range(-across, across + 1):
        for a in range(-line_half, line_half + 1):
            qx = px + m * (a * dx + b * nx) - tr[0]
            qy = py + m * (a * dy + b * ny) - tr[1]
            qz = pz + m * (a * dz + b * nz) - tr[2]
            samples[ns, 0] = Rr[0, 0] * qx + Rr[1, 0] * qy + Rr[2, 0] * qz
            samples[ns, 1] = Rr[0, 1] * qx + Rr[1, 1] * qy + Rr[2, 1] * qz
            samples[ns, 2] = Rr[0, 2] * qx + Rr[1, 2] * qy + Rr[2, 2] * qz
            ns += 1
    centre = across * (2 * line_half + 1) + line_half
    w_photo = 1.0 - alpha
    n = nb.shape[0]
    kk = min(best_k, n)
    # pass 1, cheap: in-mask test and orientation term; costs[k] holds the orientation part,
    # a lower bound of view k's cost (the photometric part is >= 0), costs[3n + k] = 1 once
    # view k's cost is complete
    for k in range(n):
        j = nb[k]
        wj, hj = size[j, 0], size[j, 1]
        Rj, tj, Kj, dj = R[j], t[j], K[j], dist[j]
        uc, vc, zc = _project(samples[centre, 0], samples[centre, 1], samples[centre, 2],
                              Rj, tj, Kj, dj)
        iu = int(math.floor(uc + 0.5))
        iv = int(math.floor(vc + 0.5))
        if zc < NEAR or iu < 0 or iv < 0 or iu >= wj or iv >= hj or mask[j, iv, iu] == 0:
            costs[k] = 1.0
            costs[n + k] = 1.0
            costs[3 * n + k] = 1.0
            continue
        costs[n + k] = alpha * max(conf[j, iv, iu], 0.05) + w_photo
        c = 0.0
        if alpha > 0.0:
            a0 = centre - line_half
            a1 = centre + line_half
            u0, v0, _ = _project(samples[a0, 0], samples[a0, 1], samples[a0, 2], Rj, tj, Kj, dj)
            u1, v1, _ = _project(samples[a1, 0], samples[a1, 1], samples[a1, 2], Rj, tj, Kj, dj)
            ang = math.atan2(v1 - v0, u1 - u0)
            diff = abs(ang - theta[j, iv, iu]) % math.pi
            diff = min(diff, math.pi - diff)
            c += alpha * min(diff / tau, 1.0)
        costs[k] = c
        costs[3 * n + k] = 0.0 if w_photo > 0.0 else 1.0
    # pass 2: the photometric term, views in increasing lower bound, stopping once no
    # remaining view can enter the best_k (exact: the best_k and their costs are unchanged)
    mean_r = -1.0
    var_r = 0.0
    while w_photo > 0.0:
        bi = -1
        for k in range(n):
            if costs[3 * n + k] == 0.0 and (bi < 0 or costs[k] < costs[bi]):
                bi = k
        if bi < 0:
            break
        # kk-th lowest complete cost
        done = 0
        for k in range(n):
            if costs[3 * n + k] == 1.0:
                costs[2 * n + done] = costs[k]
                done += 1
        if done >= kk:
            for i in range(kk):
                for k in range(i + 1, done):
                    if costs[2 * n + k] < costs[2 * n + i]:
                        tmp = costs[2 * n + i]
                        costs[2 * n + i] = costs[2 * n + k]
                        costs[2 * n + k] = tmp
            if costs[bi] >= costs[2 * n + kk - 1]:
                for k in range(n):      # the rest cannot be among the best_k
                    if costs[3 * n + k] == 0.0:
                        costs[k] = 2.0
                break
        if mean_r < 0.0:               # the reference's samples, once
            mean_r = 0.0
            wr, hr = size[ref, 0], size[ref, 1]
            for s in range(ns):
                u, v, zc = _project(samples[s, 0], samples[s, 1], samples[s, 2], Rr, tr,
                                    K[ref], dist[ref])
                g = _bilinear(gray, ref, u, v, wr, hr)
                vals_r[s] = g if g >= 0.0 else 0.0
                mean_r += vals_r[s]
            mean_r /= ns
            for s in range(ns):
                var_r += (vals_r[s] - mean_r) ** 2
        j = nb[bi]
        wj, hj = size[j, 0], size[j, 1]
        Rj, tj, Kj, dj = R[j], t[j], K[j], dist[j]
        mean_n = 0.0
        bad = False
        for s in range(ns):
            u, v, _ = _project(samples[s, 0], samples[s, 1], samples[s, 2], Rj, tj, Kj, dj)
            g = _bilinear(gray, j, u, v, wj, hj)
            if g < 0.0:
                bad = True
                break
            vals_n[s] = g
            mean_n += g
        if bad:
            costs[bi] += w_photo
        else:
            mean_n /= ns
            cov = 0.0
            var_n = 0.0
            for s in range(ns):
                cov += (vals_r[s] - mean_r) * (vals_n[s] - mean_n)
                var_n += (vals_n[s] - mean_n) ** 2
            # a variance floor (grey level 0.01 per sample): flat patches say little
            floor = ns * 1e-4
            ncc = cov / math.sqrt((var_r + floor) * (var_n + floor))
            costs[bi] += w_photo * 0.5 * (1.0 - ncc)
        costs[3 * n + bi] = 1.0
    # confidence-weighted mean of the best_k lowest (weights in costs[n:])
    total = 0.0
    wsum = 0.0
    for i in range(kk):
        bi = i
        for k in range(i + 1, n):
            if costs[k] < costs[bi]:
                bi = k
        tmp = costs[i]
        costs[i] = costs[bi]
        costs[bi] = tmp
        tmp = costs[n + i]
        costs[n + i] = costs[n + bi]
        costs[n + bi] = tmp
        total += costs[n + i] * costs[i]
        wsum += costs[n + i]
    return total / wsum


@numba.njit(cache=True)
def _transfer(q, p, depth, tilt, xn, e1, e2, max_tilt):
    """Neighbour q's 3D line moved onto p's ray and plane: (depth, tilt) for p."""
    zq = depth[q]
    ct, st = math.cos(tilt[q]), math.sin(tilt[q])
    Xx, Xy, Xz = xn[q, 0] * zq, xn[q, 1] * zq, zq
    Dx = ct * e1[q, 0] + st * e2[q, 0]
    Dy = ct * e1[q, 1] + st * e2[q, 1]
    Dz = ct * e1[q, 2] + st * e2[q, 2]
    # p's ray r = (xn, 1) λ; closest point to the line X + s D
    rx, ry, rz = xn[p, 0], xn[p, 1], 1.0
    a = rx * rx + ry * ry + rz * rz
    b = rx * Dx + ry * Dy + rz * Dz
    c = 1.0
    d = rx * Xx + ry * Xy + rz * Xz
    e = Dx * Xx + Dy * Xy + Dz * Xz
    den = a * c - b * b
    if den < 1e-6 * a:
        zp = zq
    else:
        zp = (d * c - b * e) / den  # λ, and the ray's z is λ
        if not (zp > 0.5 * zq and zp < 2.0 * zq):
            zp = zq
    # direction into p's plane
    u1 = Dx * e1[p, 0] + Dy * e1[p, 1] + Dz * e1[p, 2]
    u2 = Dx * e2[p, 0] + Dy * e2[p, 1] + Dz * e2[p, 2]
    if u1 < 0:
        u1, u2 = -u1, -u2
    tp = math.atan2(u2, u1)
    if tp > max_tilt:
        tp = max_tilt
    elif tp < -max_tilt:
        tp = -max_tilt
    return zp, tp


@numba.njit(cache=True)
def _line_cost(p, z, tilt, args):
    """:func:`_cost` with its inputs and scratch in one tuple (the PatchMatch driver's form)."""
    (xn, e1, e2, ref, nb, R, t, K, dist, size, gray, mask, theta, conf, alpha, tau, best_k,
     line_half, across, step_px, vals_r, vals_n, costs, samples) = args
    return _cost(p, z, tilt, xn, e1, e2, ref, nb, R, t, K, dist, size, gray, mask, theta, conf,
                 alpha, tau, best_k, line_half, across, step_px, vals_r, vals_n, costs, samples)


@numba.njit(cache=True)
def _patchmatch(xs, ys, index, xn, e1, e2, lo, hi, ref, nb, R, t, K, dist, size, gray, mask,
                theta, conf, alpha, tau, best_k, line_half, across, step_px, max_tilt,
                iterations, refine_steps, seed):
    """The line stereo's search: :func:`dynhair.static.patchmatch.patchmatch` with
    :func:`_cost` and the line transfer :func:`_transfer`."""
    ns = (2 * line_half + 1) * (2 * across + 1)
    args = (xn, e1, e2, ref, nb, R, t, K, dist, size, gray, mask, theta, conf, alpha, tau,
            best_k, line_half, across, step_px, np.empty(ns), np.empty(ns),
            np.empty(4 * nb.shape[0]), np.empty((ns, 3)))
    return patchmatch(_line_cost, _transfer, args, xs, ys, index, xn, e1, e2, lo, hi, max_tilt,
                      iterations, refine_steps, seed)


# --------------------------------------------------------------------------- public
def _ray_frames(camera, xs, ys, theta):
    """Normalised ray coords and the (e1, e2) basis of each pixel's line plane (camera frame)."""
    uv = np.stack([xs, ys], 1).astype(np.float64)
    xn = camera.pixel_to_normalized(uv)
    # the 2D direction as a direction in normalised coordinates (local, distortion ignored)
    d = np.stack([np.cos(theta), np.sin(theta)], 1)
    du = camera.pixel_to_normalized(uv + 0.5 * d) - camera.pixel_to_normalized(uv - 0.5 * d)
    ray = np.concatenate([xn, np.ones((len(xn), 1))], 1)
    e2 = ray / np.linalg.norm(ray, axis=1, keepdims=True)
    q = np.concatenate([du, np.zeros((len(du), 1))], 1)
    e1 = q - np.sum(q * e2, 1, keepdims=True) * e2
    e1 /= np.maximum(np.linalg.norm(e1, axis=1, keepdims=True), 1e-15)
    return np.ascontiguousarray(xn), np.ascontiguousarray(e1), np.ascontiguousarray(e2)


def hull_depth_range(camera, stack: ViewStack, reference: int, xs, ys, center, radius_m: float,
                     samples: int = 96, head_occludes: bool = True):
    """Depth interval of each pixel's ray inside the visual hull of the hair masks.

    The ray is sampled at ``samples`` depths over its chord through the sphere of
    ``radius_m`` about ``center``; a sample is in the hull when every other view that sees it
    (projects inside its image, in front of it) has it inside its (dilated) hair mask, or
    behind the head there (``stack.head_z``: the head hides the hair, the mask cannot show it).

    Parameters
    ----------
    camera : Camera of the reference view.
    stack : ViewStack of the frame.
    reference : int, the reference view's index in ``stack``.
    xs, ys : (P,) int pixel coordinates in the reference view.
    center : (3,) world metres; radius_m : float, metres.
    samples : int >= 2, depths sampled per ray.
    head_occludes : bool, whether a view where the point is behind the head keeps it.

    Returns
    -------
    lo, hi : (P,) float32 camera z, metres, of the first and last sample in the hull (NaN if
    none: the pixel is not hair as the other views see it).
    """
    xn = camera.pixel_to_normalized(np.stack([xs, ys], 1).astype(np.float64))
    dirs_cam = np.concatenate([xn, np.ones((len(xn), 1))], 1)  # unit camera z
    dirs = dirs_cam @ camera.R                              # world, per unit camera z
    o = camera.center
    c = np.asarray(center, np.float64).reshape(3)
    # chord of the sphere: |o + z d - c|^2 = r^2
    a = np.sum(dirs * dirs, 1)
    b = 2 * dirs @ (o - c)
    cc = np.sum((o - c) ** 2) - radius_m ** 2
    disc = np.maximum(b * b - 4 * a * cc, 0.0)
    z_lo = np.maximum((-b - np.sqrt(disc)) / (2 * a), 0.01)
    z_hi = np.maximum((-b + np.sqrt(disc)) / (2 * a), z_lo + 1e-3)
    views = np.array([v for v in range(stack.num_views) if v != reference], np.int64)
    head_z = stack.head_z if head_occludes else np.full((1, 1, 1), np.inf, np.float32)
    return _hull_range(o, np.ascontiguousarray(dirs), z_lo, z_hi, int(samples), views, stack.R,
                       stack.t, stack.K, stack.dist, stack.size, stack.mask, head_z,
                       bool(head_occludes))


def line_cost(stack: ViewStack, reference: int, neighbors, camera, x, y, depth, tilt,
              params: MVSParams = MVSParams()) -> np.ndarray:
    """The PatchMatch cost of given hypotheses (vectorised over hypotheses; for tests and plots).

    Per neighbour view ``j``: 1 if the point projects outside ``j``'s image or hair mask, else
    ``alpha · [c_j min(|Δθ| / tau, 1) + (1 - c_j) / 2] + (1 - alpha) · (1 - NCC) / 2`` where
    ``Δθ`` is the angle between the line's projection in ``j`` and ``j``'s orientation
    ``theta_j`` at the point (confidence ``c_j``), and NCC is between grey values at the
    ``(2 line_half + 1)(2 across + 1)`` patch samples in the reference view and in ``j``
    (variance floor 1e-4 per sample; 1 if a sample leaves ``j``'s image). The cost is the
    mean of the ``best_k`` lowest.

    Parameters
    ----------
    stack : ViewStack; reference : int; neighbors : (n,) int view indices.
    camera : Camera of the reference view.
    x, y : (M,) pixel coordinates (ints) in the reference view, with orientation ``theta``
        read from ``stack`` there.
    depth : (M,) camera z, metres; tilt : (M,) radians.
    params : MVSParams.

    Returns
    -------
    (M,) float64 cost in [0, 1].
    """
    xs = np.asarray(x, np.int64).reshape(-1)
    ys = np.asarray(y, np.int64).reshape(-1)
    xn, e1, e2 = _ray_frames(camera, xs, ys, stack.theta[reference, ys, xs].astype(np.float64))
    nb = np.asarray(neighbors, np.int64)
    ns = (2 * params.line_half + 1) * (2 * params.across + 1)
    out = np.empty(len(xs))
    for i in range(len(xs)):  # test/plot helper over a handful of hypotheses
        out[i] = _cost(i, float(np.asarray(depth).reshape(-1)[i]),
                       float(np.asarray(tilt).reshape(-1)[i]), xn, e1, e2, reference, nb,
                       stack.R, stack.t, stack.K, stack.dist, stack.size, stack.gray,
                       stack.mask, stack.theta, stack.conf, params.alpha,
                       math.radians(params.tau_deg), min(params.best_k, len(nb)),
                       params.line_half, params.across, params.step_px, np.empty(ns),
                       np.empty(ns), np.empty(4 * len(nb)), np.empty((ns, 3)))
    return out


def baseline_deg(cameras, center, a: int, b: int) -> float:
    """Angle between the rays from views ``a`` and ``b``'s camera centres to ``center``, degrees."""
    c = np.asarray(center, np.float64).reshape(3)
    ra, rb = cameras[a].center - c, cameras[b].center - c
    cos = ra @ rb / max(np.linalg.norm(ra) * np.linalg.norm(rb), 1e-12)
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def depth_map(stack: ViewStack, cameras, reference: int, center, head_z=None,
              params: MVSParams = MVSParams()) -> DepthMap:
    """Line-aware PatchMatch stereo of one reference view (directions: the hypothesis' line;
    :func:`dynhair.static.depth.hair_depth_map` chooses the stereo and lifts them).

    Parameters
    ----------
    stack : ViewStack of the frame (:func:`stack_views`).
    cameras : sequence of V Camera (the same order as ``stack``).
    reference : int, the reference view.
    center : (3,) float, world metres: the hair's centre (the head's centre at the frame) for
        choosing neighbours and bounding the hull.
    head_z : None or (H, W) float, the head's z-buffer in the reference view
        (:func:`head_depth`); hypotheses stay ``head_margin_m`` in front of it.
    params : MVSParams.

    Returns
    -------
    DepthMap (every hair pixel with orientation confidence >= ``min_confidence`` that lies in
    the visual hull, with its best hypothesis, cost not thresholded).

    References
    ----------
    Nam et al. 2019 §4 (line-based PatchMatch MVS); Xu et al. 2014 §3.
    """
    cams = list(cameras)
    if len(cams) != stack.num_views:
        raise ValueError(f"{len(cams)} cameras for a stack of {stack.num_views} views")
    if not 0 <= reference < len(cams):
        raise ValueError(f"reference view {reference} outside [0, {len(cams)})")
    cam = cams[reference]
    h, w = cam.height, cam.width
    nb = select_neighbors(cams, center, reference, params.neighbors, params.min_angle_deg,
                          params.max_angle_deg)
    depth = np.full((h, w), np.nan, np.float32)
    empty = DepthMap(reference, depth, np.full((h, w, 3), np.nan, np.float32),
                     np.full((h, w, 3), np.nan, np.float32), depth.copy(), depth.copy())
    sel = (stack.mask[reference, :h, :w] > 0) & (stack.conf[reference, :h, :w]
                                                 >= max(params.min_confidence, 1e-6))
    if len(nb) == 0 or not sel.any():
        return empty
    ys, xs = np.nonzero(sel)
    lo, hi = hull_depth_range(cam, stack, reference, xs, ys, center, params.hull_radius_m,
                              params.hull_samples, params.hull_head_occludes)
    if head_z is not None:
        hz = np.asarray(head_z, np.float32)
        if hz.shape != (h, w):
            raise ValueError(f"head_z must be the reference view's (H, W) = ({h}, {w}), got "
                             f"{hz.shape}")
        hi = np.minimum(hi, hz[ys, xs] - np.float32(params.head_margin_m))
    ok = np.isfinite(lo) & np.isfinite(hi) & (hi >= lo)
    xs, ys, lo, hi = xs[ok], ys[ok], lo[ok].astype(np.float64), hi[ok].astype(np.float64)
    if len(xs) == 0:
        return empty
    theta = stack.theta[reference, ys, xs].astype(np.float64)
    xn, e1, e2 = _ray_frames(cam, xs, ys, theta)
    index = np.full((h, w), -1, np.int64)
    index[ys, xs] = np.arange(len(xs))
    z, tilt, cost = _patchmatch(
        xs.astype(np.int64), ys.astype(np.int64), index, xn, e1, e2, lo, hi, reference, nb,
        stack.R, stack.t, stack.K, stack.dist, stack.size, stack.gray, stack.mask, stack.theta,
        stack.conf, float(params.alpha), math.radians(params.tau_deg),
        min(params.best_k, len(nb)), params.line_half, params.across, params.step_px,
        math.radians(params.max_tilt_deg), params.iterations, params.refine_steps,
        params.seed + 7919 * reference)
    ct, st = np.cos(tilt)[:, None], np.sin(tilt)[:, None]
    d_cam = ct * e1 + st * e2
    x_cam = np.concatenate([xn, np.ones((len(xn), 1))], 1) * z[:, None]
    pts = (x_cam - cam.t) @ cam.R
    dirs = d_cam @ cam.R
    out_p = np.full((h, w, 3), np.nan, np.float32)
    out_d = np.full((h, w, 3), np.nan, np.float32)
    out_c = np.full((h, w), np.nan, np.float32)
    out_t = np.full((h, w), np.nan, np.float32)
    depth[ys, xs] = z
    out_p[ys, xs] = pts
    out_d[ys, xs] = dirs
    out_c[ys, xs] = cost
    out_t[ys, xs] = tilt
    return DepthMap(reference, depth, out_p, out_d, out_c, out_t)
