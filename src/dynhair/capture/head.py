"""The head: mesh, scalp, parting line and its rigid motion over the sequence.

Head coordinates are metres in the frame the mesh is modelled in. ``head_motion``
maps head to world per frame: ``X_world = R[t] @ X_head + t[t]``.

Files (``dynhair-capture/1``):

* ``head.obj`` — Wavefront OBJ, read with trimesh (``process=False,
  maintain_order=True``) so vertex ``i`` of the file is vertex ``i`` of the array and the
  scalp indices stay valid (trimesh otherwise splits vertices along texture seams).
* ``scalp.json`` — ``{"vertices": [i, ...]}``, 0-based indices into the mesh vertices.
* ``head_motion.json`` — ``{"frames": [{"R": 3x3, "t": [3]}, ...]}``, one per frame.

Examples
--------
>>> import numpy as np
>>> R = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])      # 90° about z
>>> head_to_world(np.array([[1.0, 0, 0]], np.float32), R, [0, 0, 0.5])
array([[0. , 1. , 0.5]], dtype=float32)
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._files import atomic_write, write_json


@dataclass(frozen=True)
class Head:
    """Head mesh and the hair-relevant parts of it, in head coordinates (metres).

    Attributes
    ----------
    vertices : (V, 3) float32
    faces : (F, 3) int64, triangles (polygons of the OBJ are fan-triangulated).
    scalp_vertices : (S,) int64, indices into ``vertices`` where hair may grow.
    parting_line : (L, 3) float32, polyline on the scalp; ``(0, 3)`` when not given.
    """

    vertices: np.ndarray
    faces: np.ndarray
    scalp_vertices: np.ndarray
    parting_line: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))

    def __post_init__(self):
        object.__setattr__(self, "vertices", np.asarray(self.vertices, np.float32).reshape(-1, 3))
        object.__setattr__(self, "faces", np.asarray(self.faces, np.int64).reshape(-1, 3))
        object.__setattr__(self, "scalp_vertices",
                           np.asarray(self.scalp_vertices, np.int64).reshape(-1))
        object.__setattr__(self, "parting_line",
                           np.asarray(self.parting_line, np.float32).reshape(-1, 3))

    @property
    def scalp_points(self) -> np.ndarray:
        """(S, 3) float32 positions of the scalp vertices, head coordinates."""
        return self.vertices[self.scalp_vertices]

    def bounds(self) -> np.ndarray:
        """(2, 3) float32 min and max corner of the mesh."""
        return np.stack([self.vertices.min(0), self.vertices.max(0)])


@dataclass(frozen=True)
class HeadMotion:
    """Rigid head → world transform per frame.

    Attributes
    ----------
    R : (T, 3, 3) float64 rotations.
    t : (T, 3) float64 translations, metres.
    """

    R: np.ndarray
    t: np.ndarray

    def __post_init__(self):
        R = np.asarray(self.R, np.float64)
        t = np.asarray(self.t, np.float64)
        if R.ndim != 3 or R.shape[1:] != (3, 3) or t.shape != (len(R), 3):
            raise ValueError(f"head motion needs R (T, 3, 3) and t (T, 3), got {R.shape}, {t.shape}")
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", t)

    @property
    def num_frames(self) -> int:
        return len(self.R)

    @classmethod
    def identity(cls, num_frames: int) -> HeadMotion:
        """A static head (head coordinates = world coordinates) for ``num_frames`` frames."""
        return cls(np.broadcast_to(np.eye(3), (num_frames, 3, 3)).copy(), np.zeros((num_frames, 3)))

    def to_world(self, points_head, frame: int) -> np.ndarray:
        """(N, 3) head-coordinate points → (N, 3) world points at ``frame``."""
        return head_to_world(points_head, self.R[frame], self.t[frame])


def head_to_world(points_head, R, t) -> np.ndarray:
    """Apply one rigid head → world transform.

    Parameters
    ----------
    points_head : (N, 3) float, head coordinates (metres).
    R : (3, 3) float rotation; t : (3,) float translation (metres).

    Returns
    -------
    (N, 3) world points, float32 unless ``points_head`` is float64.
    """
    p = np.asarray(points_head)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points_head must be (N, 3), got {p.shape}")
    dtype = np.float64 if p.dtype == np.float64 else np.float32
    R = np.asarray(R, np.float64).reshape(3, 3)
    t = np.asarray(t, np.float64).reshape(3)
    return (p.astype(np.float64) @ R.T + t).astype(dtype)


# --------------------------------------------------------------------------- reading
def read_obj(path) -> tuple[np.ndarray, np.ndarray]:
    """Read a triangle mesh, keeping the file's vertex order.

    Returns
    -------
    vertices : (V, 3) float32; faces : (F, 3) int64.

    Raises
    ------
    ValueError
        If the file is not a readable mesh, or the loader changed the vertex count
        (which would shift every scalp index).
    """
    import trimesh  # heavy import, only when a mesh is read

    path = Path(path)
    try:
        mesh = trimesh.load(path, file_type=path.suffix.lstrip(".").lower() or "obj",
                            process=False, force="mesh", maintain_order=True,
                            skip_materials=True)
    except Exception as e:  # trimesh raises many kinds; all mean "not a mesh"
        raise ValueError(f"cannot read mesh: {e}") from e
    vertices = np.asarray(mesh.vertices, np.float32)
    faces = np.asarray(mesh.faces, np.int64)
    if len(vertices) == 0 or len(faces) == 0:
        raise ValueError("mesh has no vertices or no faces")
    if path.suffix.lower() == ".obj":
        with open(path, "rb") as f:
            n_v = sum(1 for line in f if line.startswith(b"v ") or line.startswith(b"v\t"))
        if n_v != len(vertices):
            raise ValueError(f"the file has {n_v} vertices but the loader returned "
                             f"{len(vertices)}; scalp indices would not match")
    return vertices, faces


def read_scalp_json(path) -> np.ndarray:
    """``scalp.json`` → (S,) int64 vertex indices (not range-checked; see validation)."""
    with open(path, encoding="utf-8") as f:
        d = json.load(f)
    if not isinstance(d, dict) or "vertices" not in d:
        raise ValueError('expected an object {"vertices": [i, ...]}')
    v = np.asarray(d["vertices"])
    if v.ndim != 1 or (v.size and not np.issubdtype(v.dtype, np.integer)):
        raise ValueError('"vertices" must be a flat list of integer vertex indices')
    return v.astype(np.int64)


def read_head_motion_json(path) -> HeadMotion:
    """``head_motion.json`` → :class:`HeadMotion` (not checked for orthonormality)."""
    with open(path, encoding="utf-8") as f:
        d = json.load(f)
    if not isinstance(d, dict) or not isinstance(d.get("frames"), list):
        raise ValueError('expected an object {"frames": [{"R": 3x3, "t": [3]}, ...]}')
    try:
        R = np.array([fr["R"] for fr in d["frames"]], np.float64).reshape(-1, 3, 3)
        t = np.array([fr["t"] for fr in d["frames"]], np.float64).reshape(-1, 3)
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f'every frame needs "R" (3x3) and "t" (3 numbers): {e}') from e
    return HeadMotion(R, t)


# --------------------------------------------------------------------------- writing
def write_obj(path, vertices, faces) -> Path:
    """Write a triangle (or polygon) mesh as OBJ, atomically.

    Parameters
    ----------
    vertices : (V, 3) float, metres; faces : (F, n) int, 0-based.
    """
    v = np.asarray(vertices, np.float64).reshape(-1, 3)
    f = np.asarray(faces, np.int64)
    if f.ndim != 2 or f.size and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError("faces must be (F, n) 0-based indices into vertices")
    with atomic_write(path) as fh:
        np.savetxt(fh, v, fmt="v %.9g %.9g %.9g")
        np.savetxt(fh, f + 1, fmt="f" + " %d" * f.shape[1])
    return Path(path)


def write_scalp_json(path, scalp_vertices) -> Path:
    """Write ``{"vertices": [...]}``; ``scalp_vertices`` is (S,) int indices."""
    idx = np.asarray(scalp_vertices).reshape(-1)
    return write_json(path, {"vertices": [int(i) for i in idx]}, indent=None)


def write_head_motion_json(path, R, t) -> Path:
    """Write ``{"frames": [{"R", "t"}, ...]}`` from R (T, 3, 3) and t (T, 3), head → world."""
    m = HeadMotion(R, t)
    frames = [{"R": r.tolist(), "t": tt.tolist()} for r, tt in zip(m.R, m.t)]
    return write_json(path, {"frames": frames}, indent=None)
