"""The project's template head, for captures without a head scan.

The template is the synthetic mannequin of :mod:`dynhair.synth.head` — head and neck only
(no shoulders, no chessboard card or its pad), cut flat across the neck at
:data:`NECK_CUT_Z` — meshed at run time by marching cubes of the mannequin's own signed
distance function, so no binary is committed and the template can be re-meshed finer. Its
scalp is the mannequin's (:func:`dynhair.synth.head.scalp_mask`: cranium above the
hairline), its parting line the mannequin's centre parting.

Template coordinates are the mannequin's head coordinates: metres, z up, the face looks
toward −y, origin at the cranium centre. :func:`board_on_template` says where a chessboard
of any size would sit on the template's face (the mannequin's card placement), which is
what :mod:`dynhair.newcapture.head_fit` aligns to the board it finds in the images.

Examples
--------
>>> t = template_head(resolution=0.008)
>>> scalp_share = len(t.head.scalp_vertices) / len(t.head.vertices)
>>> bool(t.head.vertices[:, 2].min() >= NECK_CUT_Z - 1e-6), 0.2 < scalp_share < 0.6
(True, True)
>>> board_on_template((6, 4), 0.012).shape
(24, 3)
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..capture.head import Head

NECK_CUT_Z = -0.15        # template z of the flat cut across the neck (m)
CHIN_Z = -0.115           # below this the template is neck: it is not fitted to silhouettes
BOARD_CENTRE_Z = -0.012   # template z of the centre of a face-mounted chessboard (m)
_BOUNDS = (np.array([-0.10, -0.14, NECK_CUT_Z - 0.01]), np.array([0.10, 0.13, 0.14]))


@dataclass(frozen=True)
class TemplateHead:
    """The template mesh and which of its vertices are head (not neck).

    head : :class:`~dynhair.capture.head.Head` in template coordinates (scalp and parting
        line included).
    head_part : (V,) bool, vertices above the chin (:data:`CHIN_Z`), the part that is fitted
        to silhouettes and scored against a scanned head (a scan may have no neck).
    """

    head: Head
    head_part: np.ndarray


def _template_sdf(p):
    """Signed distance of the template (m, negative inside): the mannequin without its card
    pad, cut at :data:`NECK_CUT_Z`. p : (..., 3) float template coordinates."""
    from dynhair.synth.head import body_sdf

    p = np.asarray(p, np.float32)
    return np.maximum(body_sdf(p), NECK_CUT_Z - p[..., 2])


@lru_cache(maxsize=4)
def _mesh(resolution: float):
    from skimage.measure import marching_cubes

    lo, hi = _BOUNDS
    axes = [np.arange(lo[i], hi[i] + 1e-9, resolution) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    verts, faces, _, _ = marching_cubes(_template_sdf(grid), level=0.0,
                                        spacing=(resolution,) * 3, allow_degenerate=False)
    verts = (verts + lo).astype(np.float32)
    return verts, faces.astype(np.int64)


def template_head(resolution: float = 0.005) -> TemplateHead:
    """The template head meshed with cells of ``resolution`` metres (5 mm: about 6k vertices,
    0.3 s; deterministic).

    Returns
    -------
    TemplateHead
    """
    from dynhair.synth.head import _parting_line, scalp_mask

    if not 0.002 <= resolution <= 0.02:
        raise ValueError(f"resolution {resolution} m: use 2–20 mm")
    verts, faces = _mesh(float(resolution))
    head = Head(verts, faces, np.flatnonzero(scalp_mask(verts)), _parting_line())
    return TemplateHead(head, verts[:, 2] > CHIN_Z)


def board_on_template(inner_corners, square: float) -> np.ndarray:
    """Inner corners of a chessboard worn on the template's face, as the mannequin wears its
    card: flat, centred at z = :data:`BOARD_CENTRE_Z`, 3 mm in front of the nose, upright.

    Parameters
    ----------
    inner_corners : (cols, rows); square : side of one square (m).

    Returns
    -------
    (cols·rows, 3) float64 template coordinates, in the order of ``capture.json``'s
    ``chessboard.corners_head`` (row by row from the top, each row from −x to +x).
    """
    from dynhair.synth.head import _card_layout, _card_mesh

    cols, rows = (int(c) for c in inner_corners)
    if cols < 2 or rows < 2 or not 0.001 <= square <= 0.05:
        raise ValueError(f"board {cols}×{rows} inner corners of {square} m squares: need ≥ 2×2 "
                         "corners and squares of 1–50 mm")
    layout = _card_layout((cols, rows), square, BOARD_CENTRE_Z, border=0.75 * square)
    return np.asarray(_card_mesh(layout, (cols, rows), square)[3], np.float64)


def transform_head(head: Head, scale: float, R, t) -> Head:
    """The head mesh placed by ``X = scale · R @ X_template + t`` (R (3, 3), t (3,) m)."""
    R = np.asarray(R, np.float64).reshape(3, 3)
    v = float(scale) * (head.vertices.astype(np.float64) @ R.T) + np.asarray(t, np.float64)
    pl = head.parting_line.astype(np.float64)
    pl = float(scale) * (pl @ R.T) + np.asarray(t, np.float64) if len(pl) else pl
    return Head(v, head.faces, head.scalp_vertices, pl)
