"""Seeded random strands for the export tests (imported by the test modules here)."""

import numpy as np

from dynhair.strands import DynamicStrands, StrandSet


def random_strands(seed: int, n: int = 12, max_points: int = 9) -> StrandSet:
    """``n`` random-walk strands of 2..max_points points (the first two have 2)."""
    rng = np.random.default_rng(seed)
    counts = rng.integers(2, max_points + 1, size=n)
    counts[:2] = 2
    roots = rng.uniform(-0.1, 0.1, size=(n, 3))
    steps = rng.normal(0, 0.005, size=(counts.sum(), 3))
    offsets = np.concatenate([[0], np.cumsum(counts)])
    steps[offsets[:-1]] = roots  # cumulative sum per strand starts at its root
    pts = np.cumsum(steps, axis=0)
    pts -= np.repeat(pts[offsets[:-1]] - roots, counts, axis=0)
    return StrandSet(pts.astype(np.float32), offsets)


def random_dynamic(seed: int, t: int = 5, n: int = 7, k: int = 6, trimmed: bool = False,
                   fps: float = 120.0) -> DynamicStrands:
    rng = np.random.default_rng(seed)
    pos = rng.normal(0, 0.05, size=(t, n, k, 3)).astype(np.float32)
    valid = rng.integers(0, k + 1, size=(t, n)) if trimmed else None
    return DynamicStrands(pos, roots=pos[0, :, 0], valid=valid, fps=fps)
