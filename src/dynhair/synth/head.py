"""A synthetic mannequin: head, neck and shoulders, scalp, parting line and chessboard card.

The body is one analytic signed distance function — a polynomial smooth union of
ellipsoids and capsules (cranium, face, jaw, nose, ears, neck, shoulders, upper torso)
with the torso cut flat at the bottom — so the rendered mesh and the collision grid come
from the same surface:

* the mesh is ``skimage.measure.marching_cubes`` of the SDF on a grid that is fine
  around the head and coarser over the torso (separable, so marching cubes still works
  on index coordinates and we map vertices back through each axis);
* ``sdf`` is an :class:`~dynhair.synth.sdf.SDFGrid` sampled from the same function.

Like the paper's dummy head, a printed chessboard card (white border, 7 × 5 black/white
squares, ``inner_corners = (6, 4)``) is fixed flat in front of the face. The card is a
set of separate quads; behind it a slightly smaller pad, part of the SDF and of the skin
mesh, holds it 1.5 mm off the skin so the two never z-fight and hair collides with it.

Head coordinates: metres, z up, the face looks toward −y, origin at the cranium centre
(as ``/work/shared/data/blender_dev``). Sizes are an adult's: 15 cm wide, 20 cm deep,
23 cm chin to crown, 46 cm across the shoulders.

Examples
--------
>>> head = make_head(resolution=0.008, sdf_spacing=0.008)
>>> head.faces.shape[1], head.chessboard_corners.shape
(3, (24, 3))
>>> bool(head.sdf.query(head.chessboard_corners)[0].min() > 0)  # the card is outside the pad
True
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from dynhair.synth.sdf import SDFGrid

SKIN_ALBEDO = (0.56, 0.38, 0.29)     # linear RGB, light skin
CARD_WHITE = (0.85, 0.85, 0.85)
CARD_BLACK = (0.03, 0.03, 0.03)
_CRANIUM_CENTRE = np.array([0.0, 0.008, 0.015])
_BODY_BOTTOM = -0.44                 # z of the flat cut through the torso (m)
_CARD_GAP = 0.0015                   # card in front of its pad (m)


@dataclass(frozen=True)
class HeadModel:
    """A head mesh with its scalp, parting line, chessboard card and collision SDF.

    Attributes
    ----------
    vertices : (V, 3) float32, head coordinates (metres).
    faces : (F, 3) int32, counter-clockwise seen from outside (normals point outward).
        ``faces[:num_skin_faces]`` is the closed skin surface, the rest are the card.
    face_albedo : (F, 3) float32, linear RGB in [0, 1] (skin; card squares black/white).
    scalp_vertices : (S,) int64, indices of the skin vertices that grow hair.
    parting_line : (L, 3) float32, polyline on the scalp from the front hairline backwards.
    chessboard_inner_corners : (cols, rows) = (6, 4).
    chessboard_square : float, square side (metres).
    chessboard_corners : (cols * rows, 3) float32, inner corners in head coordinates in
        the order ``cv2.findChessboardCorners`` reports them in an upright front view:
        row by row from the top row down, each row from image left (−x) to right (+x).
    sdf : SDFGrid, head + neck + shoulders + card pad (head coordinates).
    num_skin_faces : int, number of leading faces that are skin.
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_albedo: np.ndarray
    scalp_vertices: np.ndarray
    parting_line: np.ndarray
    chessboard_inner_corners: tuple
    chessboard_square: float
    chessboard_corners: np.ndarray
    sdf: SDFGrid
    num_skin_faces: int = 0


# ------------------------------------------------------------------ SDF primitives
# Scalar numba versions: the SDF is evaluated on a few million grid points per head, and
# numpy temporaries for ~15 primitives cost seconds where a fused kernel costs tens of ms.
@numba.njit(cache=True, fastmath=True)
def _ellipsoid(x, y, z, cx, cy, cz, rx, ry, rz):
    """Approximate ellipsoid distance (Quílez): exact on the surface, a bound near it."""
    qx, qy, qz = (x - cx) / rx, (y - cy) / ry, (z - cz) / rz
    k0 = np.sqrt(qx * qx + qy * qy + qz * qz)
    k1 = np.sqrt((qx / rx) ** 2 + (qy / ry) ** 2 + (qz / rz) ** 2)
    return k0 * (k0 - 1.0) / max(k1, 1e-9)


@numba.njit(cache=True, fastmath=True)
def _capsule(x, y, z, ax, ay, az, bx, by, bz, radius):
    px, py, pz = x - ax, y - ay, z - az
    ex, ey, ez = bx - ax, by - ay, bz - az
    h = min(max((px * ex + py * ey + pz * ez) / (ex * ex + ey * ey + ez * ez), 0.0), 1.0)
    dx, dy, dz = px - h * ex, py - h * ey, pz - h * ez
    return np.sqrt(dx * dx + dy * dy + dz * dz) - radius


@numba.njit(cache=True, fastmath=True)
def _round_box(x, y, z, cx, cy, cz, hx, hy, hz, radius):
    qx = abs(x - cx) - (hx - radius)
    qy = abs(y - cy) - (hy - radius)
    qz = abs(z - cz) - (hz - radius)
    ox, oy, oz = max(qx, 0.0), max(qy, 0.0), max(qz, 0.0)
    return np.sqrt(ox * ox + oy * oy + oz * oz) + min(max(qx, max(qy, qz)), 0.0) - radius


@numba.njit(cache=True, fastmath=True)
def _smooth_union(a, b, k):
    """Polynomial smooth minimum: blends two distances over a band of width ``k`` (m)."""
    h = max(k - abs(a - b), 0.0) / k
    return min(a, b) - h * h * (0.25 * k)


@numba.njit(cache=True, fastmath=True)
def _cranium(x, y, z):
    return _ellipsoid(x, y, z, 0.0, 0.008, 0.015, 0.075, 0.098, 0.100)


@numba.njit(cache=True, fastmath=True)
def _head_point(x, y, z):
    """Distance of the head alone: cranium, face, jaw, nose, ears."""
    d = _cranium(x, y, z)
    d = _smooth_union(d, _ellipsoid(x, y, z, 0.0, -0.030, -0.045, 0.060, 0.066, 0.070), 0.030)
    d = _smooth_union(d, _ellipsoid(x, y, z, 0.0, -0.052, -0.088, 0.032, 0.036, 0.028), 0.020)
    d = _smooth_union(d, _capsule(x, y, z, 0.0, -0.088, 0.002, 0.0, -0.100, -0.028, 0.008),
                      0.010)
    for side in (-1.0, 1.0):
        ear = _ellipsoid(x, y, z, side * 0.074, 0.012, -0.008, 0.012, 0.022, 0.030)
        d = _smooth_union(d, ear, 0.008)
    return d


@numba.njit(cache=True, fastmath=True)
def _body_point(x, y, z, bottom):
    """Distance of neck, shoulders and upper torso, cut flat at z = ``bottom``."""
    d = _capsule(x, y, z, 0.0, 0.012, -0.050, 0.0, 0.020, -0.240, 0.056)
    sh = min(_capsule(x, y, z, 0.0, 0.022, -0.232, -0.170, 0.026, -0.262, 0.060),
             _capsule(x, y, z, 0.0, 0.022, -0.232, 0.170, 0.026, -0.262, 0.060))
    sh = _smooth_union(sh, _ellipsoid(x, y, z, 0.0, 0.026, -0.370, 0.190, 0.110, 0.170), 0.050)
    d = _smooth_union(d, sh, 0.040)
    return max(d, bottom - z)


@numba.njit(cache=True, parallel=True, fastmath=True)
def _sdf_many(p, part, pad, out):
    for i in numba.prange(p.shape[0]):
        x, y, z = p[i, 0], p[i, 1], p[i, 2]
        if part == 1:
            d = _head_point(x, y, z)
        elif part == 2:
            d = _cranium(x, y, z)
        else:
            d = _smooth_union(_head_point(x, y, z), _body_point(x, y, z, _BODY_BOTTOM), 0.035)
            if pad[3] > 0:
                d = min(d, _round_box(x, y, z, pad[0], pad[1], pad[2], pad[3], pad[4], pad[5],
                                      0.003))
        out[i] = d


def _evaluate(p, part, card=None):
    p = np.asarray(p, np.float64)
    flat = np.ascontiguousarray(p.reshape(-1, 3))
    pad = np.zeros(6)
    if card is not None:
        pad[:] = (0.0, 0.5 * (card["pad_front"] + card["pad_back"]), card["z"],
                  card["half_w"] - 0.004, 0.5 * (card["pad_back"] - card["pad_front"]),
                  card["half_h"] - 0.004)
    out = np.empty(len(flat), np.float64)
    _sdf_many(flat, part, pad, out)
    return out.reshape(p.shape[:-1]).astype(np.float32)


def body_sdf(p, card=None):
    """Signed distance of the mannequin (negative inside), metres.

    Parameters
    ----------
    p : (..., 3) float, head coordinates (metres).
    card : dict from :func:`_card_layout` or None; when given, the card's pad is included.

    Returns
    -------
    (...) float32 distances (a lower bound of the true distance inside blend regions).
    """
    return _evaluate(p, 0, card)


def _head_parts(p):
    return _evaluate(p, 1)


def _cranium_sdf(p):
    return _evaluate(p, 2)


# ------------------------------------------------------------------ card
def _card_layout(inner_corners, square, centre_z, border):
    """Card geometry: plane y from a sphere-trace of the face over the card's footprint."""
    cols, rows = inner_corners
    half_w = 0.5 * (cols + 1) * square + border
    half_h = 0.5 * (rows + 1) * square + border
    # Sphere-trace rays along +y over the footprint; the smooth-union SDF is a lower bound,
    # so tracing never overshoots the surface.
    gx, gz = np.meshgrid(np.linspace(-half_w, half_w, 41), np.linspace(-half_h, half_h, 31))
    gz = gz + centre_z
    y = np.full(gx.shape, -0.30)
    for _ in range(48):
        y = y + np.maximum(_head_parts(np.stack([gx, y, gz], -1)), 0.0)
    y_face = float(y.min())
    plane = y_face - 0.003  # card plane 3 mm in front of the most forward skin (nose)
    return {"half_w": half_w, "half_h": half_h, "z": centre_z, "y": plane,
            "pad_front": plane + _CARD_GAP, "pad_back": y_face + 0.03}


def _card_mesh(layout, inner_corners, square):
    """Quads of the card (border strips and squares), normals toward −y.

    Returns vertices (V, 3), faces (F, 3), albedo (F, 3), corners (cols*rows, 3).
    """
    cols, rows = inner_corners
    y, zc = layout["y"], layout["z"]
    x_in = (np.arange(cols + 2) - 0.5 * (cols + 1)) * square          # square edges in x
    z_in = zc + (0.5 * (rows + 1) - np.arange(rows + 2)) * square     # edges in z, top down
    hw, hh = layout["half_w"], layout["half_h"]
    quads, colours = [], []

    def quad(x0, x1, z_top, z_bot, colour):
        quads.append([[x0, y, z_top], [x1, y, z_top], [x1, y, z_bot], [x0, y, z_bot]])
        colours.append(colour)

    for j in range(rows + 1):
        for i in range(cols + 1):
            colour = CARD_BLACK if (i + j) % 2 == 0 else CARD_WHITE
            quad(x_in[i], x_in[i + 1], z_in[j], z_in[j + 1], colour)
    quad(-hw, hw, zc + hh, z_in[0], CARD_WHITE)                        # top strip
    quad(-hw, hw, z_in[-1], zc - hh, CARD_WHITE)                       # bottom strip
    quad(-hw, x_in[0], z_in[0], z_in[-1], CARD_WHITE)                  # left strip
    quad(x_in[-1], hw, z_in[0], z_in[-1], CARD_WHITE)                  # right strip
    v = np.asarray(quads, np.float64).reshape(-1, 3)
    base = 4 * np.arange(len(quads))[:, None]
    # Seen from −y (x right, z up) the corners above go clockwise; reverse so the
    # outward normal (right-hand rule) points toward −y.
    faces = np.concatenate([base + [0, 3, 2], base + [0, 2, 1]])
    albedo = np.concatenate([colours, colours])
    cx, cz = np.meshgrid(x_in[1:-1], z_in[1:-1])                        # row-major, top first
    corners = np.stack([cx.ravel(), np.full(cx.size, y), cz.ravel()], 1)
    return v, faces, albedo, corners


# ------------------------------------------------------------------ scalp and parting
def _hairline_elevation(azimuth):
    """Lowest elevation (rad, about the cranium centre) of the scalp for |azimuth| (rad).

    Azimuth 0 is the forehead, π the back; knots: forehead, temple, above the ear, behind
    the ear, nape.
    """
    knots = np.radians([0, 40, 75, 100, 125, 180])
    elev = np.radians([33, 26, 14, 5, -32, -44])
    return np.interp(np.abs(azimuth), knots, elev)


def _spherical(points):
    q = np.asarray(points, np.float64) - _CRANIUM_CENTRE
    azimuth = np.arctan2(q[:, 0], -q[:, 1])
    elevation = np.arctan2(q[:, 2], np.hypot(q[:, 0], q[:, 1]))
    return azimuth, elevation


def scalp_mask(vertices) -> np.ndarray:
    """(V,) bool: vertices on the cranium above the hairline (not ears, face, neck).

    Parameters
    ----------
    vertices : (V, 3) float, head coordinates of :func:`make_head`'s mannequin.
    """
    v = np.asarray(vertices, np.float32)
    azimuth, elevation = _spherical(v)
    on_cranium = np.abs(_cranium_sdf(v)) < 0.004
    return on_cranium & (elevation >= _hairline_elevation(azimuth))


def _surface_along(directions, sdf, r_max=0.2):
    """Surface points on rays from the cranium centre (bisection on the analytic SDF)."""
    lo = np.zeros(len(directions))
    hi = np.full(len(directions), r_max)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        inside = sdf(_CRANIUM_CENTRE + mid[:, None] * directions) < 0
        lo = np.where(inside, mid, lo)
        hi = np.where(inside, hi, mid)
    return _CRANIUM_CENTRE + 0.5 * (lo + hi)[:, None] * directions


def _parting_line(num_points=16):
    """Centre parting on x = 0 from the front hairline over the top to behind the crown."""
    start = _hairline_elevation(0.0)
    psi = np.linspace(start, np.radians(118), num_points)   # angle from the forward axis
    directions = np.stack([np.zeros_like(psi), -np.cos(psi), np.sin(psi)], 1)
    return _surface_along(directions, _head_parts)


# ------------------------------------------------------------------ meshing
def _axis(lo, hi, fine_lo, fine_hi, fine, coarse):
    """Monotone axis samples: step ``fine`` over [fine_lo, fine_hi], ``coarse`` beyond."""
    middle = fine_lo + fine * np.arange(round((fine_hi - fine_lo) / fine) + 1)
    below = fine_lo - coarse * np.arange(np.ceil((fine_lo - lo) / coarse), 0, -1)
    above = middle[-1] + coarse * np.arange(1, np.ceil((hi - middle[-1]) / coarse) + 1)
    return np.concatenate([below, middle, above])


def _marching_cubes(sdf, resolution):
    from skimage.measure import marching_cubes

    # The torso is a large smooth shape: 4× coarser cells there keep the mesh small.
    coarse = 4.0 * resolution
    ax = [_axis(-0.27, 0.27, -0.096, 0.096, resolution, coarse),
          np.arange(-0.15, 0.19 + 1e-9, resolution),
          _axis(-0.47, 0.15, -0.14, 0.15, resolution, coarse)]
    grid = np.stack(np.meshgrid(*ax, indexing="ij"), axis=-1).astype(np.float32)
    values = sdf(grid)
    idx, faces, _, _ = marching_cubes(values, level=0.0, allow_degenerate=False)
    verts = np.stack([np.interp(idx[:, i], np.arange(len(a)), a) for i, a in enumerate(ax)], 1)
    return verts.astype(np.float32), faces.astype(np.int32)


def make_head(resolution: float = 0.0045, sdf_spacing: float = 0.004, seed: int = 0,
              card_centre_z: float = -0.012, chessboard_square: float = 0.012,
              chessboard_inner_corners=(6, 4)) -> HeadModel:
    """Build the mannequin.

    Parameters
    ----------
    resolution : float, marching-cubes cell size around the head (metres); the torso
        uses 4× that. 4.5 mm gives about 34k faces.
    sdf_spacing : float, collision grid spacing (metres).
    seed : int, seeds a ±3 % per-face variation of the skin albedo (so the skin is not
        perfectly flat in renders); the geometry does not depend on it.
    card_centre_z : float, height of the card centre (metres, head coordinates).
    chessboard_square : float, side of one square (metres).
    chessboard_inner_corners : (cols, rows) inner corners; both even keeps OpenCV's
        reported order unambiguous (it flips the board so the first row is on top).

    Returns
    -------
    HeadModel
    """
    cols, rows = (int(c) for c in chessboard_inner_corners)
    if cols < 2 or rows < 2:
        raise ValueError(f"chessboard_inner_corners must be ≥ (2, 2), got {chessboard_inner_corners}")
    if not 0.001 <= resolution <= 0.02 or not 0.001 <= sdf_spacing <= 0.02:
        raise ValueError("resolution and sdf_spacing must be between 1 mm and 20 mm "
                         f"(got {resolution}, {sdf_spacing})")
    card = _card_layout((cols, rows), chessboard_square, card_centre_z,
                        border=0.75 * chessboard_square)

    def sdf(p):
        return body_sdf(p, card)

    skin_v, skin_f = _marching_cubes(sdf, resolution)
    card_v, card_f, card_albedo, corners = _card_mesh(card, (cols, rows), chessboard_square)
    vertices = np.concatenate([skin_v, card_v.astype(np.float32)])
    faces = np.concatenate([skin_f, card_f + len(skin_v)]).astype(np.int32)
    rng = np.random.default_rng(seed)
    skin = np.asarray(SKIN_ALBEDO, np.float32) * rng.uniform(0.97, 1.03, (len(skin_f), 1))
    albedo = np.concatenate([skin, card_albedo]).astype(np.float32)
    scalp = np.flatnonzero(scalp_mask(skin_v)).astype(np.int64)
    grid = SDFGrid.from_function(sdf, lo=[-0.28, -0.17, -0.47], hi=[0.28, 0.21, 0.16],
                                 spacing=sdf_spacing)
    return HeadModel(vertices=vertices, faces=faces, face_albedo=np.clip(albedo, 0, 1),
                     scalp_vertices=scalp, parting_line=_parting_line().astype(np.float32),
                     chessboard_inner_corners=(cols, rows),
                     chessboard_square=float(chessboard_square),
                     chessboard_corners=corners.astype(np.float32), sdf=grid,
                     num_skin_faces=len(skin_f))
