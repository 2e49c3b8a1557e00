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
``rotate=False``), re-fitted at every trial point (``kabsch=True``), or an unknown solved
for with X (``kabsch=False``: 3 angles bordering the banded system, a Schur complement);
see :mod:`dynhair.predict.predict` for the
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
def _banded_cholesky(ab, bw, n):
    """Factor SPD banded A = L Lᵀ in place, lower storage ab[d, j] = A[j+d, j] → L.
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
    return True


@numba.njit(cache=True, nogil=True)
def _banded_solve(ab, bw, b, n):
    """b ← A⁻¹ b with ab the factor of :func:`_banded_cholesky`."""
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


@numba.njit(cache=True, nogil=True)
def _small_spd_solve(S, r, x):
    """x ← S⁻¹ x for the small SPD S (r, r), r ≤ 3 (Cholesky in place). False if not SPD."""
    for j in range(r):
        s = S[j, j]
        for k in range(j):
            s -= S[j, k] * S[j, k]
        if not (s > 0.0):
            return False
        S[j, j] = math.sqrt(s)
        for i in range(j + 1, r):
            s = S[i, j]
            for k in range(j):
                s -= S[i, k] * S[j, k]
            S[i, j] = s / S[j, j]
    for i in range(r):
        s = x[i]
        for k in range(i):
            s -= S[i, k] * x[k]
        x[i] = s / S[i, i]
    for i in range(r - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, r):
            s -= S[k, i] * x[k]
        x[i] = s / S[i, i]
    return True


@numba.njit(cache=True, nogil=True, inline="always")
def _rodrigues(ux, uy, uz, w, R0, R):
    """R (3, 3) ← rot(u, w) R0: the rotation by ``w`` radians about the unit axis u
    (Rodrigues) times R0. R may be R0 (each column is read before it is written)."""
    cw, sw = math.cos(w), math.sin(w)
    t = 1.0 - cw
    m00, m01, m02 = cw + ux * ux * t, ux * uy * t - uz * sw, ux * uz * t + uy * sw
    m10, m11, m12 = uy * ux * t + uz * sw, cw + uy * uy * t, uy * uz * t - ux * sw
    m20, m21, m22 = uz * ux * t - uy * sw, uz * uy * t + ux * sw, cw + uz * uz * t
    for c in range(3):
        r0, r1, r2 = R0[0, c], R0[1, c], R0[2, c]
        R[0, c] = m00 * r0 + m01 * r1 + m02 * r2
        R[1, c] = m10 * r0 + m11 * r1 + m12 * r2
        R[2, c] = m20 * r0 + m21 * r1 + m22 * r2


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
        _rodrigues(ox / w, oy / w, oz / w, w, R, R)     # R ← rot(ω) R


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


_CHUNK = 4         # segments per bounding box of the exact closest-point search


@numba.njit(cache=True, nogil=True)
def _chunk_boxes(q, K, boxes):
    """boxes[c] = (x min, x max, y min, y max) of the points of segments
    ``c·_CHUNK … (c+1)·_CHUNK − 1`` of polyline q (K, 2)."""
    for c in range(boxes.shape[0]):
        i0 = c * _CHUNK
        i1 = min(i0 + _CHUNK, K - 1)
        boxes[c, 0] = boxes[c, 1] = q[i0, 0]
        boxes[c, 2] = boxes[c, 3] = q[i0, 1]
        for i in range(i0 + 1, i1 + 1):
            boxes[c, 0] = min(boxes[c, 0], q[i, 0])
            boxes[c, 1] = max(boxes[c, 1], q[i, 0])
            boxes[c, 2] = min(boxes[c, 2], q[i, 1])
            boxes[c, 3] = max(boxes[c, 3], q[i, 1])


@numba.njit(cache=True, nogil=True)
def _closest_exact(q, K, px, py, boxes, guess, out):
    """Closest point of (px, py) on polyline q (K, 2) over every segment, as
    :func:`_closest_on_polyline` with ``near < 0``, but a chunk of ``_CHUNK`` segments is
    scanned only if its bounding box (:func:`_chunk_boxes`) is nearer than the best so far,
    starting with the chunk of segment ``guess`` (≥ 0; e.g. the previous estimate's)."""
    nb = boxes.shape[0]
    first = min(max(guess, 0), K - 2) // _CHUNK
    best = np.inf
    bj = 0
    ba = 0.0
    for t in range(nb):
        c = (first + t) % nb
        if t > 0:
            dx = max(boxes[c, 0] - px, 0.0, px - boxes[c, 1])
            dy = max(boxes[c, 2] - py, 0.0, py - boxes[c, 3])
            if dx * dx + dy * dy >= best:
                continue
        for j in range(c * _CHUNK, min(c * _CHUNK + _CHUNK, K - 1)):
            d2, a = _segment_d2(q, j, px, py)
            if d2 < best or (d2 == best and j < bj):
                best, bj, ba = d2, j, a
    out[0] = bj
    out[1] = ba
    out[2] = math.sqrt(best)


@numba.njit(cache=True, nogil=True)
def _closest_points(X, K, D, m0, m1, view, target, cam, q, uv, jac, cp, seg, par, dist, nrm,
                    boxes, guess):
    """Targets ``m0:m1`` of one strand against its estimate X (K, D): for each, the closest
    point on the projected polyline over every segment (``seg``, ``par``), the unit normal
    of its residual (``nrm``) and its distance (``dist``: to that point; past either end of
    the strand, to the end segment's line, as if extended). ``guess`` (M,): a segment per
    target to start the (exact, bounding-box pruned) search from; ``boxes`` ((K − 2) //
    _CHUNK + 1, 4) work space."""
    cur_view = -1
    for m in range(m0, m1):
        v = view[m]
        if D == 3 and v != cur_view:
            for i in range(K):
                project_packed(X[i], cam, v, uv, jac, False)
                q[i, 0] = uv[0]
                q[i, 1] = uv[1]
            _chunk_boxes(q, K, boxes)
            cur_view = v
        elif D == 2 and cur_view == -1:
            for i in range(K):
                q[i, 0] = X[i, 0]
                q[i, 1] = X[i, 1]
            _chunk_boxes(q, K, boxes)
            cur_view = 0
        k = m - m0
        _closest_exact(q, K, target[m, 0], target[m, 1], boxes, guess[k], cp)
        j = int(cp[0])
        a = cp[1]
        ex = q[j + 1, 0] - q[j, 0]
        ey = q[j + 1, 1] - q[j, 1]
        rx = target[m, 0] - (q[j, 0] + a * ex)
        ry = target[m, 1] - (q[j, 1] + a * ey)
        nn = math.sqrt(rx * rx + ry * ry)
        # past an end of the strand: the end segment's normal, as if extended, so a target
        # beyond the tip (often a crossing hair's) cannot stretch it
        past_end = (j == 0 and a <= 0.0) or (j == K - 2 and a >= 1.0)
        if nn > 1e-6 and not past_end:
            nx, ny = rx / nn, ry / nn
        else:
            el = math.sqrt(ex * ex + ey * ey)
            nx, ny = (-ey / el, ex / el) if el > 1e-12 else (1.0, 0.0)
            nn = abs(nx * rx + ny * ry)
        seg[k] = j
        par[k] = a
        dist[k] = nn
        nrm[k, 0] = nx
        nrm[k, 1] = ny


@numba.njit(cache=True, nogil=True)
def _data_energy(dist, weight, c):
    """``weight Σ ρ(d)``, ρ = the Cauchy ``c² log(1 + d²/c²)`` (``d²`` for c = 0), px²."""
    e = 0.0
    for k in range(len(dist)):
        d = dist[k]
        e += c * c * math.log1p(d * d / (c * c)) if c > 0.0 else d * d
    return weight * e


@numba.njit(cache=True, nogil=True)
def _shape_energy(rest, X, prior, R, D, rotate, edge_length, wl, wd, ws, tmp, rot):
    """E_len, E_Δ and E_stay of X (K, D) with the rotation R, already weighted (px²)."""
    K = X.shape[0]
    e = 0.0
    for i in range(K - 1):
        if edge_length:             # (|X(i+1) - X(i)| - |ξ(i+1) - ξ(i)|)²
            L0 = 0.0
            L1 = 0.0
            for c in range(D):
                L0 += (rest[i + 1, c] - rest[i, c]) ** 2
                L1 += (X[i + 1, c] - X[i, c]) ** 2
            e += wl * (math.sqrt(L1) - math.sqrt(L0)) ** 2
            continue
        for c in range(D):
            tmp[c] = rest[i + 1, c] - rest[i, c]
        _rotate(R, tmp, D, rotate, rot)
        for c in range(D):
            e += wl * (X[i + 1, c] - X[i, c] - rot[c]) ** 2
    for i in range(1, K - 1):
        for c in range(D):
            tmp[c] = 2.0 * rest[i, c] - rest[i - 1, c] - rest[i + 1, c]
        _rotate(R, tmp, D, rotate, rot)
        for c in range(D):
            e += wd * (2.0 * X[i, c] - X[i - 1, c] - X[i + 1, c] - rot[c]) ** 2
    if ws > 0.0:
        for i in range(K):
            for c in range(D):
                e += ws * (X[i, c] - prior[i, c]) ** 2
    return e


@numba.njit(cache=True, nogil=True, inline="always")
def _rotation_jacobian(v, D, J):
    """J (D, r) ← d(R(ω) v)/dω at ω = 0 with a minus sign: ``R(ω) v ≈ v − J ω`` for the
    update ``R ← exp([ω]×) R`` (3D: J = [v]×, the cross-product matrix; 2D, one angle:
    J = (v_y, −v_x))."""
    if D == 2:
        J[0, 0] = v[1]
        J[1, 0] = -v[0]
        return
    J[0, 0], J[0, 1], J[0, 2] = 0.0, -v[2], v[1]
    J[1, 0], J[1, 1], J[1, 2] = v[2], 0.0, -v[0]
    J[2, 0], J[2, 1], J[2, 2] = -v[1], v[0], 0.0


@numba.njit(cache=True, nogil=True, inline="always")
def _add_rotation_coupling(B, C, bo, J, w, v, c, rows, coefs, nr):
    """Normal equations of ``w (Σ_k coefs[k] x[rows[k]] + J[c] ω − v[c])²``: the X–ω block
    ``B``, the ω–ω block ``C`` and the ω right-hand side ``bo``."""
    for k in range(len(rows)):
        for a in range(nr):
            B[rows[k], a] += w * coefs[k] * J[c, a]
    for a in range(nr):
        bo[a] += w * J[c, a] * v[c]
        for a2 in range(nr):
            C[a, a2] += w * J[c, a] * J[c, a2]


@numba.njit(cache=True, nogil=True)
def _assemble(rest, X, prior, R, m0, m1, view, target, cam, seg, par, nrm, dist, weight, c,
              wl, wd, ws, nr, rotate, edge_length, ab, b, B, C, bo, uv, jac, Y, e0, rot, g, G,
              J):
    """The Gauss–Newton normal equations of the energy at (X, R), unknowns (X, ω) with
    ``R ← exp([ω]×) R`` (``nr`` = 0, 1 or 3 rotation unknowns): the banded X–X block
    (lower ``ab``) and ``b``, the X–ω block ``B`` (n, nr), the ω–ω block ``C`` and ``bo``.
    IRLS weights ``weight / (1 + d²/c²)`` on the residuals along ``nrm``; no damping, no
    root constraint."""
    K, D = X.shape
    ab[:] = 0.0
    b[:] = 0.0
    B[:] = 0.0
    C[:] = 0.0
    bo[:] = 0.0
    for m in range(m0, m1):
        k = m - m0
        j = seg[k]
        a = par[k]
        nx = nrm[k, 0]
        ny = nrm[k, 1]
        w = weight
        if c > 0.0:
            r = dist[k] / c
            w = w / (1.0 + r * r)
        if D == 2:
            g[0] = nx
            g[1] = ny
            rho = nx * target[m, 0] + ny * target[m, 1]
        else:
            for cc in range(3):
                Y[cc] = (1.0 - a) * X[j, cc] + a * X[j + 1, cc]
            project_packed(Y, cam, view[m], uv, jac, True)
            rho = nx * (target[m, 0] - uv[0]) + ny * (target[m, 1] - uv[1])
            for cc in range(3):
                g[cc] = nx * jac[0, cc] + ny * jac[1, cc]
                rho += g[cc] * Y[cc]
        # residual G . (X_j, X_j+1) - rho with G = ((1 - a) g, a g): the unknowns of
        # particles j and j + 1 are the 2 D consecutive ones from j D
        for cc in range(D):
            G[cc] = (1.0 - a) * g[cc]
            G[D + cc] = a * g[cc]
        u0 = j * D
        for p_ in range(2 * D):
            wg = w * G[p_]
            b[u0 + p_] += wg * rho
            for q_ in range(p_ + 1):
                ab[p_ - q_, u0 + q_] += wg * G[q_]
    bw = ab.shape[0] - 1
    rows2 = np.empty(2, np.int64)
    coefs2 = np.array([-1.0, 1.0])
    rows3 = np.empty(3, np.int64)
    coefs3 = np.array([-1.0, 2.0, -1.0])
    for i in range(K - 1):
        for cc in range(D):
            e0[cc] = rest[i + 1, cc] - rest[i, cc]
        _rotate(R, e0, D, rotate, rot)
        coupled = nr > 0 and not edge_length
        if edge_length:
            # inextensible: the edge keeps its current direction and its rest length
            L0 = 0.0
            L1 = 0.0
            for cc in range(D):
                L0 += e0[cc] * e0[cc]
                L1 += (X[i + 1, cc] - X[i, cc]) ** 2
            L0, L1 = math.sqrt(L0), math.sqrt(L1)
            if L1 > 1e-12:
                for cc in range(D):
                    rot[cc] = L0 * (X[i + 1, cc] - X[i, cc]) / L1
        if coupled:
            _rotation_jacobian(rot, D, J)
        for cc in range(D):
            u0 = i * D + cc
            u1 = (i + 1) * D + cc
            _band_add(ab, bw, u0, u0, wl)
            _band_add(ab, bw, u1, u1, wl)
            _band_add(ab, bw, u1, u0, -wl)
            b[u0] -= wl * rot[cc]
            b[u1] += wl * rot[cc]
            if coupled:
                rows2[0], rows2[1] = u0, u1
                _add_rotation_coupling(B, C, bo, J, wl, rot, cc, rows2, coefs2, nr)
    for i in range(1, K - 1):
        for cc in range(D):
            Y[cc] = 2.0 * rest[i, cc] - rest[i - 1, cc] - rest[i + 1, cc]
        _rotate(R, Y, D, rotate, rot)
        if nr > 0:
            _rotation_jacobian(rot, D, J)
        for cc in range(D):
            um = (i - 1) * D + cc
            u = i * D + cc
            up = (i + 1) * D + cc
            _band_add(ab, bw, u, u, 4.0 * wd)
            _band_add(ab, bw, um, um, wd)
            _band_add(ab, bw, up, up, wd)
            _band_add(ab, bw, u, um, -2.0 * wd)
            _band_add(ab, bw, up, u, -2.0 * wd)
            _band_add(ab, bw, up, um, wd)
            b[u] += 2.0 * wd * rot[cc]
            b[um] -= wd * rot[cc]
            b[up] -= wd * rot[cc]
            if nr > 0:
                rows3[0], rows3[1], rows3[2] = um, u, up
                _add_rotation_coupling(B, C, bo, J, wd, rot, cc, rows3, coefs3, nr)
    for i in range(K):
        for cc in range(D):
            ab[0, i * D + cc] += ws
            b[i * D + cc] += ws * prior[i, cc]


@numba.njit(cache=True, nogil=True)
def _damped_solve(ab0, b0, B0, C0, bo0, ab, b, B, AB, S, om, X, mu, mu_rot, nr, fixed, root):
    """Minimise the Gauss–Newton model (``ab0``, ``b0``, ``B0``, ``C0``, ``bo0``) plus the
    Levenberg–Marquardt terms ``mu ‖X' − X‖² + mu_rot ‖ω‖²``, particle 0 held at ``root``
    if ``fixed``: b ← X', om[:nr] ← ω (Schur complement on the nr rotation unknowns). False
    if the system is not definite."""
    K, D = X.shape
    n = K * D
    bw = ab0.shape[0] - 1
    ab[:] = ab0
    b[:] = b0
    B[:] = B0
    for i in range(K):
        for c in range(D):
            ab[0, i * D + c] += mu
            b[i * D + c] += mu * X[i, c]
    for a in range(nr):
        om[a] = bo0[a]
        for a2 in range(nr):
            S[a, a2] = C0[a, a2]
        S[a, a] += mu_rot
    if fixed:                      # eliminate particle 0's unknowns
        for c in range(D):
            for d in range(1, bw + 1):
                r = c + d
                if r < n:
                    b[r] -= ab[d, c] * root[c]
                    ab[d, c] = 0.0
            for a in range(nr):
                om[a] -= B[c, a] * root[c]
                B[c, a] = 0.0
        for c in range(D):
            ab[0, c] = 1.0
            b[c] = root[c]
    if not _banded_cholesky(ab, bw, n):
        return False
    _banded_solve(ab, bw, b, n)                       # A⁻¹ b
    if nr == 0:
        return True
    for a in range(nr):
        for k in range(n):
            AB[k, a] = B[k, a]
        _banded_solve(ab, bw, AB[:, a], n)            # A⁻¹ B
    for a in range(nr):
        for k in range(n):
            om[a] -= B[k, a] * b[k]
            for a2 in range(nr):
                S[a, a2] -= B[k, a] * AB[k, a2]
    if not _small_spd_solve(S, nr, om):
        return False
    for k in range(n):
        for a in range(nr):
            b[k] -= AB[k, a] * om[a]
    return True


@numba.njit(cache=True, nogil=True)
def _rotate_by(om, D, R0, R):
    """R ← exp([ω]×) R0 (3D, Rodrigues) or R(ω₀) R0 (2D)."""
    if D == 2:
        cw, sw = math.cos(om[0]), math.sin(om[0])
        for c in range(2):
            r0, r1 = R0[0, c], R0[1, c]
            R[0, c] = cw * r0 - sw * r1
            R[1, c] = sw * r0 + cw * r1
        return
    w = math.sqrt(om[0] * om[0] + om[1] * om[1] + om[2] * om[2])
    if w < 1e-15:
        R[:] = R0
        return
    _rodrigues(om[0] / w, om[1] / w, om[2] / w, w, R0, R)


@numba.njit(cache=True, nogil=True)
def _anneal(robust, factor, dist, work, c):
    """Whether the converged stage's Cauchy scale ``c`` gives way to a smaller one: the
    re-estimated ``max(robust, factor × median distance)`` is below ``ANNEAL × c``."""
    if robust <= 0.0 or c <= robust:
        return False
    return max(robust, factor * _median(dist, work)) < _ANNEAL * c


_ANNEAL = 0.8      # a new robust stage only when the scale falls by 20 % or more
_MU_MAX = 1e10     # × the floor: no step lowers the energy any more (converged to rounding)


@numba.njit(cache=True, parallel=True, nogil=True)
def _solve(rest, start, prior, offsets, view, target, cam, scale, roots, fixed, path_weight,
           alpha_len, alpha_lap, alpha_stay, damping, robust, robust_factor, rotate, edge_length,
           kabsch, max_iter, tol, ftol, out, iters, energy, step, stages):
    N, K, D = rest.shape
    n = K * D
    bw = 3 * D - 1
    for s_i in numba.prange(N):
        m0, m1 = offsets[s_i], offsets[s_i + 1]
        X = out[s_i]
        for i in range(K):
            for c in range(D):
                X[i, c] = start[s_i, i, c]
        if fixed[s_i]:                 # a held root is held even when nothing else moves
            for c in range(D):
                X[0, c] = roots[s_i, c]
        iters[s_i] = 0
        if m1 == m0:
            continue
        M = m1 - m0
        sc2 = scale[s_i] * scale[s_i]
        wl, wd, ws = alpha_len * sc2, alpha_lap * sc2, alpha_stay * sc2
        ab0 = np.empty((bw + 1, n))
        ab = np.empty((bw + 1, n))
        b0 = np.empty(n)
        b = np.empty(n)
        q = np.empty((K, 2))
        uv = np.empty(2)
        jac = np.zeros((2, 3))
        cp = np.empty(3)
        Y = np.empty(3)
        e0 = np.empty(D)
        rot = np.empty(D)
        g = np.empty(D)
        G = np.empty(2 * D)
        R = np.eye(D)
        Rt = np.eye(D)
        Xt = np.empty((K, D))
        nr = (3 if D == 3 else 1) if rotate and not kabsch else 0
        B0 = np.empty((n, 3))
        B = np.empty((n, 3))
        AB = np.empty((n, 3))
        C0 = np.empty((3, 3))
        S = np.empty((3, 3))
        J = np.empty((D, 3))
        bo0 = np.empty(3)
        om = np.zeros(3)
        # ω's damping in the units of X's: a rotation by ω moves the particles by ~ |ω| ×
        # their distance to the centroid
        inertia = 0.0
        for c in range(D):
            mean = 0.0
            for i in range(K):
                mean += rest[s_i, i, c] / K
            for i in range(K):
                inertia += (rest[s_i, i, c] - mean) ** 2
        inertia = max(inertia, 1e-12)
        seg = np.empty(M, np.int64)
        par = np.empty(M)
        dist = np.empty(M)
        nrm = np.empty((M, 2))
        seg_t = np.empty(M, np.int64)
        par_t = np.empty(M)
        dist_t = np.empty(M)
        nrm_t = np.empty((M, 2))
        boxes = np.empty(((K - 2) // _CHUNK + 1, 4))
        seg[:] = 0
        _closest_points(X, K, D, m0, m1, view, target, cam, q, uv, jac, cp, seg, par, dist, nrm,
                        boxes, seg)
        # the robust scale, fixed for the call: the energy is one function of X
        c = 0.0
        if robust > 0.0:
            c = max(robust, robust_factor * _median(dist, dist_t))
        if rotate:
            _best_rotation(rest[s_i], X, D, R)
        E = (_data_energy(dist, path_weight[s_i], c)
             + _shape_energy(rest[s_i], X, prior[s_i], R, D, rotate, edge_length, wl, wd, ws,
                             e0, rot))
        energy[s_i, 0] = E
        stage = 0
        stages[s_i, 0] = 0
        mu = damping
        it = 0
        accepted = 0
        while it < max_iter:
            _assemble(rest[s_i], X, prior[s_i], R, m0, m1, view, target, cam, seg, par, nrm,
                      dist, path_weight[s_i], c, wl, wd, ws, nr, rotate, edge_length, ab0, b0, B0, C0,
                      bo0, uv, jac, Y, e0, rot, g, G, J)
            Et = np.inf
            while it < max_iter and mu <= damping * _MU_MAX:
                it += 1
                if _damped_solve(ab0, b0, B0, C0, bo0, ab, b, B, AB, S, om, X, mu * sc2,
                                 mu * sc2 * inertia, nr, fixed[s_i], roots[s_i]):
                    for i in range(K):
                        for cc in range(D):
                            Xt[i, cc] = b[i * D + cc]
                    if nr > 0:
                        _rotate_by(om, D, R, Rt)
                    elif rotate:       # R of the trial point: Kabsch, warm-started from R
                        Rt[:] = R
                        _best_rotation(rest[s_i], Xt, D, Rt)
                    _closest_points(Xt, K, D, m0, m1, view, target, cam, q, uv, jac, cp, seg_t,
                                    par_t, dist_t, nrm_t, boxes, seg)
                    Et = (_data_energy(dist_t, path_weight[s_i], c)
                          + _shape_energy(rest[s_i], Xt, prior[s_i], Rt, D, rotate, edge_length,
                                          wl, wd, ws, e0, rot))
                    if Et < E:
                        break
                mu *= 10.0             # rejected: more damping, from the same point
            if not Et < E:
                break                  # no step lowers the energy: converged (or out of steps)
            move = 0.0
            for i in range(K):
                d2 = 0.0
                for cc in range(D):
                    d2 += (Xt[i, cc] - X[i, cc]) ** 2
                    X[i, cc] = Xt[i, cc]
                move = max(move, d2)
            move = math.sqrt(move) * scale[s_i]
            R[:] = Rt
            seg, seg_t = seg_t, seg
            par, par_t = par_t, par
            dist, dist_t = dist_t, dist
            nrm, nrm_t = nrm_t, nrm
            decrease = E - Et
            E = Et
            if accepted + 1 < energy.shape[1]:
                energy[s_i, accepted + 1] = E
                step[s_i, accepted] = move
                stages[s_i, accepted + 1] = stage
                accepted += 1
            mu = max(damping, 0.1 * mu)
            if move < tol or decrease <= ftol * E:
                if not _anneal(robust, robust_factor, dist, dist_t, c):
                    break
                # graduated non-convexity: a smaller Cauchy scale, a new (fixed) energy
                c = max(robust, robust_factor * _median(dist, dist_t))
                stage += 1
                E = (_data_energy(dist, path_weight[s_i], c)
                     + _shape_energy(rest[s_i], X, prior[s_i], R, D, rotate, edge_length,
                                     wl, wd, ws, e0, rot))
                mu = damping
                if accepted + 1 < energy.shape[1]:
                    energy[s_i, accepted + 1] = E
                    step[s_i, accepted] = 0.0
                    stages[s_i, accepted + 1] = stage
                    accepted += 1
        iters[s_i] = it


def solve_strands(rest, offsets, view, target, cameras=None, scale=None, roots=None, fixed=None,
                  alpha_path=300.0, alpha_len=1.0, alpha_lap=1.0, damping=1e-3, robust=0.0,
                  robust_factor=2.0, rotate=True, max_iter=30, tol=1e-3, density_cap=0.0,
                  alpha_stay=0.0, edge_length=False, prior=None, start=None, ftol=0.0,
                  history=False, kabsch=False):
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
    damping : the Levenberg–Marquardt μ the solve starts with and its floor (× s²); ×10
        after a rejected step, ÷10 after an accepted one.
    robust : floor of the Cauchy scale c, pixels (0: plain least squares).
    robust_factor : c = max(robust, robust_factor × median target distance at ``start``)
        per strand, then fixed for the call.
    rotate : rotate the rest edges / Laplacians by a rotation R of the rest shape.
    kabsch : with ``rotate``: R is the Kabsch fit of the rest shape to X, re-fitted at every
        trial point (the energy is a function of X alone; the Gauss–Newton model holds R
        fixed, so it converges linearly). False: R is an unknown of the solve (3 angles, a
        Schur complement), the rotation minimising the shape terms.
    edge_length : the length term is ``(|X(i+1) − X(i)| − |ξ(i+1) − ξ(i)|)²`` (each edge's
        rest length along its current direction) rather than to the rotated rest edge.
    max_iter : int, linear solves at most (accepted and rejected steps).
    tol : float, pixels: stop when an accepted step moves no particle more than this.
    ftol : float: stop when an accepted step lowers the energy by at most ``ftol × E``.
    density_cap : > 0: each target of a strand with M targets weighs
        ``alpha_path · min(1, density_cap · K / M)`` (dense paths count as at most
        ``density_cap`` per particle); 0: ``alpha_path`` each (the paper).
    prior : (N, K, D) float or None, the target of the ``alpha_stay`` prior (e.g. the
        strands moved with the head); None = ``rest``.
    start : (N, K, D) float or None, where the iterations start (a warm start, e.g. the
        previous EM iteration's estimate of the strands at t′); None = ``prior``.
    history : also return ``{"energy": (N, H), "step": (N, H - 1), "stage": (N, H)}``,
        H = 2 max_iter + 1: the energy at the start and after each accepted step (px², NaN
        after the last), each accepted step's largest particle move (px; 0 where only the
        robust stage changed) and the robust stage of each energy (the energy is one
        function within a stage; -1 after the last).

    Returns
    -------
    strands : (N, K, D) float64; iterations : (N,) int64 linear solves used (0 for strands
    without targets); and the history if asked for.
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
    if not damping > 0:
        raise ValueError(f"damping must be > 0 (the Levenberg–Marquardt floor), got {damping}")
    cam = np.zeros((1, 22)) if cameras is None else np.ascontiguousarray(cameras, np.float64)
    scale = np.ones(N) if scale is None else np.ascontiguousarray(scale, np.float64)
    fixed = np.zeros(N, np.bool_) if fixed is None else np.ascontiguousarray(fixed, np.bool_)
    roots = rest[:, 0].copy() if roots is None else np.ascontiguousarray(roots, np.float64)
    prior = rest if prior is None else np.ascontiguousarray(prior, np.float64)
    start = prior if start is None else np.ascontiguousarray(start, np.float64)
    for name, a in (("prior", prior), ("start", start)):
        if a.shape != rest.shape:
            raise ValueError(f"{name} must be shaped like the strands {rest.shape}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} contains NaN or inf")
    out = np.empty_like(rest)
    iters = np.zeros(N, np.int64)
    # each accepted step, and each change of robust stage, takes one entry
    length = 2 * max(int(max_iter), 0) + 1
    energy = np.full((N, length), np.nan)
    stages = np.full((N, length), -1, np.int64)
    step = np.full((N, length - 1), np.nan)
    counts = np.diff(offsets)
    path_weight = np.full(N, float(alpha_path))
    if density_cap > 0:
        path_weight *= np.minimum(1.0, density_cap * K / np.maximum(counts, 1))
    _solve(rest, start, prior, offsets, view, target, cam, scale, roots, fixed, path_weight,
           float(alpha_len), float(alpha_lap), float(alpha_stay), float(damping), float(robust),
           float(robust_factor), bool(rotate), bool(edge_length), bool(kabsch),
           int(max_iter), float(tol), float(ftol), out, iters, energy, step, stages)
    if history:
        return out, iters, {"energy": energy, "step": step, "stage": stages}
    return out, iters
