"""The per-frame fields of §5.1–§5.2: the diffused 3D direction field and the interior distance.

Both live on one :class:`~dynhair.spacetime.grid.VoxelGrid` (3 mm voxels) and both are
solutions of a Laplace equation with Dirichlet conditions on a set of voxels:

* **direction field** (§5.1): voxels holding a directed ribbon point or a hair root are
  *known*, their value the mean direction of what they hold; every other voxel is harmonic
  (the average of its six neighbours), solved with algebraic multigrid (pyamg) warm-started
  from the previous frame's field. The solve is restricted to a *band* of voxels within
  ``band_m`` of a known voxel (optionally intersected with a hull mask): strands never grow
  farther from the hair than ``d_bound`` (10 mm), so the empty corners of the bounding box are
  not worth a solve, and the band keeps the system at a few hundred thousand unknowns at the
  paper's scale. The band's outer faces are natural (Neumann) boundaries; voxels outside the
  band take the value of the nearest band voxel.
* **interior distance** (§5.2): voxels occupied by a ribbon or the head model are the hair
  boundary (D = 0); the faces of the box get their Euclidean distance to the nearest boundary
  voxel; the rest solves a diffusion (Laplace) equation between the two. Growing stops where
  D > d_bound. ``method="euclidean"`` returns the plain Euclidean distance instead.

The Laplacian is the 7-point graph Laplacian over the solved voxels and their Dirichlet
neighbours; a tiny ``1e-8`` pull toward the initial guess keeps components without any
Dirichlet neighbour well posed (they keep the initial guess).

Examples
--------
>>> from dynhair.spacetime.grid import VoxelGrid
>>> g = VoxelGrid(np.zeros(3), 0.01, (5, 3, 3))
>>> pts = np.array([[0.0, 0.01, 0.01], [0.04, 0.01, 0.01]])
>>> d = direction_field(g, pts, [[0, 0, 1.0], [1.0, 0, 0]], band_m=None)
>>> d[2, 1, 1].round(3).tolist()                # half way: the average of the two
[0.5, 0.0, 0.5]
"""

from __future__ import annotations

import threading

import numpy as np
import scipy.sparse as sp
from scipy import ndimage

from .grid import VoxelGrid, sample_trilinear

__all__ = [
    "direction_field",
    "head_occupancy",
    "interior_distance",
    "known_voxels",
    "solve_laplace",
]

_AMG_RNG_LOCK = threading.Lock()


def _amg_solver(a_mat, weighting: str = "local"):
    """pyamg's smoothed-aggregation hierarchy of ``a_mat`` (Jacobi prolongation smoother
    with ``weighting``, :func:`solve_laplace`), the same on every run.

    pyamg weights each prolongation smoother by a spectral radius it estimates from
    ``np.random.rand`` vectors of NumPy's global (unseeded) RNG, so two builds of the same
    matrix solve to values that differ within ``tol``: a Dask worker and a local thread
    gave direction fields one float16 step apart. The global RNG is seeded for the build
    and restored after it, under a lock (items of a stage run in threads side by side)."""
    import pyamg

    with _AMG_RNG_LOCK:
        state = np.random.get_state()
        np.random.seed(0)
        try:
            return pyamg.smoothed_aggregation_solver(
                a_mat, symmetry="symmetric", max_coarse=500,
                smooth=("jacobi", {"weighting": weighting}))
        finally:
            np.random.set_state(state)


def _check_points(points, name="points") -> np.ndarray:
    p = np.asarray(points, np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name} must be (M, 3) world metres, got {p.shape}")
    return p


def _voxel_ids(grid: VoxelGrid, points) -> tuple[np.ndarray, np.ndarray]:
    """Flat voxel index of every point (nearest centre) and which points fall inside."""
    ijk = np.rint(grid.world_to_index(points)).astype(np.int64)
    inside = np.all((ijk >= 0) & (ijk < np.array(grid.shape)), axis=1)
    flat = np.ravel_multi_index(ijk[inside].T, grid.shape) if inside.any() else np.zeros(0, int)
    return flat.astype(np.int64), inside


def known_voxels(grid: VoxelGrid, points, values, weights=None, *, normalize: bool = True
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The voxels holding data and the (weighted) mean of the values that fall in each.

    Parameters
    ----------
    grid : VoxelGrid
        The grid.
    points : (M, 3) float array
        World metres; points outside the grid are ignored.
    values : (M, C) float array
        Values at the points (unit directions for the direction field).
    weights : (M,) float array, optional
        Non-negative weights (e.g. ribbon confidence); 1 by default.
    normalize : bool
        Rescale each mean to unit length and drop voxels whose values cancel (mean length
        below 0.1 of the weight: opposite directions meeting).

    Returns
    -------
    index : (U,) int64
        Flat (C-order) indices of the known voxels, sorted.
    mean : (U, C) float64
        Their values.

    Examples
    --------
    >>> g = VoxelGrid(np.zeros(3), 1.0, (2, 1, 1))
    >>> known_voxels(g, [[0, 0, 0], [0.2, 0, 0], [1, 0, 0]], [[1, 0, 0], [0, 1, 0], [0, 0, 1]])[0]
    array([0, 1])
    """
    p = _check_points(points)
    v = np.asarray(values, np.float64).reshape(len(p), -1)
    w = np.ones(len(p)) if weights is None else np.asarray(weights, np.float64).reshape(-1)
    if len(w) != len(p) or (w < 0).any():
        raise ValueError(f"weights must be (M,) = ({len(p)},) non-negative, got {w.shape}")
    flat, inside = _voxel_ids(grid, p)
    v, w = v[inside], w[inside]
    keep = w > 0
    flat, v, w = flat[keep], v[keep], w[keep]
    index, inv = np.unique(flat, return_inverse=True)
    acc = np.zeros((len(index), v.shape[1]))
    np.add.at(acc, inv, v * w[:, None])
    wsum = np.bincount(inv, weights=w, minlength=len(index))
    if normalize:
        norm = np.linalg.norm(acc, axis=1)
        ok = norm > 0.1 * wsum
        return index[ok], acc[ok] / norm[ok, None]
    return index, acc / np.maximum(wsum, 1e-30)[:, None]


def solve_laplace(shape, region, fixed, fixed_values, x0=None, *, tol: float = 1e-6,
                  maxiter: int = 200, weighting: str = "local") -> np.ndarray:
    """Harmonic values on ``region`` voxels with Dirichlet values on their ``fixed`` neighbours.

    Parameters
    ----------
    shape : tuple of 3 int
        Grid shape (X, Y, Z).
    region : (X, Y, Z) bool array
        Voxels to solve for.
    fixed : (X, Y, Z) bool array
        Dirichlet voxels (disjoint from ``region``); neighbours of a region voxel that are
        in neither set are natural (zero-flux) boundaries.
    fixed_values : (X, Y, Z, C) float array
        Values at the fixed voxels (read only there).
    x0 : (R, C) float array, optional
        Initial guess at the region voxels, in ``np.flatnonzero(region)`` order (warm start).
    tol : float
        Relative residual of the algebraic-multigrid solve.
    maxiter : int
        Multigrid cycles at most.
    weighting : ``"local"`` or ``"diagonal"``
        How the smoothed-aggregation hierarchy scales its Jacobi prolongation smoother:
        ``"local"`` (default) from each row's Gershgorin bound, ``"diagonal"`` (pyamg's
        default) from an Arnoldi estimate of the spectral radius, which was ~80 % of the
        set-up and half of the whole solve on a 1.1 M-voxel frame of ``blender_dev``.
        ``"local"`` takes 37 % less CPU there for the same fields (distance within 2 µm,
        the D > 10 mm decision the same at all but 1 voxel in 10⁶, directions within 1e-4).
        The hierarchy is built once per call and shared by the C channels; no two calls
        of the pipeline share an operator (the known voxels change every frame), so it is
        not kept beyond the call.

    Returns
    -------
    (R, C) float64
        Values at the region voxels, in ``np.flatnonzero(region)`` order.

    References
    ----------
    Xu et al. 2014 §5.1 (direction diffusion, after Fu et al. 2007) and §5.2 (interior distance).
    """
    shape = tuple(int(s) for s in shape)
    reg = np.asarray(region, bool).reshape(-1)
    fix = np.asarray(fixed, bool).reshape(-1)
    fv = np.asarray(fixed_values, np.float64)
    fv = fv.reshape(reg.size, -1)
    c = fv.shape[1]
    ids = np.flatnonzero(reg)
    r = len(ids)
    if r == 0:
        return np.zeros((0, c))
    rmap = np.full(reg.size, -1, np.int64)
    rmap[ids] = np.arange(r)
    coords = np.unravel_index(ids, shape)
    strides = np.array([shape[1] * shape[2], shape[2], 1])
    degree = np.zeros(r)
    rhs = np.zeros((r, c))
    rows, cols = [], []
    for a in range(3):
        for s in (-1, 1):
            ok = (coords[a] + s >= 0) & (coords[a] + s < shape[a])
            src = np.flatnonzero(ok)
            nb = ids[src] + s * strides[a]
            nreg = rmap[nb]
            isreg = nreg >= 0
            isfix = fix[nb]
            degree[src[isreg | isfix]] += 1.0
            rows.append(src[isreg])
            cols.append(nreg[isreg])
            np.add.at(rhs, src[isfix], fv[nb[isfix]])
    rows = np.concatenate(rows)
    cols = np.concatenate(cols)
    eps = 1e-8
    guess = np.zeros((r, c)) if x0 is None else np.asarray(x0, np.float64).reshape(r, c)
    a_mat = sp.csr_matrix((np.full(len(rows), -1.0), (rows, cols)), shape=(r, r))
    a_mat = (a_mat + sp.diags(degree + eps)).tocsr()
    rhs += eps * guess
    if weighting not in ("local", "diagonal"):
        raise ValueError(f"weighting must be 'local' or 'diagonal', got {weighting!r}")
    ml = _amg_solver(a_mat, weighting)
    out = np.empty((r, c))
    for ch in range(c):
        out[:, ch] = ml.solve(rhs[:, ch], x0=guess[:, ch].copy(), tol=tol, maxiter=maxiter,
                              accel="cg")
    return out


def _init_values(grid: VoxelGrid, init, ids) -> np.ndarray | None:
    """Initial guess at flat voxel ids from an array on ``grid`` or a ``(grid, values)`` pair."""
    if init is None:
        return None
    if isinstance(init, tuple):
        g0, values = init
        pts = grid.origin + np.stack(np.unravel_index(ids, grid.shape), 1) * grid.voxel
        return sample_trilinear(g0, values, pts)
    arr = np.asarray(init, np.float64)
    if arr.shape[:3] != grid.shape:
        raise ValueError(f"init field is {arr.shape[:3]}, the grid {grid.shape}: pass "
                         "(previous_grid, previous_field) to resample it")
    return arr.reshape(grid.num_voxels, -1)[ids]


def direction_field(grid: VoxelGrid, points, directions, weights=None, init=None, *,
                    band_m: float | None = 0.015, mask=None, include=None, coarsen: int = 1,
                    tol: float = 1e-5, maxiter: int = 100) -> np.ndarray:
    """The diffused 3D direction field of §5.1.

    Parameters
    ----------
    grid : VoxelGrid
        Grid over the hair (3 mm voxels in the paper).
    points : (M, 3) float array
        World positions of the constraints: ribbon points (original and warped) and roots.
    directions : (M, 3) float array
        Unit directions of growth there (ribbon tangents root → tip, root directions).
    weights : (M,) float array, optional
        Confidence of each constraint (default 1); a voxel's value is the weighted mean.
    init : (X, Y, Z, 3) array on ``grid``, or ``(VoxelGrid, (X', Y', Z', 3) array)``, optional
        The previous frame's field (resampled when its grid differs): the warm start.
    band_m : float or None
        Solve only within this distance (metres) of a known voxel; None: the whole box.
    mask : (X, Y, Z) bool array, optional
        Solve only inside it, intersected with the band.
    include : (X, Y, Z) bool array, optional
        Solve there too, however far from a known voxel (the visual hull of the hair masks:
        where no ribbon speaks, the field is the diffusion of the known directions).
    coarsen : int
        The ``include`` voxels outside the band are solved on a grid ``coarsen`` times
        coarser (band, include and known voxels downsampled; the known directions averaged
        per coarse voxel) and interpolated back; 1: at full resolution with the band.
    tol : float
        Relative residual of the solve.
    maxiter : int
        Multigrid cycles at most.

    Returns
    -------
    (X, Y, Z, 3) float32
        The field: unit at the known voxels, the harmonic interpolation in the band (not
        renormalised; callers normalise at lookup), the nearest band value elsewhere.

    References
    ----------
    Xu et al. 2014 §5.1 "Direction field diffusion"; Fu et al. 2007.
    """
    p = _check_points(points)
    d = np.asarray(directions, np.float64)
    if d.shape != p.shape:
        raise ValueError(f"directions {d.shape} must match points {p.shape}")
    index, mean = known_voxels(grid, p, d, weights)
    n = grid.num_voxels
    if len(index) == 0:
        raise ValueError("direction_field: no ribbon point or root falls inside the grid")
    known = np.zeros(n, bool)
    known[index] = True
    values = np.zeros((n, 3))
    values[index] = mean
    known3 = known.reshape(grid.shape)
    if band_m is None:
        band = np.ones(grid.shape, bool)
    else:
        band = ndimage.distance_transform_edt(~known3) <= band_m / grid.voxel
    if mask is not None:
        m = np.asarray(mask, bool)
        if m.shape != grid.shape:
            raise ValueError(f"mask {m.shape} must match the grid {grid.shape}")
        band &= m | known3
    extra = None
    if include is not None:
        inc = np.asarray(include, bool)
        if inc.shape != grid.shape:
            raise ValueError(f"include {inc.shape} must match the grid {grid.shape}")
        if int(coarsen) > 1:
            extra = inc & ~band & ~known3
        else:
            band |= inc
    region = band & ~known3
    ids = np.flatnonzero(region)
    x0 = _init_values(grid, init, ids)
    values[ids] = solve_laplace(grid.shape, region, known3, values.reshape(grid.shape + (3,)),
                                x0, tol=tol, maxiter=maxiter)
    out = values.reshape(grid.shape + (3,))
    solved = band | known3
    if extra is not None and extra.any():
        out[extra] = _coarse_solve(grid, p, d, weights, band | extra, extra, int(coarsen),
                                   tol, maxiter)
        solved = solved | extra
    if not solved.all():                          # outside the band: nearest solved voxel
        idx = ndimage.distance_transform_edt(~solved, return_distances=False,
                                             return_indices=True)
        out = out[idx[0], idx[1], idx[2]]
    return out.astype(np.float32)


def _coarse_solve(grid: VoxelGrid, points, directions, weights, where, targets, f: int,
                  tol: float, maxiter: int) -> np.ndarray:
    """The direction field solved on a grid ``f`` times coarser over the blocks touching
    ``where``, sampled back (trilinearly) at the ``targets`` voxels → (M, 3)."""
    shape = tuple(-(-s // f) for s in grid.shape)
    coarse = VoxelGrid(grid.origin + 0.5 * (f - 1) * grid.voxel, grid.voxel * f, shape)
    pad = [(0, c * f - s) for c, s in zip(shape, grid.shape)]
    blocks = np.pad(where, pad).reshape(shape[0], f, shape[1], f, shape[2], f).any((1, 3, 5))
    index, mean = known_voxels(coarse, points, directions, weights)
    values = np.zeros((coarse.num_voxels, 3))
    values[index] = mean
    known = np.zeros(coarse.num_voxels, bool)
    known[index] = True
    known = known.reshape(shape)
    region = blocks & ~known
    ids = np.flatnonzero(region)
    values[ids] = solve_laplace(shape, region, known, values.reshape(shape + (3,)), None,
                                tol=tol, maxiter=maxiter)
    centres = grid.origin + np.argwhere(targets) * grid.voxel
    return sample_trilinear(coarse, values.reshape(shape + (3,)), centres)


def head_occupancy(grid: VoxelGrid, vertices, faces, *, fill: bool = True) -> np.ndarray:
    """Voxels the head model occupies: its surface (sampled at a third of a voxel), filled.

    Parameters
    ----------
    grid : VoxelGrid
        The grid.
    vertices : (V, 3) float array
        Head mesh vertices, world metres (the head at this frame).
    faces : (F, 3) int array
        Triangles.
    fill : bool
        Also mark the voxels the surface encloses (``ndimage.binary_fill_holes``; an open
        mesh, e.g. one cut at the neck, leaves only its surface voxels).

    Returns
    -------
    (X, Y, Z) bool
    """
    v = _check_points(vertices, "head vertices")
    f = np.asarray(faces, np.int64).reshape(-1, 3)
    occ = np.zeros(grid.num_voxels, bool)
    if len(f) == 0:
        return occ.reshape(grid.shape)
    tri = v[f]
    edge = np.max(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2), axis=1)
    steps = np.maximum(1, np.ceil(edge / (grid.voxel / 3))).astype(np.int64)
    for k in np.unique(steps):                     # a barycentric lattice per subdivision
        sel = tri[steps == k]
        i, j = np.meshgrid(np.arange(k + 1), np.arange(k + 1), indexing="ij")
        keep = i + j <= k
        b = np.stack([i[keep], j[keep]], 1) / k
        pts = (sel[:, None, 0] + b[None, :, :1] * (sel[:, None, 1] - sel[:, None, 0])
               + b[None, :, 1:] * (sel[:, None, 2] - sel[:, None, 0]))
        flat, _ = _voxel_ids(grid, pts.reshape(-1, 3))
        occ[flat] = True
    occ3 = occ.reshape(grid.shape)
    return ndimage.binary_fill_holes(occ3) if fill else occ3


def interior_distance(grid: VoxelGrid, hair_points, head_vertices=None, head_faces=None, *,
                      method: str = "diffusion", band_m: float | None = 0.03,
                      head_mask=None, tol: float = 1e-4) -> np.ndarray:
    """The interior distance field D of §5.2: zero on the hair boundary, growing outside.

    Parameters
    ----------
    grid : VoxelGrid
        The direction field's grid.
    hair_points : (M, 3) float array
        Points of the directed ribbons (original and warped), world metres; the voxels they
        occupy are hair boundary voxels.
    head_vertices : (V, 3) float array, optional
        Head mesh at this frame, world metres; its voxels are boundary voxels too.
    head_faces : (F, 3) int array, optional
        Its triangles.
    method : ``"diffusion"`` or ``"euclidean"``
        ``"diffusion"`` (the paper): the box faces take their Euclidean distance to the
        nearest boundary voxel and every other voxel solves the Laplace equation between
        them and the boundary voxels. ``"euclidean"``: the Euclidean distance everywhere.
    band_m : float or None
        Diffusion only: solve within this distance of a boundary voxel, with the Euclidean
        distance as the Dirichlet value on the band's outside (at 3× d_bound the stopping
        test is unaffected, and the solve stays small); None: the whole box, as the paper.
    head_mask : (X, Y, Z) bool array, optional
        Precomputed :func:`head_occupancy` (instead of the mesh).
    tol : float
        Relative residual of the solve.

    Returns
    -------
    (X, Y, Z) float32
        D in metres.

    References
    ----------
    Xu et al. 2014 §5.2 "Interior distance field"; Luo et al. 2013a.
    """
    if method not in ("diffusion", "euclidean"):
        raise ValueError(f"method must be 'diffusion' or 'euclidean', got {method!r}")
    p = _check_points(hair_points, "hair_points")
    boundary = np.zeros(grid.num_voxels, bool)
    boundary[_voxel_ids(grid, p)[0]] = True
    boundary = boundary.reshape(grid.shape)
    if head_mask is not None:
        boundary |= np.asarray(head_mask, bool)
    elif head_vertices is not None and head_faces is not None:
        boundary |= head_occupancy(grid, head_vertices, head_faces)
    if not boundary.any():
        raise ValueError("interior_distance: no ribbon point or head voxel inside the grid")
    edt = ndimage.distance_transform_edt(~boundary) * grid.voxel
    if method == "euclidean":
        return edt.astype(np.float32)
    fixed = boundary.copy()
    fixed[0], fixed[-1], fixed[:, 0], fixed[:, -1], fixed[:, :, 0], fixed[:, :, -1] = (True,) * 6
    region = ~fixed
    if band_m is not None:
        region &= edt <= band_m
        fixed |= ~region & ~boundary
    values = np.where(boundary, 0.0, edt)
    ids = np.flatnonzero(region)
    out = values.reshape(-1).copy()
    out[ids] = solve_laplace(grid.shape, region, fixed, values[..., None],
                             edt.reshape(-1)[ids][:, None], tol=tol)[:, 0]
    return out.reshape(grid.shape).astype(np.float32)
