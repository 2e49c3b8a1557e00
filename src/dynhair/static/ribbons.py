"""Ribbons (§3): nearby, parallel isocurves grouped into wisps, and the ``ribbons.npz`` format.

Luo et al. 2013a group hair segments into *ribbons* by spatial similarity in local regions;
Xu et al. 2014 keep the ribbons whose direction of growth is settled as *directed hair
ribbons*. Here:

- :func:`curve_contacts` finds pairs of isocurves that run side by side (vertices within
  ``side_radius_m`` with tangents within ``angle_deg``) or end to end (an end within
  ``end_radius_m`` of another's end, tangents within ``angle_deg`` and the gap along them),
  with whether their stored orders agree.
- :func:`group_ribbons` unites side-by-side pairs that overlap over at least
  ``min_overlap`` of the shorter curve, strongest first, with a union–find that keeps each
  curve's sign relative to its ribbon and caps a ribbon at ``max_curves`` isocurves (so a
  ribbon stays a local wisp and one wrong contact cannot tie half the hair together).

On disk, one file per frame (``RUN/ribbons/f<frame>/ribbons.npz``, plain ``numpy.savez``, no
pickles), written by :func:`write_ribbons` and read by :func:`read_ribbons`:

============== ========= ==========================================================
array          dtype     meaning
============== ========= ==========================================================
``points``     float32   (P, 3) isocurve vertices, world metres
``offsets``    int64     (C + 1,) isocurve c is ``points[offsets[c]:offsets[c+1]]``,
                         ordered root → tip
``ribbon``     int32     (C,) ribbon id of every isocurve
``confidence`` float32   (P,) support of every vertex, in [0, 1]
============== ========= ==========================================================
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np
from scipy.spatial import cKDTree

from .isocurves import Isocurves

__all__ = ["Contacts", "RibbonParams", "Ribbons", "curve_contacts", "curve_tangents",
           "group_ribbons", "read_ribbons", "write_ribbons"]


@dataclass(frozen=True)
class RibbonParams:
    """Thresholds of the grouping and of the contact graph.

    Attributes
    ----------
    side_radius_m : two vertices of different curves this close are side by side (3 mm).
    end_radius_m : two curve ends this close touch end to end (6 mm).
    angle_deg : largest angle between tangents of touching curves (20°).
    min_overlap : share of the shorter curve's vertices that must lie side by side with the
        other for the two to join one ribbon (0.4).
    max_curves : most isocurves in one ribbon (24).
    max_neighbours : vertex neighbours looked at per vertex (12).
    """

    side_radius_m: float = 0.003
    end_radius_m: float = 0.006
    angle_deg: float = 20.0
    min_overlap: float = 0.4
    max_curves: int = 24
    max_neighbours: int = 12

    def __post_init__(self):
        if not (self.side_radius_m > 0 and self.end_radius_m > 0 and 0 < self.angle_deg < 90
                and 0 < self.min_overlap <= 1 and self.max_curves >= 1 and self.max_neighbours >= 1):
            raise ValueError("invalid ribbon parameters: need radii > 0 m, angle_deg in (0, 90), "
                             "min_overlap in (0, 1], max_curves >= 1, max_neighbours >= 1")


@dataclass(frozen=True)
class Ribbons:
    """Directed ribbons of one frame (the ``ribbons.npz`` arrays, see the module docstring)."""

    points: np.ndarray
    offsets: np.ndarray
    ribbon: np.ndarray
    confidence: np.ndarray

    def __post_init__(self):
        p = np.ascontiguousarray(self.points, np.float32).reshape(-1, 3)
        o = np.ascontiguousarray(self.offsets, np.int64).reshape(-1)
        r = np.ascontiguousarray(self.ribbon, np.int32).reshape(-1)
        c = np.ascontiguousarray(self.confidence, np.float32).reshape(-1)
        problems = []
        if len(o) == 0 or o[0] != 0 or o[-1] != len(p) or np.any(np.diff(o) < 0):
            problems.append(f"offsets must rise from 0 to len(points) = {len(p)}")
        if len(r) != max(len(o) - 1, 0):
            problems.append(f"ribbon has {len(r)} ids for {len(o) - 1} isocurves")
        if len(c) != len(p):
            problems.append(f"confidence has {len(c)} values for {len(p)} points")
        if problems:
            raise ValueError("Ribbons: " + "; ".join(problems))
        object.__setattr__(self, "points", p)
        object.__setattr__(self, "offsets", o)
        object.__setattr__(self, "ribbon", r)
        object.__setattr__(self, "confidence", c)

    @property
    def num_curves(self) -> int:
        return len(self.offsets) - 1

    @property
    def num_ribbons(self) -> int:
        return int(len(np.unique(self.ribbon)))

    def curve_of_point(self) -> np.ndarray:
        """(P,) int64 isocurve index of every point."""
        return np.repeat(np.arange(self.num_curves), np.diff(self.offsets))

    @classmethod
    def empty(cls) -> Ribbons:
        return cls(np.zeros((0, 3)), np.zeros(1, np.int64), np.zeros(0), np.zeros(0))


def write_ribbons(path, ribbons: Ribbons) -> Path:
    """Write :class:`Ribbons` to ``path`` (``.npz``; the format in the module docstring).

    Examples
    --------
    >>> import tempfile, os
    >>> r = Ribbons(np.zeros((3, 3)), [0, 3], [0], np.ones(3))
    >>> f = write_ribbons(os.path.join(tempfile.mkdtemp(), "ribbons.npz"), r)
    >>> read_ribbons(f).offsets.tolist()
    [0, 3]
    """
    path = Path(path)
    np.savez_compressed(path, points=ribbons.points, offsets=ribbons.offsets,
                        ribbon=ribbons.ribbon, confidence=ribbons.confidence)
    return path


def read_ribbons(path) -> Ribbons:
    """Read a ``ribbons.npz`` written by :func:`write_ribbons` (checked on load)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no ribbons file (run `dynhair run` with the ribbons stage)")
    with np.load(path, allow_pickle=False) as z:
        missing = [k for k in ("points", "offsets", "ribbon", "confidence") if k not in z]
        if missing:
            raise ValueError(f"{path}: not a ribbons file, missing arrays {missing} "
                             "(write it with dynhair.static.ribbons.write_ribbons)")
        try:
            return Ribbons(z["points"], z["offsets"], z["ribbon"], z["confidence"])
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None


@dataclass(frozen=True)
class Contacts:
    """Pairs of touching isocurves (``a < b``), one row per pair.

    Attributes
    ----------
    a, b : (E,) int64 curve indices.
    agree : (E,) int8, +1 where the two stored orders run the same way, -1 where opposite.
    weight : (E,) float64, how much they touch: vertices side by side (each end-to-end
        touch counts as ``end_weight``).
    overlap : (E,) float64, vertices side by side over the shorter curve's vertex count.
    """

    a: np.ndarray
    b: np.ndarray
    agree: np.ndarray
    weight: np.ndarray
    overlap: np.ndarray


def _curve_index(offsets):
    return np.repeat(np.arange(len(offsets) - 1), np.diff(offsets))


def curve_tangents(points, offsets) -> np.ndarray:
    """Unit tangents along each polyline's stored order (central differences; (P, 3))."""
    p = np.asarray(points, np.float64)
    n = len(p)
    if n == 0:
        return np.zeros((0, 3))
    o = np.asarray(offsets, np.int64)
    idx = np.arange(n)
    start = np.zeros(n, bool)
    end = np.zeros(n, bool)
    ne = o[1:] > o[:-1]
    start[o[:-1][ne]] = True
    end[o[1:][ne] - 1] = True
    d = p[np.where(end, idx, idx + 1).clip(max=n - 1)] - p[np.where(start, idx, idx - 1).clip(min=0)]
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    return np.divide(d, norm, out=np.zeros_like(d), where=norm > 0)


def curve_contacts(points, offsets, params: RibbonParams = RibbonParams(), *,
                   ends: bool = True, end_weight: float = 5.0) -> Contacts:
    """Isocurves that touch side by side or end to end, and whether their orders agree.

    Parameters
    ----------
    points : (P, 3) float
        Isocurve vertices, metres.
    offsets : (C + 1,) int
        CSR offsets of the isocurves.
    params : RibbonParams
        ``side_radius_m``, ``end_radius_m``, ``angle_deg``, ``max_neighbours``.
    ends : bool
        Also find end-to-end touches.
    end_weight : float
        Weight of one end-to-end touch, in side-by-side vertices.

    Returns
    -------
    Contacts

    Examples
    --------
    >>> x = np.linspace(0, 0.02, 21)
    >>> a = np.stack([x, 0 * x, 0 * x], 1)
    >>> pts = np.concatenate([a, (a + [0, 0.001, 0])[::-1], a + [0.025, 0, 0]])
    >>> c = curve_contacts(pts, [0, 21, 42, 63])
    >>> list(zip(c.a.tolist(), c.b.tolist(), c.agree.tolist()))
    [(0, 1, -1), (0, 2, 1), (1, 2, -1)]
    """
    p = np.asarray(points, np.float64).reshape(-1, 3)
    o = np.asarray(offsets, np.int64).reshape(-1)
    n_curves = len(o) - 1
    empty = Contacts(*(np.zeros(0, np.int64),) * 2, np.zeros(0, np.int8), np.zeros(0), np.zeros(0))
    if n_curves < 2 or len(p) == 0:
        return empty
    cos_min = np.cos(np.deg2rad(params.angle_deg))
    cid = _curve_index(o)
    t = curve_tangents(p, o)
    tree = cKDTree(p)
    k = min(params.max_neighbours + 1, len(p))
    _, j = tree.query(p, k=k, distance_upper_bound=params.side_radius_m, workers=-1)
    j = j.reshape(len(p), k)
    rows = np.repeat(np.arange(len(p)), k)
    cols = j.reshape(-1)
    ok = cols < len(p)
    rows, cols = rows[ok], cols[ok]
    ok = cid[rows] != cid[cols]
    rows, cols = rows[ok], cols[ok]
    dot = np.einsum("ij,ij->i", t[rows], t[cols])
    ok = np.abs(dot) >= cos_min
    rows, cols, dot = rows[ok], cols[ok], dot[ok]
    # one vote per vertex and other curve (its nearest compatible vertex there)
    ca, cb = cid[rows], cid[cols]
    key = rows * n_curves + cb
    _, first = np.unique(key, return_index=True)
    ca, cb, sgn = ca[first], cb[first], np.sign(dot[first])
    lo, hi = np.minimum(ca, cb), np.maximum(ca, cb)
    pair = lo * n_curves + hi
    uniq, inv = np.unique(pair, return_inverse=True)
    votes = np.bincount(inv, minlength=len(uniq)).astype(np.float64)
    agree_sum = np.bincount(inv, weights=sgn, minlength=len(uniq))
    # side by side counts the votes of both curves: overlap over the shorter one's vertices
    lengths = np.diff(o)
    a_s, b_s = uniq // n_curves, uniq % n_curves
    overlap = 0.5 * votes / np.minimum(lengths[a_s], lengths[b_s])
    weight = 0.5 * votes
    parts_a, parts_b, parts_s, parts_w, parts_o = [a_s], [b_s], [agree_sum], [weight], [overlap]
    if ends:
        nonempty = np.flatnonzero(lengths >= 2)
        e_idx = np.concatenate([o[:-1][nonempty], o[1:][nonempty] - 1])
        e_cur = np.concatenate([nonempty, nonempty])
        e_out = np.concatenate([-t[o[:-1][nonempty]], t[o[1:][nonempty] - 1]])   # outward
        etree = cKDTree(p[e_idx])
        pairs = etree.query_pairs(params.end_radius_m, output_type="ndarray")
        if len(pairs):
            u, v = pairs[:, 0], pairs[:, 1]
            ok = e_cur[u] != e_cur[v]
            u, v = u[ok], v[ok]
            # facing each other: outward tangents opposite, and the gap along them
            face = np.einsum("ij,ij->i", e_out[u], e_out[v]) <= -cos_min
            gap = p[e_idx[v]] - p[e_idx[u]]
            gl = np.linalg.norm(gap, axis=1)
            along = np.einsum("ij,ij->i", gap, e_out[u]) >= cos_min * gl - 1e-4
            ok = face & along
            u, v = u[ok], v[ok]
            dot = np.einsum("ij,ij->i", t[e_idx[u]], t[e_idx[v]])
            ca, cb = e_cur[u], e_cur[v]
            parts_a.append(np.minimum(ca, cb))
            parts_b.append(np.maximum(ca, cb))
            parts_s.append(end_weight * np.sign(dot))
            parts_w.append(np.full(len(u), end_weight))
            parts_o.append(np.zeros(len(u)))
    a = np.concatenate(parts_a)
    b = np.concatenate(parts_b)
    pair = a * n_curves + b
    uniq, inv = np.unique(pair, return_inverse=True)
    s = np.bincount(inv, weights=np.concatenate(parts_s), minlength=len(uniq))
    ov = np.bincount(inv, weights=np.concatenate(parts_o), minlength=len(uniq))
    agree = np.where(s >= 0, 1, -1).astype(np.int8)
    return Contacts(uniq // n_curves, uniq % n_curves, agree, np.abs(s), ov)


@numba.njit(cache=True)
def _find(parent, parity, x):
    """Root of x and x's parity relative to it (path compression)."""
    p = 0
    r = x
    while parent[r] != r:
        p ^= parity[r]
        r = parent[r]
    # compress
    q = x
    pq = p
    while parent[q] != q:
        nxt = parent[q]
        nparity = pq ^ parity[q]
        parent[q] = r
        parity[q] = pq
        pq = nparity
        q = nxt
    return r, p


@numba.njit(cache=True)
def _union(n, a, b, rel, max_size):
    parent = np.arange(n)
    parity = np.zeros(n, np.int64)
    size = np.ones(n, np.int64)
    for e in range(len(a)):
        ra, pa = _find(parent, parity, a[e])
        rb, pb = _find(parent, parity, b[e])
        if ra == rb or size[ra] + size[rb] > max_size:
            continue
        if size[ra] < size[rb]:
            ra, rb = rb, ra
            pa, pb = pb, pa
        parent[rb] = ra
        parity[rb] = pa ^ pb ^ rel[e]
        size[ra] += size[rb]
    root = np.empty(n, np.int64)
    sign = np.empty(n, np.int64)
    for x in range(n):
        r, p = _find(parent, parity, x)
        root[x] = r
        sign[x] = p
    return root, sign


def group_ribbons(curves: Isocurves, params: RibbonParams = RibbonParams(),
                  contacts: Contacts | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Group isocurves into ribbons (wisps) of nearby, parallel curves.

    Parameters
    ----------
    curves : Isocurves
        Undirected isocurves of one frame.
    params : RibbonParams
        ``min_overlap`` and ``max_curves`` decide the grouping.
    contacts : Contacts, optional
        :func:`curve_contacts` of these curves (computed when not given).

    Returns
    -------
    ribbon : (C,) int32
        Ribbon id of every isocurve, ``0 .. R-1`` in order of first appearance.
    sign : (C,) int8
        +1 where the curve's stored order runs along its ribbon's reference direction, -1
        where against it (so ``sign`` says which curves to reverse to orient a ribbon).

    References
    ----------
    Luo et al. 2013a, *Structure-aware hair capture* (ribbons from hair segments); Xu et al.
    2014 §3.

    Examples
    --------
    >>> x = np.linspace(0, 0.02, 21)
    >>> a = np.stack([x, 0 * x, 0 * x], 1)
    >>> pts = np.concatenate([a, (a + [0, 0.001, 0])[::-1], a + [0, 0.05, 0]])
    >>> c = Isocurves(pts, [0, 21, 42, 63], np.ones(63))
    >>> ribbon, sign = group_ribbons(c)
    >>> ribbon.tolist(), int(sign[0] * sign[1])
    ([0, 0, 1], -1)
    """
    n = curves.num_curves
    if n == 0:
        return np.zeros(0, np.int32), np.zeros(0, np.int8)
    if contacts is None:
        contacts = curve_contacts(curves.points, curves.offsets, params, ends=False)
    side = contacts.overlap >= params.min_overlap
    a, b = contacts.a[side], contacts.b[side]
    rel = (contacts.agree[side] < 0).astype(np.int64)
    order = np.argsort(-contacts.overlap[side], kind="stable")
    root, parity = _union(n, a[order].astype(np.int64), b[order].astype(np.int64), rel[order],
                          int(params.max_curves))
    _, first, ribbon = np.unique(root, return_index=True, return_inverse=True)
    # ids in order of first appearance
    rank = np.argsort(np.argsort(first))
    ribbon = rank[ribbon].astype(np.int32)
    sign = np.where(parity == 0, 1, -1).astype(np.int8)
    return ribbon, sign
