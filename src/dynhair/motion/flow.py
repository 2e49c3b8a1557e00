"""Dense optical flow (OpenCV DIS) as a source of §4.2 targets, beside the motion paths.

On path-traced hair with motion blur and a fast head shake (``blender_shake``) DIS flow
predicts where a visible strand point goes better than the traced paths do, and the
prediction built on it beats the one built on the paths (docs/DESIGN.md, "Dense flow as a
§4.2 target source", has the figures). :class:`DenseFlow` wraps one view's frames: it
computes the DIS flow of each ordered pair of consecutive frames once, on demand, and
*advects* points through them (:func:`chain_flows`, chained for |Δ| > 1, backward flows for
Δ < 0). :func:`dynhair.predict.targets.collect_targets` takes it in the list of a view's
path indexes: each visible part of a projected strand is then sampled every ``spacing`` px
and each sample's target at t′ is where the flow takes it.

* :func:`to_grey` — (H, W, 3) uint8 RGB → (H, W) uint8 luma (what OpenCV's flows take).
* :func:`make_dis`, :func:`dis_flow` — one DIS flow field between two grey frames.
* :func:`chain_flows` — advect points through consecutive flows (numba).

Example
-------
>>> import numpy as np
>>> flows = np.zeros((3, 8, 10, 2), np.float32); flows[..., 0] = 1.5   # 1.5 px/frame to the right
>>> chain_flows(flows, np.array([[2.0, 3.0]], np.float32))[0].tolist()
[[3.5, 3.0], [5.0, 3.0], [6.5, 3.0]]
"""

from __future__ import annotations

import os
import threading
from collections import OrderedDict
from pathlib import Path

import numba
import numpy as np

__all__ = ["DenseFlow", "chain_flows", "dis_flow", "make_dis", "to_grey"]


def to_grey(frame) -> np.ndarray:
    """RGB (or grey) frame → (H, W) uint8 grey (ITU-R 601 luma, as ``cv2.COLOR_RGB2GRAY``).

    Parameters
    ----------
    frame : (H, W, 3) uint8 RGB or (H, W) uint8.
    """
    import cv2

    frame = np.asarray(frame)
    if frame.dtype != np.uint8:
        raise ValueError(f"frames must be uint8 (as FrameSource.read returns), got {frame.dtype}")
    if frame.ndim == 2:
        return frame
    if frame.ndim != 3 or frame.shape[2] != 3:
        raise ValueError(f"frame must be (H, W, 3) RGB or (H, W) grey, got {frame.shape}")
    return cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY)


def make_dis(preset: str = "medium"):
    """A ``cv2.DISOpticalFlow`` with one of OpenCV's presets."""
    import cv2

    presets = {"ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
               "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
               "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM}
    if preset not in presets:
        raise ValueError(f"DIS preset {preset!r}: use one of {sorted(presets)}")
    return cv2.DISOpticalFlow_create(presets[preset])


def dis_flow(prev, nxt, preset: str = "medium", dis=None) -> np.ndarray:
    """Dense DIS flow (Kroeger et al. 2016) from ``prev`` to ``nxt``.

    Parameters
    ----------
    prev, nxt : (H, W) uint8 grey frames.
    preset : ``"ultrafast"``, ``"fast"`` or ``"medium"`` (OpenCV presets).
    dis : an existing ``cv2.DISOpticalFlow`` to reuse (saves its set-up per call).

    Returns
    -------
    (H, W, 2) float32, pixels: ``prev[y, x]`` moves to ``(x, y) + flow[y, x]``.
    """
    dis = dis if dis is not None else make_dis(preset)
    return dis.calc(check_grey(prev), check_grey(nxt), None)


def check_grey(img) -> np.ndarray:
    """``img`` as a contiguous (H, W) uint8 array, or a ValueError saying what it is."""
    img = np.asarray(img)
    if img.ndim != 2 or img.dtype != np.uint8:
        raise ValueError(f"flow needs (H, W) uint8 grey frames (see to_grey), got "
                         f"{img.shape} {img.dtype}")
    return np.ascontiguousarray(img)


def chain_flows(flows, points) -> np.ndarray:
    """Advect points through consecutive flows with bilinear lookup.

    Parameters
    ----------
    flows : (D, H, W, 2) float32, flow ``d`` maps frame ``t + d`` to ``t + d + 1`` (or, for
        a backward chain, ``t − d`` to ``t − d − 1``).
    points : (P, 2) float, pixel positions ``(x, y)`` in frame ``t``.

    Returns
    -------
    (P, D, 2) float32: row ``d`` is the predicted position after step ``d + 1``; NaN from
    the step where the point leaves the image (``[-0.5, W - 0.5) × [-0.5, H - 0.5)``) on.
    """
    flows = np.asarray(flows, np.float32)
    pts = np.asarray(points, np.float32)
    if flows.ndim != 4 or flows.shape[3] != 2:
        raise ValueError(f"flows must be (D, H, W, 2), got {flows.shape}")
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"points must be (P, 2) pixels, got {pts.shape}")
    return _chain(flows, pts)


@numba.njit(parallel=True, cache=True)
def _chain(flows, pts):
    d_steps, h, w = flows.shape[0], flows.shape[1], flows.shape[2]
    out = np.full((pts.shape[0], d_steps, 2), np.nan, np.float32)
    for i in numba.prange(pts.shape[0]):
        x, y = pts[i, 0], pts[i, 1]
        for d in range(d_steps):
            if not (x >= -0.5 and x < w - 0.5 and y >= -0.5 and y < h - 0.5):
                break  # also stops on NaN
            # bilinear with clamped neighbours (pixel centres at integer coordinates)
            xc = min(max(x, 0.0), w - 1.0)
            yc = min(max(y, 0.0), h - 1.0)
            x0 = min(int(np.floor(xc)), w - 2) if w > 1 else 0
            y0 = min(int(np.floor(yc)), h - 2) if h > 1 else 0
            x1 = min(x0 + 1, w - 1)
            y1 = min(y0 + 1, h - 1)
            fx, fy = xc - x0, yc - y0
            w00, w01 = (1 - fy) * (1 - fx), (1 - fy) * fx
            w10, w11 = fy * (1 - fx), fy * fx
            vx = (w00 * flows[d, y0, x0, 0] + w01 * flows[d, y0, x1, 0]
                  + w10 * flows[d, y1, x0, 0] + w11 * flows[d, y1, x1, 0])
            vy = (w00 * flows[d, y0, x0, 1] + w01 * flows[d, y0, x1, 1]
                  + w10 * flows[d, y1, x0, 1] + w11 * flows[d, y1, x1, 1])
            x, y = x + vx, y + vy
            if not (x >= -0.5 and x < w - 0.5 and y >= -0.5 and y < h - 0.5):
                break
            out[i, d, 0] = x
            out[i, d, 1] = y
    return out


class DenseFlow:
    """DIS flows of one view, a §4.2 target source (:mod:`dynhair.predict.targets`).

    Parameters
    ----------
    source : the view's FrameSource (``read(t)`` → (H, W, 3) uint8), or None with ``flows``.
    preset : DIS preset (``"medium"``, as the evaluation's DIS baseline).
    max_cached : flow fields kept in memory (least recently used dropped; each is
        H × W × 8 bytes: 7.4 MB at 720p, so 16 take 118 MB a view), and as many grey frames.
    flows : optional ``{(t, t ± 1): (H, W, 2) float32}`` given flows (tests, or flows
        computed elsewhere); pairs not given are computed from ``source``.
    cache_dir : folder or None. Given, every flow field computed is also written there
        (``<preset>_<t>_<t'>.npz``, float16, written to a temporary name and renamed, so
        that a reader never sees half a file), and a pair found there is read instead of
        computed: later EM passes, and other processes sharing the folder, compute each
        pair once. One folder per view (the file names do not say which view). With a
        cache folder the flows are always float16-rounded (also when just computed), so
        the targets are the same whether a pair was computed or read.

    Each ordered pair of consecutive frames is computed at most once while it stays cached
    (``t → t + 1`` for Δ > 0, ``t → t − 1`` for Δ < 0: DIS is not symmetric).
    """

    direction = "flow"

    def __init__(self, source=None, preset: str = "medium", max_cached: int = 16, flows=None,
                 cache_dir=None):
        self.source, self.preset, self.max_cached = source, preset, int(max_cached)
        self._given = dict(flows or {})
        self._flows: OrderedDict = OrderedDict()
        self._grey: OrderedDict = OrderedDict()
        self._dis = None
        self.cache_dir = None if cache_dir is None else Path(cache_dir)
        if self.cache_dir is not None:
            self.cache_dir.mkdir(parents=True, exist_ok=True)
        self.computed = 0                       # flow fields computed so far
        self.read = 0                           # flow fields read from cache_dir so far
        # one flow at a time: §5's frame items share a view's DenseFlow between the
        # executor's threads, and neither OpenCV's DIS object nor a video decoder may be
        # used by two threads at once (two did: a segfault in the demo)
        self._lock = threading.Lock()

    def _cache_path(self, key) -> Path:
        return self.cache_dir / f"{self.preset}_{key[0]:06d}_{key[1]:06d}.npz"

    def _read_cached(self, key) -> np.ndarray | None:
        """The stored flow of ``key`` as float32, or None when there is none (or it is
        unreadable: a file from an interrupted writer is recomputed and replaced)."""
        path = self._cache_path(key)
        if not path.exists():
            return None
        try:
            with np.load(path, allow_pickle=False) as d:
                f = d["flow"]
        except (OSError, ValueError, KeyError):
            return None
        if f.ndim != 3 or f.shape[2] != 2:
            return None
        self.read += 1
        return f.astype(np.float32)

    def _write_cached(self, key, flow16: np.ndarray) -> None:
        path = self._cache_path(key)
        # a name of this writer's own: other processes *and* other threads' DenseFlows
        # (§5's items keep one per thread) may write the same pair at the same moment
        tmp = path.with_name(f".{path.stem}.{os.getpid()}.{threading.get_ident()}.tmp.npz")
        np.savez(tmp, flow=flow16)
        os.replace(tmp, path)

    def _cache(self, store: OrderedDict, key, value):
        store[key] = value
        store.move_to_end(key)
        while len(store) > self.max_cached:
            store.popitem(last=False)
        return value

    def _grey_frame(self, t: int) -> np.ndarray:
        if t in self._grey:
            self._grey.move_to_end(t)
            return self._grey[t]
        if self.source is None:
            raise ValueError(f"no flow given for a pair with frame {t} and no frame source")
        return self._cache(self._grey, t, to_grey(self.source.read(int(t))))

    def flow(self, t: int, t_next: int) -> np.ndarray:
        """(H, W, 2) float32 flow from frame ``t`` to ``t_next`` (= t ± 1)."""
        key = (int(t), int(t_next))
        if abs(key[1] - key[0]) != 1:
            raise ValueError(f"flow between consecutive frames only, got {key}")
        if key in self._given:
            return self._given[key]
        with self._lock:
            return self._flow(key)

    def _flow(self, key) -> np.ndarray:
        if key in self._flows:
            self._flows.move_to_end(key)
            return self._flows[key]
        f = None if self.cache_dir is None else self._read_cached(key)
        if f is None:
            if self._dis is None:
                self._dis = make_dis(self.preset)
            f = dis_flow(self._grey_frame(key[0]), self._grey_frame(key[1]), dis=self._dis)
            self.computed += 1
            if self.cache_dir is not None:
                f16 = f.astype(np.float16)
                self._write_cached(key, f16)
                f = f16.astype(np.float32)
        return self._cache(self._flows, key, f)

    def advect(self, points, t: int, t_prime: int) -> np.ndarray:
        """Where the flows take image points of frame ``t`` at frame ``t_prime``.

        Parameters
        ----------
        points : (P, 2) float pixels at t.
        t, t_prime : int frames (t′ < t: backward flows).

        Returns
        -------
        (P, 2) float64 pixels at t′; NaN where a point leaves the image on the way.
        """
        pts = np.asarray(points, np.float64).reshape(-1, 2)
        if int(t_prime) == int(t) or not len(pts):
            return pts.copy()
        step = 1 if t_prime > t else -1
        flows = np.stack([self.flow(f, f + step) for f in range(int(t), int(t_prime), step)])
        return chain_flows(flows, pts.astype(np.float32))[:, -1].astype(np.float64)
