"""Tests for dynhair.preprocess.scalp.sample_scalp_roots."""

import json

import numpy as np
import pytest
from scipy.spatial import cKDTree

from dynhair.preprocess.scalp import sample_scalp_roots, scalp_faces
from shared_data import SHARED_DATA, needs_shared

BLENDER = SHARED_DATA / "blender_dev"


def _sphere(n_lat=40, n_lon=80):
    """UV sphere of radius 0.1 m, closed; scalp = upper hemisphere vertices."""
    import trimesh
    m = trimesh.creation.uv_sphere(radius=0.1, count=[n_lat, n_lon])
    v, f = np.asarray(m.vertices), np.asarray(m.faces)
    return v, f, np.flatnonzero(v[:, 2] > 0.0)


def _nn(points):
    d, _ = cKDTree(points).query(points, 2)
    return d[:, 1]


def test_roots_lie_on_scalp_faces_with_outward_normals():
    v, f, scalp = _sphere()
    roots, normals, face = sample_scalp_roots(v, f, scalp, 2000, seed=3)
    assert roots.shape == (2000, 3) and roots.dtype == np.float32
    assert normals.shape == (2000, 3) and face.dtype == np.int64
    assert np.isin(face, scalp_faces(f, scalp, len(v))).all()
    tri = v[f[face]]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    fn /= np.linalg.norm(fn, axis=1, keepdims=True)
    assert np.abs(((roots - tri[:, 0]) * fn).sum(1)).max() < 1e-6   # in the face's plane
    assert np.allclose(np.linalg.norm(normals, axis=1), 1, atol=1e-5)
    assert ((normals * fn).sum(1) > 0.9).all()                       # outward, smooth


def test_uniform_over_area_and_blue_noise():
    v, f, scalp = _sphere()
    for method in ("uniform", "blue_noise"):
        roots, _, _ = sample_scalp_roots(v, f, scalp, 6000, seed=0, method=method)
        # A band of the hemisphere holds roots in proportion to its area (Archimedes:
        # area of a spherical zone ∝ its height).
        z = roots[:, 2] / 0.1
        assert abs(np.mean(z > 0.5) - 0.5) < 0.03, method
    uniform = _nn(sample_scalp_roots(v, f, scalp, 6000, seed=0, method="uniform")[0])
    blue = _nn(sample_scalp_roots(v, f, scalp, 6000, seed=0)[0])
    assert blue.std() / blue.mean() < 0.2 < uniform.std() / uniform.mean()
    assert blue.min() > 0.5 * blue.mean()                           # no clumps


def test_deterministic_by_seed():
    v, f, scalp = _sphere()
    a = sample_scalp_roots(v, f, scalp, 500, seed=7)
    b = sample_scalp_roots(v, f, scalp, 500, seed=7)
    c = sample_scalp_roots(v, f, scalp, 500, seed=8)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(a[0], c[0])


def test_bad_input_is_explained():
    v, f, scalp = _sphere()
    with pytest.raises(ValueError, match="scalp_vertices"):
        sample_scalp_roots(v, f, [len(v) + 5], 10)
    with pytest.raises(ValueError, match="no area"):
        sample_scalp_roots(v, f, scalp[:2], 10)
    with pytest.raises(ValueError, match="method"):
        sample_scalp_roots(v, f, scalp, 10, method="poisson")


def test_paper_scale_roots_are_distinct():
    # the paper's 40k roots (speed is a BENCHMARKS.md figure, not a timed assert)
    from dynhair.synth.head import make_head
    head = make_head(resolution=0.006)
    roots, _, _ = sample_scalp_roots(head.vertices, head.faces, head.scalp_vertices, 40000)
    assert len(np.unique(roots, axis=0)) == 40000


@needs_shared(BLENDER)
def test_blender_head():
    lines = (BLENDER / "head.obj").read_text().splitlines()
    v = np.array([l.split()[1:4] for l in lines if l.startswith("v ")], float)
    f = [[int(t.split("/")[0]) - 1 for t in l.split()[1:]] for l in lines if l.startswith("f ")]
    f = np.array([q[:3] for q in f] + [[q[0], q[2], q[3]] for q in f if len(q) == 4])
    scalp = np.array(json.loads((BLENDER / "scalp.json").read_text())["vertices"])
    roots, normals, _ = sample_scalp_roots(v, f, scalp, 5000, seed=0)
    # every root is closer to a scalp vertex than to any non-scalp vertex's region
    _, nearest = cKDTree(v).query(roots)
    assert np.isin(nearest, scalp).mean() > 0.97
    assert (normals[:, 2] > -0.5).all() and roots[:, 2].min() > v[scalp, 2].min() - 1e-6
