"""A picture of §4.2 prediction: strands at t, where they really are at t + Δ, and where the
motion paths put them, drawn over the frame t + Δ of one view.

:func:`draw_prediction` only draws: the strands come from
:func:`dynhair.evaluate.prediction.prediction_sample` (what the demo report shows).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["draw_prediction"]

# BGR
_GREY, _GREEN, _RED = (170, 170, 170), (60, 220, 60), (40, 40, 255)


def draw_prediction(camera, image, sample, out_png, width: int = 720) -> Path:
    """Draw predicted strands next to GT over one view's frame t + Δ.

    Parameters
    ----------
    camera : the view's Camera.
    image : (H, W, 3) uint8 RGB, the view's frame t + Δ.
    sample : :class:`dynhair.evaluate.prediction.PredictionSample` (``start``, ``truth``,
        ``predicted`` (D, K, 3) world metres, ``frame``, ``delta``).
    out_png : output path (its folder is created).
    width : output width in pixels (the crop around the drawn strands is scaled up).

    Returns
    -------
    Path of the PNG written.
    """
    import cv2

    frame, t1 = sample.frame, sample.frame + sample.delta
    proj = lambda s: camera.project(s.reshape(-1, 3))[0].reshape(*s.shape[:2], 2)  # noqa: E731
    lines = [(proj(np.asarray(sample.start, np.float64)), _GREY, 1),
             (proj(np.asarray(sample.truth, np.float64)), _GREEN, 2),
             (proj(np.asarray(sample.predicted, np.float64)), _RED, 1)]
    pts = np.concatenate([p.reshape(-1, 2) for p, _, _ in lines])
    lo = np.clip(np.floor(pts.min(0)) - 8, 0, [camera.width - 1, camera.height - 1]).astype(int)
    hi = np.clip(np.ceil(pts.max(0)) + 8, lo + 1, [camera.width, camera.height]).astype(int)
    img = np.asarray(image)[lo[1]:hi[1], lo[0]:hi[0], ::-1]
    scale = width / img.shape[1]
    img = cv2.resize(np.ascontiguousarray(img), None, fx=scale, fy=scale,
                     interpolation=cv2.INTER_CUBIC)
    img = (0.6 * img).astype(np.uint8)           # dim the frame so the curves stand out
    shift = 4                                    # sub-pixel drawing (cv2's fixed point)
    for uv, colour, thick in lines:
        poly = [np.round((s - lo) * scale * (1 << shift)).astype(np.int32) for s in uv]
        cv2.polylines(img, poly, False, colour, thick, cv2.LINE_AA, shift)
    for k, (text, colour) in enumerate(((f"t = {frame}", _GREY), (f"GT t = {t1}", _GREEN),
                                        ("predicted (motion paths)", _RED))):
        cv2.putText(img, text, (8, 20 + 20 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.55, colour, 1,
                    cv2.LINE_AA)
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out_png), img)
    return out_png
