"""Calibrated cameras against true ones (synthetic recordings), after one similarity.

The calibrated world (the board in the reference frame) and the true world differ by a
similarity; :func:`align_rigs` finds it from the camera centres (:func:`umeyama`, least
squares, Umeyama 1991) refined on centres and orientations together, then every camera
is compared in the true world: focal length (%, the worse of fx and fy), orientation
(°), centre (mm).

Examples
--------
>>> import numpy as np
>>> rng = np.random.default_rng(0); P = rng.normal(size=(6, 3))
>>> R = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
>>> s, Ra, t = umeyama(P, 2 * P @ R.T + 1)
>>> round(s, 6), bool(np.allclose(Ra, R)), t.round(6).tolist()
(2.0, True, [1.0, 1.0, 1.0])
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..capture.camera import Camera
from .poses import rotation_angle_deg


def umeyama(src: np.ndarray, dst: np.ndarray):
    """Similarity ``dst ≈ s R src + t`` from (N, 3) point pairs → ``(s, R (3, 3), t (3,))``."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    a, b = src - mu_s, dst - mu_d
    U, S, Vt = np.linalg.svd(b.T @ a / len(src))
    D = np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / np.mean(np.sum(a * a, 1)))
    return s, R, mu_d - s * R @ mu_s


def align_rigs(estimated: list[Camera], truth: list[Camera], centre_m: float = 1e-3,
               angle_rad: float = np.radians(0.1)):
    """The similarity ``X_true ≈ s A X_est + b`` that best aligns the camera centres and
    orientations: :func:`umeyama` on the centres, refined on both (centre errors in units
    of ``centre_m``, orientation errors in units of ``angle_rad``).

    Returns ``(s, A (3, 3), b (3,))``.
    """
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    c_est = np.array([c.center for c in estimated])
    c_gt = np.array([c.center for c in truth])
    R_est = np.array([c.R for c in estimated])
    R_gt = np.array([c.R for c in truth])
    s0, A0, b0 = umeyama(c_est, c_gt)

    def unpack(p):
        return s0 * np.exp(p[0]), Rotation.from_rotvec(p[1:4]).as_matrix() @ A0, b0 + p[4:]

    def residuals(p):
        s, A, b = unpack(p)
        dc = (s * c_est @ A.T + b - c_gt) / centre_m
        # world_true → camera is R_est Aᵀ; its rotation error against R_gt
        dr = Rotation.from_matrix(np.einsum("vij,kj,vlk->vil", R_est, A, R_gt)).as_rotvec()
        return np.concatenate([dc.ravel(), dr.ravel() / angle_rad])

    return unpack(least_squares(residuals, np.zeros(7)).x)


def transform_rig(cameras: list[Camera], s: float, A: np.ndarray, b: np.ndarray) -> list[Camera]:
    """The same cameras in the world ``X' = s A X + b`` (a similarity, e.g. from
    :func:`align_rigs`): ``R' = R Aᵀ``, ``t' = s t − R' b``, so every projection is unchanged.

    >>> cam = Camera.look_at([0, -1, 0], [0, 0, 0], [0, 0, 1], 64, 48, 60.0)
    >>> moved = transform_rig([cam], 2.0, np.eye(3), np.array([0.1, 0, 0]))[0]
    >>> bool(np.allclose(moved.center, [0.1, -2, 0]))
    True
    """
    A = np.asarray(A, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    out = []
    for c in cameras:
        R = c.R @ A.T
        out.append(Camera(c.width, c.height, c.K, R, s * c.t - R @ b, c.dist))
    return out


def align_to(names, cameras: list[Camera], ref_names, ref_cameras: list[Camera]) -> list[Camera]:
    """``cameras`` expressed in the world of a reference rig (another calibration of the same
    rig, or the true cameras of a synthetic recording): one similarity over the views both
    have (:func:`align_rigs`), applied to every camera."""
    lookup = dict(zip(ref_names, ref_cameras))
    shared = [i for i, n in enumerate(names) if n in lookup]
    if len(shared) < 3:
        raise ValueError(f"the reference rig shares {len(shared)} views with the calibration "
                         f"({sorted(lookup)} vs {list(names)}); aligning needs at least 3")
    s, A, b = align_rigs([cameras[i] for i in shared], [lookup[names[i]] for i in shared])
    return transform_rig(cameras, s, A, b)


def read_cameras(path) -> tuple[list[str], list[Camera]]:
    """Names and cameras of a ``capture.json`` or a ``cameras.json`` (its views list)."""
    doc = json.loads(Path(path).read_text())
    views = doc["views"] if isinstance(doc, dict) else doc
    return [v["name"] for v in views], [Camera.from_dict(v["camera"]) for v in views]


def compare_cameras(names, estimated: list[Camera], truth_names, truth: list[Camera]) -> dict:
    """Per-camera errors after the similarity that best aligns the centres.

    Returns
    -------
    ``{"scale": s, "views": [{"name", "focal_pct", "rotation_deg", "centre_mm"}],
    "focal_pct", "rotation_deg", "centre_mm": {"median", "max"}}``.
    """
    lookup = dict(zip(truth_names, truth))
    missing = [n for n in names if n not in lookup]
    if missing:
        raise ValueError(f"views {missing} are not among the true cameras {truth_names}")
    gt = [lookup[n] for n in names]
    s, A, b = align_rigs(estimated, gt)
    rows = []
    for n, e, g in zip(names, estimated, gt):
        focal = max(abs(e.K[0, 0] / g.K[0, 0] - 1), abs(e.K[1, 1] / g.K[1, 1] - 1)) * 100
        rot = float(rotation_angle_deg(e.R @ A.T, g.R))   # world_true → cam = R_est Aᵀ
        centre = float(np.linalg.norm(s * A @ e.center + b - g.center) * 1000)
        rows.append({"name": n, "focal_pct": round(float(focal), 4),
                     "rotation_deg": round(rot, 4), "centre_mm": round(centre, 4)})
    out = {"scale": s, "views": rows}
    for key in ("focal_pct", "rotation_deg", "centre_mm"):
        v = np.array([r[key] for r in rows])
        out[key] = {"median": float(np.median(v)), "max": float(v.max())}
    return out


def format_comparison(cmp: dict, rms: dict | None = None) -> str:
    """The comparison as a table; ``rms`` maps view name → RMS px (optional column)."""
    lines = [f"{'view':<10} {'focal %':>8} {'rot °':>7} {'centre mm':>10}"
             + (f" {'RMS px':>7}" if rms else "")]
    for r in cmp["views"]:
        lines.append(f"{r['name']:<10} {r['focal_pct']:>8.3f} {r['rotation_deg']:>7.3f} "
                     f"{r['centre_mm']:>10.2f}" + (f" {rms[r['name']]:>7.3f}" if rms else ""))
    for stat in ("median", "max"):
        vals = [cmp[k][stat] for k in ("focal_pct", "rotation_deg", "centre_mm")]
        extra = ""
        if rms:
            v = np.array(list(rms.values()))
            extra = f" {np.median(v) if stat == 'median' else v.max():>7.3f}"
        lines.append(f"{stat:<10} {vals[0]:>8.3f} {vals[1]:>7.3f} {vals[2]:>10.2f}{extra}")
    lines.append(f"(after one similarity on the camera centres and orientations, scale {cmp['scale']:.5f})")
    return "\n".join(lines)
