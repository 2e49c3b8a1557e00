"""Direction of growth (§3): every ribbon's root → tip sense, settled jointly by a minimum cut.

Isocurves and ribbons are undirected; §5 needs them directed. As in Luo et al. 2013a (whose
ribbon connection graph Xu et al. 2014 keep, §3), the choice is a two-label problem over the
graph of ribbons that touch end to end or side by side:

- a ribbon's *frame* is its reference direction (:func:`dynhair.static.ribbons.group_ribbons`
  orients its curves consistently in it); its label says whether the frame is kept (0) or
  flipped (1);
- **unary terms** (metres of hair): along a curve in its frame, the rate at which it moves
  away from the scalp roots (``scalp_weight``), away from the head mesh (``head_weight``) and
  downwards (``gravity_weight``), each rate in [-1, 1], summed over the ribbon's curves
  weighted by their length ``L``: the evidence ``s``; keeping costs ``max(0, -s)``,
  flipping ``max(0, s)``;
- **pairwise terms**: touching ribbons should agree; a contact of weight ``w`` (touching
  length, metres; see :func:`dynhair.static.ribbons.curve_contacts`) costs
  ``pair_weight · w`` when the two disagree.

A contact can ask two ribbons to agree with their frames kept or with one flipped; the
second kind is not submodular as it stands. Frames are therefore first re-chosen along a
maximum spanning forest of the contact graph so that every forest edge asks for equal labels
(a change of variables, no decision); the remaining edges that still ask for different labels
(frustrated cycles) are left out of the cut and reported, with their cost, in the energy.
The cut itself is exact (``scipy.sparse.csgraph.maximum_flow`` on integer capacities of
``1 / capacity_unit_m`` per metre; PyMaxflow is GPL).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

from .isocurves import IsocurveParams, Isocurves, trace_isocurves
from .points import OrientedPoints
from .ribbons import Contacts, RibbonParams, Ribbons, curve_contacts, group_ribbons

__all__ = ["DirectionParams", "DirectionResult", "RibbonsConfig", "build_ribbons",
           "curve_growth_rates", "directed", "orient_ribbons", "reverse_curves",
           "solve_directions"]


@dataclass(frozen=True)
class DirectionParams:
    """Weights of the direction-of-growth energy.

    Attributes
    ----------
    scalp_weight : weight of "moves away from the scalp roots" (1).
    head_weight : weight of "moves away from the head mesh" (0.5).
    gravity_weight : weight of "points down" (0.2; weak, hair can be lifted).
    up : world up vector (synthetic and Blender captures: +z).
    pair_weight : cost per metre of touching hair whose directions disagree (4).
    capacity_unit_m : energy resolution of the integer max-flow capacities, metres (1e-5).
    """

    scalp_weight: float = 1.0
    head_weight: float = 0.5
    gravity_weight: float = 0.2
    up: tuple = (0.0, 0.0, 1.0)
    pair_weight: float = 4.0
    capacity_unit_m: float = 1e-5

    def __post_init__(self):
        if min(self.scalp_weight, self.head_weight, self.gravity_weight, self.pair_weight) < 0 \
                or not self.capacity_unit_m > 0 or len(self.up) != 3 or not np.any(self.up):
            raise ValueError("invalid direction parameters: weights must be >= 0, "
                             "capacity_unit_m > 0 and up a non-zero 3-vector")


@dataclass(frozen=True)
class DirectionResult:
    """What :func:`orient_ribbons` decided.

    Attributes
    ----------
    curve_sign : (C,) int8, +1 keep the curve's stored order as root → tip, -1 reverse it.
    ribbon_flip : (R,) bool, the cut's label of every ribbon (in the re-chosen frames).
    evidence : (R,) float, the unary evidence ``s`` of each ribbon's re-chosen frame, metres.
    energy : float, total energy of the cut's labelling, metres (all terms, frustrated
        contacts included).
    unary_energy : float, energy of the unary-only labelling (each ribbon alone).
    flipped : int, ribbons whose label differs from the unary-only choice.
    contacts : int, ribbon pairs that touch; frustrated : int, of which left out of the cut.
    """

    curve_sign: np.ndarray
    ribbon_flip: np.ndarray
    evidence: np.ndarray
    energy: float
    unary_energy: float
    flipped: int
    contacts: int
    frustrated: int

    def summary(self) -> dict:
        return {"energy_m": float(self.energy), "unary_energy_m": float(self.unary_energy),
                "flipped": int(self.flipped), "ribbons": int(len(self.ribbon_flip)),
                "contacts": int(self.contacts), "frustrated": int(self.frustrated)}


def curve_growth_rates(points, offsets, roots=None, head_vertices=None,
                       params: DirectionParams = DirectionParams()) -> tuple[np.ndarray, np.ndarray]:
    """How much each curve, in its stored order, grows like hair: the unary evidence.

    Parameters
    ----------
    points : (P, 3) float
        Curve vertices, world metres.
    offsets : (C + 1,) int
        CSR offsets.
    roots : (M, 3) float, optional
        Scalp root positions at this frame, world metres.
    head_vertices : (V, 3) float, optional
        Head mesh vertices at this frame, world metres.
    params : DirectionParams

    Returns
    -------
    rate : (C,) float
        Weighted sum of the rates (each in [-1, 1]) of moving away from the roots, from
        the head and down, first → last vertex; positive: the stored order looks root → tip.
    length : (C,) float
        Arc length of each curve, metres.

    Examples
    --------
    >>> z = np.linspace(0, -0.05, 11)
    >>> pts = np.stack([np.full(11, 0.1), np.zeros(11), z], 1)
    >>> rate, length = curve_growth_rates(pts, [0, 11], roots=[[0.1, 0, 0.01]])
    >>> bool(rate[0] > 1), round(float(length[0]), 3)
    (True, 0.05)
    """
    p = np.asarray(points, np.float64).reshape(-1, 3)
    o = np.asarray(offsets, np.int64)
    c = len(o) - 1
    if c == 0:
        return np.zeros(0), np.zeros(0)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1) if len(p) > 1 else np.zeros(0)
    csum = np.concatenate([[0.0], np.cumsum(seg)])
    first, last = o[:-1], np.maximum(o[1:] - 1, o[:-1])
    length = csum[last] - csum[first]
    safe = np.maximum(length, 1e-9)
    rate = np.zeros(c)
    for weight, ref in ((params.scalp_weight, roots), (params.head_weight, head_vertices)):
        if weight > 0 and ref is not None and len(ref):
            tree = cKDTree(np.asarray(ref, np.float64).reshape(-1, 3))
            d_first, _ = tree.query(p[first], workers=-1)
            d_last, _ = tree.query(p[last], workers=-1)
            rate += weight * np.clip((d_last - d_first) / safe, -1, 1)
    up = np.asarray(params.up, np.float64)
    up /= np.linalg.norm(up)
    rate += params.gravity_weight * np.clip(-((p[last] - p[first]) @ up) / safe, -1, 1)
    return np.where(length > 0, rate, 0.0), length


def _ribbon_pairs(ribbon, sign, contacts: Contacts, curve_weight_m):
    """Aggregate curve contacts into ribbon pairs: (a, b, signed weight: + agree in frames)."""
    ra, rb = ribbon[contacts.a], ribbon[contacts.b]
    rel = contacts.agree.astype(np.float64) * sign[contacts.a] * sign[contacts.b]
    keep = ra != rb
    ra, rb, w = ra[keep], rb[keep], (rel * contacts.weight * curve_weight_m)[keep]
    lo, hi = np.minimum(ra, rb), np.maximum(ra, rb)
    n = int(ribbon.max()) + 1 if len(ribbon) else 0
    uniq, inv = np.unique(lo.astype(np.int64) * n + hi, return_inverse=True)
    s = np.bincount(inv, weights=w, minlength=len(uniq))
    return uniq // max(n, 1), uniq % max(n, 1), s


def _spanning_frames(n, a, b, s):
    """Frame signs (n,) ±1 making the maximum-|s| spanning forest's edges all ask 'agree'."""
    f = np.ones(n, np.int64)
    if len(a) == 0:
        return f
    # maximum spanning forest = minimum spanning forest of (max + 1 - |s|)
    w = np.abs(s)
    g = sparse.coo_matrix((w.max() + 1.0 - w, (a, b)), shape=(n, n)).tocsr()
    tree = csgraph.minimum_spanning_tree(g).tocoo()
    sign_of = sparse.coo_matrix((np.where(s >= 0, 1.0, -1.0), (a, b)), shape=(n, n)).tocsr()
    rel = np.asarray(sign_of[tree.row, tree.col]).reshape(-1)
    # one traversal for the whole forest: a virtual root joined to one node per component
    _, comp = csgraph.connected_components(tree, directed=False)
    _, rep = np.unique(comp, return_index=True)
    rows = np.concatenate([tree.row, np.full(len(rep), n)])
    cols = np.concatenate([tree.col, rep])
    rels = np.concatenate([rel, np.ones(len(rep))])
    forest = sparse.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n + 1, n + 1)).tocsr()
    rel_of = sparse.coo_matrix((rels, (rows, cols)), shape=(n + 1, n + 1)).tocsr()
    rel_of = rel_of + rel_of.T
    order, pred = csgraph.breadth_first_order(forest, n, directed=False, return_predecessors=True)
    order = order[1:]
    edge_rel = np.asarray(rel_of[pred[order], order]).reshape(-1)
    full = np.ones(n + 1, np.int64)
    for v, u, r in zip(order.tolist(), pred[order].tolist(), edge_rel.tolist(), strict=True):
        full[v] = full[u] * (1 if r >= 0 else -1)          # parents come first in BFS order
    return full[:n]


def _min_cut(keep_cost, flip_cost, a, b, w, unit):
    """Exact two-label cut: label 1 (flip) for nodes on the sink side."""
    n = len(keep_cost)
    src, snk = n, n + 1
    cap = lambda x: np.round(np.asarray(x) / unit).astype(np.int64)  # noqa: E731
    rows = np.concatenate([np.full(n, src), np.arange(n), a, b])
    cols = np.concatenate([np.arange(n), np.full(n, snk), b, a])
    data = np.concatenate([cap(flip_cost), cap(keep_cost), cap(w), cap(w)])
    if data.max(initial=0) >= 2 ** 31 // max(n + 2, 1):
        data = np.round(data * ((2 ** 31 // max(n + 2, 1) - 1) / data.max())).astype(np.int64)
    ok = data > 0
    g = sparse.csr_matrix((data[ok].astype(np.int32), (rows[ok], cols[ok])), shape=(n + 2, n + 2))
    g.sum_duplicates()
    flow = csgraph.maximum_flow(g, src, snk).flow
    residual = (g.astype(np.int64) - flow.astype(np.int64)).tocsr()
    residual.data[residual.data < 0] = 0
    residual.eliminate_zeros()
    reached = csgraph.breadth_first_order(residual, src, directed=True, return_predecessors=False)
    flip = np.ones(n, bool)
    reached = reached[reached < n]
    flip[reached] = False
    return flip


def orient_ribbons(curves: Isocurves, ribbon, sign, contacts: Contacts, roots=None,
                   head_vertices=None, params: DirectionParams = DirectionParams(),
                   step_m: float = 0.001) -> DirectionResult:
    """Settle every ribbon's direction of growth jointly (two-label minimum cut).

    Parameters
    ----------
    curves : Isocurves
        The frame's isocurves.
    ribbon : (C,) int
        Ribbon id of each curve (:func:`dynhair.static.ribbons.group_ribbons`).
    sign : (C,) int
        Each curve's order relative to its ribbon's frame (±1).
    contacts : Contacts
        Touching curves (:func:`dynhair.static.ribbons.curve_contacts` with ``ends=True``).
    roots : (M, 3) float, optional
        Scalp roots at this frame, world metres.
    head_vertices : (V, 3) float, optional
        Head mesh vertices at this frame, world metres.
    params : DirectionParams
    step_m : float
        Vertex spacing of the curves: converts contact weights (vertices) to metres.

    Returns
    -------
    DirectionResult

    References
    ----------
    Xu et al. 2014 §3 (directed hair ribbons); Luo et al. 2013a §5 (ribbon connection graph
    solved by graph cut); Boykov & Kolmogorov 2004 (min cut / max flow).

    Examples
    --------
    Three ribbons in a row, end to end, hanging from a root; the middle one is stored tip → root:

    >>> from dynhair.static.ribbons import curve_contacts
    >>> z = np.linspace(0, -0.02, 21)
    >>> seg = lambda z0: np.stack([np.zeros(21), np.zeros(21), z + z0], 1)
    >>> pts = np.concatenate([seg(0), seg(-0.021)[::-1], seg(-0.042)])
    >>> c = Isocurves(pts, [0, 21, 42, 63], np.ones(63))
    >>> con = curve_contacts(c.points, c.offsets)
    >>> res = orient_ribbons(c, np.arange(3), np.ones(3), con, roots=[[0, 0, 0.01]])
    >>> res.curve_sign.tolist(), res.flipped
    ([1, -1, 1], 0)
    """
    ribbon = np.asarray(ribbon, np.int64)
    sign = np.asarray(sign, np.int64)
    n_curves = curves.num_curves
    if len(ribbon) != n_curves or len(sign) != n_curves:
        raise ValueError(f"ribbon and sign need one value per isocurve ({n_curves}), got "
                         f"{len(ribbon)} and {len(sign)}")
    if n_curves == 0:
        return DirectionResult(np.zeros(0, np.int8), np.zeros(0, bool), np.zeros(0), 0.0, 0.0,
                               0, 0, 0)
    n = int(ribbon.max()) + 1
    rate, length = curve_growth_rates(curves.points, curves.offsets, roots, head_vertices, params)
    a, b, s = _ribbon_pairs(ribbon, sign, contacts, step_m * params.pair_weight)
    frame = _spanning_frames(n, a, b, s)
    evidence = np.bincount(ribbon, weights=sign * rate * length, minlength=n) * frame
    flip, energy, unary_energy, flipped, frustrated = solve_directions(
        evidence, a, b, np.sign(s) * frame[a] * frame[b] * np.abs(s), params.capacity_unit_m)
    curve_sign = (sign * frame[ribbon] * np.where(flip[ribbon], -1, 1)).astype(np.int8)
    return DirectionResult(curve_sign, flip, evidence, energy, unary_energy, flipped,
                           int(len(a)), frustrated)


def solve_directions(evidence, a, b, weight, capacity_unit: float = 1e-5):
    """The two-label energy of the direction of growth, minimised by a minimum cut.

    Parameters
    ----------
    evidence : (R,) float
        Unary evidence per node: keeping its frame costs ``max(0, -evidence)``, flipping it
        ``max(0, evidence)``.
    a, b : (E,) int
        Node pairs that touch.
    weight : (E,) float
        Signed pairwise weights: ``w > 0`` costs ``w`` when the two labels differ, ``w < 0``
        costs ``|w|`` when they are equal (left out of the cut: not submodular; choose the
        frames so that these are rare, as :func:`orient_ribbons` does).
    capacity_unit : float
        Energy per integer unit of the max-flow capacities.

    Returns
    -------
    flip : (R,) bool
        Minimum-cut labels (True: flip).
    energy : float
        Energy of ``flip`` (every term).
    unary_energy : float
        Energy of the unary-only labels ``evidence < 0``.
    flipped : int
        Nodes whose label differs from the unary-only one.
    frustrated : int
        Pairs with ``w < 0``.

    Examples
    --------
    A weakly wrong node between two confident ones follows them; a strong one does not:

    >>> a, b, w = np.array([0, 1]), np.array([1, 2]), np.array([0.5, 0.5])
    >>> flip, energy, unary, flipped, _ = solve_directions([1, -0.1, 1], a, b, w)
    >>> flip.tolist(), round(energy, 3), round(unary, 3), flipped
    ([False, False, False], 0.1, 1.0, 1)
    >>> solve_directions([1, -5, 1], a, b, w)[0].tolist()
    [False, True, False]
    """
    evidence = np.asarray(evidence, np.float64).reshape(-1)
    a = np.asarray(a, np.int64).reshape(-1)
    b = np.asarray(b, np.int64).reshape(-1)
    weight = np.asarray(weight, np.float64).reshape(-1)
    if not (len(a) == len(b) == len(weight)):
        raise ValueError(f"a, b and weight need one value per pair, got {len(a)}, {len(b)}, "
                         f"{len(weight)}")
    n = len(evidence)
    if len(a) and (min(a.min(), b.min()) < 0 or max(a.max(), b.max()) >= n):
        raise ValueError(f"pair indices must lie in 0..{n - 1}")
    keep_cost, flip_cost = np.maximum(0, -evidence), np.maximum(0, evidence)
    same = weight > 0
    w = np.abs(weight)
    flip = (_min_cut(keep_cost, flip_cost, a[same], b[same], w[same], capacity_unit)
            if n else np.zeros(0, bool))

    def energy(lab):
        e = np.where(lab, flip_cost, keep_cost).sum()
        differ = lab[a] != lab[b]
        return float(e + np.sum(w[same & differ]) + np.sum(w[~same & ~differ]))

    unary = evidence < 0
    return flip, energy(flip), energy(unary), int(np.sum(flip != unary)), int(np.sum(~same))


def reverse_curves(points, offsets, reverse) -> np.ndarray:
    """Index array that reverses the chosen polylines of a CSR set in place of order.

    Parameters
    ----------
    points : (P, 3) array (only its length is used).
    offsets : (C + 1,) int.
    reverse : (C,) bool, curves to reverse.

    Returns
    -------
    (P,) int64 ``idx`` such that ``points[idx]`` has the chosen curves reversed.

    Examples
    --------
    >>> reverse_curves(np.zeros((5, 3)), [0, 2, 5], [False, True]).tolist()
    [0, 1, 4, 3, 2]
    """
    o = np.asarray(offsets, np.int64)
    n = len(points)
    cid = np.repeat(np.arange(len(o) - 1), np.diff(o))
    idx = np.arange(n)
    rev = np.asarray(reverse, bool)[cid]
    return np.where(rev, o[:-1][cid] + o[1:][cid] - 1 - idx, idx).astype(np.int64)


def directed(curves: Isocurves, ribbon, result: DirectionResult) -> Ribbons:
    """The isocurves reversed where the cut says, as :class:`Ribbons` (root → tip)."""
    idx = reverse_curves(curves.points, curves.offsets, result.curve_sign < 0)
    return Ribbons(curves.points[idx], curves.offsets, ribbon, curves.confidence[idx])


@dataclass(frozen=True)
class RibbonsConfig:
    """Everything of §3 after the points: linking, grouping, direction of growth.

    Attributes
    ----------
    isocurves : IsocurveParams.
    ribbons : RibbonParams.
    direction : DirectionParams.
    """

    isocurves: IsocurveParams = IsocurveParams()
    ribbons: RibbonParams = RibbonParams()
    direction: DirectionParams = DirectionParams()


def build_ribbons(points: OrientedPoints, roots=None, head_vertices=None,
                  config: RibbonsConfig = RibbonsConfig()) -> tuple[Ribbons, dict]:
    """Directed hair ribbons of one frame from its oriented points (§3 after the MVS).

    Parameters
    ----------
    points : OrientedPoints
        The frame's undirected hair points, world metres.
    roots : (M, 3) float, optional
        Scalp roots at this frame, world metres (head tracking applied).
    head_vertices : (V, 3) float, optional
        Head mesh vertices at this frame, world metres.
    config : RibbonsConfig

    Returns
    -------
    ribbons : Ribbons
        Isocurves ordered root → tip with their ribbon ids.
    info : dict
        ``points_in``, ``points_smoothed``, ``curves``, ``ribbons``, ``length_m`` and the
        cut's :meth:`DirectionResult.summary`.

    Examples
    --------
    >>> rng = np.random.default_rng(1)
    >>> z = np.linspace(0, -0.05, 600)
    >>> p = np.stack([np.zeros(600), np.zeros(600), z], 1) + rng.normal(0, 3e-4, (600, 3))
    >>> t = np.tile([0, 0, 1.0], (600, 1)) * rng.choice([-1, 1], (600, 1))
    >>> r, info = build_ribbons(OrientedPoints(p, t, np.ones(600)), roots=[[0, 0, 0.01]])
    >>> info["curves"], bool(r.points[r.offsets[1] - 1, 2] < r.points[0, 2])   # root on top
    (1, True)
    """
    curves = trace_isocurves(points, config.isocurves)
    contacts = curve_contacts(curves.points, curves.offsets, config.ribbons, ends=True)
    ribbon, sign = group_ribbons(curves, config.ribbons, contacts)
    result = orient_ribbons(curves, ribbon, sign, contacts, roots, head_vertices,
                            config.direction, step_m=config.isocurves.step_m)
    out = directed(curves, ribbon, result)
    info = {"points_in": int(len(points)), "curves": int(curves.num_curves),
            "ribbons": int(len(np.unique(ribbon))),
            "length_m": float(curves.lengths().sum()) if curves.num_curves else 0.0,
            **result.summary()}
    return out, info
