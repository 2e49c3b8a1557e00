"""§4.2 prediction today against the code of a former commit: speed and accuracy, side by side.

The former code is not kept in the tree: ``src/dynhair/predict/*.py`` of ``--commit``
(default ``26c334a``, the solver before the Levenberg–Marquardt one: fixed μ, no energy test) is read with
``git show`` into a temporary package and called on the very same inputs as today's.

    python scripts/prediction_baseline.py speed [--strands 10000] [--views 8]
        synthetic frame of dynhair.evaluate.prediction.prediction_speed (25 points per
        strand); CPU seconds of one predict_strands call each, one numba thread.
    python scripts/prediction_baseline.py accuracy CAPTURE RUN [--strands 1000]
        evaluate_prediction (paths + DIS flow targets, root on the head, as
        `dynhair evaluate --prediction`) with each code: point error as % of no motion.
    python scripts/prediction_baseline.py report BENCHMARKS.md CAPTURE:RUN ...
        both, written as the section HEADING of BENCHMARKS.md (replaced if there).

Run from the repository root with NUMBA_NUM_THREADS=1 and PYTHONPATH=src.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

FILES = ("__init__", "predict", "solve", "targets", "coherence")


def load_baseline(commit: str):
    """The ``dynhair.predict.predict`` module of ``commit``, imported as ``baseline_predict``."""
    root = Path(tempfile.mkdtemp(prefix="baseline_predict_"))
    pkg = root / "baseline_predict"
    pkg.mkdir()
    for name in FILES:
        text = subprocess.run(["git", "show", f"{commit}:src/dynhair/predict/{name}.py"],
                              check=True, capture_output=True, text=True).stdout
        # the package's own modules stay relative; what it imports from dynhair is today's
        (pkg / f"{name}.py").write_text(text.replace("from ..", "from dynhair."))
    sys.path.insert(0, str(root))
    return importlib.import_module("baseline_predict.predict")


@contextlib.contextmanager
def using(module):
    """Make ``dynhair.predict.predict.predict_strands`` / ``PredictionParams`` those of
    ``module`` (the evaluation imports them when called)."""
    import dynhair.predict.predict as today

    saved = today.predict_strands, today.PredictionParams
    today.predict_strands, today.PredictionParams = module.predict_strands, module.PredictionParams
    try:
        yield
    finally:
        today.predict_strands, today.PredictionParams = saved


def speed(old, strands: int, views: int) -> dict:
    """CPU seconds of the former and today's predict_strands on one synthetic frame."""
    import dynhair.predict.predict as today
    from dynhair.evaluate.prediction import prediction_speed

    new_predict = today.predict_strands
    timings = {}

    def both(s, t, tp, cams, idx, vis, params, **kw):
        out = None
        for name, mod in (("before", old), ("after", today)):
            fn = new_predict if mod is today else mod.predict_strands
            fn(s[:50], t, tp, cams, idx, vis[:, :50], mod.PredictionParams(), **kw)   # warm
            solves = []
            inner = mod.solve_strands

            def counted(*a, _inner=inner, _solves=solves, **k):
                res = _inner(*a, **k)
                _solves.append(np.asarray(res[1]))       # linear solves per strand
                return res

            mod.solve_strands = counted
            try:
                clock = time.process_time()
                res = fn(s, t, tp, cams, idx, vis, mod.PredictionParams(), **kw)
                timings[name] = time.process_time() - clock
            finally:
                mod.solve_strands = inner
            it = np.concatenate(solves)
            it = it[it > 0]                              # strands with targets
            timings[f"{name}_solves"] = (float(it.mean()), float(np.percentile(it, 90)))
            timings[f"{name}_out"] = res[0]
            out = res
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
            "solves_mean_p90_before": timings["before_solves"],
            "solves_mean_p90_after": timings["after_solves"],
            "error_mm_after": r["error_mm"], "zero_error_mm": r["zero_error_mm"],
            "max_change_mm": 1000 * float(diff.max()), "mean_change_mm": 1000 * float(diff.mean())}


def accuracy(old, capture: Path, run: Path, strands: int, changes: dict, before: bool = True,
             frames=None, deltas=(-3, -2, -1, 1, 2, 3)) -> dict:
    """% of the no-motion error (mean point error, root on the head) per Δ, before/after
    (``changes``: PredictionParams fields set for today's code)."""
    from dynhair.capture import load_capture
    from dynhair.evaluate.prediction import evaluate_prediction, share_of_no_motion, target_sources
    from dynhair.stages.motion import read_view_paths

    cap = load_capture(capture)
    paths = target_sources(cap, {v: read_view_paths(run, v) for v in cap.view_names}, "both")
    out = {}
    import dynhair.predict.predict as today

    for name, mod in (("before", old), ("after", today))[0 if before else 1:]:
        params = mod.PredictionParams(**(changes if mod is today else {}))
        with using(mod):
            clock = time.process_time()
            res = evaluate_prediction(cap, paths, max_strands=strands, methods=("paths", "zero"),
                                      roots="head", params=params, frames=frames,
                                      deltas=deltas)
            out[f"cpu_s_{name}"] = time.process_time() - clock
        out[name] = {d: round(100 * share_of_no_motion(res, "paths", d), 2) for d in res["deltas"]}
        out[f"{name}_mm"] = {d: round(res["methods"]["paths"]["point"][d]["mean"], 3)
                             for d in res["deltas"]}
    return out


HEADING = "## §4.2 prediction against the former code (speed and accuracy)"


def report(old, path: Path, pairs, commit: str, strands: int = 10000) -> None:
    """Write :data:`HEADING` into the Markdown file ``path``: speed on the synthetic frame,
    accuracy on each ``(capture, run)``, before and after."""
    sp = speed(old, strands, 8)
    lines = [HEADING, "",
             f"`python scripts/prediction_baseline.py report ...` ({time.strftime('%Y-%m-%d')}, "
             f"NUMBA_NUM_THREADS=1, CPU seconds; the machine was shared): `predict_strands` of "
             f"commit {commit} (read with `git show` into a temporary package) and of today, on "
             "the same inputs.", "",
             f"Speed: the synthetic frame of `prediction_speed`, {sp['strands']} strands × 25 "
             f"points × {sp['views']} views, {sp['targets_per_strand']:.0f} targets per strand "
             "(paths from the strands' own crossings):", "",
             "| code | CPU s | strands/s per core |", "|---|---|---|",
             f"| {commit} | {sp['cpu_s_before']:.2f} | {sp['strands_per_s_before']:.0f} |",
             f"| today | {sp['cpu_s_after']:.2f} | {sp['strands_per_s_after']:.0f} |", "",
             f"Results moved by {sp['mean_change_mm']:.3f} mm on average (at most "
             f"{sp['max_change_mm']:.2f} mm; error to the frame's truth today "
             f"{sp['error_mm_after']:.2f} mm, no motion {sp['zero_error_mm']:.2f} mm).", "",
             "Accuracy: `evaluate_prediction` as `dynhair evaluate --prediction` runs it (paths "
             "+ DIS flow, root on the head), 1000 GT strands, mean point error as % of no "
             "motion per Δ:", "",
             "| capture | code | Δ = −3 | −2 | −1 | 1 | 2 | 3 | mean |",
             "|---|---|---|---|---|---|---|---|---|"]
    for cap, run in pairs:
        acc = accuracy(old, cap, run, 1000, {})
        for name, label in (("before", commit), ("after", "today")):
            v = acc[name]
            lines.append(f"| {cap.name} | {label} | " + " | ".join(f"{v[d]:.1f} %" for d in v)
                         + f" | {np.mean(list(v.values())):.1f} % |")
    text = path.read_text() if path.exists() else ""
    block = "\n".join(lines) + "\n"
    if HEADING in text:
        start = text.index(HEADING)
        nxt = text.find("\n## ", start + len(HEADING))
        text = text[:start] + block + ("\n" + text[nxt + 1:] if nxt >= 0 else "")
    else:
        marker = "\n## Directed hair ribbons"
        at = text.find(marker)
        text = text + "\n" + block if at < 0 else text[:at + 1] + block + "\n" + text[at + 1:]
    path.write_text(text)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    sp = sub.add_parser("speed")
    sp.add_argument("--strands", type=int, default=10000)
    sp.add_argument("--views", type=int, default=8)
    ac = sub.add_parser("accuracy")
    ac.add_argument("capture", type=Path)
    ac.add_argument("run", type=Path)
    ac.add_argument("--strands", type=int, default=1000)
    ac.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="a PredictionParams field for today's code (repeatable)")
    ac.add_argument("--frames", type=lambda s: [int(x) for x in s.split(",")], default=None)
    ac.add_argument("--deltas", type=lambda s: [int(x) for x in s.split(",")],
                    default=[-3, -2, -1, 1, 2, 3], help="Δ to score (a 6-frame capture: -2,-1,1,2)")
    ac.add_argument("--no-before", action="store_true", help="score today's code only")
    rp = sub.add_parser("report")
    rp.add_argument("out", type=Path)
    rp.add_argument("pairs", nargs="+", metavar="CAPTURE:RUN")
    for p in (sp, ac, rp):
        p.add_argument("--commit", default="26c334a")
    args = ap.parse_args()
    old = load_baseline(args.commit)
    if args.what == "speed":
        print(speed(old, args.strands, args.views))
    elif args.what == "report":
        report(old, args.out, [tuple(Path(x) for x in p.split(":", 1)) for p in args.pairs],
               args.commit)
    else:
        from dynhair.predict.predict import PredictionParams

        def parse(k, v):
            kind = type(getattr(PredictionParams(), k))
            return v.lower() in ("1", "true", "yes") if kind is bool else kind(v)

        changes = {k: parse(k, v) for k, v in (x.split("=", 1) for x in args.set)}
        print(accuracy(old, args.capture, args.run, args.strands, changes, not args.no_before,
                       args.frames, tuple(args.deltas)))


if __name__ == "__main__":
    main()
