"""GMM hair / background classifier (dynhair.preprocess.background)."""


import cv2
import numpy as np
import pytest

from dynhair.preprocess.background import (
    check_painted_masks,
    clean_mask,
    load_classifier,
    mask_iou,
    pixel_features,
    save_classifier,
    segment_hair,
    train_hair_classifier,
)
from shared_data import SHARED_DATA, needs_shared

BLENDER_DEV = SHARED_DATA / "blender_dev"


def synthetic_hair_image(seed, shape=(240, 320), centre=(120, 160), axes=(70, 90)):
    """A brown, finely striped (strand-like) ellipse over a smooth colour gradient + noise.

    Returns image (H, W, 3) uint8 RGB and the true hair mask (H, W) bool.
    """
    rng = np.random.default_rng(seed)
    H, W = shape
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    inside = ((yy - centre[0]) / axes[0]) ** 2 + ((xx - centre[1]) / axes[1]) ** 2 <= 1
    # background: greyish-blue gradient, brighter at the top, plus sensor noise
    bg = np.stack([90 + 60 * xx / W, 100 + 40 * (1 - yy / H), 130 + 30 * yy / H], -1)
    # hair: brown with strand stripes (period ~3 px, varying phase) and highlights
    phase = rng.uniform(0, 2 * np.pi, W)[None, :] + 0.05 * yy
    stripes = 0.5 + 0.5 * np.sin(2.1 * xx + phase)
    hair = np.stack([70 + 70 * stripes, 45 + 45 * stripes, 20 + 25 * stripes], -1)
    img = np.where(inside[..., None], hair, bg) + rng.normal(0, 6, (H, W, 3))
    return np.clip(img, 0, 255).astype(np.uint8), inside


def test_synthetic_blob_iou_above_0_9():
    img, gt = synthetic_hair_image(seed=0)
    clf = train_hair_classifier([img], [gt], n_components=3, seed=0)
    img2, gt2 = synthetic_hair_image(seed=1, centre=(110, 170), axes=(60, 100))  # new frame
    prob = clf.predict_proba(img2)
    assert prob.shape == gt2.shape and prob.dtype == np.float32
    assert 0.0 <= prob.min() and prob.max() <= 1.0
    assert mask_iou(segment_hair(img2, clf), gt2) > 0.9


def test_texture_separates_hair_from_same_coloured_backdrop():
    """Backdrop: a smooth brown gradient spanning the hair's colours; only texture tells them
    apart (measured IoU 0.95 with texture, 0.0 with colour alone)."""
    def frame(seed, centre, axes, H=240, W=320):
        rng = np.random.default_rng(seed)
        yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
        inside = ((yy - centre[0]) / axes[0]) ** 2 + ((xx - centre[1]) / axes[1]) ** 2 <= 1
        g = xx / W
        bg = np.stack([60 + 100 * g, 40 + 60 * g, 15 + 40 * g], -1)
        s = 0.5 + 0.5 * np.sin(2.1 * xx + rng.uniform(0, 2 * np.pi, W)[None, :] + 0.05 * yy)
        hair = np.stack([70 + 70 * s, 45 + 45 * s, 20 + 25 * s], -1)
        img = np.where(inside[..., None], hair, bg) + rng.normal(0, 4, (H, W, 3))
        return np.clip(img, 0, 255).astype(np.uint8), inside

    img, gt = frame(0, (120, 160), (70, 90))
    img2, gt2 = frame(1, (110, 170), (60, 100))
    with_texture = train_hair_classifier([img], [gt], n_components=3, seed=0)
    colour_only = train_hair_classifier([img], [gt], n_components=3, seed=0, texture=False)
    assert mask_iou(segment_hair(img2, with_texture), gt2) > 0.9
    assert mask_iou(segment_hair(img2, colour_only), gt2) < 0.5


def test_inputs_not_modified_and_deterministic():
    img, gt = synthetic_hair_image(seed=2)
    img0, gt0 = img.copy(), gt.copy()
    a = train_hair_classifier([img], [gt], n_components=2, seed=3).predict_proba(img)
    b = train_hair_classifier([img], [gt], n_components=2, seed=3).predict_proba(img)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(img, img0)
    np.testing.assert_array_equal(gt, gt0)


@pytest.mark.parametrize("texture", [True, False])
def test_classifier_saved_as_arrays_predicts_identically(tmp_path, texture):
    img, gt = synthetic_hair_image(seed=4, shape=(80, 100), centre=(40, 50), axes=(25, 30))
    clf = train_hair_classifier([img], [gt], n_components=2, seed=1, texture=texture)
    save_classifier(clf, tmp_path / "classifier.npz")
    with np.load(tmp_path / "classifier.npz", allow_pickle=False) as z:   # plain arrays only
        assert all(z[k].dtype != object for k in z.files)
    back = load_classifier(tmp_path / "classifier.npz")
    img2, _ = synthetic_hair_image(seed=5, shape=(80, 100), centre=(45, 55), axes=(20, 30))
    np.testing.assert_array_equal(back.predict_proba(img2), clf.predict_proba(img2))
    assert (back.prior_hair, back.texture, back.texture_sigma) == (
        clf.prior_hair, clf.texture, clf.texture_sigma)


def test_classifier_file_that_is_not_one_is_refused(tmp_path):
    path = tmp_path / "classifier.npz"
    path.write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(ValueError, match="not a readable hair classifier"):
        load_classifier(path)
    np.savez(path, meta=np.array('{"format": "other/1"}'))
    with pytest.raises(ValueError, match="expected 'dynhair-hair-classifier/1'"):
        load_classifier(path)
    img, gt = synthetic_hair_image(seed=4, shape=(60, 60), centre=(30, 30), axes=(15, 15))
    save_classifier(train_hair_classifier([img], [gt], n_components=2), path)
    with np.load(path) as z:
        arrays = dict(z)
    arrays["hair_means"] = arrays["hair_means"][:, :2]
    np.savez(path, **arrays)
    with pytest.raises(ValueError, match="inconsistent shapes"):
        load_classifier(path)


def test_features_shape():
    img, _ = synthetic_hair_image(seed=0, shape=(20, 30), centre=(10, 15), axes=(5, 8))
    assert pixel_features(img).shape == (20, 30, 4)
    assert pixel_features(img, texture=False).shape == (20, 30, 3)


def test_clean_mask_removes_speckles_and_small_holes():
    m = np.zeros((100, 100), bool)
    m[20:80, 20:80] = True
    m[45:48, 45:48] = False      # small hole: filled
    m[5, 5] = m[90, 10] = True   # speckles: removed
    out = clean_mask(m)
    assert out[46, 46] and not out[5, 5] and not out[90, 10]
    assert mask_iou(out, np.pad(np.ones((60, 60), bool), 20)) > 0.98


def test_mask_iou():
    a = np.zeros((4, 4), bool); a[:2] = True
    b = np.zeros((4, 4), bool); b[1:3] = True
    assert mask_iou(a, b) == pytest.approx(4 / 12)
    assert mask_iou(a, a) == 1.0 and mask_iou(~a & a, ~a & a) == 1.0
    with pytest.raises(ValueError, match="shapes differ"):
        mask_iou(a, b[:3])


def test_clear_errors():
    with pytest.raises(ValueError, match="no painted masks.*list them under masks"):
        check_painted_masks(None)
    with pytest.raises(ValueError, match="no painted masks"):
        check_painted_masks({"cam00": {}})
    assert check_painted_masks({"cam03": {"0": "b.png"}, "cam00": {"5": "a.png"}}) == [
        ("cam00", 5, "a.png"), ("cam03", 0, "b.png")]
    img, gt = synthetic_hair_image(seed=0, shape=(40, 40), centre=(20, 20), axes=(10, 10))
    with pytest.raises(ValueError, match="1–3 painted"):
        train_hair_classifier([], [])
    with pytest.raises(ValueError, match="resolution"):
        train_hair_classifier([img], [gt[:30]])
    with pytest.raises(ValueError, match="both hair and background"):
        train_hair_classifier([img], [np.ones_like(gt)])


@needs_shared(BLENDER_DEV)
def test_blender_dev_cross_view():
    """Train on the painted mask of cam00 frame 0, segment cam03 frame 0 (Cycles render).

    Measured: IoU 0.936 (0.940 without cleanup); bound below leaves a margin.
    """
    def rgb(p):
        return cv2.imread(str(BLENDER_DEV / p), cv2.IMREAD_COLOR)[..., ::-1].copy()

    def mask(p):
        return cv2.imread(str(BLENDER_DEV / p), cv2.IMREAD_GRAYSCALE) > 127

    clf = train_hair_classifier([rgb("views/cam00/0000.png")], [mask("masks/cam00_0000.png")],
                                n_components=5, seed=0)
    iou = mask_iou(segment_hair(rgb("views/cam03/0000.png"), clf), mask("masks/cam03_0000.png"))
    assert iou > 0.88, iou
