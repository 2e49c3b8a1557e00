"""Small synthetic scenes for the §5 tests: swinging strands seen by three cameras, oracle
motion paths (the GT strands' own row crossings) and direction fields from GT tangents."""

import numpy as np
from scipy.spatial import cKDTree

from dynhair.capture import Camera
from dynhair.evaluate.prediction import strand_crossing_paths
from dynhair.motion import PathIndex
from dynhair.spacetime.grid import VoxelGrid

W, H = 160, 120


def cameras():
    target = [0.0, 0.0, 0.0]
    return [Camera.look_at(eye, target, [0, -1, 0], W, H, 40.0)
            for eye in ([0, 0, -0.5], [0.4, 0.05, -0.3], [-0.35, -0.1, -0.35])]


def swinging_sequence(n=12, k=16, frames=9, seed=0):
    """(T, N, K, 3) strands hanging along +y from roots near y = -0.06, swinging smoothly."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0, 1, k)[None, :, None]
    root = rng.uniform(-0.02, 0.02, (n, 1, 3)) + [0, -0.06, 0]
    bend = rng.uniform(-0.01, 0.01, (n, 1, 3))
    out = []
    for t in range(frames):
        a = 0.25 * np.sin(0.35 * t)
        d = np.array([np.sin(a) * 0.3, 1.0, 0.2 * np.cos(a) - 0.1])
        out.append(root + 0.1 * s * d + bend * np.sin(3 * s))
    return np.stack(out)


def oracle_indices(cams, seq):
    """Per view, a PathIndex of the row crossings of ``seq (T, N, K, 3)`` tracked over time."""
    out = []
    for c in cams:
        uv = np.stack([c.project(f.reshape(-1, 3))[0].reshape(*f.shape[:2], 2) for f in seq])
        out.append(PathIndex.build(strand_crossing_paths(uv, W, H)))
    return out


def tangent_field(strands, voxel=0.004):
    """A direction field from strands (N, K, 3): at each voxel the tangent of the nearest point."""
    p = strands[:, :-1].reshape(-1, 3)
    tg = np.diff(strands, axis=1).reshape(-1, 3)
    tg /= np.linalg.norm(tg, axis=1, keepdims=True)
    grid = VoxelGrid.around(strands.reshape(-1, 3), voxel=voxel, margin=0.02)
    _, j = cKDTree(p).query(grid.centers().reshape(-1, 3))
    return grid, tg[j].reshape(grid.shape + (3,))
