"""The §3 directed ribbons against ground truth, a picture of them, and their bench.

Per frame (:func:`score_ribbons`), with :func:`dynhair.evaluate.geometry.precision_recall`
(GT strands resampled every millimetre, tangents root → tip):

- precision / recall / F1 at 2 mm / 20°, 3 mm / 30°, 4 mm / 40°, tangents unsigned;
- precision at 3 mm / 30° with signed tangents (is the direction of growth right?);
- recall at 3 mm / 30° of the GT points that two or more views see (the hair the images can
  locate);
- the share of the matched ribbon length (unsigned match at 3 mm / 30°) whose direction agrees
  with the nearest matching GT point's;
- the same unsigned scores for the oriented points before linking, side by side.

:func:`dynhair.stages.ribbons.evaluate_run_ribbons` does it for the frames of a run (``dynhair evaluate CAPTURE RUN
--ribbons``); :func:`ribbons_bench` builds the ribbons from GT stand-in points
(:func:`dynhair.synth.hair_points.standin_hair_points`) on a list of captures: the ceiling the
linking and direction steps reach with ideal MVS points.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from .geometry import THRESHOLDS, polyline_tangents, precision_recall

__all__ = ["dense_gt", "direction_right_share", "draw_ribbons", "format_ribbons_table",
           "gt_frame", "ribbon_figure", "ribbons_bench", "score_ribbons"]


def dense_gt(strands, visibility=None, spacing_m: float = 0.001, min_views: int = 2):
    """GT strands resampled along their length, with tangents and the two-view mask.

    Parameters
    ----------
    strands : (N, K, 3) float
        GT strands of one frame, world metres, root → tip.
    visibility : (V, N, K) bool, optional
        Which GT points each view sees.
    spacing_m : float
        Largest spacing of the resampled points, metres (at most half the smallest distance
        threshold, so recall is not underestimated).
    min_views : int
        Views that must see a point for it to count as located.

    Returns
    -------
    points : (G, 3) float64; tangents : (G, 3) float64 unit, root → tip;
    located : (G,) bool, seen by ``min_views`` or more views (all True without visibility).

    Examples
    --------
    >>> s = np.array([[[0, 0, 0], [0, 0, -0.01]]])
    >>> p, t, seen = dense_gt(s)
    >>> len(p), t[0].tolist(), bool(seen.all())
    (11, [0.0, 0.0, -1.0], True)
    """
    s = np.asarray(strands, np.float64)
    if s.ndim != 3 or s.shape[2] != 3 or s.shape[1] < 2:
        raise ValueError(f"GT strands must be (N, K >= 2, 3) world metres, got {s.shape}")
    n, k = s.shape[:2]
    seg = s[:, 1:] - s[:, :-1]
    seg_len = np.linalg.norm(seg, axis=2).reshape(-1)
    count = np.maximum(1, np.ceil(seg_len / spacing_m)).astype(np.int64)
    seg_id = np.repeat(np.arange(len(seg_len)), count)
    start = np.repeat(np.cumsum(count) - count, count)
    frac = (np.arange(len(seg_id)) - start) / count[seg_id]
    a = s[:, :-1].reshape(-1, 3)[seg_id]
    p = a + frac[:, None] * seg.reshape(-1, 3)[seg_id]
    # the strand's last vertex closes it
    p = np.concatenate([p, s[:, -1]])
    last_seg = np.arange(n) * (k - 1) + (k - 2)
    seg_id = np.concatenate([seg_id, last_seg])
    frac = np.concatenate([frac, np.ones(n)])
    t = seg.reshape(-1, 3)[seg_id]
    t = t / np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)
    if visibility is None:
        return p, t, np.ones(len(p), bool)
    vis = np.asarray(visibility, bool)
    if vis.shape[1:] != (n, k):
        raise ValueError(f"visibility must be (V, {n}, {k}) for these strands, got {vis.shape}")
    views = vis.sum(0).reshape(-1)
    strand, j = seg_id // (k - 1), seg_id % (k - 1)
    nearest = strand * k + j + (frac > 0.5)
    return p, t, views[nearest] >= min_views


def _vertex_lengths(points, offsets):
    """(P,) length each vertex stands for: half of each adjacent segment."""
    p = np.asarray(points, np.float64)
    if len(p) == 0:
        return np.zeros(0)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    inside = np.ones(len(seg), bool)
    o = np.asarray(offsets)
    cut = o[1:-1]
    inside[cut[(cut > 0) & (cut < len(p))] - 1] = False
    seg = np.where(inside, seg, 0.0)
    w = np.zeros(len(p))
    w[:-1] += 0.5 * seg
    w[1:] += 0.5 * seg
    return w


def direction_right_share(points, tangents, lengths, gt_points, gt_tangents,
                          dist_m: float = 0.003, angle_deg: float = 30.0) -> tuple[float, float]:
    """Share of the matched length whose direction agrees with the ground truth.

    Parameters
    ----------
    points, tangents : (P, 3) float, directed vertices and their tangents (root → tip).
    lengths : (P,) float, length each vertex stands for, metres.
    gt_points, gt_tangents : (G, 3) float, GT points and tangents (root → tip).
    dist_m, angle_deg : unsigned match thresholds.

    Returns
    -------
    share : float in [0, 1] (NaN when nothing matches); matched_m : float, matched length.
    """
    if len(points) == 0 or len(gt_points) == 0:
        return float("nan"), 0.0
    tree = cKDTree(gt_points)
    k = min(16, len(gt_points))
    d, j = tree.query(points, k=k, distance_upper_bound=dist_m, workers=-1)
    d, j = d.reshape(len(points), k), j.reshape(len(points), k)
    valid = j < len(gt_points)
    dot = np.einsum("pkc,pc->pk", gt_tangents[np.where(valid, j, 0)], tangents)
    ok = valid & (np.abs(dot) >= np.cos(np.deg2rad(angle_deg)))
    first = np.argmax(ok, axis=1)                      # nearest compatible (sorted by distance)
    matched = ok.any(1)
    right = dot[np.arange(len(points)), first] > 0
    total = float(lengths[matched].sum())
    if total <= 0:
        return float("nan"), 0.0
    return float(lengths[matched & right].sum() / total), total


def _one_way(src_p, src_t, dst_p, dst_t, dist_m, angle_deg, signed=False) -> float:
    """Share of src points matched by a dst point: the precision half of
    :func:`dynhair.evaluate.geometry.precision_recall` alone (its recall half skipped)."""
    if len(src_p) == 0:
        return 0.0
    return precision_recall(src_p, src_t, dst_p, dst_t, dist_m=dist_m, angle_deg=angle_deg,
                            signed=signed, gt_weight=np.zeros(len(dst_p), bool)).precision


def score_ribbons(ribbons, gt_strands, gt_visibility=None, points=None, *,
                  max_samples: int = 20000, seed: int = 0) -> dict:
    """Scores of one frame's directed ribbons (and, optionally, its points) against the GT.

    Parameters
    ----------
    ribbons : dynhair.static.ribbons.Ribbons
        Directed ribbons of the frame.
    gt_strands : (N, K, 3) float
        GT strands of the frame, world metres.
    gt_visibility : (V, N, K) bool, optional
        GT visibility per view (for the two-view recall).
    points : dynhair.static.points.OrientedPoints, optional
        The oriented points the ribbons were built from.
    max_samples : int
        Precision is estimated on at most this many reconstructed points and recall on at
        most this many GT points, drawn at random (seeded): dense GT against a dense cloud
        makes hundreds of candidate pairs per point; 20 000 samples give about ±0.4 %.
    seed : int
        Seed of that draw.

    Returns
    -------
    dict
        ``ribbons``: {``"p@2mm"``, ``"r@2mm"``, ``"f1@2mm"``, … for 2, 3, 4 mm; ``signed_p@3mm``,
        ``located_r@3mm``, ``direction_right``, ``matched_m``, ``curves``, ``ribbons``,
        ``length_m``, ``num``}; ``points`` (if given): the unsigned scores,
        ``located_r@3mm`` and ``num``.

    Examples
    --------
    >>> from dynhair.static.ribbons import Ribbons
    >>> z = np.linspace(0, -0.05, 26)
    >>> gt = np.stack([np.zeros(26), np.zeros(26), z], 1)[None]
    >>> s = score_ribbons(Ribbons(gt[0][::-1], [0, 26], [0], np.ones(26)), gt)
    >>> s["ribbons"]["p@3mm"], s["ribbons"]["signed_p@3mm"], s["ribbons"]["direction_right"]
    (1.0, 0.0, 0.0)
    """
    gp, gt_t, located = dense_gt(gt_strands, gt_visibility)
    rng = np.random.default_rng(seed)

    def pick(n):
        return np.sort(rng.choice(n, max_samples, replace=False)) if n > max_samples else np.arange(n)

    g_all = pick(len(gp))
    loc_idx = np.flatnonzero(located)
    g_loc = loc_idx[pick(len(loc_idx))]

    def scores(p, t):
        p = np.asarray(p, np.float64)
        t = np.asarray(t, np.float64)
        sub = pick(len(p))
        row = {}
        for dist, ang in THRESHOLDS:
            prec = _one_way(p[sub], t[sub], gp, gt_t, dist, ang)
            rec = _one_way(gp[g_all], gt_t[g_all], p, t, dist, ang)
            mm = f"{dist * 1000:g}mm"
            row.update({f"p@{mm}": prec, f"r@{mm}": rec,
                        f"f1@{mm}": 2 * prec * rec / (prec + rec) if prec + rec > 0 else 0.0})
        row["located_r@3mm"] = _one_way(gp[g_loc], gt_t[g_loc], p, t, 0.003, 30.0)
        row["num"] = int(len(p))
        return row, sub

    tang = polyline_tangents(ribbons.points, ribbons.offsets)
    row, sub = scores(ribbons.points, tang)
    row["signed_p@3mm"] = _one_way(ribbons.points[sub], tang[sub], gp, gt_t, 0.003, 30.0,
                                   signed=True)
    lengths = _vertex_lengths(ribbons.points, ribbons.offsets)
    share, matched = direction_right_share(ribbons.points, tang, lengths, gp, gt_t)
    row.update({"direction_right": share, "matched_m": matched, "curves": int(ribbons.num_curves),
                "ribbons": int(ribbons.num_ribbons) if ribbons.num_curves else 0,
                "length_m": float(lengths.sum())})
    out = {"ribbons": row}
    if points is not None:
        out["points"] = scores(points.points, points.tangents)[0]
    return out


def gt_frame(capture, frame: int):
    """(GT strands (N, K, 3), visibility (V, N, K)) of one frame of a capture with GT."""
    from .motion_eval import load_view_visibility

    strands = capture.load_ground_truth(frame, frame + 1)[0]
    vis = np.stack([load_view_visibility(capture, v, [frame], strands[None])[0]
                    for v in capture.view_names])
    return strands, vis


def format_ribbons_table(rows: list[dict], name: str = "") -> str:
    """Markdown table of :func:`score_ribbons` / :func:`ribbons_bench` rows (P / R at each
    threshold, unsigned; the points before linking on the row above their ribbons)."""
    lines = ["| capture | frame | what | P / R 2mm | P / R 3mm | P / R 4mm | F1 3mm | "
             "signed P 3mm | 2-view R 3mm | direction right | curves / ribbons | s |",
             "|" + "---|" * 12]
    for r in rows:
        for what in ("points", "ribbons"):
            d = r.get(what)
            if d is None:
                continue
            cells = [str(r.get("capture", name)), str(r["frame"]), f"{what} ({d['num']})"]
            cells += [f"{d[f'p@{mm}']:.3f} / {d[f'r@{mm}']:.3f}" for mm in ("2mm", "3mm", "4mm")]
            cells.append(f"{d['f1@3mm']:.3f}")
            if what == "ribbons":
                cells += [f"{d['signed_p@3mm']:.3f}", f"{d['located_r@3mm']:.3f}",
                          f"{d['direction_right']:.3f}", f"{d['curves']} / {d['ribbons']}",
                          f"{r['seconds']:.1f}" if "seconds" in r else ""]
            else:
                cells += ["", f"{d['located_r@3mm']:.3f}", "", "", ""]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def ribbons_bench(captures, frames=(0,), config=None, seed: int = 0, max_strands=None) -> list[dict]:
    """Ribbons from GT stand-in points on each capture: the ceiling of linking and direction.

    Parameters
    ----------
    captures : dict of name → capture path (with GT), or a sequence of paths.
    frames : frames to score in each capture.
    config : dynhair.static.direction.RibbonsConfig (default config when None).
    seed : seed of the stand-in points.
    max_strands : keep only every n-th GT strand so that at most this many remain (None: all).

    Returns
    -------
    list of dict rows: ``capture``, ``frame``, ``seconds`` (linking + direction), ``info``
    (:func:`dynhair.static.direction.build_ribbons`'s), ``ribbons`` and ``points`` scores.
    """
    from ..capture import load_capture
    from ..static.direction import RibbonsConfig, build_ribbons
    from ..synth.hair_points import standin_hair_points

    config = RibbonsConfig() if config is None else config
    if not isinstance(captures, dict):
        captures = {Path(c).name: c for c in captures}
    rows = []
    for name, path in captures.items():
        cap = load_capture(path)
        cams = [cap.view(v).camera for v in cap.view_names]
        roots_head = cap.head.scalp_points.astype(np.float64)
        for f in frames:
            strands, vis = gt_frame(cap, int(f))
            if max_strands is not None and len(strands) > max_strands:
                step = int(np.ceil(len(strands) / max_strands))
                strands, vis = strands[::step], vis[:, ::step]
            pts = standin_hair_points(strands, vis, cams, seed=seed + int(f))
            R, t = cap.head_pose(int(f))
            roots = roots_head @ R.T + t
            head = cap.head.vertices.astype(np.float64) @ R.T + t
            start = time.perf_counter()
            rib, info = build_ribbons(pts, roots, head, config)
            seconds = time.perf_counter() - start
            rows.append({"capture": name, "frame": int(f), "seconds": seconds, "info": info,
                         **score_ribbons(rib, strands, vis, pts)})
    return rows


def draw_ribbons(image, camera, ribbons, thickness: int = 1) -> np.ndarray:
    """Ribbons drawn over an image, each isocurve red at its root → yellow at its tip (Fig. 3).

    Parameters
    ----------
    image : (H, W, 3) uint8 RGB (or (H, W) grey)
        The input frame of the view.
    camera : dynhair.capture.Camera
        That view's camera.
    ribbons : dynhair.static.ribbons.Ribbons
        Directed ribbons of the frame.
    thickness : int
        Line width in pixels.

    Returns
    -------
    (H, W, 3) uint8 RGB, a darkened copy of the image with the ribbons on it.

    Examples
    --------
    >>> from dynhair.capture import Camera
    >>> from dynhair.static.ribbons import Ribbons
    >>> cam = Camera.look_at([0, -0.5, 0], [0, 0, 0], [0, 0, 1], 64, 48, 40.0)
    >>> line = np.stack([np.linspace(-0.02, 0.02, 9), np.zeros(9), np.zeros(9)], 1)
    >>> img = draw_ribbons(np.zeros((48, 64, 3), np.uint8), cam, Ribbons(line, [0, 9], [0], np.ones(9)))
    >>> img[24].max(0).tolist()    # red throughout, green rising from root to tip
    [255, 255, 0]
    """
    img = np.asarray(image)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    if img.ndim != 3 or img.shape[2] < 3:
        raise ValueError(f"image must be (H, W, 3) RGB or (H, W) grey, got {img.shape}")
    if img.dtype != np.uint8:
        img = np.clip(np.asarray(img, np.float64) * (255 if img.max() <= 1 else 1), 0, 255)
    out = (img[..., :3].astype(np.float32) * 0.5).astype(np.uint8)
    h, w = out.shape[:2]
    p, o = ribbons.points, ribbons.offsets
    if len(p) < 2:
        return out
    uv, z = camera.project(p)
    cid = np.repeat(np.arange(len(o) - 1), np.diff(o))
    # parameter along each curve: 0 at the root, 1 at the tip
    pos = np.arange(len(p)) - o[:-1][cid]
    span = np.maximum(np.diff(o)[cid] - 1, 1)
    s = pos / span
    seg = np.flatnonzero(cid[1:] == cid[:-1])
    seg = seg[(z[seg] > 0) & (z[seg + 1] > 0)]
    a, b = uv[seg], uv[seg + 1]
    n = np.clip(np.ceil(np.linalg.norm(b - a, axis=1) * 2).astype(np.int64) + 1, 2, 4 * (w + h))
    sid = np.repeat(np.arange(len(seg)), n)
    f = (np.arange(len(sid)) - np.repeat(np.cumsum(n) - n, n)) / (n[sid] - 1)
    q = a[sid] + f[:, None] * (b - a)[sid]
    t = s[seg][sid] + f * (s[seg + 1] - s[seg])[sid]
    depth = z[seg][sid]
    order = np.argsort(-depth, kind="stable")          # far first, near drawn last
    q, t = q[order], t[order]
    colour = np.stack([np.full(len(t), 255.0), 255.0 * t, np.zeros(len(t))], 1).astype(np.uint8)
    r = max(int(thickness), 1)
    for dy in range(-(r // 2), r - r // 2):
        for dx in range(-(r // 2), r - r // 2):
            x = np.round(q[:, 0]).astype(np.int64) + dx
            y = np.round(q[:, 1]).astype(np.int64) + dy
            ok = (x >= 0) & (x < w) & (y >= 0) & (y < h)
            out[y[ok], x[ok]] = colour[ok]
    return out


def ribbon_figure(capture, ribbons, frame: int, view: str | None = None,
                  out=None) -> np.ndarray:
    """Fig. 3-style picture of one frame's ribbons over an input view, optionally as PNG.

    Parameters
    ----------
    capture : Capture (or its path).
    ribbons : :class:`dynhair.static.ribbons.Ribbons` of that frame.
    frame : int, the frame.
    view : view name (default: the first view).
    out : path of a PNG to write, optional.

    Returns
    -------
    (H, W, 3) uint8 RGB.
    """
    from ..capture import load_capture

    cap = load_capture(capture) if isinstance(capture, (str, Path)) else capture
    view = cap.view_names[0] if view is None else view
    v = cap.view(view)
    picture = draw_ribbons(v.source.read(int(frame)), v.camera, ribbons, thickness=1)
    if out is not None:
        from PIL import Image

        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Image.fromarray(picture).save(out)
    return picture
