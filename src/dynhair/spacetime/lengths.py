"""Strand length correction (§5.2): no frame's strand longer than its mean over the sequence.

Strands grown from the direction field are "as long as possible" and their length flickers
from frame to frame, because hair tips are not seen. The paper takes each dynamic strand's
*average length through the sequence* as its preferred length and trims it in every frame
where it is longer; shorter frames are left alone.

Here a strand's length in a frame is the arc length of its ``valid`` leading points; the
trim cuts the polyline at the preferred arc length, the last kept point interpolated on the
cut segment (so the trimmed strand is exactly that long), and the points past the new
``valid`` repeat it. For strands grown with a fixed step ε (all of §5.2's), the lengths are
``(valid − 1) ε`` and :func:`correct_lengths` does the same on ``valid`` alone, rounding the
preferred count of points to the nearest.

The mean is over all frames, including frames where a strand did not grow at all
(``valid = 1``, length 0): the paper's plain average. ``min_valid`` excludes such failed
frames from the mean instead.

Examples
--------
>>> correct_lengths(np.array([[10, 4], [20, 4], [30, 7]])).tolist()   # means 20 and 5
[[10, 4], [20, 4], [20, 5]]
"""

from __future__ import annotations

import numpy as np

__all__ = ["correct_lengths", "preferred_lengths", "strand_lengths", "trim_strands"]


def _checked(positions, valid) -> tuple[np.ndarray, np.ndarray]:
    """(positions (..., N, K, 3) float64, valid (..., N) int64), checked against each other."""
    p = np.asarray(positions, np.float64)
    if p.ndim < 3 or p.shape[-1] != 3:
        raise ValueError(f"positions must be (..., N, K, 3), got {p.shape}")
    v = np.asarray(valid).astype(np.int64)
    if v.shape != p.shape[:-2]:
        raise ValueError(f"valid {v.shape} must be positions' leading shape {p.shape[:-2]}")
    return p, v


def strand_lengths(positions, valid) -> np.ndarray:
    """Arc length of each strand's valid part.

    Parameters
    ----------
    positions : (..., N, K, 3) float array
        Dense strands, metres (e.g. one frame ``(N, K, 3)`` or a sequence ``(T, N, K, 3)``).
    valid : (..., N) int array
        Leading points that are real.

    Returns
    -------
    (..., N) float64
        Metres.

    Examples
    --------
    >>> s = np.array([[[0, 0, 0], [1, 0, 0], [1, 1, 0], [1, 1, 0]]], float)
    >>> strand_lengths(s, [3]).tolist()
    [2.0]
    """
    p, v = _checked(positions, valid)
    seg = np.linalg.norm(np.diff(p, axis=-2), axis=-1)              # (..., N, K-1)
    inside = np.arange(p.shape[-2] - 1) < (v[..., None] - 1)
    return np.where(inside, seg, 0.0).sum(-1)


def preferred_lengths(lengths, *, min_valid=None, valid=None) -> np.ndarray:
    """Each strand's mean length over the sequence (its preferred length).

    Parameters
    ----------
    lengths : (T, N) float array
        Per-frame lengths (metres, or point counts).
    min_valid : int, optional
        Average only over frames where ``valid >= min_valid`` (needs ``valid``); a strand
        with no such frame gets 0.
    valid : (T, N) int array, optional
        The valid counts, for ``min_valid``.

    Returns
    -------
    (N,) float64
    """
    lg = np.asarray(lengths, np.float64)
    if lg.ndim != 2:
        raise ValueError(f"lengths must be (T, N), got {lg.shape}")
    if min_valid is None:
        return lg.mean(0)
    if valid is None:
        raise ValueError("min_valid needs valid (T, N)")
    use = np.asarray(valid) >= min_valid
    cnt = use.sum(0)
    return np.where(cnt > 0, np.where(use, lg, 0.0).sum(0) / np.maximum(cnt, 1), 0.0)


def correct_lengths(valid, *, min_valid=None) -> np.ndarray:
    """Length correction of fixed-step strands on their valid counts alone (§5.2).

    Parameters
    ----------
    valid : (T, N) int array
        Points per strand per frame, grown with one fixed step (length = ``(valid − 1) ε``).
    min_valid : int, optional
        Leave frames with fewer points out of the mean (see :func:`preferred_lengths`).

    Returns
    -------
    (T, N) int16
        ``min(valid, round(mean(valid − 1)) + 1)``: frames longer than the mean trimmed to it.

    References
    ----------
    Xu et al. 2014 §5.2 "Strand length correction".
    """
    v = np.asarray(valid)
    if v.ndim != 2:
        raise ValueError(f"valid must be (T, N), got {v.shape}")
    v = v.astype(np.int64)
    pref = preferred_lengths(v - 1, min_valid=None if min_valid is None else min_valid - 1,
                             valid=None if min_valid is None else v - 1)
    keep = np.floor(pref + 0.5).astype(np.int64) + 1
    return np.minimum(v, keep[None]).astype(np.int16)


def trim_strands(positions, valid, max_length) -> tuple[np.ndarray, np.ndarray]:
    """Cut every strand at ``max_length`` of arc length (nothing changes where shorter).

    Parameters
    ----------
    positions : (..., N, K, 3) float array
        Dense strands, metres; one frame ``(N, K, 3)`` or a sequence ``(T, N, K, 3)``.
    valid : (..., N) int array
        Leading points that are real.
    max_length : (N,) float array
        Preferred length of each strand, metres (:func:`preferred_lengths` of
        :func:`strand_lengths`), broadcast over the leading axes.

    Returns
    -------
    positions : (..., N, K, 3) float32
        Trimmed strands, a new array: the last kept point lies exactly ``max_length`` along
        the strand, the points after it repeat it.
    valid : (..., N) int16
        New valid counts.

    Examples
    --------
    >>> s = np.array([[[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]]], np.float32)
    >>> p, v = trim_strands(s, [4], [1.5])
    >>> p[0, :, 0].tolist(), v.tolist()
    ([0.0, 1.0, 1.5, 1.5], [3])

    References
    ----------
    Xu et al. 2014 §5.2 "Strand length correction".
    """
    p, v = _checked(positions, valid)
    k = p.shape[-2]
    lmax = np.broadcast_to(np.asarray(max_length, np.float64), v.shape)
    seg = np.linalg.norm(np.diff(p, axis=-2), axis=-1)
    seg = np.where(np.arange(k - 1) < (v[..., None] - 1), seg, 0.0)
    cum = np.concatenate([np.zeros(v.shape + (1,)), np.cumsum(seg, -1)], -1)   # (..., N, K)
    total = cum[..., -1]
    cut = total > lmax + 1e-12
    # First point index whose arc length reaches lmax (≥ 1 where cut).
    j = np.minimum((cum < lmax[..., None]).sum(-1), k - 1)
    j = np.maximum(j, 1)
    c0 = np.take_along_axis(cum, (j - 1)[..., None], -1)[..., 0]
    c1 = np.take_along_axis(cum, j[..., None], -1)[..., 0]
    w = np.where(c1 > c0, (lmax - c0) / np.where(c1 > c0, c1 - c0, 1.0), 0.0)
    pa = np.take_along_axis(p, (j - 1)[..., None, None], -2)[..., 0, :]
    pb = np.take_along_axis(p, j[..., None, None], -2)[..., 0, :]
    end = pa + np.clip(w, 0, 1)[..., None] * (pb - pa)
    end = np.where((lmax > 0)[..., None], end, p[..., 0, :])
    new_valid = np.where(cut, np.where(lmax > 0, j + 1, 1), v)
    out = p.copy()
    idx = np.arange(k)
    tail = cut[..., None] & (idx >= (new_valid - 1)[..., None])
    out = np.where(tail[..., None], end[..., None, :], out)
    return out.astype(np.float32), new_valid.astype(np.int16)
