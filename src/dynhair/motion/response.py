"""The Gabor half of §4.1's hybrid detector: eq. 2's kernel rotated to a per-pixel direction.

On a slice (columns x, rows t) the direction ``(dx, 1)`` has the line angle
``phi = atan2(1, dx)`` of :mod:`dynhair.orient`'s convention (strand direction in [0, pi)
from +x toward +y); eq. 2's own ``theta`` is the normal of the stripes, ``phi + pi/2``, which
:func:`dynhair.orient.strand_kernel` handles. :func:`direction_response` correlates each
pixel with the kernel for its own angle, from a table of 720 kernels made by
:func:`dynhair.orient.strand_kernel` (0.25° apart), or calls
:func:`dynhair.orient.response_at` (steered, exact angles, ~15× slower on slices).
"""

from __future__ import annotations

import functools
import math

import numba
import numpy as np

__all__ = ["direction_response", "path_angle"]

_N_ANGLES = 720


def path_angle(dx) -> np.ndarray:
    """Line angle ``phi = atan2(1, dx)`` in (0, pi) of the slice direction ``(dx, 1)``.

    Parameters
    ----------
    dx : (...) array, pixels per frame.

    Returns
    -------
    (...) float32 radians, in :mod:`dynhair.orient`'s convention on the slice image.

    Examples
    --------
    >>> [round(float(a), 4) for a in path_angle(np.array([0.0, 1.0, -1.0]))]
    [1.5708, 0.7854, 2.3562]
    """
    return np.arctan2(np.float32(1.0), np.asarray(dx, np.float32)).astype(np.float32)


@functools.lru_cache(maxsize=8)
def _kernel_table(sigma: float, lam: float, n_angles: int) -> np.ndarray:
    """(n_angles, S, L) float32 strand kernels at ``phi_k = k pi / n_angles`` (read-only).

    ``S = 2 ceil(2.5 sigma) + 1`` (11 for sigma = 2): the Gaussian envelope is cut at 2.5
    sigma (weight 4 % there) rather than 3 (1 %), a 10 % faster response with the same
    traced paths on our captures. Columns ``S..L-1`` are zeros: rows padded to a multiple of 8
    so the per-pixel dot product runs on whole SIMD lanes.
    """
    from dynhair.orient import strand_kernel

    size = 2 * math.ceil(2.5 * sigma) + 1
    kernels = np.stack([strand_kernel(k * math.pi / n_angles, sigma, sigma, lam, size) for k in range(n_angles)])
    S = kernels.shape[1]
    table = np.zeros((n_angles, S, -(-S // 8) * 8), np.float32)
    table[:, :, :S] = kernels
    table.setflags(write=False)
    return table


@functools.lru_cache(maxsize=8)
def _line_response(sigma: float, lam: float) -> float:
    """|response| at the centre of a 1-px line of contrast 1 along the kernel's direction."""
    k = _kernel_table(sigma, lam, 4)[2]  # phi = pi/2: a vertical line, the centre column
    return float(abs(k[:, k.shape[0] // 2].sum()))


@numba.njit(cache=True, nogil=True, fastmath=True)
def _response_table(padded, index, table, out):
    T, W = out.shape
    S = table.shape[1]
    L = table.shape[2]
    acc = np.zeros(L, np.float32)
    for t in range(T):
        for x in range(W):
            k = table[index[t, x]]
            for j in range(L):
                acc[j] = 0.0
            for i in range(S):  # lane-wise accumulation, one reduction per pixel (SIMD)
                row = padded[t + i]
                ki = k[i]
                for j in range(L):
                    acc[j] += row[x + j] * ki[j]
            total = np.float32(0.0)
            for j in range(L):
                total += acc[j]
            out[t, x] = total


def direction_response(grey, dx, sigma: float = 2.0, lam: float = 4.0, *, polarity: str = "abs",
                       method: str = "table", n_angles: int = _N_ANGLES) -> np.ndarray:
    """Response of the eq.-2 Gabor kernel rotated to each pixel's path direction ``(dx, 1)``.

    Parameters
    ----------
    grey : (T, W) float slice (one channel).
    dx : (T, W) float, pixels per frame (see :func:`block_match`).
    sigma, lam : float, pixels; sigma_u = sigma_v = sigma (paper: 2, 4).
    polarity : "abs" (``|K * I|``, bright and dark strands), "bright" (``max(K * I, 0)``),
        "dark" (``max(-K * I, 0)``) or "signed" (``K * I``).
    method : "table" (numba, kernel table of ``n_angles`` angles; default) or "steerable"
        (:func:`dynhair.orient.response_at`, exact angles, slower).
    n_angles : int, size of the kernel table (angles ``k pi / n_angles``).

    Returns
    -------
    (T, W) float32 (>= 0 unless "signed"). Borders are symmetric (``dcba|abcd``), as in :mod:`dynhair.orient`.
    """
    g = np.asarray(grey, np.float32)
    d = np.asarray(dx, np.float32)
    if g.ndim != 2 or d.shape != g.shape:
        raise ValueError(f"grey and dx must both be (T, W); got {g.shape} and {d.shape}")
    if not np.all(np.isfinite(d)):
        raise ValueError("dx contains NaN or inf")
    if polarity not in ("abs", "bright", "dark", "signed"):
        raise ValueError(f'polarity must be "abs", "bright", "dark" or "signed", got {polarity!r}')
    phi = path_angle(d)
    if method == "steerable":
        from dynhair.orient import response_at

        return response_at(g, phi, sigma, lam, polarity=polarity)
    if method == "table":
        table = _kernel_table(float(sigma), float(lam), int(n_angles))
        r = table.shape[1] // 2
        padded = np.pad(g, r, mode="symmetric")
        padded = np.ascontiguousarray(np.pad(padded, ((0, 0), (0, table.shape[2] - table.shape[1]))))
        index = (np.rint(phi * np.float32(n_angles / math.pi)).astype(np.int64) % n_angles)
        signed = np.empty(g.shape, np.float32)
        _response_table(padded, index, table, signed)
    else:
        raise ValueError(f'method must be "table" or "steerable", got {method!r}')
    if polarity == "signed":
        return signed
    if polarity == "abs":
        return np.abs(signed)
    return np.maximum(signed if polarity == "bright" else -signed, np.float32(0.0))


