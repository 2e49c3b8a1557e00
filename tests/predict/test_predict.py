"""§4.2 prediction along motion paths: single view, multi view, batching, root constraint."""

import numpy as np
import pytest

from dynhair.capture import Camera
from dynhair.evaluate.motion import point_to_curve_distance
from dynhair.evaluate.prediction import strand_crossing_paths
from dynhair.motion import PathIndex
from dynhair.predict.predict import PredictionParams, predict_strands, predict_strands_2d
from dynhair.predict.solve import solve_strands
from dynhair.predict.targets import collect_targets

W, H = 160, 120


def _index(frames_uv, w=W, h=H):
    """Oracle paths (row crossings of the strands, tracked) of F frames of (N, K, 2) strands."""
    return PathIndex.build(strand_crossing_paths(np.stack(frames_uv), w, h))


def _length(p):
    return np.linalg.norm(np.diff(p, axis=-2), axis=-1).sum(-1)


def test_straight_strand_translated_perpendicular_is_recovered():
    strand = np.stack([np.full(11, 50.0), np.linspace(20, 70, 11)], 1)[None]
    moved = strand + [3.0, 0.0]
    pred, support = predict_strands_2d(strand, 0, 1, _index([strand, moved]))
    assert support[0] >= 45
    assert np.abs(pred - moved).max() < 0.1


def test_negative_delta_reads_paths_backwards():
    strand = np.stack([np.full(11, 50.0), np.linspace(20, 70, 11)], 1)[None]
    moved = strand + [2.5, 0.0]
    pred, _ = predict_strands_2d(moved, 1, 0, _index([strand, moved]))
    assert np.abs(pred - strand).max() < 0.1


def test_barber_pole_motion_along_the_strand_does_not_drag_it():
    d = np.array([1.0, 1.0]) / np.sqrt(2)
    strand = (np.array([40.0, 20.0]) + np.linspace(0, 60, 13)[:, None] * d)[None]
    slid = strand + 5.0 * d                      # slides along itself: rows see no motion
    pred, support = predict_strands_2d(strand, 0, 1, _index([strand, slid]))
    assert support[0] > 30
    assert np.abs(pred - strand).max() < 0.1   # neither dragged sideways nor along


def test_length_is_preserved_under_rotation_and_sparse_paths():
    s = np.linspace(0, 1, 15)
    strand = np.stack([60 + 10 * np.sin(3 * s), 20 + 60 * s], 1)     # a gentle curve
    ang = np.radians(12.0)
    rot = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    moved = (strand - strand[0]) @ rot.T + strand[0] + [2.0, 0.0]
    index = _index([strand[None], moved[None]])
    pred, _ = predict_strands_2d(strand[None], 0, 1, index)
    np.testing.assert_allclose(_length(pred[0]), _length(strand), rtol=0.01)
    # on the moved curve (where along it is the barber-pole direction, seen only at the ends;
    # the root may overhang the curve's end by the unobservable slide)
    on_curve = point_to_curve_distance(pred[0], moved[None].astype(np.float32), np.zeros(15, np.int64))
    assert on_curve[1:].max() < 0.3
    # only the upper half has paths: the lower half keeps its shape and length
    hidden = np.ones((1, 15), bool)
    hidden[0, 8:] = False
    pred_half, _ = predict_strands_2d(strand[None], 0, 1, index, visible=hidden)
    np.testing.assert_allclose(_length(pred_half[0]), _length(strand), rtol=0.02)


def test_paper_literal_shrinking_is_avoided():
    # no rotation of rest shapes, same answer on a pure translation
    strand = np.stack([np.full(11, 50.0), np.linspace(20, 70, 11)], 1)[None]
    moved = strand + [3.0, 0.0]
    pred, _ = predict_strands_2d(strand, 0, 1, _index([strand, moved]),
                                 params=PredictionParams(rotate=False))
    assert np.abs(pred - moved).max() < 0.1


def test_fix_root_2d_holds_exactly():
    strand = np.stack([np.full(11, 50.0), np.linspace(20, 70, 11)], 1)[None]
    moved = strand + [3.0, 0.0]
    root = np.array([[51.25, 19.5]])
    pred, _ = predict_strands_2d(strand, 0, 1, _index([strand, moved]), fix_root=root)
    np.testing.assert_array_equal(pred[0, 0], root[0].astype(np.float32))
    # away from the (deliberately 1.75 px off-line) root the strand is on the moved line
    # x = 53, as near as the shape terms (α_len = α_Δ = 100) let the root's offset fade;
    # where along it the particles sit is the unobservable barber-pole direction
    assert np.abs(pred[0, 3:, 0] - 53.0).max() < 0.4
    assert np.abs(np.median(pred[0, 3:, 0]) - 53.0) < 0.05
    np.testing.assert_allclose(_length(pred[0]), _length(strand[0]), rtol=0.05)


def test_strand_without_paths_stays_put():
    strand = np.stack([np.full(5, 50.0), np.linspace(20, 40, 5)], 1)[None]
    far = strand + [60.0, 0.0]
    index = _index([far, far + [2.0, 0.0]])
    pred, support = predict_strands_2d(strand, 0, 1, index)
    assert support[0] == 0
    np.testing.assert_array_equal(pred, strand.astype(np.float32))


def test_collect_targets_finds_paths_within_radius_once_each():
    strand = np.stack([np.full(5, 50.0), np.linspace(20, 40, 5)], 1)[None]
    # a neighbour 1.5 px away (collected) and one 3 px away (not)
    near, far = strand + [1.5, 0.0], strand + [3.0, 0.0]
    both = np.concatenate([near, far])
    index = _index([both, both + [1.0, 0.0]])
    tg = collect_targets(strand, None, 0, 1, index, radius=2.0, spacing=0.5)
    rows = np.arange(20, 41)
    assert tg.counts[0] == len(rows) and len(np.unique(tg.path)) == len(rows)
    np.testing.assert_allclose(tg.anchor[:, 0], 51.5, atol=1e-5)
    # transported: the strand's own x (50) moved by the path's motion (+1)
    np.testing.assert_allclose(tg.target[:, 0], 51.0, atol=1e-5)


# ------------------------------------------------------------------------------ multi view
def _cameras():
    target = [0.0, 0.0, 0.0]
    return [Camera.look_at(eye, target, [0, -1, 0], W, H, 40.0)
            for eye in ([0, 0, -0.5], [0.4, 0.05, -0.3], [-0.35, -0.1, -0.35])]


def _strands3d(n=1, k=15, seed=0):
    rng = np.random.default_rng(seed)
    s = np.linspace(0, 1, k)[None, :, None]
    root = rng.uniform(-0.02, 0.02, (n, 1, 3)) + [0, -0.06, 0]
    bend = rng.uniform(-0.02, 0.02, (n, 1, 3))
    return root + 0.12 * s * np.array([0.2, 1.0, 0.1]) + bend * np.sin(3 * s)


def _rigid(strands, deg=4.0, shift=(0.003, 0.0, -0.002)):
    a = np.radians(deg)
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    c = strands.reshape(-1, 3).mean(0)
    return (strands - c) @ R.T + c + np.asarray(shift)


def _indices(cams, frames):
    out = []
    for c in cams:
        uv = [c.project(f.reshape(-1, 3))[0].reshape(*f.shape[:2], 2) for f in frames]
        out.append(_index(uv))
    return out


def test_multi_view_rigid_motion_recovered_within_1mm():
    cams = _cameras()
    s0 = _strands3d()
    s1 = _rigid(s0)
    pred, support = predict_strands(s0, 0, 1, cams, _indices(cams, [s0, s1]))
    assert support[0] > 100
    err = np.linalg.norm(pred - s1, axis=2)
    assert err.max() < 1e-3, err.max()
    assert np.linalg.norm(s0 - s1, axis=2).mean() > 3e-3      # it did have to move


def test_multi_view_root_constraint_holds_exactly():
    cams = _cameras()
    s0 = _strands3d()
    s1 = _rigid(s0)
    root = s1[:, 0] + [0.0005, 0.0, 0.0]
    pred, _ = predict_strands(s0, 0, 1, cams, _indices(cams, [s0, s1]), fix_root=root)
    np.testing.assert_array_equal(pred[:, 0], root.astype(np.float32))
    assert np.linalg.norm(pred - s1, axis=2)[0, 3:].max() < 1.5e-3
    kept, _ = predict_strands(s0, 0, 1, cams, _indices(cams, [s0, s1]), fix_root=True)
    np.testing.assert_array_equal(kept[:, 0], s0[:, 0].astype(np.float32))


def test_multi_view_preserves_3d_length():
    cams = _cameras()
    s0 = _strands3d()
    s1 = _rigid(s0, deg=8.0)
    pred, _ = predict_strands(s0, 0, 1, cams, _indices(cams, [s0, s1]))
    np.testing.assert_allclose(_length(pred), _length(s0), rtol=0.01)


def _curled(strands, deg=25.0):
    """Each edge turned about z by an angle growing from 0 at the root to ``deg`` at the tip:
    the strand bends (not rigidly) and keeps every segment length."""
    e = np.diff(strands, axis=1)
    a = np.radians(deg) * np.linspace(0, 1, e.shape[1])
    c, s = np.cos(a)[None, :], np.sin(a)[None, :]
    turned = np.stack([c * e[..., 0] - s * e[..., 1], s * e[..., 0] + c * e[..., 1], e[..., 2]], -1)
    return np.concatenate([strands[:, :1], strands[:, :1] + np.cumsum(turned, axis=1)], axis=1)


def test_restoring_lengths_keeps_a_bent_strand_from_stretching_along_itself():
    # many paths pull the strand into its new shape; E_len alone is soft, so it stretches and
    # its tip drifts along it — restoring the lengths at t takes that drift back
    cams = _cameras()
    s0 = _strands3d(n=4, seed=2)
    s1 = _curled(s0)
    np.testing.assert_allclose(_length(s1), _length(s0), rtol=1e-9)
    idx = _indices(cams, [s0, s1])
    kw = dict(coherence_sigma=0, density_cap=0, robust_px=0)
    soft, _ = predict_strands(s0, 0, 1, cams, idx, params=PredictionParams(**kw, restore_lengths=False),
                              fix_root=s1[:, 0])
    hard, _ = predict_strands(s0, 0, 1, cams, idx, params=PredictionParams(**kw), fix_root=s1[:, 0])
    np.testing.assert_allclose(_length(hard), _length(s0), rtol=1e-5)
    assert np.abs(_length(soft) / _length(s0) - 1).max() > 0.005       # it did stretch
    err = lambda p: np.linalg.norm(p - s1, axis=2).mean()
    assert err(hard) < 0.7 * err(soft), (err(hard), err(soft))


def test_visibility_drops_views():
    cams = _cameras()
    s0 = _strands3d()
    s1 = _rigid(s0)
    idx = _indices(cams, [s0, s1])
    vis = np.zeros((3, 1, s0.shape[1]), bool)
    _, none = predict_strands(s0, 0, 1, cams, idx, vis)
    vis[0] = True
    _, one = predict_strands(s0, 0, 1, cams, idx, vis)
    _, every = predict_strands(s0, 0, 1, cams, idx)
    assert none[0] == 0 and 0 < one[0] < every[0]


def test_batched_equals_per_strand_loop():
    cams = _cameras()
    s0 = _strands3d(n=20, seed=3)
    s1 = _rigid(s0, deg=3.0) + 0.002 * np.sin(np.linspace(0, 3, 15))[None, :, None]
    idx = _indices(cams, [s0, s1])
    alone = PredictionParams(coherence_sigma=0)       # the per-strand solve, no coupling
    batch, sup = predict_strands(s0, 0, 1, cams, idx, params=alone)
    for i in range(20):
        one, sup_i = predict_strands(s0[i:i + 1], 0, 1, cams, idx, params=alone)
        assert sup_i[0] == sup[i]
        np.testing.assert_allclose(one[0], batch[i], atol=1e-6)


def test_coherence_moves_an_unsupported_strand_with_its_neighbours():
    cams = _cameras()
    s0 = _strands3d(n=12, seed=5)
    s1 = _rigid(s0, deg=2.0, shift=(0.004, 0.0, 0.0))
    idx = _indices(cams, [s0, s1])
    vis = np.ones((3, 12, s0.shape[1]), bool)
    vis[:, 0] = False                                  # strand 0 is hidden in every view
    alone, sup = predict_strands(s0, 0, 1, cams, idx, vis, PredictionParams(coherence_sigma=0))
    assert sup[0] == 0 and np.array_equal(alone[0], s0[0].astype(np.float32))
    together, _ = predict_strands(s0, 0, 1, cams, idx, vis, PredictionParams(coherence_sigma=0.02))
    before = np.linalg.norm(s0[0] - s1[0], axis=1).mean()
    after = np.linalg.norm(together[0] - s1[0], axis=1).mean()
    assert after < 0.5 * before, (before, after)
    np.testing.assert_allclose(_length(together), _length(s0), rtol=1e-5)


def _head_motion(deg=3.0, shift=(0.002, -0.001, 0.0)):
    a = np.radians(deg)
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    return R, np.asarray(shift, np.float64)


def test_parts_no_two_views_see_move_with_the_head():
    # wind on a moving head: the visible hair is blown 4 mm further, the hair that no two
    # views see moves with the head only; its neighbours' motion would be wrong for it
    cams = _cameras()
    s0 = _strands3d(n=12, seed=5)
    R, T = _head_motion()
    head = s0 @ R.T + T
    along = np.linspace(0, 1, s0.shape[1])[None, :, None]
    s1 = head + along * [0.004, 0.0, 0.0]              # (roots stay on the head)
    s1[:2] = head[:2]
    vis = np.ones((3, 12, s0.shape[1]), bool)
    vis[:, 0] = False                                  # strand 0: no view sees it
    vis[1:, 1] = False                                 # strand 1: one view only
    idx = _indices(cams, [s0, s1])
    # head_driven=0: always with the head (by default not when the head moves the hair as
    # much as this; next test)
    p = PredictionParams(coherence_sigma=0.02, head_driven=0.0)
    out, sup = predict_strands(s0, 0, 1, cams, idx, vis, p, fix_root=head[:, 0], head_motion=(R, T))
    assert sup[0] == 0 and sup[1] > 0
    np.testing.assert_allclose(out[:2], head[:2], atol=1e-6)
    assert np.linalg.norm(out[2:] - s1[2:], axis=2).mean() < 1e-3     # the seen hair is blown
    from dataclasses import replace
    filled, _ = predict_strands(s0, 0, 1, cams, idx, vis, replace(p, min_views_located=0),
                                fix_root=head[:, 0], head_motion=(R, T))
    assert np.linalg.norm(filled[0] - head[0], axis=1).mean() > 1e-3  # dragged by the gust
    with pytest.raises(ValueError, match="head_motion"):
        predict_strands(s0, 0, 1, cams, idx, vis, p, head_motion=np.eye(3))


def test_unseen_parts_follow_the_head_only_where_the_head_does_not_drive_the_hair():
    cams = _cameras()
    s0 = _strands3d(n=12, seed=5)
    vis = np.ones((3, 12, s0.shape[1]), bool)
    vis[:, 0] = False                                  # strand 0: no view sees it
    p = PredictionParams(coherence_sigma=0.02)
    # wind on a still head: the seen hair is blown, the unseen strand stays where it is
    along = np.linspace(0, 1, s0.shape[1])[None, :, None]
    blown = s0 + along * [0.004, 0.0, 0.0]
    blown[0] = s0[0]
    still = (np.eye(3), np.zeros(3))
    out, _ = predict_strands(s0, 0, 1, cams, _indices(cams, [s0, blown]), vis, p,
                             fix_root=s0[:, 0], head_motion=still)
    np.testing.assert_allclose(out[0], s0[0], atol=1e-6)
    # a moving head, the hair lagging it (moving half as far): the unseen strand lags with
    # its seen neighbours instead of jumping with the head
    R, T = _head_motion()
    head = s0 @ R.T + T
    lag = 0.5 * (s0 + head)
    out, _ = predict_strands(s0, 0, 1, cams, _indices(cams, [s0, lag]), vis, p,
                             fix_root=lag[:, 0], head_motion=(R, T))
    err = np.linalg.norm(out[0] - lag[0], axis=1).mean()
    assert err < 0.5 * np.linalg.norm(head[0] - lag[0], axis=1).mean()


def test_held_root_of_a_strand_without_paths_is_held():
    cams = _cameras()
    s0 = _strands3d(n=3, seed=1)
    s1 = _rigid(s0)
    vis = np.ones((3, 3, s0.shape[1]), bool)
    vis[:, 0] = False
    roots = s1[:, 0]
    out, sup = predict_strands(s0, 0, 1, cams, _indices(cams, [s0, s1]), vis,
                               PredictionParams(coherence_sigma=0), fix_root=roots)
    assert sup[0] == 0
    np.testing.assert_array_equal(out[:, 0], roots.astype(np.float32))


def test_coherence_reduces_error_from_noisy_paths():
    from dynhair.motion import MotionPaths

    cams = _cameras()
    s0 = _strands3d(n=40, seed=7)
    s1 = _rigid(s0, deg=3.0)
    rng = np.random.default_rng(0)
    idx = []
    for c in cams:
        uv = [c.project(f.reshape(-1, 3))[0].reshape(*f.shape[:2], 2) for f in (s0, s1)]
        mp = strand_crossing_paths(np.stack(uv), W, H)
        keep = np.repeat(rng.random(mp.num_paths) < 0.1, mp.lengths())     # sparse, like traced paths
        x = mp.x[keep] + rng.normal(0, 0.4, keep.sum()).astype(np.float32)  # and noisy
        path = np.cumsum(np.r_[0, np.diff(mp.path[keep])] != 0)
        idx.append(PathIndex.build(MotionPaths(path, mp.slice[keep], mp.t[keep], x, mp.confidence[keep],
                                               "horizontal", W, H, 2)))
    err = {}
    for sigma in (0.0, 0.01):
        pred, _ = predict_strands(s0, 0, 1, cams, idx, params=PredictionParams(coherence_sigma=sigma))
        err[sigma] = np.linalg.norm(pred - s1, axis=2).mean()
    assert err[0.01] < 0.8 * err[0.0], err


def test_solver_rejects_bad_shapes_and_inputs():
    with pytest.raises(ValueError, match="N, K >= 2"):
        solve_strands(np.zeros((2, 1, 2)), np.zeros(3, np.int64), np.zeros(0), np.zeros((0, 2)))
    with pytest.raises(ValueError, match=r"\(N, K >= 2, 3\)"):
        predict_strands(np.zeros((4, 5, 2)), 0, 1, _cameras(), [None] * 3)
    with pytest.raises(ValueError, match="NaN"):
        predict_strands_2d(np.full((1, 3, 2), np.nan), 0, 1, None)
    cams = _cameras()
    s0 = _strands3d()
    with pytest.raises(ValueError, match="visibility must be"):
        predict_strands(s0, 0, 1, cams, _indices(cams, [s0, s0]), np.ones((2, 1, 15), bool))
    with pytest.raises(ValueError, match="fix_root"):
        predict_strands(s0, 0, 1, cams, _indices(cams, [s0, s0]), fix_root=np.zeros((2, 3)))


def _column_index(frames_uv, w=W, h=H):
    """Oracle paths of column slices."""
    return PathIndex.build(strand_crossing_paths(np.stack(frames_uv), w, h, direction="vertical"))


def test_slices_are_chosen_by_the_strands_orientation():
    flat = np.stack([np.linspace(20, 80, 11), np.full(11, 40.3)], 1)[None]      # lifted hair
    flat_moved = flat + [0.0, 2.0]
    rows, cols = _index([flat, flat_moved]), _column_index([flat, flat_moved])
    pred, support = predict_strands_2d(flat, 0, 1, [rows, cols])
    assert support[0] >= 40                                   # the column paths cross it
    assert np.abs(pred[0, :, 1] - 42.3).max() < 0.05
    _, rows_only = predict_strands_2d(flat, 0, 1, [rows])
    assert rows_only[0] == 0                                  # rows run along it: nothing
    steep = np.stack([np.linspace(47.5, 52.5, 11), np.linspace(20, 70, 11)], 1)[None]
    steep_moved = steep + [0.0, 2.0]                          # columns cross it in both frames
    both = [_index([steep, steep_moved]), _column_index([steep, steep_moved])]
    _, chosen = predict_strands_2d(steep, 0, 1, both)
    _, rows_alone = predict_strands_2d(steep, 0, 1, both[:1])
    assert chosen[0] == rows_alone[0] > 0                     # its columns are not asked
    from dynhair.predict.targets import collect_targets
    every = collect_targets(steep, None, 0, 1, both, select_slices=False)
    assert every.counts[0] > chosen[0]


def test_solve_starts_from_and_stays_at_the_prior_where_nothing_is_seen():
    s0 = _strands3d(n=2, seed=4)
    R, T = _head_motion()
    prior = s0 @ R.T + T
    cams = _cameras()
    from dynhair.predict.solve import pack_cameras
    offsets = np.zeros(3, np.int64)                    # no targets at all
    out, iters = solve_strands(s0, offsets, np.zeros(0, np.int64), np.zeros((0, 2)),
                               pack_cameras(cams), np.full(2, 500.0), prior=prior, alpha_stay=0.1)
    np.testing.assert_array_equal(out, prior)
    assert iters.tolist() == [0, 0]
    with pytest.raises(ValueError, match="prior"):
        solve_strands(s0, offsets, np.zeros(0, np.int64), np.zeros((0, 2)), pack_cameras(cams),
                      prior=prior[:1])
