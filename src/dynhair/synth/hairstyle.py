"""Procedural hairstyles grown on a head: straight, wavy and curly, short to long.

Every strand starts at a blue-noise scalp root (:func:`dynhair.preprocess.scalp.sample_scalp_roots`)
and leaves it tilted from the normal toward "away from the parting line" (the paper's
root direction, §5.1). It then grows in short steps, all strands in parallel (numba):

1. **gravity** bends the strand like a heavy elastic rod — the bending rate at arc length
   ``s`` is ``(L - s)² / (2 · stiffness)`` (the moment of the hair still to come over its
   bending stiffness ``EI / ρgA``, ~1e-4 m³ for human hair), so long hair drops at once and
   short hair stands out a little, as real hair does;
2. **collision**: each new point is pushed out of the head's SDF to a clearance that
   ramps up from 0 at the root and grows along the strand (hair from the crown lies over
   hair from lower down), then put back at the step length;
3. **style**: wavy adds a planar sinusoid perpendicular to the strand (in the plane of the
   hair layer), curly a helix around it, both ramping up from the root; strands of a
   clump share their phase and are pulled toward the clump's leader toward the tips;
4. **resampling** to ``K`` points with *equal segment lengths* (``length / (K - 1)``
   each, exactly), so the dynamics can treat segments as inextensible.

Examples
--------
>>> from dynhair.synth.head import make_head
>>> head = make_head(resolution=0.008, sdf_spacing=0.006)
>>> strands = grow_hairstyle(head, "wavy", length=0.12, num_strands=200, points_per_strand=16)
>>> strands.shape, strands.dtype
((200, 16, 3), dtype('float32'))
>>> seg = np.linalg.norm(np.diff(strands, axis=1), axis=2)
>>> bool(np.allclose(seg, seg[:, :1], rtol=1e-3))
True
"""

from __future__ import annotations

import numba
import numpy as np
from scipy.spatial import cKDTree

from dynhair.preprocess.scalp import sample_scalp_roots
from dynhair.synth.grooms import GROOMS, densify_groom, fit_groom_to_head, load_groom
from dynhair.synth.sdf import sample_sdf
from dynhair.synth.shaping import _smoothstep, _step_outside, push_out, resample_equal_segments

STYLES = ("straight", "wavy", "curly")
_HUG_RATE = 14.0  # 1/m: the curvature of the scalp (radius ~7 cm) the root region follows

#: Named hairstyles → keyword arguments of :func:`make_hairstyle`. Procedural styles
#: are :func:`grow_hairstyle` arguments; ``{"groom": name}`` entries are artist grooms
#: (:mod:`dynhair.synth.grooms`). ``points_per_strand`` is the recommended K (curls need
#: at least ~6 points per coil).
HAIRSTYLES = {
    "straight_short": dict(style="straight", length=0.08, stiffness=0.6e-4, tilt_deg=75.0,
                           clump=0.1, points_per_strand=16),
    "straight_long": dict(style="straight", length=0.28, tilt_deg=75.0, clump=0.2,
                          points_per_strand=32),
    "wavy_long": dict(style="wavy", length=0.26, amplitude=0.010, period=0.06, clump=0.35,
                      points_per_strand=48),
    "curly_short": dict(style="curly", length=0.10, amplitude=0.005, period=0.018,
                        stiffness=4.0e-4, tilt_deg=45.0, clump=0.5, points_per_strand=40),
    "curly_long": dict(style="curly", length=0.25, amplitude=0.008, period=0.025,
                       stiffness=3.0e-4, tilt_deg=55.0, clump=0.5, points_per_strand=72),
    "ponytail": dict(groom="ponytail", points_per_strand=32),
    "sintel": dict(groom="sintel", points_per_strand=32),
}

_STYLE_DEFAULTS = {  # amplitude (m), period (m): wave length or coil pitch
    "straight": (0.0015, 0.15),
    "wavy": (0.008, 0.06),
    "curly": (0.007, 0.022),
}


def make_hairstyle(head, name: str, num_strands: int = 10000, points_per_strand=None,
                   seed: int = 0) -> np.ndarray:
    """Grow the named hairstyle of :data:`HAIRSTYLES` on ``head``.

    Returns
    -------
    (num_strands, K, 3) float32, head coordinates (metres), root first; K is
    ``points_per_strand`` or the style's recommended value.
    """
    if name not in HAIRSTYLES:
        raise ValueError(f"unknown hairstyle {name!r}; choose one of {sorted(HAIRSTYLES)}")
    kwargs = dict(HAIRSTYLES[name])
    k = int(points_per_strand or kwargs.pop("points_per_strand"))
    kwargs.pop("points_per_strand", None)
    if "groom" in kwargs:
        groom = kwargs["groom"]
        guides = fit_groom_to_head(load_groom(groom), head, **GROOMS[groom]["axes"])
        return densify_groom(guides, head, num_strands, seed=seed, points_per_strand=k)
    return grow_hairstyle(head, num_strands=num_strands, points_per_strand=k, seed=seed,
                          **kwargs)


def grow_hairstyle(head, style: str = "straight", length: float = 0.15,
                   num_strands: int = 10000, points_per_strand: int = 25, seed: int = 0,
                   length_variation: float = 0.1, amplitude=None, period=None,
                   stiffness: float = 1.2e-4, tilt_deg: float = 70.0, comb: float = 1.0,
                   clump: float = 0.2,
                   strands_per_clump: int = 40, clearance: float = 0.003,
                   layer_growth: float = 0.04, roots=None) -> np.ndarray:
    """Grow a hairstyle on a head.

    Parameters
    ----------
    head : HeadModel (uses ``vertices, faces, scalp_vertices, parting_line, sdf``).
    style : ``"straight"``, ``"wavy"`` or ``"curly"``.
    length : float, mean strand arc length (metres), 0.03–0.5.
    num_strands, points_per_strand : N and K of the result (K ≥ 3).
    seed : int; the same seed gives the same hair.
    length_variation : float, lengths are uniform in ``length · (1 ± length_variation)``.
    amplitude : float, wave amplitude or coil radius (metres); default by style
        (1.5 mm for straight's slight unevenness, 8 mm wavy, 7 mm curly).
    period : float, wave length or coil pitch (metres); default by style.
    stiffness : float, bending stiffness over weight per length, ``EI / (ρ g A)`` (m³);
        larger stands out more.
    tilt_deg : float, mean root tilt from the scalp normal toward away-from-the-parting.
    comb : float ≥ 0, weight of a backward (+y, in the tangent plane) bias added to the
        away-from-the-parting root direction; 0 lets the front hair fall over the face.
    clump : float in [0, 1], how far tips are pulled toward their clump's leader.
    strands_per_clump : int, mean clump size.
    clearance : float, minimum distance kept from the head beyond the root (metres).
    layer_growth : float, extra clearance per metre of strand (layering of the hair).
    roots : optional ``(roots (N, 3), normals (N, 3))`` to grow from instead of sampling.

    Returns
    -------
    (N, K, 3) float32, head coordinates (metres), root first; consecutive points are
    exactly ``L_i / (K - 1)`` apart, where ``L_i`` is the strand's length.
    """
    if style not in STYLES:
        raise ValueError(f"style must be one of {STYLES}, got {style!r}")
    if not 0.03 <= length <= 0.5:
        raise ValueError(f"length must be between 0.03 and 0.5 m, got {length}")
    if num_strands < 1 or points_per_strand < 3:
        raise ValueError("num_strands must be ≥ 1 and points_per_strand ≥ 3 "
                         f"(got {num_strands}, {points_per_strand})")
    if not 0 <= length_variation < 1 or not 0 <= clump <= 1:
        raise ValueError("length_variation must be in [0, 1) and clump in [0, 1]")
    amp0, period0 = _STYLE_DEFAULTS[style]
    amplitude = amp0 if amplitude is None else float(amplitude)
    period = period0 if period is None else float(period)
    rng = np.random.default_rng(seed)
    n, k = int(num_strands), int(points_per_strand)
    if roots is None:
        root_p, root_n, _ = sample_scalp_roots(head.vertices, head.faces, head.scalp_vertices,
                                               n, seed=seed)
    else:
        root_p, root_n = roots
    root_p, root_n = (np.asarray(a, np.float64).reshape(n, 3) for a in (root_p, root_n))
    lengths = length * (1 + length_variation * rng.uniform(-1, 1, n))
    tilt = np.radians(np.clip(tilt_deg + rng.normal(0, 8, n), 0, 89))
    away = away_from_parting(root_p, root_n, head.parting_line)
    # Combed back: away-from-the-part plus a backward bias keeps hair off the face.
    back = np.array([0.0, 1.0, 0.0]) - root_n[:, 1:2] * root_n
    away = away + comb * back
    away /= np.maximum(np.linalg.norm(away, axis=1, keepdims=True), 1e-12)
    dirs = np.cos(tilt)[:, None] * root_n + np.sin(tilt)[:, None] * away

    # Clumps: leaders are random strands; a follower takes its leader's phase (coherent
    # curls and waves) and is blended toward the leader's shape toward the tip.
    num_clumps = max(1, n // max(1, strands_per_clump))
    leaders = rng.choice(n, num_clumps, replace=False)
    leader = leaders[cKDTree(root_p[leaders]).query(root_p)[1]]
    phase = rng.uniform(0, 2 * np.pi, n)[leader] + rng.normal(0, 0.3, n)
    hand = np.where(rng.random(n) < 0.5, -1.0, 1.0)[leader]
    amp = amplitude * rng.uniform(0.8, 1.2, n)
    per = period * rng.uniform(0.85, 1.15, n)
    plane = rng.normal(0, np.radians(20), n)
    strength = clump * rng.uniform(0.5, 1.0, n)
    extra = amp if style == "curly" else np.zeros(n)   # coils need room on the head side
    extra = extra + rng.uniform(0, 0.003, n)            # and the hair some volume

    # A coil of radius r and pitch P has sqrt(1 + (2πr/P)²) of hair per length of axis:
    # the centreline (and the weight still to come along it) is that much shorter.
    coil = np.sqrt(1 + (2 * np.pi * amp / per) ** 2) if style == "curly" else np.ones(n)
    axis_len = lengths / coil
    step = min(0.0025, 0.5 * lengths.min() / (k - 1))
    if style != "straight":
        step = min(step, period / 16)
    nsteps = int(np.ceil((1.1 * axis_len.max() + 0.03) / step)) + 2
    sdf = head.sdf
    values, origin, spacing = sdf.values, np.asarray(sdf.origin, np.float64), float(sdf.spacing)
    centre = np.empty((n, nsteps, 3), np.float32)
    # Forward-facing roots (the front hairline) keep their direction longer, over the
    # forehead's curve to the sides; elsewhere ~1.5 cm.
    root_len = 0.015 + 0.045 * np.clip(-root_n[:, 1], 0, 1) ** 2
    _grow(root_p, dirs, axis_len, root_len, extra, step, stiffness, clearance, layer_growth,
          values, origin, spacing, centre)
    kind = {"straight": 1, "wavy": 1, "curly": 2}[style]
    ramp = np.minimum(0.03, 0.3 * lengths)
    styled = np.empty_like(centre)
    _add_style(centre, step, kind, amp, per, phase, plane, hand, ramp,
               values, origin, spacing, styled)
    del centre
    clumped = np.empty_like(styled)
    _clump(styled, leader, strength, lengths, step, clumped)
    del styled
    strands = resample_equal_segments(push_out(clumped, head.sdf, clearance), lengths, k)
    # Chords can cut a corner of the dense polyline: a last pass on the result (which
    # keeps the equal segment lengths) settles any point left inside.
    return push_out(strands, head.sdf, clearance)


def away_from_parting(points, normals, parting_line) -> np.ndarray:
    """Unit tangent directions pointing away from the parting line.

    The nearest point on the parting polyline — extended 5 cm forward past the front
    hairline, so hair on the forehead side also parts left/right — is taken as the
    source of the geodesic distance; its gradient at the root is approximated by the
    chord from that point, projected on the tangent plane.

    Parameters
    ----------
    points, normals : (N, 3) float, roots and their unit normals.
    parting_line : (L, 3) float, front to back, L ≥ 2.

    Returns
    -------
    (N, 3) float64 unit vectors ⟂ normals.
    """
    p = np.asarray(points, np.float64)
    nrm = np.asarray(normals, np.float64)
    line = np.asarray(parting_line, np.float64)
    front = line[0] - 0.05 * (line[1] - line[0]) / np.linalg.norm(line[1] - line[0])
    line = np.concatenate([front[None], line])
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.clip(np.einsum("nlk,lk->nl", p[:, None] - a[None], ab) / (ab * ab).sum(1), 0, 1)
    closest = a[None] + t[..., None] * ab[None]
    dist = np.linalg.norm(p[:, None] - closest, axis=2)
    away = p - closest[np.arange(len(p)), dist.argmin(1)]
    # Roots on the part itself: part by side (+x / -x), the centre line going left.
    side = np.where(p[:, 0] >= 0, 1.0, -1.0)[:, None] * np.array([1.0, 0.0, 0.0])
    away = np.where(np.linalg.norm(away, axis=1, keepdims=True) < 1e-4, side, away)
    away -= (away * nrm).sum(1, keepdims=True) * nrm
    norm = np.linalg.norm(away, axis=1, keepdims=True)
    down = np.array([0.0, 0.0, -1.0]) + nrm[:, 2:3] * nrm    # fallback: downhill, g - (g·n) n
    away = np.where(norm > 1e-9, away / np.maximum(norm, 1e-12), down)
    return away / np.maximum(np.linalg.norm(away, axis=1, keepdims=True), 1e-12)


# ------------------------------------------------------------------ numba kernels
@numba.njit(cache=True, parallel=True, fastmath=True)
def _grow(roots, dirs, lengths, root_len, extra, step, stiffness, clear0, growth, values,
          origin, spacing, out):
    """Grow centrelines of ``out.shape[1]`` points spaced ``step`` under gravity (−z)."""
    for i in numba.prange(roots.shape[0]):
        px, py, pz = roots[i, 0], roots[i, 1], roots[i, 2]
        dx, dy, dz = dirs[i, 0], dirs[i, 1], dirs[i, 2]
        out[i, 0, 0], out[i, 0, 1], out[i, 0, 2] = px, py, pz
        for k in range(1, out.shape[1]):
            s = k * step
            rest = max(lengths[i] - s + step, 0.0)
            # Floor: tips lying on a surface still drape (a cantilever's tip would not bend).
            # Over the root region the strand keeps the follicle's direction, bent only to
            # hug the scalp: volume at the roots, and front hair swept to the sides instead
            # of sliding down the forehead onto the face.
            free = _smoothstep(s / root_len[i])
            turn = min(max(rest * rest / (2.0 * stiffness), 10.0) * step, 0.3) * free
            # rotate toward gravity g = (0, 0, -1) by ~turn·sin(angle): d += turn·(g - (g·d) d)
            dx, dy, dz = dx + turn * dz * dx, dy + turn * dz * dy, dz + turn * (dz * dz - 1.0)
            if free < 1.0:
                _, nx, ny, nz = sample_sdf(values, origin, spacing, px, py, pz)
                out_n = dx * nx + dy * ny + dz * nz
                if out_n > 0.0:
                    hug = min(_HUG_RATE * step * (1.0 - free), 1.0) * out_n
                    dx, dy, dz = dx - hug * nx, dy - hug * ny, dz - hug * nz
            nd = np.sqrt(dx * dx + dy * dy + dz * dz)
            dx, dy, dz = dx / nd, dy / nd, dz / nd
            c = (clear0 + extra[i] + growth * s) * _smoothstep(s / 0.012)
            qx, qy, qz = _step_outside(px, py, pz, dx, dy, dz, step, c, values, origin, spacing)
            dx, dy, dz = (qx - px) / step, (qy - py) / step, (qz - pz) / step
            nd = max(np.sqrt(dx * dx + dy * dy + dz * dz), 1e-12)
            dx, dy, dz = dx / nd, dy / nd, dz / nd
            px, py, pz = qx, qy, qz
            out[i, k, 0], out[i, k, 1], out[i, k, 2] = px, py, pz


@numba.njit(cache=True, parallel=True, fastmath=True)
def _add_style(centre, step, kind, amp, period, phase, plane, hand, ramp, values, origin,
               spacing, out):
    """Offset centrelines by a wave (kind 1) or helix (kind 2) in the frame (B, N):
    B = T × outward lies in the hair layer, N = B × T points away from the head."""
    n, m = centre.shape[0], centre.shape[1]
    for i in numba.prange(n):
        for k in range(m):
            a, b = max(k - 1, 0), min(k + 1, m - 1)
            tx = centre[i, b, 0] - centre[i, a, 0]
            ty = centre[i, b, 1] - centre[i, a, 1]
            tz = centre[i, b, 2] - centre[i, a, 2]
            nt = max(np.sqrt(tx * tx + ty * ty + tz * tz), 1e-12)
            tx, ty, tz = tx / nt, ty / nt, tz / nt
            _, ox, oy, oz = sample_sdf(values, origin, spacing, centre[i, k, 0],
                                       centre[i, k, 1], centre[i, k, 2])
            bx, by, bz = ty * oz - tz * oy, tz * ox - tx * oz, tx * oy - ty * ox
            nb = np.sqrt(bx * bx + by * by + bz * bz)
            if nb < 0.2:  # strand along the outward direction: any perpendicular will do
                bx, by, bz = 0.0, tz, -ty
                nb = max(np.sqrt(by * by + bz * bz), 1e-12)
            bx, by, bz = bx / nb, by / nb, bz / nb
            nx, ny, nz = by * tz - bz * ty, bz * tx - bx * tz, bx * ty - by * tx
            s = k * step
            r = amp[i] * _smoothstep(s / ramp[i])
            if kind == 1:
                w = r * np.sin(2 * np.pi * s / period[i] + phase[i])
                cb, cn = w * np.cos(plane[i]), w * np.sin(plane[i])
            else:
                th = hand[i] * 2 * np.pi * s / period[i] + phase[i]
                cb, cn = r * np.cos(th), r * np.sin(th)
            out[i, k, 0] = centre[i, k, 0] + cb * bx + cn * nx
            out[i, k, 1] = centre[i, k, 1] + cb * by + cn * ny
            out[i, k, 2] = centre[i, k, 2] + cb * bz + cn * nz


@numba.njit(cache=True, parallel=True, fastmath=True)
def _clump(p, leader, strength, lengths, step, out):
    for i in numba.prange(p.shape[0]):
        j = leader[i]
        for k in range(p.shape[1]):
            w = strength[i] * min(k * step / lengths[i], 1.0) ** 1.5
            for c in range(3):
                out[i, k, c] = (1 - w) * p[i, k, c] + w * p[j, k, c]
