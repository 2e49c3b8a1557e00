"""§5.1 ribbon warping: densify a frame's ribbons with those of t ± 1, t ± 2 moved to t.

"In each time frame t, we warp ribbons from an adjacent time frame t + Δ toward the frame t and
add them into the set of hair ribbons at frame t. [...] Warping a ribbon from frame t + Δ to t
amounts to a multi-view motion-path prediction (§4.2) of each isocurve. In practice, we use
Δ ∈ {−2, −1, 1, 2}, and only warp a ribbon if all its isocurves have at least 5 intersecting
motion paths [...] comparing the closest distance between them against a small threshold value
of 2 pixels." (Xu et al. 2014, §5.1.)

Ribbons on disk (``ribbons.npz``, the §3 ribbons stage and the ``gt_ribbons`` stand-in) are a
flat set of directed isocurves: ``points (P, 3)`` world metres, ``offsets (C + 1,)`` CSR by
isocurve (root → tip order), ``ribbon (C,)`` the ribbon each isocurve belongs to,
``confidence (P,)``. :class:`RibbonSet` holds them; :func:`warp_ribbons` does the warping for
all isocurves of all neighbouring frames in one batched :func:`dynhair.predict.predict.predict_strands`
call per Δ (isocurves resampled to a fixed number of points for that), and returns the union.

Which paths "intersect" an isocurve is :func:`~dynhair.predict.targets.collect_targets`'
test: a path whose sample at t + Δ passes within ``radius`` (2 px) of the projected isocurve,
counted once per (isocurve, path) over all views, and reaching frame t. Only *motion paths*
(the :class:`~dynhair.motion.PathIndex` entries of a view) are counted: a dense flow in the
list (:class:`~dynhair.motion.flow.DenseFlow`) gives a target every ``flow_spacing`` px of
the isocurve, which would pass any isocurve longer than ~50 px (issue 28, item 2); the flow
still takes part in the prediction of the isocurves that are kept.

The visibility of a source frame's isocurves does not depend on the frame they are warped
to: with a ``cache`` dict kept over the calls of a sequence, it is computed once per source
frame instead of once per (t, Δ).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..static.ribbons import read_ribbons
from ..strands import resample_polylines

__all__ = ["RibbonSet", "WarpStats", "load_ribbons", "motion_paths_only", "save_ribbons",
           "warp_ribbons"]


@dataclass(frozen=True)
class RibbonSet:
    """Directed hair ribbons of one frame, as flat isocurves (the ``ribbons.npz`` format).

    Attributes
    ----------
    points : (P, 3) float32
        World metres, each isocurve root → tip.
    offsets : (C + 1,) int64
        CSR: isocurve ``c`` is ``points[offsets[c]:offsets[c + 1]]`` (≥ 2 points each).
    ribbon : (C,) int64
        Ribbon id of each isocurve (isocurves of one ribbon share it).
    confidence : (P,) float32
        Per-point confidence in [0, 1].
    source : (C,) int8
        Frame offset Δ the isocurve was warped from (0: the frame's own ribbons). Not
        stored by the §3 stage; :func:`save_ribbons` writes it when any Δ ≠ 0.

    Examples
    --------
    >>> r = RibbonSet.from_curves(np.zeros((2, 3, 3)) + np.arange(3)[None, :, None])
    >>> r.num_curves, r.points.shape, r.ribbon.tolist()
    (2, (6, 3), [0, 1])
    """

    points: np.ndarray
    offsets: np.ndarray
    ribbon: np.ndarray
    confidence: np.ndarray
    source: np.ndarray | None = None

    def __post_init__(self):
        p = np.asarray(self.points, np.float32).reshape(-1, 3)
        off = np.asarray(self.offsets, np.int64)
        c = len(off) - 1
        rib = np.asarray(self.ribbon, np.int64).reshape(-1)
        conf = np.asarray(self.confidence, np.float32).reshape(-1)
        src = (np.zeros(max(c, 0), np.int8) if self.source is None
               else np.asarray(self.source, np.int8).reshape(-1))
        problems = []
        if c < 0 or off[0] != 0 or off[-1] != len(p) or np.any(np.diff(off) < 0):
            problems.append(f"offsets must run 0 → P = {len(p)} non-decreasing, got "
                            f"{off[:1].tolist()}…{off[-1:].tolist()}")
        if len(rib) != max(c, 0) or len(src) != max(c, 0):
            problems.append(f"ribbon and source need one entry per isocurve ({c}), got "
                            f"{len(rib)}, {len(src)}")
        if len(conf) != len(p):
            problems.append(f"confidence needs one entry per point ({len(p)}), got {len(conf)}")
        if problems:
            raise ValueError("invalid ribbons: " + "; ".join(problems))
        for name, v in (("points", p), ("offsets", off), ("ribbon", rib), ("confidence", conf),
                        ("source", src)):
            object.__setattr__(self, name, v)

    @classmethod
    def from_curves(cls, curves, ribbon=None, confidence=None, source=None) -> RibbonSet:
        """From dense isocurves ``curves (C, K, 3)`` (each its own ribbon unless ``ribbon``)."""
        c = np.asarray(curves, np.float32)
        n, k = c.shape[:2]
        conf = np.ones((n, k), np.float32) if confidence is None else np.asarray(confidence)
        return cls(c.reshape(-1, 3), np.arange(n + 1, dtype=np.int64) * k,
                   np.arange(n) if ribbon is None else ribbon, conf.reshape(-1), source)

    @classmethod
    def empty(cls) -> RibbonSet:
        return cls(np.zeros((0, 3)), np.zeros(1, np.int64), np.zeros(0), np.zeros(0))

    @property
    def num_curves(self) -> int:
        return len(self.offsets) - 1

    @property
    def counts(self) -> np.ndarray:
        """(C,) points per isocurve."""
        return np.diff(self.offsets)

    def curve_confidence(self) -> np.ndarray:
        """(C,) mean point confidence of each isocurve."""
        c = self.counts
        idx = np.repeat(np.arange(self.num_curves), c)
        return (np.bincount(idx, self.confidence, self.num_curves)
                / np.maximum(c, 1)).astype(np.float32)

    def subset(self, keep) -> RibbonSet:
        """The isocurves where ``keep (C,) bool`` (or the given indices)."""
        keep = np.asarray(keep)
        idx = np.flatnonzero(keep) if keep.dtype == bool else keep.astype(np.int64)
        counts = self.counts[idx]
        starts = self.offsets[idx]
        take = (np.repeat(starts - np.r_[0, np.cumsum(counts)[:-1]], counts)
                + np.arange(counts.sum()))
        return RibbonSet(self.points[take], np.r_[0, np.cumsum(counts)], self.ribbon[idx],
                         self.confidence[take], self.source[idx])

    @staticmethod
    def concatenate(sets: Sequence[RibbonSet]) -> RibbonSet:
        """One set from several; ribbon ids are made unique per input set."""
        sets = [s for s in sets if s.num_curves]
        if not sets:
            return RibbonSet.empty()
        ribbons, base = [], 0
        for s in sets:
            _, r = np.unique(s.ribbon, return_inverse=True)
            ribbons.append(r + base)
            base += int(r.max()) + 1
        counts = np.concatenate([s.counts for s in sets])
        return RibbonSet(np.concatenate([s.points for s in sets]), np.r_[0, np.cumsum(counts)],
                         np.concatenate(ribbons), np.concatenate([s.confidence for s in sets]),
                         np.concatenate([s.source for s in sets]))


def load_ribbons(path) -> RibbonSet:
    """Read a ``ribbons.npz`` as a RibbonSet; the file is checked by
    :func:`dynhair.static.ribbons.read_ribbons`, and a ``source`` array (written by
    :func:`save_ribbons` for warped sets) is kept."""
    r = read_ribbons(path)
    with np.load(Path(path), allow_pickle=False) as d:
        source = d["source"] if "source" in d.files else None
    return RibbonSet(r.points, r.offsets, r.ribbon, r.confidence, source)


def save_ribbons(path, ribbons: RibbonSet) -> None:
    """Write ``ribbons`` to ``path`` (``.npz``, no pickles)."""
    arrays = {"points": ribbons.points, "offsets": ribbons.offsets, "ribbon": ribbons.ribbon,
              "confidence": ribbons.confidence}
    if np.any(ribbons.source != 0):
        arrays["source"] = ribbons.source
    np.savez_compressed(path, **arrays)


@dataclass(frozen=True)
class WarpStats:
    """What :func:`warp_ribbons` did, per Δ: isocurves tried, kept, and the seconds."""

    tried: dict
    kept: dict
    seconds: float


def motion_paths_only(path_indices):
    """``path_indices`` (``{view: [index, ...]}`` or a sequence of per-view lists) without the
    dense flows (anything with an ``advect`` method): the motion paths alone, same layout."""
    def paths(entry):
        entry = list(entry) if isinstance(entry, (list, tuple)) else [entry]
        return [i for i in entry if not hasattr(i, "advect")]

    if isinstance(path_indices, Mapping):
        return {v: paths(e) for v, e in path_indices.items()}
    return [paths(e) for e in path_indices]


def _source_curves(cache, frame: int, src: RibbonSet, points_per_curve: int, visibility):
    """The resampled isocurves of ``src`` (frame ``frame``), their per-point confidence and
    their visibility, from ``cache`` when it holds them for this very RibbonSet."""
    hit = None if cache is None else cache.get(frame)
    if hit is not None and hit[0] is src and hit[1] == points_per_curve:
        return hit[2:]
    sub = src.subset(src.counts >= 2)
    curves = resample_polylines(sub.points, sub.offsets, points_per_curve)
    conf = np.repeat(sub.curve_confidence()[:, None], points_per_curve, 1)
    vis = None if visibility is None else visibility(curves, frame)
    if cache is not None:
        cache[frame] = (src, points_per_curve, sub, curves, conf, vis)
    return sub, curves, conf, vis


def warp_ribbons(ribbons: Mapping[int, RibbonSet], t: int, cameras, path_indices,
                 params=None, deltas: Sequence[int] = (-2, -1, 1, 2), min_paths: int = 5,
                 whole_ribbon: bool = True, points_per_curve: int = 12,
                 visibility: Callable | None = None, head_motion: Callable | None = None,
                 return_stats: bool = False, count: str = "paths", cache: dict | None = None):
    """Frame ``t``'s ribbons joined by those of ``t + Δ`` warped to ``t`` (§5.1).

    Parameters
    ----------
    ribbons : mapping frame → RibbonSet
        At least frame ``t``; neighbours that are missing (sequence ends) are skipped.
    t : int
        The frame to densify.
    cameras : ``{view: Camera}`` or sequence
        As for :func:`dynhair.predict.predict.predict_strands`.
    path_indices : ``{view: PathIndex or [PathIndex, ...]}`` or sequence
        The motion paths of every view (same order as ``cameras``).
    params : PredictionParams or None
        §4.2 parameters (default :class:`~dynhair.predict.predict.PredictionParams`, whose
        ``radius`` (2 px) is the intersection threshold).
    deltas : sequence of int
        Frame offsets to warp from (paper: −2, −1, 1, 2).
    min_paths : int
        Fewest intersecting motion paths an isocurve needs (paper: 5).
    whole_ribbon : bool
        True (the paper): a ribbon is kept only if *all* its isocurves have ``min_paths``;
        False: each isocurve on its own.
    points_per_curve : int
        Isocurves are resampled to this many points (arc length) for the batched solve;
        warped isocurves are returned with this many points.
    visibility : callable or None
        ``visibility(curves (C, K, 3), frame) -> (V, C, K) bool`` (e.g.
        :func:`dynhair.geometry.visibility.strand_visibility` with the head mesh at that
        frame); None: no occlusion test.
    head_motion : callable or None
        ``head_motion(t_from, t_to) -> (R, T)`` the head's rigid motion (e.g.
        ``Capture.head_motion_between``), passed on to ``predict_strands``.
    return_stats : bool
        Also return a :class:`WarpStats`.
    count : ``"paths"`` or ``"targets"``
        What ``min_paths`` counts: the intersecting motion paths (the paper, default), or
        every target including a dense flow's samples (the filter before issue 28).
    cache : dict or None
        Kept by the caller over the frames of a sequence (``{}`` at the start): the
        resampled isocurves of each source frame and their ``visibility``, computed once
        per source frame (keyed by frame, valid while ``ribbons`` holds the same RibbonSet
        object for it; entries farther than ``max |Δ|`` from ``t`` are dropped).

    Returns
    -------
    RibbonSet
        Frame ``t``'s own isocurves (``source`` 0) then the kept warped ones (``source`` Δ,
        ``points_per_curve`` points each, with their source isocurve's mean confidence).
    WarpStats, only with ``return_stats``.

    References
    ----------
    Xu et al. 2014, §5.1 "Ribbon warping using motion paths"; §4.2 (the prediction).

    Examples
    --------
    >>> r = {0: RibbonSet.empty()}
    >>> warp_ribbons(r, 0, [], []).num_curves      # no neighbours: the frame's own ribbons
    0
    """
    import time

    from ..predict.predict import PredictionParams, collect_view_targets, predict_strands

    if t not in ribbons:
        raise KeyError(f"warp_ribbons: no ribbons for frame {t} (frames given: "
                       f"{sorted(ribbons)})")
    if count not in ("paths", "targets"):
        raise ValueError(f"count must be 'paths' or 'targets', got {count!r}")
    if min_paths < 1 or points_per_curve < 2:
        raise ValueError(f"min_paths must be >= 1 and points_per_curve >= 2, got {min_paths}, "
                         f"{points_per_curve}")
    params = params or PredictionParams()
    clock = time.perf_counter()
    own = ribbons[t]
    out = [replace(own, source=np.zeros(own.num_curves, np.int8))]
    tried, kept = {}, {}
    if cache is not None:
        reach = max([abs(int(d)) for d in deltas] or [0])
        for f in [f for f in cache if abs(f - t) > reach]:
            del cache[f]
    filter_indices = motion_paths_only(path_indices) if count == "paths" else path_indices
    for d in deltas:
        src = ribbons.get(t + int(d))
        if d == 0 or src is None or src.num_curves == 0:
            continue
        src, curves, conf, vis = _source_curves(cache, t + int(d), src, points_per_curve,
                                                visibility)
        head = None if head_motion is None else head_motion(t + int(d), t)
        # which isocurves have min_paths intersecting motion paths (cheap: the targets
        # alone), so that only the ribbons that are kept are solved for
        offsets = collect_view_targets(curves, t + int(d), t, cameras, filter_indices, vis,
                                       params)[0]
        good = np.diff(offsets) >= max(min_paths, params.min_support)
        if whole_ribbon:
            _, rib = np.unique(src.ribbon, return_inverse=True)
            bad_ribbon = np.bincount(rib, ~good, rib.max() + 1 if len(rib) else 0) > 0
            good = ~bad_ribbon[rib]
        tried[int(d)], kept[int(d)] = int(len(good)), int(good.sum())
        if good.any():
            warped, _ = predict_strands(curves[good], t + int(d), t, cameras, path_indices,
                                        None if vis is None else vis[:, good], params,
                                        head_motion=head)
            out.append(RibbonSet.from_curves(warped, src.ribbon[good], conf[good],
                                             np.full(int(good.sum()), d, np.int8)))
    result = RibbonSet.concatenate(out) if len(out) > 1 else out[0]
    if return_stats:
        return result, WarpStats(tried, kept, time.perf_counter() - clock)
    return result
