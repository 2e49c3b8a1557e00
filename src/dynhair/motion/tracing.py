"""Tracing motion paths on a slice's direction and confidence fields (§4.1).

Sweep the frames ``t = 0, 1, ...`` (slice rows); in each row visit the pixels left to right.
From every *untraced* pixel with confidence ``> sigma`` (0.3) start a path:

1. **snap the start** to the confidence maximum along the row within
   ``±ceil(start_snap · sqrt(1 + dx²))`` px (``start_snap = 2``: a strand's response is
   2–3 px wide across the path, ``sqrt(1 + dx²)`` times that along the row); if that ridge
   pixel is already traced, the start was a flank of an existing path and nothing is started;
2. **step** to the next frame along the direction, ``x' = x + dx(t, round(x))``;
3. **re-centre** (Chai et al. 2012): move ``x'`` to the confidence maximum within
   ``±recenter`` px in row ``t + 1``, refined to sub-pixel by a parabola through the
   confidence — the ridge of the rotated-Gabor response is the trajectory's centre line, so
   this removes the drift a pure integration of ``dx`` would accumulate;
4. **stop** when the confidence there is ``<= sigma``, the pixel is already traced (the path
   ran into another one), or ``x'`` leaves the slice, or the pixel is a **side lobe**.

Side lobes. With ``|K * I|`` confidence a thin line also has weaker (~0.6×) ridges of the
*opposite sign* half a Gabor wavelength to either side, perpendicular to the path, i.e.
``(lam / 2 + blur) · sqrt(1 + dx²)`` px along the row (6 px for a line moving 3 px per
frame). When ``confidence`` is *signed* (the sign of ``K * I``, as
:func:`dynhair.motion.detector.slice_ridges` returns it), a pixel with a stronger ridge of the
other sign within ``±ceil(lobe · sqrt(1 + dx²))`` px is not started from and ends a path, so
lobes are not traced as parallel copies of their line. ``lobe = 1.5`` (default) rejects
the lobes of isolated lines; ``lobe = 3 = lam / 2 + 1`` rejects every lobe but also the dark
gaps between dense bright strands, which are real trajectories too (they move with the
hair): on our captures 3 → 1.5 raised coverage from about 27 to 31 % (clean synthetic)
and 32 to 39 % (Blender), with the Δ = 1 error still below DIS's.

A path is one sample per frame, consecutive frames, positions sub-pixel. Paths with a single
sample (no step) are discarded.

Fusion with the block matching (:func:`fuse_displacements`, ``fuse = 10`` by default): the
positions are re-solved per path so that frame-to-frame steps follow the block-matching
shift where it agrees with the ridges.

Temporal smoothing (:func:`smooth_paths`, off by default since the fusion does better). Each sample's ridge
position carries its own sub-pixel error (noise, the kernel-table angle, the parabola), and
the displacement between frames doubles it. One pass of ``[1, 2, 1] / 4`` along the path
keeps straight (constant-velocity) stretches and the end samples exactly and divides the
noise of a one-frame displacement by ~3; it shifts a sample by a quarter of the path's
second difference (its acceleration, px / frame²).

Examples
--------
>>> import numpy as np
>>> T, W = 8, 40
>>> conf = np.zeros((T, W), np.float32)
>>> conf[np.arange(T), 10 + np.arange(T)] = 1.0          # a ridge moving 1 px per frame
>>> dx = np.ones((T, W), np.float32)
>>> start, t, x, c = trace_slice(dx, conf)
>>> len(start) - 1, t.tolist() == list(range(T)), x.tolist() == [10.0 + i for i in range(T)]
(1, True, True)
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["fuse_displacements", "smooth_paths", "trace_slice"]


@numba.njit(cache=True, nogil=True, inline="always")
def _ridge(row, xi, radius, W):
    """Index of the maximum of ``row`` within ``xi ± radius`` (first on ties, nearest first)."""
    best = xi
    bv = row[xi]
    for k in range(1, radius + 1):
        for xx in (xi - k, xi + k):
            if 0 <= xx < W and row[xx] > bv:
                bv = row[xx]
                best = xx
    return best


@numba.njit(cache=True, nogil=True, inline="always")
def _is_lobe(mag, sgn, xi, radius, W):
    """A stronger ridge of the opposite sign within ``xi ± radius``: ``xi`` is its side lobe."""
    for xx in range(max(xi - radius, 0), min(xi + radius + 1, W)):
        if sgn[xx] != sgn[xi] and mag[xx] > mag[xi]:
            return True
    return False


@numba.njit(cache=True, nogil=True, inline="always")
def _subpixel(row, xi, W):
    """Parabola vertex through ``row[xi-1..xi+1]``, as ``xi + offset`` with |offset| <= 0.5."""
    if xi <= 0 or xi >= W - 1:
        return float(xi)
    cm = row[xi - 1]
    c0 = row[xi]
    cp = row[xi + 1]
    den = cm - 2.0 * c0 + cp
    if den >= 0.0:  # not a strict maximum (flat top): keep the pixel centre
        return float(xi)
    off = 0.5 * (cm - cp) / den
    return xi + min(max(off, -0.5), 0.5)


@numba.njit(cache=True, nogil=True)
def _trace(dx, mag, sgn, sigma, recenter, start_snap, lobe, min_length):
    T, W = mag.shape
    cap = T * W
    out_t = np.empty(cap, np.int32)
    out_x = np.empty(cap, np.float32)
    out_c = np.empty(cap, np.float32)
    starts = np.empty(cap // 2 + 2, np.int64)
    traced = np.zeros((T, W), np.uint8)
    n = 0
    npaths = 0
    starts[0] = 0
    for t0 in range(T - 1):
        for x0 in range(W):
            if traced[t0, x0] or mag[t0, x0] <= sigma:
                continue
            traced[t0, x0] = 1
            d0 = dx[t0, x0]  # the ridge is ~sqrt(1 + dx²) times wider along the row than across
            xs = _ridge(mag[t0], x0, int(math.ceil(start_snap * math.sqrt(1.0 + d0 * d0))), W)
            if xs != x0 and traced[t0, xs]:
                continue
            d0 = dx[t0, xs]
            if _is_lobe(mag[t0], sgn[t0], xs, int(math.ceil(lobe * math.sqrt(1.0 + d0 * d0))), W):
                continue
            traced[t0, xs] = 1
            begin = n
            out_t[n] = t0
            out_x[n] = _subpixel(mag[t0], xs, W)
            out_c[n] = min(mag[t0, xs], 1.0)
            n += 1
            t = t0
            xi = xs
            x = float(out_x[n - 1])
            while t + 1 < T:
                xp = x + dx[t, xi]
                if not (xp > -0.5 and xp < W - 0.5):
                    break
                xn = _ridge(mag[t + 1], int(math.floor(xp + 0.5)), recenter, W)
                if mag[t + 1, xn] <= sigma or traced[t + 1, xn]:
                    break
                dn = dx[t + 1, xn]
                if _is_lobe(mag[t + 1], sgn[t + 1], xn, int(math.ceil(lobe * math.sqrt(1.0 + dn * dn))), W):
                    break
                t += 1
                xi = xn
                traced[t, xi] = 1
                x = _subpixel(mag[t], xi, W)
                out_t[n] = t
                out_x[n] = x
                out_c[n] = min(mag[t, xi], 1.0)
                n += 1
            if n - begin < min_length:
                n = begin  # too short: drop it (its pixels stay traced)
            else:
                npaths += 1
                starts[npaths] = n
    return starts[:npaths + 1].copy(), out_t[:n].copy(), out_x[:n].copy(), out_c[:n].copy()


@numba.njit(cache=True, nogil=True)
def _smooth(offsets, x, passes, out):
    buf = np.empty(x.shape[0], np.float32)
    for i in range(x.shape[0]):
        out[i] = x[i]
    for _ in range(passes):
        for i in range(x.shape[0]):
            buf[i] = out[i]
        for p in range(offsets.shape[0] - 1):
            for j in range(offsets[p] + 1, offsets[p + 1] - 1):
                out[j] = 0.25 * buf[j - 1] + 0.5 * buf[j] + 0.25 * buf[j + 1]


def smooth_paths(offsets, x, passes: int = 1) -> np.ndarray:
    """``passes`` passes of ``[1, 2, 1] / 4`` along each path (end samples kept).

    Parameters
    ----------
    offsets : (N + 1,) int, path ``i`` is samples ``offsets[i]:offsets[i + 1]``.
    x : (M,) float, positions along the slice, pixels.
    passes : int >= 0.

    Returns
    -------
    (M,) float32, a new array.

    Examples
    --------
    >>> smooth_paths(np.array([0, 4]), np.array([0.0, 1.4, 1.8, 3.0])).tolist()
    [0.0, 1.149999976158142, 2.0, 3.0]
    """
    o = np.ascontiguousarray(offsets, np.int64)
    v = np.ascontiguousarray(x, np.float32)
    if o.ndim != 1 or len(o) < 1 or o[-1] != len(v) or passes < 0:
        raise ValueError(f"need offsets (N + 1,) ending at len(x) = {len(v)} and passes >= 0")
    out = np.empty_like(v)
    _smooth(o, v, int(passes), out)
    return out


@numba.njit(cache=True, nogil=True)
def _fuse(offsets, t, x, dx, weight, out):
    W = dx.shape[1]
    n = x.shape[0]
    d = np.empty(n, np.float64)
    for i in range(n):  # the block-matching shift at each sample, linear along the slice
        xi = min(max(x[i], 0.0), W - 1.0)
        x0 = min(int(xi), W - 2) if W > 1 else 0
        f = xi - x0
        row = dx[t[i]]
        d[i] = row[x0] if W == 1 else (1.0 - f) * row[x0] + f * row[x0 + 1]
    cp = np.empty(n, np.float64)
    dp = np.empty(n, np.float64)
    for p in range(offsets.shape[0] - 1):
        a, b = offsets[p], offsets[p + 1]
        for k in range(a, b):  # Thomas algorithm on (I + w D^T D) x = r + w D^T d
            first = k == a
            last = k == b - 1
            diag = 1.0 + weight * ((0.0 if first else 1.0) + (0.0 if last else 1.0))
            rhs = x[k] + weight * ((0.0 if first else d[k - 1]) - (0.0 if last else d[k]))
            off = 0.0 if last else -weight
            if not first:
                denom = diag + weight * cp[k - 1]  # lower coefficient is -weight
                cp[k] = off / denom
                dp[k] = (rhs + weight * dp[k - 1]) / denom
            else:
                cp[k] = off / diag
                dp[k] = rhs / diag
        out[b - 1] = dp[b - 1]
        for k in range(b - 2, a - 1, -1):
            out[k] = dp[k] - cp[k] * out[k + 1]


def fuse_displacements(offsets, t, x, dx, weight: float = 10.0) -> np.ndarray:
    """Path positions that agree with both the ridge and the block-matching motion.

    Tracing measures two things per sample: the trajectory's *position* (the sub-pixel
    ridge of the Gabor response, ``r_k``) and its *motion* to the next frame (the
    block-matching shift ``d_k = dx(t_k, r_k)``, interpolated along the slice). Each has its own
    error: the ridge from the kernel-table angle, the parabola and noise in one row; the
    shift from texture ambiguity. Per path, the positions minimise

        ``sum_k (x_k - r_k)^2 + weight · sum_k (x_{k+1} - x_k - d_k)^2``

    (a tridiagonal system, solved exactly per path), so the path's frame-to-frame
    displacement follows the block matching where it is consistent with the ridges. On
    the Blender capture this took the Δ = 1 error from 0.19 px (one ``[1, 2, 1]`` smoothing
    pass instead) to 0.14 px (median point-to-curve), the same coverage.

    Parameters
    ----------
    offsets : (N + 1,) int, path ``i`` is samples ``offsets[i]:offsets[i + 1]``.
    t : (M,) int, slice row (frame) of each sample.
    x : (M,) float, ridge positions along the slice, pixels.
    dx : (T, W) float, block-matching shift to the next frame, pixels.
    weight : float >= 0, trust in the shifts relative to the ridges (0: ``x`` unchanged).

    Returns
    -------
    (M,) float32, a new array.

    Examples
    --------
    >>> dx = np.full((3, 8), 1.0, np.float32)
    >>> ridge = np.array([2.0, 3.3, 4.0])                 # the middle ridge is 0.3 px off
    >>> [round(float(v), 2) for v in fuse_displacements(np.array([0, 3]), np.array([0, 1, 2]), ridge, dx, 1e6)]
    [2.1, 3.1, 4.1]
    """
    o = np.ascontiguousarray(offsets, np.int64)
    tt = np.ascontiguousarray(t, np.int64)
    v = np.ascontiguousarray(x, np.float64)
    d = np.ascontiguousarray(dx, np.float32)
    if o.ndim != 1 or len(o) < 1 or o[-1] != len(v) or len(tt) != len(v) or d.ndim != 2 or weight < 0:
        raise ValueError(f"need offsets (N + 1,) ending at len(x) = {len(v)}, t like x, dx (T, W) "
                         f"and weight >= 0; got {o.shape}, {tt.shape}, {d.shape}, {weight}")
    if len(v) and (tt.min() < 0 or tt.max() >= d.shape[0]):
        raise ValueError(f"sample frames must lie in [0, {d.shape[0]}) (rows of dx)")
    out = np.empty(len(v), np.float64)
    if len(v):
        _fuse(o, tt, v, d, float(weight), out)
    return out.astype(np.float32)


def trace_slice(dx, confidence, sigma: float = 0.3, *, recenter: int = 1, start_snap: float = 2.0,
                lobe: float = 1.5, min_length: int = 2, smooth: int = 0, fuse: float = 10.0):
    """Trace the motion paths of one slice.

    Parameters
    ----------
    dx : (T, W) float, shift to the next frame, pixels (from
        :func:`dynhair.motion.detector.slice_directions`).
    confidence : (T, W) float: the confidence (>= 0), or better the signed ridge map of
        :func:`dynhair.motion.detector.slice_ridges` (``|ridge|`` is the confidence, unclipped
        so the tops of the brightest ridges keep their shape for the sub-pixel fit; the sign
        tells side lobes from lines).
    sigma : float, confidence threshold (paper: 0.3).
    recenter : int, pixels searched either side of each predicted position for the
        confidence ridge (Chai et al. 2012 re-centring).
    start_snap : float, pixels *across the path* searched either side of a start pixel for
        its ridge (along the row: ``ceil(start_snap · sqrt(1 + dx²))``).
    lobe : float, pixels perpendicular to the path searched for a stronger opposite-sign
        ridge (side-lobe test); 0 disables it.
    min_length : int >= 2, fewest samples a kept path has (2: at least one step).
    smooth : int >= 0, passes of :func:`smooth_paths` over the positions (0: none).
    fuse : float >= 0, weight of the block-matching shifts against the ridge positions
        (:func:`fuse_displacements`, applied before smoothing; 0: raw ridge positions).

    Returns
    -------
    offsets : (N + 1,) int64, path ``i`` is samples ``offsets[i]:offsets[i + 1]``.
    t : (M,) int32, frame (slice row) of each sample; consecutive within a path.
    x : (M,) float32, sub-pixel position along the slice, pixels.
    confidence : (M,) float32, ``min(|confidence|, 1)`` at each sample's pixel.
    """
    d = np.ascontiguousarray(dx, np.float32)
    c = np.ascontiguousarray(confidence, np.float32)
    if d.ndim != 2 or d.shape != c.shape:
        raise ValueError(f"dx and confidence must both be (T, W); got {np.shape(dx)} and {np.shape(confidence)}")
    if not np.all(np.isfinite(d)):
        raise ValueError("dx contains NaN or inf")
    if recenter < 0 or start_snap < 0 or lobe < 0 or min_length < 2 or smooth < 0 or fuse < 0:
        raise ValueError(f"need recenter >= 0, start_snap >= 0, lobe >= 0, min_length >= 2, smooth >= 0, "
                         f"fuse >= 0; got {recenter}, {start_snap}, {lobe}, {min_length}, {smooth}, {fuse}")
    if d.size == 0:
        return np.zeros(1, np.int64), np.zeros(0, np.int32), np.zeros(0, np.float32), np.zeros(0, np.float32)
    mag = np.abs(c)
    sgn = (c < 0).astype(np.int8)
    offsets, t, x, conf = _trace(d, mag, sgn, np.float32(sigma), int(recenter), float(start_snap), float(lobe),
                                 int(min_length))
    if fuse:
        x = fuse_displacements(offsets, t, x, d, fuse)
    if smooth:
        x = smooth_paths(offsets, x, smooth)
    return offsets, t, x, conf
