"""Grouping isocurves into ribbons; the ribbons.npz format."""

import numpy as np
import pytest

from dynhair.static.isocurves import Isocurves
from dynhair.static.ribbons import (
    RibbonParams,
    Ribbons,
    curve_contacts,
    group_ribbons,
    read_ribbons,
    write_ribbons,
)


def _line(y, z=0.0, n=21, reverse=False, x0=0.0):
    x = np.linspace(x0, x0 + 0.02, n)
    p = np.stack([x, np.full(n, y), np.full(n, z)], 1)
    return p[::-1] if reverse else p


def _curves(*lines):
    pts = np.concatenate(lines)
    offsets = np.concatenate([[0], np.cumsum([len(x) for x in lines])])
    return Isocurves(pts, offsets, np.ones(len(pts)))


def test_nearby_parallel_curves_form_one_ribbon_with_relative_signs():
    c = _curves(_line(0), _line(0.001, reverse=True), _line(0.002), _line(0.05), _line(0.0, z=0.03))
    ribbon, sign = group_ribbons(c)
    assert ribbon[0] == ribbon[1] == ribbon[2]
    assert len({ribbon[0], ribbon[3], ribbon[4]}) == 3
    assert sign[0] * sign[1] == -1 and sign[0] * sign[2] == 1


def test_crossing_curves_stay_apart_and_the_cap_holds():
    x = _line(0)
    cross = np.stack([np.full(21, 0.01), np.linspace(-0.01, 0.01, 21), np.zeros(21)], 1)
    ribbon, _ = group_ribbons(_curves(x, cross))
    assert ribbon[0] != ribbon[1]
    many = _curves(*[_line(0.001 * i) for i in range(10)])
    ribbon, _ = group_ribbons(many, RibbonParams(max_curves=4))
    assert np.bincount(ribbon).max() <= 4 and len(np.unique(ribbon)) >= 3


def test_end_to_end_contacts_know_the_order():
    c = _curves(_line(0), _line(0, x0=0.023), _line(0, x0=0.046, reverse=True))
    con = curve_contacts(c.points, c.offsets)
    pairs = {(a, b): g for a, b, g in zip(con.a.tolist(), con.b.tolist(), con.agree.tolist())}
    assert pairs == {(0, 1): 1, (1, 2): -1}
    side = curve_contacts(c.points, c.offsets, ends=False)
    assert np.all(side.overlap < 0.1)         # ends a few mm apart hardly overlap side by side


def test_ribbons_npz_round_trips(tmp_path):
    rng = np.random.default_rng(0)
    r = Ribbons(rng.normal(size=(7, 3)), [0, 3, 7], [0, 5], rng.uniform(size=7))
    back = read_ribbons(write_ribbons(tmp_path / "ribbons.npz", r))
    for k in ("points", "offsets", "ribbon", "confidence"):
        assert np.array_equal(getattr(back, k), getattr(r, k)) and getattr(back, k).dtype == getattr(r, k).dtype
    assert back.points.dtype == np.float32 and back.offsets.dtype == np.int64
    assert back.num_curves == 2 and back.num_ribbons == 2
    with np.load(tmp_path / "ribbons.npz", allow_pickle=False) as z:       # plain arrays
        assert sorted(z.files) == ["confidence", "offsets", "points", "ribbon"]


def test_bad_ribbons_are_refused(tmp_path):
    with pytest.raises(ValueError, match="offsets"):
        Ribbons(np.zeros((3, 3)), [0, 2], [0], np.ones(3))
    with pytest.raises(ValueError, match="ribbon has"):
        Ribbons(np.zeros((3, 3)), [0, 3], [0, 1], np.ones(3))
    np.savez(tmp_path / "bad.npz", points=np.zeros((1, 3)))
    with pytest.raises(ValueError, match="missing arrays"):
        read_ribbons(tmp_path / "bad.npz")
    with pytest.raises(FileNotFoundError, match="ribbons stage"):
        read_ribbons(tmp_path / "none.npz")
    np.savez(tmp_path / "bad2.npz", points=np.zeros((2, 3)), offsets=[0, 3], ribbon=[0],
             confidence=np.ones(2))
    with pytest.raises(ValueError, match="bad2.npz"):
        read_ribbons(tmp_path / "bad2.npz")
