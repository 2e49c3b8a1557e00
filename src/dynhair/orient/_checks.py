"""Input checks and conversions shared by :mod:`dynhair.orient` (errors say what and how to fix)."""

from __future__ import annotations

import numpy as np

# ITU-R BT.601 luma; colour images are taken as RGB (images read with cv2.imread are BGR:
# convert with cv2.cvtColor(img, cv2.COLOR_BGR2RGB) or pass the grey image yourself).
_LUMA = np.array([0.299, 0.587, 0.114], np.float32)


def as_gray_image(image, name: str = "image") -> np.ndarray:
    """(H, W) or (H, W, 3|4) array of any numeric dtype -> new (H, W) float32 grey image.

    Integer images are scaled to [0, 1] by their dtype's maximum (uint8 / 255, uint16 / 65535);
    float images are kept as they are; an alpha channel is ignored. Never modifies ``image``.
    """
    a = np.asarray(image)
    if a.dtype == bool:
        a = a.astype(np.float32)
    if not (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)):
        raise TypeError(f"{name} must be a numeric array, got dtype {a.dtype}")
    if a.ndim == 3 and a.shape[2] in (3, 4):
        scale = np.float32(1.0 / np.iinfo(a.dtype).max) if np.issubdtype(a.dtype, np.integer) else np.float32(1)
        gray = (a[..., :3].astype(np.float32) @ _LUMA) * scale
    elif a.ndim == 2:
        gray = a.astype(np.float32, copy=True)
        if np.issubdtype(a.dtype, np.integer):
            gray *= np.float32(1.0 / np.iinfo(a.dtype).max)
    else:
        raise ValueError(f"{name} must be (H, W) grey or (H, W, 3) RGB, got shape {a.shape}")
    if min(gray.shape) < 2:
        raise ValueError(f"{name} is too small to filter: shape {a.shape}")
    if not np.all(np.isfinite(gray)):
        raise ValueError(f"{name} contains NaN or inf; fill them (e.g. np.nan_to_num) before filtering")
    return np.ascontiguousarray(gray)


def as_angle_field(theta, shape, name: str = "theta_field") -> np.ndarray:
    """Angles (radians) broadcast to ``shape`` -> new float32 array reduced to [0, pi)."""
    t = np.asarray(theta, np.float64)
    try:
        t = np.broadcast_to(t, shape)
    except ValueError:
        raise ValueError(f"{name} has shape {t.shape}, expected {shape} (one angle per pixel)") from None
    if not np.all(np.isfinite(t)):
        raise ValueError(f"{name} contains NaN or inf")
    return np.mod(t, np.pi).astype(np.float32)


def as_mask(mask, shape, name: str = "mask"):
    """None or an array of exactly ``shape`` -> None or a new (H, W) bool array."""
    if mask is None:
        return None
    m = np.asarray(mask)
    if m.shape != tuple(shape):
        raise ValueError(f"{name} has shape {m.shape}, expected {tuple(shape)} (same as the image)")
    return m.astype(bool)


def check_orientations(n_orientations) -> int:
    n = int(n_orientations)
    if n < 4 or n != n_orientations:
        raise ValueError(f"n_orientations must be an integer >= 4, got {n_orientations!r}")
    return n
