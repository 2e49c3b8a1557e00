"""Spatial coherence of predicted hair motion: average displacements over 3D neighbours.

Motion paths are sparse (tens of targets per strand over a dozen views, most of them from
neighbouring hair within 2 px), so one strand's §4.2 prediction is noisy where its own
paths are few. Hair a few millimetres apart moves alike, so the displacement field of all
strands of a frame, averaged over 3D neighbours with a Gaussian of ``sigma`` and weighted
by how well each particle is supported, is a better estimate for each of them.
:func:`smooth_strand_motion` does this as a *normalised convolution* (Knutsson & Westin
1993) on a voxel grid::

    D̄(x) = (G_σ * Σ_p c_p D_p δ_p)(x) / (G_σ * Σ_p c_p δ_p)(x)

with ``D_p = X_p − ξ_p`` the predicted displacement of particle p, ``c_p`` its confidence,
``δ_p`` a splat at ``ξ_p`` (the positions at t), ``G_σ`` a Gaussian
(:func:`dynhair.geometry.volume.neighbour_average`). Afterwards each strand is put back to its
segment lengths at t (follow-the-leader from the root: directions kept, lengths restored),
and roots given as fixed keep their displacement.

The paper has no such step (its prediction is per strand; its spacetime optimisation
couples strands later); hair millimetres apart moves alike, and one strand's solution from
its few paths is noisy. What it gains is measured in BENCHMARKS.md and docs/DESIGN.md
("Where §4.2 is extended").

Example
-------
>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> xi = np.zeros((200, 5, 3)); xi[..., 2] = np.linspace(0, 0.04, 5)     # 200 strands, 1 cm wide patch
>>> xi[..., 0] += rng.uniform(0, 0.01, (200, 1)); xi[..., 1] += rng.uniform(0, 0.01, (200, 1))
>>> true = np.array([0.002, 0.0, 0.0])
>>> noisy = xi + true + rng.normal(0, 0.001, xi.shape)
>>> out = smooth_strand_motion(xi, noisy, np.ones((200, 5)), sigma=0.004, preserve_length=False)
>>> bool(np.abs(out - xi - true).mean() < 0.3 * np.abs(noisy - xi - true).mean())
True
"""

from __future__ import annotations

import numba
import numpy as np

from dynhair.geometry.volume import neighbour_average

__all__ = ["smooth_strand_motion", "restore_lengths"]


@numba.njit(cache=True, nogil=True)
def _restore_lengths(rest, X, out):
    N, K = rest.shape[0], rest.shape[1]
    for s in range(N):
        for c in range(3):
            out[s, 0, c] = X[s, 0, c]
        for i in range(K - 1):
            L = 0.0
            d = 0.0
            for c in range(3):
                L += (rest[s, i + 1, c] - rest[s, i, c]) ** 2
                d += (X[s, i + 1, c] - out[s, i, c]) ** 2
            L, d = np.sqrt(L), np.sqrt(d)
            for c in range(3):
                e = X[s, i + 1, c] - out[s, i, c]
                # a collapsed segment keeps its direction at t
                u = e / d if d > 1e-12 else (rest[s, i + 1, c] - rest[s, i, c]) / max(L, 1e-12)
                out[s, i + 1, c] = out[s, i, c] + L * u


def restore_lengths(rest, strands) -> np.ndarray:
    """Strands with the segment lengths of ``rest`` (follow-the-leader from the root).

    Parameters
    ----------
    rest : (N, K, 3) float, strands whose segment lengths to keep.
    strands : (N, K, 3) float, strands to correct; each root stays, each segment keeps its
        direction and gets its rest length.

    Returns
    -------
    (N, K, 3) float64.
    """
    rest = np.ascontiguousarray(rest, np.float64)
    X = np.ascontiguousarray(strands, np.float64)
    if rest.shape != X.shape or rest.ndim != 3 or rest.shape[2] != 3:
        raise ValueError(f"rest and strands must both be (N, K, 3), got {rest.shape}, {X.shape}")
    out = np.empty_like(X)
    _restore_lengths(rest, X, out)
    return out


def smooth_strand_motion(strands, moved, confidence, sigma: float = 0.004,
                         fixed_root: bool = False, preserve_length: bool = True,
                         cells_per_sigma: float = 1.5) -> np.ndarray:
    """Predicted strands whose displacements are averaged over 3D neighbours (module docstring).

    Parameters
    ----------
    strands : (N, K, 3) float, the strands at t, world metres.
    moved : (N, K, 3) float, their predictions at t′, metres.
    confidence : (N, K) float ≥ 0, weight of each particle's displacement (0: it only
        receives its neighbours' motion).
    sigma : float, metres, the Gaussian's standard deviation (0 = return ``moved``).
    fixed_root : keep each root's displacement as it is (a hard root constraint).
    preserve_length : restore the segment lengths of ``strands`` afterwards.
    cells_per_sigma : voxel size is ``sigma / cells_per_sigma`` (at most 8M voxels).

    Returns
    -------
    (N, K, 3) float64 strands at t′. Particles with no confident neighbour within ~3σ keep
    their own displacement.
    """
    xi = np.asarray(strands, np.float64)
    X = np.asarray(moved, np.float64)
    c = np.asarray(confidence, np.float64)
    if xi.shape != X.shape or xi.ndim != 3 or xi.shape[2] != 3 or c.shape != xi.shape[:2]:
        raise ValueError(f"strands and moved must be (N, K, 3) and confidence (N, K); got "
                         f"{xi.shape}, {X.shape}, {c.shape}")
    if sigma < 0 or not np.all(np.isfinite(c)) or np.any(c < 0):
        raise ValueError("sigma must be >= 0 metres and confidence finite and >= 0")
    if sigma == 0 or xi.size == 0:
        return X.copy()
    avg, _ = neighbour_average(xi.reshape(-1, 3), (X - xi).reshape(-1, 3), c.ravel(), sigma,
                               cells_per_sigma)
    out = xi + avg.reshape(xi.shape)
    if fixed_root:
        out[:, 0] = X[:, 0]
    if preserve_length:
        out = restore_lengths(xi, out)
    return out
