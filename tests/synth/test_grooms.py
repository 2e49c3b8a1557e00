"""Tests for dynhair.synth.grooms: shipped grooms fitted onto the synthetic head."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from dynhair.preprocess.scalp import sample_scalp_roots
from dynhair.synth.grooms import (
    GROOMS,
    densify_groom,
    fit_groom_to_head,
    load_groom,
    source_to_head_rotation,
)
from dynhair.synth.hairstyle import make_hairstyle
from dynhair.synth.head import make_head


@pytest.fixture(scope="module")
def head():
    return make_head()


@pytest.fixture(scope="module")
def scalp_points(head):
    return sample_scalp_roots(head.vertices, head.faces, head.scalp_vertices, 100000,
                              seed=1, method="uniform")[0]


def test_shipped_grooms_load():
    pony = load_groom("ponytail")
    assert pony.num_strands == 876 + 3066 + 517 + 474 and (pony.counts == 16).all()
    sintel = load_groom("sintel")
    assert sintel.num_strands == 228 and (sintel.counts == 32).all()
    with pytest.raises(ValueError, match="unknown groom"):
        load_groom("mohawk")


def test_rotation_to_head_axes():
    r = source_to_head_rotation("+y", "+z")
    assert np.allclose(r @ [0, 1, 0], [0, 0, 1]) and np.allclose(r @ [0, 0, 1], [0, -1, 0])
    r = source_to_head_rotation("+y", "-z")
    assert np.allclose(r @ [0, 0, -1], [0, -1, 0]) and np.isclose(np.linalg.det(r), 1)
    with pytest.raises(ValueError, match="different axes"):
        source_to_head_rotation("+y", "-y")


@pytest.mark.parametrize("name", sorted(GROOMS))
def test_fitted_groom_sits_on_our_scalp(head, scalp_points, name):
    src = load_groom(name)
    fit = fit_groom_to_head(src, head, **GROOMS[name]["axes"])
    assert fit.num_strands == src.num_strands
    g = fit.points.reshape(fit.num_strands, -1, 3)
    gap, _ = cKDTree(scalp_points).query(g[:, 0])
    assert gap.max() < 0.003                                  # roots on the scalp
    d, _ = head.sdf.query(g[:, 1:].reshape(-1, 3))
    assert d.min() > -0.0005                                  # nothing inside
    # Segment lengths are the source's times one scale factor (shape kept).
    ratio = fit.segment_lengths()[fit.segment_mask()] / src.segment_lengths()[src.segment_mask()]
    ok = src.segment_lengths()[src.segment_mask()] > 1e-3
    assert np.allclose(ratio[ok], np.median(ratio[ok]), rtol=1e-3)
    # A head-sized groom: hair spans about our head's width.
    assert 0.12 < np.ptp(g[:, 0, 0]) < 0.2
    # The groom's back stays at the back: ponytail tips and sintel's bob behind the face.
    assert g[:, -1, 1].mean() > g[:, 0, 1].mean() - 0.02


def test_densified_groom(head, scalp_points):
    fit = fit_groom_to_head(load_groom("sintel"), head, **GROOMS["sintel"]["axes"])
    hair = densify_groom(fit, head, 3000, seed=2, points_per_strand=20)
    assert hair.shape == (3000, 20, 3) and hair.dtype == np.float32
    gap, _ = cKDTree(scalp_points).query(hair[:, 0])
    assert gap.max() < 0.003
    d, _ = head.sdf.query(hair[:, 1:].reshape(-1, 3))
    assert d.min() > -0.0005
    seg = np.linalg.norm(np.diff(hair.astype(np.float64), axis=1), axis=2)
    assert np.allclose(seg, seg[:, :1], rtol=1e-3)
    # Children look like their guides: lengths within the guides' range.
    lengths = seg.sum(1)
    guide_len = fit.lengths()
    assert guide_len.min() * 0.8 < np.median(lengths) < guide_len.max()
    again = densify_groom(fit, head, 3000, seed=2, points_per_strand=20)
    assert np.array_equal(hair, again)


def test_densify_stays_under_a_partial_groom(head):
    # Guides only on the crown: children must not spread over the whole scalp.
    roots, normals, _ = sample_scalp_roots(head.vertices, head.faces, head.scalp_vertices,
                                           2000, seed=0)
    crown = roots[roots[:, 2] > 0.1][:50]
    guides = crown[:, None] + np.linspace(0, 0.05, 8)[None, :, None] * np.array([0, 0, 1.0])
    hair = densify_groom(guides, head, 500, seed=0)
    assert hair[:, 0, 2].min() > 0.08


def test_groom_hairstyles(head):
    hair = make_hairstyle(head, "ponytail", num_strands=800, seed=0)
    assert hair.shape == (800, 32, 3)
    assert hair[:, -1, 1].max() > 0.1                         # the tail hangs behind
