import numpy as np
import pytest

from dynhair.spacetime.fields import (
    direction_field,
    head_occupancy,
    interior_distance,
    known_voxels,
    solve_laplace,
)
from dynhair.spacetime.grid import VoxelGrid, sample_trilinear


def _box_faces(shape):
    m = np.zeros(shape, bool)
    m[0] = m[-1] = True
    m[:, 0] = m[:, -1] = True
    m[:, :, 0] = m[:, :, -1] = True
    return m


def test_laplace_reproduces_a_linear_field_and_keeps_dirichlet_values():
    g = VoxelGrid(np.zeros(3), 0.01, (9, 7, 6))
    c = g.centers()
    a = np.array([[1.0, -2.0, 0.5], [0.3, 0.0, 1.0], [-1.0, 0.7, 0.2]])
    lin = c @ a.T + [0.1, -0.2, 0.3]                        # (X, Y, Z, 3) linear in x, y, z
    fixed = _box_faces(g.shape)
    sol = solve_laplace(g.shape, ~fixed, fixed, lin, tol=1e-10)
    np.testing.assert_allclose(sol, lin.reshape(-1, 3)[np.flatnonzero(~fixed)], atol=1e-6)


def test_direction_field_known_voxels_keep_their_directions():
    rng = np.random.default_rng(0)
    g = VoxelGrid(np.zeros(3), 0.003, (20, 20, 20))
    pts = rng.uniform(0.005, 0.05, (40, 3))
    d = rng.normal(size=(40, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    field = direction_field(g, pts, d, band_m=None)
    idx, mean = known_voxels(g, pts, d)
    np.testing.assert_allclose(field.reshape(-1, 3)[idx], mean, atol=1e-6)
    # Between two known voxels with the same direction, the field is that direction.
    f2 = direction_field(g, [[0.006, 0.03, 0.03], [0.048, 0.03, 0.03]], [[0, 1.0, 0]] * 2,
                         band_m=None, tol=1e-9)
    np.testing.assert_allclose(f2[10, 10, 10], [0, 1, 0], atol=1e-4)


def test_direction_field_band_and_warm_start_from_another_grid():
    g = VoxelGrid(np.zeros(3), 0.003, (30, 12, 12))
    x = np.linspace(0.005, 0.08, 60)
    pts = np.stack([x, np.full_like(x, 0.018), np.full_like(x, 0.018)], 1)
    d = np.stack([np.cos(x * 20), np.sin(x * 20), np.zeros_like(x)], 1)
    band = direction_field(g, pts, d, band_m=0.009, tol=1e-8)
    # Outside the band (> 3 voxels from the data) the field repeats the band's edge.
    np.testing.assert_allclose(band[5:20, 0, 6], band[5:20, 3, 6], atol=1e-6)
    np.testing.assert_allclose(band[5:20, 6, -1], band[5:20, 6, 9], atol=1e-6)
    # Warm start from a shifted grid: the same solution.
    g2 = VoxelGrid(g.origin - 0.003, 0.003, (32, 14, 14))
    prev = direction_field(g2, pts, d, band_m=0.009, tol=1e-8)
    warm = direction_field(g, pts, d, band_m=0.009, tol=1e-8, init=(g2, prev))
    np.testing.assert_allclose(warm, band, atol=1e-4)
    with pytest.raises(ValueError, match="resample"):
        direction_field(g, pts, d, init=prev)


def test_interior_distance_zero_on_boundary_and_grows_outside():
    g = VoxelGrid(np.zeros(3), 0.003, (25, 25, 25))
    y, z = np.meshgrid(np.linspace(0, 0.072, 80), np.linspace(0, 0.072, 80))
    sheet = np.stack([np.full(y.size, 0.036), y.ravel(), z.ravel()], 1)   # plane x = 3.6 cm
    for method in ("diffusion", "euclidean"):
        dist = interior_distance(g, sheet, method=method, band_m=None)
        q = np.stack([np.linspace(0.036, 0.066, 11), np.full(11, 0.036), np.full(11, 0.036)], 1)
        v = sample_trilinear(g, dist, q)
        assert abs(v[0]) < 1e-6
        assert np.all(np.diff(v) > 0)                           # grows away from the sheet
        np.testing.assert_allclose(v, q[:, 0] - 0.036, atol=0.002)   # ≈ the distance


def test_head_occupancy_fills_a_closed_mesh():
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=2, radius=0.03)
    g = VoxelGrid(np.full(3, -0.045), 0.003, (31, 31, 31))
    occ = head_occupancy(g, m.vertices, m.faces)
    r = np.linalg.norm(g.centers(), axis=-1)
    assert occ[r < 0.025].all() and not occ[r > 0.035].any()


def test_both_smoother_weightings_give_the_same_harmonic_field():
    from dynhair.spacetime.fields import solve_laplace

    rng = np.random.default_rng(3)
    shape = (24, 20, 18)
    fixed = rng.random(shape) < 0.03
    fixed[0] = True
    region = ~fixed
    values = rng.normal(size=shape + (2,))
    local = solve_laplace(shape, region, fixed, values, tol=1e-8)
    diagonal = solve_laplace(shape, region, fixed, values, tol=1e-8, weighting="diagonal")
    assert np.abs(local - diagonal).max() < 1e-5
    with pytest.raises(ValueError, match="weighting"):
        solve_laplace(shape, region, fixed, values, weighting="exact")
