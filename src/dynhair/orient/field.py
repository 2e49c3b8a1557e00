"""Dense 2D orientation fields with confidence (Paris et al. 2004; Chai et al. 2012).

``orientation_field`` is what §3 (per-view orientation maps for the line-aware stereo) and
§4.1 (directions on motion-path slices) call: argmax of the |Gabor| bank, the angular
variance confidence of :func:`dynhair.orient.reduce_bank` normalised per image, then Chai's
refinement, which filters the confidence map itself so the result follows its ridges.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from dynhair.orient._checks import as_angle_field, as_gray_image, as_mask, check_orientations
from dynhair.orient.bank import reduce_bank


def normalize_confidence(raw, mask=None, percentile: float = 99.0) -> np.ndarray:
    """Divide a raw confidence map by its ``percentile``-th value and clip to [0, 1].

    The robust maximum is taken over ``mask`` pixels (all pixels when None); pixels outside
    the mask get 0. A map that is 0 everywhere stays 0.

    Parameters
    ----------
    raw : (H, W) float, non-negative.
    mask : None or (H, W) bool.
    percentile : float in (0, 100].

    Returns
    -------
    (H, W) float32 in [0, 1].
    """
    r = np.asarray(raw, np.float32)
    if r.ndim != 2:
        raise ValueError(f"confidence must be (H, W), got shape {r.shape}")
    m = as_mask(mask, r.shape)
    out = _normalize(r, m, percentile)
    if m is not None:
        out[~m] = 0.0
    return out


def _normalize(raw, m, percentile):
    """raw / percentile over mask ``m`` (all pixels if None), clipped; outside left as scaled."""
    if not 0.0 < percentile <= 100.0:
        raise ValueError(f"percentile must be in (0, 100], got {percentile}")
    values = raw if m is None else raw[m]
    scale = float(np.percentile(values, percentile)) if values.size else 0.0
    out = np.zeros(raw.shape, np.float32)
    if scale > 0.0:
        np.clip(raw / np.float32(scale), 0.0, 1.0, out=out)
    return out


def _pass(image, n, sigma, lam, m, percentile, polarity):
    """One Gabor pass: theta and confidence normalised over ``m`` but not zeroed outside it."""
    red = reduce_bank(image, n, sigma, lam, polarity=polarity)
    return red.theta, _normalize(red.confidence, m, percentile)


def smooth_orientation(theta, weights, sigma: float = 1.5) -> np.ndarray:
    """Weighted Gaussian average of undirected orientations (on doubled angles).

    ``theta_out = 1/2 atan2(G * (w sin 2theta), G * (w cos 2theta))`` with ``G`` a Gaussian of
    ``sigma`` px (symmetric borders). Doubling the angle makes 0 and pi the same direction;
    pixels with weight 0 take the direction of their weighted neighbourhood.

    Parameters
    ----------
    theta : (H, W) float, radians.
    weights : (H, W) float >= 0.
    sigma : float, pixels; 0 returns ``theta`` (mod pi) unchanged.

    Returns
    -------
    (H, W) float32 in [0, pi).
    """
    th = np.asarray(theta, np.float64)
    w = np.asarray(weights, np.float64)
    if th.shape != w.shape or th.ndim != 2:
        raise ValueError(f"theta {th.shape} and weights {w.shape} must be the same (H, W) shape")
    if sigma <= 0:
        return as_angle_field(th, th.shape, "theta")
    c = ndimage.gaussian_filter(w * np.cos(2 * th), sigma, mode="reflect")
    s = ndimage.gaussian_filter(w * np.sin(2 * th), sigma, mode="reflect")
    out = np.mod(0.5 * np.arctan2(s, c), np.pi)
    # Where no weight reaches (all-zero neighbourhood) keep the input direction.
    out = np.where(np.hypot(c, s) > 0, out, np.mod(th, np.pi))
    return as_angle_field(out, th.shape, "theta")


def refine_orientation(theta, confidence, passes: int = 1, n_orientations: int = 180,
                       sigma: float = 2.0, lam: float = 4.0, mask=None, percentile: float = 99.0,
                       smooth_sigma: float = 1.5):
    """Chai et al. 2012 refinement: re-estimate orientation on the confidence map.

    Each pass takes the confidence map as the input *image* of another Gabor pass (as bright
    ridges, ``polarity="bright"``). The ridges run along the strands, so the new orientations
    follow them, and isolated noisy responses, which make no ridge, lose confidence. A pixel
    keeps its previous orientation where that was more confident than the new one ("keep
    orientations where the confidence is high"); the confidence becomes the new pass's.
    Finally, where ``smooth_sigma > 0``, orientations are averaged over a Gaussian
    neighbourhood weighted by the squared refined confidence (:func:`smooth_orientation`),
    so low-confidence outliers take their confident neighbours' direction.

    Measured (n = 90) on noisy parallel lines (7 px apart, noise std 0.3 / 0.5 of the line contrast,
    5 angles x 3 seeds, mean error on line pixels): raw 7.3 / 18.6 deg; 3 passes without
    smoothing 5.1 / 11.8; 1 pass with smoothing 1.8 / 7.1; 3 passes with smoothing 1.1 / 3.5.
    On a single isolated noisy line the passes alone do not lower the error (7.1 -> 7.1 deg
    at noise 0.3) but clean the confidence (background 0.37 -> 0.12), and with smoothing it
    drops to 3.1.

    Trade-off: a dense, regular texture (a clean grating) gives a nearly flat confidence map,
    which has no ridges, so Chai's refined confidence there falls below that of noise (on a
    half grating / half noise image of equal contrast the noise-to-grating ratio of median
    confidence goes from 0.2-0.4 before to 1.3-2.6 after one pass; keeping the geometric mean
    of old and new confidence only brings it to 0.6-1.0). So refine for sparse ridges (§4.1
    path tracing and re-centering); where dense coverage of regular texture matters more,
    use the unrefined confidence (``refine_passes=0``).

    Parameters
    ----------
    theta : (H, W) float, strand directions, radians (taken mod pi).
    confidence : (H, W) float in [0, 1], e.g. from :func:`orientation_field` with
        ``refine_passes=0``.
    passes : int >= 0 (Chai et al. use up to 3; §4.1 uses 1).
    n_orientations, sigma, lam : the bank, as :func:`dynhair.orient.filter_bank`.
    mask : None or (H, W) bool; confidence is normalised over it and 0 outside.
    percentile : float, robust maximum for :func:`normalize_confidence`.
    smooth_sigma : float, pixels, final confidence-weighted smoothing (0 = Chai's passes only).

    Returns
    -------
    theta : (H, W) float32 in [0, pi).
    confidence : (H, W) float32 in [0, 1].
    """
    conf = np.asarray(confidence, np.float32)
    if conf.ndim != 2:
        raise ValueError(f"confidence must be (H, W), got shape {conf.shape}")
    th = as_angle_field(theta, conf.shape, "theta")
    n = check_orientations(n_orientations)
    m = as_mask(mask, conf.shape)
    if passes < 0:
        raise ValueError(f"passes must be >= 0, got {passes}")
    if not np.all(np.isfinite(conf)):
        raise ValueError("confidence contains NaN or inf")
    for _ in range(int(passes)):
        # Filter the confidence map whole (not zeroed outside the mask: that would add a step
        # along the mask border whose edge orientation leaks into the hair).
        th_new, conf_new = _pass(conf, n, sigma, lam, m, percentile, "bright")
        th = np.where(conf > conf_new, th, th_new).astype(np.float32)
        conf = conf_new
    if m is not None:
        conf = np.where(m, conf, np.float32(0))
    if passes and smooth_sigma > 0:
        th = smooth_orientation(th, conf.astype(np.float64) ** 2, smooth_sigma)
    return th, conf


def orientation_field(image, n_orientations: int = 180, sigma: float = 2.0, lam: float = 4.0,
                      refine_passes: int = 1, mask=None, percentile: float = 99.0,
                      polarity: str = "abs", smooth_sigma: float = 1.5):
    """Dense strand orientation and confidence of an image.

    Parameters
    ----------
    image : (H, W) grey or (H, W, 3) RGB, any numeric dtype (integers scaled to [0, 1]).
    n_orientations : int, bank size (angles ``k pi / n``; the argmax is refined sub-bin).
    sigma, lam : float, pixels; Gabor sigma_u = sigma_v = sigma and wavelength (paper: 2, 4).
    refine_passes : int, passes of :func:`refine_orientation` (0 = raw Gabor argmax).
    smooth_sigma : float, pixels, the refinement's final confidence-weighted smoothing
        (see :func:`refine_orientation`; ignored when ``refine_passes == 0``).
    mask : None or (H, W) bool, the hair region; confidence is normalised over it and set to
        0 outside (the image is filtered whole, so the mask border makes no false edges).
    percentile : float, the confidence is divided by this percentile of the raw confidence
        (over the mask) and clipped to [0, 1].
    polarity : "abs" (default: bright and dark strands), "bright" or "dark", see
        :func:`dynhair.orient.filter_bank`. The refinement always filters the confidence
        map as bright ridges.

    Returns
    -------
    theta : (H, W) float32, strand direction in [0, pi), radians from +x toward +y (y down).
    confidence : (H, W) float32 in [0, 1].

    Examples
    --------
    >>> import numpy as np
    >>> y, x = np.mgrid[:64, :64]
    >>> stripes = np.cos(2 * np.pi * y / 4.0)          # horizontal stripes: strands along x
    >>> theta, conf = orientation_field(stripes, n_orientations=36, refine_passes=0)
    >>> round(float(np.degrees(np.median(theta[16:48, 16:48]))) % 180, 1)
    0.0
    """
    img = as_gray_image(image)
    m = as_mask(mask, img.shape)
    n = check_orientations(n_orientations)
    theta, conf = _pass(img, n, sigma, lam, m, percentile, polarity)
    if refine_passes:
        theta, conf = refine_orientation(theta, conf, refine_passes, n, sigma, lam, m, percentile,
                                         smooth_sigma)
    elif m is not None:
        conf = np.where(m, conf, np.float32(0))
    return theta, conf
