"""The hybrid motion-path direction detector of §4.1 (1D block matching + rotated Gabor).

On a motion-path slice ``I (T, W[, C])`` (time ``t`` down, position ``x`` across, see
:mod:`dynhair.motion.slices`) every pixel ``(x, t)`` gets

* a **direction** ``d = (dx, 1)``: the strand at ``x`` in frame ``t`` is at ``x + dx`` in
  frame ``t + 1``. ``dx`` comes from **1D block matching** (eq. 1), which is robust to
  temporal aliasing (a strand jumping several pixels per frame leaves a broken trajectory
  that fools a Gabor bank, Fig. 6b, but whose rows still match);
* a **confidence** in [0, 1]: the response of the eq.-2 Gabor kernel rotated *exactly* to
  ``d`` — which is robust to noise and peaks on trajectory ridges (used to re-centre the
  tracing) — normalised over the slice, then cleaned by one refinement pass.

Conventions. Angles are those of :mod:`dynhair.orient`: *line* directions in [0, pi) from +x
toward +y of the image being filtered. On a slice the columns are x and the rows t, so the
path direction ``(dx, 1)`` has angle ``phi = atan2(1, dx)`` (pi/2 for a still strand, smaller
when it moves right). The eq.-2 kernel's own ``theta`` is the normal of its stripes
(``theta = phi + pi/2``); :func:`dynhair.orient.strand_kernel` takes ``phi``, as we do.

Choices (the paper leaves them open):

* ``radius r = 3`` (a 7-px window): wide enough to hold a strand's 1–3 px profile with
  background on both sides (a window no wider than the strand matches any flat shift), and
  about the Gabor envelope's ±1.5 sigma, so both halves of the detector look at the same
  neighbourhood; narrow enough that neighbouring strands a few pixels away, which may move
  differently, do not dominate the match.
* ``max_shift = 10`` px per frame: fast hair at 120 fps (tips of a shaken head move
  ~1 m/s, ~8 mm per frame, ~8 px at the paper's ~1 px/mm) stays inside; wider searches add
  cost linearly and, on repetitive hair texture, more false matches.
* matching uses all colour channels (eq. 1's ``||.||^2``); sub-pixel by a parabola through
  the SSD at the best integer shift and its two neighbours; ties go to the smallest |shift|.
* ``temporal_support = 1``: the cost of a shift is eq. 1 averaged over the frame pairs
  ``t-1, t, t+1`` along the candidate trajectory (:mod:`dynhair.motion.blockmatch`): far
  fewer false minima on dense or noisy hair, still robust to aliasing; 0 is eq. 1 alone.
* the last row has no next frame: it takes the shift of the pair before it (constant
  velocity), so that it has a confidence and paths can reach the last frame.
* the Gabor response is ``|K_phi * I|`` on the grey slice (bright and dark strands alike, as
  :mod:`dynhair.orient`), computed per pixel at its own angle.
* normalisation over the slice: ``conf = clip(R / max(P90(R > 0), floor), 0, 1)``, with
  ``floor = min_contrast × (response to a 1-px line of contrast 1)``. The percentile makes a
  handful of very bright pixels harmless (silhouette strands against the backdrop,
  highlights); 90 rather than 99 keeps the hair *inside* the silhouette above sigma (about
  8 points more coverage on the clean synthetic capture, median error within 0.01 px). The floor keeps a slice
  with no hair (only noise) from being stretched to full confidence. The threshold sigma = 0.3
  applies to ``conf``.
* refinement (our reading of Chai et al. 2012's outlier removal, in one cheap pass):
  compare each pixel's ``dx`` with the confidence-weighted mean ``dx`` of its neighbours
  *on the same trajectory* — its flanks ``x ± 1``, its successor in frame ``t + 1`` and
  the pixels of frame ``t - 1`` whose direction lands on it; where the neighbours holding
  most of the confidence disagree by more than ``tol`` px per frame, the pixel is an
  outlier and its confidence is set to 0. Re-filtering the confidence map with a full bank (Chai's
  literal procedure, :func:`dynhair.orient.refine_orientation`) would re-introduce the
  aliasing errors block matching avoids and cost 19 more FFTs per slice.

Speed. Everything per pixel is a numba kernel: block matching costs ``(2 max_shift + 1)``
patch sums per pixel (plus the ``2K + 1``-pair aggregation), the Gabor response one
``11 × 11`` dot product per pixel (the eq.-2 kernel cut at 2.5 sigma: 10 % faster than
3 sigma, the same paths on our captures) with the kernel for that pixel's angle taken
from a table of ``n_angles = 720`` kernels (0.25° apart, built by
:func:`dynhair.orient.strand_kernel`; at most 0.125° from the exact angle, a relative kernel
change < 0.4 %). ``gabor_method="steerable"`` calls :func:`dynhair.orient.response_at`
instead (exact angles by steering, full-size kernels, 19 FFTs per slice, ~15× slower on
120 × 1280 slices). Measured on one core, per 120-frame, 1280-px slice (720p): block matching
(5 × 7 patch, K = 1) 5 ms, Gabor 5 ms, refinement 1.2 ms, the rest ~3 ms; the whole view
runs at about DIS's speed or faster (BENCHMARKS.md).

Examples
--------
>>> import numpy as np
>>> T, W = 12, 64
>>> x = np.arange(W)
>>> centres = 20.0 + 2.0 * np.arange(T)                 # a line moving 2 px per frame
>>> img = np.exp(-0.5 * ((x[None] - centres[:, None]) / 0.8) ** 2).astype(np.float32)
>>> dx, conf = slice_directions(img)
>>> round(float(dx[5, 30]), 1), bool(conf[5, 30] > 0.3)
(2.0, True)
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .blockmatch import block_match
from .response import _line_response, direction_response, path_angle
from .slices import slice_to_float

__all__ = ["block_match", "direction_response", "normalize_slice_confidence", "path_angle",
           "refine_directions", "slice_directions", "slice_ridges"]

_PERCENTILE_STRIDE = 7  # large maps: the percentile of every 7th pixel (a prime: no aliasing with rows)


# ----------------------------------------------------------------- normalisation
def normalize_slice_confidence(raw, percentile: float = 99.0, floor: float = 0.0,
                               clip: bool = True) -> np.ndarray:
    """``clip(raw / max(percentile of raw > 0, floor), 0, 1)``.

    Parameters
    ----------
    raw : (T, W) float >= 0, e.g. :func:`direction_response`.
    percentile : float in (0, 100], robust maximum of the positive responses (estimated
        from every 7th pixel of maps over 50k pixels).
    floor : float >= 0, smallest divisor (raw units): a slice whose responses are all weak
        (no hair, only noise) keeps low confidence instead of being stretched to 1.
    clip : bool, clip to [0, 1]; False keeps the ridge tops above 1 (the top
        ``100 - percentile`` % of pixels) for sub-pixel ridge finding.

    Returns
    -------
    (T, W) float32 in [0, 1] (>= 0 unclipped).
    """
    r = np.asarray(raw, np.float32)
    if not 0.0 < percentile <= 100.0:
        raise ValueError(f"percentile must be in (0, 100], got {percentile}")
    pos = r.ravel()[::_PERCENTILE_STRIDE] if r.size > 50_000 else r.ravel()  # a robust max needs no
    pos = pos[pos > 0]                                                          # more than ~20k samples
    scale = max(float(np.percentile(pos, percentile)) if pos.size else 0.0, float(floor))
    if scale <= 0.0:
        return np.zeros(r.shape, np.float32)
    out = r * np.float32(1.0 / scale)
    return np.clip(out, 0.0, 1.0, out=out) if clip else np.maximum(out, 0.0, out=out)


# ----------------------------------------------------------------- refinement
@numba.njit(cache=True, nogil=True)
def _refine(dx, conf, tol, min_conf, out):
    T, W = dx.shape
    agree = np.zeros((T, W), np.float32)
    total = np.zeros((T, W), np.float32)
    for t in range(T - 1):  # each pixel and its successors vote about each other
        for x in range(W):
            c = conf[t, x]
            if c <= min_conf:
                continue
            d = dx[t, x]
            xs = int(math.floor(x + d + 0.5))
            for xx in range(max(xs - 1, 0), min(xs + 2, W)):
                w = conf[t + 1, xx]
                if w <= min_conf:
                    continue
                m = np.float32(1.0) if abs(d - dx[t + 1, xx]) <= tol else np.float32(0.0)
                agree[t, x] += w * m
                total[t, x] += w
                agree[t + 1, xx] += c * m
                total[t + 1, xx] += c
    for t in range(T):
        for x in range(W):
            c = conf[t, x]
            out[t, x] = c
            if c <= min_conf:
                continue
            a = agree[t, x]
            s = total[t, x]
            for xx in (x - 1, x + 1):  # the strand's flanks, same frame
                if 0 <= xx < W:
                    w = conf[t, xx]
                    s += w
                    if abs(dx[t, x] - dx[t, xx]) <= tol:
                        a += w
            if s > 0.0 and a < 0.5 * s:
                out[t, x] = 0.0


def refine_directions(dx, confidence, tol: float = 1.0, min_confidence: float = 0.1) -> np.ndarray:
    """One outlier-removal pass: zero the confidence where ``dx`` disagrees with its neighbours.

    The neighbours of ``(x, t)`` are those on the same trajectory: its flanks ``(x ± 1, t)``,
    its successors ``(x + dx ± 1, t + 1)`` and its predecessors, the pixels of frame
    ``t - 1`` whose own direction lands within 1 px of ``x``. Each neighbour *agrees* when its
    ``dx`` is within ``tol`` of the pixel's; when the agreeing neighbours hold less than half
    of the neighbours' confidence, the pixel is an outlier and its confidence becomes 0. (A
    weighted vote rather than a mean, so that one outlier cannot take its neighbours with
    it.) A pixel with no confident neighbour is kept (it cannot make a path of length > 1).

    Parameters
    ----------
    dx : (T, W) float, pixels per frame.
    confidence : (T, W) float >= 0.
    tol : float, pixels per frame of disagreement allowed.
    min_confidence : float, pixels at or below it are left as they are (they are not traced;
        skipping them saves time).

    Returns
    -------
    (T, W) float32 confidence (a new array; ``dx`` is unchanged).
    """
    d = np.ascontiguousarray(dx, np.float32)
    c = np.ascontiguousarray(confidence, np.float32)
    if d.shape != c.shape or d.ndim != 2:
        raise ValueError(f"dx and confidence must both be (T, W); got {d.shape} and {c.shape}")
    out = np.empty_like(c)
    _refine(d, c, np.float32(tol), np.float32(min_confidence), out)
    return out


# ----------------------------------------------------------------- the detector
def slice_directions(slice_image, radius: int = 3, max_shift: int = 10, sigma: float = 2.0,
                     lam: float = 4.0, *, color: bool = True, polarity: str = "abs",
                     percentile: float = 90.0, min_contrast: float = 0.1, refine: bool = True,
                     refine_tol: float = 1.0, gabor_method: str = "table", temporal_support: int = 1,
                     dx=None):
    """Hybrid direction detector of §4.1 on one motion-path slice.

    Parameters
    ----------
    slice_image : (T, W) grey or (T, W, C) colour slice, any numeric dtype (integers scaled to
        [0, 1]; floats taken as they are, expected in [0, 1]). Rows are frames.
    radius : int, block-matching half-window r, pixels (default 3, see module notes).
    max_shift : int, largest motion searched, pixels per frame (default 10).
    sigma, lam : float, Gabor sigma_u = sigma_v and wavelength, pixels (paper: 2, 4).
    color : bool, block-match on all channels (eq. 1) rather than on luma.
    polarity : "abs", "bright" or "dark", see :func:`direction_response`.
    percentile, min_contrast : normalisation, see :func:`normalize_slice_confidence`;
        ``floor = min_contrast × response to a 1-px line of contrast 1`` (intensities in [0, 1]).
    refine : bool, apply :func:`refine_directions` once.
    refine_tol : float, its tolerance, pixels per frame.
    gabor_method : "table" or "steerable", see :func:`direction_response`.
    temporal_support : int, frame pairs either side sharing the block-matching cost
        (:func:`dynhair.motion.blockmatch.block_match`; 0 = eq. 1 on one pair).
    dx : None or (T, W) float, shifts already matched (e.g. with a 2D patch by
        :func:`dynhair.motion.blockmatch.block_match_band`); then ``radius``, ``max_shift``,
        ``color`` and ``temporal_support`` are unused.

    Returns
    -------
    dx : (T, W) float32, shift to the next row (frame), pixels; the last row continues the
        motion from the previous frame.
    confidence : (T, W) float32 in [0, 1]; paths are traced where it exceeds sigma = 0.3.
    """
    dx, ridge = slice_ridges(slice_image, radius, max_shift, sigma, lam, color=color, polarity=polarity,
                             percentile=percentile, min_contrast=min_contrast, refine=refine,
                             refine_tol=refine_tol, gabor_method=gabor_method,
                             temporal_support=temporal_support, dx=dx)
    conf = np.abs(ridge)
    return dx, np.minimum(conf, np.float32(1.0), out=conf)


def slice_ridges(slice_image, radius: int = 3, max_shift: int = 10, sigma: float = 2.0,
                 lam: float = 4.0, **options):
    """:func:`slice_directions` with a *signed*, unclipped confidence: the input of tracing.

    ``|ridge|`` is the confidence before clipping at 1: above 1 (the top 10 % of the slice's
    responses) the values keep their shape, so the tracing finds the sub-pixel centre of the
    brightest trajectories too. The sign is that of the Gabor response ``K * I`` (with
    ``polarity="abs"``; positive otherwise): a thin line's side lobes have the opposite sign
    of the line, which is how :func:`dynhair.motion.tracing.trace_slice` tells them apart.
    Same parameters and ``dx`` as :func:`slice_directions`; returns ``dx (T, W), ridge (T, W)``
    float32, ``min(|ridge|, 1)`` being the confidence.
    """
    return _directions(slice_image, radius, max_shift, sigma, lam, **options)


def _directions(slice_image, radius, max_shift, sigma, lam, *, color=True, polarity="abs",
                percentile=90.0, min_contrast=0.1, refine=True, refine_tol=1.0, gabor_method="table",
                temporal_support=1, dx=None):
    img = slice_to_float(slice_image, color=color and dx is None)  # with dx: only the luma is used
    grey = img[:, :, 0] if img.shape[2] == 1 else img @ np.array([0.299, 0.587, 0.114], np.float32)
    if dx is None:
        dx, _ = block_match(img if color else grey, radius, max_shift, color=True,
                            temporal_support=temporal_support)
    elif np.shape(dx) != grey.shape:
        raise ValueError(f"dx must be (T, W) = {grey.shape} like the slice, got {np.shape(dx)}")
    if polarity == "abs":
        signed = direction_response(grey, dx, sigma, lam, polarity="signed", method=gabor_method)
        raw = np.abs(signed)
    else:
        signed = None
        raw = direction_response(grey, dx, sigma, lam, polarity=polarity, method=gabor_method)
    floor = float(min_contrast) * _line_response(float(sigma), float(lam))
    conf = normalize_slice_confidence(raw, percentile, floor, clip=False)
    if refine:
        conf = refine_directions(dx, conf, refine_tol)
    if signed is not None:
        conf = np.where(signed < 0, -conf, conf)
    return dx, conf
