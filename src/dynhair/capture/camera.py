"""Pinhole cameras with OpenCV conventions and Brown–Conrady distortion.

Conventions (written once, converted only at the edges):

* world → camera: ``x_cam = R @ X + t``; camera axes x right, y down, z forward.
* pixels: OpenCV convention, the centre of the top-left pixel is (0, 0).
  COLMAP puts it at (0.5, 0.5); :mod:`dynhair.capture.colmap` converts.
* ``K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` (skew ``s`` usually 0);
  ``dist = [k1, k2, p1, p2, k3]`` (OpenCV order, same model as ``cv2.projectPoints``).

The camera model is written once, here: :func:`distort_normalized` (Brown–Conrady),
:func:`distortion_jacobian` (its derivative, for the Gauss–Newton of §4.2) and
:func:`normalized_to_pixel` are plain arithmetic on scalars or arrays, so the same code
serves :meth:`Camera.project` (numpy arrays) and the numba kernels of
:mod:`dynhair.geometry.projection` (compiled from these very functions), which the
renderer, the visibility and the §4.2 solver use. No other module applies the distortion.

Examples
--------
>>> import numpy as np
>>> cam = Camera.look_at(eye=[0, -1, 0], target=[0, 0, 0], up=[0, 0, 1],
...                      width=640, height=480, fov_deg=40)
>>> uv, depth = cam.project(np.array([[0.0, 0.0, 0.0]]))
>>> np.allclose(uv, [[319.5, 239.5]]), np.allclose(depth, [1.0])
(True, True)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def distort_normalized(x, y, k1, k2, p1, p2, k3):
    """Brown–Conrady distortion of ideal normalised image coordinates (OpenCV's model).

    Plain arithmetic: ``x, y`` may be floats (numba kernels compile this function) or
    arrays of one shape (numpy).

    Parameters
    ----------
    x : float or array, ideal normalised x (``X_cam / Z_cam``).
    y : float or array, ideal normalised y, the same shape.
    k1 : float, radial coefficient of r².
    k2 : float, radial coefficient of r⁴.
    p1 : float, first tangential coefficient.
    p2 : float, second tangential coefficient.
    k3 : float, radial coefficient of r⁶.

    Returns
    -------
    xd, yd : distorted normalised coordinates, the shape of ``x``.

    Examples
    --------
    >>> [round(v, 6) for v in distort_normalized(0.1, 0.0, -0.2, 0.0, 0.0, 0.0, 0.0)]  # barrel
    [0.0998, 0.0]
    """
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return xd, yd


def distortion_terms(x, y, k1, k2, p1, p2, k3):
    """The two parts of :func:`distort_normalized`: ``xd = x · radial + dx``,
    ``yd = y · radial + dy`` (what the inverse, :meth:`Camera.undistort_normalized`,
    iterates on).

    Parameters
    ----------
    x : float or array, ideal normalised x.
    y : float or array, ideal normalised y.
    k1, k2, p1, p2, k3 : float, the distortion coefficients (OpenCV order).

    Returns
    -------
    radial, dx, dy : the radial factor and the tangential offsets.
    """
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return radial, dx, dy


def distortion_jacobian(x, y, k1, k2, p1, p2, k3):
    """Derivative of :func:`distort_normalized`: ``d(xd, yd) / d(x, y)``.

    Parameters
    ----------
    x : float or array, ideal normalised x.
    y : float or array, ideal normalised y.
    k1, k2, p1, p2, k3 : float, the distortion coefficients (OpenCV order).

    Returns
    -------
    a00, a01, a11 : ``dxd/dx``, ``dxd/dy = dyd/dx``, ``dyd/dy`` (the matrix is symmetric).
    """
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    drad = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
    a00 = radial + 2.0 * x * x * drad + 2.0 * p1 * y + 6.0 * p2 * x
    a01 = 2.0 * x * y * drad + 2.0 * p1 * x + 2.0 * p2 * y
    a11 = radial + 2.0 * y * y * drad + 6.0 * p1 * y + 2.0 * p2 * x
    return a00, a01, a11


def normalized_to_pixel(xd, yd, fx, fy, cx, cy, skew):
    """Distorted normalised coordinates → pixels: ``u = fx·x + s·y + cx``, ``v = fy·y + cy``.

    Parameters
    ----------
    xd : float or array, distorted normalised x.
    yd : float or array, distorted normalised y.
    fx, fy : float, focal lengths in pixels.
    cx, cy : float, principal point in pixels (OpenCV pixel-centre convention).
    skew : float, ``K[0, 1]``.

    Returns
    -------
    u, v : pixels, the shape of ``xd``.
    """
    return fx * xd + skew * yd + cx, fy * yd + cy


def _as_points(x, name: str = "points") -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {a.shape}")
    return a


@dataclass(frozen=True)
class Camera:
    """One calibrated view.

    Attributes
    ----------
    width, height : int
        Image size in pixels.
    K : (3, 3) float64
        Intrinsics.
    R : (3, 3) float64
        World-to-camera rotation.
    t : (3,) float64
        World-to-camera translation (metres).
    dist : (5,) float64
        ``k1, k2, p1, p2, k3``; zeros for an ideal pinhole.
    """

    width: int
    height: int
    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))

    def __post_init__(self):
        object.__setattr__(self, "K", np.asarray(self.K, dtype=np.float64).reshape(3, 3))
        object.__setattr__(self, "R", np.asarray(self.R, dtype=np.float64).reshape(3, 3))
        object.__setattr__(self, "t", np.asarray(self.t, dtype=np.float64).reshape(3))
        d = np.zeros(5)
        given = np.asarray(self.dist, dtype=np.float64).ravel()
        d[: min(5, given.size)] = given[:5]
        object.__setattr__(self, "dist", d)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))

    # ------------------------------------------------------------------ build
    @classmethod
    def look_at(cls, eye, target, up, width: int, height: int, fov_deg: float,
                dist=None) -> Camera:
        """Camera at ``eye`` looking at ``target``; ``fov_deg`` is the horizontal field of view.

        The principal point is the image centre ``((W-1)/2, (H-1)/2)``.
        """
        eye = np.asarray(eye, dtype=np.float64)
        f = np.asarray(target, dtype=np.float64) - eye
        f /= np.linalg.norm(f)
        up = np.asarray(up, dtype=np.float64)
        x = np.cross(f, up)
        if np.linalg.norm(x) < 1e-9:  # looking along up: pick any perpendicular
            x = np.cross(f, [1.0, 0.0, 0.0] if abs(f[0]) < 0.9 else [0.0, 1.0, 0.0])
        x /= np.linalg.norm(x)
        y = np.cross(f, x)  # image y points down
        R = np.stack([x, y, f])
        t = -R @ eye
        fx = 0.5 * width / np.tan(np.radians(fov_deg) / 2)
        K = np.array([[fx, 0, (width - 1) / 2], [0, fx, (height - 1) / 2], [0, 0, 1]])
        return cls(width, height, K, R, t, np.zeros(5) if dist is None else dist)

    @classmethod
    def from_dict(cls, d: dict) -> Camera:
        """From the ``camera`` object of ``capture.json`` (no validation; see capture.validate)."""
        return cls(d["width"], d["height"], d["K"], d["R"], d["t"], d.get("dist", [0] * 5))

    def to_dict(self) -> dict:
        """The ``camera`` object of ``capture.json``."""
        return {"width": self.width, "height": self.height, "K": self.K.tolist(),
                "dist": self.dist.tolist(), "R": self.R.tolist(), "t": self.t.tolist()}

    # -------------------------------------------------------------- geometry
    @property
    def center(self) -> np.ndarray:
        """(3,) camera centre in world coordinates."""
        return -self.R.T @ self.t

    @property
    def has_distortion(self) -> bool:
        return bool(np.any(self.dist != 0))

    def world_to_camera(self, X) -> np.ndarray:
        """(N, 3) world points → (N, 3) camera-frame points."""
        return _as_points(X) @ self.R.T + self.t

    def distort(self, xn: np.ndarray) -> np.ndarray:
        """(N, 2) ideal normalised coordinates → distorted normalised coordinates
        (:func:`distort_normalized`)."""
        xd, yd = distort_normalized(xn[:, 0], xn[:, 1], *self.dist)
        return np.stack([xd, yd], axis=1)

    def undistort_normalized(self, xd: np.ndarray, iters: int = 20) -> np.ndarray:
        """Invert :meth:`distort` by fixed-point iteration (as ``cv2.undistortPoints``)."""
        if not self.has_distortion:
            return xd.copy()
        x = xd.copy()
        for _ in range(iters):
            radial, dx, dy = distortion_terms(x[:, 0], x[:, 1], *self.dist)
            x = np.stack([(xd[:, 0] - dx) / radial, (xd[:, 1] - dy) / radial], axis=1)
        return x

    def project(self, X) -> tuple[np.ndarray, np.ndarray]:
        """Project world points.

        Parameters
        ----------
        X : (N, 3) float, world metres.

        Returns
        -------
        uv : (N, 2) float64 pixels (OpenCV centre convention).
        depth : (N,) float64 camera-frame z in metres (≤ 0 means behind the camera;
            ``uv`` is then meaningless).
        """
        Xc = self.world_to_camera(X)
        z = Xc[:, 2]
        safe = np.where(np.abs(z) < 1e-12, 1e-12, z)
        xn = Xc[:, :2] / safe[:, None]
        if self.has_distortion:
            xn = self.distort(xn)
        K = self.K
        u, v = normalized_to_pixel(xn[:, 0], xn[:, 1], K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1])
        return np.stack([u, v], axis=1), z

    def project_jacobian(self, X) -> np.ndarray:
        """Derivative of :meth:`project`'s pixels with respect to the world point.

        Parameters
        ----------
        X : (N, 3) float, world metres (in front of the camera).

        Returns
        -------
        (N, 2, 3) float64, ``d(u, v) / d(X, Y, Z)`` in pixels per metre (what the §4.2
        Gauss–Newton linearises; :func:`dynhair.geometry.projection.project_packed` computes
        the same inside the solver).
        """
        Xc = self.world_to_camera(X)
        z = Xc[:, 2]
        z = np.where(np.abs(z) < 1e-12, 1e-12, z)
        x, y = Xc[:, 0] / z, Xc[:, 1] / z
        a00, a01, a11 = distortion_jacobian(x, y, *self.dist)
        fx, fy, s = self.K[0, 0], self.K[1, 1], self.K[0, 1]
        B = np.stack([np.stack([fx * a00 + s * a01, fx * a01 + s * a11], -1),
                      np.stack([fy * a01, fy * a11], -1)], -2)           # (N, 2, 2) d(u,v)/d(x,y)
        dxy = np.zeros((len(z), 2, 3))                                   # d(x,y)/d(Xc)
        dxy[:, 0, 0] = dxy[:, 1, 1] = 1 / z
        dxy[:, 0, 2], dxy[:, 1, 2] = -x / z, -y / z
        return B @ dxy @ self.R

    def pixel_to_normalized(self, uv) -> np.ndarray:
        """(N, 2) pixels → (N, 2) undistorted normalised image coordinates."""
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        fx, fy, cx, cy, s = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2], self.K[0, 1]
        y = (uv[:, 1] - cy) / fy
        x = (uv[:, 0] - cx - s * y) / fx
        return self.undistort_normalized(np.stack([x, y], axis=1))

    def rays(self, uv) -> tuple[np.ndarray, np.ndarray]:
        """Back-project pixels to world rays.

        Parameters
        ----------
        uv : (N, 2) pixels.

        Returns
        -------
        origins : (N, 3) camera centre repeated; directions : (N, 3) unit vectors, world frame.
        """
        xn = self.pixel_to_normalized(uv)
        d_cam = np.concatenate([xn, np.ones((len(xn), 1))], axis=1)
        d = d_cam @ self.R  # R.T @ d_cam for each row
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return np.broadcast_to(self.center, d.shape).copy(), d

    def unproject(self, uv, depth) -> np.ndarray:
        """(N, 2) pixels and (N,) camera-frame z → (N, 3) world points."""
        xn = self.pixel_to_normalized(uv)
        depth = np.asarray(depth, dtype=np.float64).reshape(-1)
        Xc = np.concatenate([xn * depth[:, None], depth[:, None]], axis=1)
        return (Xc - self.t) @ self.R

    def in_image(self, uv, margin: float = 0.0) -> np.ndarray:
        """(N,) bool: pixel inside ``[-0.5, W-0.5) x [-0.5, H-0.5)`` shrunk by ``margin``."""
        uv = np.asarray(uv)
        return ((uv[:, 0] >= -0.5 + margin) & (uv[:, 0] < self.width - 0.5 - margin)
                & (uv[:, 1] >= -0.5 + margin) & (uv[:, 1] < self.height - 0.5 - margin))

    def scaled(self, factor: float) -> Camera:
        """Same camera for an image resized by ``factor`` (pixel-centre aware)."""
        K = self.K.copy()
        K[:2] *= factor
        K[0, 2] = (self.K[0, 2] + 0.5) * factor - 0.5
        K[1, 2] = (self.K[1, 2] + 0.5) * factor - 0.5
        return Camera(round(self.width * factor), round(self.height * factor), K, self.R,
                      self.t, self.dist)
