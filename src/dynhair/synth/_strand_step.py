"""The numba kernel of :func:`dynhair.synth.dynamics.simulate_hair` (private).

One call advances every strand through a range of time steps; strands are independent
(no hair–hair contact), so the loop over them runs in parallel and the result does not
depend on the number of threads. The physics is described in
:mod:`dynhair.synth.dynamics`; everything here is scalar arithmetic on plain arrays
(no allocation in the inner loops).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .sdf import sample_sdf
from .wind import wind_at


@numba.njit(cache=True, fastmath=True, inline="always")
def _mv(M, x, y, z):
    """M @ (x, y, z) for a (3, 3) array, as a tuple (no allocation)."""
    return (M[0, 0] * x + M[0, 1] * y + M[0, 2] * z,
            M[1, 0] * x + M[1, 1] * y + M[1, 2] * z,
            M[2, 0] * x + M[2, 1] * y + M[2, 2] * z)


@numba.njit(cache=True, fastmath=True, inline="always")
def _mtv(M, x, y, z):
    """M.T @ (x, y, z), as a tuple."""
    return (M[0, 0] * x + M[1, 0] * y + M[2, 0] * z,
            M[0, 1] * x + M[1, 1] * y + M[2, 1] * z,
            M[0, 2] * x + M[1, 2] * y + M[2, 2] * z)


@numba.njit(cache=True, parallel=True, fastmath=True)
def advance_strands(x, v, w, rest, span, rest_len, clear, compliance, glob2, drag,
                    step_R, step_t, step_dt, step_time, step_gain, step_damp, s0, s1,
                    out_step, j0, buf, wind_mean, wind_modes, has_wind, wind_stride,
                    gravity, smoothing, ftl_damping, friction, iterations, sdf_values,
                    sdf_origin, sdf_spacing):
    """Advance every strand from step s0 to s1, writing due outputs into ``buf``.

    State ``x, v, w`` (positions, velocities, last wind sample; (N, K, 3) float64) is
    updated in place. Per strand: ``rest`` (N, K, 3) head coords, ``span`` (N, K, 3)
    rest distances to the next 1..3 points, ``rest_len`` (N, K-1), ``clear`` (N, K)
    clearance (m), ``compliance`` (N, K) XPBD compliance of the local-shape springs
    ending at each point, ``glob2`` (N, K) global-shape (2πf)², ``drag`` (N,) 1/s.
    Per step: head pose ``step_R`` (S+1, 3, 3), ``step_t`` (S+1, 3) at step ends (index
    0 = start), ``step_dt``, ``step_time``, ``step_gain`` (wind), ``step_damp`` (1/s).
    Output ``j`` is due after ``out_step[j]`` steps and goes to ``buf[j - j0]``.
    """
    n_strands, k_pts = x.shape[0], x.shape[1]
    gx_, gy_, gz_ = gravity[0], gravity[1], gravity[2]
    for n in numba.prange(n_strands):
        xs = x[n].copy()
        vs = v[n].copy()
        ws = w[n].copy()
        p = np.empty((k_pts, 3))
        push = np.zeros(k_pts)
        corr = np.zeros((k_pts, 3))
        nrm = np.zeros((k_pts, 3))
        j = j0
        while j < out_step.shape[0] and out_step[j] == s0:
            buf[j - j0, n] = xs
            j += 1
        for s in range(s0, s1):
            dt = step_dt[s]
            R0, t0, R1, t1 = step_R[s], step_t[s], step_R[s + 1], step_t[s + 1]
            if has_wind and s % wind_stride == 0:
                for i in range(2, k_pts):
                    ws[i, 0], ws[i, 1], ws[i, 2] = wind_at(
                        wind_mean, wind_modes, step_gain[s], xs[i, 0], xs[i, 1], xs[i, 2],
                        step_time[s])
            # Forces: gravity, implicit broadside drag against the air, global damping.
            cd = drag[n] * dt / (1.0 + drag[n] * dt)
            keep = 1.0 / (1.0 + step_damp[s] * dt)
            for i in range(2, k_pts):
                ia = i + 1 if i + 1 < k_pts else i
                tx = xs[ia, 0] - xs[i - 1, 0]
                ty = xs[ia, 1] - xs[i - 1, 1]
                tz = xs[ia, 2] - xs[i - 1, 2]
                tl = math.sqrt(tx * tx + ty * ty + tz * tz) + 1e-12
                tx, ty, tz = tx / tl, ty / tl, tz / tl
                rx, ry, rz = ws[i, 0] - vs[i, 0], ws[i, 1] - vs[i, 1], ws[i, 2] - vs[i, 2]
                ra = rx * tx + ry * ty + rz * tz
                vx = (vs[i, 0] + cd * (rx - ra * tx) + dt * gx_) * keep
                vy = (vs[i, 1] + cd * (ry - ra * ty) + dt * gy_) * keep
                vz = (vs[i, 2] + cd * (rz - ra * tz) + dt * gz_) * keep
                p[i, 0] = xs[i, 0] + dt * vx
                p[i, 1] = xs[i, 1] + dt * vy
                p[i, 2] = xs[i, 2] + dt * vz
            # Kinematic root point and first segment.
            for i in range(2):
                a, b, c = _mv(R1, rest[n, i, 0], rest[n, i, 1], rest[n, i, 2])
                p[i, 0], p[i, 1], p[i, 2] = a + t1[0], b + t1[1], c + t1[2]
            for _ in range(iterations):
                # Global shape: a pull toward the rest shape carried rigidly by the head,
                # strongest at the root; keeps long hair up and makes it swing back.
                for i in range(2, k_pts):
                    a, b, c = _mv(R1, rest[n, i, 0], rest[n, i, 1], rest[n, i, 2])
                    sg = glob2[n, i] * dt * dt
                    p[i, 0] += sg * (a + t1[0] - p[i, 0])
                    p[i, 1] += sg * (b + t1[1] - p[i, 1])
                    p[i, 2] += sg * (c + t1[2] - p[i, 2])
                # XPBD distance constraints, root to tip: lengths (rigid), and the rest
                # distances to the points two and three further on (compliant), which
                # hold the joint angles and the turn of curls — all conservative, so the
                # sweep is stable for any shape and step.
                for i in range(k_pts - 1):
                    for hop in range(1, 4):
                        m = i + hop
                        if m >= k_pts:
                            break
                        wi = 1.0 if i >= 2 else 0.0  # points 0 and 1 ride on the head
                        wj = 1.0 if m >= 2 else 0.0
                        if wi + wj == 0.0:
                            continue
                        dx, dy, dz = p[m, 0] - p[i, 0], p[m, 1] - p[i, 1], p[m, 2] - p[i, 2]
                        dl = math.sqrt(dx * dx + dy * dy + dz * dz) + 1e-30
                        comp = 0.0 if hop == 1 else compliance[n, m] / (dt * dt)
                        f = (dl - span[n, i, hop - 1]) / (dl * (wi + wj + comp))
                        p[m, 0] -= wj * f * dx
                        p[m, 1] -= wj * f * dy
                        p[m, 2] -= wj * f * dz
                        p[i, 0] += wi * f * dx
                        p[i, 1] += wi * f * dy
                        p[i, 2] += wi * f * dz
            # Exact lengths (follow the leader, root to tip) and collisions with the head.
            for i in range(1, k_pts - 1):
                L = rest_len[n, i]
                qx, qy, qz = p[i + 1, 0], p[i + 1, 1], p[i + 1, 2]
                dx, dy, dz = qx - p[i, 0], qy - p[i, 1], qz - p[i, 2]
                f = L / (math.sqrt(dx * dx + dy * dy + dz * dz) + 1e-30)
                ex, ey, ez = p[i, 0] + f * dx, p[i, 1] + f * dy, p[i, 2] + f * dz
                corr[i + 1, 0], corr[i + 1, 1], corr[i + 1, 2] = ex - qx, ey - qy, ez - qz
                hx, hy, hz = _mtv(R1, ex - t1[0], ey - t1[1], ez - t1[2])
                dist, nx, ny, nz = sample_sdf(sdf_values, sdf_origin, sdf_spacing, hx, hy, hz)
                push[i + 1] = 0.0
                if dist < clear[n, i + 1]:
                    depth = clear[n, i + 1] - dist
                    nx, ny, nz = _mv(R1, nx, ny, nz)
                    dx = ex + depth * nx - p[i, 0]
                    dy = ey + depth * ny - p[i, 1]
                    dz = ez + depth * nz - p[i, 2]
                    f = L / (math.sqrt(dx * dx + dy * dy + dz * dz) + 1e-30)
                    ex, ey, ez = p[i, 0] + f * dx, p[i, 1] + f * dy, p[i, 2] + f * dz
                    push[i + 1] = depth
                    nrm[i + 1, 0], nrm[i + 1, 1], nrm[i + 1, 2] = nx, ny, nz
                p[i + 1, 0], p[i + 1, 1], p[i + 1, 2] = ex, ey, ez
            # Velocities from positions, with the follow-the-leader correction: each
            # point's velocity gives back its child's length correction (s = 1 makes the
            # pass dissipative; without it follow-the-leader pumps energy into strands).
            for i in range(k_pts):
                for c in range(3):
                    vc = (p[i, c] - xs[i, c]) / dt
                    if i >= 2 and i + 1 < k_pts:
                        vc -= ftl_damping * corr[i + 1, c] / dt
                    vs[i, c] = vc
            # Contacts: no velocity along the normal relative to the moving head; friction.
            for i in range(2, k_pts):
                if push[i] > 0.0:
                    hx, hy, hz = _mtv(R1, p[i, 0] - t1[0], p[i, 1] - t1[1], p[i, 2] - t1[2])
                    ax, ay, az = _mv(R0, hx, hy, hz)
                    vhx = (p[i, 0] - ax - t0[0]) / dt
                    vhy = (p[i, 1] - ay - t0[1]) / dt
                    vhz = (p[i, 2] - az - t0[2]) / dt
                    rx, ry, rz = vs[i, 0] - vhx, vs[i, 1] - vhy, vs[i, 2] - vhz
                    rn = rx * nrm[i, 0] + ry * nrm[i, 1] + rz * nrm[i, 2]
                    rx, ry, rz = rx - rn * nrm[i, 0], ry - rn * nrm[i, 1], rz - rn * nrm[i, 2]
                    speed = math.sqrt(rx * rx + ry * ry + rz * rz)
                    slow = friction * push[i] / dt
                    scale = 0.0 if speed <= slow else 1.0 - slow / speed
                    vs[i, 0], vs[i, 1], vs[i, 2] = vhx + scale * rx, vhy + scale * ry, vhz + scale * rz
            # Internal friction: relax each velocity toward its neighbours' (Jacobi sweep).
            beta = 1.0 - math.exp(-smoothing * dt)
            px, py, pz = vs[1, 0], vs[1, 1], vs[1, 2]
            for i in range(2, k_pts):
                cx, cy, cz = vs[i, 0], vs[i, 1], vs[i, 2]
                if i + 1 < k_pts:
                    vs[i, 0] = cx + beta * (0.5 * (px + vs[i + 1, 0]) - cx)
                    vs[i, 1] = cy + beta * (0.5 * (py + vs[i + 1, 1]) - cy)
                    vs[i, 2] = cz + beta * (0.5 * (pz + vs[i + 1, 2]) - cz)
                else:
                    vs[i, 0] = cx + 0.5 * beta * (px - cx)
                    vs[i, 1] = cy + 0.5 * beta * (py - cy)
                    vs[i, 2] = cz + 0.5 * beta * (pz - cz)
                px, py, pz = cx, cy, cz
            xs[:] = p
            while j < out_step.shape[0] and out_step[j] == s + 1:
                buf[j - j0, n] = xs
                j += 1
        x[n] = xs
        v[n] = vs
        w[n] = ws
