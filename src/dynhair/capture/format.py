"""The capture folder, ``dynhair-capture/1``: what a loaded capture is, and how to write one.

A capture folder holds ``capture.json`` and the files it names (paths relative to the
folder)::

    {"format": "dynhair-capture/1", "fps": 120, "units": "m", "frames": T,
     "views": [{"name": "cam00", "frames": "views/cam00/%04d.png",   # or "video": "views/cam00.mp4"
                "camera": {"width": W, "height": H, "K": 3x3, "dist": [k1, k2, p1, p2, k3],
                           "R": 3x3, "t": [3]}}, ...],
     "colmap": "sparse/0",                 # optional: cameras for views without "camera"
     "head": {"mesh": "head.obj", "scalp_vertices": "scalp.json", "parting_line": [[x, y, z], ...]},
     "head_motion": "head_motion.json",    # optional, head → world per frame
     "chessboard": {"inner_corners": [6, 4], "square": 0.012, "corners_head": [[x, y, z], ...]},
     "masks": {"cam00": {"0": "masks/cam00_0000.png"}},   # optional painted hair masks
     "ground_truth": "gt/strands.npz"}      # optional (synthetic captures): (T, N, K, 3)

Cameras map world to camera (``x_cam = R @ X + t``, OpenCV axes and pixel centres); a
view without ``"camera"`` takes the COLMAP image with the same name stem (see
:mod:`dynhair.capture.colmap`). Frames are numbered from 0. Unknown top-level keys are
kept in :attr:`Capture.extra` (``dynhair info`` lists them, to catch typos).

:func:`dynhair.capture.load.load_capture` validates first (:mod:`dynhair.capture.validate`)
and raises :class:`~dynhair.capture.checks.CaptureError` listing every problem; this module
holds what a loaded capture is and the writers, below the validation (which builds
:class:`View` objects), so that neither imports the other's caller.

Examples
--------
>>> import tempfile, pathlib
>>> from dynhair.capture.load import load_capture
>>> from dynhair.capture.testing import make_tiny_capture
>>> root = make_tiny_capture(pathlib.Path(tempfile.mkdtemp()), views=2, frames=3)
>>> cap = load_capture(root)
>>> cap.num_frames, [v.name for v in cap.views], cap.view("cam01").source.read(2).shape
(3, ['cam00', 'cam01'], (48, 64, 3))
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._files import write_json
from .camera import Camera
from .head import Head, HeadMotion
from .views import FrameSource, decode_image

FORMAT = "dynhair-capture/1"


@dataclass(frozen=True)
class View:
    """One synchronised camera: its name, calibration and frames."""

    name: str
    camera: Camera
    source: FrameSource


@dataclass(frozen=True)
class Capture:
    """A validated capture folder.

    Attributes
    ----------
    root : Path, the folder holding ``capture.json``.
    fps : float, frames per second.
    num_frames : int, T (every view has exactly T frames).
    views : list of View.
    head : Head, in head coordinates (metres).
    head_motion : HeadMotion (T frames, head → world) or None (track from the
        chessboard, or assume a static head).
    chessboard : dict as in ``capture.json`` or None.
    masks : {view name: {frame: Path}} painted hair masks (may be empty).
    ground_truth : Path of the GT strands or None.
    extra : unknown top-level keys of ``capture.json``.
    """

    root: Path
    fps: float
    num_frames: int
    views: list[View]
    head: Head
    head_motion: HeadMotion | None = None
    chessboard: dict | None = None
    masks: dict[str, dict[int, Path]] = field(default_factory=dict)
    ground_truth: Path | None = None
    colmap: Path | None = None
    extra: dict = field(default_factory=dict)

    @property
    def view_names(self) -> list[str]:
        return [v.name for v in self.views]

    @property
    def duration(self) -> float:
        """Seconds covered by the frames."""
        return self.num_frames / self.fps

    def view(self, name: str) -> View:
        """The view called ``name``; ``KeyError`` listing the names otherwise."""
        for v in self.views:
            if v.name == name:
                return v
        raise KeyError(f"no view {name!r}; views are {', '.join(self.view_names)}")

    def head_pose(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        """Head → world ``(R (3, 3), t (3,))`` at ``frame``; identity without head motion."""
        if not 0 <= frame < self.num_frames:
            raise IndexError(f"frame {frame} outside [0, {self.num_frames})")
        if self.head_motion is None:
            return np.eye(3), np.zeros(3)
        return self.head_motion.R[frame].copy(), self.head_motion.t[frame].copy()

    def head_motion_between(self, t: int, t_prime: int) -> tuple[np.ndarray, np.ndarray]:
        """The head's rigid motion from frame t to t′ in world coordinates: ``(R (3, 3),
        T (3,))`` such that a point riding on the head at ``x`` (t) is at ``R x + T`` (t′)."""
        (R0, T0), (R1, T1) = self.head_pose(t), self.head_pose(t_prime)
        R = R1 @ R0.T
        return R, T1 - R @ T0

    def load_mask(self, view: str, frame: int) -> np.ndarray:
        """Painted hair mask → (H, W) bool (True = hair: any colour channel > half range,
        and alpha > half where the PNG has alpha)."""
        try:
            path = self.masks[view][int(frame)]
        except KeyError:
            have = [f"{v}:{t}" for v, d in self.masks.items() for t in d]
            raise KeyError(f"no mask for view {view!r} frame {frame}; masks: {have or 'none'}") from None
        return read_mask(path)

    def load_ground_truth(self, t0: int = 0, t1: int | None = None) -> np.ndarray:
        """GT strands of frames ``t0..t1-1`` → (t1-t0, N, K, 3) float32, world metres.

        ``.npz`` (array ``strands``) is read whole before slicing; ``.npy`` is memory-mapped
        and ``.zarr`` chunk-read, so only the asked frames are loaded.
        """
        if self.ground_truth is None:
            raise FileNotFoundError(f"capture {self.root} has no ground_truth")
        t1 = self.num_frames if t1 is None else t1
        return np.asarray(open_ground_truth(self.ground_truth)[t0:t1], dtype=np.float32)


def read_mask(path) -> np.ndarray:
    """Mask image → (H, W) bool, see :meth:`Capture.load_mask`."""
    img = decode_image(path)  # FrameReadError (one line, no libpng output) if unreadable
    half = np.iinfo(img.dtype).max / 2 if np.issubdtype(img.dtype, np.integer) else 0.5
    if img.ndim == 2:
        return img > half
    mask = (img[:, :, :3] > half).any(axis=2)
    if img.shape[2] == 4:
        mask &= img[:, :, 3] > half
    return mask


def open_ground_truth(path):
    """The GT array (T, N, K, 3), lazily where the format allows (npy: memmap, zarr)."""
    path = Path(path)
    if path.suffix == ".npz":
        with np.load(path) as z:
            key = "strands" if "strands" in z.files else z.files[0]
            return z[key]
    if path.suffix == ".npy":
        return np.load(path, mmap_mode="r")
    if path.suffix == ".zarr":
        import zarr

        node = zarr.open(str(path), mode="r")
        return node["strands"] if hasattr(node, "array_keys") else node
    raise ValueError(f"{path}: ground truth must be .npz, .npy or .zarr")


def ground_truth_header(path) -> tuple[tuple, np.dtype]:
    """``(shape, dtype)`` of the GT array without loading it (npz: the .npy header)."""
    path = Path(path)
    if path.suffix == ".npz":
        import zipfile

        with zipfile.ZipFile(path) as z:
            names = [n for n in z.namelist() if n.endswith(".npy")]
            if not names:
                raise ValueError("the .npz holds no array")
            name = "strands.npy" if "strands.npy" in names else names[0]
            with z.open(name) as f:
                major, _ = np.lib.format.read_magic(f)
                read_header = (np.lib.format.read_array_header_1_0 if major == 1
                               else np.lib.format.read_array_header_2_0)
                shape, _, dtype = read_header(f)
                return tuple(shape), np.dtype(dtype)
    a = open_ground_truth(path)
    return tuple(a.shape), np.dtype(a.dtype)


# --------------------------------------------------------------------------- writing
def _jsonable(x):
    if isinstance(x, Camera):
        return x.to_dict()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, Path):
        return x.as_posix()
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return x


def _relpath(root: Path, p) -> str:
    """Path as written in capture.json: relative to ``root`` when inside it, POSIX slashes."""
    p = Path(p)
    if p.is_absolute():
        try:
            p = p.relative_to(root)
        except ValueError:
            pass
    return p.as_posix()


def write_capture_json(root, *, fps: float, num_frames: int, views: list[dict], head: dict,
                       head_motion=None, chessboard: dict | None = None,
                       masks: dict | None = None, ground_truth=None, colmap=None,
                       extra: dict | None = None) -> Path:
    """Write ``root/capture.json`` atomically (the files it names are written separately).

    Parameters
    ----------
    root : capture folder (created if missing).
    fps : frames per second; num_frames : T.
    views : list of ``{"name": str, "camera": Camera | dict | None,
        "frames": "views/cam00/%04d.png"}`` or ``{..., "video": "views/cam00.mp4"}``;
        ``camera=None`` (or absent) takes the camera from ``colmap``.
    head : ``{"mesh": path, "scalp_vertices": path, "parting_line": (L, 3) metres}``
        (``parting_line`` optional).
    head_motion : path of ``head_motion.json`` (see
        :func:`~dynhair.capture.head.write_head_motion_json`) or None.
    chessboard : ``{"inner_corners": [c, r], "square": metres, "corners_head": (c·r, 3)}``.
    masks : ``{view: {frame: path}}``.
    ground_truth : path of the GT strands file.
    colmap : folder with COLMAP ``cameras.txt`` + ``images.txt``.
    extra : more top-level keys (must not collide with the format's).

    Returns
    -------
    Path of the written ``capture.json``.
    """
    root = Path(root)
    doc: dict = {"format": FORMAT, "fps": fps, "units": "m", "frames": int(num_frames)}
    out_views = []
    for v in views:
        if ("frames" in v) == ("video" in v):
            raise ValueError(f"view {v.get('name')!r}: give exactly one of 'frames' or 'video'")
        d = {"name": str(v["name"])}
        if "frames" in v:
            d["frames"] = _relpath(root, v["frames"])
        else:
            d["video"] = _relpath(root, v["video"])
        if v.get("camera") is not None:
            d["camera"] = _jsonable(v["camera"])
        out_views.append(d)
    doc["views"] = out_views
    if colmap is not None:
        doc["colmap"] = _relpath(root, colmap)
    h = {"mesh": _relpath(root, head["mesh"]),
         "scalp_vertices": _relpath(root, head["scalp_vertices"])}
    if head.get("parting_line") is not None:
        h["parting_line"] = np.asarray(head["parting_line"], np.float64).reshape(-1, 3).tolist()
    doc["head"] = h
    if head_motion is not None:
        doc["head_motion"] = _relpath(root, head_motion)
    if chessboard is not None:
        doc["chessboard"] = _jsonable(chessboard)
    if masks:
        doc["masks"] = {str(view): {str(int(t)): _relpath(root, p) for t, p in frames.items()}
                        for view, frames in masks.items()}
    if ground_truth is not None:
        doc["ground_truth"] = _relpath(root, ground_truth)
    for k, val in (extra or {}).items():
        if k in doc:
            raise ValueError(f"extra key {k!r} collides with a capture.json key")
        doc[k] = _jsonable(val)
    return write_json(root / "capture.json", doc, indent=1)


def write_ground_truth(path, strands) -> Path:
    """Write GT strands (T, N, K, 3) world metres as ``.npz`` (array ``strands``, float32),
    atomically."""
    from ._files import atomic_write

    a = np.asarray(strands, np.float32)
    if a.ndim != 4 or a.shape[3] != 3:
        raise ValueError(f"strands must be (T, N, K, 3), got {a.shape}")
    with atomic_write(path, "wb") as f:
        np.savez_compressed(f, strands=a)
    return Path(path)
