"""Place the template head (:mod:`.template_head`) in a capture's world: rigid + uniform scale.

Two measurements place it, in this order:

1. **The chessboard on the face** (a view or more finds it in the first frame): the
   template's own board (:func:`~.template_head.board_on_template`) is put where the
   detected corners say (PnP, refined over every view that finds it; no scale: the board
   is the same size on both). The board's 180° ambiguity is settled by the rig's up
   direction (the mean of the cameras' up axes).
2. **The silhouettes** (optional, off by default: measured worse, below): per view, the
   foreground (everything that is not the backdrop, :func:`foreground_mask`) minus the
   hair gives the *rim*, the foreground's outline where it is skin or board, not hair.
   Rays through rim pixels graze the head (that is where the visual hull's surface touches
   it); the template's silhouette must reach every rim pixel near it and must not leave the
   foreground. :func:`fit_to_silhouettes` minimises both (truncated squares, mm) over
   scale, rotation and translation, from step 1's pose.

``dynhair info`` prints the fit's quality by the :mod:`.hull_fit` measure (skin outline
near the head only, board card and neck cut excluded, and the mesh's face/neck vertices
outside the foreground).

Measured (``/tmp/head/measure.py`` in the issue-31 report): on the synthetic ``demo``
capture the board alone puts the template 1.0 mm (median) from the GT head, the silhouette
refinement 6.7 mm (scale 1.06): the thin layer of hair lying on the scalp, which the hair
classifier takes for skin, makes the rim a few mm outside the head all over the crown. So
:func:`fit_template_head` uses the board alone unless asked. Cost: about 1 s per view
(board detection at two scales; the foreground model with the silhouettes).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from ..capture.camera import Camera
from ..capture.head import Head
from .template_head import TemplateHead, board_on_template, template_head, transform_head

RIM_TRUNCATION_MM = 10.0   # rim pixels farther than this from the silhouette are not head
MAX_FIT_WIDTH = 400        # images are downsampled to at most this width for the fit


# ----------------------------------------------------------------------------- foreground
def foreground_mask(image, band: float = 0.04, components: int = 3) -> np.ndarray:
    """Everything that is not the backdrop: (H, W) bool.

    The backdrop's colours are learnt from the image's top edge and the upper half of its
    side edges (a band ``band`` of the image size wide, which must show backdrop only: frame
    the rig so the head never touches the top of a view) by a Gaussian mixture in Lab; a
    pixel is foreground where it is less likely under it than 99.9 % of the band. The mask
    is opened, its small components dropped and its holes filled.

    image : (H, W, 3) uint8 RGB.
    """
    from sklearn.mixture import GaussianMixture

    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ValueError(f"image must be (H, W, 3) uint8 RGB, got {img.shape} {img.dtype}")
    H, W = img.shape[:2]
    lab = cv2.cvtColor(cv2.GaussianBlur(img, (3, 3), 0).astype(np.float32) / 255,
                       cv2.COLOR_RGB2Lab).reshape(-1, 3)
    b = max(2, int(round(band * min(H, W))))
    in_band = np.zeros((H, W), bool)
    in_band[:b] = True
    in_band[: H // 2, :b] = True
    in_band[: H // 2, -b:] = True
    sample = lab[in_band.ravel()]
    sample = sample[np.random.default_rng(0).permutation(len(sample))[:5000]]
    gmm = GaussianMixture(components, covariance_type="full", reg_covar=0.5,
                          random_state=0).fit(sample)
    threshold = np.percentile(gmm.score_samples(sample), 0.1) - 2.0
    fg = (gmm.score_samples(lab) < threshold).reshape(H, W).astype(np.uint8)
    fg = cv2.morphologyEx(fg, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    n, lab_img, stats, _ = cv2.connectedComponentsWithStats(fg, connectivity=8)
    if n <= 1:
        return np.zeros((H, W), bool)
    areas = stats[1:, cv2.CC_STAT_AREA]
    keep = np.zeros(n, bool)
    keep[1:] = areas >= 0.05 * areas.max()
    fg = keep[lab_img]
    n, lab_img, stats, _ = cv2.connectedComponentsWithStats((~fg).astype(np.uint8), connectivity=4)
    border = np.unique(np.concatenate([lab_img[0], lab_img[-1], lab_img[:, 0], lab_img[:, -1]]))
    hole = np.ones(n, bool)
    hole[border] = False
    return fg | hole[lab_img]


# ----------------------------------------------------------------------------- the board
def rig_up(cameras: list[Camera]) -> np.ndarray:
    """(3,) unit world 'up' of the rig: the mean of the cameras' up axes (−y of each camera)."""
    up = -np.mean([c.R[1] for c in cameras], axis=0)
    return up / np.linalg.norm(up)


def board_pose(cameras: list[Camera], images: list, inner_corners, square: float,
               up=None) -> tuple[np.ndarray, np.ndarray, float, int] | None:
    """Template → world rigid pose that puts the template's board (:func:`~.template_head.
    board_on_template`) where the chessboard is in one frame of every view.

    Each view that finds the board (:func:`~dynhair.preprocess.head_tracking.detect_chessboard`)
    gives a PnP pose for both corner orders (the board's 180° turn); the order that keeps the
    template's z axis closest to the rig's ``up`` (default :func:`rig_up`) wins, and the pose
    is refined over every such view (robust reprojection least squares).

    Returns ``(R (3, 3), t (3,), rms_px, views)`` or None when no view finds the board.
    """
    from dynhair.preprocess.head_tracking import _head_to_world, detect_chessboard, refine_pose

    tpl = board_on_template(inner_corners, square)
    up = rig_up(cameras) if up is None else np.asarray(up, np.float64)
    observations, poses = {}, []
    for i, (cam, img) in enumerate(zip(cameras, images)):
        c = detect_chessboard(img, tuple(int(n) for n in inner_corners), scales=(1.0, 2.0))
        if c is None:
            continue
        best = None
        for order in (c, c[::-1]):
            ok, rvec, tvec = cv2.solvePnP(tpl, order.astype(np.float64), cam.K, cam.dist,
                                          flags=cv2.SOLVEPNP_IPPE)
            if ok:
                R, t = _head_to_world(rvec, tvec, cam)
                if best is None or R[:, 2] @ up > best[1][:, 2] @ up:
                    best = (order, R, t)
        if best is not None:
            observations[i] = best[0]
            poses.append(best[1:])
    if not observations:
        return None
    R, t, rms = refine_pose(observations, cameras, tpl, *poses[0])
    return R, t, rms, len(observations)


# ----------------------------------------------------------------------------- silhouettes
@dataclass
class _ViewData:
    """One view's fit data at a downsampled resolution (factor ``k``)."""

    camera: Camera
    k: int
    shape: tuple
    rim: np.ndarray            # (N, 2) int pixel (x, y) of rim pixels, downsampled
    outside_dt: np.ndarray     # (h, w) float32 px distance to the foreground (0 inside)
    mm_per_px: float = 1.0
    extra: dict = field(default_factory=dict)


def _view_data(camera: Camera, foreground, hair, centre) -> _ViewData:
    fg = np.asarray(foreground, bool)
    hair = np.zeros_like(fg) if hair is None else np.asarray(hair, bool)
    k = max(1, int(np.ceil(fg.shape[1] / MAX_FIT_WIDTH)))
    if k > 1:
        h, w = fg.shape[0] // k, fg.shape[1] // k
        fg = cv2.resize(fg[:h * k, :w * k].astype(np.uint8), (w, h), interpolation=cv2.INTER_AREA) > 0
        hair = cv2.resize(hair[:h * k, :w * k].astype(np.uint8), (w, h),
                          interpolation=cv2.INTER_AREA) > 0
    f8 = fg.astype(np.uint8)
    edge = fg & (cv2.erode(f8, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE) == 0)
    edge &= cv2.dilate(hair.astype(np.uint8), np.ones((5, 5), np.uint8)) == 0
    edge[:2], edge[-2:], edge[:, :2], edge[:, -2:] = False, False, False, False
    ys, xs = np.nonzero(edge)
    dt = cv2.distanceTransform((~fg).astype(np.uint8), cv2.DIST_L2, 5)
    depth = float(camera.world_to_camera(np.asarray(centre, np.float64)[None])[0, 2])
    return _ViewData(camera, k, fg.shape, np.stack([xs, ys], 1), dt,
                     depth / float(camera.K[0, 0]) * k * 1000.0)


def _project(view: _ViewData, X):
    uv, _ = view.camera.project(X)
    return (uv + 0.5) / view.k - 0.5


def _silhouette_dt(view: _ViewData, verts, faces) -> np.ndarray:
    """Pixel distance to the mesh's silhouette (0 inside it), downsampled view."""
    uv = _project(view, verts)
    mask = np.zeros(view.shape, np.uint8)
    tri = np.round(uv[faces] * 4).astype(np.int32)    # 2 bits of sub-pixel precision
    cv2.fillPoly(mask, list(tri), 1, lineType=cv2.LINE_8, shift=2)
    return cv2.distanceTransform(1 - mask, cv2.DIST_L2, 5)


def _lookup(img, uv):
    x = np.clip(np.round(uv[:, 0]).astype(int), 0, img.shape[1] - 1)
    y = np.clip(np.round(uv[:, 1]).astype(int), 0, img.shape[0] - 1)
    return img[y, x]


def _cost(views, template: TemplateHead, scale, R, t, tau=RIM_TRUNCATION_MM):
    head = template.head
    V = scale * (head.vertices.astype(np.float64) @ R.T) + t
    total = 0.0
    for view in views:
        sil = _silhouette_dt(view, V, head.faces)
        rim = np.minimum(sil[view.rim[:, 1], view.rim[:, 0]] * view.mm_per_px, tau)
        out = np.minimum(_lookup(view.outside_dt, _project(view, V[template.head_part]))
                         * view.mm_per_px, tau)
        total += (np.mean(rim ** 2) if len(rim) else 0.0) + np.mean(out ** 2)
    return total / len(views)


def fit_to_silhouettes(template: TemplateHead, cameras, foregrounds, hair_masks, scale0, R0, t0,
                       rotate: bool = True, max_evals: int = 600):
    """Refine ``X = scale · R @ X_template + t`` against the silhouettes (module docstring).

    cameras : V cameras; foregrounds, hair_masks : V (H, W) bool (hair None: no hair);
    scale0, R0 (3, 3), t0 (3,) : the starting pose. rotate : also refine the rotation
    (else scale and translation only).

    Returns ``(scale, R, t)``.
    """
    centre = np.asarray(t0, np.float64)
    views = [_view_data(c, f, h, centre) for c, f, h in zip(cameras, foregrounds, hair_masks)]
    R0 = np.asarray(R0, np.float64)
    units = np.array([0.02, 0.03, 0.03, 0.03, 0.004, 0.004, 0.004])  # log-scale, rad, m

    def unpack(x):
        x = x * units
        return scale0 * np.exp(x[0]), Rotation.from_rotvec(x[1:4]).as_matrix() @ R0, t0 + x[4:]

    def f(x):
        if not rotate:
            x = np.concatenate([x[:1], np.zeros(3), x[1:]])
        # R turns about the template's origin, the cranium centre
        return _cost(views, template, *unpack(x))

    n = 7 if rotate else 4
    res = minimize(f, np.zeros(n), method="Powell",
                   options={"xtol": 0.05, "ftol": 1e-4, "maxfev": max_evals})
    x = res.x if rotate else np.concatenate([res.x[:1], np.zeros(3), res.x[1:]])
    return unpack(x)


def _board_pose_or_raise(cameras, images, board):
    pose = board_pose(cameras, images, board["inner_corners"], float(board["square"]))
    if pose is None:
        c, r = board["inner_corners"]
        raise ValueError(f"no {c}×{r} chessboard found in any view of the first frame: check "
                         "the board's size (inner corners, not squares) and that hair does "
                         "not hide it there")
    return pose


def board_corners_world(cameras, images, board) -> np.ndarray:
    """(cols·rows, 3) world metres of the chessboard's inner corners in one frame of every
    view (``board`` as in :func:`fit_template_head`); ValueError when no view finds it."""
    R, t = _board_pose_or_raise(cameras, images, board)[:2]
    return board_on_template(board["inner_corners"], board["square"]) @ R.T + t


# ----------------------------------------------------------------------------- the whole fit
@dataclass(frozen=True)
class HeadFit:
    """A placed template. head : the placed mesh (world metres); scale, R (3, 3), t (3,) :
    ``X = scale · R @ X_template + t``; method : ``"board"``, ``"board+silhouettes"``;
    board_views : views that found the board; board_corners : (M, 3) world metres, the
    board's inner corners (``corners_head`` when head coordinates are the world)."""

    head: Head
    scale: float
    R: np.ndarray
    t: np.ndarray
    method: str
    board_views: int
    board_corners: np.ndarray


def fit_template_head(cameras, images, hair_masks=None, board=None, silhouettes: bool = False,
                      template: TemplateHead | None = None) -> HeadFit:
    """Place the template head in the world of ``cameras`` from one frame of every view.

    Parameters
    ----------
    cameras : V Cameras; images : V (H, W, 3) uint8 RGB, the same frame in every view.
    hair_masks : V (H, W) bool hair masks of those images (None entries or None: the
        silhouette step is skipped, the hair's outline is not the head's).
    board : ``{"inner_corners": [c, r], "square": m}``, the chessboard on the face.
    silhouettes : also run the silhouette refinement (needs hair masks; see the module
        docstring for why it is off by default).

    Raises
    ------
    ValueError when the board is not found in ≥ 2 views (the placement needs it).
    """
    template = template or template_head()
    if board is None:
        raise ValueError("placing the template head needs the chessboard on the face "
                         "(--board COLSxROWS --square M); without one, give a head mesh "
                         "(--head head.obj --scalp scalp.json)")
    pose = _board_pose_or_raise(cameras, images, board)
    R, t = pose[:2]
    corners = board_on_template(board["inner_corners"], board["square"]) @ R.T + t
    scale, method = 1.0, "board"
    hair = list(hair_masks) if hair_masks is not None else [None] * len(cameras)
    if silhouettes and any(h is not None for h in hair):
        use = [i for i, h in enumerate(hair) if h is not None]
        scale, R, t = fit_to_silhouettes(template, [cameras[i] for i in use],
                                         [foreground_mask(images[i]) for i in use],
                                         [hair[i] for i in use], scale, R, t)
        method = "board+silhouettes"
    head = transform_head(template.head, scale, R, t)
    return HeadFit(head, float(scale), R, t, method, pose[3], corners)
