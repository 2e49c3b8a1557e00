"""Hair root directions (§5.1): tilt each scalp normal toward "away from the parting line".

Roots are almost never seen, yet their directions shape the whole hairstyle (partings,
whorls). The paper lets the user draw a parting line on the scalp; every root's *incline
direction* is the gradient of the geodesic distance from that line, and the root direction is
the surface normal tilted toward it by a user angle (90° in all the paper's examples: the hair
leaves the scalp tangentially, away from the part).

Here the geodesic distance is the heat method of Crane et al. 2013 on the head mesh
(potpourri3d's ``MeshHeatMethodDistanceSolver``), its gradient the piecewise-linear gradient
per triangle, averaged to the vertices (area weighted) and interpolated to each root with its
barycentric coordinates, so the directions vary smoothly over the scalp.

**Without a parting line** (``parting_line`` empty) the source is the scalp's crown: the root
highest along ``up`` (head coordinates, +z in ``dynhair-capture/1``). Hair then radiates from
one whorl at the crown, the usual natural part-less growth pattern.

Examples
--------
>>> import trimesh
>>> m = trimesh.creation.icosphere(subdivisions=3, radius=0.1)
>>> v, f = np.asarray(m.vertices), np.asarray(m.faces)
>>> top = v[:, 2] > 0.03
>>> roots, normals = v[top], v[top] / 0.1
>>> part = np.array([[0.0, y, np.sqrt(0.01 - y * y)] for y in np.linspace(-0.05, 0.05, 11)])
>>> d = root_directions(v, f, roots, normals, part)
>>> side = np.sign(roots[:, 0])                # x > 0: right of the part, x < 0: left
>>> bool(np.mean(np.sign(d[:, 0]) == side) > 0.9)
True
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["geodesic_distance", "root_directions", "vertex_gradients"]


def _check_mesh(vertices, faces):
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise ValueError(f"head mesh must be vertices (V, 3) and faces (F, 3), got {v.shape}, "
                         f"{f.shape}")
    if f.min() < 0 or f.max() >= len(v):
        raise ValueError(f"faces index outside the {len(v)} vertices")
    return v, f


def geodesic_distance(vertices, faces, sources) -> np.ndarray:
    """Geodesic distance on a triangle mesh from a set of points on it (heat method).

    Parameters
    ----------
    vertices : (V, 3) float array
        Mesh vertices, metres.
    faces : (F, 3) int array
        Triangles.
    sources : (S, 3) float array
        Points on (or near) the surface; the polyline through them is densified to half the
        mean edge length and snapped to the nearest vertices.

    Returns
    -------
    (V,) float64
        Distance of every vertex from the sources, metres.

    References
    ----------
    Crane, Weischedel, Wardetzky 2013, *Geodesics in Heat*; Xu et al. 2014 §5.1.
    """
    import potpourri3d as pp

    v, f = _check_mesh(vertices, faces)
    src = np.asarray(sources, np.float64).reshape(-1, 3)
    if len(src) == 0:
        raise ValueError("geodesic_distance needs at least one source point")
    edge = np.linalg.norm(v[f[:, 1]] - v[f[:, 0]], axis=1).mean()
    if len(src) > 1:  # densify the polyline so consecutive snapped vertices touch
        seg = np.linalg.norm(np.diff(src, axis=0), axis=1)
        n = np.maximum(1, np.ceil(seg / (0.5 * edge))).astype(int)
        u = np.concatenate([np.arange(k) / k for k in n])
        i = np.repeat(np.arange(len(seg)), n)
        src = np.concatenate([src[i] + u[:, None] * (src[i + 1] - src[i]), src[-1:]])
    idx = np.unique(cKDTree(v).query(src)[1])
    solver = pp.MeshHeatMethodDistanceSolver(v, f)
    return np.asarray(solver.compute_distance_multisource(idx.tolist()), np.float64)


def vertex_gradients(vertices, faces, values) -> tuple[np.ndarray, np.ndarray]:
    """Piecewise-linear gradient of a scalar on a triangle mesh, per face and per vertex.

    Parameters
    ----------
    vertices : (V, 3) float array
        Mesh vertices.
    faces : (F, 3) int array
        Triangles.
    values : (V,) float array
        The scalar at the vertices.

    Returns
    -------
    face_grad : (F, 3) float64
        The (constant) gradient inside each triangle, in its plane.
    vertex_grad : (V, 3) float64
        Area-weighted mean of the gradients of the faces around each vertex.

    Examples
    --------
    >>> v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.]])
    >>> fg, vg = vertex_gradients(v, np.array([[0, 1, 2]]), 2 * v[:, 0] + v[:, 1])
    >>> fg.round(6).tolist()
    [[2.0, 1.0, 0.0]]
    """
    v, f = _check_mesh(vertices, faces)
    u = np.asarray(values, np.float64).reshape(-1)
    p0, p1, p2 = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    cr = np.cross(p1 - p0, p2 - p0)
    dbl = np.linalg.norm(cr, axis=1)                      # 2 · area
    nrm = cr / np.maximum(dbl, 1e-30)[:, None]
    # grad u = Σ_i u_i (N × e_i) / (2A), e_i the edge opposite vertex i, counter-clockwise.
    g = (u[f[:, 0], None] * np.cross(nrm, p2 - p1) + u[f[:, 1], None] * np.cross(nrm, p0 - p2)
         + u[f[:, 2], None] * np.cross(nrm, p1 - p0)) / np.maximum(dbl, 1e-30)[:, None]
    vg = np.zeros_like(v)
    w = g * dbl[:, None]
    for c in range(3):
        np.add.at(vg, f[:, c], w)
    area = np.zeros(len(v))
    for c in range(3):
        np.add.at(area, f[:, c], dbl)
    return g, vg / np.maximum(area, 1e-30)[:, None]


def _barycentric(points, tri):
    """Barycentric coordinates (M, 3) of points in triangles (M, 3, 3), clipped to the face."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    v0, v1, v2 = b - a, c - a, points - a
    d00 = (v0 * v0).sum(1)
    d01 = (v0 * v1).sum(1)
    d11 = (v1 * v1).sum(1)
    d20 = (v2 * v0).sum(1)
    d21 = (v2 * v1).sum(1)
    den = np.where(np.abs(d00 * d11 - d01 * d01) > 1e-30, d00 * d11 - d01 * d01, 1.0)
    w1 = (d11 * d20 - d01 * d21) / den
    w2 = (d00 * d21 - d01 * d20) / den
    bc = np.clip(np.stack([1 - w1 - w2, w1, w2], 1), 0, None)
    return bc / np.maximum(bc.sum(1, keepdims=True), 1e-30)


def root_directions(vertices, faces, roots, normals, parting_line=None, *,
                    incline_deg: float = 90.0, face_index=None, up=(0.0, 0.0, 1.0)
                    ) -> np.ndarray:
    """Growth direction of every root: the normal tilted toward the geodesic gradient.

    Parameters
    ----------
    vertices : (V, 3) float array
        Head mesh vertices, head coordinates, metres.
    faces : (F, 3) int array
        Head mesh triangles.
    roots : (N, 3) float array
        Root positions on the scalp (head coordinates; the ``scalp_roots`` stage's ``roots``).
    normals : (N, 3) float array
        Unit outward scalp normals at the roots.
    parting_line : (L, 3) float array or None
        The user's parting polyline on the scalp (capture.json ``head.parting_line``); empty
        or None: the crown (the root highest along ``up``) is the source instead.
    incline_deg : float
        Tilt from the normal toward the incline direction, degrees (paper: 90°, tangential).
    face_index : (N,) int array, optional
        The face each root lies on (the ``scalp_roots`` stage's ``face_index``); found by
        the nearest face centroid when not given.
    up : (3,) float
        Head "up", for the crown fallback and for roots where the gradient vanishes (on
        the source itself): there the incline direction is downhill, −up on the tangent plane.

    Returns
    -------
    (N, 3) float32
        Unit root directions, head coordinates.

    References
    ----------
    Xu et al. 2014 §5.1 "Hair root directions"; Wang et al. 2009b (geodesic incline field).
    """
    v, f = _check_mesh(vertices, faces)
    r = np.asarray(roots, np.float64).reshape(-1, 3)
    n = np.asarray(normals, np.float64).reshape(-1, 3)
    if len(r) != len(n):
        raise ValueError(f"roots {r.shape} and normals {n.shape} must both be (N, 3)")
    if len(r) == 0:
        return np.zeros((0, 3), np.float32)
    n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
    up = np.asarray(up, np.float64).reshape(3)
    up = up / np.linalg.norm(up)
    line = np.zeros((0, 3)) if parting_line is None else np.asarray(parting_line, np.float64)
    line = line.reshape(-1, 3)
    sources = line if len(line) else r[np.argmax(r @ up)][None]
    dist = geodesic_distance(v, f, sources)
    face_grad, vert_grad = vertex_gradients(v, f, dist)
    if face_index is None:
        centroids = v[f].mean(1)
        face_index = cKDTree(centroids).query(r)[1]
    fi = np.asarray(face_index, np.int64).reshape(-1)
    if len(fi) != len(r) or fi.min() < 0 or fi.max() >= len(f):
        raise ValueError(f"face_index must be (N,) = ({len(r)},) indices into the {len(f)} faces")
    bc = _barycentric(r, v[f[fi]])
    g = (bc[:, :, None] * vert_grad[f[fi]]).sum(1)
    g -= (g * n).sum(1, keepdims=True) * n                # onto the tangent plane
    gn = np.linalg.norm(g, axis=1)
    weak = gn < 0.2                                        # |∇d| ≈ 1 away from the sources
    if weak.any():                                         # on a ridge: the face's own gradient
        fg = face_grad[fi[weak]]
        fg -= (fg * n[weak]).sum(1, keepdims=True) * n[weak]
        g[weak] = fg
        gn[weak] = np.linalg.norm(fg, axis=1)
    weak = gn < 1e-6
    if weak.any():                                         # on the source: downhill
        g[weak] = -up + (n[weak] @ up)[:, None] * n[weak]
        gn[weak] = np.linalg.norm(g[weak], axis=1)
    g /= np.maximum(gn, 1e-30)[:, None]
    a = np.deg2rad(incline_deg)
    d = np.cos(a) * n + np.sin(a) * g
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-30)
    return d.astype(np.float32)
