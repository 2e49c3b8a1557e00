"""The §4.2 solver converges: its energy falls at every accepted step, its steps shrink, it
stops before ``max_iter``, and a warm start near the solution needs fewer iterations."""

import numpy as np

from dynhair.capture import Camera
from dynhair.predict.predict import PredictionParams, predict_strands
from dynhair.predict.solve import pack_cameras, solve_strands


def _rotated_strand_targets(noise_px=0.3, seed=0):
    """A curved 2D strand (21 particles) rotated by 10° and shifted, seen through noisy
    row-crossing targets on the moved curve, plus a few outliers."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0, 1, 21)
    strand = np.stack([60 + 8 * np.sin(3 * s), 20 + 60 * s], 1)
    ang = np.radians(10.0)
    rot = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    moved = (strand - strand[10]) @ rot.T + strand[10] + [3.0, 1.0]
    dense = np.concatenate([np.linspace(moved[i], moved[i + 1], 4, endpoint=False)
                            for i in range(20)])
    target = dense + rng.normal(0, noise_px, dense.shape)
    target = np.concatenate([target, moved[[3, 9, 15]] + [8.0, -6.0]])     # outliers
    return strand[None], moved, target


def _solve(strand, target, start=None, max_iter=30):
    return solve_strands(strand, np.array([0, len(target)]), np.zeros(len(target), np.int64),
                         target, alpha_len=100, alpha_lap=100, alpha_stay=0.1, robust=0.5,
                         density_cap=0.25, max_iter=max_iter, ftol=1e-6, start=start,
                         history=True)


def test_energy_falls_at_every_step_and_the_steps_shrink():
    strand, moved, target = _rotated_strand_targets()
    out, iters, hist = _solve(strand, target)
    E, step, stage = hist["energy"][0], hist["step"][0], hist["stage"][0]
    n = int(np.isfinite(E).sum())
    assert 2 < n and iters[0] < 30                       # converged before max_iter
    same = stage[1:n] == stage[:n - 1]
    assert np.all(np.diff(E[:n])[same] < 0)              # monotone within each robust stage
    moving = step[:n - 1][step[:n - 1] > 0]
    assert moving[-1] < 0.05 * moving[0]                 # the steps shrink
    assert np.abs(out[0] - moved).mean() < 0.3           # and it found the moved strand


def test_warm_start_near_the_solution_converges_in_fewer_iterations():
    strand, moved, target = _rotated_strand_targets()
    cold, cold_it, _ = _solve(strand, target)
    rng = np.random.default_rng(1)
    start = cold + rng.normal(0, 0.5, cold.shape)
    warm, warm_it, _ = _solve(strand, target, start=start)
    assert warm_it[0] < cold_it[0]
    assert np.abs(warm - moved).mean() <= np.abs(cold - moved).mean() + 0.05


def test_a_step_that_raises_the_energy_is_never_taken_with_tiny_damping():
    # plain least squares, a fixed point far from the targets: every accepted step must
    # lower the energy even when the undamped Gauss–Newton step overshoots
    strand, _, target = _rotated_strand_targets(noise_px=1.0, seed=3)
    out, _, hist = solve_strands(strand, np.array([0, len(target)]),
                                 np.zeros(len(target), np.int64), target, alpha_len=1,
                                 alpha_lap=1, damping=1e-9, max_iter=20, ftol=1e-9,
                                 history=True)
    E = hist["energy"][0]
    E = E[np.isfinite(E)]
    assert len(E) > 2 and np.all(np.diff(E) < 0)


def test_multi_view_energy_is_monotone_and_start_is_used():
    rng = np.random.default_rng(0)
    cams = [Camera.look_at([0.7 * np.sin(a), 0.0, -0.7 * np.cos(a)], [0, 0, 0], [0, -1, 0],
                           160, 120, 40.0) for a in (-0.6, 0.0, 0.7)]
    s = np.linspace(0, 1, 9)[:, None]
    strand = np.hstack([0.02 * np.sin(3 * s), 0.1 * s - 0.05, 0.01 * s])[None]
    moved = strand + [0.004, 0.0, 0.002]
    offsets, views, targets = [0], [], []
    for v, cam in enumerate(cams):
        dense = np.concatenate([np.linspace(moved[0, i], moved[0, i + 1], 5, endpoint=False)
                                for i in range(8)])
        uv = cam.project(dense)[0] + rng.normal(0, 0.2, (len(dense), 2))
        views += [v] * len(uv)
        targets.append(uv)
    target = np.concatenate(targets)
    offsets = np.array([0, len(target)])
    scale = np.array([40.0 * 160 / 36 / 0.7 * 1.0])
    kw = dict(cameras=pack_cameras(cams), scale=scale, alpha_len=100, alpha_lap=100,
              alpha_stay=0.1, robust=0.5, density_cap=0.25, max_iter=30, ftol=1e-6,
              history=True)
    out, iters, hist = solve_strands(strand, offsets, np.array(views), target, **kw)
    E, stage = hist["energy"][0], hist["stage"][0]
    n = int(np.isfinite(E).sum())
    assert np.all(np.diff(E[:n])[stage[1:n] == stage[:n - 1]] < 0)
    assert iters[0] < 30
    # closer than no motion (4.5 mm; what is left is mostly the slide along the strand
    # that no row crossing sees)
    assert np.linalg.norm(out[0] - moved[0], axis=1).mean() < 0.5 * 0.0045
    warm, warm_it, _ = solve_strands(strand, offsets, np.array(views), target, start=out, **kw)
    assert warm_it[0] <= 2 and np.abs(warm - out).max() < 1e-4


def test_predict_strands_start_must_match_and_reports_solver_info():
    strand = np.zeros((2, 5, 3))
    strand[..., 2] = np.linspace(0.5, 0.6, 5)
    cam = Camera.look_at([0, 0, 0], [0, 0, 1], [0, -1, 0], 64, 48, 40.0)
    from dynhair.evaluate.prediction import strand_crossing_paths
    from dynhair.motion import PathIndex

    uv = cam.project(strand.reshape(-1, 3))[0].reshape(2, 5, 2)
    idx = PathIndex.build(strand_crossing_paths(np.stack([uv, uv + [1.0, 0]]), 64, 48))
    info = {}
    out, sup = predict_strands(strand, 0, 1, [cam], [idx], params=PredictionParams(),
                               start=strand + 0.001, solver_info=info)
    assert set(info) >= {"iterations", "energy", "step", "stage"}
    assert info["iterations"].shape == (2,)
    try:
        predict_strands(strand, 0, 1, [cam], [idx], start=strand[:1])
    except ValueError as e:
        assert "start" in str(e)
    else:
        raise AssertionError("a start of the wrong shape was accepted")


def test_kabsch_rotation_energy_is_monotone_and_stops_on_its_decrease():
    # R re-fitted (Kabsch) at every trial point, PredictionParams' default: the energy is a
    # function of X alone, every accepted step lowers it, and the relative-decrease test stops
    # the solve before max_iter
    strand, moved, target = _rotated_strand_targets()
    out, iters, hist = solve_strands(strand, np.array([0, len(target)]),
                                     np.zeros(len(target), np.int64), target, alpha_len=100,
                                     alpha_lap=100, alpha_stay=0.1, robust=0.5, density_cap=0.25,
                                     max_iter=30, ftol=1e-3, kabsch=True, history=True)
    E, stage = hist["energy"][0], hist["stage"][0]
    n = int(np.isfinite(E).sum())
    assert 2 < n and iters[0] < 30
    same = stage[1:n] == stage[:n - 1]
    assert np.all(np.diff(E[:n])[same] < 0)
    assert np.abs(out[0] - moved).mean() < 0.5


def test_pruned_closest_point_search_equals_the_scan_of_every_segment():
    from dynhair.predict.solve import _CHUNK, _chunk_boxes, _closest_exact, _closest_on_polyline

    rng = np.random.default_rng(4)
    for K in (2, 3, 5, 9, 25):
        q = np.cumsum(rng.normal(0, 3, (K, 2)), 0)            # a wiggly polyline, pixels
        boxes = np.empty(((K - 2) // _CHUNK + 1, 4))
        _chunk_boxes(q, K, boxes)
        for _ in range(50):
            p = q[rng.integers(K)] + rng.normal(0, 6, 2)
            full, pruned = np.empty(3), np.empty(3)
            _closest_on_polyline(q, K, p[0], p[1], full, -1)
            _closest_exact(q, K, p[0], p[1], boxes, int(rng.integers(K - 1)), pruned)
            assert pruned[0] == full[0] and pruned[1] == full[1] and pruned[2] == full[2]
