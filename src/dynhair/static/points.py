"""Oriented 3D hair points: what the line-aware multi-view stereo of §3 hands to the ribbons.

The container sits between two steps built separately: per-view depth/direction maps fused into
points (:mod:`dynhair.static.mvs`), and points linked into isocurves and ribbons. Tangents are
*undirected* (a line has no root → tip sense until §3's direction-of-growth step settles it).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["OrientedPoints", "read_oriented_points", "write_oriented_points"]


@dataclass(frozen=True)
class OrientedPoints:
    """Hair points with undirected unit tangents and a confidence, in world metres.

    Attributes
    ----------
    points : (P, 3) float32
        Positions, world metres.
    tangents : (P, 3) float32
        Unit line directions (sign meaningless).
    confidence : (P,) float32
        In [0, 1]; higher is more trustworthy (fusion support, matching cost).
    view : (P,) int16
        Index of the reference view a point came from (-1 if none).

    Examples
    --------
    >>> p = OrientedPoints(np.zeros((2, 3)), [[0, 0, 2.0], [1, 0, 0]], [1, 0.5])
    >>> p.tangents[0].tolist(), len(p), p.view.tolist()
    ([0.0, 0.0, 1.0], 2, [-1, -1])
    """

    points: np.ndarray
    tangents: np.ndarray
    confidence: np.ndarray
    view: np.ndarray | None = None

    def __post_init__(self):
        p = np.ascontiguousarray(self.points, np.float32).reshape(-1, 3)
        t = np.asarray(self.tangents, np.float32).reshape(-1, 3)
        norm = np.linalg.norm(t, axis=1, keepdims=True)
        t = np.divide(t, norm, out=np.zeros_like(t), where=norm > 0)
        c = np.ascontiguousarray(self.confidence, np.float32).reshape(-1)
        v = (np.full(len(p), -1, np.int16) if self.view is None
             else np.ascontiguousarray(self.view, np.int16).reshape(-1))
        if not (len(p) == len(t) == len(c) == len(v)):
            raise ValueError(f"OrientedPoints: lengths differ (points {len(p)}, tangents "
                             f"{len(t)}, confidence {len(c)}, view {len(v)})")
        object.__setattr__(self, "points", p)
        object.__setattr__(self, "tangents", t)
        object.__setattr__(self, "confidence", c)
        object.__setattr__(self, "view", v)

    def __len__(self) -> int:
        return len(self.points)

    def subset(self, keep) -> OrientedPoints:
        """The points selected by a boolean mask or index array."""
        return OrientedPoints(self.points[keep], self.tangents[keep], self.confidence[keep],
                              self.view[keep])


def write_oriented_points(path, pts: OrientedPoints) -> Path:
    """Write ``points, tangents, confidence, view`` to an ``.npz`` (no pickles)."""
    path = Path(path)
    np.savez_compressed(path, points=pts.points, tangents=pts.tangents,
                        confidence=pts.confidence, view=pts.view)
    return path


def read_oriented_points(path) -> OrientedPoints:
    """Read what :func:`write_oriented_points` wrote."""
    with np.load(Path(path), allow_pickle=False) as z:
        return OrientedPoints(z["points"], z["tangents"], z["confidence"], z["view"])
