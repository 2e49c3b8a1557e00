import numpy as np
import pytest
from scipy.spatial import cKDTree

from dynhair.evaluate.geometry import polyline_tangents
from dynhair.static.ribbons import Ribbons, read_ribbons, write_ribbons
from dynhair.synth.gt_ribbons import gt_ribbons


def _strands(rng, n=40, k=20):
    steps = np.cumsum(rng.normal(0, 0.2, (n, k - 1, 3)), axis=1) + [0, 0, -3]
    steps *= 0.01 / np.linalg.norm(steps, axis=-1, keepdims=True)
    roots = rng.uniform(-0.05, 0.05, (n, 1, 3))
    return np.concatenate([roots, roots + np.cumsum(steps, axis=1)], 1)


def test_format_and_only_hair_two_views_see(tmp_path):
    rng = np.random.default_rng(0)
    s = _strands(rng)
    seen = rng.integers(0, 4, s.shape[:2])
    p, o, r, c = gt_ribbons(s, seen, np.random.default_rng(1), noise_m=0.0)
    assert p.dtype == np.float32 and o.dtype == np.int64 and r.dtype == np.int32
    assert c.dtype == np.float32 and len(c) == len(p) and o[0] == 0 and o[-1] == len(p)
    assert len(r) == len(o) - 1 and np.all(np.diff(o) >= 2) and r.min() == 0
    pts = s.reshape(-1, 3)
    is_seen = (seen >= 2).ravel()
    dist_seen, _ = cKDTree(pts[is_seen]).query(p)
    # each ribbon point lies within half a GT segment (5 mm) of a seen GT vertex
    assert dist_seen.max() <= 0.0051
    # pieces are at most piece_m long (+ one spacing) and ordered root → tip
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    inside = np.ones(len(seg), bool)
    inside[o[1:-1] - 1] = False
    cum = np.concatenate([[0], np.cumsum(np.where(inside, seg, 0))])
    assert (cum[o[1:] - 1] - cum[o[:-1]]).max() <= 0.03 + 0.0011
    gt_tan = polyline_tangents(pts, np.arange(len(s) + 1) * s.shape[1])
    _, j = cKDTree(pts).query(p)
    t = polyline_tangents(p, o)
    assert np.median((t * gt_tan[j]).sum(1)) > 0.95               # directed like the GT
    (tmp_path / "f0000").mkdir()
    write_ribbons(tmp_path / "f0000" / "ribbons.npz", Ribbons(p, o, r, c))
    rb = read_ribbons(tmp_path / "f0000" / "ribbons.npz")
    back = (rb.points, rb.offsets, rb.ribbon, rb.confidence)
    for a, b in zip(back, (p, o, r, c), strict=True):
        np.testing.assert_array_equal(a, b)


def test_noise_is_about_a_millimetre_and_keeps_directions():
    rng = np.random.default_rng(3)
    s = _strands(rng, n=100)
    seen = np.full(s.shape[:2], 3)
    p0, o0, _, _ = gt_ribbons(s, seen, np.random.default_rng(4), noise_m=0.0)
    p1, o1, _, _ = gt_ribbons(s, seen, np.random.default_rng(4), noise_m=0.001)
    np.testing.assert_array_equal(o0, o1)
    err = np.linalg.norm(p1 - p0, axis=1)
    assert 0.0006 < np.sqrt((err ** 2).mean()) < 0.0014
    cos = (polyline_tangents(p0, o0) * polyline_tangents(p1, o1)).sum(1)
    assert np.median(cos) > np.cos(np.radians(5))


def test_nothing_seen_gives_empty_ribbons_and_bad_input_is_refused():
    s = _strands(np.random.default_rng(5), n=3)
    p, o, r, c = gt_ribbons(s, np.ones(s.shape[:2], int), np.random.default_rng(0))
    assert p.shape == (0, 3) and o.tolist() == [0] and len(r) == 0
    with pytest.raises(ValueError, match="seen_by"):
        gt_ribbons(s, np.ones((3, 2)), np.random.default_rng(0))
