"""The visual hull of the hair masks on the §5 voxel grid: where strands may grow where the
ribbons are sparse.

The ribbons of §3 cover the hair the stereo could match; where they are sparse (the lower
hair, the back) the interior distance field of §5.2 alone stops strands part-way. The hair
masks say where hair *is* in every view, so the volume a strand may grow in is the distance
field's ``D <= d_bound`` **or** the frame's visual hull of the masks (the paper's
limitations point at the silhouettes).

A point is in the hull when it is carved as §3 carves the stereo's depth ranges
(:func:`dynhair.static.mvs.hull_depth_range`): every view that sees it (projects inside
its image, in front of it) has it inside its hair mask (dilated by ``dilate_px``) or
behind the head there (the head hides hair, the mask cannot show it); and at least
``min_views`` views see it as hair (a point no view sees is not hair). The head's own
voxels are taken out by the caller (:func:`dynhair.spacetime.fields.head_occupancy`).

Examples
--------
>>> from dynhair.capture import Camera
>>> from dynhair.spacetime.grid import VoxelGrid
>>> cams = [Camera.look_at([np.sin(a), -np.cos(a), 0], [0, 0, 0], [0, 0, 1], 64, 48, 60)
...         for a in np.radians([0, 90])]
>>> masks = [np.zeros((48, 64), bool) for _ in cams]
>>> for m in masks:
...     m[14:34, 22:42] = True                         # a square of hair in the middle
>>> hull = HairHull.from_views(cams, masks)
>>> g = VoxelGrid(np.full(3, -0.3), 0.05, (13, 13, 13))
>>> inside = hull.carve(g)
>>> bool(inside[6, 6, 6]), bool(inside[0, 0, 0])   # the centre is hair, a corner is not
(True, False)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from scipy import ndimage

from ..geometry.raster import NEAR
from ..static.mvs import _project, head_depth
from .grid import VoxelGrid

__all__ = ["HairHull"]


@numba.njit(cache=True, parallel=True)
def _carve(points, R, t, K, dist, size, mask, head_z, min_views, out):  # pragma: no cover
    for p in numba.prange(points.shape[0]):
        x, y, z = points[p, 0], points[p, 1], points[p, 2]
        seen = 0
        ok = True
        for v in range(R.shape[0]):
            u, vv, zc = _project(x, y, z, R[v], t[v], K[v], dist[v])
            iu = int(math.floor(u + 0.5))
            iv = int(math.floor(vv + 0.5))
            if zc < NEAR or iu < 0 or iv < 0 or iu >= size[v, 0] or iv >= size[v, 1]:
                continue                     # not seen by this view: it does not carve
            if mask[v, iv, iu] != 0:
                seen += 1
            elif not head_z[v, iv, iu] < zc:
                ok = False                   # seen, not hair, not behind the head: carved
                break
        out[p] = ok and seen >= min_views


@dataclass(frozen=True)
class HairHull:
    """One frame's views, stacked for carving.

    Attributes
    ----------
    R : (V, 3, 3) float64 world → camera; t : (V, 3) float64, metres.
    K : (V, 3, 3) float64 intrinsics; dist : (V, 5) float64 ``k1, k2, p1, p2, k3``.
    size : (V, 2) int64 ``(width, height)``.
    mask : (V, H, W) uint8 hair masks, dilated (padded to the largest view).
    head_z : (V, H, W) float32 the head's camera z-buffer per view (``inf`` off the head).
    min_views : views that must see a point as hair.
    """

    R: np.ndarray
    t: np.ndarray
    K: np.ndarray
    dist: np.ndarray
    size: np.ndarray
    mask: np.ndarray
    head_z: np.ndarray
    min_views: int = 2

    @classmethod
    def from_views(cls, cameras, masks, head_vertices=None, head_faces=None, *,
                   dilate_px: int = 2, min_views: int = 3) -> HairHull:
        """Stack one frame's cameras and hair masks (and the head, posed at the frame).

        Parameters
        ----------
        cameras : sequence of V Camera.
        masks : sequence of V (H, W) bool/uint8 hair masks (nonzero = hair), the camera's size.
        head_vertices : (Vh, 3) float world metres, or None; head_faces : (F, 3) int or None.
        dilate_px : masks are dilated by this many pixels (a mask a little tight does not
            carve hair away; §3 uses 2).
        min_views : a point is hair only if at least this many views see it in their mask
            (at most the number of views).
        """
        cams = list(cameras)
        if len(masks) != len(cams) or not cams:
            raise ValueError(f"HairHull needs one mask per camera, got {len(masks)} masks for "
                             f"{len(cams)} cameras")
        hmax, wmax = max(c.height for c in cams), max(c.width for c in cams)
        m = np.zeros((len(cams), hmax, wmax), np.uint8)
        hz = np.full((len(cams), hmax, wmax), np.inf, np.float32)
        st = ndimage.generate_binary_structure(2, 1)
        for i, c in enumerate(cams):
            mi = np.asarray(masks[i]) != 0
            if mi.shape != (c.height, c.width):
                raise ValueError(f"view {i}: mask {mi.shape} must be the camera's (height, "
                                 f"width) = ({c.height}, {c.width})")
            if dilate_px:
                mi = ndimage.binary_dilation(mi, st, iterations=int(dilate_px))
            m[i, :c.height, :c.width] = mi
            if head_vertices is not None and head_faces is not None:
                hz[i, :c.height, :c.width] = head_depth(c, head_vertices, head_faces)
        return cls(np.stack([c.R for c in cams]).astype(np.float64),
                   np.stack([c.t for c in cams]).astype(np.float64),
                   np.stack([c.K for c in cams]).astype(np.float64),
                   np.stack([c.dist for c in cams]).astype(np.float64),
                   np.array([[c.width, c.height] for c in cams], np.int64), m, hz,
                   int(min(min_views, len(cams))))

    def contains(self, points) -> np.ndarray:
        """(M,) bool: which world points ``(M, 3)`` (metres) lie in the hull."""
        p = np.ascontiguousarray(np.asarray(points, np.float64).reshape(-1, 3))
        out = np.zeros(len(p), np.bool_)
        if len(p):
            _carve(p, self.R, self.t, self.K, self.dist, self.size, self.mask, self.head_z,
                   int(self.min_views), out)
        return out

    def carve(self, grid: VoxelGrid) -> np.ndarray:
        """(X, Y, Z) bool: the grid's voxel centres in the hull."""
        return self.contains(grid.centers().reshape(-1, 3)).reshape(grid.shape)

    def bounds(self, center, radius_m: float = 0.45, voxel_m: float = 0.01, near=None,
               reach_m: float | None = None):
        """``(lo, hi)`` world corners (metres) of the hull within ``radius_m`` of ``center``,
        carved on a coarse grid of ``voxel_m`` (one voxel of slack on every side); None when
        nothing there is hair.

        ``near`` (M, 3) world points and ``reach_m``: only the hull within ``reach_m`` of
        one of them counts (the hull of a few views is loose far from the hair; the
        ribbons and roots say where the hair is)."""
        c = np.asarray(center, np.float64).reshape(3)
        n = int(np.ceil(2 * radius_m / voxel_m)) + 1
        g = VoxelGrid(c - radius_m, float(voxel_m), (n, n, n))
        inside = self.carve(g)
        if near is not None and reach_m is not None and len(near):
            ijk = np.rint(g.world_to_index(near)).astype(np.int64)
            ok = np.all((ijk >= 0) & (ijk < n), axis=1)
            seeds = np.zeros(g.shape, bool)
            seeds[tuple(ijk[ok].T)] = True
            if seeds.any():
                inside &= ndimage.distance_transform_edt(~seeds) * voxel_m <= reach_m
        if not inside.any():
            return None
        idx = np.argwhere(inside)
        return (g.origin + (idx.min(0) - 1) * voxel_m, g.origin + (idx.max(0) + 1) * voxel_m)
