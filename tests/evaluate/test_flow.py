"""Optical-flow baselines: chaining, edges, and DIS/Farneback sanity on a translated texture."""

import cv2
import numpy as np
import pytest

from dynhair.evaluate.flow import chain_flows, flow_fields, to_grey


def test_chaining_constant_flow_gives_delta_times_velocity():
    flows = np.zeros((3, 40, 50, 2), np.float32)
    flows[..., 0], flows[..., 1] = 1.25, -0.5
    pts = np.array([[10.3, 20.7], [0.0, 30.0]], np.float32)
    out = chain_flows(flows, pts)
    assert out.shape == (2, 3, 2)
    for d in range(3):
        np.testing.assert_allclose(out[:, d], pts + (d + 1) * np.array([1.25, -0.5]), atol=1e-5)


def test_chaining_reads_next_flow_at_advected_position():
    # frame 0 → 1: +2 px in x everywhere; frame 1 → 2: flow depends on x (v_y = x / 10)
    flows = np.zeros((2, 20, 30, 2), np.float32)
    flows[0, ..., 0] = 2.0
    flows[1, ..., 1] = np.arange(30, dtype=np.float32)[None, :] / 10
    out = chain_flows(flows, np.array([[5.5, 4.0]], np.float32))
    np.testing.assert_allclose(out[0, 0], [7.5, 4.0], atol=1e-5)
    # bilinear at x = 7.5 → 0.75, not the 0.55 of the start pixel
    np.testing.assert_allclose(out[0, 1], [7.5, 4.75], atol=1e-5)


def test_points_leaving_the_image_become_nan_and_stay_nan():
    flows = np.zeros((3, 10, 10, 2), np.float32)
    flows[..., 0] = 4.0
    out = chain_flows(flows, np.array([[1.0, 5.0]], np.float32))
    assert np.isfinite(out[0, 1]).all() and np.isnan(out[0, 2]).all()


def test_bad_shapes_are_reported():
    with pytest.raises(ValueError, match="flows must be"):
        chain_flows(np.zeros((4, 4, 2)), np.zeros((1, 2)))
    with pytest.raises(ValueError, match="uint8"):
        to_grey(np.zeros((4, 4, 3), np.float32))


@pytest.mark.parametrize("method, tol", [("dis", 0.1), ("farneback", 0.1)])
def test_flow_on_translated_texture_is_near_exact(method, tol):
    rng = np.random.default_rng(0)
    tex = cv2.GaussianBlur(rng.uniform(0, 255, (140, 180)).astype(np.float32), (0, 0), 2.0)
    tex = cv2.normalize(tex, None, 0, 255, cv2.NORM_MINMAX)
    v = np.array([1.5, -1.0])  # px per frame
    frames = [cv2.warpAffine(tex, np.float32([[1, 0, k * v[0]], [0, 1, k * v[1]]]), (180, 140),
                             flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT).astype(np.uint8)
              for k in range(4)]
    flows = flow_fields(frames, method)
    assert flows.shape == (3, 140, 180, 2)
    gx, gy = np.meshgrid(np.arange(50, 130, 4.0), np.arange(40, 100, 4.0))
    pts = np.stack([gx.ravel(), gy.ravel()], 1).astype(np.float32)
    out = chain_flows(flows, pts)
    for d in range(3):
        err = np.linalg.norm(out[:, d] - (pts + (d + 1) * v), axis=1)
        assert np.median(err) < tol * (d + 1)
