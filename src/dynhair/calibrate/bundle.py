"""One joint bundle adjustment of the whole rig: every camera's intrinsics, distortion and
pose, and the board's pose in every frame, against every detected corner.

Unknowns: per camera ``fx, fy, cx, cy``, the distortion coefficients its model frees
(:data:`~.intrinsics.DISTORTION_MODELS`), a rotation vector and a translation; per frame
the board's rotation vector and translation, except the reference frame's, which is the
world (identity; it fixes the gauge, and the board's known size fixes the scale).
Residuals: pixel differences between the detected corners and their projection through
:mod:`dynhair.capture.camera`'s model (the functions every other module projects with).

Solver: ``scipy.optimize.least_squares`` (trust region, Huber loss at 1 px so a stray
corner cannot pull the rig) with the Jacobian's sparsity pattern: a corner depends on
one camera and one board pose, so finite differences need only ~(15 + 6) evaluations of
the residuals per Jacobian (columns of different cameras, or of different frames, never
share a row). See docs/calibration.md for why scipy rather than pycolmap.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix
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

    def sparsity(self, obs: Observations):
        M = len(obs.cam)
        S = lil_matrix((2 * M, self.V * self.n_cam + 6 * len(self.boards)), dtype=np.int8)
        col_of_board = np.full(self.F, -1)
        col_of_board[self.boards] = np.arange(len(self.boards))
        rows = np.arange(M)
        for k in range(self.n_cam):
            for r in (0, 1):
                S[2 * rows + r, obs.cam * self.n_cam + k] = 1
        has = col_of_board[obs.board] >= 0
        base = self.V * self.n_cam + 6 * col_of_board[obs.board[has]]
        for k in range(6):
            for r in (0, 1):
                S[2 * rows[has] + r, base + k] = 1
        return S


def bundle_adjust(state: RigState, obs: Observations, ref: int, model: str = "k1k2p",
                  max_nfev: int = 50) -> tuple[RigState, dict]:
    """Refine ``state`` jointly; board pose ``ref`` stays the world frame.

    Parameters
    ----------
    state : the chained starting point (:mod:`.poses`, :mod:`.intrinsics`).
    obs : the corners.
    ref : index of the reference board pose (kept at its value, normally identity).
    model : distortion model (which coefficients are free).
    max_nfev : trust-region iterations at most.

    Returns
    -------
    ``(refined state, info)``; info holds ``nfev``, ``cost`` before and after, ``status``.
    """
    pk = _Packing(len(state.K), len(state.Rb), ref, model)

    def fun(x):
        return (project(pk.unpack(x, state), obs) - obs.uv).ravel()

    x0 = pk.pack(state)
    r0 = fun(x0)
    sol = least_squares(fun, x0, jac_sparsity=pk.sparsity(obs), method="trf", x_scale="jac",
                        loss="huber", f_scale=1.0, max_nfev=max_nfev, ftol=1e-12, xtol=1e-12,
                        gtol=1e-12)
    info = {"nfev": int(sol.nfev), "status": int(sol.status),
            "rms_before": float(np.sqrt(np.mean(r0 ** 2) * 2)),
            "rms_after": float(np.sqrt(np.mean(sol.fun ** 2) * 2))}
    return pk.unpack(sol.x, state), info
