"""Optical-flow baselines for motion paths (§4): OpenCV Farneback and DIS, chained over frames.

The paper argues (§4) that optical flow fails on thin hair; these functions give the numbers.
A flow method predicts where a pixel of frame ``t`` is in frame ``t + Δ`` by *chaining*
consecutive flows: ``p(t+1) = p(t) + F_t(p(t))``, with ``F_t`` (the flow from ``t`` to
``t + 1``) read bilinearly at the advected, sub-pixel position. Chaining is what a tracker
built on two-frame flow does; it lets a Δ = 3 prediction use the same flows as Δ = 1 and
accumulates each step's error, as motion paths do along their polylines.

* :func:`to_grey` — (H, W, 3) uint8 RGB → (H, W) uint8 luma (what both OpenCV methods take).
* :func:`farneback_flow`, :func:`dis_flow` — one flow field between two grey frames.
* :func:`flow_fields` — forward flows of consecutive frames of a view, computed once each.
* :func:`chain_flows` — advect points through consecutive flows (numba).

Examples
--------
>>> import numpy as np
>>> flows = np.zeros((3, 8, 10, 2), np.float32); flows[..., 0] = 1.5   # 1.5 px/frame to the right
>>> chain_flows(flows, np.array([[2.0, 3.0]], np.float32))[0].tolist()
[[3.5, 3.0], [5.0, 3.0], [6.5, 3.0]]
"""

from __future__ import annotations

import numba
import numpy as np

METHODS = ("farneback", "dis")

# OpenCV's documented example parameters for Farneback (pyramid 0.5, 3 levels, 15 px window,
# 3 iterations, poly_n 5 / sigma 1.2): the setting people use when they "just run Farneback".
FARNEBACK_PARAMS = {"pyr_scale": 0.5, "levels": 3, "winsize": 15, "iterations": 3,
                    "poly_n": 5, "poly_sigma": 1.2, "flags": 0}


def to_grey(frame) -> np.ndarray:
    """RGB (or grey) frame → (H, W) uint8 grey (ITU-R 601 luma, as ``cv2.COLOR_RGB2GRAY``).

    Parameters
    ----------
    frame : (H, W, 3) uint8 RGB or (H, W) uint8.
    """
    import cv2

    frame = np.asarray(frame)
    if frame.dtype != np.uint8:
        raise ValueError(f"frames must be uint8 (as FrameSource.read returns), got {frame.dtype}")
    if frame.ndim == 2:
        return frame
    if frame.ndim != 3 or frame.shape[2] != 3:
        raise ValueError(f"frame must be (H, W, 3) RGB or (H, W) grey, got {frame.shape}")
    return cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY)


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


def dis_flow(prev, nxt, preset: str = "medium", dis=None) -> np.ndarray:
    """Dense DIS flow (Kroeger et al. 2016) from ``prev`` to ``nxt``.

    Parameters
    ----------
    prev, nxt : (H, W) uint8 grey frames.
    preset : ``"ultrafast"``, ``"fast"`` or ``"medium"`` (OpenCV presets).
    dis : an existing ``cv2.DISOpticalFlow`` to reuse (saves its set-up per call).

    Returns
    -------
    (H, W, 2) float32, pixels, as :func:`farneback_flow`.
    """
    dis = dis if dis is not None else make_dis(preset)
    return dis.calc(_check_grey(prev), _check_grey(nxt), None)


def make_dis(preset: str = "medium"):
    """A ``cv2.DISOpticalFlow`` with one of OpenCV's presets."""
    import cv2

    presets = {"ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
               "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
               "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM}
    if preset not in presets:
        raise ValueError(f"DIS preset {preset!r}: use one of {sorted(presets)}")
    return cv2.DISOpticalFlow_create(presets[preset])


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


def chain_flows(flows, points) -> np.ndarray:
    """Advect points through consecutive flows with bilinear lookup.

    Parameters
    ----------
    flows : (D, H, W, 2) float32, flow ``d`` maps frame ``t + d`` to ``t + d + 1``.
    points : (P, 2) float, pixel positions ``(x, y)`` in frame ``t``.

    Returns
    -------
    (P, D, 2) float32: row ``d`` is the predicted position in frame ``t + d + 1``; NaN from
    the step where the point leaves the image (``[-0.5, W - 0.5) × [-0.5, H - 0.5)``) on.
    """
    flows = np.asarray(flows, np.float32)
    pts = np.asarray(points, np.float32)
    if flows.ndim != 4 or flows.shape[3] != 2:
        raise ValueError(f"flows must be (D, H, W, 2), got {flows.shape}")
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"points must be (P, 2) pixels, got {pts.shape}")
    return _chain(flows, pts)


@numba.njit(parallel=True, cache=True)
def _chain(flows, pts):
    d_steps, h, w = flows.shape[0], flows.shape[1], flows.shape[2]
    out = np.full((pts.shape[0], d_steps, 2), np.nan, np.float32)
    for i in numba.prange(pts.shape[0]):
        x, y = pts[i, 0], pts[i, 1]
        for d in range(d_steps):
            if not (x >= -0.5 and x < w - 0.5 and y >= -0.5 and y < h - 0.5):
                break  # also stops on NaN
            # bilinear with clamped neighbours (pixel centres at integer coordinates)
            xc = min(max(x, 0.0), w - 1.0)
            yc = min(max(y, 0.0), h - 1.0)
            x0 = min(int(np.floor(xc)), w - 2) if w > 1 else 0
            y0 = min(int(np.floor(yc)), h - 2) if h > 1 else 0
            x1 = min(x0 + 1, w - 1)
            y1 = min(y0 + 1, h - 1)
            fx, fy = xc - x0, yc - y0
            w00, w01 = (1 - fy) * (1 - fx), (1 - fy) * fx
            w10, w11 = fy * (1 - fx), fy * fx
            vx = (w00 * flows[d, y0, x0, 0] + w01 * flows[d, y0, x1, 0]
                  + w10 * flows[d, y1, x0, 0] + w11 * flows[d, y1, x1, 0])
            vy = (w00 * flows[d, y0, x0, 1] + w01 * flows[d, y0, x1, 1]
                  + w10 * flows[d, y1, x0, 1] + w11 * flows[d, y1, x1, 1])
            x, y = x + vx, y + vy
            if not (x >= -0.5 and x < w - 0.5 and y >= -0.5 and y < h - 0.5):
                break
            out[i, d, 0] = x
            out[i, d, 1] = y
    return out


def _check_grey(img) -> np.ndarray:
    img = np.asarray(img)
    if img.ndim != 2 or img.dtype != np.uint8:
        raise ValueError(f"flow needs (H, W) uint8 grey frames (see to_grey), got "
                         f"{img.shape} {img.dtype}")
    return np.ascontiguousarray(img)
