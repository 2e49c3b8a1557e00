"""The §3 sections of ``dynhair bench``: directed ribbons from the images and what each §3 step
costs, and the depth ladder.

* :func:`ribbons_section` (``--only ribbons``): ``dynhair run`` up to the ``ribbons`` stage, one
  frame, on the synthetic standard and wind captures (12 views × 640×480; the standard one also
  with either stereo cost term alone) and on the Cycles captures (``blender_dev``,
  ``blender_shake``: 6 views; ``blender_rig``: 21 views, the paper's rig), scored against GT;
  the ceiling of linking and direction on GT stand-in points; CPU seconds per view·frame of each
  §3 stage from the run's manifests (each item's own thread; one numba thread per item).
* :func:`depth_ladder_section` (``--only depth_ladder``, ~25 CPU minutes): the per-view depth
  designs of :mod:`dynhair.evaluate.depth_ladder` against the GT surface.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

#: the §3 stages whose CPU seconds the ribbons section reports, and their column names
STATIC_STAGES = {"hair_orientation": "orientation", "hair_depth": "depth (stereo + lift)",
                 "hair_points": "fusion", "ribbons": "ribbons (linking, direction)"}


def _row(*cells) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def static_cpu_row(run, views: int) -> list[float]:
    """CPU seconds per view·frame of each :data:`STATIC_STAGES` stage of a run and their sum
    (:func:`dynhair.evaluate.static_speed.section3_cost` over the frames its ribbons ran)."""
    from .evaluate.static_speed import section3_cost

    path = Path(run) / "ribbons" / "manifest.json"
    frames = len(json.loads(path.read_text()).get("items", {})) if path.is_file() else 1
    cost = section3_cost(run, views, max(frames, 1))
    return [*(cost[s] for s in STATIC_STAGES), cost["total"]]


def _mean_scores(scored: list[dict], kind: str) -> dict | None:
    r = [s[kind] for s in scored if s.get(kind)]
    if not r:
        return None
    return {k: float(np.mean([x[k] for x in r])) for k in r[0] if isinstance(r[0][k], float)}


def ribbons_section(work: Path, synth: dict, blender: dict, quick: bool = False) -> list[str]:
    """§3 from the images against GT, its ceiling, and its CPU seconds per step.

    ``synth``: name → synthetic capture (``standard`` gets the two cost ablations too);
    ``blender``: name → Cycles capture. Every capture runs its first frame only."""
    from .capture import load_capture
    from .evaluate.ribbons import ribbons_bench
    from .stages import run_stages
    from .stages.preprocess import preprocess_stages
    from .stages.ribbons import evaluate_run_ribbons, ribbons_stages
    from .stages.static import HairOrientationConfig, mvs_stages
    from .static.mvs import MVSParams

    captures = {**synth, **blender}
    runs = [(name, cap, None) for name, cap in captures.items()]
    if "standard" in synth:
        runs[1:1] = [("standard, orientation term only", synth["standard"], 1.0),
                     ("standard, photometric term only", synth["standard"], 0.0)]
    rows, speed = [], []
    for name, cap, alpha in runs:
        run = work / "ribbons" / f"run_{name.replace(', ', '_').replace(' ', '_')}"
        stages = None if alpha is None else [
            *preprocess_stages(), *mvs_stages(HairOrientationConfig(), MVSParams(alpha=alpha)),
            *ribbons_stages()]
        c = load_capture(cap)
        if not c.masks:
            rows.append(_row(name, "not run: no painted masks to train the hair classifier on",
                             *[""] * 8))
            continue
        try:
            run_stages(cap, run, stages, only=["ribbons"], progress=False, frames=range(0, 1))
        except Exception as e:                         # a capture that cannot run says why
            rows.append(_row(name, f"not run: {' '.join(str(e).split())[:200]}", *[""] * 8))
            continue
        scored = evaluate_run_ribbons(c, run)
        pts, rib = _mean_scores(scored, "points"), _mean_scores(scored, "ribbons")
        for kind, m in (("points", pts), ("ribbons", rib)):
            if m is None:
                continue
            ratio = (f"{m['located_r@3mm'] / pts['located_r@3mm']:.2f}"
                     if kind == "ribbons" and pts and pts["located_r@3mm"] > 0 else "")
            rows.append(_row(name, kind, f"{m['p@3mm']:.3f}", f"{m['located_r@3mm']:.3f}",
                             f"{m['r@3mm']:.3f}", f"{m.get('signed_p@3mm', float('nan')):.3f}",
                             f"{100 * m['direction_right']:.1f} %" if "direction_right" in m
                             else "", f"{m['p@2mm']:.2f} / {m['p@4mm']:.2f}", ratio))
        cam = c.view(c.view_names[0]).camera
        per = static_cpu_row(run, len(c.view_names))
        speed.append(_row(f"{name} ({len(c.view_names)} views, {cam.width}×{cam.height})",
                          *[f"{x:.2f}" for x in per[:-1]], f"**{per[-1]:.2f}**"))
    ceiling = ribbons_bench(captures, frames=(0,), max_strands=2000 if quick else None)
    ceil_rows = [_row(r["capture"], f"{r['ribbons']['p@3mm']:.3f}",
                      f"{r['ribbons']['located_r@3mm']:.3f}",
                      f"{100 * r['ribbons']['direction_right']:.1f} %", f"{r['seconds']:.1f}")
                 for r in ceiling]
    return ["## Directed hair ribbons (§3) against ground truth", "",
            "`dynhair run CAPTURE -o RUN --frames 0:1 --stages ribbons` (GMM hair masks "
            "trained on the painted ones, tracked head; depth maps per view: the slanted-patch "
            "stereo where a view's nearest neighbour is 30° away or closer, the line stereo "
            "elsewhere, directions lifted; fused oriented points, linked isocurves, direction "
            "of growth by minimum cut), scored by `dynhair evaluate CAPTURE RUN --ribbons` at "
            "3 mm / 30° (HairGS protocol, tangents unsigned unless *signed*), frame 0: "
            "precision, recall of the GT hair that two or more views see (*located*), recall "
            "of all GT hair; signed precision and the share of matched ribbon length whose "
            "direction of growth is right; *ratio* = ribbons located recall ÷ points located "
            "recall (what linking keeps); *orientation / photometric term only*: the two "
            "ablations of the line stereo's cost. Synthetic captures: 12 views × 640×480. "
            "`blender_rig` is the paper's rig (21 views, 640×480, neighbours 20–27° apart); "
            "`blender_dev` and `blender_shake` are sparse rigs (6 views, 384×288, 40–57° "
            "apart). Bar (issue 30): on the rig precision ≥ 0.85 with located recall ≥ 0.6 "
            "and direction right ≥ 95 %.", "",
            "| capture | what | precision | located recall | recall (all) | signed precision "
            "| direction right | precision 2 mm / 4 mm | ratio |",
            "|---|---|---|---|---|---|---|---|---|", *rows, "",
            "Ceiling of linking and direction: the same linking and minimum cut on GT stand-in "
            "points (the GT hair two views see, with 1 mm noise and unsigned tangents; "
            "`dynhair.evaluate.ribbons.ribbons_bench`), frame 0:", "",
            "| capture | precision | located recall | direction right | seconds |",
            "|---|---|---|---|---|", *ceil_rows, "",
            "CPU seconds per view·frame of each §3 step in those runs (each item's worker "
            "thread as the run's manifests record it, one numba thread per item; per-frame "
            "stages divided by the views; the machine is shared). Bar (issue 30): ≤ 2 s for "
            "the whole §3 at 640×480 on one core:", "",
            "| capture | " + " | ".join(STATIC_STAGES.values()) + " | whole §3 |",
            "|---|---|---|---|---|---|", *speed, ""]


def depth_ladder_section(captures: dict, quick: bool = False) -> list[str]:
    """The depth ladder on each capture: ``captures`` name → (path, masks spec)."""
    from .evaluate.depth_ladder import DESIGNS, depth_ladder, format_ladder_table

    designs = ("a_lift", "b", "ceiling") if quick else tuple(DESIGNS)
    results, failed = [], []
    for name, (path, masks) in captures.items():
        # d (semi-global matching over a depth volume) is slow: on the standard capture only
        ds = tuple(d for d in designs if d != "d" or name == "standard")
        try:
            results.append(depth_ladder(path, masks, ds, n_views=3 if quick else 4))
        except Exception as e:                         # say why, keep the other captures
            failed.append(f"{name}: not run ({' '.join(str(e).split())[:200]}).")
    return ["## §3 depth ladder", "",
            "`dynhair bench --only depth_ladder` (`dynhair.evaluate.depth_ladder`): one frame "
            "(0); the reference views named (the view with the most hair pixels and its "
            "nearest neighbours); GT (synthetic) or GT-projected (Blender) masks. Per view: "
            "share of the confident hair pixels within 3 mm of the GT half-opacity surface, "
            "median error; fused P / R at 3 mm / 30° of those views' maps over the hair two of "
            "them see; CPU seconds per view of the design's depth step (one thread). Designs: "
            "*a* line stereo, *a_lift* its depths with lifted directions (the default where "
            "views are far apart), *b* the visual hull's front, *c* / *c_mean* slanted-patch "
            "photometric stereo (best 2 / all views), *c_lift* c with lifted directions (the "
            "default on a dense rig), *d* c's cost by semi-global matching over a depth "
            "volume (standard only), *ceiling* the GT surface itself through the same fusion. "
            "2D orient. err: median angle between the orientation field and the projected GT "
            "tangents (all points; confident ones in brackets). Designs and conclusions: "
            "docs/hair_points.md.", "",
            format_ladder_table(results), "", *failed, ""]


def static_speed_section(work: Path, quick: bool, rig: Path | None,
                          former: str = "572969b") -> list[str]:
    """§3's CPU seconds per view·frame and stage on ``blender_rig`` frame 0 (the synthetic tiny
    capture with ``quick``), today's code beside ``former``'s
    (:func:`dynhair.evaluate.static_speed.measure_section3`)."""
    from .evaluate.static_speed import SECTION3_STAGES, measure_section3
    from .synth import make_capture

    tiny = work / "static_speed" / "tiny"
    if not (tiny / "capture.json").exists():
        make_capture(tiny, preset="tiny", seed=0, progress=False)
    capture = tiny if quick or rig is None else rig
    head = (f"## §3 speed against the former code ({former})", "",
            f"`dynhair run CAPTURE -o RUN --stages ribbons --frames 0:1 --workers 1` with "
            f"today's code and with {former}'s (its `src/` from `git archive`, from the same "
            "upstream outputs), one numba thread, each after a warm-up run on the tiny "
            "capture; CPU seconds per view·frame of each §3 stage from the runs' manifests "
            f"(`dynhair.evaluate.static_speed.measure_section3`), capture `{capture.name}`. "
            "Bar (issue 30): ≤ 2 s for all of §3.", "")
    try:
        res = measure_section3(capture, work / "static_speed", range(0, 1), former,
                               warm_capture=tiny)
    except Exception as e:                          # say why, keep the rest of the file
        return [*head, f"not run: {' '.join(str(e).split())[:300]}", ""]
    rows = [_row(s, f"{res[former][s]:.2f}", f"{res['today'][s]:.2f}")
            for s in (*SECTION3_STAGES, "total")]
    return [*head, f"| stage | {former} | today |", "|---|---|---|", *rows, ""]
