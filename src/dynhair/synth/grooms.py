"""Artist-made grooms as rest shapes: load, fit onto our head, densify.

Two TressFX grooms ship with the package (``dynhair/data/grooms``, see ATTRIBUTION.md
there): AMD's *ponytail* (4 parts, 4933 guides × 16 points, MIT) and Blender's *Sintel*
(228 guides × 32 points, CC-BY 3.0 © Blender Foundation). They are guide strands in
their own units and axes (y up), made for another head, so:

1. :func:`fit_groom_to_head` rotates them to ours (z up, face −y), fits scale and offset
   so the root cloud sits on our scalp (similarity ICP, no rotation), snaps each root to
   the scalp carrying its strand along, and pushes strands out of the head keeping every
   segment's length;
2. :func:`densify_groom` grows child strands at blue-noise scalp roots under the guides,
   each a weighted blend of its 3 nearest guides' root-relative shapes plus a little
   seeded jitter, resampled to equal segments.

Examples
--------
>>> from dynhair.synth.head import make_head
>>> head = make_head(resolution=0.008, sdf_spacing=0.006)
>>> guides = fit_groom_to_head(load_groom("sintel"), head, **GROOMS["sintel"]["axes"])
>>> hair = densify_groom(guides, head, 300, seed=0, points_per_strand=24)
>>> guides.num_strands, hair.shape
(228, (300, 24, 3))
"""

from __future__ import annotations

from importlib import resources

import numpy as np
from scipy.spatial import cKDTree

from dynhair.export.tressfx import read_tfx
from dynhair.preprocess.scalp import sample_scalp_roots
from dynhair.strands import StrandSet, resample_polylines
from dynhair.synth.shaping import push_out, resample_equal_segments

#: Grooms shipped in ``dynhair/data/grooms``: their files and source axes.
GROOMS = {
    "ponytail": {"files": ["ponytail/front_top.tfx", "ponytail/side.tfx", "ponytail/back.tfx",
                           "ponytail/tail.tfx"],
                 "axes": {"up": "+y", "front": "-z"}, "licence": "MIT, AMD TressFX"},
    "sintel": {"files": ["sintel/sintel_hair.tfx"],
               "axes": {"up": "+y", "front": "+z"},
               "licence": "CC-BY 3.0, (c) Blender Foundation, durian.blender.org"},
}

_AXES = {"+x": (0, 1.0), "-x": (0, -1.0), "+y": (1, 1.0), "-y": (1, -1.0),
         "+z": (2, 1.0), "-z": (2, -1.0)}


def load_groom(name: str) -> StrandSet:
    """Guide strands of a shipped groom (all its parts), in the file's units and axes."""
    if name not in GROOMS:
        raise ValueError(f"unknown groom {name!r}; shipped grooms: {sorted(GROOMS)}")
    root = resources.files("dynhair") / "data" / "grooms"
    parts = [read_tfx(root / f) for f in GROOMS[name]["files"]]
    counts = np.concatenate([p.counts for p in parts])
    return StrandSet(np.concatenate([p.points for p in parts]),
                     np.concatenate([[0], np.cumsum(counts)]))


def source_to_head_rotation(up: str = "+y", front: str = "+z") -> np.ndarray:
    """(3, 3) rotation taking a source frame (``up``, ``front`` = where the face looks)
    to head coordinates (z up, face toward −y)."""
    if up not in _AXES or front not in _AXES or _AXES[up][0] == _AXES[front][0]:
        raise ValueError(f"up and front must be two different axes among {list(_AXES)}, "
                         f"got up={up!r}, front={front!r}")
    u = np.zeros(3)
    u[_AXES[up][0]] = _AXES[up][1]
    f = np.zeros(3)
    f[_AXES[front][0]] = _AXES[front][1]
    src = np.stack([np.cross(f, u), f, u])          # source x', face, up as rows ...
    dst = np.stack([[-1.0, 0, 0], [0, -1.0, 0], [0, 0, 1.0]])  # ... and where they go
    return dst.T @ src


def _similarity_fit(source, target, iterations: int = 20):
    """Scale ``s`` and offset ``t`` (no rotation) with ``s·source + t ≈ target`` surfaces:
    bounding-box start, then ICP with closest pairs in both directions."""
    lo_s, hi_s, lo_t, hi_t = source.min(0), source.max(0), target.min(0), target.max(0)
    s = float(np.mean((hi_t - lo_t)[:2] / np.maximum((hi_s - lo_s)[:2], 1e-12)))
    centre_s = np.array([*(0.5 * (lo_s + hi_s))[:2], hi_s[2]])   # top centre
    centre_t = np.array([*(0.5 * (lo_t + hi_t))[:2], hi_t[2]])
    t = centre_t - s * centre_s
    tree_t = cKDTree(target)
    for _ in range(iterations):
        moved = s * source + t
        tree_s = cKDTree(moved)
        p = np.concatenate([source, source[tree_s.query(target)[1]]])
        q = np.concatenate([target[tree_t.query(moved)[1]], target])
        pc, qc = p - p.mean(0), q - q.mean(0)
        s = float((pc * qc).sum() / max((pc * pc).sum(), 1e-20))
        t = q.mean(0) - s * p.mean(0)
    return s, t


def fit_groom_to_head(guides: StrandSet, head, source_head_vertices=None, up: str = "+y",
                      front: str = "+z", clearance: float = 0.003) -> StrandSet:
    """Place a groom's guide strands on our head.

    Parameters
    ----------
    guides : StrandSet in the groom's units and axes (e.g. :func:`load_groom`).
    head : HeadModel.
    source_head_vertices : optional (M, 3) vertices of the head the groom was made for
        (same units and axes); when given, scale and offset come from matching that
        head's part above its lowest root to our head above our lowest scalp point —
        better for grooms that cover only part of the scalp (a mohawk).
    up, front : source axes (``"+y"``, ``"-z"``, ...): up, and where the face looks.
    clearance : float, distance kept from the head beyond the roots (metres).

    Returns
    -------
    StrandSet in head coordinates (metres), roots on the scalp, nothing inside the head,
    segment lengths as the source's times the fitted scale. Strands with unequal point
    counts are resampled to the largest count.
    """
    if guides.num_strands == 0:
        raise ValueError("the groom has no strands")
    rot = source_to_head_rotation(up, front)
    k = int(guides.counts.max())
    if np.all(guides.counts == k):
        dense = guides.points.reshape(-1, k, 3).astype(np.float64)
    else:
        dense = guides.resample(k).astype(np.float64)
    dense = dense @ rot.T
    roots = dense[:, 0]
    scalp = _dense_scalp(head, 60000)
    if source_head_vertices is None:
        s, t = _similarity_fit(roots, scalp)
    else:
        src = np.asarray(source_head_vertices, np.float64) @ rot.T
        src = src[src[:, 2] >= roots[:, 2].min()]
        skin = head.vertices[np.unique(head.faces[:head.num_skin_faces or len(head.faces)])]
        dst = skin[skin[:, 2] >= scalp[:, 2].min()].astype(np.float64)
        s, t = _similarity_fit(src, dst)
    dense = s * dense + t
    snapped = scalp[cKDTree(scalp).query(dense[:, 0])[1]]
    dense += (snapped - dense[:, 0])[:, None]
    fitted = push_out(dense, head.sdf, clearance)
    return StrandSet.from_dense(fitted)


def _dense_scalp(head, n: int) -> np.ndarray:
    """(n, 3) float64 uniform samples of the scalp surface (sub-millimetre apart)."""
    pts, _, _ = sample_scalp_roots(head.vertices, head.faces, head.scalp_vertices, n,
                                   seed=12345, method="uniform")
    return pts.astype(np.float64)


def densify_groom(guides, head, num_strands: int, seed: int = 0, points_per_strand=None,
                  jitter: float = 0.004, clearance: float = 0.003) -> np.ndarray:
    """Child strands interpolated from guide strands.

    Parameters
    ----------
    guides : StrandSet or (G, Kg, 3) float, fitted guides in head coordinates (metres).
    head : HeadModel.
    num_strands : int, number of child strands N.
    seed : int.
    points_per_strand : K of the result (default: the guides' K).
    jitter : float, random offset of a child's tip from the blend (metres), growing
        linearly from 0 at the root.
    clearance : float, distance kept from the head (metres).

    Returns
    -------
    (N, K, 3) float32, head coordinates, roots on the part of the scalp the guides cover
    (blue noise), equal segment lengths.
    """
    g = guides.resample(int(guides.counts.max())) if isinstance(guides, StrandSet) \
        else np.asarray(guides, np.float32)
    if g.ndim != 3 or g.shape[2] != 3 or g.shape[0] < 1:
        raise ValueError(f"guides must be (G, K, 3) with G ≥ 1, got {g.shape}")
    if num_strands < 1:
        raise ValueError(f"num_strands must be ≥ 1, got {num_strands}")
    k = int(points_per_strand or g.shape[1])
    fine = 4 * k
    # Guides at uniform arc length, so index j is the same fraction of every guide.
    offsets = np.arange(len(g) + 1) * g.shape[1]
    g = resample_polylines(g.reshape(-1, 3), offsets, fine).astype(np.float64)
    guide_roots = g[:, 0]
    # Cover only the scalp under the guides (a mohawk stays a mohawk).
    spacing = np.median(cKDTree(guide_roots).query(guide_roots, 2)[0][:, 1]) \
        if len(g) > 1 else 0.01
    radius = max(2.5 * spacing, 0.01)
    sv = np.asarray(head.scalp_vertices)
    near = cKDTree(guide_roots).query(head.vertices[sv], distance_upper_bound=radius)[0]
    covered = sv[np.isfinite(near)]
    try:
        roots, _, _ = sample_scalp_roots(head.vertices, head.faces, covered, num_strands, seed)
    except ValueError:  # guides too sparse to cover whole faces: use the whole scalp
        roots, _, _ = sample_scalp_roots(head.vertices, head.faces, sv, num_strands, seed)
    roots = roots.astype(np.float64)
    nk = min(3, len(g))
    dist, idx = cKDTree(guide_roots).query(roots, nk)
    dist, idx = dist.reshape(len(roots), nk), idx.reshape(len(roots), nk)
    w = 1.0 / (dist + 1e-3) ** 2
    w /= w.sum(1, keepdims=True)
    shape = np.einsum("nj,njkc->nkc", w, g[idx] - guide_roots[idx][:, :, None])
    rng = np.random.default_rng(seed)
    ramp = np.linspace(0.0, 1.0, fine)[None, :, None]
    child = roots[:, None] + shape + jitter * ramp * rng.normal(0, 1 / np.sqrt(3), (len(roots), 1, 3))
    child = push_out(child, head.sdf, clearance)
    lengths = np.linalg.norm(np.diff(child.astype(np.float64), axis=1), axis=2).sum(1)
    return push_out(resample_equal_segments(child, lengths, k), head.sdf, clearance)
