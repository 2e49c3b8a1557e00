"""Undirected angle arithmetic and pseudo-colour pictures of orientation fields."""

from __future__ import annotations

import cv2
import numpy as np


def angle_difference(a, b) -> np.ndarray:
    """Undirected difference of two orientations (radians), in [0, pi/2].

    ``a`` and ``b`` are broadcast together; directions are taken mod pi, so 10 deg and
    190 deg are the same orientation (difference 0) and 0 deg vs 170 deg differ by 10 deg.

    Examples
    --------
    >>> round(float(np.degrees(angle_difference(np.radians(5.0), np.radians(175.0)))), 4)
    10.0
    """
    d = np.mod(np.asarray(a, np.float64) - np.asarray(b, np.float64), np.pi)
    return np.minimum(d, np.pi - d).astype(np.float32)


def orientation_to_color(theta, confidence=None) -> np.ndarray:
    """Pseudo-colour picture of an orientation field: hue = direction, value = confidence.

    Hue runs once around the colour wheel over [0, pi), so 0 and pi (the same undirected
    direction) get the same colour: 0 (horizontal) red, pi/4 (down-right) yellow-green... see
    the wheel made by ``orientation_to_color(np.arctan2(y, x) % np.pi)``.

    Parameters
    ----------
    theta : (H, W) float, radians (taken mod pi).
    confidence : None or (H, W) float in [0, 1] (clipped); None draws full brightness.

    Returns
    -------
    (H, W, 3) uint8 RGB.
    """
    t = np.asarray(theta, np.float64)
    if t.ndim != 2:
        raise ValueError(f"theta must be (H, W), got shape {t.shape}")
    hue = np.mod(t, np.pi) * (180.0 / np.pi)  # OpenCV float HSV: hue in degrees [0, 360)
    hue = (2.0 * hue) % 360.0
    if confidence is None:
        value = np.ones_like(t)
    else:
        value = np.clip(np.asarray(confidence, np.float64), 0.0, 1.0)
        if value.shape != t.shape:
            raise ValueError(f"confidence has shape {value.shape}, expected {t.shape} like theta")
    hsv = np.stack([hue, np.ones_like(t), value], axis=-1).astype(np.float32)
    rgb = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
    return np.clip(np.round(rgb * 255.0), 0, 255).astype(np.uint8)
