"""§4.2 prediction today against a former commit's: speed and accuracy on the same inputs.

The former code is not kept in the tree: ``src/dynhair/predict/*.py`` of the commit (read with
``git archive``, :func:`dynhair.evaluate.spacetime_speed.former_source`) is imported as a
package of its own (:func:`load_former_predict`), its imports of the rest of dynhair resolved
to today's, and swapped in for today's ``predict_strands`` where the evaluation calls it
(:func:`using`).

* :func:`former_speed`: CPU seconds of one ``predict_strands`` call of each code on the
  synthetic frame of :func:`dynhair.evaluate.prediction.prediction_speed`;
* :func:`former_accuracy`: :func:`dynhair.evaluate.prediction.evaluate_prediction` as
  ``dynhair evaluate --prediction`` runs it (paths + DIS flow, root on the head) with each code,
  as % of the no-motion error per Δ;
* :func:`former_tables`: both as the Markdown of ``dynhair bench --only prediction_former``.

Used to compare solver changes (docs/prediction_solver.md): e.g.
``former_accuracy(load_former_predict("26c334a", "/tmp/former"), CAPTURE,
{v: read_view_paths(RUN, v) for v in views}, changes={"max_iterations": 5})``.
"""

from __future__ import annotations

import contextlib
import importlib
import sys
import time
from pathlib import Path

import numpy as np


def load_former_predict(commit: str, work):
    """The ``dynhair.predict.predict`` module of ``commit``, imported as
    ``former_predict_<commit>.predict`` (its files under ``work``; needs a git checkout)."""
    from .spacetime_speed import former_source

    tree = former_source(commit, Path(work)) / "dynhair" / "predict"
    name = f"former_predict_{commit}".replace("-", "_")
    pkg = Path(work) / "packages" / name
    pkg.mkdir(parents=True, exist_ok=True)
    for f in sorted(tree.glob("*.py")):
        # the package's own modules stay relative; what it imports from dynhair is today's
        (pkg / f.name).write_text(f.read_text().replace("from ..", "from dynhair."))
    if str(pkg.parent) not in sys.path:
        sys.path.insert(0, str(pkg.parent))
    return importlib.import_module(f"{name}.predict")


@contextlib.contextmanager
def using(module):
    """Make ``dynhair.predict.predict.predict_strands`` / ``PredictionParams`` those of
    ``module`` while inside (the evaluation looks them up when called)."""
    import dynhair.predict.predict as today

    saved = today.predict_strands, today.PredictionParams
    today.predict_strands, today.PredictionParams = module.predict_strands, module.PredictionParams
    try:
        yield
    finally:
        today.predict_strands, today.PredictionParams = saved


def former_speed(former, strands: int = 10000, views: int = 8) -> dict:
    """CPU seconds of the former and today's ``predict_strands`` on one synthetic frame.

    Returns ``cpu_s_before`` / ``cpu_s_after``, ``strands_per_s_before`` / ``_after``,
    ``targets_per_strand``, ``error_mm_after`` and ``zero_error_mm`` (to the frame's truth),
    ``mean_change_mm`` / ``max_change_mm`` (how far today's results lie from the former's)."""
    import dynhair.predict.predict as today
    from dynhair.evaluate.prediction import prediction_speed

    new_predict = today.predict_strands
    timings = {}

    def both(s, t, tp, cams, idx, vis, params, **kw):
        out = None
        for name, mod in (("before", former), ("after", today)):
            fn = new_predict if mod is today else mod.predict_strands
            fn(s[:50], t, tp, cams, idx, vis[:, :50], mod.PredictionParams(), **kw)   # compile
            clock = time.process_time()
            out = fn(s, t, tp, cams, idx, vis, mod.PredictionParams(), **kw)
            timings[name] = time.process_time() - clock
            timings[f"{name}_out"] = out[0]
        return out

    today.predict_strands = both
    try:
        r = prediction_speed(n_strands=strands, points=25, views=views)
    finally:
        today.predict_strands = new_predict
    diff = np.abs(timings["after_out"] - timings["before_out"])
    return {"strands": strands, "views": views, "targets_per_strand": r["targets_per_strand"],
            "cpu_s_before": timings["before"], "cpu_s_after": timings["after"],
            "strands_per_s_before": strands / timings["before"],
            "strands_per_s_after": strands / timings["after"],
            "error_mm_after": r["error_mm"], "zero_error_mm": r["zero_error_mm"],
            "max_change_mm": 1000 * float(np.nanmax(diff)),
            "mean_change_mm": 1000 * float(np.nanmean(diff))}


def former_accuracy(former, capture, view_paths, strands: int = 1000, changes=None, before=True,
                    frames=None, deltas=(-3, -2, -1, 1, 2, 3)) -> dict:
    """% of the no-motion error (mean point error, root on the head) per Δ with each code.

    ``view_paths``: view → its MotionPaths (``dynhair.stages.motion.read_view_paths`` of a run
    with the ``paths`` stage); ``changes``: PredictionParams fields set
    for today's code; ``before=False`` scores today's code only. Returns ``before`` /
    ``after`` (Δ → %), ``before_mm`` / ``after_mm`` (Δ → mean mm), ``cpu_s_before`` / ``_after``."""
    import dynhair.predict.predict as today
    from dynhair.capture import load_capture
    from dynhair.evaluate.prediction import evaluate_prediction, share_of_no_motion, target_sources

    cap = load_capture(capture) if isinstance(capture, (str, Path)) else capture
    paths = target_sources(cap, view_paths, "both")
    out = {}
    for name, mod in (("before", former), ("after", today))[0 if before else 1:]:
        params = mod.PredictionParams(**(changes or {} if mod is today else {}))
        with using(mod):
            clock = time.process_time()
            res = evaluate_prediction(cap, paths, max_strands=strands, methods=("paths", "zero"),
                                      roots="head", params=params, frames=frames, deltas=deltas)
            out[f"cpu_s_{name}"] = time.process_time() - clock
        out[name] = {d: 100 * share_of_no_motion(res, "paths", d) for d in res["deltas"]}
        out[f"{name}_mm"] = {d: res["methods"]["paths"]["point"][d]["mean"] for d in res["deltas"]}
    return out


def former_tables(speed: dict, accuracy: dict, commit: str) -> list[str]:
    """Markdown lines of :func:`former_speed`'s result and ``accuracy`` (capture name →
    :func:`former_accuracy`'s result)."""
    lines = [f"Speed: the synthetic frame of `prediction_speed`, {speed['strands']} strands × 25 "
             f"points × {speed['views']} views, {speed['targets_per_strand']:.0f} targets per "
             "strand (paths from the strands' own crossings):", "",
             "| code | CPU s | strands/s per core |", "|---|---|---|",
             f"| {commit} | {speed['cpu_s_before']:.2f} | {speed['strands_per_s_before']:.0f} |",
             f"| today | {speed['cpu_s_after']:.2f} | {speed['strands_per_s_after']:.0f} |", "",
             f"Results moved by {speed['mean_change_mm']:.3f} mm on average (at most "
             f"{speed['max_change_mm']:.2f} mm; error to the frame's truth today "
             f"{speed['error_mm_after']:.2f} mm, no motion {speed['zero_error_mm']:.2f} mm).", ""]
    if accuracy:
        deltas = list(next(iter(accuracy.values()))["after"])
        lines += ["Accuracy: `evaluate_prediction` as `dynhair evaluate --prediction` runs it "
                  "(paths + DIS flow, root on the head), mean point error as % of no motion "
                  "per Δ:", "",
                  "| capture | code | " + " | ".join(f"Δ = {d}" for d in deltas) + " | mean |",
                  "|---|---|" + "---|" * (len(deltas) + 1)]
        for cap, acc in accuracy.items():
            for name, label in (("before", commit), ("after", "today")):
                if name in acc:
                    v = acc[name]
                    lines.append(f"| {cap} | {label} | " + " | ".join(f"{v[d]:.1f} %" for d in v)
                                 + f" | {np.mean(list(v.values())):.1f} % |")
        lines.append("")
    return lines
