"""PathIndex queries agree with brute force."""

import numpy as np
import pytest

from dynhair.motion.index import PathIndex
from dynhair.motion.paths import MotionPaths


def random_paths(rng, direction, n_paths=300, W=60, H=40, T=20):
    items = []
    extent = H if direction == "horizontal" else W
    along = W if direction == "horizontal" else H
    for _ in range(n_paths):
        length = int(rng.integers(2, 10))
        t0 = int(rng.integers(0, T - length + 1))
        start = rng.uniform(0, along - 1)
        items.append((int(rng.integers(0, extent)), t0,
                      np.clip(start + np.cumsum(rng.normal(0, 1, length)), 0, along - 1)))
    return MotionPaths.from_lists(items, direction=direction, width=W, height=H, num_frames=T)


def brute(paths, x, y, t, r, deltas):
    xy = paths.image_xy()
    nearest, dist, all_matches = [], [], []
    for qx, qy, qt in zip(x, y, t):
        at = np.flatnonzero(paths.t == qt)
        d = np.hypot(xy[at, 0] - qx, xy[at, 1] - qy)
        ok = at[d <= r]
        all_matches.append(set(paths.path[ok].tolist()))
        if len(ok):
            k = at[np.argmin(d)]
            nearest.append(k)
            dist.append(d.min())
        else:
            nearest.append(-1)
            dist.append(np.inf)
    return np.array(nearest), np.array(dist), all_matches


@pytest.mark.parametrize("direction", ["horizontal", "vertical"])
def test_queries_match_brute_force(direction):
    rng = np.random.default_rng(11)
    paths = random_paths(rng, direction)
    index = PathIndex.build(paths)
    P = 400
    x, y = rng.uniform(-2, 62, P), rng.uniform(-2, 42, P)
    t = rng.integers(-1, 21, P)
    deltas = (-3, -1, 1, 2)
    q = index.query(x, y, t, deltas=deltas, radius=2.0)
    near, dist, matches = brute(paths, x, y, t, 2.0, deltas)
    assert np.array_equal(q.found, near >= 0)
    np.testing.assert_allclose(q.offset[q.found], dist[near >= 0], rtol=1e-5)
    assert np.array_equal(q.nearest_path[q.found], paths.path[near[near >= 0]])
    xy = paths.image_xy()
    for i in np.flatnonzero(q.found):
        s = q.sample[i]
        p = paths.path[s]
        np.testing.assert_allclose(q.anchor[i], xy[s])
        for j, dlt in enumerate(deltas):
            hit = np.flatnonzero((paths.path == p) & (paths.t == t[i] + dlt))
            if len(hit):
                np.testing.assert_allclose(q.positions[i, j], xy[hit[0]])
            else:
                assert np.all(np.isnan(q.positions[i, j]))
    assert np.all(np.isnan(q.positions[~q.found]))
    m = index.query_all(x, y, t, deltas=deltas, radius=2.0)
    for i in range(P):
        a, b = m.offsets[i], m.offsets[i + 1]
        assert set(m.path[a:b].tolist()) == matches[i]
        assert np.all(np.diff(m.distance[a:b]) >= 0)  # nearest first
        if b > a:
            assert m.sample[a] == q.sample[i] or m.distance[a] == pytest.approx(q.offset[i])
    assert m.positions.shape == (m.offsets[-1], len(deltas), 2)
    assert np.array_equal(m.query_of(), np.repeat(np.arange(P), np.diff(m.offsets)))


def test_empty_index_and_shapes():
    paths = MotionPaths.empty(width=10, height=10, num_frames=5)
    q = PathIndex.build(paths).query(np.array([1.0, 2.0]), np.array([1.0, 2.0]), 0)
    assert q.nearest_path.tolist() == [-1, -1] and q.positions.shape == (2, 6, 2)
    with pytest.raises(ValueError, match="same length"):
        PathIndex.build(paths).query([1.0], [1.0, 2.0], [0, 0])


def test_nearest_reaching_skips_a_nearer_path_that_ends():
    # row 5: path 0 at x = 10.2 ends at frame 2; path 1 at x = 11.5 goes on to frame 5
    paths = MotionPaths.from_lists([(5, 0, [10.0, 10.1, 10.2]), (5, 0, [11.0, 11.2, 11.5, 11.8, 12.1, 12.4])],
                                   width=32, height=16, num_frames=6)
    m = PathIndex.build(paths).query_all([10.3, 20.0], [5.0, 5.0], [2, 2], deltas=(-1, 1, 3), radius=2.0)
    pick = m.nearest_reaching()
    assert pick.shape == (2, 3) and np.all(pick[1] == -1)          # nothing near x = 20
    assert m.path[pick[0, 0]] == 0                                  # both reach t - 1: the nearer
    assert m.path[pick[0, 1]] == 1 and m.path[pick[0, 2]] == 1     # only path 1 reaches t + 1, t + 3
    np.testing.assert_allclose(m.positions[pick[0, 2], 2], [12.4, 5.0])
