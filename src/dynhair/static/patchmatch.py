"""The PatchMatch search shared by §3's two stereos (one driver, the cost and transfer given).

Both :mod:`dynhair.static.mvs` (the line stereo) and :mod:`dynhair.static.patch_stereo` (the
slanted-patch stereo) search, per confident hair pixel ``p`` of a reference view, a hypothesis
``(depth, tilt)``: camera z in metres on ``p``'s ray and the tilt in radians of the 3D line out
of the image plane, within ``p``'s visual-hull interval ``[lo, hi]`` and ``|tilt| <=
max_tilt``. :func:`patchmatch` is the search (Bleyer et al. 2011):

* **random initialisation**: depth uniform in ``[lo, hi]``, tilt uniform in
  ``[-max_tilt, max_tilt]``;
* **propagation**: sweeps in raster order (even sweeps forward, odd ones backward); each causal
  neighbour ``q`` (offsets ``(-1, 0), (0, -1), (-1, -1), (1, -1), (-3, 0), (0, -3)``, mirrored
  on backward sweeps) hands its hypothesis over through ``transfer`` (the stereo's geometry:
  the line's closest point on ``p``'s ray, or the plane's intersection with it);
* **random refinement**: ``refine_steps`` perturbations per pixel and sweep, the depth range
  ``(hi - lo) / 4 / (1 + it)`` and the tilt range ``max_tilt / 2 / (1 + it)`` halving at each
  step.

A candidate replaces ``p``'s hypothesis when ``cost`` is strictly lower. The random numbers come
from numba's ``np.random`` seeded with ``seed``, drawn in a fixed order (two per pixel at
initialisation, two per refinement step whether or not the candidate is scored), so a given
seed gives the same maps.

The cost and transfer are numba functions passed as arguments: ``cost(p, z, tilt, args) ->
float`` (``args`` the stereo's tuple of arrays and scalars, scratch buffers included) and
``transfer(q, p, depth, tilt, xn, e1, e2, max_tilt) -> (z, tilt)``. A stereo calls
:func:`patchmatch` from its own ``cache=True`` numba function: the driver is inlined there
(``inline="always"``), so the cost and transfer are direct calls and numba's cache keeps the
compiled search (a function passed on to a compiled call is a pointer to the Python object,
which numba cannot cache).

References
----------
Bleyer, Rhemann, Rother, *PatchMatch Stereo - Stereo Matching with Slanted Support Windows*,
BMVC 2011; Nam et al., *Strand-accurate multi-view hair capture*, CVPR 2019 (the line search).
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["patchmatch"]


@numba.njit(cache=True, inline="always")
def patchmatch(cost, transfer, args, xs, ys, index, xn, e1, e2, lo, hi, max_tilt, iterations,
               refine_steps, seed):
    """PatchMatch over the pixels of one reference view (the module doc says how).

    Parameters
    ----------
    cost : numba function ``(p, z, tilt, args) -> float``, lower is better.
    transfer : numba function ``(q, p, depth, tilt, xn, e1, e2, max_tilt) -> (z, tilt)``:
        pixel ``q``'s hypothesis moved onto ``p``'s ray and line plane.
    args : tuple passed to ``cost`` as it is.
    xs, ys : (P,) int64 pixel coordinates in raster order (as ``np.nonzero`` gives them).
    index : (H, W) int64, the pixel's row in ``xs`` or -1.
    xn : (P, 2) float64 normalised ray coordinates; e1, e2 : (P, 3) float64 the line plane's
        basis (camera frame), both as :func:`dynhair.static.mvs._ray_frames` gives them.
    lo, hi : (P,) float64 depth interval, metres (camera z).
    max_tilt : radians; iterations : sweeps; refine_steps : perturbations per pixel and sweep;
    seed : int.

    Returns
    -------
    depth, tilt, cost : (P,) float64 each, the best hypothesis per pixel and its cost.
    """
    np.random.seed(seed)
    P = xs.shape[0]
    depth = np.empty(P)
    tilt = np.empty(P)
    best = np.empty(P)
    for p in range(P):
        depth[p] = lo[p] + np.random.random() * (hi[p] - lo[p])
        tilt[p] = (2.0 * np.random.random() - 1.0) * max_tilt
        best[p] = cost(p, depth[p], tilt[p], args)
    H, W = index.shape
    offs = np.array([[-1, 0], [0, -1], [-1, -1], [1, -1], [-3, 0], [0, -3]])
    for it in range(iterations):
        sgn = 1 if it % 2 == 0 else -1
        for ii in range(P):
            p = ii if sgn > 0 else P - 1 - ii
            x, y = xs[p], ys[p]
            for o in range(offs.shape[0]):           # propagation from causal neighbours
                qx = x + sgn * offs[o, 0]
                qy = y + sgn * offs[o, 1]
                if qx < 0 or qy < 0 or qx >= W or qy >= H:
                    continue
                q = index[qy, qx]
                if q < 0:
                    continue
                zp, tp = transfer(q, p, depth, tilt, xn, e1, e2, max_tilt)
                if not (zp >= lo[p] and zp <= hi[p]):
                    continue
                if abs(zp - depth[p]) < 1e-5 and abs(tp - tilt[p]) < 1e-3:
                    continue    # the hypothesis p already has (10 µm, 0.06°)
                c = cost(p, zp, tp, args)
                if c < best[p]:
                    depth[p], tilt[p], best[p] = zp, tp, c
            dz = 0.25 * (hi[p] - lo[p]) / (1.0 + it)   # random refinement, ranges halving
            dt = 0.5 * max_tilt / (1.0 + it)
            for _ in range(refine_steps):
                zp = depth[p] + (2.0 * np.random.random() - 1.0) * dz
                tp = tilt[p] + (2.0 * np.random.random() - 1.0) * dt
                dz *= 0.5
                dt *= 0.5
                if zp < lo[p] or zp > hi[p]:
                    continue
                tp = max(-max_tilt, min(max_tilt, tp))
                c = cost(p, zp, tp, args)
                if c < best[p]:
                    depth[p], tilt[p], best[p] = zp, tp, c
    return depth, tilt, best
