"""A picture of §4.2 prediction: strands at t, where they really are at t + Δ, and where the
motion paths put them, drawn over the frame t + Δ of one view.

:func:`prediction_figure` is what the demo report shows; any capture with ground truth and a
run folder with motion paths (or a ``{view: PathIndex}`` mapping) will do.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["prediction_figure"]

# BGR
_GREY, _GREEN, _RED = (170, 170, 170), (60, 220, 60), (40, 40, 255)


def prediction_figure(capture, paths, view: str, frame: int, out_png, delta: int = 1,
                      draw: int = 40, predict: int = 1500, seed: int = 0, params=None,
                      width: int = 720) -> dict:
    """Draw predicted strands next to GT on one view; returns the error of the drawn ones.

    Parameters
    ----------
    capture : Capture with ground truth (strands and visibility).
    paths : run folder with ``paths/<view>/paths.npz`` or ``{view: PathIndex | [...]}``.
    view : the view to draw on; frame : t; delta : Δ (the image drawn is frame t + Δ).
    out_png : output path.
    draw : strands drawn (seeded, among those at least half visible in ``view``).
    predict : strands predicted together (the drawn ones among them; the spatial coherence of
        :func:`dynhair.predict.predict.predict_strands` needs their neighbours).
    params : :class:`dynhair.predict.predict.PredictionParams` or None.
    width : output width in pixels (the crop around the drawn strands is scaled up).

    Returns
    -------
    ``{"strands", "zero_mm", "paths_mm"}``: mean 3D point error of the drawn strands with no
    motion and with the prediction (root held on the head, as the evaluation does).
    """
    import cv2

    from dynhair.evaluate.motion_eval import _path_index, load_view_visibility
    from dynhair.predict.predict import PredictionParams, predict_strands

    views = list(paths) if isinstance(paths, dict) else capture.view_names
    if view not in views:
        raise KeyError(f"view {view!r} has no motion paths; have {views}")
    t1 = frame + delta
    if not (0 <= frame < capture.num_frames and 0 <= t1 < capture.num_frames):
        raise ValueError(f"frames {frame} and {t1} must lie in [0, {capture.num_frames})")
    lo = min(frame, t1)                            # read only the frames between t and t + Δ
    span = capture.load_ground_truth(lo, max(frame, t1) + 1)
    gt_t, gt_t1 = span[frame - lo], span[t1 - lo]
    vis = np.stack([load_view_visibility(capture, v, [frame])[0] for v in views])
    here = vis[views.index(view)]
    rng = np.random.default_rng(seed)
    seen = np.flatnonzero(here.mean(1) >= 0.5)
    if not len(seen):
        raise ValueError(f"no strand is half visible in {view} at frame {frame}")
    chosen = np.sort(rng.choice(seen, size=min(predict, len(seen)), replace=False))
    shown = np.sort(rng.choice(len(chosen), size=min(draw, len(chosen)), replace=False))
    xi = gt_t[chosen].astype(np.float64)
    head = capture.head_motion_between(frame, t1)
    roots = xi[:, 0] @ head[0].T + head[1]
    cams = [capture.view(v).camera for v in views]
    pred, _ = predict_strands(xi, frame, t1, cams, [_path_index(paths, v) for v in views],
                              vis[:, chosen], params or PredictionParams(), fix_root=roots,
                              head_motion=head)
    truth = gt_t1[chosen].astype(np.float64)

    cam = capture.view(view).camera
    proj = lambda s: cam.project(s.reshape(-1, 3))[0].reshape(*s.shape[:2], 2)  # noqa: E731
    lines = [(proj(xi[shown]), _GREY, 1), (proj(truth[shown]), _GREEN, 2),
             (proj(np.asarray(pred, np.float64)[shown]), _RED, 1)]
    pts = np.concatenate([p.reshape(-1, 2) for p, _, _ in lines])
    lo = np.clip(np.floor(pts.min(0)) - 8, 0, [cam.width - 1, cam.height - 1]).astype(int)
    hi = np.clip(np.ceil(pts.max(0)) + 8, lo + 1, [cam.width, cam.height]).astype(int)
    img = capture.view(view).source.read(t1)[lo[1]:hi[1], lo[0]:hi[0], ::-1]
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
    Path(out_png).parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out_png), img)
    err = lambda a: float(1000 * np.linalg.norm(a[shown] - truth[shown], axis=2).mean())  # noqa: E731
    return {"strands": int(len(shown)), "zero_mm": err(xi),
            "paths_mm": err(np.asarray(pred, np.float64))}
