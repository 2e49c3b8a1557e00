"""Linking oriented points into isocurves."""

import numpy as np
import pytest

from dynhair.static.isocurves import (
    IsocurveParams,
    Isocurves,
    smooth_oriented_points,
    trace_isocurves,
)
from dynhair.static.points import OrientedPoints


def _noisy_samples(curve, per_mm=4, noise=5e-4, seed=0):
    """Points along a dense polyline (metres), ~per_mm per millimetre, random tangent signs."""
    rng = np.random.default_rng(seed)
    seg = np.linalg.norm(np.diff(curve, axis=0), axis=1)
    s = np.concatenate([[0], np.cumsum(seg)])
    u = np.sort(rng.uniform(0, s[-1], int(s[-1] * 1000 * per_mm)))
    p = np.stack([np.interp(u, s, curve[:, i]) for i in range(3)], 1)
    t = np.stack([np.interp(u, s[:-1] + 0.5 * seg, np.diff(curve[:, i]) / seg) for i in range(3)], 1)
    t *= rng.choice([-1.0, 1.0], len(u))[:, None]
    return OrientedPoints(p + rng.normal(0, noise / np.sqrt(3), p.shape), t, np.ones(len(u)))


def _distance_to(points, curve):
    from scipy.spatial import cKDTree

    return cKDTree(curve).query(points)[0]


def test_linking_recovers_a_helix_from_noisy_samples():
    a = np.linspace(0, 2 * np.pi, 4000)
    helix = np.stack([0.02 * np.cos(a), 0.02 * np.sin(a), 0.01 * a], 1)   # ~13 cm, r = 2 cm
    curves = trace_isocurves(_noisy_samples(helix))
    length = np.sum(np.linalg.norm(np.diff(helix, axis=0), axis=1))
    assert curves.num_curves <= 3
    assert curves.lengths().max() > 0.8 * length            # mostly one curve
    err = _distance_to(curves.points, helix)
    assert np.median(err) < 2e-4 and np.percentile(err, 95) < 5e-4   # noise was 0.5 mm RMS
    assert err.max() < 2e-3                                 # the ends, pulled by one side only
    steps = np.linalg.norm(np.diff(curves.points[curves.offsets[0]:curves.offsets[1]], axis=0), axis=1)
    assert np.allclose(np.median(steps), 1e-3, rtol=0.1)
    assert ((curves.confidence > 0) & (curves.confidence <= 1)).all()


def test_a_sharp_turn_cuts_the_curve():
    x = np.linspace(0, 0.03, 300)
    leg = np.stack([x, 0 * x, 0 * x], 1)
    corner = np.concatenate([leg, leg[-1] + np.stack([0 * x, x, 0 * x], 1)[1:]])    # 90° turn
    curves = trace_isocurves(_noisy_samples(corner, noise=3e-4, seed=1))
    assert curves.num_curves >= 2
    for c in range(curves.num_curves):
        p = curves.points[curves.offsets[c]:curves.offsets[c + 1]]
        d = (p[-1] - p[0]) / np.linalg.norm(p[-1] - p[0])
        # each piece is one straight leg: all of it within 2 mm of its chord's line
        off = (p - p[0]) - np.outer((p - p[0]) @ d, d)
        assert np.linalg.norm(off, axis=1).max() < 2e-3
    assert curves.lengths().sum() > 0.045


def test_outliers_make_no_curves():
    rng = np.random.default_rng(2)
    p = rng.uniform(0, 0.1, (3000, 3))
    t = rng.normal(size=(3000, 3))
    assert trace_isocurves(OrientedPoints(p, t, np.ones(3000))).lengths().sum() < 0.01
    smoothed, support = smooth_oriented_points(OrientedPoints(p, t, np.ones(3000)))
    assert len(smoothed) < 300 and len(support) == len(smoothed)


def test_parallel_lines_give_parallel_curves():
    x = np.linspace(0, 0.04, 400)
    pts = [_noisy_samples(np.stack([x, 0 * x + y, 0 * x], 1), noise=2e-4, seed=i)
           for i, y in enumerate((0.0, 0.004))]
    both = OrientedPoints(np.concatenate([p.points for p in pts]),
                          np.concatenate([p.tangents for p in pts]), np.ones(sum(map(len, pts))))
    curves = trace_isocurves(both)
    assert curves.num_curves == 2
    ys = sorted(np.median(curves.points[curves.offsets[c]:curves.offsets[c + 1], 1]) for c in range(2))
    assert np.allclose(ys, [0.0, 0.004], atol=5e-4)


def test_bad_input_is_refused():
    with pytest.raises(TypeError, match="OrientedPoints"):
        trace_isocurves(np.zeros((10, 3)))
    with pytest.raises(ValueError, match="NaN"):
        trace_isocurves(OrientedPoints([[np.nan, 0, 0]], [[1, 0, 0]], [1]))
    with pytest.raises(ValueError, match="isocurve parameters"):
        IsocurveParams(step_m=0)
    with pytest.raises(ValueError, match="offsets"):
        Isocurves(np.zeros((3, 3)), [0, 2], np.ones(3))
    assert trace_isocurves(OrientedPoints(np.zeros((0, 3)), np.zeros((0, 3)), [])).num_curves == 0
