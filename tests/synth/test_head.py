"""Tests for dynhair.synth.head: shape, closed skin, scalp, parting line, chessboard card."""

import cv2
import numpy as np
import pytest

from dynhair.capture.camera import Camera
from dynhair.synth.head import make_head


@pytest.fixture(scope="module")
def head():
    return make_head()


def _render_flat(head, cam, supersample=2):
    """Grey image of the head with flat albedo through a small vectorised z-buffer
    (every pixel inside a front-facing triangle, nearest wins), anti-aliased by
    supersampling. Enough to tell whether the card is visible and unoccluded."""
    big = cam.scaled(supersample)
    uv, depth = big.project(head.vertices)
    tri, z = uv[head.faces], depth[head.faces]
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    area = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    keep = np.flatnonzero((area < 0) & (z.min(1) > 0))  # facing the camera (image y down)
    lo = np.clip(np.floor(tri[keep].min(1)), 0, [big.width - 1, big.height - 1]).astype(int)
    hi = np.clip(np.ceil(tri[keep].max(1)), 0, [big.width - 1, big.height - 1]).astype(int)
    n = hi - lo + 1
    count = n[:, 0] * n[:, 1]
    f = np.repeat(np.arange(len(keep)), count)
    local = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    px = np.stack([lo[f, 0] + local % n[f, 0], lo[f, 1] + local // n[f, 0]], 1)
    t, d = tri[keep][f], px - tri[keep][f, 0]
    ea, eb = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    a = area[keep][f]
    w1 = (d[:, 0] * eb[:, 1] - d[:, 1] * eb[:, 0]) / a
    w2 = (ea[:, 0] * d[:, 1] - ea[:, 1] * d[:, 0]) / a
    inside = (w1 >= 0) & (w2 >= 0) & (w1 + w2 <= 1)
    zf = z[keep][f]
    zpix = (1 - w1 - w2) * zf[:, 0] + w1 * zf[:, 1] + w2 * zf[:, 2]
    pix = px[:, 1] * big.width + px[:, 0]
    pix, zpix, face = pix[inside], zpix[inside], keep[f[inside]]
    order = np.lexsort((zpix, pix))
    first = order[np.r_[True, pix[order][1:] != pix[order][:-1]]]
    img = np.full(big.width * big.height, 90, np.uint8)
    img[pix[first]] = (head.face_albedo[face[first]].mean(1) * 255).astype(np.uint8)
    img = img.reshape(big.height, big.width)
    return cv2.resize(img, (cam.width, cam.height), interpolation=cv2.INTER_AREA)


def _detect(head, cam):
    img = _render_flat(head, cam)
    found, corners = cv2.findChessboardCorners(img, head.chessboard_inner_corners)
    assert found, "chessboard not detected"
    expected, _ = cam.project(head.chessboard_corners)
    return corners.reshape(-1, 2), expected


def test_sizes_of_an_adult(head):
    v = head.vertices[np.unique(head.faces[:head.num_skin_faces])]
    cranium = v[v[:, 2] > -0.01]
    assert 0.14 < np.ptp(cranium[:, 0]) - 0.02 < 0.17          # width without the ears
    top = v[:, 2].max()
    chin = v[(np.abs(v[:, 0]) < 0.01) & (v[:, 1] < -0.05) & (v[:, 2] > -0.17)][:, 2].min()
    assert 0.21 < top - chin < 0.25                                # chin to crown
    assert 0.40 < np.ptp(v[:, 0]) < 0.50                           # shoulders
    assert head.faces.shape[0] < 60000


def test_skin_is_closed_and_outward(head):
    import trimesh
    skin = trimesh.Trimesh(head.vertices, head.faces[:head.num_skin_faces], process=False)
    assert skin.is_watertight
    assert skin.volume > 0                      # outward normals
    assert 0.015 < skin.volume < 0.03            # m³: a head, neck and upper torso


def test_sdf_matches_mesh(head):
    skin = np.unique(head.faces[:head.num_skin_faces])
    d, _ = head.sdf.query(head.vertices[skin])
    assert np.percentile(np.abs(d), 99) < 0.0015
    inside, _ = head.sdf.query(np.array([[0, 0, 0], [0, 0.02, -0.3]]))
    assert np.all(inside < -0.04)


def test_scalp_and_parting(head):
    sv = head.vertices[head.scalp_vertices]
    assert sv[:, 2].max() > 0.1 and sv[:, 2].min() < -0.04       # crown to nape
    assert sv[sv[:, 1] < -0.05][:, 2].min() > 0.04                 # forehead stays bare
    ears = (np.abs(np.abs(sv[:, 0]) - 0.08) < 0.01) & (np.abs(sv[:, 2] + 0.01) < 0.02) \
        & (np.abs(sv[:, 1] - 0.01) < 0.015)
    assert not ears.any()
    p = head.parting_line
    assert np.allclose(p[:, 0], 0) and np.all(np.diff(p[:, 1]) > 0)  # front to back on x = 0
    d, _ = head.sdf.query(p)
    assert np.abs(d).max() < 0.002


def test_card_in_front_of_the_face(head):
    c = head.chessboard_corners
    assert c.shape == (24, 3)
    assert np.ptp(c[:, 1]) == 0                                  # flat card, facing −y
    assert np.allclose(np.diff(c[:6, 0]), head.chessboard_square, atol=1e-6)
    skin = head.vertices[np.unique(head.faces[:head.num_skin_faces])]
    card_v = head.vertices[np.unique(head.faces[head.num_skin_faces:])]
    below = ((np.abs(skin[:, 0]) < np.abs(card_v[:, 0]).max())
             & (np.abs(skin[:, 2] - card_v[:, 2].mean()) < np.ptp(card_v[:, 2]) / 2))
    gap = skin[below, 1].min() - card_v[0, 1]
    assert 0.0005 < gap < 0.005                                  # off the pad, not z-fighting


@pytest.mark.parametrize("yaw_deg", [0.0, 40.0])
def test_chessboard_is_detected_in_order(head, yaw_deg):
    target = head.chessboard_corners.mean(0)
    a = np.radians(yaw_deg)
    eye = target + 0.6 * np.array([np.sin(a), -np.cos(a), 0.0])
    cam = Camera.look_at(eye, target, up=[0, 0, 1], width=640, height=480, fov_deg=40)
    found, expected = _detect(head, cam)
    err = np.linalg.norm(found - expected, axis=1)
    assert err.max() < 1.0, f"max corner error {err.max():.2f} px"
