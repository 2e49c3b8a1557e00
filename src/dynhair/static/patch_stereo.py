"""Photometric PatchMatch stereo of slanted square patches on hair (the §3 depth ladder's rung c).

Where :mod:`dynhair.static.mvs` scores a thin line patch along the strand (which hardly changes
intensity along its length, docs/hair_points.md), this stereo scores a *square* window of the
reference image, ``(2 window_radius + 1)²`` pixels sampled ``window_step`` apart, by weighted
normalised cross-correlation (NCC) against every neighbour view that sees the point. The 2D
orientation is used only to slant the window: the hypothesis is the same ``(depth, tilt)`` as
the line stereo's, with the 3D line ``D = cos(tilt) e1 + sin(tilt) e2`` in the pixel's line
plane (``e2`` the unit ray, ``e1`` the 2D orientation lifted to the plane orthogonal to it), and
the window lies on the 3D plane spanned by ``D`` and the line plane's normal ``e3 = e1 × e2``
(across the strand, facing the camera): normal ``n = sin(tilt) e1 - cos(tilt) e2``. Each window
pixel's ray meets that plane; the point is projected into the neighbour view, the band-passed
grey value there sampled bilinearly.

* **band-pass**: grey images filtered by a difference of Gaussians
  (``bandpass_sigmas_px``), so shading and exposure differences do not count;
* **bilateral weights** (Yoon & Kweon 2006, COLMAP's PatchMatch): a window pixel weighs
  ``exp(-r² / 2 sigma_spatial² - Δg² / 2 sigma_color²)``, ``r`` its distance to the centre in
  pixels, ``Δg`` its band-passed grey difference to the centre, so a window straddling two
  strands at different depths is dominated by the centre's strand;
* **views**: the cost is the mean of ``(1 - NCC) / 2`` over the ``best_k`` best of the
  ``neighbors`` views (nearest baseline first, :func:`dynhair.static.mvs.select_neighbors`) in
  which the point projects inside the image and the (dilated) hair mask and is not behind the
  head (``best_k = 0``: all of them); none: cost 1.

The search is PatchMatch (Bleyer et al. 2011) over the visual hull's depth interval of each ray
(:func:`dynhair.static.mvs.hull_depth_range`): random initialisation, sequential sweeps that
propagate a causal neighbour's plane (its depth where ``p``'s ray meets it, its line projected
into ``p``'s line plane), random refinement with halving ranges.

References
----------
Bleyer, Rhemann, Rother, *PatchMatch Stereo*, BMVC 2011; Schönberger, Zheng, Pollefeys, Frahm,
*Pixelwise view selection for unstructured multi-view stereo*, ECCV 2016 (bilateral NCC);
Xu et al. 2014 §3 (who took the positions from PMVS, a photometric patch stereo).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from scipy import ndimage

from .mvs import (
    NEAR,
    DepthMap,
    ViewStack,
    _bilinear,
    _project,
    _ray_frames,
    hull_depth_range,
    select_neighbors,
)
from .patchmatch import patchmatch

__all__ = ["PatchStereoParams", "bandpass", "patch_cost", "patch_depth_map", "sgm_depth_map"]


@dataclass(frozen=True)
class PatchStereoParams:
    """Parameters of the slanted-patch photometric stereo.

    Attributes
    ----------
    window_radius : the window spans ``2 window_radius + 1`` pixels each way (4: 9×9 px).
    window_step : pixels between window samples (2: 5×5 samples over 9×9 px).
    sigma_spatial_px : spatial scale of the bilateral weights, pixels (4).
    sigma_color : band-passed grey difference scale of the bilateral weights (0.05).
    bandpass_sigmas_px : (inner, outer) Gaussian sigmas of the difference-of-Gaussians
        prefilter, pixels ((0.7, 3.0)); (0, 0) uses the grey images as they are.
    neighbors : at most this many neighbour views, nearest baseline first (6).
    best_k : the cost is the mean over the ``best_k`` lowest view costs among the views that
        see the point (fewer if fewer see it; 0: all of them) (2: views where the point is
        hidden behind other hair drop out).
    min_angle_deg, max_angle_deg : baseline angles a neighbour may have, degrees (4, 80).
    max_tilt_deg : largest |tilt| searched, degrees (70).
    iterations : PatchMatch sweeps (3; even forward, odd backward). On blender_rig frame 0
        (four reference views, the run's masks) 2 sweeps put the same share of the maps
        within 3 mm of the GT hair as 3 (0.776) and fuse to the same P / R (0.920 / 0.577
        against 0.919 / 0.578) in 0.7 of the time, but the small synthetic capture of
        tests/static/test_mvs_stage.py loses precision with them (0.693 against its 0.7 bar).
    refine_steps : random perturbations per pixel and sweep (3).
    min_confidence : orientation confidence a reference pixel needs (0.1).
    hull_samples, hull_radius_m, hull_head_occludes : the visual hull's carving
        (:func:`dynhair.static.mvs.hull_depth_range`; 48, 0.45 m, True).
    head_margin_m : hypotheses stay this far in front of the head, metres (0.001).
    seed : random seed.
    """

    window_radius: int = 4
    window_step: int = 2
    sigma_spatial_px: float = 4.0
    sigma_color: float = 0.05
    bandpass_sigmas_px: tuple = (0.7, 3.0)
    neighbors: int = 6
    best_k: int = 2
    min_angle_deg: float = 4.0
    max_angle_deg: float = 80.0
    max_tilt_deg: float = 70.0
    iterations: int = 3
    refine_steps: int = 3
    min_confidence: float = 0.1
    hull_samples: int = 48
    hull_radius_m: float = 0.45
    hull_head_occludes: bool = True
    head_margin_m: float = 0.001
    seed: int = 0

    def __post_init__(self):
        problems = []
        if self.window_radius < 1 or self.window_step < 1:
            problems.append("need window_radius >= 1 and window_step >= 1 (pixels)")
        if self.sigma_spatial_px <= 0 or self.sigma_color <= 0:
            problems.append("need sigma_spatial_px > 0 and sigma_color > 0")
        if len(self.bandpass_sigmas_px) != 2 or min(self.bandpass_sigmas_px) < 0:
            problems.append("bandpass_sigmas_px: two sigmas >= 0 (inner, outer), pixels")
        if self.neighbors < 1 or not 0 < self.max_tilt_deg < 90:
            problems.append("need neighbors >= 1 and 0 < max_tilt_deg < 90")
        if self.iterations < 0 or self.refine_steps < 0 or self.hull_samples < 2:
            problems.append("need iterations >= 0, refine_steps >= 0, hull_samples >= 2")
        if problems:
            raise ValueError("invalid PatchStereoParams: " + "; ".join(problems))


def bandpass(gray: np.ndarray, sigmas_px=(0.7, 3.0)) -> np.ndarray:
    """Difference-of-Gaussians band-pass of grey images.

    Parameters
    ----------
    gray : (..., H, W) float grey values (a stack filters each image).
    sigmas_px : (inner, outer) Gaussian sigmas, pixels; (0, 0) returns ``gray`` as float32.

    Returns
    -------
    (..., H, W) float32, ``G(inner) * gray - G(outer) * gray``.
    """
    g = np.asarray(gray, np.float32)
    inner, outer = float(sigmas_px[0]), float(sigmas_px[1])
    if inner == 0 and outer == 0:
        return g.copy()
    sig = lambda s: (0,) * (g.ndim - 2) + (s, s)  # noqa: E731
    return (ndimage.gaussian_filter(g, sig(inner)) - ndimage.gaussian_filter(g, sig(outer))
            ).astype(np.float32)


# --------------------------------------------------------------------------- numba core
@numba.njit(cache=True)
def _reference_windows(xs, ys, img, ref, radius, step, sig_s, sig_c, w, h):
    """Per pixel: bilateral weights ``ws`` (P, S), ``wr = ws (r - mean_r)`` (P, S), the weight
    sum (P,) and the weighted variance (P,) of the band-passed reference window."""
    P = xs.shape[0]
    r1 = radius // step
    S = (2 * r1 + 1) ** 2
    ws = np.zeros((P, S))
    wr = np.zeros((P, S))
    wsum = np.zeros(P)
    var = np.zeros(P)
    vals = np.empty(S)
    for p in range(P):
        c = img[ref, ys[p], xs[p]]
        k = 0
        tot = 0.0
        mean = 0.0
        for b in range(-r1, r1 + 1):
            for a in range(-r1, r1 + 1):
                x = min(max(xs[p] + a * step, 0), w - 1)
                y = min(max(ys[p] + b * step, 0), h - 1)
                g = img[ref, y, x]
                r2 = float((a * step) ** 2 + (b * step) ** 2)
                wt = math.exp(-r2 / (2.0 * sig_s * sig_s) - (g - c) ** 2 / (2.0 * sig_c * sig_c))
                vals[k] = g
                ws[p, k] = wt
                tot += wt
                mean += wt * g
                k += 1
        mean /= tot
        v = 0.0
        for s in range(S):
            d = vals[s] - mean
            wr[p, s] = ws[p, s] * d
            v += ws[p, s] * d * d
        wsum[p] = tot
        var[p] = v / tot
    return ws, wr, wsum, var


@numba.njit(cache=True)
def _patch_cost(p, z, tilt, xn, e1, e2, ws, wr, wsum, var, radius, step, fx, fy, ref, nb, R, t,
                K, dist, size, img, mask, head_z, margin, best_k, buf):
    """Mean (1 - NCC) / 2 over the ``best_k`` best neighbour views that see the point (all
    when 0; 1 if none); ``buf`` is scratch of one float per neighbour."""
    ct, st = math.cos(tilt), math.sin(tilt)
    nx = st * e1[p, 0] - ct * e2[p, 0]
    ny = st * e1[p, 1] - ct * e2[p, 1]
    nz = st * e1[p, 2] - ct * e2[p, 2]
    X0, Y0, Z0 = xn[p, 0] * z, xn[p, 1] * z, z
    num = nx * X0 + ny * Y0 + nz * Z0
    Rr = R[ref]
    tr = t[ref]
    r1 = radius // step
    total = 0.0
    views = 0
    for k in range(nb.shape[0]):
        j = nb[k]
        wj, hj = size[j, 0], size[j, 1]
        Rj, tj, Kj, dj = R[j], t[j], K[j], dist[j]
        # the centre: in the image, in the mask, not behind the head
        qx, qy, qz = X0 - tr[0], Y0 - tr[1], Z0 - tr[2]
        wx = Rr[0, 0] * qx + Rr[1, 0] * qy + Rr[2, 0] * qz
        wy = Rr[0, 1] * qx + Rr[1, 1] * qy + Rr[2, 1] * qz
        wz = Rr[0, 2] * qx + Rr[1, 2] * qy + Rr[2, 2] * qz
        u, v, zc = _project(wx, wy, wz, Rj, tj, Kj, dj)
        iu = int(math.floor(u + 0.5))
        iv = int(math.floor(v + 0.5))
        if zc < NEAR or iu < 0 or iv < 0 or iu >= wj or iv >= hj or mask[j, iv, iu] == 0:
            continue
        if head_z[j, iv, iu] < zc - margin:
            continue
        s = 0
        sn = 0.0
        snn = 0.0
        cov = 0.0
        bad = False
        # no distortion in view j: the window maps by the relative pose (reference camera
        # to camera j) and j's pinhole, one product per sample instead of two
        pinhole = dj[0] == 0.0 and dj[1] == 0.0 and dj[2] == 0.0 and dj[3] == 0.0 and dj[4] == 0.0
        l00 = Rj[0, 0] * Rr[0, 0] + Rj[0, 1] * Rr[0, 1] + Rj[0, 2] * Rr[0, 2]
        l01 = Rj[0, 0] * Rr[1, 0] + Rj[0, 1] * Rr[1, 1] + Rj[0, 2] * Rr[1, 2]
        l02 = Rj[0, 0] * Rr[2, 0] + Rj[0, 1] * Rr[2, 1] + Rj[0, 2] * Rr[2, 2]
        l10 = Rj[1, 0] * Rr[0, 0] + Rj[1, 1] * Rr[0, 1] + Rj[1, 2] * Rr[0, 2]
        l11 = Rj[1, 0] * Rr[1, 0] + Rj[1, 1] * Rr[1, 1] + Rj[1, 2] * Rr[1, 2]
        l12 = Rj[1, 0] * Rr[2, 0] + Rj[1, 1] * Rr[2, 1] + Rj[1, 2] * Rr[2, 2]
        l20 = Rj[2, 0] * Rr[0, 0] + Rj[2, 1] * Rr[0, 1] + Rj[2, 2] * Rr[0, 2]
        l21 = Rj[2, 0] * Rr[1, 0] + Rj[2, 1] * Rr[1, 1] + Rj[2, 2] * Rr[1, 2]
        l22 = Rj[2, 0] * Rr[2, 0] + Rj[2, 1] * Rr[2, 1] + Rj[2, 2] * Rr[2, 2]
        m0 = tj[0] - (l00 * tr[0] + l01 * tr[1] + l02 * tr[2])
        m1 = tj[1] - (l10 * tr[0] + l11 * tr[1] + l12 * tr[2])
        m2 = tj[2] - (l20 * tr[0] + l21 * tr[1] + l22 * tr[2])
        fxj, fyj, sk, cxj, cyj = Kj[0, 0], Kj[1, 1], Kj[0, 1], Kj[0, 2], Kj[1, 2]
        for b in range(-r1, r1 + 1):
            ry = xn[p, 1] + b * step / fy
            for a in range(-r1, r1 + 1):
                rx = xn[p, 0] + a * step / fx
                den = nx * rx + ny * ry + nz
                if abs(den) < 1e-9 or num / den <= 0.0:
                    bad = True
                    break
                lam = num / den
                if pinhole:
                    zc = lam * (l20 * rx + l21 * ry + l22) + m2
                    if zc < NEAR:
                        bad = True
                        break
                    cx = (lam * (l00 * rx + l01 * ry + l02) + m0) / zc
                    cy = (lam * (l10 * rx + l11 * ry + l12) + m1) / zc
                    u = fxj * cx + sk * cy + cxj
                    v = fyj * cy + cyj
                else:
                    qx, qy, qz = lam * rx - tr[0], lam * ry - tr[1], lam - tr[2]
                    wx = Rr[0, 0] * qx + Rr[1, 0] * qy + Rr[2, 0] * qz
                    wy = Rr[0, 1] * qx + Rr[1, 1] * qy + Rr[2, 1] * qz
                    wz = Rr[0, 2] * qx + Rr[1, 2] * qy + Rr[2, 2] * qz
                    u, v, zc = _project(wx, wy, wz, Rj, tj, Kj, dj)
                    if zc < NEAR:
                        bad = True
                        break
                if not (u >= 0.0 and v >= 0.0 and u <= wj - 1.0 and v <= hj - 1.0):
                    bad = True
                    break
                g = _bilinear(img, j, u, v, wj, hj)
                w_s = ws[p, s]
                sn += w_s * g
                snn += w_s * g * g
                cov += wr[p, s] * g
                s += 1
            if bad:
                break
        if bad:
            continue
        wt = wsum[p]
        mn = sn / wt
        vn = snn / wt - mn * mn
        ncc = (cov / wt) / math.sqrt(max(var[p], 1e-10) * max(vn, 1e-10))
        ncc = max(-1.0, min(1.0, ncc))
        buf[views] = 0.5 * (1.0 - ncc)
        views += 1
    if views == 0:
        return 1.0
    kk = views if best_k <= 0 else min(best_k, views)
    for i in range(kk):              # partial selection sort: the kk lowest
        bi = i
        for k in range(i + 1, views):
            if buf[k] < buf[bi]:
                bi = k
        tmp = buf[i]
        buf[i] = buf[bi]
        buf[bi] = tmp
        total += buf[i]
    return total / kk


@numba.njit(cache=True)
def _plane_transfer(q, p, depth, tilt, xn, e1, e2, max_tilt):
    """Neighbour q's plane met by p's ray, q's line projected into p's line plane."""
    zq = depth[q]
    ct, st = math.cos(tilt[q]), math.sin(tilt[q])
    nx = st * e1[q, 0] - ct * e2[q, 0]
    ny = st * e1[q, 1] - ct * e2[q, 1]
    nz = st * e1[q, 2] - ct * e2[q, 2]
    num = (nx * xn[q, 0] + ny * xn[q, 1] + nz) * zq
    den = nx * xn[p, 0] + ny * xn[p, 1] + nz
    zp = zq
    if abs(den) > 1e-9:
        zp = num / den
        if not (zp > 0.8 * zq and zp < 1.25 * zq):
            zp = zq
    Dx = ct * e1[q, 0] + st * e2[q, 0]
    Dy = ct * e1[q, 1] + st * e2[q, 1]
    Dz = ct * e1[q, 2] + st * e2[q, 2]
    u1 = Dx * e1[p, 0] + Dy * e1[p, 1] + Dz * e1[p, 2]
    u2 = Dx * e2[p, 0] + Dy * e2[p, 1] + Dz * e2[p, 2]
    if u1 < 0:
        u1, u2 = -u1, -u2
    tp = math.atan2(u2, u1)
    return zp, max(-max_tilt, min(max_tilt, tp))


@numba.njit(cache=True)
def _patch_cost_of(p, z, tilt, args):
    """:func:`_patch_cost` with its inputs and scratch in one tuple (the driver's form)."""
    (xn, e1, e2, ws, wr, wsum, var, radius, step, fx, fy, ref, nb, R, t, K, dist, size, img,
     mask, head_z, margin, best_k, buf) = args
    return _patch_cost(p, z, tilt, xn, e1, e2, ws, wr, wsum, var, radius, step, fx, fy, ref, nb,
                       R, t, K, dist, size, img, mask, head_z, margin, best_k, buf)


@numba.njit(cache=True)
def _patchmatch(xs, ys, index, xn, e1, e2, lo, hi, ws, wr, wsum, var, radius, step, fx, fy, ref,
                nb, R, t, K, dist, size, img, mask, head_z, margin, max_tilt, iterations,
                refine_steps, seed, best_k):
    """The patch stereo's search: :func:`dynhair.static.patchmatch.patchmatch` with
    :func:`_patch_cost` and the plane transfer :func:`_plane_transfer`."""
    args = (xn, e1, e2, ws, wr, wsum, var, radius, step, fx, fy, ref, nb, R, t, K, dist, size,
            img, mask, head_z, margin, best_k, np.empty(nb.shape[0]))
    return patchmatch(_patch_cost_of, _plane_transfer, args, xs, ys, index, xn, e1, e2, lo, hi,
                      max_tilt, iterations, refine_steps, seed)


@numba.njit(cache=True)
def _cost_volume(z0, step, K, lo, hi, tilts, out_cost, xn, e1, e2, ws, wr, wsum, var, radius,
                 step_px, fx, fy, ref, nb, R, t, K_, dist, size, img, mask, head_z, margin,
                 best_k):
    """(P, K) cost of every pixel at the depth labels ``z0 + k step`` inside its hull interval
    (the lowest over ``tilts``, whose index is the second result), ``out_cost`` outside it."""
    P = lo.shape[0]
    vol = np.full((P, K), out_cost, np.float32)
    arg = np.zeros((P, K), np.int8)
    buf = np.empty(nb.shape[0])
    for p in range(P):
        k0 = max(int(math.ceil((lo[p] - z0) / step)), 0)
        k1 = min(int(math.floor((hi[p] - z0) / step)), K - 1)
        if k1 < k0:                    # an interval shorter than a label: its nearest label
            k0 = min(max(int(round((0.5 * (lo[p] + hi[p]) - z0) / step)), 0), K - 1)
            k1 = k0
        for k in range(k0, k1 + 1):
            z = z0 + k * step
            best = 1e9
            for ti in range(tilts.shape[0]):
                c = _patch_cost(p, z, tilts[ti], xn, e1, e2, ws, wr, wsum, var, radius, step_px,
                                fx, fy, ref, nb, R, t, K_, dist, size, img, mask, head_z,
                                margin, best_k, buf)
                if c < best:
                    best = c
                    arg[p, k] = ti
            vol[p, k] = best
    return vol, arg


# --------------------------------------------------------------------------- public
def _windows(stack: ViewStack, reference: int, xs, ys, image, params: PatchStereoParams):
    w, h = stack.size[reference]
    return _reference_windows(xs.astype(np.int64), ys.astype(np.int64), image, reference,
                              params.window_radius, params.window_step, params.sigma_spatial_px,
                              params.sigma_color, int(w), int(h))


def _empty(reference, h, w) -> DepthMap:
    nan1 = np.full((h, w), np.nan, np.float32)
    nan3 = np.full((h, w, 3), np.nan, np.float32)
    return DepthMap(reference, nan1, nan3, nan3.copy(), nan1.copy(), nan1.copy())


def _hull_pixels(stack, cameras, reference, center, head_z, params):
    """Neighbours, and the confident hair pixels inside the visual hull with their intervals."""
    cams = list(cameras)
    if len(cams) != stack.num_views:
        raise ValueError(f"{len(cams)} cameras for a stack of {stack.num_views} views")
    if not 0 <= reference < len(cams):
        raise ValueError(f"reference view {reference} outside [0, {len(cams)})")
    cam = cams[reference]
    h, w = cam.height, cam.width
    nb = select_neighbors(cams, center, reference, params.neighbors, params.min_angle_deg,
                          params.max_angle_deg)
    sel = (stack.mask[reference, :h, :w] > 0) & (stack.conf[reference, :h, :w]
                                                 >= max(params.min_confidence, 1e-6))
    none = np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), np.zeros(0)
    if len(nb) == 0 or not sel.any():
        return (nb, *none)
    ys, xs = np.nonzero(sel)
    lo, hi = hull_depth_range(cam, stack, reference, xs, ys, center, params.hull_radius_m,
                              params.hull_samples, params.hull_head_occludes)
    if head_z is not None:
        hz = np.asarray(head_z, np.float32)
        if hz.shape != (h, w):
            raise ValueError(f"head_z must be the reference view's (H, W) = ({h}, {w}), got "
                             f"{hz.shape}")
        hi = np.minimum(hi, hz[ys, xs] - np.float32(params.head_margin_m))
    ok = np.isfinite(lo) & np.isfinite(hi) & (hi >= lo)
    return (nb, xs[ok].astype(np.int64), ys[ok].astype(np.int64), lo[ok].astype(np.float64),
            hi[ok].astype(np.float64))


def _depth_map(reference, cam, xs, ys, xn, e1, e2, z, tilt, cost, directions=None) -> DepthMap:
    """A DepthMap of the given pixels' hypotheses (directions: the line's unless given)."""
    d_cam = np.cos(tilt)[:, None] * e1 + np.sin(tilt)[:, None] * e2
    x_cam = np.concatenate([xn, np.ones((len(xn), 1))], 1) * z[:, None]
    out = _empty(reference, cam.height, cam.width)
    out.depth[ys, xs] = z
    out.points[ys, xs] = (x_cam - cam.t) @ cam.R
    out.direction[ys, xs] = d_cam @ cam.R if directions is None else directions
    out.cost[ys, xs] = cost
    out.tilt[ys, xs] = tilt
    return out


def patch_cost(stack: ViewStack, reference: int, neighbors, camera, x, y, depth, tilt,
               params: PatchStereoParams = PatchStereoParams(), image=None) -> np.ndarray:
    """The slanted-patch cost of given hypotheses (for tests and diagnostics).

    Parameters
    ----------
    stack : ViewStack; reference : int; neighbors : (n,) int view indices.
    camera : Camera of the reference view.
    x, y : (M,) int pixel coordinates in the reference view.
    depth : (M,) camera z, metres; tilt : (M,) radians.
    params : PatchStereoParams.
    image : None or (V, H, W) float32 band-passed stack (:func:`bandpass` of ``stack.gray``).

    Returns
    -------
    (M,) float64 cost in [0, 1]: mean (1 - NCC) / 2 over the views that see the point.
    """
    img = bandpass(stack.gray, params.bandpass_sigmas_px) if image is None else image
    xs = np.asarray(x, np.int64).reshape(-1)
    ys = np.asarray(y, np.int64).reshape(-1)
    xn, e1, e2 = _ray_frames(camera, xs, ys, stack.theta[reference, ys, xs].astype(np.float64))
    ws, wr, wsum, var = _windows(stack, reference, xs, ys, img, params)
    z = np.asarray(depth, np.float64).reshape(-1)
    tl = np.asarray(tilt, np.float64).reshape(-1)
    nb = np.asarray(neighbors, np.int64)
    return np.array([_patch_cost(i, z[i], tl[i], xn, e1, e2, ws, wr, wsum, var,
                                 params.window_radius, params.window_step, camera.K[0, 0],
                                 camera.K[1, 1], reference, nb, stack.R, stack.t, stack.K,
                                 stack.dist, stack.size, img, stack.mask, stack.head_z,
                                 params.head_margin_m, params.best_k, np.empty(len(nb)))
                     for i in range(len(xs))])  # test helper over a handful of hypotheses


def _reference_setup(stack, cameras, cam, reference, center, head_z, params, image):
    """What both depth searches of a reference view start from: its hull pixels and their
    depth intervals, the band-passed images, the pixels' ray frames and window weights; None
    where no confident hair pixel lies inside the hull."""
    nb, xs, ys, lo, hi = _hull_pixels(stack, cameras, reference, center, head_z, params)
    if len(xs) == 0:
        return None
    img = bandpass(stack.gray, params.bandpass_sigmas_px) if image is None else image
    xn, e1, e2 = _ray_frames(cam, xs, ys, stack.theta[reference, ys, xs].astype(np.float64))
    ws, wr, wsum, var = _windows(stack, reference, xs, ys, img, params)
    return nb, xs, ys, lo, hi, img, xn, e1, e2, ws, wr, wsum, var


def patch_depth_map(stack: ViewStack, cameras, reference: int, center, head_z=None,
                    params: PatchStereoParams = PatchStereoParams(), image=None) -> DepthMap:
    """Slanted-patch photometric PatchMatch stereo of one reference view.

    Parameters
    ----------
    stack : ViewStack of the frame (:func:`dynhair.static.mvs.stack_views`).
    cameras : sequence of V Camera (the stack's order).
    reference : int, the reference view.
    center : (3,) world metres, the hair's centre (neighbour choice, hull bound).
    head_z : None or (H, W) float, the reference view's head z-buffer, metres.
    params : PatchStereoParams.
    image : None or (V, H, W) float32 band-passed grey stack (computed when None; pass it to
        share the filtering between reference views).

    Returns
    -------
    DepthMap over the confident hair pixels inside the visual hull; ``cost`` in [0, 1] is the
    mean ``(1 - NCC) / 2`` (not thresholded), ``direction`` the line hypothesis.
    """
    cam = list(cameras)[reference] if 0 <= reference < len(cameras) else None
    setup = _reference_setup(stack, cameras, cam, reference, center, head_z, params, image)
    if setup is None:
        return _empty(reference, cam.height, cam.width)
    nb, xs, ys, lo, hi, img, xn, e1, e2, ws, wr, wsum, var = setup
    index = np.full((cam.height, cam.width), -1, np.int64)
    index[ys, xs] = np.arange(len(xs))
    z, tilt, cost = _patchmatch(
        xs.astype(np.int64), ys.astype(np.int64), index, xn, e1, e2, lo, hi, ws, wr, wsum, var,
        params.window_radius, params.window_step, float(cam.K[0, 0]), float(cam.K[1, 1]),
        reference, nb, stack.R, stack.t, stack.K, stack.dist, stack.size, img, stack.mask,
        stack.head_z, params.head_margin_m, math.radians(params.max_tilt_deg),
        params.iterations, params.refine_steps, params.seed + 7919 * reference, params.best_k)
    return _depth_map(reference, cam, xs, ys, xn, e1, e2, z, tilt, cost)


def sgm_depth_map(stack: ViewStack, cameras, reference: int, center, head_z=None,
                  params: PatchStereoParams = PatchStereoParams(), image=None,
                  label_step_m: float = 0.001, tilts_deg=(0.0,), p1: float = 0.02,
                  p2: float = 0.1) -> DepthMap:
    """The slanted-patch cost over a hull-bounded depth volume, aggregated semi-globally.

    Every confident hair pixel inside the visual hull is scored at depth labels
    ``label_step_m`` apart shared by the whole view (lowest cost over ``tilts_deg``); labels
    outside a pixel's hull interval cost 2. :func:`dynhair.static.sgm.sgm_aggregate` sums four
    scanline paths with penalties ``p1`` (one label) and ``p2`` (more); the depth is the
    minimising label, parabola-refined. Directions are the best tilt's line at that label.

    Parameters
    ----------
    As :func:`patch_depth_map`; label_step_m : metres; tilts_deg : tilts tried per label,
    degrees; p1, p2 : SGM penalties in cost units (the cost is in [0, 1]).

    Returns
    -------
    DepthMap; ``cost`` is the unaggregated cost at the chosen label.
    """
    from .sgm import sgm_aggregate, sgm_depths

    cam = list(cameras)[reference] if 0 <= reference < len(cameras) else None
    setup = _reference_setup(stack, cameras, cam, reference, center, head_z, params, image)
    if setup is None:
        return _empty(reference, cam.height, cam.width)
    nb, xs, ys, lo, hi, img, xn, e1, e2, ws, wr, wsum, var = setup
    z0 = float(lo.min())
    n_labels = int(math.floor((hi.max() - z0) / label_step_m)) + 1
    tilts = np.radians(np.asarray(tilts_deg, np.float64))
    args = (xn, e1, e2, ws, wr, wsum, var, params.window_radius, params.window_step,
            float(cam.K[0, 0]), float(cam.K[1, 1]), reference, nb, stack.R, stack.t, stack.K,
            stack.dist, stack.size, img, stack.mask, stack.head_z, params.head_margin_m,
            params.best_k)
    if len(tilts) > 127:
        raise ValueError(f"at most 127 tilts per label, got {len(tilts)}")
    vol, arg = _cost_volume(z0, label_step_m, n_labels, lo, hi, tilts, 2.0, *args)
    index = np.full((cam.height, cam.width), -1, np.int64)
    index[ys, xs] = np.arange(len(xs))
    z, k = sgm_depths(sgm_aggregate(vol, index, p1, p2), z0, label_step_m)
    z = np.clip(z, lo, hi)
    rows = np.arange(len(k))
    cost = vol[rows, k].astype(np.float64)
    tilt = tilts[arg[rows, k]]
    return _depth_map(reference, cam, xs, ys, xn, e1, e2, z, tilt, cost)
