import numpy as np
import trimesh

from dynhair.spacetime.roots import root_directions, vertex_gradients


def _sphere():
    m = trimesh.creation.icosphere(subdivisions=4, radius=0.1)
    return np.asarray(m.vertices), np.asarray(m.faces)


def test_face_gradient_of_a_linear_function_is_exact():
    v, f = _sphere()
    fg, _ = vertex_gradients(v, f, v @ [1.0, 2.0, 3.0])
    nrm = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    expect = [1.0, 2.0, 3.0] - (nrm @ [1.0, 2.0, 3.0])[:, None] * nrm
    np.testing.assert_allclose(fg, expect, atol=1e-8)


def test_roots_point_away_from_the_parting_line():
    v, f = _sphere()
    top = (v[:, 2] > 0.02) & (np.abs(v[:, 0]) > 0.01)
    roots, normals = v[top], v[top] / 0.1
    y = np.linspace(-0.06, 0.06, 13)
    part = np.stack([np.zeros_like(y), y, np.sqrt(0.01 - y * y)], 1)
    d = root_directions(v, f, roots, normals, part)
    assert d.shape == roots.shape and d.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1, atol=1e-5)
    assert np.abs((d * normals).sum(1)).max() < 0.05           # 90°: tangential
    mid = np.abs(roots[:, 1]) < 0.04
    assert np.mean(np.sign(d[mid, 0]) == np.sign(roots[mid, 0])) > 0.97
    d0 = root_directions(v, f, roots, normals, part, incline_deg=0)
    np.testing.assert_allclose(d0, normals, atol=1e-5)
    d45 = root_directions(v, f, roots, normals, part, incline_deg=45)
    np.testing.assert_allclose((d45 * normals).sum(1), np.cos(np.pi / 4), atol=1e-4)


def test_without_a_parting_line_hair_radiates_from_the_crown():
    v, f = _sphere()
    top = v[:, 2] > 0.03
    roots, normals = v[top], v[top] / 0.1
    d = root_directions(v, f, roots, normals, None)
    away = roots - [0, 0, 0.1]
    away -= (away * normals).sum(1, keepdims=True) * normals
    far = np.linalg.norm(away, axis=1) > 0.01
    cos = (d[far] * away[far]).sum(1) / np.linalg.norm(away[far], axis=1)
    assert np.median(cos) > 0.95
