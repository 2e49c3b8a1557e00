"""Tiny, valid capture folders for tests (any test suite may use them).

Examples
--------
>>> import tempfile, pathlib
>>> from dynhair.capture import load_capture
>>> root = make_tiny_capture(pathlib.Path(tempfile.mkdtemp()), views=2, frames=4, video=True)
>>> cap = load_capture(root)
>>> cap.num_frames, cap.view("cam00").source.size
(4, (64, 48))
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .camera import Camera
from .colmap import write_colmap_cameras
from .format import write_capture_json, write_ground_truth
from .head import write_head_motion_json, write_obj, write_scalp_json
from .video import write_video


def tiny_frame(texture: np.ndarray, t: int) -> np.ndarray:
    """Frame ``t`` of a tiny view: ``texture`` (H, W, 3) shifted ``t`` pixels right, with
    ``t`` written in pixel (0, 0)'s red channel so a frame names its own index."""
    img = np.roll(texture, t, axis=1)
    img[0, 0, 0] = t % 256
    return img


def make_tiny_capture(root, views: int = 3, frames: int = 5, size=(64, 48), video: bool = False,
                      *, masks: bool = True, head_motion: bool = True, chessboard: bool = True,
                      ground_truth: bool = True, colmap: bool = False, distortion: bool = False,
                      seed: int = 0) -> Path:
    """Write a small valid ``dynhair-capture/1`` folder at ``root`` and return ``root``.

    Parameters
    ----------
    views, frames : number of cameras and of frames T.
    size : (W, H) of every view, pixels.
    video : lossless ``.mkv`` videos (FFV1) instead of PNG sequences.
    masks : one painted mask (view 0, frame 0).
    head_motion : a slow nod (2° per frame about x, 1 mm per frame up).
    chessboard : a 4x3-corner, 10 mm board on the face.
    ground_truth : ``gt/strands.npz`` with 4 strands x 5 points per frame.
    colmap : cameras in ``colmap/`` (COLMAP text) instead of in ``capture.json``.
    distortion : give the cameras small radial distortion.

    Frame ``t`` of view ``v`` is :func:`tiny_frame` of a per-view random texture, so
    ``read(t)`` can be checked exactly. The head is an icosphere of radius 0.1 m; the
    scalp is its vertices with z > 0.02 m; the cameras are on a ring 0.6 m away.
    """
    import trimesh

    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    w, h = size

    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.1)
    vertices = np.asarray(sphere.vertices, np.float32)
    write_obj(root / "head.obj", vertices, sphere.faces)
    write_scalp_json(root / "scalp.json", np.flatnonzero(vertices[:, 2] > 0.02))
    ys = np.linspace(-0.05, 0.05, 6)
    parting = np.stack([np.zeros_like(ys), ys, np.sqrt(0.1 ** 2 - ys ** 2)], axis=1)

    view_docs, cameras = [], {}
    for v in range(views):
        name = f"cam{v:02d}"
        a = 2 * np.pi * v / views
        dist = [-0.05, 0.01, 0, 0, 0] if distortion else None
        cam = Camera.look_at(eye=[0.6 * np.sin(a), -0.6 * np.cos(a), 0.1], target=[0, 0, 0],
                             up=[0, 0, 1], width=w, height=h, fov_deg=40, dist=dist)
        cameras[name] = cam
        texture = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        imgs = (tiny_frame(texture, t) for t in range(frames))
        d = {"name": name, "camera": None if colmap else cam}
        if video:
            write_video(root / "views" / f"{name}.mkv", imgs, fps=120, lossless=True)
            d["video"] = f"views/{name}.mkv"
        else:
            (root / "views" / name).mkdir(parents=True, exist_ok=True)
            for t, img in enumerate(imgs):
                cv2.imwrite(str(root / "views" / name / f"{t:04d}.png"), img[:, :, ::-1])
            d["frames"] = f"views/{name}/%04d.png"
        view_docs.append(d)
    if colmap:
        write_colmap_cameras(root / "colmap", cameras)

    motion_path = None
    if head_motion:
        ang = np.radians(2.0) * np.arange(frames)
        c, s = np.cos(ang), np.sin(ang)
        R = np.zeros((frames, 3, 3))
        R[:, 0, 0] = 1
        R[:, 1, 1], R[:, 1, 2], R[:, 2, 1], R[:, 2, 2] = c, -s, s, c
        t = np.zeros((frames, 3))
        t[:, 2] = 0.001 * np.arange(frames)
        motion_path = write_head_motion_json(root / "head_motion.json", R, t)

    board = None
    if chessboard:
        gx, gz = np.meshgrid(np.arange(4) * 0.01 - 0.015, np.arange(3) * -0.01 + 0.01)
        corners = np.stack([gx.ravel(), np.full(12, -0.1), gz.ravel()], axis=1)
        board = {"inner_corners": [4, 3], "square": 0.01, "corners_head": corners}

    mask_docs = None
    if masks:
        m = np.zeros((h, w), np.uint8)
        cv2.circle(m, (w // 2, h // 3), max(2, h // 4), 255, -1)
        (root / "masks").mkdir(exist_ok=True)
        cv2.imwrite(str(root / "masks" / "cam00_0000.png"), m)
        mask_docs = {"cam00": {0: "masks/cam00_0000.png"}}

    gt_path = None
    if ground_truth:
        strands = rng.normal(0, 0.05, (frames, 4, 5, 3)).astype(np.float32)
        gt_path = write_ground_truth(root / "gt" / "strands.npz", strands)

    write_capture_json(root, fps=120, num_frames=frames, views=view_docs,
                       head={"mesh": "head.obj", "scalp_vertices": "scalp.json",
                             "parting_line": parting},
                       head_motion=motion_path, chessboard=board, masks=mask_docs,
                       ground_truth=gt_path, colmap=(root / "colmap") if colmap else None)
    return root
