"""Optical-flow baselines for motion paths (§4): OpenCV Farneback and DIS, chained over frames.

The paper argues (§4) that optical flow fails on thin hair; these functions give the numbers.
A flow method predicts where a pixel of frame ``t`` is in frame ``t + Δ`` by *chaining*
consecutive flows: ``p(t+1) = p(t) + F_t(p(t))``, with ``F_t`` (the flow from ``t`` to
``t + 1``) read bilinearly at the advected, sub-pixel position. Chaining is what a tracker
built on two-frame flow does; it lets a Δ = 3 prediction use the same flows as Δ = 1 and
accumulates each step's error, as motion paths do along their polylines.

* :func:`farneback_flow` — one Farneback flow field between two grey frames; DIS
  (:func:`dis_flow`), :func:`to_grey` and :func:`chain_flows` live in
  :mod:`dynhair.motion.flow` (§4.2 uses DIS as a target source) and are re-exported here.
* :func:`flow_fields` — forward flows of consecutive frames of a view, computed once each.

Examples
--------
>>> import numpy as np
>>> flows = np.zeros((3, 8, 10, 2), np.float32); flows[..., 0] = 1.5   # 1.5 px/frame to the right
>>> chain_flows(flows, np.array([[2.0, 3.0]], np.float32))[0].tolist()
[[3.5, 3.0], [5.0, 3.0], [6.5, 3.0]]
"""

from __future__ import annotations

import numpy as np

from ..motion.flow import chain_flows, dis_flow, make_dis, to_grey
from ..motion.flow import check_grey as _check_grey

__all__ = ["chain_flows", "dis_flow", "farneback_flow", "flow_fields", "make_dis", "to_grey"]

METHODS = ("farneback", "dis")

# OpenCV's documented example parameters for Farneback (pyramid 0.5, 3 levels, 15 px window,
# 3 iterations, poly_n 5 / sigma 1.2): the setting people use when they "just run Farneback".
FARNEBACK_PARAMS = {"pyr_scale": 0.5, "levels": 3, "winsize": 15, "iterations": 3,
                    "poly_n": 5, "poly_sigma": 1.2, "flags": 0}


def farneback_flow(prev, nxt, **params) -> np.ndarray:
    """Dense Farneback flow from ``prev`` to ``nxt``.

    Parameters
    ----------
    prev, nxt : (H, W) uint8 grey frames.
    **params : overrides of :data:`FARNEBACK_PARAMS`.

    Returns
    -------
    (H, W, 2) float32, pixels: ``prev[y, x]`` moves to ``(x, y) + flow[y, x]``.
    """
    import cv2

    p = {**FARNEBACK_PARAMS, **params}
    return cv2.calcOpticalFlowFarneback(_check_grey(prev), _check_grey(nxt), None, p["pyr_scale"],
                                        p["levels"], p["winsize"], p["iterations"], p["poly_n"],
                                        p["poly_sigma"], p["flags"])


def flow_fields(grey_frames, method: str) -> np.ndarray:
    """Forward flows between consecutive frames.

    Parameters
    ----------
    grey_frames : (F, H, W) uint8 (or a sequence of F such frames), F ≥ 2.
    method : ``"farneback"`` or ``"dis"`` (DIS preset medium).

    Returns
    -------
    (F - 1, H, W, 2) float32: element ``i`` is the flow from frame ``i`` to ``i + 1``.
    """
    if method not in METHODS:
        raise ValueError(f"unknown flow method {method!r}; use one of {METHODS}")
    frames = [_check_grey(f) for f in grey_frames]
    if len(frames) < 2:
        raise ValueError("flow_fields needs at least two frames")
    h, w = frames[0].shape
    out = np.empty((len(frames) - 1, h, w, 2), np.float32)
    dis = make_dis("medium") if method == "dis" else None
    for i in range(len(frames) - 1):
        out[i] = (dis_flow(frames[i], frames[i + 1], dis=dis) if dis is not None
                  else farneback_flow(frames[i], frames[i + 1]))
    return out
