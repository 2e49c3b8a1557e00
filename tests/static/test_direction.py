"""Direction of growth: the minimum cut over touching ribbons."""

import numpy as np
import pytest

from dynhair.static.direction import (
    DirectionParams,
    RibbonsConfig,
    build_ribbons,
    orient_ribbons,
    reverse_curves,
    solve_directions,
)
from dynhair.static.isocurves import Isocurves
from dynhair.static.points import OrientedPoints
from dynhair.static.ribbons import curve_contacts


def test_the_cut_flips_a_weakly_wrong_ribbon_between_two_right_ones():
    a, b = np.array([0, 1]), np.array([1, 2])
    flip, energy, unary, flipped, frustrated = solve_directions([2.0, -0.3, 2.0], a, b, [1.0, 1.0])
    assert flip.tolist() == [False, False, False] and flipped == 1 and frustrated == 0
    assert energy == pytest.approx(0.3) and unary == pytest.approx(2.0)
    # a strong unary wins over its neighbours
    flip, energy, *_ = solve_directions([2.0, -5.0, 2.0], a, b, [1.0, 1.0])
    assert flip.tolist() == [False, True, False] and energy == pytest.approx(2.0)
    # brute force agrees on a random graph
    rng = np.random.default_rng(0)
    ev = rng.normal(size=8)
    a, b = np.triu_indices(8, 1)
    sel = rng.random(len(a)) < 0.4
    a, b, w = a[sel], b[sel], rng.uniform(0, 1, sel.sum())
    flip, energy, *_ = solve_directions(ev, a, b, w)
    labels = (np.arange(256)[:, None] >> np.arange(8)) & 1
    cost = (np.where(labels, np.maximum(0, ev), np.maximum(0, -ev)).sum(1)
            + ((labels[:, a] != labels[:, b]) * w).sum(1))
    assert energy == pytest.approx(cost.min(), abs=1e-3)


def test_orientation_of_ribbons_from_the_scalp_and_their_contacts():
    # three pieces of one hanging wisp, end to end; the middle one stored tip -> root and lying
    # where the scalp cue is weak (its own evidence points the wrong way, a little)
    z = np.linspace(0, -0.02, 21)
    piece = lambda z0: np.stack([np.zeros(21), np.zeros(21), z + z0], 1)  # noqa: E731
    pts = np.concatenate([piece(0), piece(-0.021)[::-1], piece(-0.042)])
    c = Isocurves(pts, [0, 21, 42, 63], np.ones(63))
    con = curve_contacts(c.points, c.offsets)
    weak = DirectionParams(scalp_weight=1.0, head_weight=0, gravity_weight=0, pair_weight=20)
    # a root close to the middle piece's upper end makes its evidence wrong
    roots = np.array([[0, 0, 0.005], [0.0045, 0, -0.032]])
    res = orient_ribbons(c, np.arange(3), np.ones(3), con, roots=roots, params=weak)
    assert res.curve_sign.tolist() == [1, -1, 1]
    alone = orient_ribbons(c, np.arange(3), np.ones(3), con, roots=roots,
                           params=DirectionParams(head_weight=0, gravity_weight=0, pair_weight=0))
    assert alone.curve_sign.tolist() != [1, -1, 1]        # without contacts it went wrong
    assert res.flipped >= 1 and res.energy <= res.unary_energy


def test_build_ribbons_orders_a_hanging_wisp_root_to_tip():
    rng = np.random.default_rng(3)
    n = 3000
    z = rng.uniform(-0.08, 0, n)
    x = rng.choice([0.0, 0.002, 0.004], n)
    p = np.stack([x, 0.1 + 0.0 * z, z], 1) + rng.normal(0, 3e-4, (n, 3))
    t = np.tile([0, 0, 1.0], (n, 1)) * rng.choice([-1, 1], (n, 1))
    r, info = build_ribbons(OrientedPoints(p, t, np.ones(n)), roots=[[0.002, 0.1, 0.01]],
                            config=RibbonsConfig())
    assert info["curves"] >= 3 and r.num_curves == info["curves"]
    first, last = r.points[r.offsets[:-1]], r.points[r.offsets[1:] - 1]
    assert np.all(first[:, 2] > last[:, 2])              # every curve from the top down
    assert r.num_ribbons <= info["curves"]


def test_reverse_and_bad_input():
    assert reverse_curves(np.zeros((4, 3)), [0, 1, 4], [True, True]).tolist() == [0, 3, 2, 1]
    with pytest.raises(ValueError, match="one value per pair"):
        solve_directions([1.0, 1.0], [0], [1, 0], [1.0])
    with pytest.raises(ValueError, match="0..1"):
        solve_directions([1.0, 1.0], [0], [2], [1.0])
    with pytest.raises(ValueError, match="direction parameters"):
        DirectionParams(pair_weight=-1)
    c = Isocurves(np.zeros((2, 3)), [0, 2], np.ones(2))
    with pytest.raises(ValueError, match="one value per isocurve"):
        orient_ribbons(c, [0, 1], [1], curve_contacts(c.points, c.offsets))
