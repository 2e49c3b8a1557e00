"""The pieces of capture validation: :class:`Problem`, :class:`CaptureError`, and the
checks of cameras, head, head motion, chessboard, masks and ground truth.

:class:`Report` collects problems for one capture folder; :mod:`dynhair.capture.validate`
adds the view checks and walks ``capture.json``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .camera import Camera
from .format import ground_truth_header, read_mask
from .head import Head, HeadMotion, read_head_motion_json, read_obj, read_scalp_json
from .views import FrameReadError

ROT_TOL = 1e-3  # |R^T R - I| allowed: float32-rounded matrices pass, hand-typed typos do not

@dataclass(frozen=True)
class Problem:
    """One thing wrong with a capture: ``file`` (relative to the capture folder), ``message``
    (what is wrong), ``fix`` (what to do)."""

    file: str
    message: str
    fix: str

    def __str__(self) -> str:
        return f"{self.file}: {self.message} (fix: {self.fix})"


class CaptureError(ValueError):
    """The capture folder has problems; ``.problems`` lists them all."""

    def __init__(self, problems: list[Problem], root=None):
        self.problems = list(problems)
        self.root = root
        n = len(self.problems)
        head = f"{n} problem{'s' if n != 1 else ''} in capture {root}:"
        super().__init__("\n".join([head] + [f"  - {p}" for p in self.problems]))



def matrix(value, shape) -> np.ndarray | None:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    return a if a.shape == shape else None


def rotation_issue(R: np.ndarray) -> str | None:
    if not np.all(np.isfinite(R)):
        return "has non-finite entries"
    err = np.abs(R.T @ R - np.eye(3)).max()
    if err > ROT_TOL:
        return f"is not orthonormal (max |RᵀR − I| = {err:.2g})"
    if np.linalg.det(R) < 0:
        return "is a reflection (det = −1), not a rotation"
    return None


def json_file(ins: Report, path: Path, what: str):
    rel = ins.rel(path)
    if not path.is_file():
        ins.add(rel, f"{what} file is missing", f"create {rel} or correct its path in capture.json")
        return None
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except json.JSONDecodeError as e:
        ins.add(rel, f"invalid JSON at line {e.lineno}, column {e.colno}: {e.msg}",
                "fix the syntax there (a trailing comma or a missing quote is usual)")
    except (OSError, UnicodeDecodeError) as e:
        ins.add(rel, f"cannot read: {e}", "check the file's permissions and encoding (UTF-8)")
    return None


class Report:
    """Problems found in one capture folder, with paths relative to it."""

    def __init__(self, path):
        path = Path(path)
        self.json_path = path if path.suffix == ".json" else path / "capture.json"
        self.root = self.json_path.parent
        self.problems: list[Problem] = []

    def add(self, file: str, message: str, fix: str) -> None:
        self.problems.append(Problem(file, message, fix))

    def rel(self, p) -> str:
        try:
            return Path(p).relative_to(self.root).as_posix()
        except ValueError:
            return str(p)

    def json_add(self, message: str, fix: str) -> None:
        self.add(self.json_path.name, message, fix)

    # ------------------------------------------------------------------ cameras
    def camera(self, d, where: str) -> Camera | None:
        if not isinstance(d, dict):
            self.json_add(f"{where} must be an object with width, height, K, R, t",
                          "see the camera object in the capture format")
            return None
        ok = True
        for key in ("width", "height"):
            v = d.get(key)
            if not isinstance(v, int) or isinstance(v, bool) or v <= 0:
                self.json_add(f"{where}.{key} = {v!r} must be a positive integer",
                              "set the image size in pixels")
                ok = False
        K = matrix(d.get("K"), (3, 3))
        if K is None:
            self.json_add(f"{where}.K must be a 3x3 matrix, got {shape_of(d.get('K'))}",
                          "write K as [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]")
            ok = False
        elif not np.all(np.isfinite(K)):
            self.json_add(f"{where}.K has non-finite entries", "fix the calibration")
            ok = False
        else:
            if K[0, 0] <= 0 or K[1, 1] <= 0:
                self.json_add(f"{where}.K has non-positive focal length "
                              f"(fx = {K[0, 0]:g}, fy = {K[1, 1]:g})",
                              "focal lengths are positive, in pixels")
                ok = False
            if np.any(K[[1, 2, 2], [0, 0, 1]] != 0) or K[2, 2] != 1:
                self.json_add(f"{where}.K must have the form [[fx, s, cx], [0, fy, cy], [0, 0, 1]]",
                              "fix the calibration matrix layout (is it transposed?)")
                ok = False
            w, h = d.get("width"), d.get("height")
            if ok and not (-0.5 <= K[0, 2] <= w - 0.5 and -0.5 <= K[1, 2] <= h - 0.5):
                self.json_add(f"{where}.K principal point ({K[0, 2]:g}, {K[1, 2]:g}) lies "
                              f"outside the {w}x{h} image",
                              "cx, cy are in pixels (not normalised); check width/height")
                ok = False
        R = matrix(d.get("R"), (3, 3))
        if R is None:
            self.json_add(f"{where}.R must be a 3x3 matrix, got {shape_of(d.get('R'))}",
                          "give the world-to-camera rotation as 3 rows of 3 numbers")
            ok = False
        else:
            issue = rotation_issue(R)
            if issue:
                self.json_add(f"{where}.R {issue}",
                              "give a world-to-camera rotation matrix (re-orthonormalise with "
                              "an SVD if it was rounded)")
                ok = False
        t = matrix(d.get("t"), (3,))
        if t is None or not np.all(np.isfinite(t)):
            self.json_add(f"{where}.t must be 3 finite numbers", "world-to-camera translation, metres")
            ok = False
        dist = d.get("dist", [0.0] * 5)
        dist_a = matrix(dist, (len(dist),)) if isinstance(dist, list) else None
        if dist_a is None or len(dist_a) > 5 or not np.all(np.isfinite(dist_a)):
            self.json_add(f"{where}.dist must be up to 5 finite numbers [k1, k2, p1, p2, k3]",
                          "use OpenCV's 5-coefficient model (undistort the images otherwise)")
            ok = False
        return Camera.from_dict(d) if ok else None

    # -------------------------------------------------------------------- views
    def head(self, d) -> Head | None:
        if not isinstance(d, dict) or not isinstance(d.get("mesh"), str) \
                or not isinstance(d.get("scalp_vertices"), str):
            self.json_add('"head" must be {"mesh": "head.obj", "scalp_vertices": "scalp.json", '
                          '"parting_line": [[x, y, z], ...]}', "add the head block")
            return None
        mesh_path = self.root / d["mesh"]
        vertices = faces = None
        if not mesh_path.is_file():
            self.add(d["mesh"], "head mesh is missing", "export the head mesh as OBJ (metres, "
                     "head coordinates) there or fix head.mesh")
        else:
            try:
                vertices, faces = read_obj(mesh_path)
            except ValueError as e:
                self.add(d["mesh"], f"head mesh unreadable: {e}", "re-export it as a triangle "
                         "OBJ without reordering vertices")
            else:
                if not np.all(np.isfinite(vertices)):
                    self.add(d["mesh"], "head mesh has non-finite vertices", "re-export the mesh")
                    vertices = None
        scalp = None
        scalp_path = self.root / d["scalp_vertices"]
        doc = json_file(self, scalp_path, "scalp")
        if doc is not None:
            try:
                scalp = read_scalp_json(scalp_path)
            except ValueError as e:
                self.add(d["scalp_vertices"], str(e), 'write {"vertices": [0, 5, ...]}')
            else:
                if scalp.size == 0:
                    self.add(d["scalp_vertices"], "no scalp vertices", "list the mesh vertices "
                             "hair grows from")
                    scalp = None
                elif vertices is not None:
                    bad = scalp[(scalp < 0) | (scalp >= len(vertices))]
                    if bad.size:
                        self.add(d["scalp_vertices"], f"{bad.size} scalp indices out of range "
                                 f"of the mesh's {len(vertices)} vertices (e.g. {int(bad[0])})",
                                 "indices are 0-based into head.mesh's vertices; was the mesh "
                                 "re-exported with a different vertex order?")
                        scalp = None
        parting = np.zeros((0, 3))
        if d.get("parting_line") is not None:
            p = np.asarray(d["parting_line"], dtype=object)
            try:
                parting = np.asarray(d["parting_line"], np.float64)
                if parting.ndim != 2 or parting.shape[1] != 3 or not np.all(np.isfinite(parting)):
                    raise ValueError
            except (TypeError, ValueError):
                self.json_add(f"head.parting_line must be a list of [x, y, z] points, got shape "
                              f"{p.shape}", "give the parting line as 3D points, head coordinates")
                parting = None
        if vertices is None or scalp is None or parting is None:
            return None
        return Head(vertices, faces, scalp, parting)

    def head_motion(self, rel_path, T: int | None) -> HeadMotion | None:
        if not isinstance(rel_path, str):
            self.json_add("head_motion must be a file path", 'write "head_motion": "head_motion.json"')
            return None
        path = self.root / rel_path
        if json_file(self, path, "head motion") is None:
            return None
        try:
            motion = read_head_motion_json(path)
        except ValueError as e:
            self.add(rel_path, str(e), 'write {"frames": [{"R": 3x3, "t": [x, y, z]}, ...]}')
            return None
        ok = True
        if T is not None and motion.num_frames != T:
            self.add(rel_path, f"head motion has {motion.num_frames} frames, the capture {T}",
                     "give one head pose per frame")
            ok = False
        bad = [(i, issue) for i, R in enumerate(motion.R) if (issue := rotation_issue(R))]
        if bad:
            self.add(rel_path, f"{len(bad)} frames have an invalid R (frame {bad[0][0]}: R "
                     f"{bad[0][1]})", "each R must be a rotation matrix (head → world)")
            ok = False
        if not np.all(np.isfinite(motion.t)):
            self.add(rel_path, "non-finite t", "each t must be 3 finite numbers (metres)")
            ok = False
        return motion if ok else None

    def chessboard(self, d) -> dict | None:
        fix = ('write {"inner_corners": [cols, rows], "square": metres, '
               '"corners_head": [[x, y, z], ...]}')
        if not isinstance(d, dict):
            self.json_add("chessboard must be an object", fix)
            return None
        ic = d.get("inner_corners")
        if not (isinstance(ic, list) and len(ic) == 2
                and all(isinstance(c, int) and c >= 2 for c in ic)):
            self.json_add(f"chessboard.inner_corners = {ic!r} must be two integers >= 2", fix)
            return None
        sq = d.get("square")
        if not isinstance(sq, (int, float)) or not np.isfinite(sq) or sq <= 0:
            self.json_add(f"chessboard.square = {sq!r} must be a positive length in metres", fix)
            return None
        if d.get("corners_head") is not None:
            c = matrix(d["corners_head"], (ic[0] * ic[1], 3))
            if c is None or not np.all(np.isfinite(c)):
                self.json_add(f"chessboard.corners_head must be {ic[0] * ic[1]} points [x, y, z], "
                              f"got {shape_of(d['corners_head'])}", fix)
                return None
        return d

    def masks(self, d, cameras: dict[str, Camera | None], T: int | None) -> dict:
        fix = 'write {"cam00": {"0": "masks/cam00_0000.png"}}'
        out: dict[str, dict[int, Path]] = {}
        if not isinstance(d, dict):
            self.json_add("masks must be an object {view: {frame: path}}", fix)
            return out
        for view, frames in d.items():
            if view not in cameras:
                self.json_add(f"masks name view {view!r}, which is not a view",
                              f"use one of {', '.join(cameras) or 'the view names'}")
                continue
            if not isinstance(frames, dict):
                self.json_add(f"masks.{view} must be an object {{frame: path}}", fix)
                continue
            for key, rel_path in frames.items():
                try:
                    t = int(key)
                except ValueError:
                    self.json_add(f"masks.{view} key {key!r} is not a frame number", fix)
                    continue
                if T is not None and not 0 <= t < T:
                    self.json_add(f"masks.{view} frame {t} outside [0, {T})", fix)
                    continue
                path = self.root / str(rel_path)
                if not path.is_file():
                    self.add(str(rel_path), f"mask for view {view}, frame {t} is missing",
                             "paint the mask (white = hair) there or fix the path")
                    continue
                try:
                    m = read_mask(path)
                except FrameReadError:
                    self.add(str(rel_path), "mask image cannot be read", "save it as PNG")
                    continue
                cam = cameras[view]
                if cam is not None and m.shape != (cam.height, cam.width):
                    self.add(str(rel_path), f"mask is {m.shape[1]}x{m.shape[0]}, view {view} is "
                             f"{cam.width}x{cam.height}", "paint the mask at the frame's size")
                    continue
                out.setdefault(view, {})[t] = path
        return out

    def ground_truth(self, rel_path, T: int | None) -> Path | None:
        if not isinstance(rel_path, str):
            self.json_add("ground_truth must be a file path", 'write "ground_truth": "gt/strands.npz"')
            return None
        path = self.root / rel_path
        if not path.exists():
            self.add(rel_path, "ground-truth file is missing", "regenerate the synthetic capture "
                     "or remove ground_truth from capture.json")
            return None
        try:
            shape, dtype = ground_truth_header(path)
        except Exception as e:  # zip/npy/zarr errors vary; all mean unreadable
            self.add(rel_path, f"ground truth unreadable: {e}", "rewrite it with "
                     "dynhair.capture.write_ground_truth")
            return None
        if len(shape) != 4 or shape[3] != 3 or dtype.kind != "f":
            self.add(rel_path, f"ground truth must be float (T, N, K, 3), got {dtype} {shape}",
                     "store strands as (frames, strands, points, xyz)")
            return None
        if T is not None and shape[0] != T:
            self.add(rel_path, f"ground truth has {shape[0]} frames, the capture {T}",
                     "store one frame of strands per captured frame")
            return None
        return path


def shape_of(value) -> str:
    try:
        return str(np.asarray(value, dtype=np.float64).shape)
    except (TypeError, ValueError):
        return repr(value)[:40]


def strip_path(e: Exception, path) -> str:
    """Exception text without the leading ``path:`` (the Problem already names the file)."""
    s = str(e)
    prefix = f"{path}: " if path is not None else ""
    return s[len(prefix):] if prefix and s.startswith(prefix) else s
