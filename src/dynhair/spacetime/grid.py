"""The voxel grid of §5: where the direction field and the interior distance field live.

One axis-aligned grid over the hair's bounds (3 mm voxels by default, §5.1). Values are stored
at voxel *centres*: voxel ``(i, j, k)`` has its centre at ``origin + (i, j, k) * voxel``.
Fields are arrays shaped ``grid.shape + (C,)`` (C = 3 for directions) or ``grid.shape``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

__all__ = ["VoxelGrid", "sample_trilinear"]


@dataclass(frozen=True)
class VoxelGrid:
    """An axis-aligned grid of ``shape`` voxels of side ``voxel`` metres.

    Attributes
    ----------
    origin : (3,) float64
        World position (metres) of the centre of voxel (0, 0, 0).
    voxel : float
        Voxel side, metres.
    shape : tuple of 3 int
        Voxels along x, y, z.

    Examples
    --------
    >>> g = VoxelGrid.around(np.array([[0, 0, 0], [0.03, 0.01, 0.02]]), voxel=0.01, margin=0.0)
    >>> g.shape, g.world_to_index([[0.03, 0.01, 0.02]]).tolist()
    ((4, 2, 3), [[3.0, 1.0, 2.0]])
    """

    origin: np.ndarray
    voxel: float
    shape: tuple[int, int, int]

    def __post_init__(self):
        object.__setattr__(self, "origin", np.asarray(self.origin, np.float64).reshape(3))
        object.__setattr__(self, "shape", tuple(int(s) for s in self.shape))
        if self.voxel <= 0 or min(self.shape) < 1:
            raise ValueError(f"VoxelGrid needs voxel > 0 and shape >= 1, got {self.voxel}, "
                             f"{self.shape}")

    @classmethod
    def around(cls, points, voxel: float = 0.003, margin: float = 0.015) -> VoxelGrid:
        """The grid covering ``points (M, 3)`` plus ``margin`` metres on every side."""
        p = np.asarray(points, np.float64).reshape(-1, 3)
        lo = p.min(0) - margin
        hi = p.max(0) + margin
        shape = np.floor((hi - lo) / voxel + 1e-9).astype(int) + 1
        return cls(lo, float(voxel), tuple(shape))

    @property
    def num_voxels(self) -> int:
        return int(np.prod(self.shape))

    def world_to_index(self, points) -> np.ndarray:
        """(M, 3) world metres → (M, 3) float voxel coordinates (centres at integers)."""
        return (np.asarray(points, np.float64).reshape(-1, 3) - self.origin) / self.voxel

    def centers(self) -> np.ndarray:
        """(X, Y, Z, 3) float64 world positions of every voxel centre."""
        axes = [self.origin[a] + self.voxel * np.arange(self.shape[a]) for a in range(3)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)


@numba.njit(cache=True, parallel=False)
def _trilinear(values, idx, out):  # pragma: no cover - compiled
    nx, ny, nz, c = values.shape
    for m in range(idx.shape[0]):
        x = min(max(idx[m, 0], 0.0), nx - 1.0)
        y = min(max(idx[m, 1], 0.0), ny - 1.0)
        z = min(max(idx[m, 2], 0.0), nz - 1.0)
        i0 = min(int(x), nx - 2) if nx > 1 else 0
        j0 = min(int(y), ny - 2) if ny > 1 else 0
        k0 = min(int(z), nz - 2) if nz > 1 else 0
        fx, fy, fz = x - i0, y - j0, z - k0
        for ch in range(c):
            acc = 0.0
            for di in range(2):
                wi = fx if di else 1.0 - fx
                ii = min(i0 + di, nx - 1)
                for dj in range(2):
                    wj = fy if dj else 1.0 - fy
                    jj = min(j0 + dj, ny - 1)
                    for dk in range(2):
                        wk = fz if dk else 1.0 - fz
                        kk = min(k0 + dk, nz - 1)
                        acc += wi * wj * wk * values[ii, jj, kk, ch]
            out[m, ch] = acc


def sample_trilinear(grid: VoxelGrid, values, points) -> np.ndarray:
    """Trilinear interpolation of a field at world points (clamped at the grid's border).

    Parameters
    ----------
    grid : VoxelGrid
    values : (X, Y, Z) or (X, Y, Z, C) float array
        The field at voxel centres.
    points : (M, 3) float array
        World metres.

    Returns
    -------
    (M,) or (M, C) float64
        Interpolated values.

    Examples
    --------
    >>> g = VoxelGrid(np.zeros(3), 1.0, (2, 2, 2))
    >>> v = g.centers()[..., 0]          # the field f(x, y, z) = x
    >>> sample_trilinear(g, v, [[0.25, 0.5, 0.5]]).tolist()
    [0.25]
    """
    v = np.asarray(values, np.float64)
    scalar = v.ndim == 3
    if scalar:
        v = v[..., None]
    if v.shape[:3] != grid.shape:
        raise ValueError(f"field shape {v.shape[:3]} does not match the grid {grid.shape}")
    idx = grid.world_to_index(points)
    out = np.empty((len(idx), v.shape[3]), np.float64)
    _trilinear(np.ascontiguousarray(v), idx, out)
    return out[:, 0] if scalar else out
