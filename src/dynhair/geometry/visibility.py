"""Which strand points each camera sees, from geometry: the strands and the head mesh.

§4.2 collects motion paths only along the visible parts of a strand, "visibility from the
head mesh and the hair depth". :func:`hair_visibility` answers it for one view: the hair is
as deep as where it becomes half opaque, composited front to back as anti-aliased lines
(:func:`dynhair.geometry.raster.composite_segments`), else as deep as the head; a point no
deeper than that plus :data:`VISIBILITY_TOLERANCE_M` is seen (:func:`project_visible`).
The definition lives here, below the algorithms and the synthetic renderer alike: the
renderer's ground-truth visibility (:mod:`dynhair.synth.render`) uses the same
:func:`project_visible` and tolerance, so real captures and synthetic ones get one rule.
:func:`strand_visibility` does every view of a frame, in the ``(V, N, K)`` layout
:func:`dynhair.predict.predict.predict_strands` takes.

Examples
--------
>>> import numpy as np
>>> from dynhair.capture import Camera
>>> cam = Camera.look_at([0, -1.0, 0], [0, 0, 0], [0, 0, 1], 160, 120, 40.0)
>>> front = np.stack([np.zeros(9), np.full(9, -0.2), np.linspace(0.03, -0.03, 9)], 1)
>>> strands = np.stack([front, front + [0, 0.05, 0]])       # one 5 cm behind the other
>>> hair_visibility(cam, strands, strand_width_m=0.008).all(axis=1).tolist()  # 2 px wide
[True, False]
>>> hair_visibility(cam, strands).all(axis=1).tolist()      # one thin fibre hides nothing
[True, True]
"""

from __future__ import annotations

import numpy as np

from dynhair.geometry import raster
from dynhair.geometry.projection import project_points

__all__ = ["FIBRE_OPACITY", "FIBRE_WIDTH_M", "FIBRE_WIDTH_SCALE", "STRAND_WIDTH_M",
           "VISIBILITY_TOLERANCE_M", "hair_visibility", "project_visible", "strand_visibility"]

# Visibility slack (metres) for project_visible: a pixel is ~1 mm wide at 0.8 m; hair
# points lie on strands that are themselves what the depth buffer recorded, up to the
# linear depth interpolation along a 1–2 cm segment and the half-opacity depth of a
# wisp a few fibres thick. 3 mm accepts those and still rejects a strand one layer behind.
VISIBILITY_TOLERANCE_M = 0.003

# The fibre that the synthetic renderer draws (dynhair.synth.render.RenderParams takes its
# defaults from here): 70 µm wide, drawn 3× wide (a fibre is thinner than a pixel), 0.9 opaque.
FIBRE_WIDTH_M = 7e-5
FIBRE_WIDTH_SCALE = 3.0
FIBRE_OPACITY = 0.9
STRAND_WIDTH_M = 2.1e-4         # FIBRE_WIDTH_M × FIBRE_WIDTH_SCALE: one fibre as drawn


def hair_visibility(camera, strands, head_vertices=None, head_faces=None,
                    tolerance_m: float = VISIBILITY_TOLERANCE_M,
                    strand_width_m: float = STRAND_WIDTH_M,
                    opacity: float = FIBRE_OPACITY, fibres_per_strand: float = 1.0
                    ) -> np.ndarray:
    """Which strand points a camera sees, from geometry alone (for captures without GT
    visibility, e.g. ones rendered by another program, and for reconstructed strands).

    The same definition as the synthetic renderer's GT visibility
    (:func:`project_visible` over the renderer's depth): the hair's depth at a pixel is where the
    strands, composited front to back as anti-aliased lines ``strand_width_m`` wide and
    ``opacity`` opaque (:func:`dynhair.geometry.raster.composite_segments`), become half opaque
    — else the head mesh's depth — and a point is visible when it projects inside the
    image, in front of the camera, no deeper than that plus ``tolerance_m``. So a point
    under a veil of a few fibres is visible and one under a layer of hair is not; one thin
    strand does not hide what is behind it. (A single-sample z-buffer of the centre lines,
    where any fibre hides everything behind it, saw 8 % of the points of a synthetic wind
    capture whose GT says 31 %.)

    Parameters
    ----------
    camera : Camera.
    strands : (N, K, 3) float, world metres, one frame.
    head_vertices : (V, 3) float world metres, head_faces : (F, 3) int; or None (no head).
    tolerance_m : float, depth slack in metres.
    strand_width_m : float, the width each strand covers, metres (default: the synthetic
        renderer's fibre, 70 µm drawn 3× wide). Reconstructed strands that stand for
        several fibres each cover proportionally more.
    opacity : float in [0, 1], opacity of one strand.
    fibres_per_strand : float >= 1, how many fibres of the hair each strand stands for
        (a subset of the roots, or reconstructed strands: the fibres of the head / N): the
        strand is drawn that many times ``strand_width_m`` wide, so that it covers the
        image area its fibres cover (the same opaque area, spread over a band instead of
        scattered fibres). 1: one fibre per strand.

    Returns
    -------
    (N, K) bool.
    """
    if not fibres_per_strand >= 1:
        raise ValueError(f"fibres_per_strand must be >= 1, got {fibres_per_strand}")
    strand_width_m = strand_width_m * float(fibres_per_strand)
    s = np.asarray(strands, np.float32)
    if s.ndim != 3 or s.shape[2] != 3:
        raise ValueError(f"strands must be (N, K, 3) world metres, got {s.shape}")
    if not (strand_width_m >= 0 and 0 <= opacity <= 1):
        raise ValueError(f"strand_width_m must be >= 0 metres and opacity in [0, 1], got "
                         f"{strand_width_m}, {opacity}")
    n, k = s.shape[:2]
    h, w = camera.height, camera.width
    args = (camera.R.astype(np.float64), camera.t.astype(np.float64),
            camera.K.astype(np.float64), camera.dist.astype(np.float64), 0.0, 0.0)
    zbuf = np.full((h, w), np.inf, np.float32)
    if head_vertices is not None and len(head_faces):
        huv, hz = project_points(np.asarray(head_vertices, np.float32), *args)
        zbuf, _, _ = raster.rasterize_triangles(huv, hz, np.asarray(head_faces, np.int64), w, h)
    uv, z = project_points(s.reshape(-1, 3), *args)
    focal = 0.5 * (camera.K[0, 0] + camera.K[1, 1])
    _, _, hair_depth = raster.composite_segments(
        uv, z, np.zeros((n * k, 3), np.float32), n, k, zbuf, strand_width_m * focal, opacity,
        record_depth=True)
    _, visible = project_visible(camera, s.reshape(-1, 3), np.minimum(hair_depth, zbuf),
                                 tolerance_m)
    return visible.reshape(n, k)


def strand_visibility(cameras, strands, head_vertices=None, head_faces=None,
                      hair_fibres: float | None = None, **options) -> np.ndarray:
    """:func:`hair_visibility` in every view: the ``visibility`` of
    :func:`dynhair.predict.predict.predict_strands`.

    Parameters
    ----------
    cameras : sequence of V Cameras (or ``{view: Camera}``, in its order).
    strands : (N, K, 3) float, world metres, one frame.
    head_vertices, head_faces : the head mesh at that frame (world metres), or None.
    hair_fibres : float or None, how many fibres the whole hair has: with N < hair_fibres
        strands, each occludes as ``hair_fibres / N`` fibres (``fibres_per_strand`` of
        :func:`hair_visibility`). None: each strand is one fibre.
    **options : ``tolerance_m``, ``strand_width_m``, ``opacity``, ``fibres_per_strand`` of
        :func:`hair_visibility`.

    Returns
    -------
    (V, N, K) bool.
    """
    cams = list(cameras.values()) if isinstance(cameras, dict) else list(cameras)
    if hair_fibres is not None:
        if "fibres_per_strand" in options:
            raise ValueError("give hair_fibres or fibres_per_strand, not both")
        n = max(int(np.shape(strands)[0]), 1)
        options["fibres_per_strand"] = max(float(hair_fibres) / n, 1.0)
    return np.stack([hair_visibility(c, strands, head_vertices, head_faces, **options)
                     for c in cams]) if cams else np.zeros((0,) + np.shape(strands)[:2], bool)


def project_visible(camera, points, depth, tolerance_m: float = VISIBILITY_TOLERANCE_M):
    """Project points and say which of them the camera sees.

    A point is visible when it is in front of the camera, inside the image, and no deeper
    than ``depth`` at its (nearest) pixel plus ``tolerance_m``. ``depth`` is
    :attr:`RenderResult.depth`: the head, or the depth where the hair in front of it has
    become half opaque — so a point on the outermost hair (which *is* the recorded
    surface) counts visible, a point under a thin veil of a few fibres counts visible, and
    a point under a thick layer of hair or behind the head does not.

    Parameters
    ----------
    camera : Camera.
    points : (P, 3) float world metres (e.g. ground-truth strand points of the frame).
    depth : (H, W) float32, camera z in metres (``inf`` = nothing there).
    tolerance_m : float, depth slack in metres (default 3 mm; see
        ``VISIBILITY_TOLERANCE_M``).

    Returns
    -------
    uv : (P, 2) float32 pixels; visible : (P,) bool.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    depth = np.asarray(depth)
    if depth.shape != (camera.height, camera.width):
        raise ValueError(f"depth must be (H, W) = ({camera.height}, {camera.width}) for this "
                         f"camera, got {depth.shape}")
    uv, z = camera.project(pts)
    ok = (z > raster.NEAR) & camera.in_image(uv)
    px = np.clip(np.rint(uv[:, 0]), 0, camera.width - 1).astype(np.int64)
    py = np.clip(np.rint(uv[:, 1]), 0, camera.height - 1).astype(np.int64)
    visible = ok & (z <= depth[py, px] + tolerance_m)
    return uv.astype(np.float32), visible
