"""Gabor kernels (the paper's eq. 2) and their steerable harmonic basis.

Angle convention (the one used by the whole of :mod:`dynhair.orient`): image coordinates
x right, y down; an *orientation* is the direction of a strand (or of a motion path on a
slice), an undirected angle ``phi`` in ``[0, pi)`` measured from +x toward +y. So 0 is a
horizontal strand, ``pi/2`` a vertical one, ``pi/4`` runs from top-left to bottom-right.

The kernel parameter ``theta`` of eq. 2 is *not* that angle: the cosine oscillates along
``u~ = u cos(theta) + v sin(theta)``, so the stripes it matches run along ``v~``, i.e. along
the direction ``theta + pi/2``. A strand at ``phi`` responds to ``theta = phi + pi/2``.
OpenCV's :func:`cv2.getGaborKernel` has the same ``theta`` (the stripes' normal).
:func:`gabor_kernel` keeps the paper's ``theta``; everything else takes strand angles.

Steering: the strand kernel ``K(phi)`` is pi-periodic and smooth in ``phi``, so it is a short
trigonometric series ``K(phi) = G0 + sum_m Gc_m cos(2 m phi) + Gs_m sin(2 m phi)``.
Filtering an image with the ``2M + 1`` basis kernels ``G`` once gives the response at *any*
angle as a weighted sum of the basis responses (Freeman & Adelson 1991). For
sigma = 2, lambda = 4 px, M = 9 (19 filters) reproduces every rotated kernel to a relative
L2 error of ~5e-7, far below float32 image noise.

Examples
--------
>>> k = gabor_kernel(0.0)            # stripes run vertically: a vertical strand (phi = pi/2)
>>> k.shape, k.dtype
((13, 13), dtype('float32'))
>>> basis = steerable_basis()
>>> basis.filters.shape[0], basis.harmonics
(19, 9)
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np


def default_kernel_size(sigma_u: float, sigma_v: float) -> int:
    """Odd side length covering +-3 sigma of the Gaussian envelope (13 px for sigma = 2)."""
    return 2 * int(math.ceil(3.0 * max(sigma_u, sigma_v))) + 1


def _check_params(sigma_u, sigma_v, lam, size):
    if not (sigma_u > 0 and sigma_v > 0 and lam > 0):
        raise ValueError(f"Gabor parameters must be positive: sigma_u={sigma_u}, sigma_v={sigma_v}, "
                         f"lam={lam} (the paper uses sigma_u = sigma_v = 2, lam = 4 px)")
    if size is None:
        return default_kernel_size(sigma_u, sigma_v)
    size = int(size)
    if size < 3 or size % 2 == 0:
        raise ValueError(f"kernel size must be an odd integer >= 3, got {size}")
    return size


def _gabor(theta, sigma_u, sigma_v, lam, size) -> np.ndarray:
    """Zero-mean eq. 2 kernel(s) in float64; ``theta`` scalar or (J,) -> (S, S) or (J, S, S)."""
    r = size // 2
    v, u = np.mgrid[-r:r + 1, -r:r + 1].astype(np.float64)  # rows are v (y down), columns u (x)
    th = np.asarray(theta, np.float64)[..., None, None]
    ut = u * np.cos(th) + v * np.sin(th)
    vt = -u * np.sin(th) + v * np.cos(th)
    k = np.exp(-0.5 * (ut ** 2 / sigma_u ** 2 + vt ** 2 / sigma_v ** 2)) * np.cos(2 * np.pi * ut / lam)
    # Zero mean: a flat region (and the DC of any image) gives no response.
    return k - k.mean(axis=(-2, -1), keepdims=True)


def gabor_kernel(theta: float, sigma_u: float = 2.0, sigma_v: float = 2.0, lam: float = 4.0,
                 size: int | None = None) -> np.ndarray:
    """The paper's eq. 2 Gabor kernel, made zero-mean.

    ``K(u, v) = exp(-(u~^2/sigma_u^2 + v~^2/sigma_v^2)/2) cos(2 pi u~/lam) - mean``, with
    ``u~ = u cos(theta) + v sin(theta)``, ``v~ = -u sin(theta) + v cos(theta)``; ``u`` is the
    column offset (x, right) and ``v`` the row offset (y, down) from the centre.

    ``theta`` is the direction *across* the stripes the kernel matches (as in
    :func:`cv2.getGaborKernel`): the stripes, hence the strand, run at ``phi = theta + pi/2``.
    Use :func:`strand_kernel` to ask by strand direction.

    Parameters
    ----------
    theta : float, radians, normal of the matched stripes.
    sigma_u, sigma_v : float, pixels, Gaussian widths across / along the stripes.
    lam : float, pixels, wavelength of the cosine.
    size : odd int or None, side of the square kernel; default ``2 ceil(3 max(sigma)) + 1``.

    Returns
    -------
    kernel : (S, S) float32, indexed ``[row (v), column (u)]``, centre at ``[S//2, S//2]``.
        Even (``kernel[::-1, ::-1] == kernel``), so correlation and convolution agree.
    """
    size = _check_params(sigma_u, sigma_v, lam, size)
    return _gabor(float(theta), sigma_u, sigma_v, lam, size).astype(np.float32)


def strand_kernel(phi: float, sigma_u: float = 2.0, sigma_v: float = 2.0, lam: float = 4.0,
                  size: int | None = None) -> np.ndarray:
    """:func:`gabor_kernel` that responds most to a strand at direction ``phi`` (radians).

    Equal to ``gabor_kernel(phi + pi/2, ...)``. Returns (S, S) float32.
    """
    return gabor_kernel(phi + 0.5 * np.pi, sigma_u, sigma_v, lam, size)


@dataclass(frozen=True)
class SteerableBasis:
    """Harmonic basis of the strand kernels ``K(phi) = strand_kernel(phi)``.

    Attributes
    ----------
    filters : (2M+1, S, S) float32, ``[G0, Gc_1, Gs_1, ..., Gc_M, Gs_M]``; read-only.
    harmonics : int, M.
    residual : float, relative L2 error of the steered kernel, RMS over all angles.
    sigma_u, sigma_v, lam : float, pixels, the kernel parameters.
    """

    filters: np.ndarray
    harmonics: int
    residual: float
    sigma_u: float
    sigma_v: float
    lam: float

    @property
    def size(self) -> int:
        """Kernel side length S (pixels)."""
        return self.filters.shape[-1]

    def weights(self, phi) -> np.ndarray:
        """Steering weights for strand angles ``phi`` (radians, any shape (...)).

        Returns (..., 2M+1) float64 ``[1, cos 2phi, sin 2phi, ..., cos 2M phi, sin 2M phi]``,
        so that ``strand_kernel(phi) ~= weights(phi) @ filters``.
        """
        phi = np.asarray(phi, np.float64)
        m = np.arange(1, self.harmonics + 1)
        a = 2.0 * phi[..., None] * m
        w = np.empty(phi.shape + (2 * self.harmonics + 1,))
        w[..., 0] = 1.0
        w[..., 1::2] = np.cos(a)
        w[..., 2::2] = np.sin(a)
        return w


@functools.lru_cache(maxsize=32)
def steerable_basis(sigma_u: float = 2.0, sigma_v: float = 2.0, lam: float = 4.0,
                    size: int | None = None, tol: float = 1e-6) -> SteerableBasis:
    """Smallest harmonic basis that steers the strand kernel to relative error <= ``tol``.

    The kernel is sampled at J = 256 angles and projected on ``cos/sin(2 m phi)``; the number
    of harmonics M is the smallest with RMS relative residual (over angles) <= ``tol``.
    Cached: repeated calls with the same parameters return the same (read-only) object.

    Parameters
    ----------
    sigma_u, sigma_v, lam, size : as :func:`gabor_kernel`.
    tol : float, relative L2 error allowed for the steered kernels (1e-6: exact in float32).

    Returns
    -------
    SteerableBasis
    """
    size = _check_params(sigma_u, sigma_v, lam, size)
    n_samples = 256
    phi = np.arange(n_samples) * (np.pi / n_samples)
    kernels = _gabor(phi + 0.5 * np.pi, sigma_u, sigma_v, lam, size).reshape(n_samples, -1)
    m = np.arange(n_samples // 2)
    cos_w = np.cos(2.0 * m[:, None] * phi[None, :])
    sin_w = np.sin(2.0 * m[:, None] * phi[None, :])
    coef_c = (2.0 / n_samples) * cos_w @ kernels   # (n/2, S*S); row 0 is 2 G0
    coef_s = (2.0 / n_samples) * sin_w @ kernels
    coef_c[0] *= 0.5
    # Mean squared kernel over angles = |G0|^2 + 1/2 sum_m (|Gc_m|^2 + |Gs_m|^2) (Parseval).
    energy = np.concatenate([[np.sum(coef_c[0] ** 2)],
                             0.5 * (np.sum(coef_c[1:] ** 2, axis=1) + np.sum(coef_s[1:] ** 2, axis=1))])
    total = float(np.mean(np.sum(kernels ** 2, axis=1)))
    tail = np.maximum(total - np.cumsum(energy), 0.0)
    residuals = np.sqrt(tail / total)
    ok = np.nonzero(residuals <= tol)[0]
    if len(ok) == 0:
        raise ValueError(f"cannot steer the Gabor kernel (sigma_u={sigma_u}, sigma_v={sigma_v}, lam={lam}, "
                         f"size={size}) to tol={tol} with {n_samples // 2} harmonics; raise tol")
    M = int(ok[0])
    filters = np.empty((2 * M + 1, size * size))
    filters[0] = coef_c[0]
    filters[1::2] = coef_c[1:M + 1]
    filters[2::2] = coef_s[1:M + 1]
    filters = filters.reshape(-1, size, size).astype(np.float32)
    filters.setflags(write=False)
    return SteerableBasis(filters, M, float(residuals[M]), float(sigma_u), float(sigma_v), float(lam))
