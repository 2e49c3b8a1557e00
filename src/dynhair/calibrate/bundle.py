"""One joint bundle adjustment of the whole rig: every camera's intrinsics, distortion and
pose, and the board's pose in every frame, against every detected corner.

Unknowns: per camera ``fx, fy, cx, cy``, the distortion coefficients its model frees
(:data:`~.intrinsics.DISTORTION_MODELS`), a rotation vector and a translation; per frame
the board's rotation vector and translation, except the reference frame's, which is the
world (identity; it fixes the gauge, and the board's known size fixes the scale).
Residuals: pixel differences between the detected corners and their projection through
:mod:`dynhair.capture.camera`'s model (the functions every other module projects with).

Solver: Levenberg–Marquardt on a Huber loss at 1 px (a stray corner cannot pull the
rig), with the structure of the problem: a corner depends on one camera and one board
pose, so a forward-difference Jacobian needs one evaluation of the residuals per
camera unknown and per board unknown (≤ 15 + 6; column k of every camera moves at once),
and the normal equations are solved by eliminating the 6 × 6 board blocks (Schur
complement) and a dense solve on the cameras. ``scipy.optimize.least_squares`` with the
same sparsity pattern is kept as ``solver="scipy"``; see docs/calibration.md for the
measurement that chose between them (and why not pycolmap).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix, csr_matrix
from scipy.spatial.transform import Rotation

from ..capture.camera import distort_normalized, normalized_to_pixel
from .intrinsics import DISTORTION_MODELS

N_CAM = 15  # fx fy cx cy k1 k2 p1 p2 k3 | rotation vector | translation


@dataclass(frozen=True)
class Observations:
    """Every detected corner, flattened.

    Attributes
    ----------
    cam : (M,) int, view index; board : (M,) int, index into the frames' board poses.
    X : (M, 3) board coordinates (metres); uv : (M, 2) detected pixels.
    """

    cam: np.ndarray
    board: np.ndarray
    X: np.ndarray
    uv: np.ndarray


@dataclass(frozen=True)
class RigState:
    """Cameras (intrinsics, distortion, world → camera) and board → world poses."""

    K: np.ndarray      # (V, 3, 3)
    dist: np.ndarray   # (V, 5)
    R: np.ndarray      # (V, 3, 3)
    t: np.ndarray      # (V, 3)
    Rb: np.ndarray     # (F, 3, 3)
    tb: np.ndarray     # (F, 3)


def project(state: RigState, obs: Observations) -> np.ndarray:
    """(M, 2) pixels of every observed corner under ``state``."""
    Xw = np.einsum("mij,mj->mi", state.Rb[obs.board], obs.X) + state.tb[obs.board]
    Xc = np.einsum("mij,mj->mi", state.R[obs.cam], Xw) + state.t[obs.cam]
    x, y = Xc[:, 0] / Xc[:, 2], Xc[:, 1] / Xc[:, 2]
    d = state.dist[obs.cam]
    xd, yd = distort_normalized(x, y, d[:, 0], d[:, 1], d[:, 2], d[:, 3], d[:, 4])
    K = state.K[obs.cam]
    u, v = normalized_to_pixel(xd, yd, K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2], 0.0)
    return np.stack([u, v], axis=1)


def residuals(state: RigState, obs: Observations) -> np.ndarray:
    """(M,) pixel distance between detected and projected corners."""
    return np.linalg.norm(project(state, obs) - obs.uv, axis=1)


class _Packing:
    """Maps the free unknowns to a :class:`RigState` and back."""

    def __init__(self, V: int, F: int, ref: int, model: str):
        free_cam = np.array([True] * 4 + list(DISTORTION_MODELS[model]) + [True] * 6)
        self.V, self.F, self.ref = V, F, ref
        self.cam_cols = np.flatnonzero(free_cam)
        self.boards = np.array([f for f in range(F) if f != ref], int)
        self.n_cam = len(self.cam_cols)

    def pack(self, s: RigState) -> np.ndarray:
        cam = np.concatenate([s.K[:, 0, 0, None], s.K[:, 1, 1, None], s.K[:, 0, 2, None],
                              s.K[:, 1, 2, None], s.dist, Rotation.from_matrix(s.R).as_rotvec(),
                              s.t], axis=1)[:, self.cam_cols]
        b = self.boards
        board = np.concatenate([Rotation.from_matrix(s.Rb[b]).as_rotvec(), s.tb[b]], axis=1)
        return np.concatenate([cam.ravel(), board.ravel()])

    def unpack(self, x: np.ndarray, base: RigState) -> RigState:
        cam = np.zeros((self.V, N_CAM))
        cam[:, 4:9] = base.dist
        cam[:, self.cam_cols] = x[:self.V * self.n_cam].reshape(self.V, self.n_cam)
        K = np.zeros((self.V, 3, 3))
        K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2], K[:, 2, 2] = (*cam[:, :4].T, 1.0)
        board = x[self.V * self.n_cam:].reshape(-1, 6)
        Rb, tb = base.Rb.copy(), base.tb.copy()
        Rb[self.boards] = Rotation.from_rotvec(board[:, :3]).as_matrix()
        tb[self.boards] = board[:, 3:]
        return RigState(K, cam[:, 4:9], Rotation.from_rotvec(cam[:, 9:12]).as_matrix(),
                        cam[:, 12:15], Rb, tb)

    def column_groups(self, obs: Observations):
        """``(cols (M, n_cam + 6), rows_valid)``: per observation, the column of each of its
        camera's free unknowns then of its board's 6 (-1: the fixed reference board).
        Column k of every camera (or board) can be perturbed at once: a corner depends on
        one camera and one board only."""
        col_of_board = np.full(self.F, -1)
        col_of_board[self.boards] = np.arange(len(self.boards))
        cam = obs.cam[:, None] * self.n_cam + np.arange(self.n_cam)
        b = col_of_board[obs.board][:, None]
        board = np.where(b >= 0, self.V * self.n_cam + 6 * b + np.arange(6), -1)
        return np.concatenate([cam, board], axis=1)

    def sparsity(self, obs: Observations):
        """The Jacobian's pattern, (2M, unknowns) sparse 0/1."""
        cols = self.column_groups(obs)
        rows = np.repeat(np.arange(2 * len(obs.cam)), cols.shape[1])
        cc = np.repeat(cols, 2, axis=0).ravel()
        ok = cc >= 0
        return coo_matrix((np.ones(ok.sum(), np.int8), (rows[ok], cc[ok])),
                          shape=(2 * len(obs.cam), self.V * self.n_cam + 6 * len(self.boards)))


def _jacobian(fun, x, r0, pk: _Packing, cols: np.ndarray) -> csr_matrix:
    """Forward-difference Jacobian, one residual evaluation per column group."""
    M = len(cols)
    groups = [np.arange(pk.V) * pk.n_cam + k for k in range(pk.n_cam)]
    groups += [pk.V * pk.n_cam + 6 * np.arange(len(pk.boards)) + k for k in range(6)]
    rows, cc, vals = [], [], []
    for g, idx in enumerate(groups):
        col = cols[:, g]
        h = 1e-6 * np.maximum(np.abs(x[idx]), 1e-2)
        xp = x.copy()
        xp[idx] += h
        step = np.zeros(len(x))
        step[idx] = h
        ok = col >= 0
        d = (fun(xp) - r0).reshape(M, 2)[ok] / step[col[ok]][:, None]
        m = np.flatnonzero(ok)
        rows += [2 * m, 2 * m + 1]
        cc += [col[ok], col[ok]]
        vals += [d[:, 0], d[:, 1]]
    return csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cc))),
                      shape=(2 * M, len(x)))


def _huber(r: np.ndarray, delta: float) -> tuple[float, np.ndarray]:
    """Huber cost on each corner's pixel error, and the IRLS weight of every residual."""
    e = np.linalg.norm(r.reshape(-1, 2), axis=1)
    cost = np.where(e <= delta, 0.5 * e * e, delta * (e - 0.5 * delta)).sum()
    w = np.where(e <= delta, 1.0, delta / np.maximum(e, 1e-300))
    return float(cost), np.repeat(w, 2)


def _schur_solve(A, g: np.ndarray, n_cam_cols: int, lam: float) -> np.ndarray:
    """Solve ``(A + λ diag A) dx = -g`` eliminating the 6 × 6 board blocks first."""
    A = A.tocsr()
    nc = n_cam_cols
    U = A[:nc, :nc].toarray()
    W = A[:nc, nc:].toarray()
    Vc = A[nc:, nc:].tocoo()
    nb = (A.shape[0] - nc) // 6
    blocks = np.zeros((nb, 6, 6))
    np.add.at(blocks, (Vc.row // 6, Vc.row % 6, Vc.col % 6), Vc.data)
    U[np.diag_indices(nc)] *= 1 + lam
    blocks[:, np.arange(6), np.arange(6)] *= 1 + lam
    Vinv = np.linalg.inv(blocks)
    gc, gb = g[:nc], g[nc:].reshape(nb, 6)
    WV = np.einsum("cbj,bjk->cbk", W.reshape(nc, nb, 6), Vinv).reshape(nc, 6 * nb)
    S = U - WV @ W.T
    dc = np.linalg.solve(S, -gc + WV @ gb.ravel())
    db = np.einsum("bij,bj->bi", Vinv, -gb - (W.T @ dc).reshape(nb, 6))
    return np.concatenate([dc, db.ravel()])


def levenberg_marquardt(fun, x0: np.ndarray, pk: _Packing, obs: Observations,
                        delta: float = 1.0, max_iter: int = 100, tol: float = 1e-10):
    """Minimise the Huber cost of ``fun``'s residuals (IRLS inside Levenberg–Marquardt,
    Schur complement on the board poses). Returns ``(x, iterations, converged)``."""
    cols = pk.column_groups(obs)
    x, lam = x0.copy(), 1e-3
    r = fun(x)
    cost, w = _huber(r, delta)
    for it in range(1, max_iter + 1):
        J = _jacobian(fun, x, r, pk, cols)
        Jw = J.multiply(w[:, None]).tocsr()
        A, g = (J.T @ Jw), J.T @ (w * r)
        for _ in range(12):
            dx = _schur_solve(A, g, pk.V * pk.n_cam, lam)
            r_new = fun(x + dx)
            cost_new, w_new = _huber(r_new, delta)
            if cost_new < cost:
                break
            lam *= 4
        else:
            return x, it, True                 # no step lowers the cost: a minimum
        x, r, w = x + dx, r_new, w_new
        lam = max(lam / 3, 1e-9)
        done = cost - cost_new < tol * cost
        cost = cost_new
        if done:
            return x, it, True
    return x, max_iter, False


def bundle_adjust(state: RigState, obs: Observations, ref: int, model: str = "k1k2p",
                  max_iter: int = 100, solver: str = "lm") -> tuple[RigState, dict]:
    """Refine ``state`` jointly; board pose ``ref`` stays the world frame.

    Parameters
    ----------
    state : the chained starting point (:mod:`.poses`, :mod:`.intrinsics`).
    obs : the corners.
    ref : index of the reference board pose (kept at its value, normally identity).
    model : distortion model (which coefficients are free).
    max_iter : iterations at most.
    solver : ``"lm"`` (:func:`levenberg_marquardt`, the default) or ``"scipy"``
        (``scipy.optimize.least_squares``, trust region with the sparsity pattern; slower,
        kept for the comparison in docs/calibration.md).

    Returns
    -------
    ``(refined state, info)``; info holds ``iterations``, ``converged``, ``rms_before``
    and ``rms_after`` (pixels, over the corners given).
    """
    pk = _Packing(len(state.K), len(state.Rb), ref, model)

    def fun(x):
        return (project(pk.unpack(x, state), obs) - obs.uv).ravel()

    x0 = pk.pack(state)
    r0 = fun(x0)
    if solver == "scipy":
        sol = least_squares(fun, x0, jac_sparsity=pk.sparsity(obs), method="trf",
                            x_scale="jac", loss="huber", f_scale=1.0, max_nfev=max_iter,
                            ftol=1e-12, xtol=1e-12, gtol=1e-12)
        x, iterations, converged = sol.x, int(sol.nfev), sol.status > 0
    else:
        x, iterations, converged = levenberg_marquardt(fun, x0, pk, obs, max_iter=max_iter)
    r = fun(x)
    info = {"iterations": iterations, "converged": bool(converged), "solver": solver,
            "rms_before": float(np.sqrt(np.mean(r0 ** 2) * 2)),
            "rms_after": float(np.sqrt(np.mean(r ** 2) * 2))}
    return pk.unpack(x, state), info
