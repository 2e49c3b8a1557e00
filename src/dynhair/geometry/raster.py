"""Numba rasterisation kernels: triangles into a z-buffer, hair segments composited front to back.

Used by the synthetic renderer (:mod:`dynhair.synth.render`) and by the visibility from
geometry (:mod:`dynhair.geometry.visibility`), which therefore agree.

Pixel convention (as :mod:`dynhair.capture.camera`): the centre of pixel ``(x, y)`` is at
``(x, y)``; a sample belongs to a triangle or a hair segment when its centre does.

* (projection: :func:`dynhair.geometry.projection.project_points` — world points to
  pixels and camera depth with the one camera model, ``Camera.project``'s);
* :func:`rasterize_triangles` — opaque triangles into a z-buffer with perspective-correct
  barycentrics (one sample per pixel; the renderer anti-aliases by jittering sub-frame
  samples).
* :func:`composite_segments` — hair segments as anti-aliased lines, composited front to
  back (``C += T·α·c``, ``T *= 1 − α``) in near-to-far order, skipping fragments behind the
  opaque z-buffer. Tiles of the image are independent, so they run in parallel and the
  result does not depend on the thread count.

Line coverage: a hair ``w`` pixels wide covers a footprint ``f = max(w, 1)`` pixels wide
with amplitude ``α₀ = opacity · w / f``, so a hair thinner than a pixel is drawn one pixel
wide but faint, and the coverage integrated across the line is ``opacity · w`` either way
(thin hair looks faint, as it does in a real image). Across the line the coverage falls
linearly from ``α₀`` to 0 between distances ``f/2 − 1/2`` and ``f/2 + 1/2`` (a box pixel
filter). Segments have no end caps (``0 ≤ t < 1`` along the segment), so the joints of a
polyline are not drawn twice.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import prange

NEAR = 1e-3  # metres: geometry closer to the camera plane than this is dropped


@numba.njit(cache=True)
def rasterize_triangles(uv, depth, faces, width, height):
    """Opaque triangles into a z-buffer.

    Parameters
    ----------
    uv : (V, 2) float32 pixels; depth : (V,) float32 camera z (metres) of the vertices.
    faces : (F, 3) int32/int64 vertex indices.
    width, height : int.

    Returns
    -------
    zbuf : (H, W) float32, nearest depth (``inf`` where no triangle).
    face_id : (H, W) int32, index of the nearest face (−1 where none).
    bary : (H, W, 2) float32, perspective-correct barycentric weights of the face's
        second and third vertex (the first is ``1 − b1 − b2``).
    """
    zbuf = np.full((height, width), np.inf, np.float32)
    face_id = np.full((height, width), -1, np.int32)
    bary = np.zeros((height, width, 2), np.float32)
    for f in range(faces.shape[0]):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        za, zb, zc = depth[a], depth[b], depth[c]
        if not (za >= NEAR and zb >= NEAR and zc >= NEAR):  # also drops NaN
            continue
        x0, y0 = uv[a, 0], uv[a, 1]
        x1, y1 = uv[b, 0], uv[b, 1]
        x2, y2 = uv[c, 0], uv[c, 1]
        area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
        if abs(area) < 1e-10:
            continue
        xmin = max(0, int(math.ceil(min(x0, x1, x2))))
        xmax = min(width - 1, int(math.floor(max(x0, x1, x2))))
        ymin = max(0, int(math.ceil(min(y0, y1, y2))))
        ymax = min(height - 1, int(math.floor(max(y0, y1, y2))))
        if xmin > xmax or ymin > ymax:
            continue
        inv_area = 1.0 / area
        iza, izb, izc = 1.0 / za, 1.0 / zb, 1.0 / zc
        for py in range(ymin, ymax + 1):
            for px in range(xmin, xmax + 1):
                w0 = ((x1 - px) * (y2 - py) - (x2 - px) * (y1 - py)) * inv_area
                w1 = ((x2 - px) * (y0 - py) - (x0 - px) * (y2 - py)) * inv_area
                w2 = 1.0 - w0 - w1
                if w0 < -1e-6 or w1 < -1e-6 or w2 < -1e-6:
                    continue
                inv_z = w0 * iza + w1 * izb + w2 * izc
                z = 1.0 / inv_z
                if z < zbuf[py, px]:
                    zbuf[py, px] = z
                    face_id[py, px] = f
                    bary[py, px, 0] = w1 * izb * z
                    bary[py, px, 1] = w2 * izc * z
    return zbuf, face_id, bary


@numba.njit(parallel=True, cache=True)
def _segment_setup(uv, depth, num_strands, k, width_px_m, width, height):
    """Per segment: mid depth and whether any of it can land in the image."""
    nseg = num_strands * (k - 1)
    zmid = np.zeros(nseg, np.float32)
    valid = np.zeros(nseg, np.bool_)
    for s in prange(nseg):
        i0 = (s // (k - 1)) * k + s % (k - 1)
        i1 = i0 + 1
        z0, z1 = depth[i0], depth[i1]
        if not (z0 >= NEAR and z1 >= NEAR):  # also drops NaN
            continue
        zm = 0.5 * (z0 + z1)
        r = 0.5 * max(width_px_m / zm, 1.0) + 0.5
        x0, y0, x1, y1 = uv[i0, 0], uv[i0, 1], uv[i1, 0], uv[i1, 1]
        if (max(x0, x1) + r < 0 or min(x0, x1) - r > width - 1
                or max(y0, y1) + r < 0 or min(y0, y1) - r > height - 1):
            continue
        zmid[s] = zm
        valid[s] = True
    return zmid, valid


@numba.njit(cache=True)
def _counting_sort(keys, valid, nbins):
    """Indices of the valid entries sorted by ascending key (stable, O(n))."""
    n = keys.shape[0]
    lo = np.inf
    hi = -np.inf
    count = 0
    for i in range(n):
        if valid[i]:
            lo = min(lo, keys[i])
            hi = max(hi, keys[i])
            count += 1
    order = np.empty(count, np.int64)
    if count == 0:
        return order
    scale = (nbins - 1) / max(hi - lo, 1e-12)
    bins = np.empty(n, np.int64)
    hist = np.zeros(nbins + 1, np.int64)
    for i in range(n):
        if valid[i]:
            b = int((keys[i] - lo) * scale)
            bins[i] = b
            hist[b + 1] += 1
    for b in range(nbins):
        hist[b + 1] += hist[b]
    for i in range(n):
        if valid[i]:
            b = bins[i]
            order[hist[b]] = i
            hist[b] += 1
    return order


# Columns of the per-segment record built by _gather_sorted (float32).
_X0, _Y0, _Z0, _DZ, _R, _A0, _DX, _DY, _INV_L2, _INV_LEN, _SLOPE, _HALF, _INV_DX = range(13)
_NREC = 13


@numba.njit(parallel=True, cache=True)
def _gather_sorted(order, uv, depth, colors, k, width_px_m, opacity, width, height):
    """Segment records in draw order, with everything the rasteriser derives per segment.

    Returns
    -------
    rec : (M, 13) float32, columns ``_X0 .. _INV_DX`` (start point, depth and its change,
        support radius, amplitude, direction, 1/len², 1/len, dx/dy, row half-width, 1/dx;
        the last three are 0 where undefined).
    col : (M, 6) float32, start colour then colour change along the segment.
    box : (M, 4) int32 pixel bounding box ``x0, x1, y0, y1`` clipped to the image.
    """
    m = order.shape[0]
    rec = np.zeros((m, _NREC), np.float32)
    col = np.empty((m, 6), np.float32)
    box = np.empty((m, 4), np.int32)
    for j in prange(m):
        s = order[j]
        i0 = (s // (k - 1)) * k + s % (k - 1)
        i1 = i0 + 1
        x0, y0, x1, y1 = uv[i0, 0], uv[i0, 1], uv[i1, 0], uv[i1, 1]
        z0, z1 = depth[i0], depth[i1]
        w = width_px_m / (0.5 * (z0 + z1))
        foot = max(w, 1.0)
        r = 0.5 * foot + 0.5
        dx = x1 - x0
        dy = y1 - y0
        l2 = dx * dx + dy * dy
        rec[j, _X0] = x0
        rec[j, _Y0] = y0
        rec[j, _Z0] = z0
        rec[j, _DZ] = z1 - z0
        rec[j, _R] = r
        rec[j, _A0] = min(opacity * w / foot, 1.0)
        rec[j, _DX] = dx
        rec[j, _DY] = dy
        if l2 >= 1e-8:
            seg_len = math.sqrt(l2)
            rec[j, _INV_L2] = 1.0 / l2
            rec[j, _INV_LEN] = 1.0 / seg_len
            if abs(dy) > 1e-6:
                rec[j, _SLOPE] = dx / dy
                rec[j, _HALF] = r * seg_len / abs(dy)
            if abs(dx) > 1e-9:
                rec[j, _INV_DX] = 1.0 / dx
        for ch in range(3):
            col[j, ch] = colors[i0, ch]
            col[j, 3 + ch] = colors[i1, ch] - colors[i0, ch]
        box[j, 0] = max(0, int(math.ceil(max(min(x0, x1) - r, -1.0))))
        box[j, 1] = min(width - 1, int(math.floor(min(max(x0, x1) + r, width + 1.0))))
        box[j, 2] = max(0, int(math.ceil(max(min(y0, y1) - r, -1.0))))
        box[j, 3] = min(height - 1, int(math.floor(min(max(y0, y1) + r, height + 1.0))))
    return rec, col, box


@numba.njit(cache=True)
def _bin_to_tiles(box, tile, ntx, nty):
    """CSR lists of segment records per tile, each list in draw order."""
    ntiles = ntx * nty
    start = np.zeros(ntiles + 1, np.int64)
    for j in range(box.shape[0]):
        if box[j, 0] > box[j, 1] or box[j, 2] > box[j, 3]:
            continue
        for ty in range(box[j, 2] // tile, box[j, 3] // tile + 1):
            for tx in range(box[j, 0] // tile, box[j, 1] // tile + 1):
                start[ty * ntx + tx + 1] += 1
    for i in range(ntiles):
        start[i + 1] += start[i]
    items = np.empty(start[ntiles], np.int32)
    cursor = start[:-1].copy()
    for j in range(box.shape[0]):
        if box[j, 0] > box[j, 1] or box[j, 2] > box[j, 3]:
            continue
        for ty in range(box[j, 2] // tile, box[j, 3] // tile + 1):
            for tx in range(box[j, 0] // tile, box[j, 1] // tile + 1):
                t_i = ty * ntx + tx
                items[cursor[t_i]] = j
                cursor[t_i] += 1
    return start, items


# Fast-math without the no-NaN/no-inf assumptions: the z-buffer holds inf.
_FAST = {"nsz", "arcp", "contract", "afn", "reassoc"}


@numba.njit(inline="always", fastmath=_FAST)
def _blend(py, px, cover, zf, a0, r, g, b, zbuf, depth_eps, record_depth, out_c, out_t,
           out_depth):
    """Composite one hair fragment under what is already in front of it."""
    tr = out_t[py, px]
    if tr < 1e-4 or zf > zbuf[py, px] + depth_eps:
        return
    w = tr * a0 * min(cover, 1.0)
    out_c[py, px, 0] += w * r
    out_c[py, px, 1] += w * g
    out_c[py, px, 2] += w * b
    tn = tr - w
    out_t[py, px] = tn
    if record_depth and tr >= 0.5 and tn < 0.5:
        out_depth[py, px] = zf


@numba.njit(parallel=True, cache=True, fastmath=_FAST)
def _composite_tiles(start, items, ntx, tile, rec, col, box, zbuf, depth_eps, record_depth,
                     out_c, out_t, out_depth):
    height, width = out_t.shape
    for ti in prange(start.shape[0] - 1):
        tx0 = (ti % ntx) * tile
        ty0 = (ti // ntx) * tile
        tx1 = min(width, tx0 + tile) - 1
        ty1 = min(height, ty0 + tile) - 1
        for e in range(start[ti], start[ti + 1]):
            j = items[e]
            x0, y0, z0, dz = rec[j, _X0], rec[j, _Y0], rec[j, _Z0], rec[j, _DZ]
            r, a0, dx, dy = rec[j, _R], rec[j, _A0], rec[j, _DX], rec[j, _DY]
            inv_l2, inv_len = rec[j, _INV_L2], rec[j, _INV_LEN]
            slope, half, inv_dx = rec[j, _SLOPE], rec[j, _HALF], rec[j, _INV_DX]
            c0, c1, c2, e0, e1, e2 = col[j, 0], col[j, 1], col[j, 2], col[j, 3], col[j, 4], col[j, 5]
            bx0 = max(tx0, box[j, 0])
            bx1 = min(tx1, box[j, 1])
            by0 = max(ty0, box[j, 2])
            by1 = min(ty1, box[j, 3])
            if inv_len == 0.0:  # seen end-on: a round dot
                for py in range(by0, by1 + 1):
                    for px in range(bx0, bx1 + 1):
                        cover = r - math.sqrt((px - x0) ** 2 + (py - y0) ** 2)
                        if cover > 0.0:
                            _blend(py, px, cover, z0, a0, c0, c1, c2, zbuf, depth_eps,
                                   record_depth, out_c, out_t, out_depth)
                continue
            steep = half > 0.0
            l2 = dx * dx + dy * dy
            # along a row, t grows by dx/len² and the signed distance by dy/len per pixel
            dt_px = dx * inv_l2
            dd_px = dy * inv_len
            for py in range(by0, by1 + 1):
                ry = py - y0
                xa, xb = bx0, bx1
                if steep:
                    xc = x0 + ry * slope
                    xa = max(xa, int(math.ceil(xc - half)))
                    xb = min(xb, int(math.floor(xc + half)))
                # pixels with 0 <= t < 1 (no end caps: joints are not drawn twice)
                if inv_dx != 0.0:
                    ta = min(max(x0 - ry * dy * inv_dx, -1e9), 1e9)
                    tb = min(max(x0 + (l2 - ry * dy) * inv_dx, -1e9), 1e9)
                    if dx > 0:
                        xa = max(xa, int(math.ceil(ta)))
                        xb = min(xb, int(math.ceil(tb)) - 1)
                    else:
                        xa = max(xa, int(math.floor(tb)) + 1)
                        xb = min(xb, int(math.floor(ta)))
                else:
                    t_row = ry * dy * inv_l2
                    if t_row < 0.0 or t_row >= 1.0:
                        continue
                if xa > xb:
                    continue
                rx = xa - x0
                tt = (rx * dx + ry * dy) * inv_l2
                sd = (rx * dy - ry * dx) * inv_len
                for px in range(xa, xb + 1):
                    cover = r - abs(sd)
                    if cover > 0.0:
                        tc = min(max(tt, 0.0), 1.0)
                        _blend(py, px, cover, z0 + tc * dz, a0, c0 + tc * e0, c1 + tc * e1,
                               c2 + tc * e2, zbuf, depth_eps, record_depth, out_c, out_t,
                               out_depth)
                    tt += dt_px
                    sd += dd_px


def composite_segments(uv, depth, colors, num_strands: int, points_per_strand: int, zbuf,
                       width_px_m: float, opacity: float = 0.9, depth_eps: float = 5e-4,
                       record_depth: bool = False, tile: int = 64):
    """Composite hair polylines front to back over an opaque z-buffer.

    Parameters
    ----------
    uv : (N*K, 2) float32 pixels of the strand points (strand-major, root first).
    depth : (N*K,) float32 camera z (metres).
    colors : (N*K, 3) float32 linear RGB radiance of each point (interpolated along segments).
    num_strands, points_per_strand : N, K.
    zbuf : (H, W) float32 opaque depth (``inf`` where empty); hair fragments deeper than
        ``zbuf + depth_eps`` are hidden.
    width_px_m : float, hair width in pixels times depth in metres (``width_m · f``), so a
        segment at depth z is ``width_px_m / z`` pixels wide.
    opacity : float in [0, 1], opacity of a hair fibre.
    depth_eps : float, metres; slack of the z-test so hair lying on the scalp is not
        z-fighting the (faceted) head mesh.
    record_depth : bool, also return the depth at which each pixel becomes half opaque.
    tile : int, tile size in pixels (the unit of parallel work).

    Returns
    -------
    radiance : (H, W, 3) float32, premultiplied hair colour.
    transmittance : (H, W) float32 in [0, 1], the share of what lies behind the hair
        (head or background) that shows through; hair coverage is ``1 − transmittance``.
    hair_depth : (H, W) float32, camera z where the accumulated hair opacity first reaches
        0.5 (``inf`` where it never does, or when ``record_depth`` is False).
    """
    height, width = zbuf.shape
    out_c = np.zeros((height, width, 3), np.float32)
    out_t = np.ones((height, width), np.float32)
    out_depth = np.full((height, width), np.inf, np.float32)
    n, k = int(num_strands), int(points_per_strand)
    if n == 0 or k < 2:
        return out_c, out_t, out_depth
    wpm, op = np.float32(width_px_m), np.float32(opacity)
    zmid, valid = _segment_setup(uv, depth, n, k, wpm, width, height)
    order = _counting_sort(zmid, valid, 1 << 16)
    rec, col, box = _gather_sorted(order, uv, depth, colors, k, wpm, op, width, height)
    ntx = (width + tile - 1) // tile
    nty = (height + tile - 1) // tile
    start, items = _bin_to_tiles(box, tile, ntx, nty)
    _composite_tiles(start, items, ntx, tile, rec, col, box, zbuf, np.float32(depth_eps),
                     bool(record_depth), out_c, out_t, out_depth)
    return out_c, out_t, out_depth


@numba.njit(parallel=True, cache=True)
def accumulate_sample(accum, coverage, radiance, transmittance, base):
    """``accum += radiance + transmittance · base``; ``coverage += 1 − transmittance``.

    accum, radiance, base : (H, W, 3) float32; coverage, transmittance : (H, W) float32.
    ``accum`` and ``coverage`` are modified in place (one sub-frame sample of motion blur).
    """
    height, width = transmittance.shape
    for py in prange(height):
        for px in range(width):
            tr = transmittance[py, px]
            coverage[py, px] += 1.0 - tr
            for ch in range(3):
                accum[py, px, ch] += radiance[py, px, ch] + tr * base[py, px, ch]
