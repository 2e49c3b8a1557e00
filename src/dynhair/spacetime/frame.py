"""One frame of §5.1–§5.2: directed ribbons + roots → direction field, distance field, strands.

The per-frame baseline of the issue (each frame grown from its own ribbons, no warping, no
EM) and the building block the spacetime stage calls per frame, with the original and warped
ribbons of that frame:

1. a :class:`~dynhair.spacetime.grid.VoxelGrid` over the ribbons and the roots
   (``voxel_m``, ``margin_m`` on every side);
2. the direction field (:func:`~dynhair.spacetime.fields.direction_field`): known voxels from
   the ribbon points with their tangents (root → tip, weighted by confidence) and the roots
   with their directions, warm-started from the previous frame's field;
3. the interior distance D (:func:`~dynhair.spacetime.fields.interior_distance`): zero on
   ribbon and head voxels;
4. one strand grown from every root (:func:`~dynhair.spacetime.growing.grow_strands`).

With a ``hull`` (:class:`~dynhair.spacetime.hull.HairHull`, the frame's hair masks), the
grid also covers the visual hull of the masks, the direction field is solved inside the
hull too (where no ribbon speaks it is the diffusion of the roots' and ribbons'
directions), and the volume a strand may grow in is ``D <= d_bound`` **or** the hull
outside the head (D is set to 0 on the hull's voxels).

Length correction needs the whole sequence: :func:`dynhair.spacetime.lengths.correct_lengths`
on the stacked ``valid`` afterwards.

Examples
--------
>>> z = np.linspace(0.0, 0.05, 51)
>>> ribbon = np.stack([np.zeros_like(z), np.zeros_like(z), z], 1)   # one 5 cm ribbon along +z
>>> p = GrowParams(max_points=30, distance_method="euclidean")
>>> fs = frame_strands(ribbon, [0, 51], [[0.0, 0, 0]], [[0, 0, 1.0]], None, None, p)
>>> int(fs.valid[0]), round(float(fs.strands[0, fs.valid[0] - 1, 2]), 3)   # ~1 cm past the tip
(20, 0.057)
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..strands import StrandSet
from .fields import direction_field, head_occupancy, interior_distance
from .grid import VoxelGrid
from .growing import grow_strands

__all__ = ["FrameStrands", "GrowParams", "frame_strands"]


@dataclass(frozen=True)
class GrowParams:
    """Parameters of §5.1–§5.2 per frame (the paper's defaults).

    Attributes
    ----------
    voxel_m : float
        Voxel side of the fields, metres (paper: 3 mm).
    margin_m : float
        Grid margin around the ribbons and roots, metres.
    step_m : float
        Growing step ε, metres (paper: 3 mm).
    d_bound_m : float
        Stop where the interior distance exceeds it, metres (paper: 10 mm).
    max_turn_deg : float
        Sharp-turn stop, degrees (paper: 90, ``V·V′ < 0``).
    max_points : int
        K, points per strand (maximum length ``(K − 1) ε``; 100 → 29.7 cm).
    band_m : float or None
        Direction solve within this distance of a known voxel, metres (None: the whole box).
    distance_method : str
        ``"diffusion"`` (the paper) or ``"euclidean"``.
    distance_band_m : float or None
        Diffusion band of the distance field, metres (None: the whole box).
    root_weight : float
        Weight of a root against a ribbon point of confidence 1 in a shared voxel.
    tol : float
        Relative residual of the Laplace solves.
    hull_radius_m : float
        With a hull: the hair lies within this distance of the head's centre, metres (the
        hull is carved there, as §3 does).
    hull_reach_m : float
        With a hull: the grid covers the hull within this distance of a ribbon point or a
        root, metres (the hull of a few views is loose far from the hair).
    hull_coarsen : int
        With a hull: the direction field of the hull's voxels beyond the band is solved on
        a grid this many times coarser (the diffusion there is smooth; a full-resolution
        solve would cost several times the band's).
    """

    voxel_m: float = 0.003
    margin_m: float = 0.02
    step_m: float = 0.003
    d_bound_m: float = 0.010
    max_turn_deg: float = 90.0
    max_points: int = 100
    band_m: float | None = 0.015
    distance_method: str = "diffusion"
    distance_band_m: float | None = 0.03
    root_weight: float = 1.0
    tol: float = 1e-5
    hull_radius_m: float = 0.45
    hull_reach_m: float = 0.12
    hull_coarsen: int = 2


@dataclass(frozen=True)
class FrameStrands:
    """One frame's §5.2 strands and the fields they were grown in.

    Attributes
    ----------
    strands : (N, K, 3) float32
        World metres, root first; points past ``valid`` repeat the last one.
    valid : (N,) int16
        Grown points per strand.
    grid : VoxelGrid
        The fields' grid.
    direction : (X, Y, Z, 3) float32
        The diffused direction field (pass it, with ``grid``, as the next frame's ``init``).
    distance : (X, Y, Z) float32
        The interior distance field D, metres (0 on the hull's voxels, with a hull).
    seconds : dict
        Wall time of each step (``grid``, ``direction``, ``distance``, ``grow``), seconds.
    """

    strands: np.ndarray
    valid: np.ndarray
    grid: VoxelGrid
    direction: np.ndarray
    distance: np.ndarray
    seconds: dict = field(default_factory=dict, compare=False)


def frame_strands(ribbon_points, ribbon_offsets, roots_world, root_dirs_world,
                  head_vertices_world=None, head_faces=None, params: GrowParams = GrowParams(),
                  init_field=None, *, ribbon_confidence=None, hull=None) -> FrameStrands:
    """Grow one frame's strands from its directed ribbons (§5.1–§5.2, no warping, no EM).

    Parameters
    ----------
    ribbon_points : (P, 3) float array
        Directed ribbon polylines of this frame (original and warped), world metres.
    ribbon_offsets : (C+1,) int array
        CSR offsets; each polyline ordered root → tip.
    roots_world : (N, 3) float array
        Hair roots at this frame (head pose applied), world metres.
    root_dirs_world : (N, 3) float array
        Their unit growth directions, world (:func:`dynhair.spacetime.roots.root_directions`
        rotated by the head pose).
    head_vertices_world : (V, 3) float array or None
        Head mesh at this frame, world metres (its voxels are hair boundary for D).
    head_faces : (F, 3) int array or None
        Its triangles.
    params : GrowParams
        Voxel size, step, d_bound, ….
    init_field : FrameStrands, (VoxelGrid, (X, Y, Z, 3) array) or None
        The previous frame's direction field, the warm start of the solve.
    ribbon_confidence : (P,) float array, optional
        Weight of each ribbon point in the direction field (ribbons' ``confidence``).
    hull : HairHull or None
        The frame's visual hull of the hair masks (:class:`dynhair.spacetime.hull.HairHull`):
        strands may also grow inside it, outside the head (module docstring).

    Returns
    -------
    FrameStrands

    References
    ----------
    Xu et al. 2014 §5.1 (direction field), §5.2 (interior distance, strand growing).
    """
    t0 = time.perf_counter()
    ribbons = StrandSet(np.asarray(ribbon_points, np.float32).reshape(-1, 3),
                        np.asarray(ribbon_offsets, np.int64))
    roots = np.asarray(roots_world, np.float64).reshape(-1, 3)
    rdirs = np.asarray(root_dirs_world, np.float64)
    if rdirs.shape != roots.shape:
        raise ValueError(f"root_dirs_world {rdirs.shape} must match roots_world {roots.shape}")
    conf = (np.ones(ribbons.num_points) if ribbon_confidence is None
            else np.asarray(ribbon_confidence, np.float64).reshape(-1))
    if len(conf) != ribbons.num_points:
        raise ValueError(f"ribbon_confidence has {len(conf)} values for "
                         f"{ribbons.num_points} ribbon points")
    pts = np.concatenate([ribbons.points.astype(np.float64), roots])
    if len(pts) == 0:
        raise ValueError("frame_strands needs ribbon points or roots")
    have_head = head_vertices_world is not None and head_faces is not None
    box = pts
    if hull is not None:
        center = (np.asarray(head_vertices_world, np.float64).mean(0) if have_head
                  else roots.mean(0) if len(roots) else pts.mean(0))
        bounds = hull.bounds(center, params.hull_radius_m, near=pts,
                             reach_m=params.hull_reach_m)
        if bounds is not None:
            box = np.concatenate([pts, np.stack(bounds)])
    grid = VoxelGrid.around(box, voxel=params.voxel_m, margin=params.margin_m)
    head_mask = (head_occupancy(grid, head_vertices_world, head_faces) if have_head
                 else None)
    inside = None
    if hull is not None:
        inside = hull.carve(grid)
        if head_mask is not None:
            inside &= ~head_mask
    dirs = np.concatenate([ribbons.tangents().astype(np.float64), rdirs])
    weights = np.concatenate([conf, np.full(len(roots), params.root_weight)])
    t1 = time.perf_counter()
    init = init_field
    if isinstance(init, FrameStrands):
        init = (init.grid, init.direction)
    direction = direction_field(grid, pts, dirs, weights, init=init, band_m=params.band_m,
                                tol=params.tol, include=inside, coarsen=params.hull_coarsen)
    t2 = time.perf_counter()
    hair = ribbons.points if ribbons.num_points else roots
    distance = interior_distance(grid, hair, head_mask=head_mask,
                                 method=params.distance_method,
                                 band_m=params.distance_band_m, tol=params.tol)
    if inside is not None:
        distance[inside] = 0.0
    t3 = time.perf_counter()
    strands, valid = grow_strands(roots, rdirs, grid, direction, distance,
                                  step_m=params.step_m, d_bound_m=params.d_bound_m,
                                  max_turn_deg=params.max_turn_deg,
                                  max_points=params.max_points)
    t4 = time.perf_counter()
    return FrameStrands(strands, valid, grid, direction, distance,
                        {"grid": t1 - t0, "direction": t2 - t1, "distance": t3 - t2,
                         "grow": t4 - t3})
