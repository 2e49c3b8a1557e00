"""Hair roots spread evenly over a head mesh's scalp.

The paper (§3) starts every strand at one of 30k–50k roots "uniformly distributed" over
the scalp. Independent uniform samples clump and leave holes (their nearest-neighbour
distances vary a lot), which shows up as bald patches and tufts in renders and makes
the per-root work uneven, so by default the roots are blue noise: uniform samples
(area-weighted triangle, uniform barycentrics) oversampled 4× and thinned by weighted
sample elimination (Yuksel 2015, *Sample Elimination for Generating Poisson Disk Sample
Sets*). Elimination gives exactly ``n`` points with Poisson-disk spacing, needs only one
KD-tree neighbour query and one heap pass (O(M log M)), and keeps the density uniform
because the candidates were.

Examples
--------
>>> import numpy as np
>>> v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
>>> f = np.array([[0, 1, 2], [0, 2, 3]])
>>> roots, normals, face = sample_scalp_roots(v, f, np.arange(4), 500, seed=0)
>>> roots.shape, normals.dtype, bool(np.allclose(normals[:, 2], 1))
((500, 3), dtype('float32'), True)
"""

from __future__ import annotations

import numba
import numpy as np
from scipy.spatial import cKDTree


def scalp_faces(faces, scalp_vertices, num_vertices: int, min_corners: int = 3) -> np.ndarray:
    """(Fs,) int64 indices of faces with at least ``min_corners`` scalp vertices."""
    is_scalp = np.zeros(num_vertices, bool)
    is_scalp[np.asarray(scalp_vertices, np.int64)] = True
    return np.flatnonzero(is_scalp[np.asarray(faces)].sum(1) >= min_corners)


def _vertex_normals(vertices, faces):
    """Area-weighted vertex normals (V, 3), unit length."""
    tri = vertices[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # length = 2·area
    vn = np.zeros_like(vertices)
    for c in range(3):
        np.add.at(vn, faces[:, c], fn)
    return vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-20)


def sample_scalp_roots(vertices, faces, scalp_vertices, n: int, seed: int = 0,
                       method: str = "blue_noise", min_corners: int = 3,
                       oversample: int = 4):
    """Sample ``n`` hair roots evenly over the scalp surface.

    Parameters
    ----------
    vertices : (V, 3) float, head mesh vertices (metres).
    faces : (F, 3) int, triangles.
    scalp_vertices : (S,) int, indices of the scalp's vertices; the scalp is the faces
        with at least ``min_corners`` of them (3: all corners, the conservative choice).
    n : int, number of roots.
    seed : int, random seed; the same seed gives the same roots.
    method : ``"blue_noise"`` (default, Poisson-disk spacing) or ``"uniform"``
        (independent area-uniform samples).
    oversample : int, candidates per root for ``"blue_noise"`` (≥ 2).

    Returns
    -------
    roots : (n, 3) float32, points on the scalp (metres).
    normals : (n, 3) float32, unit outward normals (interpolated vertex normals).
    face_index : (n,) int64, the face each root lies on.
    """
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"vertices must be (V, 3) and faces (F, 3); got {v.shape}, {f.shape}")
    sv = np.asarray(scalp_vertices, np.int64).ravel()
    if sv.size == 0 or sv.min() < 0 or sv.max() >= len(v):
        raise ValueError(f"scalp_vertices must index the {len(v)} vertices "
                         f"(got {sv.size} indices in [{sv.min(initial=0)}, {sv.max(initial=0)}])")
    if n < 1:
        raise ValueError(f"n must be ≥ 1, got {n}")
    if method not in ("blue_noise", "uniform"):
        raise ValueError(f"method must be 'blue_noise' or 'uniform', got {method!r}")
    sf = scalp_faces(f, sv, len(v), min_corners)
    tri = v[f[sf]]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    if sf.size == 0 or area.sum() <= 0:
        raise ValueError("the scalp has no area: no face has "
                         f"{min_corners} scalp vertices; pass more scalp_vertices "
                         "or a smaller min_corners")
    rng = np.random.default_rng(seed)
    m = n if method == "uniform" else max(2, int(oversample)) * n
    pick = np.minimum(np.searchsorted(np.cumsum(area) / area.sum(), rng.random(m)), len(sf) - 1)
    # Uniform barycentrics: fold the unit square onto the triangle.
    a, b = rng.random(m), rng.random(m)
    flip = a + b > 1
    a, b = np.where(flip, 1 - a, a), np.where(flip, 1 - b, b)
    t = tri[pick]
    points = t[:, 0] + a[:, None] * (t[:, 1] - t[:, 0]) + b[:, None] * (t[:, 2] - t[:, 0])
    vn = _vertex_normals(v, f)[f[sf[pick]]]
    normals = (1 - a - b)[:, None] * vn[:, 0] + a[:, None] * vn[:, 1] + b[:, None] * vn[:, 2]
    if method == "blue_noise":
        keep = _eliminate(points, n, area.sum())
        points, normals, pick = points[keep], normals[keep], pick[keep]
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-20)
    return points.astype(np.float32), normals.astype(np.float32), sf[pick].astype(np.int64)


def _eliminate(points, n: int, area: float) -> np.ndarray:
    """Indices of the ``n`` points kept by weighted sample elimination (Yuksel 2015)."""
    m = len(points)
    # Largest Poisson-disk radius for n points on a surface of this area (hexagonal packing),
    # with Yuksel's weight limiting (β = 0.65, γ = 1.5) so dense clusters are not over-punished.
    r_max = np.sqrt(area / (2 * np.sqrt(3) * n))
    r_min = r_max * (1 - (n / m) ** 1.5) * 0.65
    pairs = cKDTree(points).query_pairs(2 * r_max, output_type="ndarray")
    i = np.concatenate([pairs[:, 0], pairs[:, 1]])
    j = np.concatenate([pairs[:, 1], pairs[:, 0]])
    d = np.linalg.norm(points[i] - points[j], axis=1)
    order = np.argsort(i, kind="stable")
    i, j, d = i[order], j[order], d[order]
    start = np.searchsorted(i, np.arange(m + 1))
    w = (1 - np.maximum(d, r_min) / (2 * r_max)) ** 8
    alive = _eliminate_heap(start, j, w, m - n)
    return np.flatnonzero(alive)


@numba.njit(cache=True)
def _eliminate_heap(start, nbr, w_pair, remove):
    """Remove ``remove`` points, always the one with the largest summed neighbour weight."""
    m = len(start) - 1
    weight = np.zeros(m)
    for p in range(m):
        for e in range(start[p], start[p + 1]):
            weight[p] += w_pair[e]
    heap = np.arange(m)
    pos = np.arange(m)
    for k in range(m // 2 - 1, -1, -1):
        _sift_down(heap, pos, weight, k, m)
    size = m
    alive = np.ones(m, np.bool_)
    for _ in range(remove):
        top = heap[0]
        alive[top] = False
        size -= 1
        heap[0] = heap[size]
        pos[heap[0]] = 0
        _sift_down(heap, pos, weight, 0, size)
        for e in range(start[top], start[top + 1]):
            q = nbr[e]
            if alive[q]:
                weight[q] -= w_pair[e]
                _sift_down(heap, pos, weight, pos[q], size)
    return alive


@numba.njit(cache=True)
def _sift_down(heap, pos, weight, k, size):
    while True:
        left = 2 * k + 1
        if left >= size:
            return
        child = left
        if left + 1 < size and weight[heap[left + 1]] > weight[heap[left]]:
            child = left + 1
        if weight[heap[child]] <= weight[heap[k]]:
            return
        a, b = heap[k], heap[child]
        heap[k], heap[child] = b, a
        pos[b], pos[a] = k, child
        k = child
