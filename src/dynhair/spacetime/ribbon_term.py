"""The ribbon data term of §5.3's M-step: strand points pulled onto the frame's ribbons.

Eq. 7 fits a strand to the direction field V_t and to the E-step average ξ* only; nothing
pulls it onto the ribbon points it passes, and the field is overly smooth where ribbons are
sparse (the paper's own §5.1). This term adds, for every free point ``x_i`` of a strand
(``i = 1..K−1``), a robust cost of its distance to the nearest ribbon point of frame t that
agrees with the strand's direction there::

    ρ_i = min_p [ a_p ρ_c(‖x_i − p‖) + (1 − a_p) ρ_c(R) ]        over ribbon points p with
                                                                 ‖x_i − p‖ < R
    ρ_c(d) = c² log(1 + d² / c²)                                 (Cauchy, scale c)
    a_p = conf_p · clip((cos θ_p − cos θ_max) / (1 − cos θ_max), 0, 1)

with θ_p the angle between the strand's tangent at ``x_i`` and the ribbon's (signed: both run
root → tip) and ``conf_p`` the ribbon point's confidence; a point with no agreeing ribbon
point within R costs ``ρ_c(R)`` (a truncated, bounded cost: a far ribbon does not pull).
The M-step minimises ``eq. 7 + λ Σ_i ρ_i`` by iteratively reweighted least squares: with the
matches and the tangents of the current estimate, ``ρ_c`` is majorised by the quadratic
``w d² + const`` with ``w = 1 / (1 + d² / c²)``, so each solve adds ``λ a w ‖x_i − p‖²`` to
eq. 7 — a per-point diagonal on the same tridiagonal system, solved for all strands at once
(:func:`solve_tridiagonal`).

Examples
--------
>>> z = np.linspace(0.0, -0.05, 26)
>>> rib = RibbonPoints(np.stack([np.full(26, 0.001), np.zeros(26), z], 1), [0, 26])
>>> x = np.stack([np.zeros(6), np.zeros(6), np.linspace(0, -0.05, 6)], 1)[None]
>>> p, a, d = rib.match(x[0, 1:], np.tile([0.0, 0, -1], (5, 1)))
>>> np.round(d * 1000, 2).tolist(), a.round(2).tolist()
([1.0, 1.0, 1.0, 1.0, 1.0], [1.0, 1.0, 1.0, 1.0, 1.0])
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["RibbonTermParams", "RibbonPoints", "cauchy", "strand_tangents",
           "solve_tridiagonal", "ribbon_cost", "strand_ribbon_energy"]


@dataclass(frozen=True)
class RibbonTermParams:
    """Parameters of the ribbon data term (module docstring).

    Attributes
    ----------
    weight : λ, against eq. 7's pull to the E-step average (weight 1); 0: no term.
    radius_m : R, the farthest ribbon point that pulls, metres.
    scale_m : c, the Cauchy scale, metres.
    max_angle_deg : θ_max, ribbons at a larger angle to the strand do not pull.
    neighbours : ribbon points examined per strand point (nearest first).
    """

    weight: float = 0.0
    radius_m: float = 0.004
    scale_m: float = 0.0015
    max_angle_deg: float = 45.0
    neighbours: int = 8

    def __post_init__(self):
        if (self.weight < 0 or self.radius_m <= 0 or self.scale_m <= 0
                or not 0 < self.max_angle_deg < 180 or self.neighbours < 1):
            raise ValueError(f"RibbonTermParams needs weight >= 0, radius_m > 0, scale_m > 0, "
                             f"0 < max_angle_deg < 180, neighbours >= 1, got {self}")


def cauchy(d, c: float) -> np.ndarray:
    """``c² log(1 + d² / c²)`` (m² for d, c in metres); ≈ d² for d ≪ c."""
    d = np.asarray(d, np.float64)
    return c * c * np.log1p((d / c) ** 2)


def strand_tangents(x) -> np.ndarray:
    """(N, K, 3) unit tangents of (N, K, 3) strands: central differences inside, one-sided
    at the ends (zero for a zero-length edge)."""
    x = np.asarray(x, np.float64)
    d = np.empty_like(x)
    d[:, 1:-1] = x[:, 2:] - x[:, :-2]
    d[:, 0] = x[:, 1] - x[:, 0]
    d[:, -1] = x[:, -1] - x[:, -2]
    n = np.linalg.norm(d, axis=2, keepdims=True)
    return np.where(n > 1e-12, d / np.maximum(n, 1e-12), 0.0)


class RibbonPoints:
    """One frame's ribbon points, tangents and confidences, indexed for nearest queries.

    Parameters
    ----------
    points : (P, 3) float, metres, CSR polylines each root → tip.
    offsets : (C+1,) int, CSR offsets.
    confidence : (P,) float in [0, 1] or None (all 1).
    params : RibbonTermParams.
    """

    def __init__(self, points, offsets, confidence=None,
                 params: RibbonTermParams = RibbonTermParams()):
        from ..strands import StrandSet

        rs = StrandSet(np.asarray(points, np.float32).reshape(-1, 3),
                       np.asarray(offsets, np.int64))
        self.points = rs.points.astype(np.float64)
        self.tangents = rs.tangents().astype(np.float64)
        self.confidence = (np.ones(len(self.points)) if confidence is None
                           else np.clip(np.asarray(confidence, np.float64).reshape(-1), 0, 1))
        if len(self.confidence) != len(self.points):
            raise ValueError(f"ribbon confidence has {len(self.confidence)} values for "
                             f"{len(self.points)} points")
        self.params = params
        self.tree = cKDTree(self.points) if len(self.points) else None

    @classmethod
    def from_ribbons(cls, ribbons, params: RibbonTermParams = RibbonTermParams()):
        """From a :class:`dynhair.spacetime.warping.RibbonSet` (``points``, ``offsets``,
        ``confidence``)."""
        return cls(ribbons.points, ribbons.offsets, ribbons.confidence, params)

    def match(self, x, tangents):
        """The ribbon point each query point is pulled to.

        Parameters
        ----------
        x : (M, 3) float, metres, query points.
        tangents : (M, 3) float, unit tangents of the strand there (root → tip).

        Returns
        -------
        target : (M, 3) float64, the chosen ribbon point (``x`` itself where none).
        agreement : (M,) float64, ``a_p`` of the chosen point (0 where none).
        distance : (M,) float64, metres to it (R where none).
        """
        x = np.asarray(x, np.float64).reshape(-1, 3)
        m = len(x)
        p = self.params
        target, agree, dist = x.copy(), np.zeros(m), np.full(m, p.radius_m)
        if self.tree is None or m == 0:
            return target, agree, dist
        k = min(p.neighbours, len(self.points))
        d, j = self.tree.query(x, k=k, distance_upper_bound=p.radius_m)
        d, j = d.reshape(m, k), j.reshape(m, k)
        found = j < len(self.points)
        jj = np.where(found, j, 0)
        cos = np.einsum("mkc,mc->mk", self.tangents[jj], np.asarray(tangents, np.float64))
        c0 = np.cos(np.radians(p.max_angle_deg))
        a = self.confidence[jj] * np.clip((cos - c0) / (1.0 - c0), 0.0, 1.0)
        a = np.where(found, a, 0.0)
        rho_r = cauchy(p.radius_m, p.scale_m)
        cost = a * cauchy(np.where(found, d, p.radius_m), p.scale_m) + (1.0 - a) * rho_r
        best = np.argmin(cost, axis=1)
        rows = np.arange(m)
        ok = a[rows, best] > 0
        target[ok] = self.points[jj[rows, best]][ok]
        agree[ok] = a[rows, best][ok]
        dist[ok] = d[rows, best][ok]
        return target, agree, dist


def ribbon_cost(agreement, distance, params: RibbonTermParams) -> np.ndarray:
    """Per point ``a ρ_c(d) + (1 − a) ρ_c(R)``, m² (the data term before λ)."""
    rho_r = cauchy(params.radius_m, params.scale_m)
    a = np.asarray(agreement, np.float64)
    return a * cauchy(distance, params.scale_m) + (1.0 - a) * rho_r


def strand_ribbon_energy(x, ribbons: RibbonPoints) -> np.ndarray:
    """(N,) ``Σ_{i≥1} ρ_i`` of (N, K, 3) strands ``x`` (tangents and matches at ``x``), m²."""
    x = np.asarray(x, np.float64)
    n, k = x.shape[:2]
    tan = strand_tangents(x)[:, 1:].reshape(-1, 3)
    _, a, d = ribbons.match(x[:, 1:].reshape(-1, 3), tan)
    return ribbon_cost(a, d, ribbons.params).reshape(n, k - 1).sum(1)


def solve_tridiagonal(diag, off: float, rhs) -> np.ndarray:
    """Solve ``A y = rhs`` for a batch of symmetric tridiagonal systems (Thomas algorithm).

    Parameters
    ----------
    diag : (N, M) float, each system's diagonal.
    off : float, the off-diagonal (the same for every system and row).
    rhs : (N, M, C) float, C right-hand sides per system.

    Returns
    -------
    (N, M, C) float64. The systems must be diagonally dominant (eq. 7's are: ``2α + 1 +
    λw ≥ 2|α|``), so no pivoting is needed.

    Examples
    --------
    >>> a = np.array([[4.0, 4.0, 4.0]]); b = np.array([[[1.0], [2.0], [3.0]]])
    >>> y = solve_tridiagonal(a, -1.0, b)
    >>> A = np.diag([4.0, 4, 4]) - np.eye(3, k=1) - np.eye(3, k=-1)
    >>> bool(np.allclose(A @ y[0], b[0]))
    True
    """
    dg = np.asarray(diag, np.float64)
    y = np.array(rhs, np.float64, copy=True)
    n, m = dg.shape
    c = np.zeros((n, m))
    denom = dg[:, 0].copy()
    c[:, 0] = off / denom
    y[:, 0] /= denom[:, None]
    for i in range(1, m):
        denom = dg[:, i] - off * c[:, i - 1]
        c[:, i] = off / denom
        y[:, i] = (y[:, i] - off * y[:, i - 1]) / denom[:, None]
    for i in range(m - 2, -1, -1):
        y[:, i] -= c[:, i, None] * y[:, i + 1]
    return y

