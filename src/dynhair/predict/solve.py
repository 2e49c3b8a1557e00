"""The §4.2 solver: ICP over closest points + (Gauss–Newton) banded least squares, per strand.

One numba kernel, :func:`solve_strands`, runs the whole iteration of every strand of a
batch in parallel (``prange`` over strands, no Python loop per strand). Each strand has K
particles in D = 2 (a projected strand, pixels) or D = 3 (a 3D strand, metres) dimensions
and a list of *targets*: 2D points ``φ_{t,t'}(x_φ, y_φ, t')`` in some view. One iteration:

1. project the current estimate into each view that has targets (D = 3; identity for D = 2);
2. for each target, the closest point on that projected polyline: segment ``j`` and
   parameter ``a`` (``ξ(s_φ) = (1 - a) ξ(j) + a ξ(j + 1)``, eq. 3's piecewise-linear form);
3. linearise the projection of that point (D = 3: Gauss–Newton, Jacobian of the pinhole
   with OpenCV's k1, k2, p1, p2, k3 distortion: the one camera model,
   :func:`dynhair.geometry.projection.project_packed`), assemble the normal equations of eq. 4 in
   banded form (unknowns ordered particle-major, half-bandwidth ``3 D - 1``), and solve them
   with a banded Cholesky factorisation;
4. stop when no particle moves more than ``tol`` pixels (D = 3: metres × the strand's
   pixels-per-metre ``scale``), or after ``max_iter`` iterations.

The energy (see :mod:`dynhair.predict.predict` for why it departs from the paper's literal
E_len) is, with ``ξ`` the strand at t, ``X`` the unknown strand at t′, ``s`` the scale::

    α_Φ Σ_φ w_φ (n_φ · (π_v(X(s_φ)) − p_φ))²
      + s² α_len Σ_i ‖(X(i+1) − X(i)) − R (ξ(i+1) − ξ(i))‖²
      + s² α_Δ  Σ_{0<i<K-1} ‖(2X(i) − X(i−1) − X(i+1)) − R (2ξ(i) − ξ(i−1) − ξ(i+1))‖²
      + s² α_stay ‖X − P‖²               (P = ``prior``, default ξ: no motion)
      + s² μ ‖X − X_current‖²            (Levenberg–Marquardt damping; 0 at convergence)

``R`` is the rotation best aligning ξ to the current estimate (Kabsch; identity with
``rotate=False``), re-estimated every iteration; see :mod:`dynhair.predict.predict` for the
weights ``w_φ``, the residual along the normal and the no-motion prior.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from dynhair.geometry.projection import pack_cameras, project_packed

__all__ = ["pack_cameras", "solve_strands"]


@numba.njit(cache=True, nogil=True, inline="always")
def _band_add(ab, bw, r, c, val):
    if r < c:
        r, c = c, r
    ab[r - c, c] += val


@numba.njit(cache=True, nogil=True, inline="always")
def _rotate(R, v, D, rotate, out):
    """``out[:D] = R v`` (the rest shape's edge or Laplacian rotated), or ``v`` if not ``rotate``."""
    for c in range(D):
        out[c] = v[c]
        if rotate:
            out[c] = 0.0
            for c2 in range(D):
                out[c] += R[c, c2] * v[c2]


@numba.njit(cache=True, nogil=True)
def _banded_cholesky_solve(ab, bw, b, n):
    """Solve A x = b in place (b ← x) for SPD banded A in lower storage ab[d, j] = A[j+d, j].
    Returns False if A is not positive definite."""
    for j in range(n):
        s = ab[0, j]
        for k in range(max(0, j - bw), j):
            l = ab[j - k, k]
            s -= l * l
        if not (s > 0.0):
            return False
        d = math.sqrt(s)
        ab[0, j] = d
        for i in range(j + 1, min(n, j + bw + 1)):
            s = ab[i - j, j]
            for k in range(max(0, i - bw), j):
                s -= ab[i - k, k] * ab[j - k, k]
            ab[i - j, j] = s / d
    for i in range(n):                       # L y = b
        s = b[i]
        for k in range(max(0, i - bw), i):
            s -= ab[i - k, k] * b[k]
        b[i] = s / ab[0, i]
    for i in range(n - 1, -1, -1):           # L^T x = y
        s = b[i]
        for k in range(i + 1, min(n, i + bw + 1)):
            s -= ab[k - i, i] * b[k]
        b[i] = s / ab[0, i]
    return True


@numba.njit(cache=True, nogil=True)
def _best_rotation(rest, X, D, R):
    """R (D, D) ← the rotation best aligning the centred rest shape to the centred X.

    2D: closed form. 3D: the rotation maximising ``tr(Rᵀ A)``, ``A = Σ (X − x̄)(ξ − ξ̄)ᵀ``
    (Kabsch's), by Müller et al.'s iteration (2016, "A robust method to extract the
    rotational part of deformations") warm-started from the R given — the previous ICP
    iteration's — instead of an SVD: a few rotation updates, no LAPACK call."""
    K = X.shape[0]
    cr = np.zeros(D)
    cx = np.zeros(D)
    for i in range(K):
        for c in range(D):
            cr[c] += rest[i, c] / K
            cx[c] += X[i, c] / K
    H = np.zeros((D, D))
    for i in range(K):
        for a in range(D):
            for c in range(D):
                H[a, c] += (rest[i, a] - cr[a]) * (X[i, c] - cx[c])
    if D == 2:
        th = math.atan2(H[0, 1] - H[1, 0], H[0, 0] + H[1, 1])
        R[0, 0] = math.cos(th)
        R[0, 1] = -math.sin(th)
        R[1, 0] = math.sin(th)
        R[1, 1] = math.cos(th)
        return
    scale = 0.0
    for a in range(3):
        for c in range(3):
            scale += H[a, c] * H[a, c]
    if not scale > 0.0:
        return
    scale = 1.0 / math.sqrt(scale)
    for _ in range(8):
        # ω = Σ_c r_c × a_c / |Σ_c r_c · a_c|, column c of A = Hᵀ is row c of H
        ox = 0.0
        oy = 0.0
        oz = 0.0
        dot = 0.0
        for c in range(3):
            rx, ry, rz = R[0, c], R[1, c], R[2, c]
            ax, ay, az = H[c, 0] * scale, H[c, 1] * scale, H[c, 2] * scale
            ox += ry * az - rz * ay
            oy += rz * ax - rx * az
            oz += rx * ay - ry * ax
            dot += rx * ax + ry * ay + rz * az
        inv = 1.0 / (abs(dot) + 1e-9)
        ox, oy, oz = ox * inv, oy * inv, oz * inv
        w = math.sqrt(ox * ox + oy * oy + oz * oz)
        if w < 1e-6:
            break
        # R ← rot(ω) R (Rodrigues)
        ux, uy, uz = ox / w, oy / w, oz / w
        cw, sw = math.cos(w), math.sin(w)
        t = 1.0 - cw
        m00, m01, m02 = cw + ux * ux * t, ux * uy * t - uz * sw, ux * uz * t + uy * sw
        m10, m11, m12 = uy * ux * t + uz * sw, cw + uy * uy * t, uy * uz * t - ux * sw
        m20, m21, m22 = uz * ux * t - uy * sw, uz * uy * t + ux * sw, cw + uz * uz * t
        for c in range(3):
            r0, r1, r2 = R[0, c], R[1, c], R[2, c]
            R[0, c] = m00 * r0 + m01 * r1 + m02 * r2
            R[1, c] = m10 * r0 + m11 * r1 + m12 * r2
            R[2, c] = m20 * r0 + m21 * r1 + m22 * r2


@numba.njit(cache=True, nogil=True, inline="always")
def _segment_d2(q, j, px, py):
    """(squared distance, parameter a) of (px, py) to segment j of polyline q."""
    ex = q[j + 1, 0] - q[j, 0]
    ey = q[j + 1, 1] - q[j, 1]
    L2 = ex * ex + ey * ey
    a = 0.0
    if L2 > 1e-20:
        a = ((px - q[j, 0]) * ex + (py - q[j, 1]) * ey) / L2
        a = min(max(a, 0.0), 1.0)
    dx = q[j, 0] + a * ex - px
    dy = q[j, 1] + a * ey - py
    return dx * dx + dy * dy, a


@numba.njit(cache=True, nogil=True)
def _closest_on_polyline(q, K, px, py, out, near):
    """Closest point of (px, py) on polyline q (K, 2): out = [segment, a, distance].

    ``near`` < 0: over every segment. Otherwise a local search from segment ``near`` (the
    previous ICP iteration's): segments ``near ± 2``, then on along the polyline while the
    distance keeps falling — the estimate moves little between iterations."""
    best = np.inf
    bj = 0
    ba = 0.0
    lo, hi = 0, K - 2
    if near >= 0:
        lo, hi = max(near - 2, 0), min(near + 2, K - 2)
    for j in range(lo, hi + 1):
        d2, a = _segment_d2(q, j, px, py)
        if d2 < best:
            best, bj, ba = d2, j, a
    if near >= 0:
        j = lo - 1
        while j >= 0 and bj == j + 1:
            d2, a = _segment_d2(q, j, px, py)
            if d2 < best:
                best, bj, ba = d2, j, a
            j -= 1
        j = hi + 1
        while j <= K - 2 and bj == j - 1:
            d2, a = _segment_d2(q, j, px, py)
            if d2 < best:
                best, bj, ba = d2, j, a
            j += 1
    out[0] = bj
    out[1] = ba
    out[2] = math.sqrt(best)


@numba.njit(cache=True, nogil=True)
def _select(a, k):
    """The k-th smallest of a (n,), reordering ``a`` in place (Hoare's selection)."""
    lo, hi = 0, len(a) - 1
    while lo < hi:
        pivot = a[(lo + hi) >> 1]
        i, j = lo, hi
        while i <= j:
            while a[i] < pivot:
                i += 1
            while a[j] > pivot:
                j -= 1
            if i <= j:
                a[i], a[j] = a[j], a[i]
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            break
    return a[k]


@numba.njit(cache=True, nogil=True)
def _median(x, work):
    """np.median of x (n ≥ 1,) without sorting a copy: two selections in ``work`` (n,)."""
    n = len(x)
    for i in range(n):
        work[i] = x[i]
    hi = _select(work, n // 2)
    if n % 2:
        return hi
    lo = work[0]
    for i in range(1, n // 2):
        lo = max(lo, work[i])
    return 0.5 * (lo + hi)


@numba.njit(cache=True, parallel=True, nogil=True)
def _solve(rest, prior, offsets, view, target, cam, scale, roots, fixed, path_weight, alpha_len,
           alpha_lap, alpha_stay, damping, robust, robust_factor, rotate, edge_length, max_iter,
           tol, out, iters):
    N, K, D = rest.shape
    n = K * D
    bw = 3 * D - 1
    for s_i in numba.prange(N):
        m0, m1 = offsets[s_i], offsets[s_i + 1]
        X = out[s_i]
        for i in range(K):
            for c in range(D):
                X[i, c] = prior[s_i, i, c]
        if m1 == m0:
            if fixed[s_i]:            # a held root is held even when nothing else moves
                for c in range(D):
                    X[0, c] = roots[s_i, c]
            iters[s_i] = 0
            continue
        sc2 = scale[s_i] * scale[s_i]
        ab = np.zeros((bw + 1, n))
        b = np.zeros(n)
        q = np.empty((K, 2))
        uv = np.empty(2)
        jac = np.zeros((2, 3))
        cp = np.empty(3)
        Y = np.empty(3)
        e0 = np.empty(D)
        rot = np.empty(D)
        g = np.empty(D)
        G = np.empty(2 * D)
        Rb = np.eye(D)
        seg = np.empty(m1 - m0, np.int64)
        par = np.empty(m1 - m0)
        dist = np.empty(m1 - m0)
        work = np.empty(m1 - m0)
        nrm = np.empty((m1 - m0, 2))
        it = 0
        while it < max_iter:
            it += 1
            ab[:] = 0.0
            b[:] = 0.0
            # -- data term, pass 1: closest points and normals on the current estimate
            cur_view = -1
            for m in range(m0, m1):
                v = view[m]
                if D == 3 and v != cur_view:
                    for i in range(K):
                        project_packed(X[i], cam, v, uv, jac, False)
                        q[i, 0] = uv[0]
                        q[i, 1] = uv[1]
                    cur_view = v
                elif D == 2 and cur_view == -1:
                    for i in range(K):
                        q[i, 0] = X[i, 0]
                        q[i, 1] = X[i, 1]
                    cur_view = 0
                k = m - m0
                _closest_on_polyline(q, K, target[m, 0], target[m, 1], cp,
                                     seg[k] if it > 1 else -1)
                j = int(cp[0])
                a = cp[1]
                # Gauss-Newton of the point-to-curve distance: the residual along the unit
                # normal n = (p - c) / |p - c| (the segment's normal when p is on the curve)
                ex = q[j + 1, 0] - q[j, 0]
                ey = q[j + 1, 1] - q[j, 1]
                nx = target[m, 0] - (q[j, 0] + a * ex)
                ny = target[m, 1] - (q[j, 1] + a * ey)
                nn = math.sqrt(nx * nx + ny * ny)
                if (j == 0 and a <= 0.0) or (j == K - 2 and a >= 1.0):
                    # past an end of the strand: the end segment's normal, as if extended, so
                    # a target beyond the tip (often a crossing hair's) cannot stretch it
                    nn = 0.0
                if nn > 1e-6:
                    nx /= nn
                    ny /= nn
                else:
                    el = math.sqrt(ex * ex + ey * ey)
                    nx, ny = (-ey / el, ex / el) if el > 1e-12 else (1.0, 0.0)
                seg[k] = j
                par[k] = a
                dist[k] = cp[2]
                nrm[k, 0] = nx
                nrm[k, 1] = ny
            # robust scale: max(floor, factor x the median distance), re-estimated each
            # iteration (annealed: large while the whole strand is far from its targets)
            cscale = 0.0
            if robust > 0.0:
                cscale = max(robust, robust_factor * _median(dist, work))
            # -- data term, pass 2: assemble
            for m in range(m0, m1):
                k = m - m0
                v = view[m]
                j = seg[k]
                a = par[k]
                nx = nrm[k, 0]
                ny = nrm[k, 1]
                w = path_weight[s_i]
                if cscale > 0.0:
                    r = dist[k] / cscale
                    w = w / (1.0 + r * r)
                beta0 = 1.0 - a
                beta1 = a
                if D == 2:
                    g[0] = nx
                    g[1] = ny
                    rho = nx * target[m, 0] + ny * target[m, 1]
                else:
                    for c in range(3):
                        Y[c] = beta0 * X[j, c] + beta1 * X[j + 1, c]
                    project_packed(Y, cam, v, uv, jac, True)
                    rho = nx * (target[m, 0] - uv[0]) + ny * (target[m, 1] - uv[1])
                    for c in range(3):
                        g[c] = nx * jac[0, c] + ny * jac[1, c]
                        rho += g[c] * Y[c]
                # residual  G . (X_j, X_j+1) - rho with G = ((1 - a) g, a g): the unknowns
                # of particles j and j + 1 are the 2D consecutive ones from j D
                for c in range(D):
                    G[c] = beta0 * g[c]
                    G[D + c] = beta1 * g[c]
                u0 = j * D
                for p_ in range(2 * D):
                    wg = w * G[p_]
                    b[u0 + p_] += wg * rho
                    for q_ in range(p_ + 1):
                        ab[p_ - q_, u0 + q_] += wg * G[q_]
            # -- length (edge vectors) term, rest shape rotated by the best rigid rotation
            if rotate:
                _best_rotation(rest[s_i], X, D, Rb)
            wl = alpha_len * sc2
            for i in range(K - 1):
                for c in range(D):
                    e0[c] = rest[s_i, i + 1, c] - rest[s_i, i, c]
                if edge_length:
                    # inextensible: the edge keeps its current direction and its rest length
                    L0 = 0.0
                    L1 = 0.0
                    for c in range(D):
                        L0 += e0[c] * e0[c]
                        L1 += (X[i + 1, c] - X[i, c]) ** 2
                    L0, L1 = math.sqrt(L0), math.sqrt(L1)
                    if L1 > 1e-12:
                        for c in range(D):
                            rot[c] = L0 * (X[i + 1, c] - X[i, c]) / L1
                    else:
                        _rotate(Rb, e0, D, rotate, rot)
                else:
                    _rotate(Rb, e0, D, rotate, rot)
                for c in range(D):
                    u0 = i * D + c
                    u1 = (i + 1) * D + c
                    _band_add(ab, bw, u0, u0, wl)
                    _band_add(ab, bw, u1, u1, wl)
                    _band_add(ab, bw, u1, u0, -wl)
                    b[u0] -= wl * rot[c]
                    b[u1] += wl * rot[c]
            # -- Laplacian coordinates term
            wd = alpha_lap * sc2
            for i in range(1, K - 1):
                for c in range(D):
                    Y[c] = 2.0 * rest[s_i, i, c] - rest[s_i, i - 1, c] - rest[s_i, i + 1, c]
                _rotate(Rb, Y, D, rotate, rot)
                for c in range(D):
                    um = (i - 1) * D + c
                    u = i * D + c
                    up = (i + 1) * D + c
                    _band_add(ab, bw, u, u, 4.0 * wd)
                    _band_add(ab, bw, um, um, wd)
                    _band_add(ab, bw, up, up, wd)
                    _band_add(ab, bw, u, um, -2.0 * wd)
                    _band_add(ab, bw, up, u, -2.0 * wd)
                    _band_add(ab, bw, up, um, wd)
                    b[u] += 2.0 * wd * rot[c]
                    b[um] -= wd * rot[c]
                    b[up] -= wd * rot[c]
            # -- damping towards the current estimate (fixes null spaces, e.g. depth in one view)
            wm = damping * sc2
            ws = alpha_stay * sc2
            for i in range(K):
                for c in range(D):
                    ab[0, i * D + c] += wm + ws
                    b[i * D + c] += wm * X[i, c] + ws * prior[s_i, i, c]
            # -- hard root constraint: eliminate particle 0's unknowns
            if fixed[s_i]:
                for c in range(D):
                    root_c = roots[s_i, c]
                    for d in range(1, bw + 1):
                        r = c + d
                        if r < n:
                            b[r] -= ab[d, c] * root_c
                            ab[d, c] = 0.0
                for c in range(D):
                    ab[0, c] = 1.0
                    b[c] = roots[s_i, c]
            if not _banded_cholesky_solve(ab, bw, b, n):
                break
            move = 0.0
            for i in range(K):
                d2 = 0.0
                for c in range(D):
                    dv = b[i * D + c] - X[i, c]
                    d2 += dv * dv
                    X[i, c] = b[i * D + c]
                move = max(move, d2)
            if math.sqrt(move) * scale[s_i] < tol:
                break
        iters[s_i] = it


def solve_strands(rest, offsets, view, target, cameras=None, scale=None, roots=None, fixed=None,
                  alpha_path=300.0, alpha_len=1.0, alpha_lap=1.0, damping=1e-3, robust=0.0,
                  robust_factor=2.0, rotate=True, max_iter=30, tol=1e-3, density_cap=0.0,
                  alpha_stay=0.0, edge_length=False, prior=None):
    """Minimise eq. 4 for a batch of strands (see the module docstring).

    Parameters
    ----------
    rest : (N, K, D) float, the strands at t (D = 2: pixels; D = 3: metres); the shape
        terms' reference.
    offsets : (N + 1,) int64, targets of strand ``i`` are ``offsets[i]:offsets[i + 1]``,
        grouped by view.
    view : (M,) int64, view of each target (index into ``cameras``; ignored for D = 2).
    target : (M, 2) float, target image points ``φ(x_φ, y_φ, t')``, pixels.
    cameras : (V, 22) float64 packed cameras (:func:`pack_cameras`), D = 3 only.
    scale : (N,) float, pixels per unit of ``rest`` (1 for D = 2): weights the shape terms
        and the convergence test in pixels.
    roots : (N, D) float, root positions at t′ where ``fixed``; fixed : (N,) bool.
    alpha_path, alpha_len, alpha_lap : eq. 4's weights α_Φ, α_len, α_Δ.
    alpha_stay : weight of ``s² ‖X − P‖²``, a prior where the paths say nothing: P =
        ``prior`` (default ``rest``: no motion).
    damping : μ of the Levenberg–Marquardt term.
    robust : floor of the Cauchy scale c, pixels (0: plain least squares).
    robust_factor : c = max(robust, robust_factor × median target distance) per strand and
        iteration.
    rotate : rotate the rest edges / Laplacians by the best rigid rotation each iteration.
    edge_length : the length term's target for each edge is its rest length along its
        current direction (re-estimated each iteration) rather than the rotated rest edge.
    max_iter : int; tol : float, pixels.
    density_cap : > 0: each target of a strand with M targets weighs
        ``alpha_path · min(1, density_cap · K / M)`` (dense paths count as at most
        ``density_cap`` per particle); 0: ``alpha_path`` each (the paper).
    prior : (N, K, D) float or None, the start of the iterations and the target of the
        ``alpha_stay`` prior (e.g. the strands moved with the head); None = ``rest``.

    Returns
    -------
    strands : (N, K, D) float64; iterations : (N,) int64 (0 for strands without targets).
    """
    rest = np.ascontiguousarray(rest, np.float64)
    N, K, D = rest.shape
    if D not in (2, 3) or K < 2:
        raise ValueError(f"strands must be (N, K >= 2, 2 or 3), got {rest.shape}")
    offsets = np.ascontiguousarray(offsets, np.int64)
    target = np.ascontiguousarray(target, np.float64).reshape(-1, 2)
    view = np.ascontiguousarray(view, np.int64).reshape(-1)
    if len(offsets) != N + 1 or offsets[-1] != len(target) or len(view) != len(target):
        raise ValueError("targets: offsets must be (N + 1,) ending at len(target) == len(view)")
    if D == 3 and cameras is None:
        raise ValueError("3D strands need cameras")
    cam = np.zeros((1, 22)) if cameras is None else np.ascontiguousarray(cameras, np.float64)
    scale = np.ones(N) if scale is None else np.ascontiguousarray(scale, np.float64)
    fixed = np.zeros(N, np.bool_) if fixed is None else np.ascontiguousarray(fixed, np.bool_)
    roots = rest[:, 0].copy() if roots is None else np.ascontiguousarray(roots, np.float64)
    prior = rest if prior is None else np.ascontiguousarray(prior, np.float64)
    if prior.shape != rest.shape:
        raise ValueError(f"prior must be shaped like the strands {rest.shape}, got {prior.shape}")
    out = np.empty_like(rest)
    iters = np.zeros(N, np.int64)
    counts = np.diff(offsets)
    path_weight = np.full(N, float(alpha_path))
    if density_cap > 0:
        path_weight *= np.minimum(1.0, density_cap * K / np.maximum(counts, 1))
    _solve(rest, prior, offsets, view, target, cam, scale, roots, fixed, path_weight,
           float(alpha_len), float(alpha_lap), float(alpha_stay), float(damping), float(robust),
           float(robust_factor), bool(rotate), bool(edge_length),
           int(max_iter), float(tol), out, iters)
    return out, iters
