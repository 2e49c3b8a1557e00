"""Oriented Gabor filter banks: responses at every bank angle or at one angle per pixel.

All filtering is *correlation* (``out[y, x] = sum K[dy, dx] I[y + dy, x + dx]``, the
convention of :func:`scipy.ndimage.correlate` and :func:`cv2.filter2D`) with symmetric
("reflect", ``dcba|abcd``) borders, done by FFT. The Gabor kernels are even, so it equals
convolution for them, but :func:`correlate_reflect` is also correct for odd kernels.

The bank is *steered* (see :mod:`dynhair.orient.kernels`): the image is filtered once with
the 2M + 1 harmonic basis kernels (19 for sigma = 2, lam = 4), and the response at any angle
is a weighted sum of those. That makes 180 orientations cost 19 FFTs plus a small dot product
per pixel and angle, gives exact (not quantised) responses at arbitrary per-pixel angles
(:func:`response_at`), and lets :func:`reduce_bank` get argmax and confidence without ever
holding the (n, H, W) stack (660 MB for 180 orientations at 720p).

Polarity: by default responses are ``F(phi) = |K(phi) * I|`` (Chai et al. 2012), so bright
and dark strands both respond, but a thin line then also gives weaker side ridges at
+-lam/2 (the kernel's negative lobes). ``polarity="bright"`` (``max(K * I, 0)``) keeps only
bright lines on darker surround (one ridge per line; what the refinement uses on confidence
maps), ``"dark"`` only dark lines, ``"signed"`` (bank and :func:`response_at` only) ``K * I``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
import scipy.fft

from dynhair.orient._checks import as_angle_field, as_gray_image, check_orientations
from dynhair.orient.kernels import steerable_basis, strand_kernel

_PIXEL_BLOCK = 4096  # pixels per parallel task in the numba kernels (keeps the (n,) buffer hot)
_POLARITY = {"abs": 0, "bright": 1, "dark": 2}


def _polarity_mode(polarity, allow_signed=False) -> int:
    if allow_signed and polarity == "signed":
        return -1
    if polarity not in _POLARITY:
        allowed = list(_POLARITY) + (["signed"] if allow_signed else [])
        raise ValueError(f"polarity must be one of {allowed}, got {polarity!r}")
    return _POLARITY[polarity]


def _apply_polarity_np(s: np.ndarray, mode: int) -> np.ndarray:
    """In place on a float32 array of signed responses (mode as :func:`_polarity_mode`)."""
    if mode == 0:
        np.abs(s, out=s)
    elif mode == 1:
        np.maximum(s, 0.0, out=s)
    elif mode == 2:
        np.negative(s, out=s)
        np.maximum(s, 0.0, out=s)
    return s


def bank_angles(n_orientations: int = 180) -> np.ndarray:
    """Strand directions of the bank, ``phi_k = k pi / n``: (n,) float32 radians in [0, pi)."""
    n = check_orientations(n_orientations)
    return (np.arange(n) * (np.pi / n)).astype(np.float32)


def correlate_reflect(image, kernels) -> np.ndarray:
    """Correlate one image with several same-size kernels, symmetric borders, by FFT.

    Equals ``scipy.ndimage.correlate(image, k, mode="reflect")`` for each kernel ``k`` (to
    float32 rounding), for any kernel, symmetric or not.

    Parameters
    ----------
    image : (H, W) float array.
    kernels : (S, S) or (B, S, S) float array, odd S, centre at ``[S//2, S//2]``.

    Returns
    -------
    (H, W) or (B, H, W) float32.
    """
    img = as_gray_image(image)
    k = np.asarray(kernels, np.float32)
    single = k.ndim == 2
    k = k[None] if single else k
    if k.ndim != 3 or k.shape[1] != k.shape[2] or k.shape[1] % 2 == 0:
        raise ValueError(f"kernels must be (S, S) or (B, S, S) with odd S, got shape {np.shape(kernels)}")
    H, W = img.shape
    r = k.shape[1] // 2
    padded = np.pad(img, r, mode="symmetric")  # numpy 'symmetric' == scipy.ndimage 'reflect'
    # Linear convolution with the flipped kernel, read at offset 2r, is the correlation; an FFT
    # size >= H + 2r keeps the circular wrap out of the rows and columns we read.
    shape = (scipy.fft.next_fast_len(H + 2 * r, real=True), scipy.fft.next_fast_len(W + 2 * r, real=True))
    spectrum = scipy.fft.rfft2(padded, s=shape, workers=-1)
    out = np.empty((len(k), H, W), np.float32)
    for i, kern in enumerate(k):
        kf = scipy.fft.rfft2(kern[::-1, ::-1], s=shape, workers=-1)
        full = scipy.fft.irfft2(spectrum * kf, s=shape, workers=-1)
        out[i] = full[2 * r:2 * r + H, 2 * r:2 * r + W]
    return out[0] if single else out


def steerable_responses(image, sigma: float = 2.0, lam: float = 4.0):
    """Filter ``image`` with the steerable basis of the strand Gabor kernel.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) array (see :func:`dynhair.orient.as_gray_image`).
    sigma, lam : float, pixels (sigma_u = sigma_v = sigma).

    Returns
    -------
    basis : SteerableBasis
    responses : (2M+1, H, W) float32; the signed response to ``strand_kernel(phi)`` is
        ``basis.weights(phi) @ responses`` (per pixel).
    """
    basis = steerable_basis(float(sigma), float(sigma), float(lam))
    return basis, correlate_reflect(image, basis.filters)


def filter_bank(image, n_orientations: int = 180, sigma: float = 2.0, lam: float = 4.0, *,
                polarity: str = "abs", method: str = "steerable") -> np.ndarray:
    """Responses to the Gabor kernel at every bank angle ``phi_k = k pi / n``.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) array.
    n_orientations : int, number of strand directions n.
    sigma, lam : float, pixels (sigma_u = sigma_v = sigma; the paper: 2 and 4).
    polarity : "abs" ``|K * I|`` (default), "bright" ``max(K * I, 0)``, "dark"
        ``max(-K * I, 0)`` or "signed" ``K * I`` (see module doc).
    method : "steerable" (19 FFTs + steering, default) or "direct" (one FFT per orientation;
        the reference, ~10x slower at n = 180).

    Returns
    -------
    (n, H, W) float32; ``[k]`` is the response of the strand direction ``bank_angles(n)[k]``.
        For large images prefer :func:`reduce_bank`, which never materialises this stack.
    """
    n = check_orientations(n_orientations)
    mode = _polarity_mode(polarity, allow_signed=True)
    img = as_gray_image(image)
    phi = bank_angles(n)
    if method == "direct":
        kernels = np.stack([strand_kernel(p, sigma, sigma, lam) for p in phi])
        stack = correlate_reflect(img, kernels)
    elif method == "steerable":
        basis, resp = steerable_responses(img, sigma, lam)
        weights = basis.weights(phi).astype(np.float32)  # (n, B)
        stack = (weights @ resp.reshape(len(resp), -1)).reshape(n, *img.shape)
    else:
        raise ValueError(f"method must be 'steerable' or 'direct', got {method!r}")
    return _apply_polarity_np(stack, mode)


@dataclass(frozen=True)
class BankReduction:
    """Per-pixel summary of a filter bank over orientations.

    Attributes
    ----------
    theta : (H, W) float32, radians in [0, pi), strand direction of the strongest response
        (with sub-bin parabolic refinement when requested).
    index : (H, W) int32, bank index of the strongest response.
    response : (H, W) float32, the strongest response ``F(phi~)``.
    confidence : (H, W) float32, raw (un-normalised) confidence
        ``sqrt(1/n sum_k d(phi_k, phi~) (F(phi_k) - F(phi~))^2)``, see :func:`reduce_bank`.
    """

    theta: np.ndarray
    index: np.ndarray
    response: np.ndarray
    confidence: np.ndarray


@numba.njit(cache=True, inline="always")
def _reduce_pixel(f, dist):
    """argmax, max, raw confidence and parabolic sub-bin offset of one pixel's |responses|."""
    n = f.shape[0]
    a = 0
    fm = f[0]
    for k in range(1, n):
        if f[k] > fm:
            fm = f[k]
            a = k
    acc = 0.0
    for k in range(n):
        j = k - a
        if j < 0:
            j += n
        d = f[k] - fm
        acc += dist[j] * d * d
    fl = f[a - 1] if a > 0 else f[n - 1]
    fr = f[a + 1] if a < n - 1 else f[0]
    den = fl - 2.0 * fm + fr
    delta = 0.5 * (fl - fr) / den if den < 0.0 else 0.0
    return a, fm, math.sqrt(acc / n), delta


@numba.njit(cache=True, inline="always")
def _apply_polarity(f, mode):
    """In place: 0 |s| (abs), 1 max(s, 0) (bright), 2 max(-s, 0) (dark)."""
    for k in range(f.shape[0]):
        if mode == 0:
            f[k] = abs(f[k])
        elif mode == 1:
            f[k] = max(f[k], 0.0)
        else:
            f[k] = max(-f[k], 0.0)


@numba.njit(cache=True, parallel=True, fastmath=True)
def _reduce_steered(resp, weights, dist, mode, block):
    """resp (B, P), weights (B, n) -> index, max, confidence, delta per pixel (P,)."""
    B, P = resp.shape
    n = weights.shape[1]
    index = np.empty(P, np.int32)
    fmax = np.empty(P, np.float32)
    conf = np.empty(P, np.float32)
    delta = np.empty(P, np.float32)
    n_blocks = (P + block - 1) // block
    for blk in numba.prange(n_blocks):
        f = np.empty(n, np.float32)
        for p in range(blk * block, min(P, (blk + 1) * block)):
            for k in range(n):
                f[k] = 0.0
            for b in range(B):
                x = resp[b, p]
                for k in range(n):
                    f[k] += weights[b, k] * x
            _apply_polarity(f, mode)
            a, fm, c, dl = _reduce_pixel(f, dist)
            index[p] = a
            fmax[p] = fm
            conf[p] = c
            delta[p] = dl
    return index, fmax, conf, delta


@numba.njit(cache=True, parallel=True)
def _reduce_stack(stack, dist, mode, block):
    """stack (n, P) of responses -> index, max, confidence, delta per pixel (P,)."""
    n, P = stack.shape
    index = np.empty(P, np.int32)
    fmax = np.empty(P, np.float32)
    conf = np.empty(P, np.float32)
    delta = np.empty(P, np.float32)
    n_blocks = (P + block - 1) // block
    for blk in numba.prange(n_blocks):
        f = np.empty(n, np.float32)
        for p in range(blk * block, min(P, (blk + 1) * block)):
            for k in range(n):
                f[k] = stack[k, p]
            _apply_polarity(f, mode)
            a, fm, c, dl = _reduce_pixel(f, dist)
            index[p] = a
            fmax[p] = fm
            conf[p] = c
            delta[p] = dl
    return index, fmax, conf, delta


def _angular_distance_by_offset(n: int) -> np.ndarray:
    """d(phi_k, phi_a) as a function of (k - a) mod n: (n,) float32 radians in [0, pi/2]."""
    j = np.arange(n)
    return (np.minimum(j, n - j) * (np.pi / n)).astype(np.float32)


def _finish(shape, n, index, fmax, conf, delta, subbin) -> BankReduction:
    theta = index.astype(np.float32)
    if subbin:
        theta += delta
    theta = np.mod(theta * np.float32(np.pi / n), np.float32(np.pi)).astype(np.float32)
    theta[theta >= np.float32(np.pi)] = 0.0  # float32 rounding of values just below pi
    return BankReduction(theta.reshape(shape), index.reshape(shape), fmax.reshape(shape), conf.reshape(shape))


def reduce_bank(image, n_orientations: int = 180, sigma: float = 2.0, lam: float = 4.0, *,
                polarity: str = "abs", subbin: bool = True) -> BankReduction:
    """Argmax orientation and confidence of the |Gabor| bank, streamed over pixels.

    The per-pixel responses at the n bank angles are formed from the steerable basis in a
    small per-thread buffer and reduced at once, so memory is (2M+1, H, W) float32 (70 MB at
    720p), not (n, H, W). Equals ``reduce_stack(filter_bank(image, n, ...))``.

    Confidence (Chai et al. 2012, eq. 1, averaged over the bank so it does not grow with n)::

        w = sqrt( 1/n  sum_k  d(phi_k, phi~) * (F(phi_k) - F(phi~))^2 )

    with ``F = |K * I|`` (or the chosen polarity), ``phi~`` the argmax and ``d`` the undirected angle difference in
    radians (Paris et al. 2004 weight by ``d^2``; the ranking of pixels is nearly the same).
    It is large where the response is strong and sharply peaked in angle. Units: image
    intensity x sqrt(radians); normalise per image with
    :func:`dynhair.orient.normalize_confidence`.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) array.
    n_orientations : int, bank size n.
    sigma, lam : float, pixels.
    polarity : "abs" (default), "bright" or "dark", see :func:`filter_bank`.
    subbin : bool, refine the argmax with a parabola through its two neighbours (angle error
        well under a bin even for small n); False returns exactly ``index * pi / n``.

    Returns
    -------
    BankReduction
    """
    n = check_orientations(n_orientations)
    mode = _polarity_mode(polarity)
    img = as_gray_image(image)
    basis, resp = steerable_responses(img, sigma, lam)
    weights = np.ascontiguousarray(basis.weights(bank_angles(n)).T.astype(np.float32))  # (B, n)
    out = _reduce_steered(resp.reshape(len(resp), -1), weights, _angular_distance_by_offset(n), mode,
                          _PIXEL_BLOCK)
    return _finish(img.shape, n, *out, subbin)


def reduce_stack(stack, *, polarity: str = "abs", subbin: bool = True) -> BankReduction:
    """:func:`reduce_bank` on an already computed bank ``stack``.

    ``stack`` is (n, H, W) as from :func:`filter_bank` (``polarity`` is applied to it, so
    pass a signed stack for "bright"/"dark"; "abs" works on either). Returns BankReduction.
    """
    s = np.asarray(stack, np.float32)
    if s.ndim != 3:
        raise ValueError(f"stack must be (n_orientations, H, W), got shape {s.shape}")
    n = check_orientations(s.shape[0])
    out = _reduce_stack(s.reshape(n, -1), _angular_distance_by_offset(n), _polarity_mode(polarity),
                        _PIXEL_BLOCK)
    return _finish(s.shape[1:], n, *out, subbin)


@numba.njit(cache=True, parallel=True, fastmath=True)
def _steer_at(resp, theta, harmonics):
    """resp (2M+1, P), theta (P,) -> signed response at each pixel's own angle (P,)."""
    P = theta.shape[0]
    out = np.empty(P, np.float32)
    for p in numba.prange(P):
        c1 = math.cos(2.0 * theta[p])
        s1 = math.sin(2.0 * theta[p])
        c, s = c1, s1
        acc = resp[0, p] * 1.0
        for m in range(harmonics):
            acc += c * resp[2 * m + 1, p] + s * resp[2 * m + 2, p]
            c, s = c * c1 - s * s1, s * c1 + c * s1  # angle addition: (m+1) * 2 theta
        out[p] = acc
    return out


def response_at(image, theta_field, sigma: float = 2.0, lam: float = 4.0,
                n_orientations: int | None = None, *, polarity: str = "abs") -> np.ndarray:
    """Response of the Gabor kernel rotated to a given strand direction at each pixel.

    For §4.1's hybrid detector: the direction comes from block matching, the response from
    the kernel rotated *exactly* to it. Implemented by steering (see module doc): no angular
    quantisation; the steered kernel differs from the exactly rotated one by a relative L2
    error of ~5e-7 (sigma = 2, lam = 4).

    Parameters
    ----------
    image : (H, W) or (H, W, 3) array.
    theta_field : (H, W) (or broadcastable) strand directions, radians (any value; taken mod pi).
    sigma, lam : float, pixels.
    n_orientations : None (exact angles, default) or int n to first snap each angle to the
        nearest bank angle ``k pi / n`` (reproduces ``filter_bank(image, n)`` at that index).
    polarity : "abs" (default), "bright", "dark" or "signed", see :func:`filter_bank`.

    Returns
    -------
    (H, W) float32.
    """
    mode = _polarity_mode(polarity, allow_signed=True)
    img = as_gray_image(image)
    theta = as_angle_field(theta_field, img.shape)
    if n_orientations is not None:
        n = check_orientations(n_orientations)
        theta = (np.round(theta * (n / np.pi)) % n * (np.pi / n)).astype(np.float32)
    basis, resp = steerable_responses(img, sigma, lam)
    out = _steer_at(resp.reshape(len(resp), -1), theta.ravel(), basis.harmonics).reshape(img.shape)
    return _apply_polarity_np(out, mode)
