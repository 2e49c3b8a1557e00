"""The second growing pass (dynhair.spacetime.regrow) and its tracer (growing.trace_field)."""

import numpy as np
import pytest

from dynhair.spacetime.grid import VoxelGrid
from dynhair.spacetime.growing import trace_field
from dynhair.spacetime.regrow import (
    RegrowParams,
    covered_points,
    free_roots,
    join_segments,
    load_regrown,
    preferred_with_regrown,
    reference_frame,
    regrow,
    save_regrown,
    uncovered_segments,
    with_regrown,
)
from dynhair.spacetime.steps import GrownFrame


def _line(x0, x1, y=0.02, z=0.006, n=31):
    x = np.linspace(x0, x1, n)
    return np.stack([x, np.full_like(x, y), np.full_like(x, z)], 1)


def _scene():
    """A field along +x, the 'scalp' at x <= 3 mm, no distance limit."""
    g = VoxelGrid(np.zeros(3), 0.003, (40, 14, 5))
    v = np.zeros(g.shape + (3,), np.float32)
    v[..., 0] = 1
    head = np.zeros(g.shape, bool)
    head[:2] = True
    return g, v, np.zeros(g.shape, np.float32), head


def test_trace_field_backward_reaches_the_stop_voxels():
    g, v, d, head = _scene()
    p, n, hit = trace_field([[0.06, 0.02, 0.006], [0.06, 0.02, 0.006]],
                            [[-1.0, 0, 0], [1.0, 0, 0]], g, v, d, head, backward=True)
    assert hit[0] and p[0, n[0] - 1, 0] <= 0.0035          # walked back to the scalp
    assert n[1] == 1 and not hit[1]                         # start direction against −V: stops


def test_covered_points_needs_position_and_signed_direction():
    strand = _line(0.0, 0.09)[None].astype(np.float32)
    pts = np.array([[0.03, 0.021, 0.006], [0.03, 0.021, 0.006], [0.03, 0.03, 0.006]])
    tan = np.array([[1.0, 0, 0], [-1.0, 0, 0], [1.0, 0, 0]])
    cov, owner = covered_points(pts, tan, strand, [31], return_owner=True)
    assert cov.tolist() == [True, False, False]
    assert owner.tolist() == [0, -1, -1]


def test_uncovered_segments_keeps_long_runs_only():
    p = _line(0.0, 0.03, n=31)                             # 1 mm spacing
    covered = np.zeros(31, bool)
    covered[10:12] = True                                   # runs: 0..9 (9 mm), 12..30 (18 mm)
    covered[0:4] = True                                     # first run now 4..9: 5 mm
    segs = uncovered_segments(p, [0, 31], covered, 0.006)
    assert len(segs) == 1 and len(segs[0]) == 19


def test_join_segments_loosens_and_rejects_bad_angles():
    a = _line(0.00, 0.02)
    b = _line(0.025, 0.05)                                  # 5 mm gap, same direction
    c = _line(0.02, 0.04, y=0.03)[::-1]                     # points the other way
    chains = join_segments([a, b, c], ((0.003, 20.0),))
    assert sorted(map(len, chains)) == [1, 1, 1]           # the 5 mm gap is too far at 3 mm
    chains = join_segments([a, b, c], ((0.003, 20.0), (0.006, 30.0)))
    assert [0, 1] in chains and [2] in chains


def test_join_segments_makes_no_cycles():
    a = _line(0.0, 0.02)
    b = _line(0.02, 0.0)                                    # a's tip is b's root and back
    chains = join_segments([a, b], ((0.001, 180.0),))
    assert sorted(len(c) for c in chains) in ([2], [1, 1])
    assert sum(len(c) for c in chains) == 2


def test_free_roots_prices_what_a_strand_alone_covers():
    owner = np.array([0, 0, 0, 2, -1, 2])
    assert free_roots(owner, 4, 0.001).tolist() == [0.003, 0.0, 0.002, 0.0]


def test_regrow_roots_an_uncovered_ribbon_and_drops_orphans():
    g, v, d, head = _scene()
    rib = np.concatenate([_line(0.03, 0.06), _line(0.03, 0.06, y=0.035)])
    strands = np.zeros((3, 40, 3), np.float32)
    valid = np.array([1, 1, 1], np.int16)                   # nothing grew
    roots = np.array([[0.004, 0.02, 0.006], [0.004, 0.0, 0.006], [0.004, 0.036, 0.006]])
    out = regrow(rib, [0, 31, 62], strands, valid, roots, g, v, d, head,
                 RegrowParams(max_points=40, connect_m=0.005))
    assert sorted(out.ids.tolist()) == [0, 2]               # each ribbon its nearest root
    i = out.ids.tolist().index(0)
    s = out.strands[i, :out.valid[i]]
    assert np.allclose(s[0], roots[0])                      # rooted on the scalp
    assert s[:, 0].max() > 0.06                             # through the ribbon and past it
    # the field pointing away from the scalp everywhere: the backward traces never reach it
    out = regrow(rib, [0, 31, 62], strands, valid, roots, g, -v, d, head,
                 RegrowParams(max_points=40))
    assert len(out.ids) == 0 and out.stats["no_scalp"] == 2


def test_regrow_keeps_strands_that_cover_more_than_the_chain():
    g, v, d, head = _scene()
    rib = np.concatenate([_line(0.03, 0.06), _line(0.0, 0.1, y=0.01, n=101)])
    strands = np.zeros((1, 40, 3), np.float32)
    strands[0, :34] = _line(0.0, 0.099, y=0.01, n=34)
    strands[0, 34:] = strands[0, 33]
    out = regrow(rib, [0, 31, 132], strands, np.array([34]), [[0.004, 0.02, 0.006]], g, v, d,
                 head, RegrowParams(max_points=40))
    assert len(out.ids) == 0                                # 10 cm alone > 0.5 × 3 cm


def test_regrown_strands_move_to_other_frames_and_round_trip(tmp_path):
    assert reference_frame(4, 5) == 6
    s = np.zeros((3, 4, 3), np.float32)
    grown = GrownFrame(s, np.full(3, 4, np.int16), np.full(3, 0.009), regrown=np.array([1]),
                       regrow_stats={"regrown": 1})
    grown.save(tmp_path / "g.npz")
    back = GrownFrame.load(tmp_path / "g.npz")
    assert back.regrown.tolist() == [1] and back.regrow_stats == {"regrown": 1}
    regrown = {"frame": 6, "ids": np.array([1]), "strands": np.ones((1, 4, 3), np.float32),
               "valid": np.array([3], np.int16), "lengths": np.array([0.006])}
    np.savez(tmp_path / "l.npz", preferred=np.zeros(3), **save_regrown(regrown))
    with np.load(tmp_path / "l.npz") as z:
        loaded = load_regrown(z)
    assert loaded["frame"] == 6 and loaded["ids"].tolist() == [1]
    moved = with_regrown(grown, loaded, (np.eye(3), np.array([0.0, 0, 0.01])))
    assert np.allclose(moved.strands[1], [1, 1, 1.01]) and moved.valid[1] == 3
    assert np.allclose(moved.strands[0], 0) and moved.lengths[1] == pytest.approx(0.006)
    assert preferred_with_regrown(np.full(3, 0.1), loaded).tolist() == [0.1, 0.006, 0.1]
