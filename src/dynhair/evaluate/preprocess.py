"""Scores of the §3 preprocessing stages against ground truth.

* head tracking: rotation (degrees) and translation (mm) error per frame against the
  capture's ``head_motion.json`` (synthetic and Blender captures carry the true motion);
* hair masks: IoU against the GT coverage masks of synthetic captures
  (``gt/masks/<view>/%04d.png``) or against painted masks the classifier was not trained on;
* chessboard: share of (view, frame) pairs where OpenCV found the board, over the views
  that face it;
* synthetic ground truth: share of GT points marked visible that fall on rendered hair.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def _summary(x) -> dict:
    x = np.asarray(x, np.float64)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"median": float("nan"), "p90": float("nan"), "min": float("nan"),
                "max": float("nan"), "n": 0}
    return {"median": float(np.median(x)), "p90": float(np.percentile(x, 90)),
            "min": float(x.min()), "max": float(x.max()), "n": int(x.size)}


def evaluate_head_tracking(capture, run_dir) -> dict:
    """Head pose error of ``RUN/head_tracking`` against the capture's head motion.

    Returns ``{"rotation_deg": summary, "translation_mm": summary, "frames_ok": int,
    "frames": T, "source": str}`` (summary = median, p90, max, n), or ``{}`` when the
    capture has no head motion to compare with.
    """
    from ..preprocess.head_tracking import head_pose_error

    if capture.head_motion is None:
        return {}
    with np.load(Path(run_dir) / "head_tracking" / "capture" / "head_track.npz") as z:
        R, t, ok, source = z["R"], z["t"], z["ok"], str(z["source"])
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


def evaluate_chessboard(capture, run_dir) -> dict:
    """Detection rate of OpenCV's chessboard finder in the views facing the board."""
    from ..pipeline.stage import Item

    if not capture.chessboard:
        return {}
    facing = _facing_views(capture)
    found = {}
    for v in facing:
        hits = 0
        for f in range(capture.num_frames):
            name = Item(view=v, frame=f).name
            c = np.load(Path(run_dir) / "chessboard" / name / "corners.npy")
            hits += bool(np.isfinite(c).all())
        found[v] = hits / capture.num_frames
    rate = float(np.mean(list(found.values()))) if found else float("nan")
    return {"facing_views": facing, "detection_rate": rate, "per_view": found}


def evaluate_hair_masks(capture, run_dir) -> dict:
    """IoU of ``RUN/hair_masks`` against GT coverage (> 50 %) or untrained painted masks."""
    import cv2

    from ..pipeline.stage import Item
    from ..preprocess.background import mask_iou

    run_dir = Path(run_dir)
    trained = {tuple(x) for x in json.loads(
        (run_dir / "hair_classifier" / "capture" / "trained_on.json").read_text())}
    gt_dir = capture.root / "gt" / "masks"
    ious, kind = [], "none"
    if gt_dir.is_dir():
        kind = "gt coverage > 50%"
        for v in capture.view_names:
            for f in range(capture.num_frames):
                cov = cv2.imread(str(gt_dir / v / f"{f:04d}.png"), cv2.IMREAD_GRAYSCALE)
                pred = cv2.imread(str(run_dir / "hair_masks" / Item(view=v, frame=f).name /
                                      "mask.png"), cv2.IMREAD_GRAYSCALE)
                if (cov > 127).any():  # an empty GT mask would score a trivial 1.0
                    ious.append(mask_iou(pred > 127, cov > 127))
    else:
        for v, frames in capture.masks.items():
            for f in frames:
                if (v, int(f)) in trained:
                    continue
                kind = "painted masks not used for training"
                pred = cv2.imread(str(run_dir / "hair_masks" / Item(view=v, frame=int(f)).name /
                                      "mask.png"), cv2.IMREAD_GRAYSCALE)
                ious.append(mask_iou(pred > 127, capture.load_mask(v, int(f))))
    return {"iou": _summary(ious), "against": kind, "trained_on": sorted(trained)}


def evaluate_preprocessing(capture, run_dir) -> dict:
    """Every score of this module for one run:
    ``{"head_tracking", "chessboard", "hair_masks", "gt_projection"}``."""
    return {"head_tracking": evaluate_head_tracking(capture, run_dir),
            "chessboard": evaluate_chessboard(capture, run_dir),
            "hair_masks": evaluate_hair_masks(capture, run_dir),
            "gt_projection": evaluate_gt_projection(capture)}


def evaluate_gt_projection(capture, views=None, threshold: float = 0.05) -> dict:
    """Share of GT points flagged visible whose pixel is rendered hair (synthetic only)."""
    import cv2

    from ..synth.capture import load_visibility

    if not (capture.root / "gt" / "visibility").is_dir():
        return {}
    gt = capture.load_ground_truth()
    shares = []
    for v in capture.views if views is None else [capture.view(n) for n in views]:
        vis = load_visibility(capture.root, v.name)
        for f in range(capture.num_frames):
            uv, _ = v.camera.project(gt[f].reshape(-1, 3))
            m = vis[f].ravel()
            if not m.any():
                continue
            cov = cv2.imread(str(capture.root / "gt" / "masks" / v.name / f"{f:04d}.png"),
                             cv2.IMREAD_GRAYSCALE).astype(np.float32) / 255
            px = np.round(uv[m]).astype(int)
            px[:, 0] = np.clip(px[:, 0], 0, v.camera.width - 1)
            px[:, 1] = np.clip(px[:, 1], 0, v.camera.height - 1)
            shares.append(float(np.mean(cov[px[:, 1], px[:, 0]] > threshold)))
    return {"visible_points_on_hair": float(np.mean(shares)) if shares else float("nan"),
            "coverage_threshold": threshold}
