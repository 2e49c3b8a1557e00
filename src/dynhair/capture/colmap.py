"""Cameras from and to COLMAP's text model (``cameras.txt`` + ``images.txt``).

COLMAP conventions and their conversion to ours (:mod:`dynhair.capture.camera`):

* ``images.txt`` poses are world → camera, ``x_cam = R(q) @ X + t``, the same direction
  and axes (x right, y down, z forward) as OpenCV: ``R, t`` carry over unchanged.
* quaternions are written **w first**: ``QW QX QY QZ``.
* COLMAP puts the centre of the top-left pixel at (0.5, 0.5), OpenCV at (0, 0):
  ``cx_opencv = cx_colmap - 0.5`` (same for ``cy``). Focal lengths are unchanged.
* camera models read: ``SIMPLE_PINHOLE`` (f, cx, cy), ``PINHOLE`` (fx, fy, cx, cy),
  ``SIMPLE_RADIAL`` (f, cx, cy, k), ``RADIAL`` (f, cx, cy, k1, k2), ``OPENCV``
  (fx, fy, cx, cy, k1, k2, p1, p2) and ``FULL_OPENCV`` when its k4..k6 are zero (then it
  is OpenCV's 5-coefficient model). COLMAP's radial/tangential terms are OpenCV's.
  Others (fisheye, FOV, thin-prism) have no equivalent in our model: a clear error.

In ``capture.json``, a top-level ``"colmap": "path/to/sparse_text_dir"`` (relative to
the capture folder) supplies the cameras: a view whose ``"camera"`` is omitted takes the
COLMAP image whose file-name stem equals the view name (``cam00.png`` → view ``cam00``).
A view that gives ``"camera"`` explicitly keeps it.

Examples
--------
>>> import numpy as np
>>> quaternion_to_rotation([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)]).round(6) + 0.0
array([[ 0., -1.,  0.],
       [ 1.,  0.,  0.],
       [ 0.,  0.,  1.]])
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._files import atomic_write
from .camera import Camera

# model name → (parameter names, builder (params) → (fx, fy, cx, cy, dist[5]))
_MODELS = {
    "SIMPLE_PINHOLE": (("f", "cx", "cy"), lambda p: (p[0], p[0], p[1], p[2], [])),
    "PINHOLE": (("fx", "fy", "cx", "cy"), lambda p: (p[0], p[1], p[2], p[3], [])),
    "SIMPLE_RADIAL": (("f", "cx", "cy", "k"), lambda p: (p[0], p[0], p[1], p[2], [p[3]])),
    "RADIAL": (("f", "cx", "cy", "k1", "k2"),
               lambda p: (p[0], p[0], p[1], p[2], [p[3], p[4]])),
    "OPENCV": (("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"),
               lambda p: (p[0], p[1], p[2], p[3], p[4:8])),
    "FULL_OPENCV": (("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"),
                    lambda p: (p[0], p[1], p[2], p[3], p[4:9])),
}


class ColmapError(ValueError):
    """A COLMAP text model that cannot be read (the message names file and line)."""


def quaternion_to_rotation(q) -> np.ndarray:
    """(4,) unit quaternion ``(w, x, y, z)`` → (3, 3) float64 rotation (normalised first)."""
    w, x, y, z = np.asarray(q, np.float64) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def rotation_to_quaternion(R) -> np.ndarray:
    """(3, 3) rotation → (4,) quaternion ``(w, x, y, z)`` with ``w >= 0`` (Shepperd's method)."""
    R = np.asarray(R, np.float64)
    tr = np.trace(R)
    i = int(np.argmax([tr, R[0, 0], R[1, 1], R[2, 2]]))
    if i == 0:
        s = 2 * np.sqrt(1 + tr)
        q = [s / 4, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif i == 1:
        s = 2 * np.sqrt(1 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, s / 4, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif i == 2:
        s = 2 * np.sqrt(1 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, s / 4, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2 * np.sqrt(1 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, s / 4]
    q = np.asarray(q) / np.linalg.norm(q)
    return -q if q[0] < 0 else q


def _data_lines(path: Path):
    """(line number, text) of the non-comment lines; blank lines kept (images.txt needs them)."""
    if not path.is_file():
        raise ColmapError(f"{path}: missing (export the model with "
                          "`colmap model_converter --output_type TXT`)")
    try:
        with open(path, encoding="utf-8") as f:
            return [(i + 1, line.rstrip("\r\n")) for i, line in enumerate(f)
                    if not line.startswith("#")]
    except UnicodeDecodeError as exc:
        raise ColmapError(f"{path}: not a COLMAP text file (not UTF-8 text at byte {exc.start}; "
                          "export the model with `colmap model_converter --output_type TXT`)"
                          ) from None


def _read_intrinsics(path: Path) -> dict[int, tuple[str, int, int, np.ndarray]]:
    cams = {}
    for lineno, line in _data_lines(path):
        tok = line.split()
        if not tok:
            continue
        where = f"{path}, line {lineno}"
        if len(tok) < 4:
            raise ColmapError(f"{where}: expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]")
        model = tok[1]
        if model not in _MODELS:
            raise ColmapError(f"{where}: camera model {model} is not supported; re-run COLMAP "
                              f"with one of {', '.join(_MODELS)} (or undistort the images "
                              "and export PINHOLE)")
        names = _MODELS[model][0]
        try:
            cam_id, w, h = int(tok[0]), int(tok[2]), int(tok[3])
            params = np.array([float(v) for v in tok[4:]])
        except ValueError as e:
            raise ColmapError(f"{where}: {e}") from None
        if len(params) != len(names):
            raise ColmapError(f"{where}: {model} has {len(names)} parameters "
                              f"({' '.join(names)}), got {len(params)}")
        if model == "FULL_OPENCV" and np.any(params[9:] != 0):
            raise ColmapError(f"{where}: FULL_OPENCV with non-zero k4..k6 (rational model) is "
                              "not supported; calibrate with the OPENCV model")
        cams[cam_id] = (model, w, h, params)
    return cams


def read_colmap_cameras(folder) -> dict[str, Camera]:
    """Read ``cameras.txt`` + ``images.txt`` → ``{image name stem: Camera}`` (OpenCV convention).

    Raises
    ------
    ColmapError
        Missing files, unsupported models, malformed lines, unknown camera ids, or two
        images with the same stem.
    """
    folder = Path(folder)
    intrinsics = _read_intrinsics(folder / "cameras.txt")
    images_path = folder / "images.txt"
    lines = _data_lines(images_path)
    out: dict[str, Camera] = {}
    i = 0
    while i < len(lines):
        lineno, line = lines[i]
        tok = line.split()
        if not tok:  # a blank line: an empty POINTS2D line or trailing whitespace
            i += 1
            continue
        i += 2  # every image line is followed by its POINTS2D line
        where = f"{images_path}, line {lineno}"
        if len(tok) < 10:
            raise ColmapError(f"{where}: expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME")
        try:
            q = np.array([float(v) for v in tok[1:5]])
            t = np.array([float(v) for v in tok[5:8]])
            cam_id = int(tok[8])
        except ValueError as e:
            raise ColmapError(f"{where}: {e}") from None
        if cam_id not in intrinsics:
            raise ColmapError(f"{where}: camera id {cam_id} is not in cameras.txt")
        if not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-12:
            raise ColmapError(f"{where}: invalid quaternion {q.tolist()}")
        name = " ".join(tok[9:])
        stem = Path(name).stem
        if stem in out:
            raise ColmapError(f"{where}: two images have the stem {stem!r}; rename them so "
                              "each view's image name is unique")
        model, w, h, params = intrinsics[cam_id]
        fx, fy, cx, cy, dist = _MODELS[model][1](params)
        K = [[fx, 0.0, cx - 0.5], [0.0, fy, cy - 0.5], [0.0, 0.0, 1.0]]
        out[stem] = Camera(w, h, K, quaternion_to_rotation(q), t, dist)
    return out


def write_colmap_cameras(folder, cameras: dict[str, Camera], image_suffix: str = ".png") -> Path:
    """Write ``cameras.txt``, ``images.txt`` and an empty ``points3D.txt`` (atomically).

    Each camera gets the simplest exact model: ``PINHOLE`` without distortion,
    ``OPENCV`` with k1, k2, p1, p2, ``FULL_OPENCV`` when k3 is non-zero. Image names are
    ``name + image_suffix``. Skewed intrinsics cannot be written (COLMAP has no skew).
    """
    folder = Path(folder)
    cam_lines, img_lines = [], []
    for i, (name, cam) in enumerate(cameras.items(), start=1):
        K = cam.K
        if abs(K[0, 1]) > 1e-12:
            raise ValueError(f"camera {name!r}: COLMAP has no skew term (K[0, 1] = {K[0, 1]})")
        fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2] + 0.5, K[1, 2] + 0.5
        k1, k2, p1, p2, k3 = cam.dist
        if not cam.has_distortion:
            model, params = "PINHOLE", [fx, fy, cx, cy]
        elif k3 == 0:
            model, params = "OPENCV", [fx, fy, cx, cy, k1, k2, p1, p2]
        else:
            model, params = "FULL_OPENCV", [fx, fy, cx, cy, k1, k2, p1, p2, k3, 0, 0, 0]
        cam_lines.append(f"{i} {model} {cam.width} {cam.height} "
                         + " ".join(f"{v:.17g}" for v in params))
        q = rotation_to_quaternion(cam.R)
        img_lines.append(f"{i} " + " ".join(f"{v:.17g}" for v in (*q, *cam.t))
                         + f" {i} {name}{image_suffix}")
        img_lines.append("")  # no 2D points
    header = "# written by dynhair\n"
    with atomic_write(folder / "cameras.txt") as f:
        f.write(header + "# CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
                + "\n".join(cam_lines) + "\n")
    with atomic_write(folder / "images.txt") as f:
        f.write(header + "# IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n"
                "# POINTS2D[] as (X, Y, POINT3D_ID)\n" + "\n".join(img_lines) + "\n")
    with atomic_write(folder / "points3D.txt") as f:
        f.write(header)
    return folder
