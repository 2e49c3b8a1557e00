"""What limits strand prediction on a capture, measured on its ground truth alone.

Each function returns a share (of the no-motion error, or of the motion), so it reads next
to the "% of no motion" figures of :func:`dynhair.evaluate.prediction.evaluate_prediction`:

* :func:`along_strand_ceiling` — what *perfect* image measurements could give: the exact
  motion less its part along the strand (no view sees a strand slide along itself), lengths
  restored from the root;
* :func:`image_motion_incoherence` — how differently the visible hair within a couple of
  pixels of a strand moves *across* it in the image: what even perfect paths near a strand
  say about the strand itself;
* :func:`motion_incoherence` — how differently hair within millimetres moves, in 3D;
* :func:`constant_velocity_error` — what an exact history of each strand gives by
  extrapolation, without the images;
* :func:`capture_limits` — all four for a capture (the bench and ``dynhair evaluate
  --prediction`` print them).
"""

from __future__ import annotations

import numpy as np

__all__ = ["along_strand_ceiling", "capture_limits", "constant_velocity_error",
           "describe_limits", "image_motion_incoherence", "motion_incoherence"]


def _unit_tangents(polylines) -> np.ndarray:
    """(N, K, D) unit tangents of N polylines (central differences, one-sided at the ends)."""
    tangent = np.gradient(polylines, axis=1)
    return tangent / np.maximum(np.linalg.norm(tangent, axis=2, keepdims=True), 1e-12)


def along_strand_ceiling(strands_t, strands_t1) -> float:
    """What perfect image measurements could give: the 3D point error of predicting
    ``strands_t1`` from ``strands_t`` by their exact displacement *less its component along
    the strand* (the barber pole: no view sees a strand slide along itself), the root at its
    true place (the head holds it), then the segment lengths restored from the root
    (:func:`dynhair.predict.coherence.restore_lengths`, as the prediction does), as a share
    of the no-motion error. Inextensible strands recover most of their sliding this way;
    what remains no image can tell.

    Parameters
    ----------
    strands_t, strands_t1 : (N, K, 3) float, GT strands at two frames, metres.

    Returns
    -------
    float (0: everything is observable; NaN when nothing moves).

    Examples
    --------
    >>> import numpy as np
    >>> s = np.stack([np.zeros(5), np.zeros(5), np.linspace(0, 0.1, 5)], 1)[None]
    >>> c, d = np.cos(0.1), np.sin(0.1)          # rigid swing about the root: all across
    >>> swung = s @ np.array([[1, 0, 0], [0, c, -d], [0, d, c]]).T
    >>> round(along_strand_ceiling(s, swung), 2)
    0.0
    """
    from dynhair.predict.coherence import restore_lengths

    x = np.asarray(strands_t, np.float64)
    y = np.asarray(strands_t1, np.float64)
    tangent = _unit_tangents(x)
    d = y - x
    moved = x + d - (d * tangent).sum(2, keepdims=True) * tangent
    moved[:, 0] = y[:, 0]                      # the root is known (held on the head)
    moved = restore_lengths(x, moved)
    zero = np.linalg.norm(d, axis=2).mean()
    return float(np.linalg.norm(moved - y, axis=2).mean() / zero) if zero > 0 else float("nan")


def image_motion_incoherence(camera, strands_t, strands_t1, visible,
                             radius: float = 2.0) -> float:
    """How differently visible hair near a strand moves across it, in one view: for each
    visible point, the error of predicting its displacement across its own projected strand
    (along the 2D normal) by the mean of that of the *other* strands' visible points within
    ``radius`` px, as a share of the mean |own displacement across| (0: the paths near a
    strand move with it; ~1: they say nothing about it).

    Parameters
    ----------
    camera : Camera.
    strands_t, strands_t1 : (N, K, 3) float, GT strands at two frames, metres.
    visible : (N, K) bool, the points this view sees at t.
    radius : float, pixels (§4.2 collects the paths within 2 px of a strand).

    Returns
    -------
    float (NaN when no visible point has a neighbour on another strand).

    Examples
    --------
    >>> import numpy as np
    >>> from dynhair.capture import Camera
    >>> cam = Camera.look_at([0, -1, 0], [0, 0, 0], [0, 0, 1], 200, 200, 40.0)
    >>> x = np.zeros((20, 6, 3))
    >>> x[..., 0] = np.linspace(-0.02, 0.02, 20)[:, None]     # vertical strands 2 mm apart
    >>> x[..., 2] = np.linspace(-0.03, 0.03, 6)
    >>> seen = np.ones((20, 6), bool)
    >>> round(image_motion_incoherence(cam, x, x + [0.001, 0, 0], seen), 9)  # one motion
    0.0
    """
    from scipy.spatial import cKDTree

    vis = np.asarray(visible, bool)
    n, k = vis.shape
    uv0, uv1 = (camera.project(np.asarray(s, np.float64).reshape(-1, 3))[0].reshape(n, k, 2)
                for s in (strands_t, strands_t1))
    tangent = _unit_tangents(uv0)
    normal = np.stack([-tangent[..., 1], tangent[..., 0]], -1)[vis]
    disp = (uv1 - uv0)[vis]
    strand = np.broadcast_to(np.arange(n)[:, None], (n, k))[vis]
    own = (disp * normal).sum(1)
    pairs = cKDTree(uv0[vis]).query_pairs(radius, output_type="ndarray")
    pairs = np.concatenate([pairs, pairs[:, ::-1]])
    a, b = pairs[strand[pairs[:, 0]] != strand[pairs[:, 1]]].T
    across = (disp[b] * normal[a]).sum(1)          # a neighbour's motion across *my* strand
    count = np.bincount(a, minlength=len(own))
    mean = np.bincount(a, across, minlength=len(own)) / np.maximum(count, 1)
    has = count > 0
    scale = np.abs(own[has]).sum()
    return float(np.abs(mean - own)[has].sum() / scale) if scale > 0 else float("nan")


def motion_incoherence(strands_t, strands_t1, radius: float = 0.002, samples: int = 5000,
                       seed: int = 0) -> float:
    """How differently neighbouring hair moves: the error of predicting a GT point's
    displacement by the mean displacement of the *other* strands' points within ``radius``,
    as a share of the mean displacement (0: neighbours move alike; ~1: unrelated).

    Parameters
    ----------
    strands_t, strands_t1 : (N, K, 3) float, GT strands at two frames, metres.
    radius : float, metres.
    samples : int, points scored (seeded subset).

    Returns
    -------
    float (NaN when no sampled point has a neighbour on another strand).
    """
    from scipy.spatial import cKDTree

    x = np.asarray(strands_t, np.float64)
    N, K = x.shape[:2]
    pts = x.reshape(-1, 3)
    disp = (np.asarray(strands_t1, np.float64) - x).reshape(-1, 3)
    strand = np.repeat(np.arange(N), K)
    rng = np.random.default_rng(seed)
    q = rng.choice(len(pts), size=min(samples, len(pts)), replace=False)
    err = []
    for i, near in zip(q, cKDTree(pts).query_ball_point(pts[q], radius)):
        near = np.asarray(near, np.int64)
        near = near[strand[near] != strand[i]]
        if len(near):
            err.append(np.linalg.norm(disp[near].mean(0) - disp[i]))
    scale = np.linalg.norm(disp[q], axis=1).mean()
    return float(np.mean(err) / scale) if err and scale > 0 else float("nan")


def constant_velocity_error(strands_prev, strands_t, strands_next) -> float:
    """The error of extrapolating the GT motion of the frame before,
    ``x̂(t + 1) = 2 x(t) − x(t − 1)``, as a share of the no-motion error: what a tracker with
    an *exact* history of each strand would get from a constant-velocity model, without
    looking at the images (a reference, not a baseline: a reconstruction's history carries
    its own errors, doubled by the extrapolation).

    Parameters
    ----------
    strands_prev, strands_t, strands_next : (N, K, 3) float, GT strands at t − 1, t, t + 1.

    Returns
    -------
    float (NaN when nothing moves).

    Examples
    --------
    >>> import numpy as np
    >>> x = np.random.default_rng(0).normal(size=(4, 5, 3))
    >>> v = np.array([0.01, 0.0, 0.0])                      # uniform motion: exact
    >>> round(constant_velocity_error(x - v, x, x + v), 9)
    0.0
    """
    p, x, n = (np.asarray(a, np.float64) for a in (strands_prev, strands_t, strands_next))
    zero = np.linalg.norm(n - x, axis=2).mean()
    err = np.linalg.norm(2 * x - p - n, axis=2).mean()
    return float(err / zero) if zero > 0 else float("nan")


def capture_limits(capture, frames) -> dict:
    """The four measures above for a synthetic capture at Δ = 1, as shares.

    ``ideal`` and ``constant_velocity`` are averaged over ``frames`` (t → t + 1; the latter
    over the frames t ≥ 1), the two incoherences are taken at the middle one (``across_2d``
    averaged over the views, with the capture's GT visibility).

    Parameters
    ----------
    capture : Capture with ground truth; frames : frame numbers t (t + 1 must exist).

    Returns
    -------
    dict: ``ideal``, ``constant_velocity``, ``incoherence_3d``, ``across_2d`` (floats).
    """
    from .motion_eval import load_view_visibility

    frames = [int(f) for f in frames]
    if not frames or min(frames) < 0 or max(frames) + 1 >= capture.num_frames:
        raise ValueError(f"frames {frames}: need 0 <= t and t + 1 < {capture.num_frames}")
    ideal, velocity = [], []
    for f in frames:
        gt = capture.load_ground_truth(max(f - 1, 0), f + 2)
        ideal.append(along_strand_ceiling(gt[-2], gt[-1]))
        if f > 0:
            velocity.append(constant_velocity_error(*gt))
    t = frames[len(frames) // 2]
    pair = capture.load_ground_truth(t, t + 2)
    across = [a for a in (image_motion_incoherence(capture.view(v).camera, *pair,
                                                   load_view_visibility(capture, v, [t])[0])
                          for v in capture.view_names) if np.isfinite(a)]
    return {"ideal": float(np.mean(ideal)),
            "constant_velocity": float(np.mean(velocity)) if velocity else float("nan"),
            "incoherence_3d": motion_incoherence(*pair),
            "across_2d": float(np.mean(across)) if across else float("nan")}


def describe_limits(limits: dict) -> str:
    """One sentence for people: what :func:`capture_limits` found (the report and
    ``dynhair evaluate --prediction`` print it)."""
    pct = {k: f"{100 * v:.1f}" if np.isfinite(v) else "n/a" for k, v in limits.items()}
    return (f"What this capture allows at Δ = 1 (`dynhair.evaluate.prediction_limits`): "
            f"perfect image measurements of each strand would give {pct['ideal']} % of the "
            f"no-motion error; the visible hair within 2 px of a strand moves across it "
            f"{pct['across_2d']} % otherwise than the strand does (what the paths near a strand "
            f"can say about it); an exact history extrapolated at constant velocity gives "
            f"{pct['constant_velocity']} %.")
