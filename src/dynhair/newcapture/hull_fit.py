"""How well a head mesh fits a capture: skin outline ↔ mesh, where both speak.

Two figures, from at most 8 views of one frame:

* **skin outline → mesh** (mm, median and 90th pct): per view, the outline of the
  foreground (:func:`~.head_fit.foreground_mask`) where it is skin — not hair (the hair
  masks, :data:`HAIR_MARGIN_M` of margin) and not the board card (its quad from
  ``chessboard.corners_head``, projected) — and where the mesh is: within
  :data:`RIM_WINDOW_MM` of its projected silhouette and, for a mesh cut open at the neck,
  on the head's side of the cut (the body below is not in the mesh). Each such pixel's
  distance to the boundary of the mesh's silhouette, in mm at the head's depth. Those rays
  graze the real head (or body, if the mesh has one), so a true mesh reads about a pixel;
  one too small, too big or misplaced reads more.
* **face/neck vertices outside the hull** (%): per non-scalp vertex of the head (a ball
  round the scalp, :func:`head_region`: no shoulders), how
  far (mm at its depth) its projection falls outside the foreground in the worst view; the
  share beyond :data:`OUTSIDE_MM` is the mesh sticking out of the visual hull (too big or
  misplaced). It needs no skin and still speaks when hair hides every outline.

A voxel hull of the skin silhouettes was tried first and dropped: with 6 views it bulges
over the chin and neck, and read 9.5 mm median for the demo's true head against 5.8–11 mm
for heads moved by 1 cm (``docs/head_fit.md``).

:func:`hull_fit` measures from images and masks; :func:`capture_hull_fit` from a capture
(``dynhair info``): the frame of the painted masks, at most ``max_views`` views spread round
the head (the painted ones first), the hair of the others from the classifier trained on
the painted masks, scored near the outline only (:func:`hair_near_outline`). Measured on
the test captures: ``docs/head_fit.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..capture.head import Head

RIM_WINDOW_MM = 20.0    # outline pixels farther than this from the mesh's silhouette are not its
OUTSIDE_MM = 3.0        # a vertex this far outside the foreground sticks out
HAIR_MARGIN_M = 0.006   # skin this close to hair is not trusted (hair strands at the rim)
NECK_MARGIN_M = 0.005   # hull voxels this far past the neck cut are the body's
HEAD_RADIUS = 2.8       # the head: within this many scalp radii of the scalp's centroid
MIN_RIM_PIXELS = 30    # fewer skin-bounded voxels than this: no hull → mesh figure


@dataclass(frozen=True)
class HullFit:
    """rim_to_mesh_mm : (N,) distances of the skin-bounded hull voxels to the mesh;
    mesh_outside_mm : (M,) per non-scalp vertex, mm outside the foreground (0 inside);
    views : views used; mm_per_px : the views' median pixel size at the head (the
    outline distance's resolution: a perfect fit reads about one pixel)."""

    rim_to_mesh_mm: np.ndarray
    mesh_outside_mm: np.ndarray
    views: int
    mm_per_px: float = float("nan")

    @property
    def outside_share(self) -> float:
        """Share of the non-scalp vertices more than :data:`OUTSIDE_MM` outside the hull."""
        m = self.mesh_outside_mm
        return float(np.mean(m > OUTSIDE_MM)) if len(m) else 0.0

    def line(self) -> str:
        """One line for ``dynhair info``."""
        d = self.rim_to_mesh_mm
        if len(d) >= MIN_RIM_PIXELS:
            near = (f"skin outline → mesh {np.median(d):.1f} mm median, "
                    f"{np.percentile(d, 90):.1f} mm 90th pct ({len(d)} px of "
                    f"{self.mm_per_px:.1f} mm)")
        else:
            near = f"skin outline → mesh: too little skin outline ({len(d)} px; hair hides it)"
        return (f"{near}; {100 * self.outside_share:.0f} % of {len(self.mesh_outside_mm)} "
                f"face/neck vertices > {OUTSIDE_MM:.0f} mm outside the hull ({self.views} views)")


def spread_views(cameras, centre, k: int, start=(0,)) -> list[int]:
    """Indices of at most ``k`` cameras whose directions from ``centre`` ((3,) world m)
    are spread out (farthest-point sampling on the unit sphere from the cameras ``start``),
    sorted."""
    d = np.array([c.center - centre for c in cameras], np.float64)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    chosen = list(dict.fromkeys(int(i) for i in start))[:k] or [0]
    gap = np.min(1 - d @ d[chosen].T, axis=1)
    while len(chosen) < min(k, len(cameras)):
        i = int(np.argmax(gap))
        chosen.append(i)
        gap = np.minimum(gap, 1 - d @ d[i])
    return sorted(chosen)


def board_card_quad(corners, inner_corners, margin_squares: float = 2.0) -> np.ndarray:
    """(4, 3) world corners of the board card: the inner-corner grid ``corners``
    ((cols·rows, 3), row-major as ``chessboard.corners_head``) grown by ``margin_squares``
    squares on every side (one square of outer squares, the card's white border).

    >>> grid = np.array([[x * 0.01, y * 0.01, 0] for y in range(2) for x in range(3)])
    >>> board_card_quad(grid, (3, 2), margin_squares=1.0).round(3).tolist()
    [[-0.01, -0.01, 0.0], [0.03, -0.01, 0.0], [0.03, 0.02, 0.0], [-0.01, 0.02, 0.0]]
    """
    c = np.asarray(corners, np.float64)
    cols, rows = (int(n) for n in inner_corners)
    ex = (c[cols - 1] - c[0]) / (cols - 1)
    ey = (c[-cols] - c[0]) / (rows - 1)
    m = margin_squares
    return np.array([c[0] - m * ex - m * ey, c[cols - 1] + m * ex - m * ey,
                     c[-1] + m * ex + m * ey, c[-cols] - m * ex + m * ey])


def neck_cut(head: Head) -> tuple[np.ndarray, np.ndarray] | None:
    """The mesh's neck cut as a plane ``(point (3,), normal (3,))``, the normal toward the
    head: its open boundary, or else its largest flat cap (coplanar triangles, ≥ 1 % of the
    area; the template's). None when it has neither (a closed, round mesh)."""
    V, F = head.vertices.astype(np.float64), head.faces
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    edges, count = np.unique(e, axis=0, return_counts=True)
    b = np.unique(edges[count == 1])
    if len(b) >= 3:
        p0 = V[b].mean(0)
        n = np.linalg.svd(V[b] - p0)[2][-1]
    else:
        T = V[F]
        cross = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
        area = np.linalg.norm(cross, axis=1) / 2
        ok = area > 0
        normal = cross[ok] / (2 * area[ok, None])
        centroid = T[ok].mean(1)
        key = np.concatenate([np.round(normal / 0.02), np.round(
            np.sum(normal * centroid, 1, keepdims=True) / 0.001)], 1)
        groups, inverse = np.unique(key, axis=0, return_inverse=True)
        weight = np.bincount(inverse.ravel(), area[ok], len(groups))
        g = int(np.argmax(weight))
        if weight[g] < 0.01 * area.sum() or np.sum(inverse.ravel() == g) < 20:
            return None
        sel = inverse.ravel() == g
        p0 = np.average(centroid[sel], axis=0, weights=area[ok][sel])
        n = np.average(normal[sel], axis=0, weights=area[ok][sel])
        n /= np.linalg.norm(n)
    if (V.mean(0) - p0) @ n < 0:
        n = -n
    return p0, n


def head_region(head: Head) -> tuple[np.ndarray, float]:
    """The head part of a mesh that may carry shoulders: ``(centre (3,), radius)``, a ball
    of :data:`HEAD_RADIUS` times the scalp's median radius about its centroid (on the
    template it reaches the chin and the neck; the shoulders are outside)."""
    S = head.vertices[head.scalp_vertices].astype(np.float64)
    c = S.mean(0)
    return c, HEAD_RADIUS * float(np.median(np.linalg.norm(S - c, axis=1)))


def _skin_and_background(fg, hair, board_px, margin_px):
    """Per view: skin (H, W) bool (foreground farther than ``margin_px`` from hair and the
    board card) and the pixel distance to the background (H, W) float32."""
    hair = np.zeros_like(fg) if hair is None else np.asarray(hair, bool)
    other = hair.astype(np.uint8)
    if board_px is not None:
        cv2.fillConvexPoly(other, np.round(board_px).astype(np.int32), 1)
    skin = fg & (cv2.distanceTransform(1 - other, cv2.DIST_L2, 5) > margin_px)
    to_background = cv2.distanceTransform(fg.astype(np.uint8), cv2.DIST_L2, 5)
    return skin, to_background


def _silhouette_distance_px(cam, head: Head, shape) -> np.ndarray:
    """(H, W) float32 pixel distance to the boundary of the mesh's silhouette (both sides)."""
    uv, _ = cam.project(head.vertices.astype(np.float64))
    mask = np.zeros(shape, np.uint8)
    cv2.fillPoly(mask, list(np.round(uv[head.faces] * 4).astype(np.int32)), 1,
                 lineType=cv2.LINE_8, shift=2)
    return np.maximum(cv2.distanceTransform(1 - mask, cv2.DIST_L2, 5),
                      cv2.distanceTransform(mask, cv2.DIST_L2, 5))


def hull_fit(cameras, foregrounds, hair_masks, head: Head, board_quad=None) -> HullFit:
    """The fit measure (module docstring) of ``head`` (world metres) in these views.

    cameras : V Cameras; foregrounds : V (H, W) bool (not backdrop); hair_masks : V (H, W)
    bool or None (no hair known: all foreground is skin); board_quad : (4, 3) world metres,
    the board card (:func:`board_card_quad`) or None.
    """
    centre, radius = head_region(head)
    cut = neck_cut(head)
    rim_mm, views, px_mm = [], [], []
    for cam, fg, hair in zip(cameras, foregrounds, hair_masks):
        fg = np.asarray(fg, bool)
        depth = float(cam.world_to_camera(centre[None])[0, 2])
        mm_per_px = depth / cam.K[0, 0] * 1000.0
        px_mm.append(mm_per_px)
        bq = None if board_quad is None else cam.project(np.asarray(board_quad))[0]
        skin, to_bg = _skin_and_background(fg, hair, bq, HAIR_MARGIN_M * 1000.0 / mm_per_px)
        views.append((cam, fg))
        rim = skin & (to_bg <= 1.0)
        rim[:2], rim[-2:], rim[:, :2], rim[:, -2:] = False, False, False, False
        ys, xs = np.nonzero(rim)
        keep = np.ones(len(xs), bool)
        if cut is not None and len(xs):   # the rim pixel's ray at the head's depth
            xn = cv2.undistortPoints(np.stack([xs, ys], 1).astype(np.float64)[:, None],
                                     cam.K, cam.dist).reshape(-1, 2)
            X = (np.concatenate([xn, np.ones((len(xn), 1))], 1) * depth - cam.t) @ cam.R
            keep = (X - cut[0]) @ cut[1] > -NECK_MARGIN_M
        d = _silhouette_distance_px(cam, head, fg.shape)[ys[keep], xs[keep]] * mm_per_px
        rim_mm.append(d[d <= RIM_WINDOW_MM])
    return HullFit(np.concatenate(rim_mm) if rim_mm else np.zeros(0),
                   _mesh_outside_mm(head, views, cut, centre, radius), len(views),
                   float(np.median(px_mm)) if px_mm else float("nan"))


def _mesh_outside_mm(head: Head, views, cut, centre, radius) -> np.ndarray:
    """Per non-scalp vertex of the head region (away from the neck cut): mm outside the
    foreground, worst view."""
    P = head.vertices.astype(np.float64)
    keep = np.linalg.norm(P - centre, axis=1) < radius
    keep[head.scalp_vertices] = False
    if cut is not None:
        keep &= (P - cut[0]) @ cut[1] > 2 * NECK_MARGIN_M
    P = P[keep]
    worst = np.zeros(len(P))
    for cam, fg in views:
        outside = cv2.distanceTransform((~fg).astype(np.uint8), cv2.DIST_L2, 5)
        uv, z = cam.project(P)
        x, y = np.round(uv[:, 0]).astype(int), np.round(uv[:, 1]).astype(int)
        ok = (z > 0) & (x >= 0) & (y >= 0) & (x < fg.shape[1]) & (y < fg.shape[0])
        mm = np.zeros(len(P))
        mm[ok] = outside[y[ok], x[ok]] * z[ok] / cam.K[0, 0] * 1000.0
        worst = np.maximum(worst, mm)
    return worst


@dataclass(frozen=True)
class FitViews:
    """What :func:`hull_fit` reads of a capture, to score several meshes at one cost.

    cameras : V Cameras; foregrounds, hair : V (H, W) bool; board_quad : (4, 3) world m or
    None; head : the capture's own head in the world at that frame.
    """

    cameras: list
    foregrounds: list
    hair: list
    board_quad: np.ndarray | None
    head: Head

    def fit(self, head: Head | None = None) -> HullFit:
        """:func:`hull_fit` of ``head`` (world metres; default the capture's own)."""
        return hull_fit(self.cameras, self.foregrounds, self.hair,
                        self.head if head is None else head, self.board_quad)


def capture_hull_fit(cap, max_views: int = 8, frame: int | None = None) -> HullFit | None:
    """:func:`hull_fit` of a loaded capture's head (:func:`capture_fit_views`); None when
    the capture has no painted masks."""
    views = capture_fit_views(cap, max_views, frame)
    return None if views is None else views.fit()


def capture_fit_views(cap, max_views: int = 8, frame: int | None = None) -> FitViews | None:
    """The views :func:`capture_hull_fit` scores: ``frame`` (default the first painted
    frame), at most ``max_views`` views spread round the head (the painted views of that
    frame first). Hair: the painted masks where painted, else the hair classifier trained
    on all painted masks. None when the capture has no painted masks (skin is unknown).
    """
    from ..capture.format import read_mask
    from ..capture.head import head_to_world
    from .head_fit import foreground_mask

    painted = {(v, f): p for v, frames in cap.masks.items() for f, p in frames.items()}
    if not painted:
        return None
    frame = min(f for _, f in painted) if frame is None else int(frame)
    R, t = cap.head_pose(frame)
    head = Head(head_to_world(cap.head.vertices, R, t), cap.head.faces, cap.head.scalp_vertices)
    names = cap.view_names
    cams = [cap.view(n).camera for n in names]
    chosen = spread_views(cams, head.vertices.mean(0), max_views,
                          [i for i, n in enumerate(names) if (n, frame) in painted])
    images = [cap.view(names[i]).source.read(frame) for i in chosen]
    hair = [read_mask(painted[(names[i], frame)]) if (names[i], frame) in painted else None
            for i in chosen]
    foregrounds = [foreground_mask(im) for im in images]
    if any(h is None for h in hair):
        from dynhair.preprocess.background import train_hair_classifier

        training = [(cap.view(v).source.read(f), read_mask(p)) for (v, f), p in painted.items()]
        clf = train_hair_classifier([im for im, _ in training], [m for _, m in training])
        hair = [h if h is not None else hair_near_outline(im, fg, clf)
                for im, fg, h in zip(images, foregrounds, hair)]
    quad = None
    if cap.chessboard is not None:
        corners = head_to_world(np.asarray(cap.chessboard["corners_head"], np.float64), R, t)
        quad = board_card_quad(corners, cap.chessboard["inner_corners"])
    return FitViews([cams[i] for i in chosen], foregrounds, hair, quad, head)


def hair_near_outline(image, foreground, clf, band_px: int = 16) -> np.ndarray:
    """(H, W) bool hair mask from the classifier ``clf`` (:func:`~dynhair.preprocess.
    background.train_hair_classifier`), scored only on the foreground within ``band_px``
    of the background (all :func:`hull_fit` looks at; a tenth of the pixels)."""
    from dynhair.preprocess.background import pixel_features

    fg = np.asarray(foreground, bool)
    band = fg & (cv2.distanceTransform(fg.astype(np.uint8), cv2.DIST_L2, 5) <= band_px)
    f = pixel_features(image, clf.texture, clf.texture_sigma)[band].astype(np.float64)
    hair = np.zeros(fg.shape, bool)
    if len(f):
        prior = np.log(clf.prior_hair) - np.log1p(-clf.prior_hair)
        hair[band] = clf.hair.score_samples(f) - clf.background.score_samples(f) + prior > 0
    return hair


def head_fit_line(cap, max_views: int = 8) -> str | None:
    """One line on how well the capture's head fits its images, for ``dynhair info``:
    :func:`capture_hull_fit` (skin outline → mesh distance, and the share of the
    face/neck vertices outside the foreground) over at most ``max_views`` views of the
    painted frame. None when the capture has no painted masks."""
    fit = capture_hull_fit(cap, max_views)
    return None if fit is None else fit.line()
