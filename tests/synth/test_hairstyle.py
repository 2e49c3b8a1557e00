"""Tests for dynhair.synth.hairstyle: procedural hair grown on the synthetic head."""

import numpy as np
import pytest

from dynhair.preprocess.scalp import sample_scalp_roots
from dynhair.synth.hairstyle import (
    HAIRSTYLES,
    away_from_parting,
    grow_hairstyle,
    make_hairstyle,
)
from dynhair.synth.head import make_head
from dynhair.synth.shaping import push_out, resample_equal_segments


@pytest.fixture(scope="module")
def head():
    return make_head()


def _turning(strands):
    seg = np.diff(strands.astype(np.float64), axis=1)
    seg /= np.linalg.norm(seg, axis=2, keepdims=True)
    return np.degrees(np.arccos(np.clip((seg[:, 1:] * seg[:, :-1]).sum(2), -1, 1))).mean()


@pytest.mark.parametrize("style,length", [("straight", 0.08), ("straight", 0.30),
                                          ("wavy", 0.20), ("curly", 0.12)])
def test_hair_grows_outside_the_head_with_exact_lengths(head, style, length):
    n, k = 600, 32
    s = grow_hairstyle(head, style, length=length, num_strands=n, points_per_strand=k,
                       seed=1, length_variation=0.1)
    assert s.shape == (n, k, 3) and s.dtype == np.float32
    d, _ = head.sdf.query(s[:, 1:].reshape(-1, 3))
    assert d.min() > -0.0005                                 # nothing inside the head
    roots, _, _ = sample_scalp_roots(head.vertices, head.faces, head.scalp_vertices, n, seed=1)
    assert np.array_equal(s[:, 0], roots)                    # roots on the scalp
    seg = np.linalg.norm(np.diff(s.astype(np.float64), axis=1), axis=2)
    assert np.allclose(seg, seg[:, :1], rtol=2e-4)           # equal segments
    total = seg.sum(1)
    assert total.min() >= 0.9 * length * 0.999 and total.max() <= 1.1 * length * 1.001
    assert np.std(total) > 0.02 * length                     # lengths do vary
    hangs = np.mean(s[:, -1, 2] < s[:, 0, 2])
    if length >= 0.2:
        assert hangs > 0.95                                  # long hair hangs down
    elif style == "straight":
        assert hangs > 0.8                                   # short hair mostly does


def test_deterministic_by_seed(head):
    a = grow_hairstyle(head, "curly", num_strands=200, seed=4)
    b = grow_hairstyle(head, "curly", num_strands=200, seed=4)
    c = grow_hairstyle(head, "curly", num_strands=200, seed=5)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_curly_turns_more_than_wavy_more_than_straight(head):
    kw = dict(length=0.2, num_strands=300, points_per_strand=64, seed=0)
    angles = [_turning(grow_hairstyle(head, st, **kw)) for st in ("straight", "wavy", "curly")]
    assert angles[0] < angles[1] < angles[2], angles
    assert angles[2] > 20.0 and angles[0] < 8.0


def test_hair_parts_away_from_the_parting_line(head):
    s = grow_hairstyle(head, "straight", length=0.2, num_strands=2000, seed=0)
    top = s[:, 0, 2] > 0.09                                  # roots near the part
    side = np.sign(s[top, 0, 0])
    moved = s[top, 4, 0] - s[top, 0, 0]
    assert np.mean(np.sign(moved) == side) > 0.95
    a = away_from_parting(s[:, 0], np.tile([0, 0, 1.0], (len(s), 1)), head.parting_line)
    assert np.allclose(np.linalg.norm(a, axis=1), 1) and np.abs(a[:, 2]).max() < 1e-9


def test_named_styles_leave_the_chessboard_visible(head):
    c, sq = head.chessboard_corners, head.chessboard_square
    lo, hi = c.min(0) - sq, c.max(0) + sq
    for name, kwargs in HAIRSTYLES.items():
        if "groom" in kwargs:
            continue
        s = make_hairstyle(head, name, num_strands=1500, seed=0)
        assert s.shape[1] == kwargs["points_per_strand"]
        front = ((s[..., 0] > lo[0]) & (s[..., 0] < hi[0]) & (s[..., 2] > lo[2])
                 & (s[..., 2] < hi[2]) & (s[..., 1] < c[0, 1] + 0.01))
        assert not front.any(), name


def test_resample_equal_segments_on_a_circle():
    t = np.linspace(0, np.pi, 400)
    arc = np.stack([np.cos(t), np.sin(t), 0 * t], 1)[None] * 0.1   # half circle, r = 10 cm
    out = resample_equal_segments(arc, [0.2], 9)
    seg = np.linalg.norm(np.diff(out[0], axis=0), axis=1)
    assert np.allclose(seg, 0.2 / 8, rtol=1e-4)
    assert np.allclose(np.linalg.norm(out[0, :, :2], axis=1), 0.1, atol=2e-5)  # on the arc


def test_push_out_keeps_root_and_segment_lengths(head):
    z = np.linspace(0.2, -0.05, 20)
    through = np.stack([np.zeros_like(z), np.zeros_like(z), z], 1)[None]  # through the skull
    out = push_out(through, head.sdf, clearance=0.003)
    through = through.astype(np.float32)
    seg_in = np.linalg.norm(np.diff(through[0], axis=0), axis=1)
    seg_out = np.linalg.norm(np.diff(out[0], axis=0), axis=1)
    assert np.allclose(seg_in, seg_out, rtol=1e-4) and np.array_equal(out[0, 0], through[0, 0])
    assert head.sdf.query(out[0])[0].min() > 0.002


def test_bad_arguments(head):
    with pytest.raises(ValueError, match="style"):
        grow_hairstyle(head, "frizzy")
    with pytest.raises(ValueError, match="length"):
        grow_hairstyle(head, length=2.0)
    with pytest.raises(ValueError, match="unknown hairstyle"):
        make_hairstyle(head, "mullet")
