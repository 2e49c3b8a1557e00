"""The §5 sections of ``dynhair bench``: strands against GT, what each step costs, and §5's
speed beside a former commit's.

* :func:`spacetime_section` (``--only strands``, sized for ≤ 15 min on 2 cores): strands from
  GT-made ribbons (the ceiling) and from the images' ribbons, scored against GT; seconds per
  frame of each step and EM iterations of those runs; one frame at the paper's scale
  (30 000 strands) on an 8-view capture and on the 21-view ``blender_rig``, each step timed
  (:func:`dynhair.evaluate.spacetime_speed.one_frame_cost`).
* :func:`former_section` (``--only strands_former``, longer): the whole §5 of today's code and
  of a former commit's, on the same upstream outputs, in the same run
  (:func:`dynhair.evaluate.spacetime_speed.measure_spacetime`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

STEPS = ("warp", "fields", "grow", "e_step", "m_step")
FORMER = "26c334a"           # the code before issue 28 (§5 as one item, the ICP solver)


def _row(*cells) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _quality_runs(work: Path, sources: dict, n: int, real_on: str | None):
    """Run §5 on every capture (GT-made ribbons; the images' on ``real_on``) and score it."""
    from .evaluate.temporal import evaluate_sequence
    from .stages import default_stages, run_stages
    from .stages.spacetime import SpacetimeConfig, read_spacetime_summary, read_strands

    rows, secs, iterations, em_rows = [], [], [], []
    for name, cap in sources.items():
        for ribbons in ("gt", "real"):
            if ribbons == "real" and name != real_on:
                continue
            run = work / "strands" / f"run_{name}{'_gt' if ribbons == 'gt' else ''}"
            try:
                run_stages(cap, run, default_stages(ribbons=ribbons,
                                                    spacetime=SpacetimeConfig(strands=n)),
                           only=["spacetime"], progress=False)
            except Exception as e:                     # a capture that cannot run says why
                rows.append(_row(name, ribbons, f"not run: {str(e).splitlines()[0][:160]}",
                                 *[""] * 6))
                continue
            res = evaluate_sequence(cap, read_strands(run))
            summary = read_spacetime_summary(run)
            r = res.get("strands.zarr")
            if r is not None:
                rows.append(_row(name, ribbons, f"{r['f1']:.3f}", f"{r['precision']:.3f}",
                                 f"{r['recall']:.3f}", f"{r['jitter_ratio']:.2f}",
                                 f"{100 * r['identity']:.0f} %",
                                 f"{100 * r['motion']['share']:.0f} %"))
            sp = summary.get("seconds_per_frame", {})
            total = sum(sp.get(k, 0.0) for k in STEPS)
            it = float(summary["em"]["iterations"])
            iterations.append(it)
            em_rows += em_terms_rows(f"{name}, {ribbons}", summary["em"])
            strands = summary.get("strands", n)
            secs.append(_row(name, ribbons, strands,
                             *[f"{sp.get(k, float('nan')):.2f}" for k in STEPS],
                             f"{total:.2f}", f"{1000 * total / max(strands, 1):.1f}",
                             f"{it:.1f}", f"{summary.get('peak_rss_mb', float('nan')):.0f}"))
    return rows, secs, iterations, em_rows


def em_terms_rows(label: str, em: dict) -> list[str]:
    """Table rows of one run's §5.3 EM per iteration (the spacetime summary's ``em``: eq. 7
    energy, m², summed over frames, as the M-step left it; the E-step spread, m²; the mean
    point change, mm)."""
    terms = em.get("terms") or []
    changes = em.get("changes") or []

    def seq(values, fmt):
        return ", ".join(fmt.format(v) for v in values) or "–"

    return [_row(label, len(terms), seq([t["energy"] for t in terms], "{:.5f}"),
                 seq([t["spread"] for t in terms], "{:.3g}"),
                 seq([1000 * c for c in changes], "{:.2f}"))]


def _upstream(capture: Path, run: Path, frames: range) -> None:
    """The stages §5 reads (GT-made ribbons), run on ``frames`` of ``capture``."""
    from .stages import default_stages, run_stages

    run_stages(capture, run, default_stages(ribbons="gt"),
               only=["paths", "gt_ribbons", "scalp_roots", "head_tracking", "hair_masks"],
               progress=False, frames=frames)


def _paper_scale_rows(work: Path, captures: dict, strands: int, em_iterations: float):
    """One frame of §5 at ``strands`` roots on each capture, each step in CPU seconds."""
    from .capture import load_capture
    from .evaluate.spacetime_speed import one_frame_cost
    from .stages.spacetime import SpacetimeConfig, run_folder_inputs

    rows = []
    for label, cap in captures.items():
        c = load_capture(cap)
        frames = range(0, min(c.num_frames, 7))
        run = work / "strands" / f"paper_{Path(cap).name}"
        _upstream(cap, run, frames)
        cfg = SpacetimeConfig(strands=strands, ribbons="gt_ribbons")
        inputs = run_folder_inputs(cap, run, frames, cfg)
        res = one_frame_cost(inputs, frames.start + len(frames) // 2, cfg.params(),
                             em_iterations)
        s = res["seconds"]
        cam = c.view(c.view_names[0]).camera
        rows.append(_row(f"{label} ({len(c.view_names)} views, {cam.width}×{cam.height})",
                         res["roots"], *[f"{s[k]:.1f}" for k in ("warp", "fields", "grow",
                                                                 "initial", "e_step",
                                                                 "m_step", "visibility")],
                         f"{res['ms_per_strand_frame']:.2f}", f"{res['peak_rss_mb']:.0f}"))
    return rows


def spacetime_section(work: Path, quick: bool, sources: dict, rig: Path | None) -> list[str]:
    """§5 end to end against GT, its cost per step, and one frame at the paper's scale.

    ``sources``: name → capture of the quality runs (the synthetic standard capture, whose
    §3 ribbons are also scored, and the Cycles captures); ``rig``: ``blender_rig`` or None."""
    n = 300 if quick else 1000
    rows, secs, its, em_rows = _quality_runs(work, sources, n, "standard")
    em_its = float(np.mean(its)) if its else 6.0
    big = {"synthetic standard": sources["standard"]}
    if rig is not None:
        big["blender_rig"] = rig
    paper = _paper_scale_rows(work, big, 2000 if quick else 30000, em_its)
    return ["## Spacetime strands (§5) against ground truth", "",
            f"`dynhair run --ribbons gt|real --strands {n}` (a seeded subset of the scalp "
            "roots), every frame: *gt* grows from ribbons cut from the GT hair two views see "
            "(1 mm noise; the ceiling for real ribbons), *real* from the §3 ribbons (synthetic "
            "standard capture only: the §3 stages are what the §3 section measures). F1, "
            "precision and recall (of the hair two views see) at 3 mm / 30° with signed "
            "tangents, means over frames; jitter = mean second temporal difference as a ratio "
            "to GT's; identity = strands whose error to the GT strand matched at the first "
            "frame stays within 1.5× the nearest-strand error; motion = frame-to-frame motion "
            "error against no motion. Recall (so F1) grows with the number of strands: this "
            "is a subset.", "",
            "| capture | ribbons | F1 | precision | recall | jitter / GT | identity | "
            "motion / no motion |", "|---|---|---|---|---|---|---|---|", *rows, "",
            "Wall seconds per frame of each §5 step on this shared machine (the E- and M-step "
            "summed over the EM iterations), ms per strand·frame over those steps, the EM "
            "iterations run (the last in which a frame still moved) and the peak memory of a §5 item:", "",
            "| capture | ribbons | strands | warping | fields | growing | E-step | M-step | "
            "total s/frame | ms per strand·frame | EM iterations | peak MB |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|", *secs, "",
            "§5.3 EM in those runs, per iteration: eq. 7's energy (m², summed over the frames, "
            "as the M-step left it), the E-step spread (how far the warped neighbours lie from "
            "their average, m²) and the mean point change (mm). The M-step lowers eq. 7 for "
            "one E-step average; the next E-step replaces that average, so eq. 7 need not fall "
            "from one iteration to the next; the spread is what the iterations remove.", "",
            "| run | iterations | eq. 7 energy | E-step spread | mean change mm |",
            "|---|---|---|---|---|", *em_rows, "",
            f"One frame at the paper's scale ({2000 if quick else 30000} roots, GT-made "
            "ribbons, paths + DIS flow), CPU seconds of each step "
            "(`dynhair.evaluate.spacetime_speed.one_frame_cost`: one process, one numba "
            "thread; the E-step's sources are the frame's own S_0 standing in for the six "
            "neighbours, as much prediction work), and the ms per strand·frame they add up to "
            f"with {em_its:.1f} EM iterations (the mean of the runs above):", "",
            "| capture | roots | warping | fields | growing | S_0 + visibility | E-step (1 "
            "iteration) | M-step | visibility refresh | ms per strand·frame | peak MB |",
            "|---|---|---|---|---|---|---|---|---|---|---|", *paper, ""]


def former_section(work: Path, quick: bool, captures: dict, warm: Path,
                   former: str = FORMER) -> list[str]:
    """The whole §5 of today's code beside ``former``'s on each capture (same upstream).

    ``captures``: label → (capture, strands, frames)."""
    from .evaluate.spacetime_speed import measure_spacetime

    rows = []
    for label, (cap, strands, frames) in captures.items():
        try:
            res = measure_spacetime(cap, work / "former", strands, frames, former=former,
                                    warm_capture=warm)
        except Exception as e:                        # say why, keep the other rows
            rows.append(_row(label, strands, len(frames), f"not run: {str(e)[:200]}", "", "",
                             "", "", ""))
            continue
        old, new = res[former], res["today"]
        rows.append(_row(label, strands, len(frames),
                         f"{old['cpu_seconds'] / len(frames):.1f} / "
                         f"{new['cpu_seconds'] / len(frames):.1f}",
                         f"{old['ms_per_strand_frame']:.1f}", f"{new['ms_per_strand_frame']:.1f}",
                         f"{old['ms_per_strand_frame'] / new['ms_per_strand_frame']:.1f}×",
                         f"{old['em_iterations']} / {new['em_iterations']}",
                         f"{old['peak_rss_mb']:.0f} / {new['peak_rss_mb']:.0f}"))
    return [f"## §5 speed against the former code ({former})", "",
            f"`dynhair run CAPTURE --ribbons gt --strands N --frames A:B --stages spacetime "
            f"--workers 1` with today's code and with {former}'s (its `src/` from `git "
            "archive`, run from the same upstream outputs), one numba thread, each after a "
            "warm-up run on a tiny capture that compiles its kernels; CPU ms per strand·frame "
            "of the §5 stages from the runs' manifests "
            "(`dynhair.evaluate.spacetime_speed.measure_spacetime`).", "",
            f"| capture | strands | frames | CPU s per frame {former} / today | {former} ms "
            f"per strand·frame | today | speed-up | EM iterations {former} / today | peak MB "
            f"{former} / today |", "|---|---|---|---|---|---|---|---|---|", *rows, ""]
