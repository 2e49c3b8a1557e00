"""Tests of dynhair.orient: kernel convention, FFT bank, reductions, fields, refinement."""

import json

import cv2
import numpy as np
import pytest
from scipy import ndimage

from dynhair.orient import (
    angle_difference,
    bank_angles,
    correlate_reflect,
    filter_bank,
    gabor_kernel,
    normalize_confidence,
    orientation_field,
    orientation_to_color,
    reduce_bank,
    reduce_stack,
    refine_orientation,
    response_at,
    steerable_basis,
    strand_kernel,
)
from shared_data import SHARED_DATA, needs_shared

BLENDER = SHARED_DATA / "blender_dev"


def line_image(phi_deg, size=96, width=1.2, spacing=None, noise=0.0, seed=0):
    """Bright Gaussian line(s) through the centre along strand direction phi (x right, y down).

    Returns the (size, size) float32 image and the (size, size) bool mask of pixels within
    1 px of a line centre and 16 px from the border.
    """
    y, x = np.mgrid[:size, :size].astype(np.float64)
    phi = np.radians(phi_deg)
    # Signed distance to the line through the centre with direction (cos phi, sin phi).
    d = -(x - size / 2) * np.sin(phi) + (y - size / 2) * np.cos(phi)
    if spacing:
        d = (d + spacing / 2) % spacing - spacing / 2
    img = np.exp(-0.5 * (d / width) ** 2)
    img += noise * np.random.default_rng(seed).standard_normal(img.shape)
    on = np.abs(d) < 1.0
    inner = np.zeros_like(on)
    inner[16:-16, 16:-16] = True
    return img.astype(np.float32), on & inner


def err_deg(theta, phi_deg):
    return np.degrees(angle_difference(theta, np.radians(phi_deg)))


# --- kernel and its angle convention -------------------------------------------------------

@pytest.mark.parametrize("theta", [0.0, 0.4, np.pi / 2, 2.3])
def test_kernel_matches_opencv_gabor(theta):
    ours = gabor_kernel(theta, 2.0, 2.0, 4.0, size=13)
    cv = cv2.getGaborKernel((13, 13), 2.0, theta, 4.0, 1.0, 0.0, ktype=cv2.CV_64F)
    np.testing.assert_allclose(ours, cv - cv.mean(), atol=1e-6)
    assert abs(float(ours.sum())) < 1e-5  # zero mean
    np.testing.assert_allclose(strand_kernel(theta - np.pi / 2), ours, atol=1e-7)


def test_opencv_theta_is_stripe_normal_and_bank_returns_strand_direction():
    img, on = line_image(30.0)
    # cv2.filter2D with cv2's theta = strand + 90 deg responds most; with theta = strand, least.
    responses = [cv2.filter2D(img, cv2.CV_32F, cv2.getGaborKernel((13, 13), 2, np.radians(a), 4, 1, 0))
                 for a in (120.0, 30.0)]
    assert responses[0][on].mean() > 5 * abs(responses[1][on].mean())
    theta, _ = orientation_field(img, 180, refine_passes=0)
    assert np.median(err_deg(theta[on], 30.0)) < 0.5


def test_steerable_basis_reproduces_rotated_kernels():
    basis = steerable_basis(2.0, 2.0, 4.0)
    assert basis.filters.shape == (2 * basis.harmonics + 1, 13, 13)
    for phi in np.random.default_rng(1).uniform(0, np.pi, 7):
        exact = strand_kernel(phi).ravel()
        steered = basis.weights(phi) @ basis.filters.reshape(len(basis.filters), -1)
        assert np.linalg.norm(steered - exact) / np.linalg.norm(exact) < 1e-5


# --- filtering: FFT correlation and the bank -----------------------------------------------

def test_correlate_reflect_is_scipy_correlation_with_reflect_borders():
    rng = np.random.default_rng(2)
    img = rng.random((37, 53)).astype(np.float32)
    kern = rng.standard_normal((7, 7)).astype(np.float32)  # asymmetric: convolution differs
    ours = correlate_reflect(img, kern)
    ref = ndimage.correlate(img.astype(np.float64), kern.astype(np.float64), mode="reflect")
    np.testing.assert_allclose(ours, ref, atol=1e-4)
    conv = ndimage.convolve(img.astype(np.float64), kern.astype(np.float64), mode="reflect")
    assert np.abs(ours - conv).max() > 0.1


@pytest.mark.parametrize("method", ["steerable", "direct"])
def test_filter_bank_equals_direct_correlation_of_each_kernel(method):
    rng = np.random.default_rng(3)
    img = ndimage.gaussian_filter(rng.random((41, 60)), 0.7).astype(np.float32)
    n = 12
    bank = filter_bank(img, n, polarity="signed", method=method)
    assert bank.shape == (n, 41, 60) and bank.dtype == np.float32
    for k in (0, 5, 7):
        ref = ndimage.correlate(img.astype(np.float64), strand_kernel(bank_angles(n)[k]).astype(np.float64),
                                mode="reflect")
        np.testing.assert_allclose(bank[k], ref, atol=2e-5 * np.abs(ref).max())
    np.testing.assert_allclose(filter_bank(img, n, method=method), np.abs(bank), atol=1e-6)


def test_streamed_reduction_equals_full_stack():
    rng = np.random.default_rng(4)
    img = ndimage.gaussian_filter(rng.random((70, 90)), 1.0).astype(np.float32)
    streamed = reduce_bank(img, 180)
    for method in ("steerable", "direct"):
        full = reduce_stack(filter_bank(img, 180, method=method))
        same = streamed.index == full.index  # float rounding may flip near-ties of the argmax
        assert same.mean() > 0.999
        np.testing.assert_allclose(streamed.response, full.response, rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(streamed.confidence[same], full.confidence[same], rtol=1e-3, atol=1e-6)
        assert np.percentile(np.degrees(angle_difference(streamed.theta, full.theta)), 99.9) < 0.01
    signed = filter_bank(img, 36, polarity="signed")
    bright = reduce_bank(img, 36, polarity="bright")
    np.testing.assert_array_equal(bright.index, reduce_stack(signed, polarity="bright").index)


def test_response_at_steers_exactly_to_per_pixel_angles():
    rng = np.random.default_rng(5)
    img = ndimage.gaussian_filter(rng.random((48, 64)), 0.8).astype(np.float32)
    phi = np.where(np.arange(64)[None, :] < 32, 0.3, 2.0) * np.ones((48, 1))  # two angles, off the bank grid
    out = response_at(img, phi, polarity="signed")
    for angle, cols in ((0.3, slice(0, 32)), (2.0, slice(32, 64))):
        ref = ndimage.correlate(img.astype(np.float64), strand_kernel(angle).astype(np.float64), mode="reflect")
        np.testing.assert_allclose(out[:, cols], ref[:, cols], atol=2e-5 * np.abs(ref).max())
    # Snapping to a bank reproduces the bank.
    n = 36
    bank = filter_bank(img, n)
    k = rng.integers(0, n, img.shape)
    jitter = rng.uniform(-0.4, 0.4, img.shape) * np.pi / n
    snapped = response_at(img, bank_angles(n)[k] + jitter, n_orientations=n)
    np.testing.assert_allclose(snapped, np.take_along_axis(bank, k[None], 0)[0], atol=1e-5)


# --- orientation fields --------------------------------------------------------------------

@pytest.mark.parametrize("phi", [0.0, 30.0, 90.0, 135.0, 17.3])
def test_lines_at_known_angles(phi):
    img, on = line_image(phi)
    theta, conf = orientation_field(img, 180, refine_passes=0)
    assert err_deg(theta[on], phi).max() < 2.0
    far = ndimage.distance_transform_edt(~on) > 10
    assert np.median(conf[on]) > 0.3 and np.median(conf[far]) < 0.02
    theta1, conf1 = orientation_field(img, 180, refine_passes=1)
    assert err_deg(theta1[on], phi).max() < 2.0


def test_noise_has_low_confidence():
    rng = np.random.default_rng(6)
    stripes, _ = line_image(60.0, size=128, spacing=6)
    noise = rng.standard_normal((128, 128)).astype(np.float32)
    noise *= stripes.std() / noise.std()  # same contrast as the stripes
    img = np.concatenate([stripes[:, :64], noise[:, 64:]], axis=1)
    _, conf = orientation_field(img, 90, refine_passes=0)
    noise_part, stripe_part = (slice(16, -16), slice(72, -16)), (slice(16, -16), slice(16, 56))
    assert np.median(conf[noise_part]) < 0.5 * np.median(conf[stripe_part])
    raw_stripes = reduce_bank(stripes, 90).confidence[16:-16, 16:-16]
    raw_noise = reduce_bank(noise, 90).confidence[16:-16, 16:-16]
    assert np.median(raw_noise) < 0.5 * np.median(raw_stripes)


def test_rotating_the_image_rotates_the_orientation():
    rng = np.random.default_rng(7)
    img = ndimage.gaussian_filter(rng.random((64, 80)), (0.8, 2.5)).astype(np.float32)
    theta, conf = orientation_field(img, 180, refine_passes=0)
    theta_r, conf_r = orientation_field(np.rot90(img), 180, refine_passes=0)
    # np.rot90: pixel (x, y) -> (y, W-1-x), direction (dx, dy) -> (dy, -dx): phi -> phi - 90 deg.
    back = np.rot90(theta_r, -1)
    sel = conf > 0.2
    diff = np.degrees(angle_difference(back[sel], theta[sel] - np.pi / 2))
    assert np.percentile(diff, 99) < 0.1
    np.testing.assert_allclose(np.rot90(conf_r, -1), conf, atol=1e-3)


def test_refinement_reduces_orientation_error_on_noisy_lines():
    img, on = line_image(30.0, size=128, spacing=7, noise=0.3, seed=8)
    theta0, conf0 = orientation_field(img, 90, refine_passes=0)
    theta_chai, _ = refine_orientation(theta0, conf0, passes=3, n_orientations=90, smooth_sigma=0)
    theta1, conf1 = refine_orientation(theta0, conf0, passes=1, n_orientations=90)
    e0, e_chai, e1 = (err_deg(t[on], 30.0).mean() for t in (theta0, theta_chai, theta1))
    assert e_chai < 0.9 * e0
    assert e1 < 0.5 * e0
    assert conf1.min() >= 0 and conf1.max() <= 1


def test_refinement_cleans_confidence_around_an_isolated_noisy_line():
    img, on = line_image(100.0, size=128, noise=0.3, seed=9)
    theta0, conf0 = orientation_field(img, 90, refine_passes=0)
    _, conf2 = refine_orientation(theta0, conf0, passes=2, n_orientations=90)
    far = ndimage.distance_transform_edt(~on) > 8
    assert conf2[far].mean() < 0.7 * conf0[far].mean()
    assert np.median(conf2[on]) > 2 * conf2[far].mean()


def test_color_and_integer_input_give_the_grey_result():
    img, on = line_image(135.0, size=64)
    gray8 = np.round(img.clip(0, 1) * 255).astype(np.uint8)
    rgb8 = np.repeat(gray8[..., None], 3, axis=2)
    before = rgb8.copy()
    theta_c, conf_c = orientation_field(rgb8, 36)
    theta_g, conf_g = orientation_field(gray8.astype(np.float32) / 255, 36)
    np.testing.assert_array_equal(rgb8, before)  # input untouched
    np.testing.assert_allclose(conf_c, conf_g, atol=1e-4)
    assert np.percentile(np.degrees(angle_difference(theta_c, theta_g))[on], 99) < 0.1


def test_mask_normalises_inside_and_zeroes_outside():
    img, on = line_image(45.0, size=64)
    mask = np.zeros(img.shape, bool)
    mask[:, :40] = True
    _, conf = orientation_field(img, 36, mask=mask)
    assert np.all(conf[~mask] == 0)
    assert conf[mask].max() == 1.0
    raw = reduce_bank(img, 36).confidence
    np.testing.assert_allclose(normalize_confidence(raw, mask)[mask],
                               np.clip(raw / np.percentile(raw[mask], 99), 0, 1)[mask], rtol=1e-5)


def test_angle_difference_and_colour_picture():
    a = np.radians([0.0, 10.0, 179.0, 90.0])
    b = np.radians([180.0, 190.0, 1.0, 0.0])
    np.testing.assert_allclose(np.degrees(angle_difference(a, b)), [0, 0, 2, 90], atol=1e-4)
    theta = np.array([[0.0, np.pi - 1e-6, np.pi / 2, 0.0]])
    rgb = orientation_to_color(theta, np.array([[1.0, 1.0, 1.0, 0.5]]))
    assert rgb.shape == (1, 4, 3) and rgb.dtype == np.uint8
    np.testing.assert_array_equal(rgb[0, 0], [255, 0, 0])  # horizontal = red
    np.testing.assert_array_equal(rgb[0, 1], rgb[0, 0])   # pi == 0 undirected
    np.testing.assert_array_equal(rgb[0, 2], [0, 255, 255])  # vertical = cyan
    assert rgb[0, 3, 0] == 128


def test_bad_input_is_reported_clearly():
    with pytest.raises(ValueError, match="shape"):
        orientation_field(np.zeros((4, 4, 2)))
    with pytest.raises(ValueError, match="NaN"):
        orientation_field(np.full((16, 16), np.nan))
    with pytest.raises(ValueError, match="polarity"):
        reduce_bank(np.zeros((16, 16)), polarity="signed")
    with pytest.raises(ValueError, match="theta_field"):
        response_at(np.zeros((16, 16)), np.zeros((8, 8)))
    with pytest.raises(ValueError, match="odd"):
        gabor_kernel(0.0, size=12)


@needs_shared(BLENDER / "capture.json")
def test_orientation_follows_ground_truth_strands_in_a_rendered_view():
    from dynhair.capture.camera import Camera

    cap = json.loads((BLENDER / "capture.json").read_text())
    cam = Camera.from_dict(cap["views"][0]["camera"])
    strands = np.load(BLENDER / "gt/strands.npz")["strands"][0].astype(np.float64)  # (N, K, 3)
    # Splat the projected GT tangents, nearest strand point last (a painter's z-buffer).
    t = np.linspace(0, 1, 5, endpoint=False)[None, None, :, None]
    seg = strands[:, 1:, None] - strands[:, :-1, None]
    pts = (strands[:, :-1, None] + t * seg).reshape(-1, 3)
    uv, z = cam.project(pts)
    uv2, _ = cam.project(pts + 0.01 * np.broadcast_to(seg, (*seg.shape[:2], 5, 3)).reshape(-1, 3))
    ang = np.mod(np.arctan2(uv2[:, 1] - uv[:, 1], uv2[:, 0] - uv[:, 0]), np.pi)
    px = np.round(uv).astype(int)
    ok = (px[:, 0] >= 0) & (px[:, 0] < cam.width) & (px[:, 1] >= 0) & (px[:, 1] < cam.height)
    order = np.argsort(-z[ok])
    gt = np.full((cam.height, cam.width), np.nan)
    gt[px[ok][order, 1], px[ok][order, 0]] = ang[ok][order]
    img = cv2.cvtColor(cv2.imread(str(BLENDER / "views/cam00/0000.png")), cv2.COLOR_BGR2RGB)
    mask = cv2.imread(str(BLENDER / "masks/cam00_0000.png"), cv2.IMREAD_GRAYSCALE) > 127
    theta, conf = orientation_field(img, 90, refine_passes=1, mask=mask)
    sel = ~np.isnan(gt) & (conf > 0.3)
    err = np.degrees(angle_difference(theta[sel], gt[sel]))
    assert sel.sum() > 1000
    assert np.median(err) < 20.0  # random orientations: 45
