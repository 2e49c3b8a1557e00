"""The M-step's ribbon data term, and the per-frame M-step that never raises its objective."""

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
from spacetime_samples import swinging_sequence, tangent_field

from dynhair.spacetime.em import EMParams, m_step, m_step_terms, resample_uniform
from dynhair.spacetime.grid import VoxelGrid
from dynhair.spacetime.ribbon_term import (
    RibbonPoints,
    RibbonTermParams,
    solve_tridiagonal,
    strand_ribbon_energy,
)
from dynhair.spacetime.steps import _m_step_frame


def _line(x0, n=61, z0=-0.01, z1=-0.07):
    z = np.linspace(z0, z1, n)
    return np.stack([np.full(n, x0), np.zeros(n), z], 1)


def _down_field():
    g = VoxelGrid(np.full(3, -0.1), 0.005, (41, 41, 41))
    f = np.zeros(g.shape + (3,))
    f[..., 2] = -1.0
    return g, f


def test_batched_tridiagonal_solve_matches_a_dense_solve():
    rng = np.random.default_rng(0)
    diag = 2.2 + rng.random((4, 7))
    rhs = rng.normal(size=(4, 7, 3))
    y = solve_tridiagonal(diag, -0.3, rhs)
    for i in range(4):
        a = np.diag(diag[i]) - 0.3 * (np.eye(7, k=1) + np.eye(7, k=-1))
        assert np.allclose(a @ y[i], rhs[i])


def test_match_takes_the_ribbon_that_runs_the_strands_way_and_ignores_far_ones():
    down, up = _line(0.001), _line(-0.001)[::-1]          # same distance, opposite directions
    far = _line(0.02)
    pts = np.concatenate([down, up, far])
    rib = RibbonPoints(pts, [0, 61, 122, 183], params=RibbonTermParams(weight=1.0))
    q = np.array([[0.0, 0.0, -0.03], [0.012, 0.0, -0.03]])
    tan = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, -1.0]])
    target, agree, dist = rib.match(q, tan)
    assert np.isclose(target[0, 0], 0.001) and np.isclose(agree[0], 1.0)
    assert np.isclose(dist[0], 0.001, atol=1e-7)
    assert agree[1] == 0.0 and np.array_equal(target[1], q[1])   # 8 mm from any ribbon


def test_m_step_pulls_points_onto_a_nearby_ribbon_and_weight_zero_is_eq7():
    g, f = _down_field()
    s = np.stack([np.zeros(32), np.zeros(32), np.linspace(0, -0.06, 32)], 1)[None]
    rib = RibbonPoints(_line(0.002), [0, 61], params=RibbonTermParams(weight=0.0))
    x0, _ = m_step(s, g, f, alpha_direction=0.1)
    xz, _ = m_step(s, g, f, alpha_direction=0.1, ribbons=rib)
    assert np.array_equal(x0, xz)
    rib.params = RibbonTermParams(weight=2.0)
    x, energy = m_step(s, g, f, alpha_direction=0.1, iterations=5, ribbons=rib)
    on = s[0, :, 2] < -0.012                        # points beside the ribbon
    assert np.all(x[0, on, 0] > 0.0008) and np.all(x[0, on, 0] < 0.002)
    assert np.array_equal(x[0, 0], s[0, 0])         # root fixed
    start = m_step_terms(s, s, g, f, 0.1, ribbons=rib)["total"]
    assert energy[0] < start[0]
    assert strand_ribbon_energy(x, rib)[0] < strand_ribbon_energy(s, rib)[0]


def test_the_frame_m_step_keeps_the_previous_strand_where_the_step_would_raise_the_energy():
    seq = swinging_sequence(n=12, k=16, frames=1)[0]
    grid, field = tangent_field(seq)
    rng = np.random.default_rng(1)
    target = resample_uniform(seq + rng.normal(0, 0.002, seq.shape))
    target[:, 0] = seq[:, 0]
    spread = np.full(len(seq), 1e-4)
    best, _ = m_step(target, grid, field, alpha_direction=0.1, iterations=20)
    prev = best.copy()
    prev[::2] = target[::2]                         # half the strands start far from optimal
    em = replace(EMParams(), m_iterations=1)
    inputs = SimpleNamespace(ribbons=None)
    have = np.ones(len(seq), bool)
    x, terms = _m_step_frame(inputs, 0, target, spread, seq[:, 0], prev, have, grid, field, em)
    assert terms["energy"] <= terms["before"] + 1e-15
    assert terms["kept"] > 0
    kept = np.all(x == prev, axis=(1, 2))
    assert kept.sum() == terms["kept"] and not kept[::2].any()
    total = m_step_terms(x, target, grid, field, 0.1)["total"] + spread
    assert np.isclose(total.sum(), terms["energy"])
    x2, t2 = _m_step_frame(inputs, 0, target, spread, seq[:, 0], prev, have, grid, field,
                           replace(em, descent=False))
    assert t2["kept"] == 0 and t2["energy"] >= terms["energy"]


def test_a_frame_stalls_when_its_step_gains_under_tolerance_of_its_energy():
    from dynhair.spacetime.steps import EMFrame, frame_stalled

    em = EMParams(tolerance=0.01, stop_change_m=0.001)
    def frame(before, energy, change):
        h = {"before": before, "energy": energy, "change": change, "converged": False}
        return EMFrame(np.zeros((1, 2, 3)), np.ones(1, bool), history=[h])
    assert frame_stalled(frame(1.0, 0.995, 0.005), em)          # gained 0.5 %
    assert not frame_stalled(frame(1.0, 0.9, 0.005), em)        # gained 10 %, moved 5 mm
    assert frame_stalled(frame(1.0, 0.9, 0.0005), em)           # moved under 1 mm
    assert not frame_stalled(EMFrame(np.zeros((1, 2, 3)), np.ones(1, bool)), em)   # S_0
