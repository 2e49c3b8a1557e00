"""Scores of the §3 preprocessing stages against ground truth.

* head tracking: rotation (degrees) and translation (mm) error per frame against the
  capture's ``head_motion.json`` (synthetic and Blender captures carry the true motion);
* hair masks: IoU against the GT coverage masks of synthetic captures
  (``gt/masks/<view>/%04d.png``) or against painted masks the classifier was not trained on;
* chessboard: share of (view, frame) pairs where OpenCV found the board, over the views
  that face it;
* synthetic ground truth: share of GT points marked visible that fall on rendered hair.

The functions take what the stages wrote as arrays or objects (a head track, a corners
reader, a mask reader): the caller reads the run folder with the readers of
:mod:`dynhair.stages.preprocess` (:class:`dynhair.stages.preprocess.PreprocessRun` implements
:class:`PreprocessOutputs`), so this module knows no file names.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from ..capture.ground_truth import has_gt_masks, has_gt_visibility, read_gt_mask, read_gt_visibility


class PreprocessOutputs(Protocol):
    """What the preprocessing stages of one run wrote, as the scores need it."""

    def head_track(self):
        """The tracked head: an object with ``R (T, 3, 3)``, ``t (T, 3)``, ``ok (T,)``,
        ``source`` (str)."""

    def corners(self, view: str, frame: int) -> np.ndarray:
        """(M, 2) float32 chessboard corners, pixels, NaN where not found."""

    def mask(self, view: str, frame: int) -> np.ndarray:
        """(H, W) bool predicted hair mask."""

    def trained_on(self) -> list[tuple[str, int]]:
        """The (view, frame) painted masks the hair classifier was trained on."""


def _summary(x) -> dict:
    x = np.asarray(x, np.float64)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"median": float("nan"), "p90": float("nan"), "min": float("nan"),
                "max": float("nan"), "n": 0}
    return {"median": float(np.median(x)), "p90": float(np.percentile(x, 90)),
            "min": float(x.min()), "max": float(x.max()), "n": int(x.size)}


def evaluate_head_tracking(capture, track) -> dict:
    """Head pose error of a tracked head against the capture's head motion.

    Parameters
    ----------
    capture : Capture.
    track : the ``head_tracking`` stage's result (``R (T, 3, 3)``, ``t (T, 3)`` head → world,
        ``ok (T,)``, ``source``), e.g. :func:`dynhair.stages.preprocess.read_head_track`.

    Returns ``{"rotation_deg": summary, "translation_mm": summary, "frames_ok": int,
    "frames": T, "source": str}`` (summary = median, p90, max, n), or ``{}`` when the
    capture has no head motion to compare with.
    """
    from ..preprocess.head_tracking import head_pose_error

    if capture.head_motion is None:
        return {}
    R, t, ok, source = track.R, track.t, np.asarray(track.ok), str(track.source)
    rot, trans = head_pose_error(R, t, capture.head_motion.R, capture.head_motion.t)
    return {"rotation_deg": _summary(rot), "translation_mm": _summary(trans),
            "frames_ok": int(ok.sum()), "frames": int(len(ok)), "source": source}


def _facing_views(capture) -> list[str]:
    """Views whose camera looks at the chessboard's front (board normal toward the camera)."""
    board = np.asarray(capture.chessboard["corners_head"], np.float64)
    centre = board.mean(0)
    normal = np.cross(board[1] - board[0], board[capture.chessboard["inner_corners"][0]] - board[0])
    normal /= np.linalg.norm(normal)
    names = []
    for v in capture.views:
        to_cam = v.camera.center - centre
        cos = abs(np.dot(to_cam, normal)) / np.linalg.norm(to_cam)
        # the board faces away from the head centre; keep cameras on that side
        if np.dot(to_cam, centre) > 0 and cos > np.cos(np.radians(60)):
            names.append(v.name)
    return names


def evaluate_chessboard(capture, corners: Callable[[str, int], np.ndarray]) -> dict:
    """Detection rate of OpenCV's chessboard finder in the views facing the board.

    Parameters
    ----------
    capture : Capture.
    corners : ``corners(view, frame) -> (M, 2)`` float32 pixels, NaN where not found (the
        ``chessboard`` stage's result, e.g. :func:`dynhair.stages.preprocess.read_corners`).

    Returns
    -------
    ``{"facing_views", "detection_rate", "per_view"}``, or ``{}`` without a chessboard.
    """
    if not capture.chessboard:
        return {}
    facing = _facing_views(capture)
    found = {}
    for v in facing:
        hits = 0
        for f in range(capture.num_frames):
            c = corners(v, f)
            hits += bool(np.isfinite(c).all())
        found[v] = hits / capture.num_frames
    rate = float(np.mean(list(found.values()))) if found else float("nan")
    return {"facing_views": facing, "detection_rate": rate, "per_view": found}


def evaluate_hair_masks(capture, masks: Callable[[str, int], np.ndarray], trained_on) -> dict:
    """IoU of predicted hair masks against GT coverage (> 50 %) or untrained painted masks.

    Parameters
    ----------
    capture : Capture.
    masks : ``masks(view, frame) -> (H, W)`` bool, the ``hair_masks`` stage's result (e.g.
        :func:`dynhair.stages.preprocess.read_mask`).
    trained_on : (view, frame) pairs whose painted masks trained the classifier (they do not
        score it).

    Returns
    -------
    ``{"iou": summary, "against": str, "trained_on": sorted pairs}``.
    """
    from ..preprocess.background import mask_iou

    trained = {(str(v), int(f)) for v, f in trained_on}
    ious, kind = [], "none"
    if has_gt_masks(capture):
        kind = "gt coverage > 50%"
        for v in capture.view_names:
            for f in range(capture.num_frames):
                cov = read_gt_mask(capture, v, f)
                if (cov > 127).any():  # an empty GT mask would score a trivial 1.0
                    ious.append(mask_iou(masks(v, f), cov > 127))
    else:
        for v, frames in capture.masks.items():
            for f in frames:
                if (v, int(f)) in trained:
                    continue
                kind = "painted masks not used for training"
                ious.append(mask_iou(masks(v, int(f)), capture.load_mask(v, int(f))))
    return {"iou": _summary(ious), "against": kind, "trained_on": sorted(trained)}


def evaluate_preprocessing(capture, outputs: PreprocessOutputs) -> dict:
    """Every score of this module for one run.

    Parameters
    ----------
    capture : Capture.
    outputs : :class:`PreprocessOutputs` of the run (e.g.
        :class:`dynhair.stages.preprocess.PreprocessRun`).

    Returns
    -------
    ``{"head_tracking", "chessboard", "hair_masks", "gt_projection"}``.
    """
    return {"head_tracking": evaluate_head_tracking(capture, outputs.head_track())
            if capture.head_motion is not None else {},
            "chessboard": evaluate_chessboard(capture, outputs.corners),
            "hair_masks": evaluate_hair_masks(capture, outputs.mask, outputs.trained_on()),
            "gt_projection": evaluate_gt_projection(capture)}


def evaluate_gt_projection(capture, views=None, threshold: float = 0.05) -> dict:
    """Share of GT points flagged visible whose pixel is rendered hair (synthetic only)."""
    if not has_gt_visibility(capture):
        return {}
    gt = capture.load_ground_truth()
    shares = []
    for v in capture.views if views is None else [capture.view(n) for n in views]:
        vis = read_gt_visibility(capture, v.name)
        for f in range(capture.num_frames):
            uv, _ = v.camera.project(gt[f].reshape(-1, 3))
            m = vis[f].ravel()
            if not m.any():
                continue
            cov = read_gt_mask(capture, v.name, f).astype(np.float32) / 255
            px = np.round(uv[m]).astype(int)
            px[:, 0] = np.clip(px[:, 0], 0, v.camera.width - 1)
            px[:, 1] = np.clip(px[:, 1], 0, v.camera.height - 1)
            shares.append(float(np.mean(cov[px[:, 1], px[:, 0]] > threshold)))
    return {"visible_points_on_hair": float(np.mean(shares)) if shares else float("nan"),
            "coverage_threshold": threshold}
