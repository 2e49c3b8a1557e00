"""Synthetic motion-path slices with known trajectories (shared by the motion tests)."""

import numpy as np


def line_slice_image(centres, width, *, amplitude=0.5, background=0.3, line_sigma=0.9, noise=0.01, seed=0):
    """(T, W) float32 slice with bright Gaussian-profile lines at ``centres`` (list of (T,) arrays)."""
    rng = np.random.default_rng(seed)
    T = len(centres[0])
    x = np.arange(width)
    img = np.full((T, width), background, np.float32)
    for c in centres:
        img += amplitude * np.exp(-0.5 * ((x[None] - np.asarray(c)[:, None]) / line_sigma) ** 2)
    if noise:
        img += rng.normal(0.0, noise, img.shape).astype(np.float32)
    return img.astype(np.float32)


def match_paths(offsets, t, x, trajectories):
    """For each trajectory, the traced path closest to it: (path index, max |error| over its samples)."""
    out = []
    for c in trajectories:
        best = (None, np.inf, 0)
        for i in range(len(offsets) - 1):
            a, b = offsets[i], offsets[i + 1]
            err = np.abs(x[a:b] - np.asarray(c)[t[a:b]])
            if err.mean() < best[1]:
                best = (i, err.mean(), err)
        out.append(best)
    return out
