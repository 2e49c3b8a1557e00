"""How many strands §5 grows by default, and what it will cost (printed before it starts).

**The default strand count fits the capture.** The paper grows 30 000–50 000 strands from
1280×720 views. Strands far denser than the images resolve add cost and no recall: a strand
is about one pixel wide, so what the views can tell apart scales with their pixel count. The
default (``strands = 0``, :func:`default_strand_count`) is therefore the paper's 30 000 at
720p, scaled by the views' mean pixel count and never more than the scalp's roots: every root
of a paper-sized capture, 10 000 on a 640×480 rig, 2500 on the 320×240 demo or a toy capture.
``--strands N`` chooses any other count.

**The cost model** (:func:`estimate_spacetime_seconds`): §5's CPU time is a part per frame
that does not depend on the strands (the ribbon warps, the fields) and a part per
strand·frame (growing, and per EM iteration the E-step's warps and the M-step), each growing
with the views. The coefficients are measured (``dynhair bench --only strands``, BENCHMARKS.md)
and kept in :data:`COST_MODEL`; the estimate is what the CLI prints before §5 starts, so a
user can stop and pick fewer strands or frames.

Examples
--------
>>> default_strand_count(30000, [(1280, 720)] * 21)
30000
>>> default_strand_count(30000, [(640, 480)] * 21)
10000
>>> default_strand_count(4000, [(320, 240)] * 6)
2500
>>> s = estimate_spacetime_seconds(strands=2500, frames=20, views=6, em_iterations=6)
>>> s["total"] > s["per_frame"] > 0
True
"""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["PAPER_STRANDS", "PAPER_PIXELS", "COST_MODEL", "default_strand_count",
           "estimate_spacetime_seconds", "describe_cost"]

PAPER_STRANDS = 30000          # the paper's lower count, from 1280×720 views
PAPER_PIXELS = 1280 * 720

# CPU seconds on one core: per frame (independent of the strands) and per strand·frame (per EM
# iteration for the E/M part), each as a + b · views. Fitted to `dynhair bench --only
# strands_former` (25 Dec 2026, GT-made ribbons, one numba thread): 8 views at 512×384
# (2000 strands × 8 frames) 17.3 s per frame and 1.27 ms per strand·iteration, the 21-view
# blender_rig at 640×480 (500 × 3) 38.9 s and 3.07 ms. Update them when §5's cost changes.
COST_MODEL = {
    "frame_s": (4.0, 1.66),           # ribbon warps + fields, per frame
    "grow_ms": (0.01, 0.0),           # growing, per strand·frame
    "em_ms": (0.17, 0.138),           # E-step + M-step, per strand·frame and EM iteration
}


def default_strand_count(num_roots: int, sizes: Sequence[tuple[int, int]]) -> int:
    """Strands §5 grows when the user does not say: the paper's 30 000 at 1280×720, scaled
    by the views' mean pixel count, at most ``num_roots`` and at least 500 (module docstring).

    Parameters
    ----------
    num_roots : int, the scalp roots available.
    sizes : sequence of (width, height) pixels, one per view.

    Returns
    -------
    int, the number of roots to grow.
    """
    if not sizes:
        raise ValueError("default_strand_count needs the views' (width, height)")
    pixels = sum(int(w) * int(h) for w, h in sizes) / len(sizes)
    n = int(round(PAPER_STRANDS * pixels / PAPER_PIXELS / 100.0)) * 100
    return int(min(int(num_roots), max(500, n)))


def _line(key: str, views: int) -> float:
    a, b = COST_MODEL[key]
    return a + b * views


def estimate_spacetime_seconds(strands: int, frames: int, views: int,
                               em_iterations: int = 6, workers: int = 1) -> dict:
    """§5's CPU seconds from :data:`COST_MODEL`.

    Parameters
    ----------
    strands, frames, views : the run's sizes.
    em_iterations : EM iterations expected (``EMParams.min_iterations``, 6: the EM stops
        there when its frames have settled, as they did in every run measured).
    workers : processes or Dask workers sharing the frames (wall ≈ CPU / workers).

    Returns
    -------
    dict: ``per_frame`` (s, strand-independent), ``per_strand_frame_ms``, ``total`` (CPU s),
    ``wall`` (s with ``workers``).
    """
    per_sf = _line("grow_ms", views) + em_iterations * _line("em_ms", views)
    per_frame = _line("frame_s", views)
    total = frames * (per_frame + strands * per_sf / 1000.0)
    return {"per_frame": per_frame, "per_strand_frame_ms": per_sf, "total": total,
            "wall": total / max(int(workers), 1)}


def _minutes(s: float) -> str:
    return f"{s / 60:.0f} min" if s >= 90 else f"{s:.0f} s"


def describe_cost(strands: int, roots: int, frames: int, views: int, workers: int = 1,
                  chosen: bool = False) -> str:
    """One line for the CLI: what §5 will grow and about how long it takes."""
    est = estimate_spacetime_seconds(strands, frames, views, workers=workers)
    why = "as --strands asks" if chosen else "the default at these views' resolution"
    return (f"§5 will grow {strands} strands of {roots} scalp roots ({why}; --strands N to "
            f"change it) over {frames} frames in {views} views: about "
            f"{_minutes(est['total'])} of CPU, ~{_minutes(est['wall'])} on {workers} "
            f"worker{'s' if workers != 1 else ''}")
