"""Background removal by a per-pixel hair / not-hair GMM colour classifier (§3, Chen et al. 2012).

The user paints 1–3 binary hair masks (listed under ``masks`` in ``capture.json``); two Gaussian
mixtures, one for hair pixels and one for the rest, are fitted to per-pixel features of those
frames, and every other frame of every view is classified by the posterior of hair.

Features per pixel (float32): CIE Lab colour (``cv2`` scale: L in [0, 100], a and b around 0)
and, with ``texture=True``, the log of the local gradient energy of L (hair is finely textured,
backdrops, skin and clothes mostly are not) — 4 dimensions in all.

Examples
--------
>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> img = np.full((64, 64, 3), 90, np.uint8); img[16:48, 16:48] = (120, 70, 30)
>>> img = np.clip(img + rng.normal(0, 4, img.shape), 0, 255).astype(np.uint8)
>>> mask = np.zeros((64, 64), bool); mask[16:48, 16:48] = True
>>> clf = train_hair_classifier([img], [mask], n_components=2)
>>> round(mask_iou(segment_hair(img, clf), mask), 2) >= 0.95
True
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from sklearn.mixture import GaussianMixture


def check_painted_masks(masks) -> list:
    """The painted masks as ``[(view, frame, path), ...]``; ValueError with the fix if none.

    masks : ``capture.json``'s ``masks`` object ``{view: {frame: path}}`` (frame as int or str),
        or None.
    """
    items = [(view, int(frame), path) for view, frames in (masks or {}).items()
             for frame, path in (frames or {}).items()]
    if not items:
        raise ValueError("no painted masks: paint 1–3 hair masks (white = hair, PNG of the "
                         "view's size) and list them under masks in capture.json, e.g. "
                         "\"masks\": {\"cam00\": {\"0\": \"masks/cam00_0000.png\"}}")
    return sorted(items, key=lambda it: (str(it[0]), it[1]))


def _check_image(image, name="image") -> np.ndarray:
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ValueError(f"{name} must be (H, W, 3) uint8 RGB, got {img.shape} {img.dtype}")
    return img


def pixel_features(image, texture: bool = True, texture_sigma: float = 1.5) -> np.ndarray:
    """Per-pixel classifier features.

    Parameters
    ----------
    image : (H, W, 3) uint8 RGB.
    texture : add the texture channel.
    texture_sigma : Gaussian window (pixels) over which gradient energy is averaged.

    Returns
    -------
    (H, W, 3 or 4) float32: L, a, b[, log(1 + local gradient energy of L)].
    """
    img = _check_image(image)
    lab = cv2.cvtColor(img.astype(np.float32) / 255.0, cv2.COLOR_RGB2Lab)
    if not texture:
        return lab
    L = lab[..., 0]
    gx = cv2.Sobel(L, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(L, cv2.CV_32F, 0, 1, ksize=3)
    energy = cv2.GaussianBlur(gx * gx + gy * gy, (0, 0), texture_sigma)
    return np.concatenate([lab, np.log1p(energy)[..., None]], axis=2)


@dataclass
class HairClassifier:
    """Two GMMs over :func:`pixel_features` and the hair prior.

    hair, background : fitted ``sklearn.mixture.GaussianMixture``; prior_hair : float in (0, 1);
    texture, texture_sigma : the feature settings used in training (reused for prediction).
    """

    hair: GaussianMixture
    background: GaussianMixture
    prior_hair: float
    texture: bool = True
    texture_sigma: float = 1.5

    def predict_proba(self, image, chunk: int = 1 << 18) -> np.ndarray:
        """Posterior probability of hair per pixel.

        image : (H, W, 3) uint8 RGB. Returns (H, W) float32 in [0, 1].
        About 0.5 s per 1280x720 frame with 5 full-covariance components per class.
        """
        f = pixel_features(image, self.texture, self.texture_sigma)
        X = f.reshape(-1, f.shape[-1]).astype(np.float64)
        out = np.empty(len(X), np.float32)
        log_odds_prior = np.log(self.prior_hair) - np.log1p(-self.prior_hair)
        for s in range(0, len(X), chunk):  # bounded memory at any resolution
            x = X[s:s + chunk]
            d = self.hair.score_samples(x) - self.background.score_samples(x) + log_odds_prior
            out[s:s + chunk] = 1.0 / (1.0 + np.exp(-np.clip(d, -50, 50)))
        return out.reshape(f.shape[:2])


def train_hair_classifier(images, masks, n_components: int = 5, seed: int = 0,
                          max_samples: int = 20000, texture: bool = True,
                          texture_sigma: float = 1.5, prior_hair: float | None = None,
                          ignore_border_px: int = 1) -> HairClassifier:
    """Fit the hair and not-hair GMMs from painted masks.

    Parameters
    ----------
    images : list of (H, W, 3) uint8 RGB frames that were painted.
    masks : list of (H, W) bool (or 0/255 uint8) hair masks, same sizes.
    n_components : Gaussians per class.
    seed : random seed of pixel subsampling and GMM initialisation.
    max_samples : training pixels drawn per class (uniformly over all painted frames).
    texture, texture_sigma : see :func:`pixel_features`.
    prior_hair : prior probability of hair; default the hair fraction of the painted frames.
    ignore_border_px : pixels this close to the painted boundary are left out of training
        (brush edges are where painted masks are wrong).

    Returns
    -------
    HairClassifier.
    """
    if len(images) == 0 or len(images) != len(masks):
        raise ValueError(f"need 1–3 painted (image, mask) pairs, got {len(images)} images and "
                         f"{len(masks)} masks")
    feats, labels, keep = [], [], []
    for k, (img, m) in enumerate(zip(images, masks)):
        img = _check_image(img, f"images[{k}]")
        m = np.asarray(m)
        if m.shape != img.shape[:2]:
            raise ValueError(f"masks[{k}] has shape {m.shape}, its image {img.shape[:2]}: paint "
                             "the mask at the image's resolution")
        hair = m > (127 if m.dtype == np.uint8 else 0)
        if ignore_border_px > 0:
            kernel = np.ones((2 * ignore_border_px + 1,) * 2, np.uint8)
            h8 = hair.astype(np.uint8)
            interior = (cv2.erode(h8, kernel) == h8) & (cv2.dilate(h8, kernel) == h8)
        else:
            interior = np.ones_like(hair)
        f = pixel_features(img, texture, texture_sigma)
        feats.append(f.reshape(-1, f.shape[-1]))
        labels.append(hair.ravel())
        keep.append(interior.ravel())
    X, y, keep = np.concatenate(feats), np.concatenate(labels), np.concatenate(keep)
    rng = np.random.default_rng(seed)
    gmms = []
    for cls in (True, False):
        idx = np.flatnonzero((y == cls) & keep)
        if len(idx) < 10 * n_components:
            what = "hair" if cls else "non-hair"
            raise ValueError(f"the painted masks have only {len(idx)} {what} pixels: paint "
                             "masks that contain both hair and background")
        idx = rng.choice(idx, size=min(max_samples, len(idx)), replace=False)
        gmm = GaussianMixture(n_components, covariance_type="full", reg_covar=1e-3,
                              random_state=seed, max_iter=200)
        gmms.append(gmm.fit(X[idx].astype(np.float64)))
    prior = float(y.mean()) if prior_hair is None else float(prior_hair)
    prior = min(max(prior, 1e-3), 1 - 1e-3)
    return HairClassifier(gmms[0], gmms[1], prior, texture, texture_sigma)


def clean_mask(mask, open_px: int = 1, min_component_frac: float = 0.02,
               max_hole_frac: float = 0.002) -> np.ndarray:
    """Morphological cleanup of a hair mask.

    Opening by a (2·open_px+1)² square removes isolated speckles; connected components smaller
    than ``min_component_frac`` of the largest are dropped; holes smaller than
    ``max_hole_frac`` of the image are filled. Gaps between strands larger than that are kept
    (they are real). mask : (H, W) bool. Returns (H, W) bool.
    """
    m = np.asarray(mask, bool).astype(np.uint8)
    if open_px > 0:
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, np.ones((2 * open_px + 1,) * 2, np.uint8))
    n, lab, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    if n <= 1:
        return m.astype(bool)
    areas = stats[1:, cv2.CC_STAT_AREA]
    keep = np.zeros(n, bool)
    keep[1:] = areas >= min_component_frac * areas.max()
    m = keep[lab]
    # holes: background components not touching the border and small
    n, lab, stats, _ = cv2.connectedComponentsWithStats((~m).astype(np.uint8), connectivity=4)
    H, W = m.shape
    x, y, w, h = (stats[:, c] for c in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP,
                                        cv2.CC_STAT_WIDTH, cv2.CC_STAT_HEIGHT))
    inner = (x > 0) & (y > 0) & (x + w < W) & (y + h < H)
    fill = inner & (stats[:, cv2.CC_STAT_AREA] <= max_hole_frac * H * W)
    fill[0] = False  # label 0 is the hair itself here
    return m | fill[lab]


def segment_hair(image, clf: HairClassifier, threshold: float = 0.5,
                 cleanup: bool = True) -> np.ndarray:
    """Hair mask of one frame.

    image : (H, W, 3) uint8 RGB; threshold : on the hair posterior; cleanup : apply
    :func:`clean_mask`. Returns (H, W) bool.
    """
    mask = clf.predict_proba(image) >= threshold
    return clean_mask(mask) if cleanup else mask


def mask_iou(pred, gt) -> float:
    """Intersection over union of two (H, W) boolean masks (1.0 when both are empty)."""
    p, g = np.asarray(pred, bool), np.asarray(gt, bool)
    if p.shape != g.shape:
        raise ValueError(f"mask shapes differ: {p.shape} vs {g.shape}")
    union = np.logical_or(p, g).sum()
    return 1.0 if union == 0 else float(np.logical_and(p, g).sum() / union)


# ----------------------------------------------------------------------------- on disk (no pickles)
CLASSIFIER_FORMAT = "dynhair-hair-classifier/1"
_GMM_ARRAYS = ("weights", "means", "covariances", "precisions_cholesky")


def save_classifier(clf: HairClassifier, path) -> None:
    """Write ``clf`` to ``path`` (``.npz``): each GMM's weights, means, covariances and Cholesky
    precisions as plain arrays and the settings as a JSON string, so that a run folder on a
    shared disk is read with ``np.load(allow_pickle=False)`` and trusts nothing it holds.
    Read with :func:`load_classifier`; predictions are identical (the same float64 arrays)."""
    import json

    for name, gmm in (("hair", clf.hair), ("background", clf.background)):
        if gmm.covariance_type != "full":
            raise ValueError(f"the {name} GMM has covariance_type {gmm.covariance_type!r}; "
                             "only 'full' is saved")
    arrays = {f"{name}_{a}": np.asarray(getattr(gmm, a + "_"), np.float64)
              for name, gmm in (("hair", clf.hair), ("background", clf.background))
              for a in _GMM_ARRAYS}
    meta = {"format": CLASSIFIER_FORMAT, "prior_hair": float(clf.prior_hair),
            "texture": bool(clf.texture), "texture_sigma": float(clf.texture_sigma)}
    with open(path, "wb") as fh:  # a file object: np.savez adds no second suffix
        np.savez(fh, meta=np.array(json.dumps(meta)), **arrays)


def _gmm_from_arrays(z, name: str, path) -> GaussianMixture:
    try:
        w, mu, cov, pc = (np.asarray(z[f"{name}_{a}"], np.float64) for a in _GMM_ARRAYS)
    except KeyError as e:
        raise ValueError(f"{path}: not a hair classifier (no array {e}); rerun the "
                         "hair_classifier stage (dynhair run --force --stages hair_classifier)") from None
    k = w.shape[0] if w.ndim == 1 else -1
    d = mu.shape[1] if mu.ndim == 2 else -1
    if (k < 1 or d not in (3, 4) or mu.shape != (k, d) or cov.shape != (k, d, d)
            or pc.shape != (k, d, d)):
        raise ValueError(f"{path}: the {name} GMM's arrays have inconsistent shapes (weights "
                         f"{w.shape}, means {mu.shape}, covariances {cov.shape}, precisions "
                         f"{pc.shape}); rerun the hair_classifier stage")
    if not all(np.isfinite(a).all() for a in (w, mu, cov, pc)) or (w < 0).any():
        raise ValueError(f"{path}: the {name} GMM holds non-finite or negative weights; rerun "
                         "the hair_classifier stage")
    gmm = GaussianMixture(k, covariance_type="full")
    gmm.weights_, gmm.means_, gmm.covariances_, gmm.precisions_cholesky_ = w, mu, cov, pc
    gmm.precisions_ = pc @ np.swapaxes(pc, 1, 2)
    gmm.converged_, gmm.n_iter_, gmm.lower_bound_ = True, 0, -np.inf
    gmm.n_features_in_ = d
    return gmm


def load_classifier(path) -> HairClassifier:
    """The classifier :func:`save_classifier` wrote to ``path``; ValueError naming the file and
    the fix when it is not one (never unpickles)."""
    import json
    import zipfile

    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"][()]))
            if not isinstance(meta, dict) or meta.get("format") != CLASSIFIER_FORMAT:
                raise ValueError(f"{path}: format {meta.get('format') if isinstance(meta, dict) else meta!r}, "
                                 f"expected {CLASSIFIER_FORMAT!r}; rerun the hair_classifier stage")
            hair = _gmm_from_arrays(z, "hair", path)
            background = _gmm_from_arrays(z, "background", path)
    except (OSError, EOFError, KeyError, zipfile.BadZipFile, json.JSONDecodeError,
            TypeError) as e:
        raise ValueError(f"{path}: not a readable hair classifier ({type(e).__name__}: {e}); "
                         "rerun the hair_classifier stage") from None
    if hair.n_features_in_ != background.n_features_in_:
        raise ValueError(f"{path}: the two GMMs have {hair.n_features_in_} and "
                         f"{background.n_features_in_} features; rerun the hair_classifier stage")
    prior = float(meta.get("prior_hair", float("nan")))
    if not 0.0 < prior < 1.0:
        raise ValueError(f"{path}: prior_hair {prior} is not in (0, 1); rerun the "
                         "hair_classifier stage")
    texture = bool(meta.get("texture", True))
    if hair.n_features_in_ != (4 if texture else 3):
        raise ValueError(f"{path}: texture={texture} but the GMMs have {hair.n_features_in_} "
                         "features; rerun the hair_classifier stage")
    return HairClassifier(hair, background, prior, texture,
                          float(meta.get("texture_sigma", 1.5)))
