"""§4.2 hair prediction: warp strands from frame t to t′ along the motion paths crossing them.

Single view (:func:`predict_strands_2d`): for a projected strand ξ_t^V (K particles, pixels)
collect the paths Φ^V passing within 2 px of it (:mod:`dynhair.predict.targets`), and
find ξ_t′^V minimising eq. 4, ``E = α_Φ E_Φ + α_len E_len + α_Δ E_Δ`` (α = 300, 1, 1), by ICP:
closest points on the current estimate, then one sparse (banded) linear solve, repeated until
no particle moves more than ``tolerance_px`` (or ``max_iterations`` times). Multi view
(:func:`predict_strands`): the same E_Φ summed over every view where the strand is visible,
solved for the 3D particles by Gauss–Newton on the perspective projection (linearised at the
closest point each iteration).

Exact discretisation (ξ = the strand at t, X = the unknown strand at t′, i = 0..K−1, all
image terms in pixels, 3D terms multiplied by s² to be pixels too)::

    E_Φ    = Σ_v Σ_{φ ∈ Φ^v} w_φ ρ_φ²,  ρ_φ = n_φ · (π_v((1 − a_φ) X(j_φ) + a_φ X(j_φ + 1)) − p_φ)
    E_len  = Σ_{i=0}^{K−2} ‖(X(i+1) − X(i)) − R_i (ξ(i+1) − ξ(i))‖²                     (· s²)
    E_Δ    = Σ_{i=1}^{K−2} ‖(2X(i) − X(i−1) − X(i+1)) − R'_i (2ξ(i) − ξ(i−1) − ξ(i+1))‖²   (· s²)
    E_stay = Σ_i ‖X(i) − ξ(i)‖²                                                          (· s²)
    E      = α_Φ E_Φ + α_len E_len + α_Δ E_Δ + α_stay E_stay

* ``(j_φ, a_φ)``: the closest point of the target ``p_φ`` on the current estimate's
  projected polyline (π_v = identity in the single-view case) — the paper's eq. 3; ``n_φ``
  the unit vector from that point to ``p_φ`` (the segment normal when it is on the curve,
  the end segment's normal past either end). ``ρ_φ`` is then the Gauss–Newton
  linearisation of the point-to-curve distance of eq. 3 ("point-to-line" ICP). A
  point-to-point residual at a frozen ``s_φ`` instead holds every particle at its
  parameter with weight α_Φ, so the strand cannot slide along itself between iterations
  (a rotated strand then converges to a shorter, unevenly spaced polyline).
* **Why not the paper's E_len = Σ‖X(i+1) − X(i)‖²**: taken literally it is minimised by a
  strand collapsed to a point, so every unconstrained part (past the last path, between
  sparse paths) shrinks toward its neighbours. Its purpose is to *preserve* length, so it is
  written on the edge vectors relative to ξ_t. Likewise E_Δ is on Laplacian coordinates
  *relative to those of ξ_t* (Sorkine et al. 2004 preserve δ_i, they do not flatten it).
  With ``R = I`` (``rotate=False``) both are smoothness terms on the
  displacement field X − ξ_t: the motion seen by the few paths of one part of the strand
  spreads to the rest of it.
* ``rotate=True`` (default): ``R_i = R'_i = R``, the rotation best aligning ξ to the current
  estimate (2D closed form, 3D Kabsch), re-estimated every iteration, so a strand that
  swings rigidly pays nothing and only non-rigid change of edges and bending is penalised.
  A per-edge variant (each edge's own minimal rotation, as-rigid-as-possible) was dropped:
  with sparse, noisy paths it lets strands fold (docs/DESIGN.md has the figures).
* ``s`` (3D only): the strand's mean pixels per metre in its views (focal / depth); 2D: 1.
* ``w_φ``: with ``robust_px = c₀``, the Cauchy IRLS weight ``1 / (1 + (d_φ / c)²)`` of the
  current distance ``d_φ``, ``c = max(c₀, robust_factor · median_φ d_φ)`` (annealed: large
  while the whole strand is far from its targets); times ``min(1, density_cap · K / M)`` for a
  strand with M targets. Paths crossing a strand include those of hair crossing it and moving
  otherwise; with plain least squares (the paper) one such crossing pulls the strand off.
  The density cap
  keeps the data term of densely sampled strands (hundreds of paths in 12 views) from
  drowning the shape terms; the paper's "motion paths are typically sparse" regime (M ≤
  density_cap · K) is unchanged.
* ``E_stay``: in 3D, directions no view observes (depth with one view, sliding along the
  strand — the barber pole) are otherwise free; this prior keeps them at ξ_t, or, with the
  head's motion given, at ξ_t moved with the head (where the solve also starts). The paper
  has no such term (it has no depth null space in 2D).
* A small Levenberg–Marquardt damping ``s² μ ‖X − X_current‖²`` (μ = 1e-3) keeps each
  linear system definite; it vanishes at convergence.
* ``fix_root``: particle 0 is eliminated from the system (a hard constraint, §5.3's E-step).

Defaults (α_len = α_Δ = 100, α_stay = 0.1, robust 0.5 px, cap 0.25, ``rotate=True``,
coherence σ = 8 mm) were chosen on the synthetic shake and wind captures and the Cycles
``blender_dev`` and ``blender_shake`` (see
:mod:`dynhair.evaluate.prediction`); ``PredictionParams(alpha_length=1, alpha_laplacian=1,
alpha_stay=0, robust_px=0, density_cap=0, coherence_sigma=0, restore_lengths=False)`` is
the paper's energy with the length/Laplacian terms made shape-preserving.

**Slice directions**: given row and column paths of a view (``direction="both"``), each part
of a strand collects the paths of the slices that cross it best (rows where its projection
is steeper than 45°, columns elsewhere; :func:`dynhair.predict.targets.collect_targets`),
the paper's remedy (§6, Fig. 11) for slices that run along the hair (wind lifts hair until
rows run along it).

**Spatial coherence** (multi view, ``coherence_sigma`` > 0, the default): the per-strand
solutions are then averaged over 3D neighbours (:mod:`dynhair.predict.coherence`), each
strand weighted by its support, and their segment lengths restored. Paths are sparse (~50
per strand over 8 views on the synthetic captures, most from neighbouring hair), so one
strand's solution is noisy; hair millimetres apart moves alike. The paper predicts each
strand alone (``coherence_sigma=0``). A strand with no supporting path then follows its
neighbours (``support = 0``, its own weight is 0); without coherence it stays where it is
(its root, if held, goes where it is held).

**Parts no two views see** (multi view, ``head_motion`` given, ``min_views_located = 2``):
a particle that one view sees has a free depth, one that no view sees has no data; the
shape terms and the neighbours' average move them with the seen hair, which under wind is
the wrong guess (the outer hair is blown, the hair under it is sheltered) and on a moving
head a poor one. They are put where the head's rigid motion takes them instead, after the
seen parts' lengths are restored, and the lengths restored again. Two views are what a
point needs to be triangulated at all (the threshold's figures are in docs/DESIGN.md). The
paper's prediction only has the strand's visible parts and leaves the rest to §5.

Example
-------
>>> import numpy as np
>>> from dynhair.motion import MotionPaths, PathIndex
>>> rows = np.arange(20, 61)          # a vertical strand x = 50 at t = 0, x = 53 at t = 1
>>> paths = MotionPaths.from_lists([(int(y), 0, [50.0, 53.0]) for y in rows], width=100, height=80, num_frames=2)
>>> strand = np.stack([np.full(9, 50.0), np.linspace(20, 60, 9)], axis=1)[None]
>>> moved, support = predict_strands_2d(strand, 0, 1, PathIndex.build(paths))
>>> int(support[0]), bool(np.abs(moved[0, :, 0] - 53.0).max() < 0.05)
(41, True)
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from dynhair.geometry.projection import project_packed

from .coherence import restore_lengths, smooth_strand_motion
from .solve import pack_cameras, solve_strands
from .targets import PathTargets, collect_targets

__all__ = ["PredictionParams", "predict_strands", "predict_strands_2d", "collect_view_targets"]


@dataclass(frozen=True)
class PredictionParams:
    """Parameters of §4.2 (defaults: the paper's where it gives them).

    Attributes
    ----------
    alpha_path, alpha_length, alpha_laplacian : α_Φ, α_len, α_Δ of eq. 4 (paper: 300, 1, 1;
        defaults 300, 100, 100 — with the density cap and robust weights below). 30, 30
        until the Cycles captures: stiffer shapes help every head-driven capture and cost
        the wind a little (Δ = 1, root on the head, paths + flow, % of no motion, 30 → 100:
        ``blender_shake`` 44.4 → 42.3, its particles two views see 32.1 → 30.7,
        ``blender_dev`` 24.7 → 24.0, synthetic shake 36.5 → 36.0, wind preset 80.5 → 81.1;
        300 gains more on the first three but no longer converges in 10 iterations on a
        rigidly moved strand; docs/DESIGN.md).
    alpha_stay : weight of the no-motion prior ``s² ‖X − ξ_t‖²`` (0.1; 0 = none, the paper);
        ξ_t moved with the head when the head's motion is given.
    radius : px, a path "crosses" the strand when it passes within this distance (2).
    spacing : px, step of a dense flow's samples along the strand when ``flow_spacing`` is
        None (1; paths are found exactly within ``radius`` of the polyline,
        :func:`dynhair.predict.targets.collect_targets`).
    flow_spacing : px, step of the targets a dense flow gives along each visible projected
        strand (:class:`dynhair.motion.flow.DenseFlow` among the path indexes; None: every
        ``spacing`` px).
    transport : carry each target by its path's offset from the strand at t
        (:mod:`dynhair.predict.targets`).
    rotate : rotate the rest edges / Laplacians by the strand's best rigid rotation
        (module docstring; False: the regularisers are on the displacement field X − ξ_t).
    kabsch : with ``rotate``, R is re-fitted to the estimate by Kabsch at every trial point
        (True, as 26c334a did at every iteration) rather than solved for with X (False: the
        rotation that minimises E_len + E_Δ, which charges nothing for bending that a
        rotation of the edges explains). Measured, 1000 strands, % of no motion over
        Δ = ±1..3: blender_shake 45.76 → 44.24 (26c334a 44.37), standard 32.66 → 32.38
        (26c334a 32.35); docs/prediction_solver.md.
    edge_length : E_len pulls each edge to its rest *length* along its current direction
        (a linearised inextensibility constraint) instead of to the rotated rest edge
        (False). With perfect paths of the strand alone it recovers the sliding of a
        non-rigidly moving strand better (wind, 10 m/s: 42 → 34 % of the no-motion error);
        with traced paths it did not help (head shake 34.7 → 37.3 %, blender_dev 58 → 65 %).
    robust_px : floor of the Cauchy scale of the IRLS weights, px; 0 = plain least squares
        (the paper).
    robust_factor : the scale is ``max(robust_px, robust_factor × median distance)`` of the
        strand's targets to its current estimate, per iteration.
    density_cap : a strand with M targets (over all views) weighs each
        ``α_Φ · min(1, density_cap · K / M)``; 0 = α_Φ each (the paper's literal sum).
    damping : Levenberg–Marquardt μ at the start of each solve and its floor (×10 after a
        step that does not lower the energy, ÷10 after one that does; docs/prediction_solver.md).
    max_iterations : ICP / Gauss–Newton iterations at most (10). Measured (Δ = −1, 1, 3, root
        on the head, 4 frames × 2000 strands): 10 instead of 30 left the error within ±0.3
        points of the no-motion share on the shake and the coherent wind and lowered it by ~1
        point on ``blender_dev``, at 1.4–2× the speed. On the shake, 29 % of the strands
        still moved by more than ``tolerance_px`` after 30 iterations; the extra iterations
        did not make them better.
    tolerance_px : stop when no particle moves more than this, px.
    energy_tolerance : stop when an accepted step lowers the energy by at most this share
        of it (1e-3). With ``kabsch``, 10 / 1e-3 use 9.1 solves per strand on average on
        the prediction-speed frame (40 % stop before 10); running to convergence
        (max_iterations 40, 1e-5) took blender_shake from 44.24 to 44.51 % of the no-motion
        error (docs/prediction_solver.md), so 10 / 1e-3 are kept.
    min_support : fewest paths a strand needs to be moved (else it stays).
    coherence_sigma : metres; > 0: after the per-strand solve, average the displacements of
        all strands over 3D neighbours with a Gaussian of this σ, weighted by support
        (:func:`dynhair.predict.coherence.smooth_strand_motion`; multi-view only; 0 = off,
        the paper's per-strand prediction). Default 8 mm.
    coherence_saturation : a strand with this many supporting paths counts fully in that
        average; fewer, proportionally less (0 paths: it only follows its neighbours).
    restore_lengths : multi view: give every predicted strand back its segment lengths at t
        afterwards (follow-the-leader from the root,
        :func:`dynhair.predict.coherence.restore_lengths`; also at the end of the coherence
        step). E_len is soft, so a strand pulled by many paths
        stretches and its outer particles drift along it: with perfect paths of its own
        crossings in every view, coherent 10 m/s wind, 40.7 → 7.7 % of the no-motion error;
        with traced paths, each strand alone, shake 46.7 → 42.3 %, coherent wind 101.7 →
        88.6 %, ``blender_dev`` 98.1 → 92.4 %.
    min_views_located : multi view, with the head's motion given (``head_motion`` of
        :func:`predict_strands`): particles that fewer than this many views see at t are
        put where the head's rigid motion takes them (their segment lengths restored with
        the rest). One view leaves a particle's depth
        free and none leaves it unobserved; what neighbours and the strand's shape terms
        then give it is, measured, worse than the head's motion (module docstring). 0 = off.
    head_driven : ... but not where the head drives the hair: when the head's rigid motion
        moves the located particles by at least this share of what the prediction moves
        them (medians over those particles), the unseen parts keep the prediction (they
        lag the head with their seen neighbours, as on a shaking or nodding head); below it
        (wind on a still head) they move with the head. 0 = always with the head.
    """

    alpha_path: float = 300.0
    alpha_length: float = 100.0
    alpha_laplacian: float = 100.0
    alpha_stay: float = 0.1
    radius: float = 2.0
    spacing: float = 1.0
    flow_spacing: float | None = 10.0
    transport: bool = True
    rotate: bool = True
    kabsch: bool = True
    edge_length: bool = False
    robust_px: float = 0.5
    robust_factor: float = 2.0
    density_cap: float = 0.25
    damping: float = 1e-3
    max_iterations: int = 10
    tolerance_px: float = 1e-3
    energy_tolerance: float = 1e-3
    min_support: int = 1
    coherence_sigma: float = 0.008
    coherence_saturation: float = 20.0
    restore_lengths: bool = True
    min_views_located: int = 2
    head_driven: float = 0.5

    def solver_kwargs(self) -> dict:
        return {"alpha_path": self.alpha_path, "alpha_len": self.alpha_length,
                "alpha_lap": self.alpha_laplacian, "alpha_stay": self.alpha_stay,
                "damping": self.damping,
                "robust": self.robust_px, "robust_factor": self.robust_factor,
                "density_cap": self.density_cap,
                "rotate": self.rotate, "kabsch": self.kabsch, "edge_length": self.edge_length,
                "max_iter": self.max_iterations, "tol": self.tolerance_px,
                "ftol": self.energy_tolerance}


def _roots(fix_root, strands):
    """(fixed (N,) bool, roots (N, D) float64 or None) from the ``fix_root`` argument."""
    n, d = strands.shape[0], strands.shape[2]
    if fix_root is None or fix_root is False:
        return np.zeros(n, bool), None
    if fix_root is True:
        return np.ones(n, bool), None
    roots = np.asarray(fix_root, np.float64)
    if roots.shape != (n, d):
        raise ValueError(f"fix_root: give True/False or the (N, {d}) = {(n, d)} root positions "
                         f"at t', got shape {roots.shape}")
    return np.ones(n, bool), roots


def _check_strands(strands, dim: int, what: str) -> np.ndarray:
    s = np.asarray(strands)
    if s.ndim != 3 or s.shape[2] != dim or s.shape[1] < 2:
        unit = "pixels" if dim == 2 else "world metres"
        raise ValueError(f"{what} must be (N, K >= 2, {dim}) {unit}, got shape {s.shape}")
    if not np.all(np.isfinite(s)):
        raise ValueError(f"{what} contain NaN or inf; drop or fill those strands first")
    return s


def predict_strands_2d(strands, t: int, t_prime: int, path_index, visible=None,
                       params: PredictionParams = PredictionParams(), fix_root=False):
    """Single-view prediction of projected strands from frame t to t′ (§4.2).

    Parameters
    ----------
    strands : (N, K, 2) float, projected strands ξ_t^V, pixels.
    t, t_prime : int frames (t′ < t reads the paths backwards).
    path_index : PathIndex of the view, or a list (one per slice direction).
    visible : (N, K) bool or None; only segments with both ends visible collect paths.
    params : PredictionParams.
    fix_root : False, True (keep particle 0 where it is) or (N, 2) root positions at t′.

    Returns
    -------
    strands_t_prime : (N, K, 2) float32 pixels; support : (N,) int64 paths used per strand
    (0: the strand had fewer than ``min_support`` and is returned unchanged).
    """
    s = _check_strands(strands, 2, "projected strands")
    seg_ok = None
    if visible is not None:
        vis = np.asarray(visible, bool)
        if vis.shape != s.shape[:2]:
            raise ValueError(f"visible must be (N, K) = {s.shape[:2]}, got {vis.shape}")
        seg_ok = vis[:, :-1] & vis[:, 1:]
    tg = collect_targets(s, seg_ok, t, t_prime, path_index, params.radius, params.spacing,
                         params.transport, flow_spacing=params.flow_spacing)
    offsets, target, support = _min_support(tg, params.min_support)
    fixed, roots = _roots(fix_root, s)
    out, _ = solve_strands(s, offsets, np.zeros(len(target), np.int64), target, roots=roots,
                           fixed=fixed, **params.solver_kwargs())
    return out.astype(np.float32), support


def _min_support(tg: PathTargets, min_support: int):
    """Drop the targets of strands with fewer than ``min_support`` of them."""
    counts = tg.counts
    ok = counts >= max(int(min_support), 1)
    keep = np.repeat(ok, counts)
    offsets = np.r_[0, np.cumsum(np.where(ok, counts, 0))].astype(np.int64)
    return offsets, tg.target[keep], np.where(ok, counts, 0).astype(np.int64)


def collect_view_targets(strands, t: int, t_prime: int, cameras, path_indices, visibility=None,
                         params: PredictionParams = PredictionParams()):
    """Φ^v of every view for 3D strands → CSR targets by strand, grouped by view.

    Parameters
    ----------
    strands : (N, K, 3) float world metres at t.
    cameras : ``{view: Camera}`` or a sequence of Cameras (same order as ``path_indices``).
    path_indices : ``{view: PathIndex or [PathIndex, ...]}`` (or a sequence, same order).
    visibility : (V, N, K) bool or None (None: every point in front of a camera and inside
        its image counts as visible — no occlusion test).

    Returns
    -------
    offsets : (N + 1,) int64; view : (M,) int64 view number; target : (M, 2) float64 px;
    names : the view order used.
    """
    return _collect_view_targets(strands, t, t_prime, cameras, path_indices, visibility,
                                 params)[:4]


def _collect_view_targets(strands, t, t_prime, cameras, path_indices, visibility, params):
    """:func:`collect_view_targets`, and ``seen`` (N, K) int64: how many views see each
    particle (the same test that decides where paths are collected)."""
    names, cams, idx = _views(cameras, path_indices)
    s = np.asarray(strands, np.float64)
    N, K = s.shape[:2]
    visibility = _check_visibility(visibility, names, N, K)
    strand_ids, views, targets = [], [], []
    seen = np.zeros((N, K), np.int64)
    for v, (cam, index) in enumerate(zip(cams, idx)):
        uv, ok = _seen_in_view(cam, s, None if visibility is None else visibility[v])
        seen += ok
        tg = collect_targets(uv, ok[:, :-1] & ok[:, 1:], t, t_prime, index, params.radius,
                             params.spacing, params.transport,
                         flow_spacing=params.flow_spacing)
        strand_ids.append(np.repeat(np.arange(N), tg.counts))
        views.append(np.full(len(tg.target), v, np.int64))
        targets.append(tg.target)
    strand_ids = np.concatenate(strand_ids) if strand_ids else np.zeros(0, np.int64)
    order = np.argsort(strand_ids, kind="stable")        # by strand, then view (stable)
    offsets = np.searchsorted(strand_ids[order], np.arange(N + 1)).astype(np.int64)
    view = np.concatenate(views)[order] if views else np.zeros(0, np.int64)
    target = np.concatenate(targets)[order] if targets else np.zeros((0, 2))
    return offsets, view, target, names, seen


@numba.njit(cache=True, nogil=True, parallel=True)
def _project_seen(strands, cam, width, height, uv, ok):
    """uv (N, K, 2) ← the particles projected by the packed camera ``cam`` (1, 22);
    ok (N, K) ← in front of it (z > 1e-6) and inside the image."""
    N, K = strands.shape[:2]
    c = cam[0]
    for s in numba.prange(N):
        jac = np.empty((2, 3))
        for i in range(K):
            X = strands[s, i]
            project_packed(X, cam, 0, uv[s, i], jac, False)
            z = c[11] * X[0] + c[12] * X[1] + c[13] * X[2] + c[16]
            u, v = uv[s, i, 0], uv[s, i, 1]
            ok[s, i] = (z > 1e-6) and -0.5 <= u < width - 0.5 and -0.5 <= v < height - 0.5


def _seen_in_view(cam, strands, visible=None):
    """Projected particles (N, K, 2) px and which of them the view sees (N, K) bool: in
    front of the camera, inside the image and, if given, ``visible``."""
    N, K = strands.shape[:2]
    uv = np.empty((N, K, 2))
    ok = np.empty((N, K), np.bool_)
    _project_seen(np.ascontiguousarray(strands, np.float64), pack_cameras([cam]),
                  float(cam.width), float(cam.height), uv, ok)
    return uv, ok if visible is None else ok & visible


def _check_visibility(visibility, names, N, K):
    if visibility is None:
        return None
    visibility = np.asarray(visibility, bool)
    if visibility.shape != (len(names), N, K):
        raise ValueError(f"visibility must be (V, N, K) = {(len(names), N, K)} (views in the "
                         f"order {names}), got {visibility.shape}")
    return visibility


def _rigid(head_motion, strands) -> np.ndarray:
    """(N, K, 3) strands moved by ``head_motion = (R (3, 3), T (3,))``: ``R x + T``."""
    try:
        R, T = (np.asarray(a, np.float64) for a in head_motion)
    except (TypeError, ValueError):
        raise ValueError("head_motion must be a pair (R (3, 3), T (3,)), e.g. "
                         "Capture.head_motion_between(t, t_prime)") from None
    if R.shape != (3, 3) or T.shape != (3,) or not (np.isfinite(R).all() and np.isfinite(T).all()):
        raise ValueError(f"head_motion must be a finite pair (R (3, 3), T (3,)), got shapes "
                         f"{R.shape}, {T.shape}")
    return strands @ R.T + T


def _views(cameras, path_indices):
    if isinstance(path_indices, dict):
        names = list(path_indices)
        if isinstance(cameras, dict):
            missing = [n for n in names if n not in cameras]
            if missing:
                raise KeyError(f"no camera for view(s) {missing}; cameras have {sorted(cameras)}")
            cams = [cameras[n] for n in names]
        else:
            cams = list(cameras)
        idx = [path_indices[n] for n in names]
    else:
        idx = list(path_indices)
        cams = list(cameras.values()) if isinstance(cameras, dict) else list(cameras)
        names = list(cameras) if isinstance(cameras, dict) else list(range(len(idx)))
    if len(cams) != len(idx):
        raise ValueError(f"{len(cams)} cameras for {len(idx)} path indexes: give one camera per view")
    return names, cams, idx


def predict_strands(strands, t: int, t_prime: int, cameras, path_indices, visibility=None,
                    params: PredictionParams = PredictionParams(), fix_root=False,
                    head_motion=None, start=None, solver_info: dict | None = None):
    """Multi-view prediction of 3D strands from frame t to t′ (§4.2), all strands at once.

    Parameters
    ----------
    strands : (N, K, 3) float, world metres, the strands ξ_t.
    t, t_prime : int frames (t′ < t reads the paths backwards).
    cameras : ``{view: Camera}`` (or a sequence in the order of ``path_indices``).
    path_indices : ``{view: PathIndex or [PathIndex per slice direction]}`` (as
        :func:`dynhair.evaluate.motion_bench.compute_paths` returns), or a sequence.
    visibility : (V, N, K) bool, which particles each view sees at t (views in the order of
        ``path_indices``; from the strands and the head mesh:
        :func:`dynhair.geometry.visibility.strand_visibility`), or None (no occlusion test:
        every particle in front of a camera and inside its image is visible). Paths are
        collected only along segments whose two ends are visible.
    params : PredictionParams.
    fix_root : False; True (root stays at ξ_t(0)); or (N, 3) root positions at t′ (§5.3's
        E-step: the root of the warped strand is the target frame's root), held exactly.
    head_motion : None, or the head's rigid motion from t to t′, ``(R (3, 3), T (3,))`` with
        a point on the head going from ``x`` to ``R x + T`` (world;
        :meth:`dynhair.capture.Capture.head_motion_between`). Given, the solve starts from
        the strands moved with the head and E_stay holds them there (instead of at ξ_t),
        and particles seen by fewer than ``params.min_views_located`` views move with the
        head.
    start : (N, K, 3) float world metres or None: where the solve starts (a warm start, e.g.
        the EM's current estimate of the strands at t′); None: the strands moved with the
        head if ``head_motion`` is given, else ξ_t (the prior, as before). The energy (and
        so the prior ``E_stay`` pulls towards) does not depend on it.
    solver_info : a dict or None; given, it receives the solver's ``"iterations"`` (N,)
        (linear solves per strand), and the ``"energy"``, ``"step"`` and
        ``"stage"`` histories of :func:`dynhair.predict.solve.solve_strands`.

    Returns
    -------
    strands_t_prime : (N, K, 3) float32 world metres; support : (N,) int64 number of
    supporting paths over all views (0: fewer than ``min_support``; the strand only follows
    its neighbours, or the head, or stays).
    """
    s = _check_strands(strands, 3, "strands")
    rigid = None if head_motion is None else _rigid(head_motion, s)
    offsets, view, target, _, seen = _collect_view_targets(s, t, t_prime, cameras, path_indices,
                                                           visibility, params)
    _, cams, _ = _views(cameras, path_indices)
    tg = PathTargets(offsets, target, target, view)
    offsets, target, support = _min_support(tg, params.min_support)
    keep = np.repeat(support > 0, tg.counts)
    view = view[keep]
    scale = _pixels_per_metre(s, cams, offsets, view)
    fixed, roots = _roots(fix_root, s)
    if start is not None:
        start = _check_strands(start, 3, "start")
        if start.shape != s.shape:
            raise ValueError(f"start must be shaped like the strands {s.shape}, got {start.shape}")
    out, iters, hist = solve_strands(s, offsets, view, target, pack_cameras(cams), scale, roots,
                                     fixed, prior=rigid, start=start, history=True,
                                     **params.solver_kwargs())
    if solver_info is not None:
        solver_info.update(iterations=iters, **hist)
    if params.coherence_sigma > 0:
        weight = np.minimum(support / max(params.coherence_saturation, 1e-9), 1.0)
        out = smooth_strand_motion(s, out, np.repeat(weight[:, None], s.shape[1], 1),
                                   params.coherence_sigma, fixed_root=bool(fixed.all()),
                                   preserve_length=False)
    if params.restore_lengths:
        out = restore_lengths(s, out)
    if rigid is not None and params.min_views_located > 0 and not _head_driven(
            s, out, rigid, seen >= params.min_views_located, params.head_driven):
        unseen = seen < params.min_views_located
        if fixed.all():
            unseen[:, 0] = False                       # a held root stays as given
        out[unseen] = rigid[unseen]
        if params.restore_lengths:
            # again, for the joins between the located and the head-moved parts (restoring
            # only here instead of twice measured the same to ±0.2 points, scratch)
            out = restore_lengths(s, out)
    return out.astype(np.float32), support


def _head_driven(strands, predicted, rigid, located, ratio: float) -> bool:
    """Whether the head drives the hair's motion: the head's rigid motion moves the located
    particles by at least ``ratio`` × what the prediction moves them (medians). 0: never."""
    if ratio <= 0 or not located.any():
        return False
    head = np.median(np.linalg.norm(rigid[located] - strands[located], axis=1))
    hair = np.median(np.linalg.norm(predicted[located] - strands[located], axis=1))
    return bool(head >= ratio * hair)


def _pixels_per_metre(strands, cams, offsets, view) -> np.ndarray:
    """(N,) mean focal / depth of each strand's centroid over its targets' views."""
    N = len(strands)
    centroid = strands.mean(axis=1)
    ppm = np.empty((len(cams), N))
    for v, cam in enumerate(cams):
        z = cam.world_to_camera(centroid)[:, 2]
        ppm[v] = 0.5 * (cam.K[0, 0] + cam.K[1, 1]) / np.maximum(np.abs(z), 1e-6)
    strand = np.repeat(np.arange(N), np.diff(offsets))
    total = np.bincount(strand, weights=ppm[view, strand], minlength=N)
    count = np.bincount(strand, minlength=N)
    return np.where(count > 0, total / np.maximum(count, 1), 1.0)
