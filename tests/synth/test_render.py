"""Tests of the CPU hair renderer (dynhair.synth.render) on a small sphere-head scene."""

from __future__ import annotations

import numpy as np
import pytest

from dynhair.capture.camera import Camera
from dynhair.geometry.visibility import project_visible
from dynhair.synth.render import RenderParams, render_frame, strand_colors
from dynhair.synth.rig import make_rig
from dynhair.synth.shading import srgb_to_linear

HEAD_RADIUS = 0.09


def sphere_head(radius=HEAD_RADIUS, n_lon=40, n_lat=24, card=True):
    """UV-sphere head (skin albedo) plus a 7×5-square chessboard card at y = −0.098.

    Returns vertices (V, 3) float32, faces (F, 3) int32, face_albedo (F, 3) float32.
    """
    lat = np.linspace(-np.pi / 2, np.pi / 2, n_lat + 1)
    lon = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    la, lo = np.meshgrid(lat, lon, indexing="ij")
    verts = radius * np.stack([np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), np.sin(la)], -1)
    verts = verts.reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n_lat), np.arange(n_lon), indexing="ij")
    a = i * n_lon + j
    b = i * n_lon + (j + 1) % n_lon
    c = a + n_lon
    d = b + n_lon
    faces = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3),
                            np.stack([a, d, c], -1).reshape(-1, 3)])
    albedo = np.tile(np.float32([0.55, 0.36, 0.27]), (len(faces), 1))
    if card:
        sq = 0.012
        cols, rows = 9, 7  # 7×5 squares inside a one-square white border
        xs = (np.arange(cols + 1) - cols / 2) * sq
        zs = (np.arange(rows + 1) - rows / 2) * sq
        gx, gz = np.meshgrid(xs, zs, indexing="ij")
        cv = np.stack([gx, np.full_like(gx, -0.098), gz], -1).reshape(-1, 3)
        ci, cj = np.meshgrid(np.arange(cols), np.arange(rows), indexing="ij")
        ca = ci * (rows + 1) + cj
        cb = ca + (rows + 1)
        quads = np.stack([ca, cb, cb + 1, ca + 1], -1).reshape(-1, 4) + len(verts)
        cfaces = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
        border = ((ci == 0) | (ci == cols - 1) | (cj == 0) | (cj == rows - 1)).ravel()
        black = (((ci + cj) % 2 == 0).ravel()) & ~border
        q_alb = np.where(black[:, None], np.float32([0.03, 0.03, 0.03]), np.float32([0.8, 0.8, 0.8]))
        verts = np.concatenate([verts, cv])
        faces = np.concatenate([faces, cfaces])
        albedo = np.concatenate([albedo, q_alb, q_alb]).astype(np.float32)
    return verts.astype(np.float32), faces.astype(np.int32), albedo.astype(np.float32)


def wavy_strands(n=3000, k=25, length=0.28, radius=HEAD_RADIUS, seed=0):
    """Wavy strands rooted on the upper head (not the face), falling down. (N, K, 3) float32."""
    rng = np.random.default_rng(seed)
    d = rng.standard_normal((4 * n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    keep = (d[:, 2] > 0.1) & ((d[:, 1] > -0.35) | (d[:, 2] > 0.8))  # keep the face clear
    d = d[keep][:n]
    roots = radius * d
    s = np.linspace(0.0, 1.0, k)[None, :, None] * length * rng.uniform(0.8, 1.1, (len(d), 1, 1))
    blend = 1 - np.exp(-s / 0.025)
    down = np.array([0.0, 0.0, -1.0])
    # combed back and down: front roots lean toward +y so the face and card stay visible
    target = down + 0.25 * d * [1, 1, 0] + [0, 0.6, 0] * np.clip(-d[:, 1:2] + 0.2, 0, None)
    direction = (1 - blend) * d[:, None] + blend * target[:, None]
    direction /= np.linalg.norm(direction, axis=2, keepdims=True)
    ds = np.diff(s, axis=1, prepend=0.0)
    pts = roots[:, None] + np.cumsum(direction * ds, axis=1)
    side = np.cross(np.broadcast_to(down, d.shape), d)
    side /= np.maximum(np.linalg.norm(side, axis=1, keepdims=True), 1e-9)
    # wave phase varies smoothly over the scalp, so neighbours wave together (locks)
    phase = (9.0 * d[:, 0] + 7.0 * d[:, 1] + rng.normal(0, 0.4, len(d)))[:, None, None]
    pts += 0.006 * np.sin(2 * np.pi * s / 0.05 + phase) * np.minimum(s / 0.05, 1) * side[:, None]
    r = np.linalg.norm(pts, axis=2, keepdims=True)
    pts = np.where(r < radius + 0.003, pts * (radius + 0.003) / r, pts)
    pts[:, 0] = roots
    return pts.astype(np.float32)


@pytest.fixture(scope="module")
def scene():
    verts, faces, albedo = sphere_head()
    strands = wavy_strands(n=800, k=16)
    colors = strand_colors(len(strands), seed=3)
    return verts, faces, albedo, strands, colors


def small_camera(longitude_deg=0.0, width=160, height=120):
    lon = np.radians(longitude_deg)
    eye = 0.8 * np.array([np.sin(lon), np.cos(lon), 0.15])
    return Camera.look_at(eye, [0, 0, -0.05], [0, 0, 1], width, height, fov_deg=45)


def test_shapes_dtypes_and_ranges(scene):
    verts, faces, albedo, strands, colors = scene
    cam = small_camera(-135)
    res = render_frame(cam, strands[None], verts[None], faces, albedo, colors, seed=1)
    assert res.image.shape == (120, 160, 3) and res.image.dtype == np.uint8
    for a in (res.hair_coverage, res.depth, res.head_depth):
        assert a.shape == (120, 160) and a.dtype == np.float32
    assert res.hair_coverage.min() >= 0.0 and res.hair_coverage.max() <= 1.0
    assert res.hair_coverage.max() > 0.5  # hair is there
    assert np.all(res.depth <= res.head_depth)
    assert np.isfinite(res.head_depth).sum() > 1000  # the head is there


def test_deterministic_by_seed(scene):
    verts, faces, albedo, strands, colors = scene
    cam = small_camera(30)
    a = render_frame(cam, strands[None], verts[None], faces, albedo, colors, seed=5)
    b = render_frame(cam, strands[None], verts[None], faces, albedo, colors, seed=5)
    c = render_frame(cam, strands[None], verts[None], faces, albedo, colors, seed=6)
    assert np.array_equal(a.image, b.image)
    assert np.array_equal(a.hair_coverage, b.hair_coverage)
    assert np.array_equal(a.depth, b.depth, equal_nan=True)
    assert not np.array_equal(a.image, c.image)  # only the noise differs
    assert np.array_equal(a.hair_coverage, c.hair_coverage)


def test_single_sample_shorthand(scene):
    verts, faces, albedo, strands, colors = scene
    cam = small_camera(60)
    a = render_frame(cam, strands, verts, faces, albedo, colors, seed=2)
    b = render_frame(cam, strands[None], verts[None], faces, albedo, colors, seed=2)
    assert np.array_equal(a.image, b.image)


def test_inputs_not_modified(scene):
    verts, faces, albedo, strands, colors = scene
    copies = [x.copy() for x in (verts, faces, albedo, strands, colors)]
    render_frame(small_camera(0), strands[None], verts[None], faces, albedo, colors)
    for x, y in zip((verts, faces, albedo, strands, colors), copies):
        assert np.array_equal(x, y)


def test_strand_behind_head_is_hidden():
    verts, faces, albedo = sphere_head(card=False)
    cam = small_camera(0)  # camera behind the head (+y), looking toward −y
    z = np.linspace(0.03, -0.03, 10)
    # one vertical strand in front of the face (hidden by the head), one beside the head
    hidden = np.stack([np.zeros(10), np.full(10, -0.12), z], 1)
    shown = np.stack([np.full(10, 0.16), np.zeros(10), z], 1)
    strands = np.stack([hidden, shown]).astype(np.float32)
    params = RenderParams(width_scale=150)  # ~2.5 px wide: fully covers its pixels
    colors = np.full((2, 3), 0.5, np.float32)
    res = render_frame(cam, strands[None], verts[None], faces, albedo, colors, params)
    uv_h, _ = cam.project(hidden)
    uv_s, _ = cam.project(shown)
    iy, ix = np.rint(uv_h[:, 1]).astype(int), np.rint(uv_h[:, 0]).astype(int)
    assert np.isfinite(res.head_depth[iy, ix]).all()  # the head is in front of it
    assert res.hair_coverage[iy, ix].max() == 0.0
    sy, sx = np.rint(uv_s[1:-1, 1]).astype(int), np.rint(uv_s[1:-1, 0]).astype(int)
    assert res.hair_coverage[sy, sx].min() > 0.5


def test_motion_blur_spreads_coverage():
    cam = small_camera(0)
    z = np.linspace(0.05, -0.05, 12)
    strand = np.stack([np.zeros(12), np.zeros(12), z], 1).astype(np.float32)
    samples = np.stack([strand + [dx, 0, 0] for dx in np.linspace(-0.01, 0.01, 5)])[:, None]
    empty_v = np.zeros((5, 0, 3), np.float32)
    empty_f = np.zeros((0, 3), np.int32)
    color = np.full((1, 3), 0.4, np.float32)
    params = RenderParams(width_scale=15)
    static = render_frame(cam, samples[2:3], empty_v[:1], empty_f, empty_f.astype(np.float32),
                          color, params)
    blurred = render_frame(cam, samples, empty_v, empty_f, empty_f.astype(np.float32), color, params)
    area_static = (static.hair_coverage > 0.01).sum()
    area_blur = (blurred.hair_coverage > 0.01).sum()
    assert area_blur > 3 * area_static
    # blur spreads the same ink: total coverage is about conserved
    assert abs(blurred.hair_coverage.sum() / static.hair_coverage.sum() - 1) < 0.25
    assert blurred.hair_coverage.max() < static.hair_coverage.max()


def test_noise_sigma_sets_image_statistics():
    cam = small_camera(0, 96, 72)
    empty = np.zeros((1, 0, 3), np.float32)
    no_f = np.zeros((0, 3), np.int32)
    strands = np.zeros((1, 0, 2, 3), np.float32)
    colors = np.zeros((0, 3), np.float32)
    stds = {}
    for sigma in (0.0, 0.01, 0.03):
        p = RenderParams(noise_sigma=sigma, shot_noise=0.0, exposure=1.5)
        a = render_frame(cam, strands, empty, no_f, no_f.astype(np.float32), colors, p, seed=1)
        b = render_frame(cam, strands, empty, no_f, no_f.astype(np.float32), colors, p, seed=2)
        diff = srgb_to_linear(a.image) - srgb_to_linear(b.image)
        stds[sigma] = diff.std() / np.sqrt(2)
    assert stds[0.0] < 1e-6
    assert abs(stds[0.01] / 0.01 - 1) < 0.15
    assert abs(stds[0.03] / 0.03 - 1) < 0.15


def test_visible_points_fall_on_rendered_hair(scene):
    verts, faces, albedo, strands, colors = scene
    cam = make_rig(num_views=8, width=240, height=180)[2]
    res = render_frame(cam, strands[None], verts[None], faces, albedo, colors, seed=0)
    pts = strands.reshape(-1, 3)
    uv, vis = project_visible(cam, pts, res.depth)
    assert 0.05 < vis.mean() < 0.95  # some hair is seen, some is hidden
    px = np.clip(np.rint(uv[vis]).astype(int), 0, [cam.width - 1, cam.height - 1])
    on_hair = res.hair_coverage[px[:, 1], px[:, 0]] > 0.01
    assert on_hair.mean() >= 0.9
    # points on the far side of the head (farther than the head surface there) are invisible
    _, z = cam.project(pts)
    ix = np.clip(np.rint(uv).astype(int), 0, [cam.width - 1, cam.height - 1])
    behind = z > res.head_depth[ix[:, 1], ix[:, 0]] + 0.01
    assert behind.sum() > 50 and not vis[behind].any()


def test_bad_input_messages(scene):
    verts, faces, albedo, strands, colors = scene
    cam = small_camera(0)
    with pytest.raises(ValueError, match="strand_colors"):
        render_frame(cam, strands[None], verts[None], faces, albedo, colors[:-1])
    with pytest.raises(ValueError, match="head_vertices_samples"):
        render_frame(cam, np.stack([strands] * 2), verts[None], faces, albedo, colors)
    with pytest.raises(ValueError, match="face_albedo"):
        render_frame(cam, strands[None], verts[None], faces, albedo[:-1], colors)
