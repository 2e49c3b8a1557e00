"""A second growing pass (issue 29): strands through the ribbons that no field-grown strand reaches.

§5.2 grows one strand per root along the diffused direction field; where the ribbons are
sparse the field is smooth and many roots follow the same few paths, so whole ribbons are
passed by no strand. After the field-grown strands of a frame exist, this pass (after the
exterior stage of MonoHair, Wu et al. 2024: grow from segments, join the ends, connect to
the scalp) does:

1. **uncovered segments**: runs of ribbon points that no strand passes within
   ``cover_m`` / ``cover_deg`` (signed tangents), at least ``min_segment_m`` long;
2. **joining**: a segment's tip end is joined to another segment's root end when they are
   close and point the same way, with tests that loosen step by step
   (``join_steps``: (distance, angle) pairs; each step joins greedily, nearest first, with
   no cycles); the chains are the joined segments;
3. **to the scalp**: each chain (longest first) is traced backward along ``−V`` from its root
   end until it reaches the scalp (within ``scalp_m`` of the head), and forward along ``V``
   from its tip (the stops of :func:`~dynhair.spacetime.growing.grow_strands`);
4. **a root**: the nearest *free* root within ``connect_m`` of where it reached the scalp
   takes it: root → that point → the backward trace → the chain → the forward trace;
5. **orphans are dropped**: chains that do not reach the scalp, find no free root, cover
   less than ``min_chain_m`` of ribbon, or lie mostly on a strand this pass already made.

**The strand count is fixed** (strand i is the same hair in every frame), so a second-pass
strand takes the identity of a root whose field-grown strand is worth less: the ribbon it
alone covers (0 for one that did not grow or only repeats others) is less than
``exchange`` × the new chain's (:func:`free_roots` prices them). In a sequence the pass runs
on one reference frame (the middle one), and the other frames start from that strand moved
rigidly with the head (:func:`moved_strands`); §5.3's EM then carries it like the others.

Examples
--------
>>> from dynhair.spacetime.grid import VoxelGrid
>>> g = VoxelGrid(np.zeros(3), 0.003, (30, 12, 5))
>>> v = np.zeros(g.shape + (3,), np.float32); v[..., 0] = 1           # growth along +x
>>> head = np.zeros(g.shape, bool); head[:2] = True                   # the scalp at x <= 3 mm
>>> x = np.linspace(0.03, 0.06, 31)
>>> rib = np.stack([x, np.full_like(x, 0.02), np.full_like(x, 0.006)], 1)   # uncovered
>>> strands = np.zeros((2, 4, 3), np.float32); valid = np.array([1, 1])   # nothing grew
>>> roots = np.array([[0.004, 0.02, 0.006], [0.004, 0.0, 0.006]])
>>> out = regrow(rib, [0, 31], strands, valid, roots, g, v, np.zeros(g.shape, np.float32),
...              head, RegrowParams(max_points=40))
>>> out.ids.tolist(), int(out.valid[0]) > 15
([0], True)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from .grid import VoxelGrid
from .growing import trace_field

__all__ = ["RegrowParams", "Regrown", "covered_points", "free_roots", "join_segments",
           "load_regrown", "moved_strands", "preferred_with_regrown", "reference_frame",
           "regrow", "regrow_frame", "regrown_of", "save_regrown", "uncovered_segments",
           "with_regrown"]


@dataclass(frozen=True)
class RegrowParams:
    """Parameters of the second growing pass (module docstring; lengths in metres).

    Attributes
    ----------
    cover_m, cover_deg : a ribbon point is covered by a strand point this near, tangents
        this close (signed).
    min_segment_m : uncovered runs shorter than this are left alone.
    join_steps : ((distance, angle°), …), the joining tests, tightest first.
    scalp_m : a backward trace within this distance of the head has reached the scalp.
    connect_m : the free root must be at most this far from where it did.
    min_chain_m : chains covering less ribbon than this are orphans (dropped).
    exchange : a chain takes the root of a field-grown strand only if that strand alone
        covers less than ``exchange`` × the chain's ribbon length (:func:`free_roots`).
    step_m, d_bound_m, max_turn_deg : the traces' stepping and stops (as §5.2).
    max_points : K of the regrown strands (as the field-grown ones).
    """

    cover_m: float = 0.002
    cover_deg: float = 30.0
    min_segment_m: float = 0.006
    join_steps: tuple = ((0.003, 20.0), (0.006, 30.0), (0.010, 45.0))
    scalp_m: float = 0.004
    connect_m: float = 0.02
    min_chain_m: float = 0.015
    exchange: float = 0.5
    step_m: float = 0.003
    d_bound_m: float = 0.010
    max_turn_deg: float = 90.0
    max_points: int = 100


@dataclass
class Regrown:
    """What :func:`regrow` made.

    Attributes
    ----------
    ids : (R,) int64, the strands (roots) replaced.
    strands : (R, K, 3) float32, their new polylines (points past ``valid`` repeat the last).
    valid : (R,) int16.
    stats : dict, counts of each step (segments, chains, reached, orphans, free roots…).
    """

    ids: np.ndarray
    strands: np.ndarray
    valid: np.ndarray
    stats: dict = field(default_factory=dict)


def _tangents(points, offsets) -> np.ndarray:
    """Unit tangents (central differences) of CSR polylines (P, 3)."""
    from ..strands import StrandSet

    return StrandSet(np.asarray(points, np.float32), np.asarray(offsets, np.int64)
                     ).tangents().astype(np.float64)


def _strand_samples(strands, valid, spacing_m=0.001):
    """Points every ``spacing_m`` along the valid part of every strand, their unit tangents
    and strand ids."""
    from ..strands import resample_polylines_every

    s = np.asarray(strands, np.float64)
    v = np.clip(np.asarray(valid, np.int64), 0, s.shape[1])
    keep = v >= 2
    mask = np.arange(s.shape[1])[None] < v[keep, None]
    if not keep.any():
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, np.int64)
    pts, off, _ = resample_polylines_every(s[keep][mask], np.r_[0, np.cumsum(v[keep])],
                                           spacing_m)
    tan = _tangents(pts, off)
    ids = np.repeat(np.flatnonzero(keep), np.diff(off))
    return pts, tan, ids


def covered_points(points, tangents, strands, valid, *, radius_m: float = 0.002,
                   angle_deg: float = 30.0, k: int = 12, return_owner: bool = False):
    """(M,) bool: which of ``points`` (M, 3) with unit ``tangents`` a strand point passes
    within ``radius_m`` with its tangent within ``angle_deg`` (signed).

    With ``return_owner``, also (M,) int64: the one strand that covers the point when only
    one does (among its ``k`` nearest strand samples), else −1."""
    p = np.asarray(points, np.float64).reshape(-1, 3)
    sp, st, sid = _strand_samples(strands, valid)
    if len(sp) == 0 or len(p) == 0:
        none = np.zeros(len(p), bool)
        return (none, np.full(len(p), -1)) if return_owner else none
    kk = min(k, len(sp))
    d, j = cKDTree(sp).query(p, k=kk, distance_upper_bound=radius_m)
    d, j = d.reshape(len(p), kk), j.reshape(len(p), kk)
    near = np.isfinite(d)
    jj = np.where(near, j, 0)
    cos = np.einsum("mkc,mc->mk", st[jj], np.asarray(tangents, np.float64).reshape(-1, 3))
    hit = near & (cos >= np.cos(np.deg2rad(angle_deg)))
    covered = hit.any(1)
    if not return_owner:
        return covered
    who = sid[jj]
    lo = np.where(hit, who, np.iinfo(np.int64).max).min(1)
    hi = np.where(hit, who, -1).max(1)
    return covered, np.where(covered & (lo == hi), hi, -1)


def uncovered_segments(points, offsets, covered, min_length_m: float) -> list[np.ndarray]:
    """Runs of consecutive uncovered points of each CSR polyline, at least ``min_length_m``
    long: a list of (L, 3) float64 polylines (root → tip, as the ribbons)."""
    p = np.asarray(points, np.float64)
    off = np.asarray(offsets, np.int64)
    out = []
    for a, b in zip(off[:-1], off[1:]):
        u = ~np.asarray(covered[a:b], bool)
        if not u.any():
            continue
        edges = np.flatnonzero(np.diff(np.r_[0, u.astype(np.int8), 0]))
        for s, e in zip(edges[::2], edges[1::2]):
            seg = p[a + s:a + e]
            if len(seg) >= 2 and np.linalg.norm(np.diff(seg, axis=0), axis=1).sum() >= min_length_m:
                out.append(seg)
    return out


def _end_direction(seg, tip: bool) -> np.ndarray:
    """Unit direction of growth at a segment's tip (``tip``) or root end, over ≤ 3 mm."""
    length = np.r_[0, np.cumsum(np.linalg.norm(np.diff(seg, axis=0), axis=1))]
    if tip:
        i = np.searchsorted(length, length[-1] - 0.003)
        d = seg[-1] - seg[min(i, len(seg) - 2)]
    else:
        i = np.searchsorted(length, 0.003)
        d = seg[min(max(i, 1), len(seg) - 1)] - seg[0]
    return d / max(np.linalg.norm(d), 1e-12)


def join_segments(segments, steps) -> list[list[int]]:
    """Chains of segments: tip ends joined to root ends by tests that loosen step by step.

    ``steps`` is ((distance m, angle °), …): at each, a tip end joins the root end of another
    chain within the distance when both end directions and the gap's direction agree within
    the angle (the gap's only when it is over 0.5 mm); joins go nearest first, each end once,
    no cycles. Returns the chains as lists of segment indices, root to tip."""
    n = len(segments)
    if n == 0:
        return []
    heads = np.array([s[0] for s in segments])
    tails = np.array([s[-1] for s in segments])
    hdir = np.array([_end_direction(s, False) for s in segments])
    tdir = np.array([_end_direction(s, True) for s in segments])
    nxt = np.full(n, -1)
    prv = np.full(n, -1)
    first = np.arange(n)                      # chain id (its first segment) of every segment
    last = np.arange(n)                       # last segment of the chain starting there
    tree = cKDTree(heads)
    for dist, ang in steps:
        cos = np.cos(np.deg2rad(ang))
        cands = []
        for j, near in enumerate(tree.query_ball_point(tails, dist)):
            if nxt[j] >= 0:
                continue
            for i in near:
                if i == j or prv[i] >= 0:
                    continue
                gap = heads[i] - tails[j]
                g = np.linalg.norm(gap)
                if tdir[j] @ hdir[i] < cos:
                    continue
                if g > 5e-4 and (gap @ tdir[j] < cos * g or gap @ hdir[i] < cos * g):
                    continue
                cands.append((g + 0.001 * (1 - tdir[j] @ hdir[i]), j, i))
        for _, j, i in sorted(cands):
            if nxt[j] >= 0 or prv[i] >= 0 or first[j] == first[i]:
                continue                       # an end already used, or a cycle
            nxt[j], prv[i] = i, j
            head_of_j, end_of_i = first[j], last[first[i]]
            k = i
            while k >= 0:                      # the chain of i now starts where j's does
                first[k] = head_of_j
                k = nxt[k]
            last[head_of_j] = end_of_i
    chains = []
    for s in np.flatnonzero(prv < 0):
        chain, k = [], s
        while k >= 0:
            chain.append(int(k))
            k = nxt[k]
        chains.append(chain)
    return chains


def free_roots(owner, num_strands: int, spacing_m: float) -> np.ndarray:
    """(N,) float: what each field-grown strand would cost if replaced, metres of ribbon
    that it alone covers (``owner`` of :func:`covered_points` × the ribbons' point spacing).
    A strand that did not grow, or that only repeats others, costs 0."""
    own = np.asarray(owner, np.int64)
    return np.bincount(own[own >= 0], minlength=int(num_strands)).astype(np.float64) * spacing_m


def _resample(poly, step: float, k: int) -> tuple[np.ndarray, int]:
    """A polyline resampled every ``step`` metres by arc length, at most ``k`` points."""
    seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
    keep = np.r_[True, seg > 1e-9]
    poly = poly[keep]
    arc = np.r_[0, np.cumsum(seg[keep[1:]])]
    n = min(int(arc[-1] / step) + 1, k)
    s = np.arange(n) * step
    out = np.stack([np.interp(s, arc, poly[:, c]) for c in range(3)], 1)
    return out, n


def regrow(ribbon_points, ribbon_offsets, strands, valid, roots, grid: VoxelGrid, direction,
           distance, head_mask, params: RegrowParams = RegrowParams()) -> Regrown:
    """The second growing pass of one frame (module docstring).

    Parameters
    ----------
    ribbon_points : (P, 3) float array
        Directed ribbon polylines (root → tip), world metres.
    ribbon_offsets : (C+1,) int array
        Their CSR offsets.
    strands : (N, K, 3) float array
        The field-grown strands, world metres; points past ``valid`` repeat the last.
    valid : (N,) int array
        Their grown points.
    roots : (N, 3) float array
        Their roots, world metres.
    grid, direction, distance : the frame's fields (:class:`~dynhair.spacetime.frame.FrameStrands`).
    head_mask : (X, Y, Z) bool array
        The head's voxels (:func:`~dynhair.spacetime.fields.head_occupancy`).
    params : RegrowParams

    Returns
    -------
    Regrown
        The replaced ids and their strands (K = ``params.max_points``).
    """
    rp = np.asarray(ribbon_points, np.float64).reshape(-1, 3)
    ro = np.asarray(ribbon_offsets, np.int64)
    r = np.asarray(roots, np.float64).reshape(-1, 3)
    s = np.asarray(strands)
    if len(r) != len(s) or len(np.asarray(valid)) != len(s):
        raise ValueError(f"roots {r.shape}, strands {s.shape} and valid must agree on N")
    k = int(params.max_points)
    stats = {"ribbon_points": len(rp)}
    empty = Regrown(np.zeros(0, np.int64), np.zeros((0, k, 3), np.float32),
                    np.zeros(0, np.int16), stats)
    if len(rp) == 0 or len(r) == 0:
        return empty
    cov, owner = covered_points(rp, _tangents(rp, ro), s, valid, radius_m=params.cover_m,
                                angle_deg=params.cover_deg, return_owner=True)
    gaps = np.linalg.norm(np.diff(rp, axis=0), axis=1)
    inner = np.ones(len(gaps), bool)
    inner[ro[1:-1] - 1] = False
    spacing = float(np.median(gaps[inner])) if inner.any() else params.step_m
    stats["covered"] = float(cov.mean())
    segs = uncovered_segments(rp, ro, cov, params.min_segment_m)
    chains = join_segments(segs, params.join_steps)
    stats.update(segments=len(segs), chains=len(chains))
    loss = free_roots(owner, len(s), spacing)
    stats["zero_cost_roots"] = int((loss == 0).sum())
    if not chains:
        return empty
    polys = [np.concatenate([segs[i] for i in c]) for c in chains]
    ribbon_len = np.array([sum(np.linalg.norm(np.diff(segs[i], axis=0), axis=1).sum()
                               for i in c) for c in chains])
    keep = ribbon_len >= params.min_chain_m
    stats["short_chains"] = int((~keep).sum())
    polys = [p for p, ok in zip(polys, keep) if ok]
    ribbon_len = ribbon_len[keep]
    if not polys:
        return empty
    order = np.argsort(-ribbon_len, kind="stable")
    polys = [polys[i] for i in order]
    near_head = ndimage.binary_dilation(np.asarray(head_mask, bool),
                                        iterations=max(1, int(round(params.scalp_m / grid.voxel))))
    trace = {"grid": grid, "direction": direction, "distance": distance, "step_m": params.step_m,
             "d_bound_m": params.d_bound_m, "max_turn_deg": params.max_turn_deg,
             "max_points": k}
    starts = np.array([p[0] for p in polys])
    back, nb, reached = trace_field(starts, -np.array([_end_direction(p, False) for p in polys]),
                                    stop=near_head, backward=True, **trace)
    tips = np.array([p[-1] for p in polys])
    fwd, nf, _ = trace_field(tips, np.array([_end_direction(p, True) for p in polys]),
                             stop=np.asarray(head_mask, bool), **trace)
    stats["reached_scalp"] = int(reached.sum())
    free = np.flatnonzero(loss < params.exchange * ribbon_len[0])
    stats["free_roots"] = len(free)
    if not len(free):
        return Regrown(empty.ids, empty.strands, empty.valid, stats)
    tree = cKDTree(r[free])
    used = np.zeros(len(free), bool)
    made = np.zeros(grid.shape, bool)       # voxels of this pass's strands (duplicates)
    ids, out, counts = [], [], []
    orphans = {"no_scalp": 0, "no_root": 0, "duplicate": 0}
    for c, poly in enumerate(polys):
        if not reached[c]:
            orphans["no_scalp"] += 1
            continue
        ijk = np.clip(np.rint(grid.world_to_index(poly)).astype(int), 0,
                      np.array(grid.shape) - 1)
        if made[ijk[:, 0], ijk[:, 1], ijk[:, 2]].mean() > 0.5:
            orphans["duplicate"] += 1
            continue
        arrive = back[c, nb[c] - 1].astype(np.float64)
        dd, jj = tree.query(arrive, k=min(16, len(free)), distance_upper_bound=params.connect_m)
        jj = np.atleast_1d(jj)[np.isfinite(np.atleast_1d(dd))]
        jj = jj[~used[jj] & (loss[free[jj]] < params.exchange * ribbon_len[c])]
        if not len(jj):
            orphans["no_root"] += 1
            continue
        used[jj[0]] = True
        root = r[free[jj[0]]]
        full = np.concatenate([root[None], back[c, :nb[c]][::-1].astype(np.float64), poly[1:],
                               fwd[c, 1:nf[c]].astype(np.float64)])
        pts, n = _resample(full, params.step_m, k)
        q = np.clip(np.rint(grid.world_to_index(pts)).astype(int), 0, np.array(grid.shape) - 1)
        made[q[:, 0], q[:, 1], q[:, 2]] = True
        buf = np.empty((k, 3), np.float32)
        buf[:n] = pts
        buf[n:] = pts[n - 1]
        ids.append(int(free[jj[0]]))
        out.append(buf)
        counts.append(n)
    stats.update(orphans, regrown=len(ids))
    if not ids:
        return Regrown(empty.ids, empty.strands, empty.valid, stats)
    return Regrown(np.asarray(ids, np.int64), np.stack(out), np.asarray(counts, np.int16), stats)


def moved_strands(strands, rotation, translation) -> np.ndarray:
    """(R, K, 3) strands moved rigidly by ``x ↦ R x + T`` (another frame's head pose)."""
    s = np.asarray(strands, np.float64)
    return (s @ np.asarray(rotation, np.float64).T + np.asarray(translation, np.float64)
            ).astype(np.float32)


# ------------------------------------------------------------- the pass in a sequence
def reference_frame(first_frame: int, num_frames: int) -> int:
    """The frame a sequence's second growing pass runs on: the middle one (the others start
    from its strands moved with the head, so the farthest is half the sequence away)."""
    return int(first_frame) + int(num_frames) // 2


def regrow_frame(fs, ribbons, roots, head_vertices, head_faces, params):
    """:func:`regrow` on one frame's :class:`~dynhair.spacetime.frame.FrameStrands` ``fs``
    from the frame's own ribbons (a RibbonSet: the measured ones, not the warped copies,
    which would give each hair several chains), ``params.regrow`` of a SpacetimeParams.

    Returns (strands (N, K, 3) float32, valid (N,) int16, replaced ids (R,), stats)."""
    from .fields import head_occupancy

    rp = params.regrow
    if head_vertices is not None and head_faces is not None:
        head = head_occupancy(fs.grid, head_vertices, head_faces)
    else:
        head = np.zeros(fs.grid.shape, bool)
    k = fs.strands.shape[1]
    out = regrow(ribbons.points, ribbons.offsets, fs.strands, fs.valid, roots, fs.grid,
                 fs.direction, fs.distance, head, _with_points(rp, k))
    strands, valid = fs.strands.copy(), fs.valid.copy()
    strands[out.ids] = out.strands
    valid[out.ids] = out.valid
    return strands, valid, out.ids, out.stats


def _with_points(rp: RegrowParams, k: int) -> RegrowParams:
    from dataclasses import replace

    return rp if rp.max_points == k else replace(rp, max_points=int(k))


def regrown_of(grown_ref, frame: int) -> dict:
    """The reference frame's second-pass strands, what every frame's S_0 takes:
    ``{"frame", "ids" (R,), "strands" (R, K, 3), "valid" (R,), "lengths" (R,)}``
    (``grown_ref``: its :class:`~dynhair.spacetime.steps.GrownFrame`, with strands)."""
    ids = np.asarray(grown_ref.regrown, np.int64)
    return {"frame": int(frame), "ids": ids,
            "strands": np.asarray(grown_ref.strands[ids], np.float32),
            "valid": np.asarray(grown_ref.valid[ids], np.int16),
            "lengths": np.asarray(grown_ref.lengths[ids], np.float64)}


def with_regrown(grown, regrown: dict, head_motion):
    """``grown`` (a GrownFrame of any frame) with the regrown strands of the reference frame
    in place of its own, moved by ``head_motion`` = (R, T) from the reference frame to it."""
    from dataclasses import replace

    ids = np.asarray(regrown["ids"], np.int64)
    strands, valid = grown.strands.copy(), grown.valid.copy()
    lengths = np.asarray(grown.lengths, np.float64).copy()
    k = min(strands.shape[1], regrown["strands"].shape[1])
    moved = moved_strands(regrown["strands"][:, :k], *head_motion)
    strands[ids, :k] = moved
    strands[ids, k:] = moved[:, -1:]
    valid[ids] = np.minimum(regrown["valid"], k)
    lengths[ids] = regrown["lengths"]
    return replace(grown, strands=strands, valid=valid, lengths=lengths)


def preferred_with_regrown(preferred, regrown: dict | None) -> np.ndarray:
    """§5.2's preferred lengths (N,) with the regrown strands' set to their reference-frame
    length (the other frames' lengths are of the field-grown strands they replace)."""
    p = np.asarray(preferred, np.float64).copy()
    if regrown is not None and len(regrown["ids"]):
        p[regrown["ids"]] = regrown["lengths"]
    return p


def save_regrown(regrown: dict) -> dict:
    """``regrown`` as npz arrays (``regrown_*`` keys) for a file that holds other arrays."""
    return {f"regrown_{k}": np.asarray(v) for k, v in regrown.items()}


def load_regrown(z) -> dict | None:
    """Inverse of :func:`save_regrown` on an opened npz (None when it has none)."""
    if "regrown_ids" not in z.files:
        return None
    return {k: (int(z[f"regrown_{k}"]) if k == "frame" else z[f"regrown_{k}"])
            for k in ("frame", "ids", "strands", "valid", "lengths")}
