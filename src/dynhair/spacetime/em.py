"""§5.3 EM-like optimisation of the final strands: temporally coherent, root-anchored hair.

Every frame's strands are ``(N, K, 3)`` world metres, K points evenly spaced by arc length
from the root (point 0, on the scalp, fixed) to the tip, so that point ``j`` of a strand is the
same fraction ``j / (K − 1)`` of its length in every frame and in every warped copy. One EM
iteration, for every frame t (Xu et al. 2014, §5.3):

* **E-step** (eq. 6): each strand ξ_{t+Δ} of the neighbouring frames (Δ = −3..3) is warped to
  t by the multi-view motion-path prediction of §4.2 with its root held at ξ_t(0)
  (:func:`dynhair.predict.predict.predict_strands` with ``fix_root``), resampled uniformly,
  and averaged with normalised Gaussian weights w_Δ (ξ_{t,t} = ξ_t)::

      ξ*_t = Σ_Δ w_Δ ξ_{t+Δ,t}

  (weights renormalised over the Δ where the strand exists; a strand missing at t but present
  in a neighbour is filled from the neighbours).
* **M-step** (eq. 7): the aligned strand ξ'_t minimises, root fixed::

      E_v = Σ_i ‖ξ'(i+1) − ξ'(i) − ε V_t(ξ(i))‖² + ‖ξ'(i) − ξ*(i)‖²

  with V_t the frame's direction field (unit vectors, trilinear,
  :func:`dynhair.spacetime.grid.sample_trilinear`) sampled at the current estimate ξ, and
  ε the strand's own step (its length / (K − 1); the paper's ε = 3 mm is the step of the
  grown strands, and the E-step average keeps that length). For a fixed V the energy is
  quadratic with the same tridiagonal matrix ``α DᵀD + I`` for every strand and coordinate:
  one banded Cholesky solve (:func:`scipy.linalg.solveh_banded`) for all N × 3 right-hand
  sides; V is then re-sampled at the new estimate and the solve repeated
  (``m_iterations``, "iteratively minimizing" in the paper).

The sequence driver :func:`optimize_sequence` streams: an iteration reads the previous
iteration's strands frame by frame from any ``(T, N, K, 3)`` array-like (numpy, zarr) and
keeps only the 7 frames of the E-step window in memory, asks for one direction field at a
time, and writes the new strands to a second array-like. It logs the total eq.-7 energy
per iteration and stops when it stalls (relative decrease below ``tolerance``) or after
``max_iterations`` (paper: "10~25 EM iterations are sufficient").

**What the iterations decrease.** The alternation is block-coordinate descent on, per
frame, ``J_t(x) = Σ_Δ w_Δ ‖x − ξ_{t+Δ,t}‖² + α Σ_i ‖x(i+1) − x(i) − ε V_t‖² (+ λ Σ_i ρ_i,
the ribbon data term of :mod:`dynhair.spacetime.ribbon_term`)`` for the current warps:
with Σ w = 1, ``Σ_Δ w_Δ ‖x − ξ_{t+Δ,t}‖² = ‖x − ξ*‖² + spread`` with ``spread = Σ_Δ w_Δ
‖ξ_{t+Δ,t} − ξ*‖²`` (:func:`e_step_spread`), so the E-step's average ξ* minimises the
temporal part and the M-step minimises eq. 7 (+ ribbons) *for that ξ**. Eq. 7 alone is not
the objective of the iteration: the E-step replaces ξ* by the average of the neighbours
warped to t, chosen to agree over time, not with frame t's direction field (re-estimated
per frame, with its own noise), so eq. 7 after the M-step rises while the strands become
temporally coherent: the logged eq.-7 energy of the issue (the demo: 1.27 → 1.77 over 6
iterations; a 6-frame piece of it, 2500 strands: 0.0354 → 0.0451 m², the strands' mean
angle to their frame's field 1.6° in S_0 → 4.7°, while the spread falls 93.9 → 0.075 m²).
The per-frame EM (:func:`dynhair.spacetime.steps.em_frame_pass`) therefore logs ``J_t``
itself as ``energy``, under the iteration's warps, with ``before`` = J_t of the frame's
previous strands under the same warps; with ``EMParams.descent`` a strand keeps its
previous estimate where the M-step's result has a higher J_t (the M-step re-samples V
and re-matches the ribbons, so it is not exact descent), so ``energy <= before`` in every
iteration, and a frame stops once its step gains less than ``tolerance`` of J_t
(:func:`dynhair.spacetime.steps.frame_stalled`). Measured: docs/strands_data_term.md.
:func:`optimize_sequence` (the older whole-sequence driver) logs eq. 7's terms
(:attr:`EMResult.terms`): eq. 7's direction and data terms, eq. 7 at ξ* (before the
M-step: the M-step always lowers it) and the E-step spread.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import solveh_banded

from ..strands import resample_polylines
from .grid import VoxelGrid, sample_trilinear

__all__ = ["EMParams", "EMResult", "gaussian_weights", "resample_uniform", "e_step_average",
           "e_step_spread", "m_step", "m_step_energy", "m_step_solve", "m_step_terms",
           "make_warp", "optimize_sequence"]


@dataclass(frozen=True)
class EMParams:
    """Parameters of §5.3.

    Attributes
    ----------
    deltas : frame offsets of the E-step window (paper: −3..3).
    sigma : frames, σ of the normalised Gaussian weights w_Δ (the paper does not give it;
        2 frames gives w_±3 / w_0 = 0.32).
    alpha_direction : weight of eq. 7's direction term against the data term (the paper
        weighs them equally; 0.1 measured better: on the wind capture with GT ribbons, 200
        strands, 6 iterations, the jitter ratio to GT fell to 1.29 against 1.96 at 1.0 after
        9, for 0.02 less F1 — the field is re-estimated every frame, so a strong direction
        term brings each frame's field noise back into the strands after every E-step).
    m_iterations : re-samplings of V and solves per M-step.
    max_iterations : EM iterations at most (paper: 10–25).
    min_iterations : EM iterations at least (the E-step's temporal averaging keeps removing
        jitter after the energy has stalled: 2.25 → 1.29 over iterations 1–6, measured as above).
    tolerance : :func:`optimize_sequence` stops when the total energy decreases by less
        than this fraction; the per-frame EM counts a frame as stalled when its step
        lowered its EM objective (:attr:`descent`) by at most this fraction of it
        (:func:`dynhair.spacetime.steps.frame_stalled`).
    stop_change_m : the per-frame EM (:func:`dynhair.spacetime.steps.em_frame_pass`, what
        ``reconstruct_sequence`` and the pipeline run) stops iterating frame t once every
        frame of t + ``deltas`` has stalled in the previous iteration, after
        ``min_iterations``: lowered its EM objective by at most ``tolerance`` of it, or
        moved less than this (mean point displacement, metres). What the iterations lower
        is that objective (the E-step spread + eq. 7 + the ribbon term), not eq. 7 alone
        (module docstring). 1 mm: the change
        falls to a floor of 0.36–0.5 mm per iteration (the warps' noise: it does not
        converge to 0), and iterations on that floor drift. ``dynhair synth --preset tiny
        --frames 8``, GT ribbons, 500 strands: stopping at 0.5 mm ran 9 iterations (F1
        0.33, jitter 6.48× GT, identity 76 %), 1 mm stops after ``min_iterations`` = 6
        (0.34, 6.00×, 81 %, as 26c334a's eq. 7 stop), exactly 9 gave 0.32, 6.14×, 76 %.
    warp_iterations : §4.2 solver iterations of each E-step warp (the prediction's own
        default is 10). The warps start from frame t's current strands (a warm start, the
        converging solver of :mod:`dynhair.predict.solve`), so a few suffice: on the demo
        (2500 strands, frame 8, pass 1) 3 instead of 10 moved the E-step's result by 0.034 mm
        on average and took 40 % less CPU.
    ribbon_weight : λ of the M-step's ribbon data term
        (:mod:`dynhair.spacetime.ribbon_term`: each free strand point pulled onto the
        nearest agreeing ribbon point of its frame, robustly), against the pull to the
        E-step average (1); 0: eq. 7 alone, the paper's M-step. 1 measured best
        (docs/strands_data_term.md): on blender_rig's §3 ribbons (1000 roots, 3 frames) F1
        0.190 → 0.209 and the length within 2 mm of a ribbon 39 → 52 %, jitter 0.82 → 1.18×
        GT; on the demo (800 strands, 20 frames) F1 0.446 → 0.453, jitter 2.07 → 2.10×;
        3 gained more F1 at a jitter cost past the issue's bar.
    ribbon_radius_m, ribbon_scale_m, ribbon_max_angle_deg : the term's R (farthest ribbon
        point that pulls), Cauchy scale c and θ_max (:class:`RibbonTermParams`).
    descent : the per-frame EM (:func:`dynhair.spacetime.steps.em_frame_pass`) keeps a
        strand's previous estimate where the M-step's result has a higher objective
        (``Σ_Δ w_Δ ‖x − ξ_{t+Δ,t}‖²`` + eq. 7's direction term + the ribbon term, the
        energy it logs) under the current warps, so no accepted step raises it.
    """

    deltas: tuple = (-3, -2, -1, 0, 1, 2, 3)
    sigma: float = 2.0
    alpha_direction: float = 0.1
    m_iterations: int = 3
    max_iterations: int = 15
    min_iterations: int = 6
    tolerance: float = 0.01
    stop_change_m: float = 0.001
    warp_iterations: int = 3
    ribbon_weight: float = 1.0
    ribbon_radius_m: float = 0.004
    ribbon_scale_m: float = 0.0015
    ribbon_max_angle_deg: float = 45.0
    descent: bool = True

    def ribbon_term(self):
        """The :class:`dynhair.spacetime.ribbon_term.RibbonTermParams` of these parameters."""
        from .ribbon_term import RibbonTermParams

        return RibbonTermParams(self.ribbon_weight, self.ribbon_radius_m, self.ribbon_scale_m,
                                self.ribbon_max_angle_deg)

    def __post_init__(self):
        if 0 not in self.deltas:
            raise ValueError(f"EMParams.deltas must contain 0 (ξ_t,t = ξ_t), got {self.deltas}")
        if self.sigma <= 0 or self.alpha_direction < 0 or self.m_iterations < 1:
            raise ValueError("EMParams needs sigma > 0, alpha_direction >= 0, m_iterations >= 1")
        if not 1 <= self.min_iterations <= self.max_iterations:
            raise ValueError(f"EMParams needs 1 <= min_iterations <= max_iterations, got "
                             f"{self.min_iterations}, {self.max_iterations}")


@dataclass
class EMResult:
    """What :func:`optimize_sequence` did.

    Attributes
    ----------
    energies : list of float, the total eq.-7 energy (m²) after each iteration.
    changes : list of float, mean point displacement (m) of each iteration.
    terms : list of dict per iteration, m² summed over frames: ``direction`` and ``data``
        (eq. 7's two terms after the M-step, ``energies`` = direction + data), ``spread``
        (the E-step's ``Σ_Δ w_Δ ‖ξ_{t+Δ,t} − ξ*_t‖²``: how far the warped neighbours lie
        from their average), ``start`` (eq. 7 at ξ*, before the M-step).
    iterations : int, iterations run.
    seconds : dict, ``{"e_step", "m_step", "io"}`` seconds in total.
    valid : (T, N) bool, strands that exist in the output.
    """

    energies: list = field(default_factory=list)
    changes: list = field(default_factory=list)
    terms: list = field(default_factory=list)
    iterations: int = 0
    seconds: dict = field(default_factory=lambda: {"e_step": 0.0, "m_step": 0.0, "io": 0.0})
    valid: np.ndarray | None = None


def gaussian_weights(deltas: Sequence[int], sigma: float) -> np.ndarray:
    """Normalised Gaussian weights ``w_Δ ∝ exp(−Δ² / 2σ²)`` of eq. 6.

    Parameters
    ----------
    deltas : sequence of int, frame offsets.
    sigma : float, frames.

    Returns
    -------
    (D,) float64, summing to 1.

    Examples
    --------
    >>> gaussian_weights([-1, 0, 1], 1.0).round(3).tolist()
    [0.274, 0.452, 0.274]
    """
    d = np.asarray(deltas, np.float64)
    w = np.exp(-0.5 * (d / float(sigma)) ** 2)
    return w / w.sum()


def resample_uniform(strands, k: int | None = None) -> np.ndarray:
    """Resample dense strands ``(N, K, 3)`` to ``k`` points evenly spaced by arc length.

    Parameters
    ----------
    strands : (N, K, 3) float, metres.
    k : int or None, points out (default K).

    Returns
    -------
    (N, k, 3) float64; roots and tips kept exactly.
    """
    s = np.asarray(strands, np.float64)
    n, kk = s.shape[:2]
    k = kk if k is None else int(k)
    if n == 0:
        return np.zeros((0, k, 3))
    return resample_polylines(s.reshape(-1, 3), np.arange(n + 1) * kk, k).astype(np.float64)


def e_step_average(warped, weights, present=None):
    """Eq. 6: the Gaussian-weighted average of the strands warped to frame t.

    Parameters
    ----------
    warped : (D, N, K, 3) float, metres, strand i of frame t + Δ_d warped to t (uniformly
        resampled, root at ξ_t(0)).
    weights : (D,) float, w_Δ (any positive scale; renormalised per strand).
    present : (D, N) bool or None, which warped strands exist (None: all).

    Returns
    -------
    average : (N, K, 3) float64, NaN for strands present in no Δ.
    present_any : (N,) bool.

    Examples
    --------
    >>> x = np.random.default_rng(0).normal(size=(1, 4, 5, 3))
    >>> avg, ok = e_step_average(np.repeat(x, 3, 0), [0.2, 0.5, 0.3])
    >>> bool(np.allclose(avg, x[0])), bool(ok.all())
    (True, True)
    """
    x = np.asarray(warped, np.float64)
    if x.ndim != 4 or x.shape[3] != 3:
        raise ValueError(f"warped strands must be (D, N, K, 3), got {x.shape}")
    w = np.asarray(weights, np.float64).reshape(-1)
    if len(w) != len(x) or np.any(w < 0):
        raise ValueError(f"need one weight >= 0 per warped set ({len(x)}), got {w.tolist()}")
    p = np.ones(x.shape[:2], bool) if present is None else np.asarray(present, bool)
    if p.shape != x.shape[:2]:
        raise ValueError(f"present must be (D, N) = {x.shape[:2]}, got {p.shape}")
    wp = w[:, None] * p                                     # (D, N)
    total = wp.sum(0)
    ok = total > 0
    x = np.where(p[..., None, None], x, 0.0)
    avg = np.einsum("dn,dnkc->nkc", wp, x) / np.where(ok, total, 1.0)[:, None, None]
    avg[~ok] = np.nan
    return avg, ok


def e_step_spread(warped, weights, present, average) -> np.ndarray:
    """(N,) ``Σ_Δ w_Δ ‖ξ_{t+Δ,t} − ξ*‖²`` over points 1..K−1 (weights renormalised per
    strand as in :func:`e_step_average`), m²; 0 where no Δ is present."""
    x = np.asarray(warped, np.float64)
    w = np.asarray(weights, np.float64).reshape(-1)[:, None] * np.asarray(present, bool)
    total = w.sum(0)
    d2 = ((np.where(np.asarray(present, bool)[..., None, None], x, 0.0) - average[None]) ** 2)
    d2 = np.nan_to_num(d2[:, :, 1:].sum((2, 3)))
    return (w * d2).sum(0) / np.where(total > 0, total, 1.0)


def _unit_field(grid: VoxelGrid, field, points) -> np.ndarray:
    """(M, 3) unit directions of the field at ``points`` (zero where the field vanishes)."""
    v = sample_trilinear(grid, field, points)
    n = np.linalg.norm(v, axis=1, keepdims=True)
    return np.where(n > 1e-9, v / np.maximum(n, 1e-12), 0.0)


def _steps(target) -> np.ndarray:
    """(N,) ε per strand: its length / (K − 1)."""
    return np.linalg.norm(np.diff(target, axis=1), axis=2).sum(1) / (target.shape[1] - 1)


def m_step_terms(x, target, grid: VoxelGrid, field, alpha_direction: float = 1.0,
                 step=None, at=None, ribbons=None) -> dict:
    """The M-step's energy of strands ``x``, term by term (m² per strand).

    Parameters
    ----------
    x, target, grid, field, alpha_direction, step, at : as :func:`m_step_energy`.
    ribbons : :class:`dynhair.spacetime.ribbon_term.RibbonPoints` or None, frame t's
        ribbons with their term's parameters (its ``params.weight`` λ).

    Returns
    -------
    dict of (N,) float64: ``direction`` (α Σ ‖Δx − εV‖²), ``data`` (Σ ‖x − ξ*‖²),
    ``ribbon`` (λ Σ ρ_i, 0 without ribbons), ``total`` (their sum, what :func:`m_step`
    minimises).
    """
    from .ribbon_term import strand_ribbon_energy

    x = np.asarray(x, np.float64)
    target = np.asarray(target, np.float64)
    n, k = x.shape[:2]
    h = _steps(target) if step is None else np.asarray(step, np.float64)
    at = x if at is None else np.asarray(at, np.float64)
    v = _unit_field(grid, field, at[:, :-1].reshape(-1, 3)).reshape(n, k - 1, 3)
    edge = np.diff(x, axis=1) - h[:, None, None] * v
    out = {"direction": alpha_direction * (edge ** 2).sum((1, 2)),
           "data": ((x[:, 1:] - target[:, 1:]) ** 2).sum((1, 2)),
           "ribbon": np.zeros(n)}
    if ribbons is not None and ribbons.params.weight > 0 and n:
        out["ribbon"] = ribbons.params.weight * strand_ribbon_energy(x, ribbons)
    out["total"] = out["direction"] + out["data"] + out["ribbon"]
    return out


def m_step_energy(x, target, grid: VoxelGrid, field, alpha_direction: float = 1.0,
                  step=None, at=None, ribbons=None) -> np.ndarray:
    """Eq. 7's energy of strands ``x`` against the E-step average ``target`` (plus the
    ribbon data term with ``ribbons``).

    Parameters
    ----------
    x : (N, K, 3) float, metres, the aligned strands ξ'.
    target : (N, K, 3) float, metres, the E-step averages ξ*.
    grid : VoxelGrid of the direction field.
    field : (X, Y, Z, 3) float, the direction field V_t.
    alpha_direction : weight of the direction term.
    step : (N,) float or None, ε per strand (default: the length of ``target`` / (K − 1)).
    at : (N, K, 3) or None, where V is sampled (default ``x``: the energy of a fixed point).
    ribbons : RibbonPoints or None (:func:`m_step_terms`).

    Returns
    -------
    (N,) float64 energy per strand, m².
    """
    return m_step_terms(x, target, grid, field, alpha_direction, step, at, ribbons)["total"]


def _banded(k: int, alpha: float) -> np.ndarray:
    """Upper banded form of ``α DᵀD + I`` over the K − 1 free points (root eliminated)."""
    m = k - 1
    diag = np.full(m, 2.0 * alpha + 1.0)
    diag[-1] = alpha + 1.0
    ab = np.zeros((2, m))
    ab[1] = diag
    ab[0, 1:] = -alpha
    return ab


def m_step(target, grid: VoxelGrid, field, roots=None, alpha_direction: float = 1.0,
           iterations: int = 3, start=None, ribbons=None):
    """Eq. 7: align E-step averages with the direction field, roots fixed (§5.3 M-step).

    Parameters
    ----------
    target : (N, K, 3) float, metres, E-step averages ξ*_t (finite; K ≥ 2).
    grid : VoxelGrid of the direction field.
    field : (X, Y, Z, 3) float, the direction field V_t (directed root → tip; need not be
        unit, it is normalised where sampled).
    roots : (N, 3) float or None, metres, the fixed roots (default ``target[:, 0]``).
    alpha_direction : weight of the direction term (paper: 1).
    iterations : re-samplings of V (and re-matchings of the ribbons) at the current
        estimate, each followed by one exact solve.
    start : (N, K, 3) or None, where V is first sampled (default ``target``).
    ribbons : :class:`dynhair.spacetime.ribbon_term.RibbonPoints` or None: with a weight
        λ > 0 (its ``params``), also pull each free point onto the nearest agreeing ribbon
        point of the frame (:mod:`dynhair.spacetime.ribbon_term`; reweighted least
        squares: a per-point diagonal on the same tridiagonal system).

    Returns
    -------
    aligned : (N, K, 3) float64, metres, roots exactly ``roots``.
    energy : (N,) float64, the energy minimised (eq. 7, plus the ribbon term with
        ``ribbons``) at ``aligned`` with V sampled there, m².

    References
    ----------
    Xu et al. 2014, §5.3, eq. 7.

    Examples
    --------
    >>> g = VoxelGrid(np.full(3, -0.1), 0.01, (21, 21, 21))
    >>> f = np.zeros(g.shape + (3,)); f[..., 2] = -1.0           # hair hanging down (−z)
    >>> s = np.stack([np.zeros(6), 0.002 * np.arange(6) ** 1.5, -0.01 * np.arange(6)], 1)[None]
    >>> x, e = m_step(s, g, f)
    >>> bool(np.allclose(x[0, 0], s[0, 0])), bool(e[0] < m_step_energy(s, s, g, f)[0])
    (True, True)
    """
    y = np.asarray(target, np.float64)
    x = m_step_solve(target, grid, field, roots, alpha_direction, iterations, start, ribbons)
    return x, m_step_energy(x, y, grid, field, alpha_direction, _steps(y), ribbons=ribbons)


def m_step_solve(target, grid: VoxelGrid, field, roots=None, alpha_direction: float = 1.0,
                 iterations: int = 3, start=None, ribbons=None) -> np.ndarray:
    """:func:`m_step`'s aligned strands alone, (N, K, 3) float64 metres (same parameters),
    for a caller that scores them itself (e.g. term by term, :func:`m_step_terms`)."""
    from .ribbon_term import solve_tridiagonal, strand_tangents

    y = np.asarray(target, np.float64)
    if y.ndim != 3 or y.shape[2] != 3 or y.shape[1] < 2:
        raise ValueError(f"target strands must be (N, K >= 2, 3) metres, got {y.shape}")
    if not np.all(np.isfinite(y)):
        raise ValueError("target strands contain NaN or inf; pass only strands the E-step filled")
    n, k = y.shape[:2]
    r = y[:, 0] if roots is None else np.asarray(roots, np.float64).reshape(n, 3)
    h = _steps(y)
    ab = _banded(k, alpha_direction)
    pull = ribbons is not None and ribbons.params.weight > 0
    x = y.copy() if start is None else np.asarray(start, np.float64).copy()
    x[:, 0] = r
    for _ in range(max(int(iterations), 1)):
        v = _unit_field(grid, field, x[:, :-1].reshape(-1, 3)).reshape(n, k - 1, 3)
        b = alpha_direction * h[:, None, None] * v          # (N, K-1, 3) wanted edges
        # normal equations for the free points 1..K-1: (α DᵀD + I) y = α Dᵀ b' + ξ*
        # with b' = b and the root's edge moved to the right-hand side
        rhs = y[:, 1:].copy()
        rhs += b                                            # + edge i-1 → i  (D row i-1)
        rhs[:, :-1] -= b[:, 1:]                             # − edge i → i+1
        rhs[:, 0] += alpha_direction * r
        if pull:
            # the ribbon term's quadratic majoriser at x: λ a w ‖x_i − p_i‖²
            prm = ribbons.params
            p, a, d = ribbons.match(x[:, 1:].reshape(-1, 3),
                                    strand_tangents(x)[:, 1:].reshape(-1, 3))
            w = (prm.weight * a / (1.0 + (d / prm.scale_m) ** 2)).reshape(n, k - 1)
            rhs += w[..., None] * p.reshape(n, k - 1, 3)
            x[:, 1:] = solve_tridiagonal(ab[1][None] + w, -alpha_direction, rhs)
            continue
        sol = solveh_banded(ab, rhs.transpose(1, 0, 2).reshape(k - 1, -1), check_finite=False)
        x[:, 1:] = sol.reshape(k - 1, n, 3).transpose(1, 0, 2)
    return x


def make_warp(cameras, path_indices, params=None, head_motion: Callable | None = None,
              visibility: Callable | None = None) -> Callable:
    """The E-step's warp ``warp(strands, t_from, t_to, roots_to) -> (N, K, 3)``.

    Parameters
    ----------
    cameras, path_indices : as for :func:`dynhair.predict.predict.predict_strands`.
    params : PredictionParams or None.
    head_motion : ``head_motion(t_from, t_to) -> (R, T)`` or None
        (``Capture.head_motion_between``).
    visibility : ``visibility(strands (N, K, 3), frame) -> (V, N, K) bool`` or None.

    Returns
    -------
    callable; its result is uniformly resampled, root exactly ``roots_to``.
    """
    from ..predict.predict import PredictionParams, predict_strands

    params = params or PredictionParams()
    seen: dict = {}           # the same strands of t_from are warped to up to 6 frames

    def warp(strands, t_from: int, t_to: int, roots_to):
        vis = None
        if visibility is not None:
            key = (int(t_from), strands.shape, float(np.asarray(strands, np.float64).sum()))
            if key not in seen:
                if len(seen) >= 8:
                    seen.pop(next(iter(seen)))
                seen[key] = visibility(strands, t_from)
            vis = seen[key]
        head = None if head_motion is None else head_motion(t_from, t_to)
        out, _ = predict_strands(strands, t_from, t_to, cameras, path_indices, vis, params,
                                 fix_root=np.asarray(roots_to, np.float64), head_motion=head)
        res = resample_uniform(out)
        res[:, 0] = roots_to
        return res

    return warp


def _finite(x) -> np.ndarray:
    return np.isfinite(x).all(axis=(1, 2))


def optimize_sequence(initial, roots, field_at: Callable, warp: Callable, out,
                      params: EMParams = EMParams(), scratch=None, valid=None,
                      log: Callable | None = None, ribbons_at: Callable | None = None
                      ) -> EMResult:
    """§5.3 over a whole sequence, streamed frame by frame (EM iterations until it stalls).

    Parameters
    ----------
    initial : (T, N, K, 3) array-like (numpy, zarr), metres, the initial strands S_0 (after
        length correction), uniformly resampled, NaN (or ``valid`` False) where a strand
        does not exist in a frame. Not modified.
    roots : (T, N, 3) array-like or callable ``roots(t) -> (N, 3)``, metres, the roots in
        world coordinates at each frame (scalp roots moved with the head).
    field_at : callable ``field_at(t) -> (VoxelGrid, (X, Y, Z, 3) field)``, the direction
        field of frame t (loaded on demand; only one is held at a time).
    warp : callable ``warp(strands (N, K, 3), t_from, t_to, roots_to (N, 3)) -> (N, K, 3)``
        (:func:`make_warp`).
    out : (T, N, K, 3) writable array-like, receives the final strands.
    params : EMParams.
    scratch : (T, N, K, 3) writable array-like or None (default: numpy in memory), holds the
        intermediate iterations (with ``out``, ping-pong).
    valid : (T, N) bool or None (default: finite in ``initial``).
    log : callable ``log(message: str)`` or None, gets one line per iteration.
    ribbons_at : callable ``ribbons_at(t) -> RibbonSet`` or None: with
        ``params.ribbon_weight`` > 0, the M-step's ribbon data term uses frame t's ribbons
        (``energies`` and the ``direction`` term then include it, as the ``ribbon`` term).

    Returns
    -------
    EMResult (``out`` holds the strands of the last iteration; NaN where invalid).

    References
    ----------
    Xu et al. 2014, §5.3, eq. 6 (E-step) and eq. 7 (M-step).
    """
    T, N, K = initial.shape[:3]
    root_of = roots if callable(roots) else (lambda t: np.asarray(roots[t], np.float64))
    if valid is None:
        valid = np.stack([_finite(np.asarray(initial[t])) for t in range(T)])
    valid = np.asarray(valid, bool).copy()
    if valid.shape != (T, N):
        raise ValueError(f"valid must be (T, N) = {(T, N)}, got {valid.shape}")
    if scratch is None:
        scratch = np.full((T, N, K, 3), np.nan, np.float32)
    deltas = tuple(int(d) for d in params.deltas)
    w_all = gaussian_weights(deltas, params.sigma)
    res = EMResult()
    # ping-pong: iteration i reads src and writes dst; the last one must write ``out``
    src = initial
    prev_energy = None
    for it in range(params.max_iterations):
        dst = out if (it % 2 == 0) else scratch
        total, moved, new_valid = 0.0, 0.0, valid.copy()
        terms = {"direction": 0.0, "data": 0.0, "spread": 0.0, "start": 0.0}
        window: dict[int, np.ndarray] = {}
        for t in range(T):
            clock = time.perf_counter()
            for f in [f for f in window if f < t + min(deltas)]:
                del window[f]
            for d in deltas:
                f = t + d
                if 0 <= f < T and f not in window:
                    window[f] = np.asarray(src[f], np.float64)
            r = root_of(t)
            res.seconds["io"] += time.perf_counter() - clock
            clock = time.perf_counter()
            use = [(d, w) for d, w in zip(deltas, w_all) if 0 <= t + d < T]
            stack = np.full((len(use), N, K, 3), np.nan)
            present = np.zeros((len(use), N), bool)
            for j, (d, _) in enumerate(use):
                f = t + d
                ok = valid[f] & np.isfinite(r).all(1)
                if not ok.any():
                    continue
                if d == 0:
                    stack[j, ok] = window[f][ok]
                else:
                    stack[j, ok] = warp(window[f][ok], f, t, r[ok])
                present[j] = ok
            avg, filled = e_step_average(stack, [w for _, w in use], present)
            spread = e_step_spread(stack, [w for _, w in use], present, avg)[filled]
            res.seconds["e_step"] += time.perf_counter() - clock
            clock = time.perf_counter()
            grid, fld = field_at(t)
            x = np.full((N, K, 3), np.nan)
            energy = np.zeros(0)
            rib = None
            if ribbons_at is not None and params.ribbon_weight > 0:
                from .ribbon_term import RibbonPoints

                rib = RibbonPoints.from_ribbons(ribbons_at(t), params.ribbon_term())
            if filled.any():
                x[filled], energy = m_step(avg[filled], grid, fld, r[filled],
                                           params.alpha_direction, params.m_iterations,
                                           ribbons=rib)
                start = m_step_energy(avg[filled], avg[filled], grid, fld, params.alpha_direction,
                                      ribbons=rib)
                data = ((x[filled][:, 1:] - avg[filled][:, 1:]) ** 2).sum()
                terms["data"] += float(data)
                terms["direction"] += float(energy.sum() - data)
                terms["spread"] += float(spread.sum())
                terms["start"] += float(start.sum())
            res.seconds["m_step"] += time.perf_counter() - clock
            clock = time.perf_counter()
            both = filled & valid[t]
            if both.any():
                moved += float(np.linalg.norm(x[both] - window[t][both], axis=2).mean()) * both.sum()
            total += float(energy.sum())
            new_valid[t] = filled
            dst[t] = x.astype(np.float32)
            res.seconds["io"] += time.perf_counter() - clock
        valid = new_valid
        res.energies.append(total)
        res.terms.append(terms)
        res.changes.append(moved / max(int(valid.sum()), 1))
        res.iterations = it + 1
        if log is not None:
            log(f"EM iteration {it + 1}: energy {total:.6g} m² (direction "
                f"{terms['direction']:.6g}, data {terms['data']:.6g}; at the E-step average "
                f"{terms['start']:.6g}), E-step spread {terms['spread']:.6g} m², mean change "
                f"{1000 * res.changes[-1]:.3f} mm")
        src = dst
        stalled = (prev_energy is not None
                   and prev_energy - total <= params.tolerance * abs(prev_energy))
        prev_energy = total
        if it + 1 >= params.min_iterations and stalled:
            break
    if src is not out:                                  # the last iteration wrote scratch
        for t in range(T):
            out[t] = src[t]
    res.valid = valid
    return res
