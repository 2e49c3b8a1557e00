"""Shading for the synthetic renderer: hair fibres, skin, studio backdrop, sensor.

Hair (per strand point, linear RGB): a Marschner-style fibre model, evaluated without
inverse trigonometry so it is cheap for millions of points. With ``T`` the tangent (root →
tip), ``L`` toward the light, ``V`` toward the eye, ``sin θi = T·L``, ``sin θr = T·V``,
``θh = (θi + θr)/2`` and ``φ`` the azimuth between ``L`` and ``V`` around the fibre:

* diffuse (Kajiya–Kay) ``kd · c · cos θi``;
* ``R`` — primary highlight, white, ``exp(−(θh − αR)²/2βR²) · cos(φ/2)``, ``αR = −α`` so the
  highlight is shifted toward the root (the cuticle scales tilt the fibre surface);
* ``TRT`` — secondary highlight, tinted by the hair colour ``c``, shifted the other way
  (``+1.5α``) and twice as broad;
* ``TT`` — light transmitted through the fibre, tinted, strong when the light is behind the
  hair (``φ ≈ π``): the rim glow of back-lit hair.

Each light term is multiplied by the light's transmittance at the point (self-shadowing,
:mod:`dynhair.synth.shadows`), and an ambient term ``ambient · c · AO`` is added.

Skin: Lambert with per-face albedo, smooth (vertex-averaged) normals where the mesh is
smooth and the face normal across creases, the same shadow grid, and ambient.

Backdrop: a function of the world direction of each pixel's ray (a studio cyclorama that
surrounds the rig), so it is the same in every frame of a view and differs between views:
a vertical gradient times a low-frequency texture, so background removal is not a
threshold, but the backdrop is smooth where hair is fine-grained.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import prange


@numba.njit(cache=True)
def _asin_approx(x):
    # Odd Taylor polynomial, within 2e-3 of asin for |x| < 0.7; the highlight lobes are ~0 beyond.
    x2 = x * x
    return x * (1.0 + x2 * (1.0 / 6.0 + x2 * (3.0 / 40.0 + x2 * (5.0 / 112.0))))


@numba.njit(parallel=True, cache=True, fastmath=True)
def shade_hair(positions, tangents, albedo, eye, light_dirs, light_rgb, visibility, ambient,
               coeffs):
    """Linear RGB radiance of hair points.

    Parameters
    ----------
    positions, tangents : (P, 3) float32, world metres / unit root→tip tangents.
    albedo : (P, 3) float32 linear RGB hair colour of each point's strand.
    eye : (3,) float64, camera centre (world).
    light_dirs : (L, 3) float64 unit vectors toward the lights; light_rgb : (L, 3) float64.
    visibility : (P, L + 1) float32 transmittance to each light, then ambient occlusion.
    ambient : (3,) float64 ambient radiance.
    coeffs : (10,) float64 ``kd, kR, kTT, kTRT, alpha (rad), betaR (rad), betaTT (rad),
        betaTRT (rad), gammaTT, ambient_scale``.

    Returns
    -------
    (P, 3) float32 radiance.
    """
    kd, k_r, k_tt, k_trt = coeffs[0], coeffs[1], coeffs[2], coeffs[3]
    alpha, beta_r, beta_tt, beta_trt, gamma_tt = coeffs[4], coeffs[5], coeffs[6], coeffs[7], coeffs[8]
    amb_scale = coeffs[9]
    a_r, a_tt, a_trt = -alpha, 0.5 * alpha, 1.5 * alpha
    ir = 0.5 / (beta_r * beta_r)
    itt = 0.5 / (beta_tt * beta_tt)
    itrt = 0.5 / (beta_trt * beta_trt)
    n_lights = light_dirs.shape[0]
    out = np.empty((positions.shape[0], 3), np.float32)
    for p in prange(positions.shape[0]):
        tx, ty, tz = tangents[p, 0], tangents[p, 1], tangents[p, 2]
        vx = eye[0] - positions[p, 0]
        vy = eye[1] - positions[p, 1]
        vz = eye[2] - positions[p, 2]
        vn = math.sqrt(vx * vx + vy * vy + vz * vz) + 1e-12
        vx, vy, vz = vx / vn, vy / vn, vz / vn
        sin_r = tx * vx + ty * vy + tz * vz
        th_r = _asin_approx(min(1.0, max(-1.0, sin_r)))
        # V projected onto the fibre's normal plane
        pvx, pvy, pvz = vx - sin_r * tx, vy - sin_r * ty, vz - sin_r * tz
        pvn = math.sqrt(pvx * pvx + pvy * pvy + pvz * pvz) + 1e-12
        for ch in range(3):
            out[p, ch] = 0.0
        for li in range(n_lights):
            lx, ly, lz = light_dirs[li, 0], light_dirs[li, 1], light_dirs[li, 2]
            sin_i = min(1.0, max(-1.0, tx * lx + ty * ly + tz * lz))
            cos_i = math.sqrt(1.0 - sin_i * sin_i)
            th_h = 0.5 * (_asin_approx(sin_i) + th_r)
            plx, ply, plz = lx - sin_i * tx, ly - sin_i * ty, lz - sin_i * tz
            pln = math.sqrt(plx * plx + ply * ply + plz * plz) + 1e-12
            cos_phi = (plx * pvx + ply * pvy + plz * pvz) / (pln * pvn)
            lobe_r = math.exp(-(th_h - a_r) ** 2 * ir) * math.sqrt(max(0.0, 0.5 * (1.0 + cos_phi)))
            lobe_trt = math.exp(-(th_h - a_trt) ** 2 * itrt)
            # (pi - phi)^2 ~ 2 (1 + cos phi) near phi = pi: no acos needed
            lobe_tt = (math.exp(-(th_h - a_tt) ** 2 * itt)
                       * math.exp(-(1.0 + cos_phi) / (gamma_tt * gamma_tt)))
            vis = visibility[p, li]
            for ch in range(3):
                c = albedo[p, ch]
                out[p, ch] += light_rgb[li, ch] * vis * (
                    kd * c * cos_i + k_r * lobe_r + c * (k_trt * lobe_trt + k_tt * lobe_tt))
        ao = visibility[p, n_lights]
        for ch in range(3):
            out[p, ch] += amb_scale * ambient[ch] * albedo[p, ch] * ao
    return out


@numba.njit(parallel=True, cache=True)
def vertex_normals(vertices, faces):
    """Area-weighted vertex normals and unit face normals.

    Parameters
    ----------
    vertices : (V, 3) float32; faces : (F, 3) int.

    Returns
    -------
    vnormals : (V, 3) float32 unit (zero for unused vertices); fnormals : (F, 3) float32 unit.
    """
    nf = faces.shape[0]
    fn = np.zeros((nf, 3), np.float32)
    for f in prange(nf):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        e1x = vertices[b, 0] - vertices[a, 0]
        e1y = vertices[b, 1] - vertices[a, 1]
        e1z = vertices[b, 2] - vertices[a, 2]
        e2x = vertices[c, 0] - vertices[a, 0]
        e2y = vertices[c, 1] - vertices[a, 1]
        e2z = vertices[c, 2] - vertices[a, 2]
        fn[f, 0] = e1y * e2z - e1z * e2y  # length = 2 × area: the area weight
        fn[f, 1] = e1z * e2x - e1x * e2z
        fn[f, 2] = e1x * e2y - e1y * e2x
    vn = np.zeros((vertices.shape[0], 3), np.float32)
    for f in range(nf):  # scatter: serial keeps the sums deterministic
        for j in range(3):
            v = faces[f, j]
            vn[v, 0] += fn[f, 0]
            vn[v, 1] += fn[f, 1]
            vn[v, 2] += fn[f, 2]
    for v in prange(vn.shape[0]):
        n = math.sqrt(vn[v, 0] ** 2 + vn[v, 1] ** 2 + vn[v, 2] ** 2)
        if n > 0:
            vn[v, 0] /= n
            vn[v, 1] /= n
            vn[v, 2] /= n
    for f in prange(nf):
        n = math.sqrt(fn[f, 0] ** 2 + fn[f, 1] ** 2 + fn[f, 2] ** 2)
        if n > 0:
            fn[f, 0] /= n
            fn[f, 1] /= n
            fn[f, 2] /= n
    return vn, fn


@numba.njit(parallel=True, cache=True)
def shade_head(face_id, bary, vertices, vnormals, fnormals, faces, face_albedo, eye,
               light_dirs, light_rgb, ambient, shadow_values, shadow_origin, shadow_h,
               crease_cos, out):
    """Lambert shading of the rasterised head, written into ``out`` where ``face_id ≥ 0``.

    Parameters
    ----------
    face_id : (H, W) int32, bary : (H, W, 2) float32 — from ``rasterize_triangles``.
    vertices, vnormals : (V, 3) float32 world; fnormals : (F, 3) float32; faces : (F, 3).
    face_albedo : (F, 3) float32 linear RGB.
    eye : (3,) float64 camera centre. light_dirs, light_rgb : (L, 3) float64.
    ambient : (3,) float64. shadow_values : (Nx, Ny, Nz, L + 1) float32 with its
        ``shadow_origin (3,)`` and ``shadow_h``.
    crease_cos : float, use the face normal where the smooth normal deviates more than this.
    out : (H, W, 3) float32, modified in place.
    """
    height, width = face_id.shape
    nx, ny, nz, nc = shadow_values.shape
    n_lights = light_dirs.shape[0]
    vis = np.empty((height, nc), np.float32)
    for py in prange(height):
        for px in range(width):
            f = face_id[py, px]
            if f < 0:
                continue
            b1, b2 = bary[py, px, 0], bary[py, px, 1]
            b0 = 1.0 - b1 - b2
            a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
            P0 = b0 * vertices[a, 0] + b1 * vertices[b, 0] + b2 * vertices[c, 0]
            P1 = b0 * vertices[a, 1] + b1 * vertices[b, 1] + b2 * vertices[c, 1]
            P2 = b0 * vertices[a, 2] + b1 * vertices[b, 2] + b2 * vertices[c, 2]
            N0 = b0 * vnormals[a, 0] + b1 * vnormals[b, 0] + b2 * vnormals[c, 0]
            N1 = b0 * vnormals[a, 1] + b1 * vnormals[b, 1] + b2 * vnormals[c, 1]
            N2 = b0 * vnormals[a, 2] + b1 * vnormals[b, 2] + b2 * vnormals[c, 2]
            nn = math.sqrt(N0 * N0 + N1 * N1 + N2 * N2)
            F0, F1, F2 = fnormals[f, 0], fnormals[f, 1], fnormals[f, 2]
            if nn < 1e-8 or (N0 * F0 + N1 * F1 + N2 * F2) < crease_cos * nn:
                N0, N1, N2 = F0, F1, F2
            else:
                N0, N1, N2 = N0 / nn, N1 / nn, N2 / nn
            # two-sided: light the side the camera sees
            if (eye[0] - P0) * F0 + (eye[1] - P1) * F1 + (eye[2] - P2) * F2 < 0:
                N0, N1, N2 = -N0, -N1, -N2
            # shadow lookup just outside the surface, clear of its own shell
            q0 = (P0 + 1.5 * shadow_h * N0 - shadow_origin[0]) / shadow_h
            q1 = (P1 + 1.5 * shadow_h * N1 - shadow_origin[1]) / shadow_h
            q2 = (P2 + 1.5 * shadow_h * N2 - shadow_origin[2]) / shadow_h
            if q0 >= 0 and q1 >= 0 and q2 >= 0 and q0 < nx - 1 and q1 < ny - 1 and q2 < nz - 1:
                i, j, k = int(q0), int(q1), int(q2)
                u, v, s = q0 - i, q1 - j, q2 - k
                for ch in range(nc):
                    vis[py, ch] = (
                        (1 - u) * ((1 - v) * ((1 - s) * shadow_values[i, j, k, ch] + s * shadow_values[i, j, k + 1, ch])
                                   + v * ((1 - s) * shadow_values[i, j + 1, k, ch]
                                          + s * shadow_values[i, j + 1, k + 1, ch]))
                        + u * ((1 - v) * ((1 - s) * shadow_values[i + 1, j, k, ch]
                                          + s * shadow_values[i + 1, j, k + 1, ch])
                               + v * ((1 - s) * shadow_values[i + 1, j + 1, k, ch]
                                      + s * shadow_values[i + 1, j + 1, k + 1, ch])))
            else:
                for ch in range(nc):
                    vis[py, ch] = 1.0
            for ch in range(3):
                e = ambient[ch] * vis[py, n_lights]
                for li in range(n_lights):
                    ndl = N0 * light_dirs[li, 0] + N1 * light_dirs[li, 1] + N2 * light_dirs[li, 2]
                    if ndl > 0:
                        e += light_rgb[li, ch] * ndl * vis[py, li]
                out[py, px, ch] = face_albedo[f, ch] * e


_BACKDROP_STEP = 8  # pixels between exact backdrop samples (it is smooth; bilinear between)


@numba.njit(parallel=True, cache=True)
def backdrop(K_inv, R, width, height, top_rgb, bottom_rgb, freqs, phases, amps):
    """Studio backdrop radiance as a function of each pixel's world ray direction.

    Parameters
    ----------
    K_inv : (3, 3) float64; R : (3, 3) float64 world→camera rotation (pinhole rays;
        distortion is ignored, the backdrop is smooth anyway).
    width, height : int.
    top_rgb, bottom_rgb : (3,) float64 linear RGB at elevation +90° / −90°.
    freqs : (M, 3) float64 angular frequencies of the texture (radians⁻¹ over directions);
    phases : (M,) float64; amps : (M,) float64 relative amplitudes.

    Returns
    -------
    (H, W, 3) float32 linear RGB (exact every ``_BACKDROP_STEP`` pixels, bilinear between).
    """
    st = _BACKDROP_STEP
    gh = (height - 1) // st + 2
    gw = (width - 1) // st + 2
    coarse = np.empty((gh, gw, 3), np.float64)
    for gy in prange(gh):
        py = gy * st
        for gx in range(gw):
            px = gx * st
            cx = K_inv[0, 0] * px + K_inv[0, 1] * py + K_inv[0, 2]
            cy = K_inv[1, 0] * px + K_inv[1, 1] * py + K_inv[1, 2]
            cz = K_inv[2, 0] * px + K_inv[2, 1] * py + K_inv[2, 2]
            dx = R[0, 0] * cx + R[1, 0] * cy + R[2, 0] * cz
            dy = R[0, 1] * cx + R[1, 1] * cy + R[2, 1] * cz
            dz = R[0, 2] * cx + R[1, 2] * cy + R[2, 2] * cz
            n = math.sqrt(dx * dx + dy * dy + dz * dz)
            dx, dy, dz = dx / n, dy / n, dz / n
            g = 0.5 + 0.5 * dz
            g = g * g * (3.0 - 2.0 * g)
            tex = 1.0
            for m in range(freqs.shape[0]):
                tex += amps[m] * math.sin(freqs[m, 0] * dx + freqs[m, 1] * dy + freqs[m, 2] * dz + phases[m])
            tex = max(tex, 0.0)
            for ch in range(3):
                coarse[gy, gx, ch] = tex * (bottom_rgb[ch] + g * (top_rgb[ch] - bottom_rgb[ch]))
    out = np.empty((height, width, 3), np.float32)
    for py in prange(height):
        gy = py // st
        v = (py - gy * st) / st
        for px in range(width):
            gx = px // st
            u = (px - gx * st) / st
            for ch in range(3):
                out[py, px, ch] = ((1 - v) * ((1 - u) * coarse[gy, gx, ch] + u * coarse[gy, gx + 1, ch])
                                   + v * ((1 - u) * coarse[gy + 1, gx, ch] + u * coarse[gy + 1, gx + 1, ch]))
    return out


def _srgb_lut(size: int = 1 << 16) -> np.ndarray:
    lin = np.linspace(0.0, 1.0, size)
    srgb = np.where(lin <= 0.0031308, 12.92 * lin, 1.055 * np.power(lin, 1 / 2.4) - 0.055)
    return np.clip(np.round(srgb * 255.0), 0, 255).astype(np.uint8)


SRGB_LUT = _srgb_lut()


def srgb_to_linear(image) -> np.ndarray:
    """uint8 (or [0, 1] float) sRGB → float32 linear RGB in [0, 1]."""
    x = np.asarray(image)
    x = x.astype(np.float32) / 255.0 if x.dtype == np.uint8 else x.astype(np.float32)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4).astype(np.float32)


@numba.njit(parallel=True, cache=True)
def sensor(linear, normal_noise, read_sigma, shot_gain, lut):
    """Linear radiance → noisy 8-bit sRGB.

    ``out = sRGB(clip(x + sqrt(read_sigma² + shot_gain · x) · n))`` with ``n ~ N(0, 1)``
    given in ``normal_noise`` (same shape as ``linear``, (H, W, 3) float32).
    """
    height, width, nch = linear.shape
    out = np.empty((height, width, nch), np.uint8)
    last = lut.shape[0] - 1
    r2 = read_sigma * read_sigma
    for py in prange(height):
        for px in range(width):
            for ch in range(nch):
                x = linear[py, px, ch]
                x = x + math.sqrt(r2 + shot_gain * max(x, 0.0)) * normal_noise[py, px, ch]
                x = min(max(x, 0.0), 1.0)
                out[py, px, ch] = lut[int(x * last + 0.5)]
    return out
