"""A synthetic calibration recording: a ChArUco board moved through the rig, with GT cameras.

``dynhair synth OUT --preset calibration`` writes::

    capture.json             the true cameras: {"format", "fps", "units", "frames", "views":
                             [{"name", "frames": "views/cam00/%04d.png", "camera"}]} (no head:
                             this is a calibration recording, not a hair capture)
    board.json               the board (what ``dynhair calibrate`` reads)
    views/<view>/%04d.png    one frame per board pose
    gt/board_poses.json      board → world per frame: {"R": (T, 3, 3), "t": (T, 3)}
    synth.json               config and seed

The cameras come from :func:`dynhair.synth.rig.rig_cameras`, the function every preset
places its rig with: ``--preset calibration --views 6 --size 320x240`` films exactly the
``demo`` preset's cameras (same seed, same distortion setting).

Rendering is exact projection, per pixel: each of ``ss × ss`` sub-pixel samples is
back-projected through the camera (lens distortion inverted where the rig has any), met
with the board's plane and looked up in a high-resolution texture of the printed board;
the samples are averaged, then a little blur (σ = 0.5 px) and sensor noise are added.
The board is a 7 × 5 ChArUco of 50 mm squares (37 mm DICT_4X4_50 markers) on white
paper; its poses sweep twice round the rig, each tilted and rolled at random, so every
camera sees it from several angles and neighbouring cameras share sightings.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from ..calibrate.board import Board, write_board_json
from ..capture._files import write_json
from ..capture.camera import Camera
from .presets import SynthConfig

BOARD = Board.charuco((7, 5), square_mm=50.0, marker_mm=37.0, dictionary="DICT_4X4_50")
BACKGROUND, BACK_OF_BOARD = 0.3, 0.7


def _frame(normal: np.ndarray, roll: float) -> np.ndarray:
    """Board → world rotation whose printed side faces ``normal`` (unit, world)."""
    z = -normal / np.linalg.norm(normal)
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c, s = np.cos(roll), np.sin(roll)
    return np.stack([c * x + s * y, -s * x + c * y, z], axis=1)


def board_poses(num_poses: int, seed: int, board: Board = BOARD,
                target=(0.0, 0.0, -0.02)) -> tuple[np.ndarray, np.ndarray]:
    """Board → world poses of the recording: ``X_world = R @ X_board + t``.

    The printed side faces longitudes sweeping twice over −150°..150° (0 = +y, the rig's
    convention), latitudes in −5°..35°, tilted up to 35° off that direction and rolled up
    to ±40°; the board centre is within ±6 cm of ``target``.

    Returns
    -------
    R : (T, 3, 3) float64; t : (T, 3) float64 metres.
    """
    rng = np.random.default_rng(seed)
    n = int(num_poses)
    half = (n + 1) // 2
    lon = np.concatenate([np.linspace(-150, 150, half), np.linspace(150, -150, n - half)])
    lon = np.radians(lon + rng.uniform(-5, 5, n))
    lat = np.radians(rng.uniform(-5, 35, n))
    centre_board = np.append(0.5 * (np.array(board.inner_corners) - 1) * board.square_mm / 1e3, 0)
    Rs, ts = [], []
    for k in range(n):
        normal = np.array([np.cos(lat[k]) * np.sin(lon[k]), np.cos(lat[k]) * np.cos(lon[k]),
                           np.sin(lat[k])])
        axis = np.cross(normal, rng.normal(size=3))
        axis *= np.radians(rng.uniform(0, 35)) / np.linalg.norm(axis)
        normal = cv2.Rodrigues(axis)[0] @ normal
        R = _frame(normal, np.radians(rng.uniform(-40, 40)))
        centre = np.asarray(target) + rng.uniform(-0.06, 0.06, 3)
        Rs.append(R)
        ts.append(centre - R @ centre_board)
    return np.array(Rs), np.array(ts)


def render_board(camera: Camera, R_b: np.ndarray, t_b: np.ndarray, texture: np.ndarray,
                 origin_px: float, px_per_m: float, ss: int = 3) -> np.ndarray:
    """Grey image (H, W) float32 in 0..1 of the board seen by ``camera`` (no noise yet).

    Parameters
    ----------
    camera : the view.
    R_b, t_b : board → world pose.
    texture : (h, w) float32 in 0..1, the printed board (:meth:`Board.texture` / 255).
    origin_px : from :meth:`Board.texture`; ``px_per_m`` the texture's resolution.
    ss : sub-pixel samples per pixel side (``ss²`` averaged per pixel).
    """
    W, H = camera.width, camera.height
    image = np.full((H, W), BACKGROUND, np.float32)
    M = R_b.T @ camera.R.T                      # camera → board rotation
    o = R_b.T @ (camera.center - t_b)           # camera centre in board coordinates
    th, tw = texture.shape
    sheet = np.array([[x, y, 0.0] for x in (0, tw) for y in (0, th)])
    sheet = (sheet[:, :2] - origin_px - 0.5) / px_per_m
    sheet_world = np.c_[sheet, np.zeros(4)] @ R_b.T + t_b
    uv, depth = camera.project(sheet_world)
    if np.any(depth <= 0):
        return image
    x0, y0 = np.maximum(np.floor(uv.min(0)).astype(int) - 2, 0)
    x1, y1 = np.minimum(np.ceil(uv.max(0)).astype(int) + 3, [W, H])
    if x1 <= x0 or y1 <= y0:
        return image
    front = o[2] < 0                            # the printed side faces −z
    tex = texture if front else np.full_like(texture, BACK_OF_BOARD)
    size = ((x1 - x0) * ss, (y1 - y0) * ss)
    if camera.has_distortion:                   # per sample: undistort, meet the plane
        # the inverse distortion at the pixel centres, linearly interpolated to the samples
        # (cv2.resize puts fine sample a at coarse (a + 0.5) / ss - 0.5, the samples' place)
        gx, gy = np.meshgrid(np.arange(x0, x1, dtype=np.float64),
                             np.arange(y0, y1, dtype=np.float64))
        xn = camera.pixel_to_normalized(np.stack([gx.ravel(), gy.ravel()], 1))
        xn = np.stack([cv2.resize(xn[:, k].reshape(gx.shape), size,
                                  interpolation=cv2.INTER_LINEAR)
                       .ravel() for k in (0, 1)], axis=1)
        d = np.c_[xn, np.ones(len(xn))] @ M.T   # ray directions in board coordinates
        lam = -o[2] / np.where(np.abs(d[:, 2]) < 1e-12, 1e-12, d[:, 2])
        hit = o[:2] + lam[:, None] * d[:, :2]
        hit[lam <= 0] = -1e3
        mx = (origin_px + px_per_m * hit[:, 0]).reshape(size[::-1]).astype(np.float32)
        my = (origin_px + px_per_m * hit[:, 1]).reshape(size[::-1]).astype(np.float32)
        fine = cv2.remap(tex, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                         borderValue=BACKGROUND)
    else:                                       # a pinhole: one plane homography
        R_cb, t_cb = camera.R @ R_b, camera.R @ t_b + camera.t
        board_to_image = camera.K @ np.c_[R_cb[:, :2], t_cb]
        texture_to_board = np.linalg.inv([[px_per_m, 0, origin_px], [0, px_per_m, origin_px],
                                          [0, 0, 1]])
        image_to_fine = np.array([[ss, 0, ss * (0.5 - x0) - 0.5],
                                  [0, ss, ss * (0.5 - y0) - 0.5], [0, 0, 1]])
        fine = cv2.warpPerspective(tex, image_to_fine @ board_to_image @ texture_to_board, size,
                                   flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                                   borderValue=BACKGROUND)
    image[y0:y1, x0:x1] = cv2.resize(fine, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
    return image


def build_calibration_recording(root: Path, cfg: SynthConfig, seed: int, progress: bool) -> None:
    """Write the recording described in the module docstring into ``root``."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from .rig import camera_names, rig_cameras

    root = Path(root)
    cameras = rig_cameras(cfg, seed)
    names = camera_names(cfg.views)
    seeds = np.random.SeedSequence([seed, 31]).generate_state(2)
    R_b, t_b = board_poses(cfg.frames, int(seeds[0]))
    px_per_mm = 3.0 * max(1.0, cfg.width / 640)
    texture, origin_px = BOARD.texture(px_per_mm)
    texture = texture.astype(np.float32) / 255
    rng = np.random.default_rng(int(seeds[1]))
    light = rng.uniform(0.85, 1.0, cfg.frames)
    bar = Progress(TextColumn("[bold]{task.description:<22}"), BarColumn(), MofNCompleteColumn(),
                   TimeElapsedColumn(), disable=not progress)
    with bar:
        task = bar.add_task("rendering view·frames", total=cfg.views * cfg.frames)
        for name, cam in zip(names, cameras):
            folder = root / "views" / name
            folder.mkdir(parents=True)
            for f in range(cfg.frames):
                g = render_board(cam, R_b[f], t_b[f], texture, origin_px, px_per_mm * 1000)
                g = BACKGROUND + light[f] * (g - BACKGROUND)
                g = cv2.GaussianBlur(g, (0, 0), 0.5) + rng.normal(0, cfg.noise, g.shape)
                g8 = np.clip(np.rint(g * 255), 0, 255).astype(np.uint8)
                cv2.imwrite(str(folder / f"{f:04d}.png"), g8)
                bar.advance(task, 1)
    write_board_json(root / "board.json", BOARD)
    (root / "gt").mkdir()
    write_json(root / "gt" / "board_poses.json", {"R": R_b.tolist(), "t": t_b.tolist()})
    write_json(root / "capture.json", {
        "format": "dynhair-capture/1", "fps": cfg.fps, "units": "m", "frames": cfg.frames,
        "views": [{"name": n, "frames": f"views/{n}/%04d.png", "camera": c.to_dict()}
                  for n, c in zip(names, cameras)]})
    (root / "synth.json").write_text(json.dumps(
        {"generator": "dynhair.synth", "preset": "calibration", "seed": seed,
         "config": cfg.to_dict(), "board": BOARD.to_dict()}, indent=1))
