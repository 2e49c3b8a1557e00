"""How well the strands match the footage, without ground truth: coverage and containment.

A real capture has no GT strands, but it has hair masks. Per view and frame, the strands
are projected into the image:

* **coverage**: the share of hair-mask pixels within ``radius_px`` (2 px) of a projected
  strand (each strand drawn as its polyline, 1 px wide): do the strands fill the hair the
  images show?
* **containment**: the share of projected strand points, among those inside the image and
  not hidden behind the head, that fall inside the mask: do the strands stay on the hair?

Both are averaged over the frames scored; the summary gives every view, the mean over
views and the worst view (:func:`strand_coverage`).

Examples
--------
>>> from dynhair.capture import Camera
>>> cam = Camera.look_at([0, -1, 0], [0, 0, 0], [0, 0, 1], 64, 48, 60)
>>> mask = np.zeros((48, 64), bool); mask[14:34, 30:34] = True       # a vertical band of hair
>>> z = np.linspace(-0.2, 0.2, 20)
>>> strand = np.stack([np.zeros_like(z), np.zeros_like(z), z], 1)[None]
>>> c, inside = view_coverage(cam, mask, strand, np.array([20]))
>>> round(c, 2), round(inside, 2)     # the band is covered; the strand's 2 end points lie off it
(1.0, 0.9)
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["format_coverage_table", "strand_coverage", "view_coverage"]

_SHIFT = 4     # cv2 sub-pixel bits of the drawn polylines


def view_coverage(camera, mask, positions, valid, *, radius_px: float = 2.0,
                  head_z=None) -> tuple[float, float]:
    """Coverage and containment of one frame's strands in one view.

    Parameters
    ----------
    camera : Camera of the view.
    mask : (H, W) bool hair mask of the view at the frame.
    positions : (N, K, 3) float world metres (NaN for missing strands).
    valid : (N,) int leading real points per strand.
    radius_px : a hair pixel is covered within this distance of a drawn strand, pixels.
    head_z : (H, W) float or None, the head's z-buffer in the view (metres;
        :func:`dynhair.static.mvs.head_depth`): points behind the head are not counted for
        containment.

    Returns
    -------
    coverage : float in [0, 1] (NaN when the mask is empty).
    containment : float in [0, 1] (NaN when no strand point is in the image).
    """
    m = np.asarray(mask, bool)
    h, w = m.shape
    pos = np.asarray(positions, np.float64)
    n, k = pos.shape[:2]
    real = (np.arange(k)[None] < np.asarray(valid).reshape(n, 1)) & np.isfinite(pos).all(-1)
    uv, z = camera.project(pos.reshape(-1, 3))
    uv = uv.reshape(n, k, 2)
    z = z.reshape(n, k)
    ok = real & (z > 0) & np.isfinite(uv).all(-1)
    drawn = np.zeros((h, w), np.uint8)
    fixed = np.round(np.where(ok[..., None], uv, 0) * (1 << _SHIFT)).astype(np.int64)
    fixed = np.clip(fixed, -(1 << 28), 1 << 28).astype(np.int32)
    # draw each strand's runs of consecutive real points as one polyline
    lines = []
    for s in np.flatnonzero(ok.sum(1) >= 2):
        good = ok[s]
        if good.all():
            lines.append(fixed[s])
        else:
            cut = np.flatnonzero(np.diff(np.r_[0, good.astype(np.int8), 0]))
            lines += [fixed[s, a:b] for a, b in zip(cut[::2], cut[1::2]) if b - a >= 2]
    if lines:
        cv2.polylines(drawn, lines, False, 1, 1, cv2.LINE_8, _SHIFT)
    singles = ok & (ok.sum(1, keepdims=True) == 1)
    if singles.any():
        p = np.round(uv[singles]).astype(np.int64)
        inb = (p[:, 0] >= 0) & (p[:, 1] >= 0) & (p[:, 0] < w) & (p[:, 1] < h)
        drawn[p[inb, 1], p[inb, 0]] = 1
    hair = int(m.sum())
    if hair:
        dist = cv2.distanceTransform((drawn == 0).astype(np.uint8), cv2.DIST_L2, 5)
        coverage = float((m & (dist <= radius_px)).sum() / hair)
    else:
        coverage = float("nan")
    px = np.round(uv[ok]).astype(np.int64)
    zz = z[ok]
    inb = (px[:, 0] >= 0) & (px[:, 1] >= 0) & (px[:, 0] < w) & (px[:, 1] < h)
    px, zz = px[inb], zz[inb]
    if head_z is not None and len(px):
        shown = ~(np.asarray(head_z)[px[:, 1], px[:, 0]] < zz)
        px = px[shown]
    containment = float(m[px[:, 1], px[:, 0]].mean()) if len(px) else float("nan")
    return coverage, containment


def strand_coverage(cameras, names, frames, positions_of, valid_of, mask_of, *,
                    radius_px: float = 2.0, head_z_of=None) -> dict:
    """Coverage and containment of a sequence's strands, per view, averaged over frames.

    Parameters
    ----------
    cameras : sequence of V Camera; names : their V view names.
    frames : sequence of (store frame, capture frame) pairs scored.
    positions_of : ``positions_of(store_frame) -> (N, K, 3)``; valid_of : ``-> (N,)``.
    mask_of : ``mask_of(view_name, capture_frame) -> (H, W) bool`` hair mask.
    radius_px : see :func:`view_coverage`.
    head_z_of : ``head_z_of(view_index, capture_frame) -> (H, W)`` or None.

    Returns
    -------
    dict: ``views`` ``{name: {"coverage", "containment"}}``, ``mean`` and ``worst``
    (``{"coverage", "containment", "view"}``: the view of lowest coverage and the lowest
    containment), ``frames`` (capture frames scored), ``radius_px``.
    """
    per = {v: {"coverage": [], "containment": []} for v in names}
    for store_t, cap_t in frames:
        pos = np.asarray(positions_of(store_t))
        val = np.asarray(valid_of(store_t))
        for i, (cam, v) in enumerate(zip(cameras, names)):
            hz = None if head_z_of is None else head_z_of(i, cap_t)
            c, inside = view_coverage(cam, mask_of(v, cap_t), pos, val, radius_px=radius_px,
                                      head_z=hz)
            per[v]["coverage"].append(c)
            per[v]["containment"].append(inside)
    views = {v: {key: float(np.nanmean(x)) if np.isfinite(x).any() else float("nan")
                 for key, x in d.items()} for v, d in per.items()}
    cov = np.array([views[v]["coverage"] for v in names])
    inn = np.array([views[v]["containment"] for v in names])
    worst = int(np.nanargmin(cov)) if np.isfinite(cov).any() else 0
    return {"views": views,
            "mean": {"coverage": float(np.nanmean(cov)), "containment": float(np.nanmean(inn))},
            "worst": {"coverage": float(cov[worst]), "view": names[worst],
                      "containment": float(np.nanmin(inn))},
            "frames": [int(f) for _, f in frames], "radius_px": float(radius_px)}


def format_coverage_table(res: dict, title: str = "") -> str:
    """Markdown table of :func:`strand_coverage`'s result (a row per view, mean, worst)."""
    rows = [f"| view | coverage (≤ {res['radius_px']:g} px) | containment |", "|---|---|---|"]
    for v, d in res["views"].items():
        rows.append(f"| {v} | {d['coverage']:.1%} | {d['containment']:.1%} |")
    rows.append(f"| **mean** | **{res['mean']['coverage']:.1%}** | "
                f"**{res['mean']['containment']:.1%}** |")
    rows.append(f"| worst | {res['worst']['coverage']:.1%} ({res['worst']['view']}) | "
                f"{res['worst']['containment']:.1%} |")
    return "\n".join(([title, ""] if title else []) + rows)
