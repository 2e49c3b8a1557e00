"""What a calibration says about itself: per camera reprojection RMS, sightings, and the
views weakly tied to the rest of the rig.

A view is **weakly connected** when it shares fewer than ``min_shared`` frames with all
the other views together (frames where it and at least one other view saw the board):
its pose then rests on a few board poses, and one bad sighting moves it. Record more
frames with the board between it and its neighbours.
"""

from __future__ import annotations

import numpy as np

MIN_SHARED = 8


def camera_report(names, sightings_per_view, frames_looked, shared: np.ndarray,
                  shared_with_others, rms_per_view, min_shared: int = MIN_SHARED) -> dict:
    """The per-camera table.

    Parameters
    ----------
    names : view names; sightings_per_view : (V,) frames with the board found.
    frames_looked : (V,) frames examined.
    shared : (V, V) shared frames of each pair (:func:`~.poses.view_graph`).
    shared_with_others : (V,) frames of each view that some other view saw too.
    rms_per_view : (V,) reprojection RMS in pixels.
    min_shared : below this many frames shared with the others, a view is weak.

    Returns
    -------
    ``{"views": [{"name", "frames_looked", "sightings", "shared_with_others",
    "best_link": [name, frames], "rms_px", "weak"}], "weak": [names], "rms_px": overall}``.
    """
    V = len(names)
    rows = []
    for v in range(V):
        others = [u for u in range(V) if u != v]
        best = max(others, key=lambda u: shared[v, u]) if others else v
        rows.append({"name": names[v], "frames_looked": int(frames_looked[v]),
                     "sightings": int(sightings_per_view[v]),
                     "shared_with_others": int(shared_with_others[v]),
                     "best_link": [names[best], int(shared[v, best])],
                     "rms_px": round(float(rms_per_view[v]), 4)})
        rows[-1]["weak"] = rows[-1]["shared_with_others"] < min_shared
    return {"views": rows, "weak": [r["name"] for r in rows if r["weak"]]}


def format_report(report: dict) -> str:
    """The per-camera table as text (what ``dynhair calibrate`` prints)."""
    lines = [f"{'view':<10} {'sightings':>9} {'edge-on':>7} {'looked':>7} {'shared':>7} "
             f"{'best link':<16} {'RMS px':>7}"]
    for r in report["views"]:
        link = f"{r['best_link'][0]} ({r['best_link'][1]})"
        lines.append(f"{r['name']:<10} {r['sightings']:>9} {r.get('grazing', 0):>7} "
                     f"{r['frames_looked']:>7} {r['shared_with_others']:>7} {link:<16} "
                     f"{r['rms_px']:>7.3f}"
                     + ("  weak" if r["weak"] else ""))
    lines.append("sightings: frames used; edge-on: frames left out, the board seen more than "
                 f"{report.get('max_view_angle_deg', 90):g}° off face-on; shared: used frames "
                 "some other view saw too")
    lines.append(f"all: RMS {report['rms_px']:.3f} px over {report['corners']} corners "
                 f"({report['outliers']} outliers left out; {report['rms_all_px']:.3f} px with "
                 f"them), {report['frames']} board poses; world = the board in frame "
                 f"{report['world_frame']}")
    if report["weak"]:
        lines.append(f"weakly connected (< {MIN_SHARED} frames shared with the other views): "
                     + ", ".join(report["weak"]) + " — record more frames with the board "
                     "between these views and their neighbours")
    return "\n".join(lines)
