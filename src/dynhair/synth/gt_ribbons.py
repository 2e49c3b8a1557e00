"""Directed ribbons from the ground truth: the stand-in for §3 while it is being built.

The ribbons §3 will reconstruct are the hair two or more views see, in short directed pieces,
a little off in position. :func:`gt_ribbons` makes exactly that from a frame's GT strands and
their visibility, so §5 can be developed and its ceiling measured (issue 17, ``--ribbons gt``):

* each GT strand is resampled every ``spacing_m`` (1 mm) along its arc length;
* a sample is seen where the GT vertex nearest to it along the strand is seen by at least
  ``min_views`` views (2);
* the seen runs are cut into pieces ``piece_m`` (3 cm) long, each run's cuts shifted by a
  random phase so they do not line up across strands; pieces shorter than ``min_piece_m``
  are dropped;
* each piece is moved by a smooth random offset: independent Gaussian offsets (RMS
  ``noise_m`` = 1 mm) at its two ends, linearly blended along it. The position error is
  ~1 mm while the tangents stay within a few degrees of the truth and every piece keeps the
  strand's direction of growth (root → tip): no direction errors;
* pieces whose midpoints share a ``ribbon_m`` (1 cm) cell form one ribbon (their ``ribbon``
  id), as a §3 ribbon groups the isocurves of neighbouring hair; ``ribbon_m = 0``: one
  ribbon per piece. Confidence is 1 everywhere.

The result has the on-disk format of the real ribbons, ``RUN/ribbons/f<frame:04d>/ribbons.npz``
with ``points (P, 3) float32``, ``offsets (C+1,) int64`` (each piece root → tip),
``ribbon (C,) int32`` and ``confidence (P,) float32`` (written with :func:`dynhair.static.ribbons.write_ribbons`).

Examples
--------
>>> rng = np.random.default_rng(0)
>>> s = np.stack([np.zeros(11), np.zeros(11), np.linspace(0, -0.1, 11)], 1)[None]  # 10 cm
>>> seen = np.array([[3, 3, 3, 3, 3, 0, 0, 0, 0, 0, 0]])      # the root half, by 3 views
>>> p, o, r, c = gt_ribbons(s, seen, rng, noise_m=0.0)
>>> bool(p[:, 2].min() > -0.056), bool(np.all(np.diff(p[:, 2]) <= 0))   # seen part, root → tip
(True, True)
"""

from __future__ import annotations

import numpy as np

__all__ = ["gt_ribbons", "views_seeing"]


def _resample_with_vertex(strands, spacing):
    """Every strand sampled each ``spacing`` metres: points, strand id, nearest vertex, arc."""
    s = np.asarray(strands, np.float64)
    n, k = s.shape[:2]
    seg = np.linalg.norm(np.diff(s, axis=1), axis=2)                      # (N, K-1)
    cum = np.concatenate([np.zeros((n, 1)), np.cumsum(seg, 1)], 1)        # (N, K)
    length = cum[:, -1]
    count = np.floor(length / spacing + 1e-9).astype(np.int64) + 1
    sid = np.repeat(np.arange(n), count)
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    arc = (np.arange(count.sum()) - start[sid]) * spacing
    # Segment of each sample: search the strand's cumulative arc (global, strands stacked).
    span = length.max() + 1.0 if n else 1.0
    glob = (cum + np.arange(n)[:, None] * span).ravel()
    j = np.searchsorted(glob, arc + sid * span, side="right") - 1 - sid * k
    j = np.clip(j, 0, max(k - 2, 0))
    c0 = cum[sid, j]
    c1 = cum[sid, np.minimum(j + 1, k - 1)]
    w = np.where(c1 > c0, (arc - c0) / np.where(c1 > c0, c1 - c0, 1.0), 0.0)
    w = np.clip(w, 0.0, 1.0)
    pts = s[sid, j] + w[:, None] * (s[sid, np.minimum(j + 1, k - 1)] - s[sid, j])
    nearest = np.minimum(j + (w >= 0.5), k - 1)
    return pts, sid, nearest, arc


def gt_ribbons(strands, seen_by, rng, piece_m: float = 0.03, noise_m: float = 0.001, *,
               spacing_m: float = 0.001, min_views: int = 2, min_piece_m: float = 0.005,
               ribbon_m: float = 0.01):
    """Directed ribbon pieces from one frame's GT strands: the parts ≥ ``min_views`` views see.

    Parameters
    ----------
    strands : (N, K, 3) float array
        GT strands of the frame, world metres, root first.
    seen_by : (N, K) int array
        How many views see each GT point (the sum over views of the GT visibility).
    rng : numpy.random.Generator
        Source of the cut phases and the noise.
    piece_m : float
        Piece length, metres (a few cm).
    noise_m : float
        RMS position error, metres (smooth along each piece, see the module notes).
    spacing_m : float
        Point spacing of the pieces, metres.
    min_views : int
        Views that must see a point for it to be part of a ribbon.
    min_piece_m : float
        Shorter pieces (the ends of short seen runs) are dropped, metres.
    ribbon_m : float
        Cell size grouping pieces into ribbons, metres (0: one ribbon per piece).

    Returns
    -------
    points : (P, 3) float32
        World metres.
    offsets : (C+1,) int64
        Piece ``c`` is ``points[offsets[c]:offsets[c+1]]``, root → tip.
    ribbon : (C,) int32
        Ribbon id of each piece (0 … R−1).
    confidence : (P,) float32
        1 everywhere.

    References
    ----------
    Issue 17 (the ``--ribbons gt`` stand-in for the directed ribbons of Xu et al. 2014 §3).
    """
    s = np.asarray(strands, np.float64)
    if s.ndim != 3 or s.shape[2] != 3:
        raise ValueError(f"strands must be (N, K, 3) world metres, got {s.shape}")
    seen = np.asarray(seen_by)
    if seen.shape != s.shape[:2]:
        raise ValueError(f"seen_by {seen.shape} must be (N, K) = {s.shape[:2]}")
    if not (piece_m > 0 and spacing_m > 0 and noise_m >= 0):
        raise ValueError(f"need piece_m > 0, spacing_m > 0, noise_m >= 0; got {piece_m}, "
                         f"{spacing_m}, {noise_m}")
    empty = (np.zeros((0, 3), np.float32), np.zeros(1, np.int64), np.zeros(0, np.int32),
             np.zeros(0, np.float32))
    if s.shape[0] == 0 or s.shape[1] < 2:
        return empty
    pts, sid, nearest, _ = _resample_with_vertex(s, spacing_m)
    vis = seen[sid, nearest] >= min_views
    pts, sid = pts[vis], sid[vis]
    orig = np.flatnonzero(vis)
    if len(pts) == 0:
        return empty
    # Runs: consecutive seen samples of one strand.
    new_run = np.ones(len(pts), bool)
    new_run[1:] = (sid[1:] != sid[:-1]) | (orig[1:] != orig[:-1] + 1)
    run = np.cumsum(new_run) - 1
    run_start = np.flatnonzero(new_run)
    pos = (np.arange(len(pts)) - run_start[run]) * spacing_m
    phase = rng.uniform(0.0, piece_m, run[-1] + 1)
    piece_key = np.floor((pos + phase[run]) / piece_m).astype(np.int64)
    new_piece = new_run.copy()
    new_piece[1:] |= piece_key[1:] != piece_key[:-1]
    piece = np.cumsum(new_piece) - 1
    counts = np.bincount(piece)
    keep_piece = (counts - 1) * spacing_m >= min_piece_m - 1e-12
    keep = keep_piece[piece]
    pts, piece = pts[keep], piece[keep]
    if len(pts) == 0:
        return empty
    remap = np.cumsum(keep_piece) - 1
    piece = remap[piece]
    c = int(piece[-1]) + 1
    counts = np.bincount(piece, minlength=c)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    if noise_m > 0:
        sigma = noise_m / np.sqrt(3.0)
        a = rng.normal(0.0, sigma, (c, 3))
        b = rng.normal(0.0, sigma, (c, 3))
        u = (np.arange(len(pts)) - offsets[piece]) / np.maximum(counts[piece] - 1, 1)
        pts = pts + (1 - u)[:, None] * a[piece] + u[:, None] * b[piece]
    if ribbon_m > 0:
        mid = 0.5 * (pts[offsets[:-1]] + pts[offsets[1:] - 1])
        cell = np.floor(mid / ribbon_m).astype(np.int64)
        _, ribbon = np.unique(cell, axis=0, return_inverse=True)
        ribbon = ribbon.reshape(-1)
    else:
        ribbon = np.arange(c)
    return (pts.astype(np.float32), offsets, ribbon.astype(np.int32),
            np.ones(len(pts), np.float32))


def views_seeing(capture, frame: int, strands=None) -> np.ndarray:
    """How many views see each GT strand point at ``frame`` → (N, K) int16.

    Synthetic captures carry the GT visibility (``gt/visibility/<view>.npz``); for others
    (e.g. the Blender captures) it is computed from the GT strands and the head mesh with
    :func:`dynhair.geometry.visibility.hair_visibility`, the renderer's definition.

    Parameters
    ----------
    capture : dynhair.capture.Capture
        A capture with ground truth.
    frame : int
        Frame number.
    strands : (N, K, 3) float array, optional
        The GT strands of that frame, if already loaded.
    """
    from ..capture import has_gt_visibility, read_gt_visibility
    from ..geometry.visibility import hair_visibility

    if strands is None:
        strands = capture.load_ground_truth(frame, frame + 1)[0]
    count = np.zeros(np.shape(strands)[:2], np.int16)
    R, t = capture.head_pose(frame)
    head = capture.head.vertices.astype(np.float64) @ R.T + t
    for v in capture.views:
        if has_gt_visibility(capture):
            count += read_gt_visibility(capture, v.name, frames=[frame])[0]
        else:
            count += hair_visibility(v.camera, strands, head, capture.head.faces)
    return count
