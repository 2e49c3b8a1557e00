"""Isocurves: oriented hair points linked into smooth 3D polylines (§3, LPMVS's strand stage).

Luo et al. 2013 grow *hair segments* from the point cloud along its 3D orientation field; Nam
et al. 2019 (LPMVS) link their oriented line points into strands by following the tangents
through the cloud with a mean-shift of the neighbours. This module does the latter, in two
steps:

1. :func:`smooth_oriented_points` — moving-least-squares / mean-shift smoothing: each point
   moves *across* its line (never along it) to the weighted mean of its neighbours that are
   within ``radius_m`` and whose tangents agree to ``angle_deg`` (Gaussian weights,
   σ = radius/2, times confidence), and takes their sign-aligned mean tangent. Points with
   too little such support are outliers and dropped. Vectorised over a ``cKDTree``.
2. :func:`trace_isocurves` — greedy tracing (numba): seeds in decreasing support, each
   traced both ways in steps of ``step_m``; after each step the new vertex is pulled across
   the line to the local mean of the compatible neighbours (the same weights) and the
   direction becomes their mean tangent. A trace stops (the curve is *cut*) where the
   direction would turn by more than ``max_turn_deg`` in one step, where the lateral pull
   exceeds ``max_shift_m`` (the spacing to the cloud jumps), where the support falls below
   ``min_weight`` or the neighbours lie, on average, more than ``max_behind`` radii behind the new
   vertex (the cloud ends), or where it runs into points already claimed by another
   isocurve. Points
   within ``cover_m`` of a vertex are claimed and seed no further curve. Curves shorter than
   ``min_length_m`` are dropped; the rest get ``smooth_passes`` passes of a [1, 2, 1]/4
   filter (ends fixed).

Discretisation: vertices every ``step_m`` (1 mm); neighbourhoods of ``radius_m`` (3 mm)
found in a hashed uniform grid of that cell size inside the numba kernel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from scipy.spatial import cKDTree

from .points import OrientedPoints

__all__ = ["IsocurveParams", "Isocurves", "smooth_oriented_points", "trace_isocurves"]


@dataclass(frozen=True)
class IsocurveParams:
    """Thresholds of the linking (defaults for ~1 mm noisy points, a point per pixel).

    Attributes
    ----------
    radius_m : neighbourhood radius for smoothing and tracing, metres (3 mm; 2 mm stopped
        traces in the sparser parts: two-view recall 0.47 instead of 0.77 on the standard
        stand-in).
    angle_deg : largest angle between two tangents that are the same line, degrees (30).
    smooth_iterations : mean-shift passes over the cloud before tracing (2).
    min_support : fewest compatible neighbours (counting itself) a point needs to be kept (4).
    step_m : spacing of the isocurve vertices, metres (1 mm).
    max_turn_deg : largest change of direction in one step before the curve is cut (25°).
    max_shift_m : largest lateral pull in one step before the curve is cut, metres (0.8 mm).
    min_weight : smallest summed neighbour weight (confidence × Gaussian) that continues a
        trace (0.15; 1.0 lost a third of the two-view recall on the wind stand-in).
    cover_m : points this close to a vertex are claimed by its curve, metres (1 mm).
    max_claimed : share of the points within ``cover_m`` claimed by another curve at which a
        trace stops (0.5).
    min_length_m : shortest curve kept, metres (3 mm).
    max_steps : most steps of a trace in either direction (1000, i.e. 1 m).
    smooth_passes : [1, 2, 1]/4 passes along each curve at the end (2).
    max_behind : a trace stops where its neighbours lie on average more than this many
        ``radius_m`` behind the new vertex: the cloud ends (0.5; 1 never stops; on the
        standard stand-in 0.35 / 0.5 / 1 give two-view recall 0.67 / 0.73 / 0.77, the
        smaller values keep the ends from overshooting the hair by up to a radius).
    """

    radius_m: float = 0.003
    angle_deg: float = 30.0
    smooth_iterations: int = 2
    min_support: int = 4
    step_m: float = 0.001
    max_turn_deg: float = 25.0
    max_shift_m: float = 0.0008
    min_weight: float = 0.15
    cover_m: float = 0.001
    max_claimed: float = 0.5
    min_length_m: float = 0.003
    max_steps: int = 1000
    smooth_passes: int = 2
    max_behind: float = 0.5

    def __post_init__(self):
        bad = [name for name in ("radius_m", "step_m", "cover_m", "min_length_m", "max_shift_m")
               if not getattr(self, name) > 0]
        if not 0 < self.angle_deg < 90 or not 0 < self.max_turn_deg < 180:
            bad.append("angle_deg in (0, 90) and max_turn_deg in (0, 180)")
        if self.smooth_iterations < 0 or self.smooth_passes < 0 or self.max_steps < 1:
            bad.append("smooth_iterations >= 0, smooth_passes >= 0, max_steps >= 1")
        if not 0 < self.max_claimed <= 1:
            bad.append("max_claimed in (0, 1]")
        if bad:
            raise ValueError("invalid isocurve parameters: " + "; ".join(bad))


@dataclass(frozen=True)
class Isocurves:
    """Undirected polylines, flat (CSR).

    Attributes
    ----------
    points : (P, 3) float32, world metres.
    offsets : (C + 1,) int64, curve ``c`` is ``points[offsets[c]:offsets[c + 1]]``.
    confidence : (P,) float32 in [0, 1], support of each vertex.
    """

    points: np.ndarray
    offsets: np.ndarray
    confidence: np.ndarray

    def __post_init__(self):
        p = np.ascontiguousarray(self.points, np.float32).reshape(-1, 3)
        o = np.ascontiguousarray(self.offsets, np.int64).reshape(-1)
        c = np.ascontiguousarray(self.confidence, np.float32).reshape(-1)
        if len(o) == 0 or o[0] != 0 or o[-1] != len(p) or np.any(np.diff(o) < 0) or len(c) != len(p):
            raise ValueError(f"Isocurves: offsets must rise from 0 to len(points)={len(p)} and "
                             f"confidence match the points (got offsets {o[:1]}..{o[-1:]}, "
                             f"{len(c)} confidences)")
        object.__setattr__(self, "points", p)
        object.__setattr__(self, "offsets", o)
        object.__setattr__(self, "confidence", c)

    @property
    def num_curves(self) -> int:
        return len(self.offsets) - 1

    def lengths(self) -> np.ndarray:
        """(C,) float arc length of every curve, metres."""
        seg = np.linalg.norm(np.diff(self.points, axis=0), axis=1)
        inside = np.ones(len(seg), bool)
        inside[self.offsets[1:-1][self.offsets[1:-1] > 0] - 1] = False
        csum = np.concatenate([[0.0], np.cumsum(np.where(inside, seg, 0.0))])
        return csum[self.offsets[1:] - 1] - csum[self.offsets[:-1]]


def _check_points(points: OrientedPoints) -> None:
    if not isinstance(points, OrientedPoints):
        raise TypeError(f"expected dynhair.static.points.OrientedPoints, got {type(points).__name__} "
                        "(build one with OrientedPoints(points, tangents, confidence))")
    if len(points) and not (np.isfinite(points.points).all() and np.isfinite(points.tangents).all()):
        raise ValueError("oriented points contain NaN or inf positions/tangents; drop them first")


def smooth_oriented_points(points: OrientedPoints, params: IsocurveParams = IsocurveParams(),
                           chunk: int = 200_000, max_neighbours: int = 24) -> tuple[OrientedPoints, np.ndarray]:
    """Mean-shift smoothing of oriented points across their lines; outliers removed.

    Parameters
    ----------
    points : OrientedPoints
        Undirected hair points, world metres.
    params : IsocurveParams
        ``radius_m``, ``angle_deg``, ``smooth_iterations``, ``min_support`` are used.
    chunk : int
        Points queried at once (memory: ``chunk · max_neighbours · 40`` bytes).
    max_neighbours : int
        Nearest neighbours considered per point (24).

    Returns
    -------
    smoothed : OrientedPoints
        The kept points, moved across their lines; tangents = sign-aligned mean of the
        compatible neighbours; confidence unchanged.
    support : (P',) float32
        Number of compatible neighbours of each kept point in the last pass.

    References
    ----------
    Nam et al. 2019, *Strand-accurate multi-view hair capture*, §5 (strand linking by
    mean-shift of line points); Xu et al. 2014, §3 (hair segments grown from the point cloud).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> x = np.linspace(0, 0.05, 500)
    >>> p = np.stack([x, rng.normal(0, 5e-4, 500), np.zeros(500)], 1)
    >>> t = np.tile([1.0, 0, 0], (500, 1)) * rng.choice([-1, 1], (500, 1))
    >>> s, support = smooth_oriented_points(OrientedPoints(p, t, np.ones(500)))
    >>> bool(np.abs(s.points[:, 1]).std() < 0.5 * p[:, 1].std()), bool(support.min() >= 4)
    (True, True)
    """
    _check_points(points)
    p = points.points.astype(np.float64)
    t = points.tangents.astype(np.float64)
    c = points.confidence.astype(np.float64)
    n = len(p)
    support = np.zeros(n, np.float32)
    if n == 0:
        return points, support
    cos_min = np.cos(np.deg2rad(params.angle_deg))
    inv2s2 = 1.0 / (2 * (0.5 * params.radius_m) ** 2)
    k = min(max_neighbours, n)
    for _ in range(max(params.smooth_iterations, 1)):
        tree = cKDTree(p)
        new_p, new_t = p.copy(), t.copy()
        for a in range(0, n, chunk):
            b = min(n, a + chunk)
            d, j = tree.query(p[a:b], k=k, distance_upper_bound=params.radius_m, workers=-1)
            d, j = d.reshape(b - a, k), j.reshape(b - a, k)
            valid = j < n
            jj = np.where(valid, j, 0)
            tj = t[jj]
            dot = np.einsum("nkc,nc->nk", tj, t[a:b])
            compat = valid & (np.abs(dot) >= cos_min)
            w = np.where(compat, c[jj] * np.exp(-np.where(valid, d, 0) ** 2 * inv2s2), 0.0)
            tm = np.einsum("nk,nkc->nc", w * np.sign(dot), tj)
            norm = np.linalg.norm(tm, axis=1, keepdims=True)
            tm = np.where(norm > 0, tm / np.maximum(norm, 1e-12), t[a:b])
            off = p[jj] - p[a:b, None]
            lat = off - np.einsum("nkc,nc->nk", off, tm)[..., None] * tm[:, None]
            sw = w.sum(1, keepdims=True)
            shift = np.einsum("nk,nkc->nc", w, lat) / np.maximum(sw, 1e-12)
            new_p[a:b] = p[a:b] + shift
            new_t[a:b] = tm
            support[a:b] = compat.sum(1)
        if params.smooth_iterations == 0:
            break
        p, t = new_p, new_t
    keep = support >= params.min_support
    out = OrientedPoints(p[keep], t[keep], c[keep], points.view[keep])
    return out, support[keep]


# ----------------------------------------------------------------------------- tracing kernel
@numba.njit(cache=True)
def _lower(keys, value):
    lo, hi = 0, len(keys)
    while lo < hi:
        mid = (lo + hi) >> 1
        if keys[mid] < value:
            lo = mid + 1
        else:
            hi = mid
    return lo


@numba.njit(cache=True)
def _cells_near(x, origin, cs, dims, skeys, order, buf):
    """Indices of the points in the 3×3×3 grid cells around ``x`` (cell side ``cs``, cells
    keyed in ``skeys`` sorted, points in ``order``), written to ``buf``; returns how many."""
    ix = int(np.floor((x[0] - origin[0]) / cs))
    iy = int(np.floor((x[1] - origin[1]) / cs))
    iz = int(np.floor((x[2] - origin[2]) / cs))
    n = 0
    for ax in range(ix - 1, ix + 2):
        if ax < 0 or ax >= dims[0]:
            continue
        for ay in range(iy - 1, iy + 2):
            if ay < 0 or ay >= dims[1]:
                continue
            for az in range(iz - 1, iz + 2):
                if az < 0 or az >= dims[2]:
                    continue
                key = (ax * dims[1] + ay) * dims[2] + az
                s = _lower(skeys, key)
                while s < len(skeys) and skeys[s] == key:
                    buf[n] = order[s]
                    n += 1
                    s += 1
    return n


@numba.njit(cache=True)
def _step(x, d, P, T, C, used, cid, origin, cs, dims, skeys, order, radius, cover, cos_compat,
          inv2s2, res, buf):
    """Weighted statistics of the compatible neighbours of ``x`` (direction ``d``).

    res[0:3] lateral mean offset numerator, res[3:6] signed tangent sum, res[6] weight sum,
    res[7] confidence-weighted sum, res[8] Gaussian sum, res[9] points within cover,
    res[10] of which claimed by another curve, res[11] weighted offset along ``d``.
    """
    for q in range(12):
        res[q] = 0.0
    r2max = radius * radius
    c2max = cover * cover
    for k in range(_cells_near(x, origin, cs, dims, skeys, order, buf)):
        j = buf[k]
        d0 = P[j, 0] - x[0]
        d1 = P[j, 1] - x[1]
        d2 = P[j, 2] - x[2]
        r2 = d0 * d0 + d1 * d1 + d2 * d2
        if r2 > r2max:
            continue
        dt = T[j, 0] * d[0] + T[j, 1] * d[1] + T[j, 2] * d[2]
        if abs(dt) < cos_compat:
            continue
        g = np.exp(-r2 * inv2s2)
        w = C[j] * g
        sg = 1.0 if dt >= 0 else -1.0
        along = d0 * d[0] + d1 * d[1] + d2 * d[2]
        res[0] += w * (d0 - along * d[0])
        res[1] += w * (d1 - along * d[1])
        res[2] += w * (d2 - along * d[2])
        res[3] += w * sg * T[j, 0]
        res[4] += w * sg * T[j, 1]
        res[5] += w * sg * T[j, 2]
        res[6] += w
        res[7] += w * C[j]
        res[8] += g
        res[11] += w * along
        if r2 <= c2max:
            res[9] += 1.0
            if used[j] >= 0 and used[j] != cid:
                res[10] += 1.0


@numba.njit(cache=True)
def _claim(x, d, P, T, used, cid, origin, cs, dims, skeys, order, cover, cos_compat, log, nlog,
           buf):
    c2max = cover * cover
    for k in range(_cells_near(x, origin, cs, dims, skeys, order, buf)):
        j = buf[k]
        if used[j] >= 0:
            continue
        d0 = P[j, 0] - x[0]
        d1 = P[j, 1] - x[1]
        d2 = P[j, 2] - x[2]
        if d0 * d0 + d1 * d1 + d2 * d2 > c2max:
            continue
        dt = T[j, 0] * d[0] + T[j, 1] * d[1] + T[j, 2] * d[2]
        if abs(dt) >= cos_compat:
            used[j] = cid
            log[nlog[0]] = j
            nlog[0] += 1


@numba.njit(cache=True)
def _trace_one(x0, d0, P, T, C, used, cid, origin, cs, dims, skeys, order, fp, out, conf, log,
               nlog, buf):
    """Trace from x0 along d0; fills out[0..n) (out[0] = x0) and conf; returns n."""
    radius, cover, step, cos_compat, cos_turn, max_shift, min_weight, max_claimed, inv2s2 = (
        fp[0], fp[1], fp[2], fp[3], fp[4], fp[5], fp[6], fp[7], fp[8])
    max_steps = out.shape[0] - 1
    res = np.zeros(12)
    x = x0.copy()
    d = d0.copy()
    out[0] = x0
    n = 1
    xn = np.zeros(3)
    for _ in range(max_steps):
        for q in range(3):
            xn[q] = x[q] + step * d[q]
        _step(xn, d, P, T, C, used, cid, origin, cs, dims, skeys, order, radius, cover,
              cos_compat, inv2s2, res, buf)
        if res[6] < min_weight:
            break
        tn = res[3:6] / max(np.sqrt(res[3] ** 2 + res[4] ** 2 + res[5] ** 2), 1e-12)
        if tn[0] * d[0] + tn[1] * d[1] + tn[2] * d[2] < cos_turn:
            break                                   # sharp turn: cut
        sh = res[0:3] / res[6]
        if np.sqrt(sh[0] ** 2 + sh[1] ** 2 + sh[2] ** 2) > max_shift:
            break                                   # the cloud jumps sideways: cut
        if res[9] > 0 and res[10] > max_claimed * res[9]:
            break                                   # runs into another isocurve
        if res[11] < -fp[9] * radius * res[6]:
            break                                   # the cloud ends behind this step
        for q in range(3):
            x[q] = xn[q] + sh[q]
            d[q] = tn[q]
        out[n] = x
        conf[n] = (res[7] / res[6]) * (1.0 - np.exp(-res[8] / 3.0))
        n += 1
        _claim(x, d, P, T, used, cid, origin, cs, dims, skeys, order, cover, cos_compat, log, nlog,
               buf)
    return n


@numba.njit(cache=True)
def _trace_all(P, T, C, seeds, origin, cs, dims, skeys, order, fp, max_steps, min_vertices):
    n = P.shape[0]
    used = np.full(n, -1, np.int64)
    cap = max(1024, n)
    pts = np.zeros((cap, 3))
    cfs = np.zeros(cap)
    offs = np.zeros(n + 1, np.int64)
    fwd = np.zeros((max_steps + 1, 3))
    bwd = np.zeros((max_steps + 1, 3))
    cf = np.zeros(max_steps + 1)
    cb = np.zeros(max_steps + 1)
    res = np.zeros(12)
    log = np.zeros(n, np.int64)
    nlog = np.zeros(1, np.int64)
    buf = np.zeros(n, np.int64)         # the points of a grid neighbourhood (_cells_near)
    nc = 0
    npts = 0
    for s in seeds:
        if used[s] != -1:
            continue
        cid = nc
        x0 = P[s].astype(np.float64)
        d0 = T[s].astype(np.float64)
        _step(x0, d0, P, T, C, used, cid, origin, cs, dims, skeys, order, fp[0], fp[1], fp[3],
              fp[8], res, buf)
        c0 = (res[7] / res[6]) * (1.0 - np.exp(-res[8] / 3.0)) if res[6] > 0 else 0.0
        nlog[0] = 0
        _claim(x0, d0, P, T, used, cid, origin, cs, dims, skeys, order, fp[1], fp[3], log, nlog,
               buf)
        used[s] = cid
        nf = _trace_one(x0, d0, P, T, C, used, cid, origin, cs, dims, skeys, order, fp, fwd, cf,
                        log, nlog, buf)
        nb = _trace_one(x0, -d0, P, T, C, used, cid, origin, cs, dims, skeys, order, fp, bwd, cb,
                        log, nlog, buf)
        total = nf + nb - 1
        if total < min_vertices:
            # too short: release what it claimed so other curves may use it; the seed stays
            # used (it seeds nothing again)
            for q in range(nlog[0]):
                used[log[q]] = -1
            used[s] = -2
            continue
        if npts + total > cap:
            new_cap = max(2 * cap, npts + total)
            p2 = np.zeros((new_cap, 3))
            c2 = np.zeros(new_cap)
            p2[:npts] = pts[:npts]
            c2[:npts] = cfs[:npts]
            pts, cfs, cap = p2, c2, new_cap
        for i in range(nb - 1, 0, -1):
            pts[npts] = bwd[i]
            cfs[npts] = cb[i]
            npts += 1
        cf[0] = c0
        for i in range(nf):
            pts[npts] = fwd[i]
            cfs[npts] = cf[i]
            npts += 1
        nc += 1
        offs[nc] = npts
    return pts[:npts], cfs[:npts], offs[:nc + 1]


def _smooth_along(points, offsets, passes):
    """[1, 2, 1]/4 along each polyline, ends fixed."""
    p = points.astype(np.float64)
    n = len(p)
    if n < 3 or passes == 0:
        return points
    end = np.zeros(n, bool)
    end[offsets[:-1]] = True
    end[offsets[1:] - 1] = True
    inner = ~end
    for _ in range(passes):
        q = p.copy()
        q[1:-1] = 0.25 * p[:-2] + 0.5 * p[1:-1] + 0.25 * p[2:]
        p = np.where(inner[:, None], q, p)
    return p.astype(np.float32)


def trace_isocurves(points: OrientedPoints, params: IsocurveParams = IsocurveParams(),
                    smooth: bool = True) -> Isocurves:
    """Link oriented hair points into isocurves (smooth undirected 3D polylines).

    Parameters
    ----------
    points : OrientedPoints
        Undirected hair points, world metres (e.g. ``RUN/hair_points``).
    params : IsocurveParams
        Thresholds (see the module docstring).
    smooth : bool
        Run :func:`smooth_oriented_points` first (False: the points are already smoothed).

    Returns
    -------
    Isocurves
        Vertices every ``params.step_m`` (the lateral pull makes spacings vary by a few
        per cent), confidence per vertex = the supporting points' mean confidence times
        ``1 - exp(-support / 3)`` (support: summed Gaussian weights).

    References
    ----------
    Nam et al. 2019 (LPMVS) §5; Luo et al. 2013a (hair segments and ribbons); Xu et al. 2014 §3.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> s = np.linspace(0, 0.04, 400)
    >>> p = np.stack([s, np.zeros(400), np.zeros(400)], 1) + rng.normal(0, 3e-4, (400, 3))
    >>> t = np.tile([1.0, 0, 0], (400, 1)) * rng.choice([-1, 1], (400, 1))
    >>> curves = trace_isocurves(OrientedPoints(p, t, np.ones(400)))
    >>> curves.num_curves, bool(curves.lengths()[0] > 0.035)
    (1, True)
    """
    _check_points(points)
    if smooth:
        points, support = smooth_oriented_points(points, params)
    else:
        support = np.ones(len(points), np.float32)
    if len(points) == 0:
        return Isocurves(np.zeros((0, 3)), np.zeros(1, np.int64), np.zeros(0))
    P = points.points.astype(np.float64)
    T = points.tangents.astype(np.float64)
    C = np.clip(points.confidence.astype(np.float64), 1e-3, None)
    cs = float(params.radius_m)
    origin = P.min(0) - cs
    cells = np.floor((P - origin) / cs).astype(np.int64)
    dims = cells.max(0) + 2
    if float(np.prod(dims.astype(np.float64))) > 2 ** 62:
        raise ValueError(f"point cloud spans {P.max(0) - P.min(0)} m: too large for "
                         f"{cs} m cells; are the points in metres?")
    keys = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
    order = np.argsort(keys, kind="stable")
    skeys = keys[order]
    seeds = np.lexsort((-points.confidence, -support)).astype(np.int64)
    fp = np.array([params.radius_m, params.cover_m, params.step_m,
                   np.cos(np.deg2rad(params.angle_deg)), np.cos(np.deg2rad(params.max_turn_deg)),
                   params.max_shift_m, params.min_weight, params.max_claimed,
                   1.0 / (2 * (0.5 * params.radius_m) ** 2), params.max_behind])
    min_vertices = max(2, int(np.ceil(params.min_length_m / params.step_m)) + 1)
    pts, cfs, offs = _trace_all(P, T, C, seeds, origin, cs, dims.astype(np.int64), skeys,
                                order.astype(np.int64), fp, int(params.max_steps), min_vertices)
    pts = _smooth_along(pts, offs, params.smooth_passes)
    return Isocurves(pts, offs, np.clip(cfs, 0, 1))
