"""``dynhair bench``: regenerate BENCHMARKS.md — accuracy against ground truth and speed.

Everything is measured in one run on this machine, side by side where there is a baseline
(the machine is shared and noisy, so ratios in one run mean more than absolute seconds).
Sections:

* synthetic captures: time to make the issue's reference capture (12 views, 60 frames,
  640×480, 10k strands), seconds per view·frame of the renderer;
* simulation stability: turning angle against the rest shape, segment-length error and
  penetration, for head shake, nod and wind on straight, wavy and curly hair;
* ground truth sanity: share of visible GT points that fall on rendered hair;
* §3 preprocessing: chessboard detection rate in the views facing the board, head pose
  error, GMM hair-mask IoU — on the synthetic capture and on ``blender_dev`` when present;
* §4.1 motion paths against Farneback and DIS optical flow under clean, noise, blur and
  temporal-aliasing conditions (+ ``blender_dev`` and ``blender_shake``), and their speed on
  a 720p view (frames decoded beforehand, and read inside the clock);
* §4.2 prediction on the synthetic shake and wind captures and both Blender captures, on
  the paths, on paths + DIS flow targets and on the flow alone, beside the DIS warp and the
  oracle;
* §4.2 prediction of today's code beside a former commit's (speed and accuracy;
  :mod:`dynhair.evaluate.prediction_former`);
* §3 directed ribbons from the images (and their ceiling on GT stand-in points) with the CPU
  seconds of each §3 step, and the §3 depth ladder (:mod:`dynhair.bench_static`);
* §5 strands from GT-made and from real ribbons on the synthetic standard and wind presets and
  on the Cycles captures, and §5's speed beside a former commit's (:mod:`dynhair.bench_strands`).

Each ``## `` section of BENCHMARKS.md comes from one name of :data:`SECTIONS`, and ``dynhair
bench --only NAME`` regenerates it alone.
"""

from __future__ import annotations

import json
import platform
import tempfile
import time
from pathlib import Path

import numpy as np


def _stability_table(quick: bool) -> list[str]:
    from .synth.dynamics import simulate_hair, simulation_report
    from .synth.hairstyle import make_hairstyle
    from .synth.head import make_head
    from .synth.motion import head_motion
    from .synth.wind import Wind

    head = make_head()
    n, frames, fps = (300, 24, 120.0) if quick else (2000, 120, 120.0)
    times = np.arange(frames) / fps
    rows = ["| hairstyle | motion | turning angle / rest (min–max over frames) | "
            "max segment-length error | max penetration (mm) | sim seconds |",
            "|---|---|---|---|---|---|"]
    for style in ("straight_long", "wavy_long", "curly_long"):
        rest = make_hairstyle(head, style, num_strands=n, seed=1)
        for motion in ("shake", "nod", "wind"):
            kind = "still" if motion == "wind" else motion
            R, t = head_motion(kind, times)
            wind = Wind(speed=4.0) if motion == "wind" else None
            t0 = time.perf_counter()
            pos = simulate_hair(rest, times, R, t, head.sdf, wind=wind, seed=2)
            secs = time.perf_counter() - t0
            rep = simulation_report(rest, pos, times=times, head_R=R, head_t=t, sdf=head.sdf)
            ratio = np.asarray(rep["turning_angle_ratio"])
            pen = rep.get("max_penetration")
            rows.append(f"| {style} | {motion} | {ratio.min():.2f}–{ratio.max():.2f} | "
                        f"{rep['max_length_error']:.1e} | "
                        f"{'n/a' if pen is None else f'{pen * 1e3:.2f}'} | {secs:.1f} |")
    return [f"{n} strands, {frames} frames at {fps:g} fps (straight/wavy/curly long hair; "
            "wind 4 m/s with gusts on a still head).", "", *rows]


def _preprocess_rows(label: str, capture_path: Path, run_dir: Path, holdout=()) -> list[str]:
    from .capture import load_capture
    from .evaluate.preprocess import evaluate_preprocessing
    from .stages import read_item_seconds, run_stages
    from .stages.preprocess import HairClassifierConfig, PreprocessRun, preprocess_stages

    t0 = time.perf_counter()
    stages = preprocess_stages(HairClassifierConfig(holdout_views=tuple(holdout)))
    run_stages(capture_path, run_dir, stages, progress=False)
    secs = time.perf_counter() - t0
    cap = load_capture(capture_path)
    scores = evaluate_preprocessing(cap, PreprocessRun(run_dir))
    ht, cb, hm, gp = (scores[k] for k in ("head_tracking", "chessboard", "hair_masks",
                                          "gt_projection"))
    rows = []
    if cb:
        rows.append(f"| {label} | chessboard found (views facing it: {len(cb['facing_views'])}) "
                    f"| {cb['detection_rate'] * 100:.0f} % of frames |")
    if ht:
        rows.append(f"| {label} | head rotation error, median / max | "
                    f"{ht['rotation_deg']['median']:.2f}° / {ht['rotation_deg']['max']:.2f}° |")
        rows.append(f"| {label} | head translation error, median / max | "
                    f"{ht['translation_mm']['median']:.2f} / {ht['translation_mm']['max']:.2f} mm |")
    rows.append(f"| {label} | hair-mask IoU (vs {hm['against']}), median / worst | "
                f"{hm['iou']['median']:.3f} / {hm['iou']['min']:.3f} ({hm['iou']['n']} masks) |")
    if gp:
        rows.append(f"| {label} | visible GT points on rendered hair | "
                    f"{gp['visible_points_on_hair'] * 100:.1f} % |")
    # item seconds from the manifests: the compute time even when this run found it cached
    item_s = sum(read_item_seconds(run_dir, st.name) for st in stages)
    rows.append(f"| {label} | preprocessing: seconds summed over items ({len(cap.views)} views × "
                f"{cap.num_frames} frames; this run's wall time {secs:.1f} s) | {item_s:.1f} s |")
    return rows


def _motion_section(work: Path, quick: bool, blender_dev, blender_shake=None) -> list[str]:
    """§4.1: motion paths vs Farneback/DIS under five conditions (+ blender_dev and
    blender_shake), and speed on one 720p view over 120 frames."""
    from .capture import load_capture
    from .evaluate.motion_bench import motion_benchmark, time_paths_vs_dis
    from .synth import make_capture
    from .synth.conditions import build_condition_captures

    captures = build_condition_captures(work / "motion", quick=quick, seed=0)
    if blender_dev:
        captures["blender_dev"] = blender_dev
    if blender_shake:
        captures["blender_shake"] = blender_shake
    res = motion_benchmark(work / "motion", captures, quick=quick)
    lines = ["## Motion paths (§4.1) against OpenCV optical flow", "",
             "Synthetic conditions (same seed; see `dynhair.synth.conditions.CONDITIONS`): "
             "clean, sensor noise, motion blur, temporal aliasing (dropped frames), wind "
             "instead of the head shake (10 m/s, hair friction; clean imaging), plus the "
             "Blender render. Predictions of where a visible GT strand point is Δ frames later, "
             "scored by the distance to the GT projected strand (point-to-curve, px).", "",
             res["table"]]
    hd = work / "speed_720p"
    if not (hd / "capture.json").exists():
        make_capture(hd, preset="tiny", seed=0, progress=False, views=1,
                     width=640 if quick else 1280, height=480 if quick else 720,
                     frames=24 if quick else 120, strands=3000, points=25, hairstyle="wavy_long")
    view = load_capture(hd).views[0]
    sp = time_paths_vs_dis(view.source)
    lines += [f"Speed on one {view.camera.width}×{view.camera.height} view over "
              f"{sp['frames']} frames (one core each, same run): motion paths "
              f"{sp['paths_fps']:.1f} frames/s, DIS (medium) {sp['dis_fps']:.1f} frames/s, "
              f"Farneback {sp['farneback_fps']:.1f} frames/s — paths take "
              f"{sp['dis_over_paths']:.1f}× DIS's time per frame.", ""]
    return lines


def _own_crossings_params():
    """§4.2 given perfect paths *and* their assignment: only paths passing within 0.05 px
    of a strand at t (its own crossings), plain least squares (no robust weights, no
    density cap, no coherence), lengths restored."""
    from .predict.predict import PredictionParams

    return PredictionParams(radius=0.05, density_cap=0.0, robust_px=0.0, coherence_sigma=0.0)


def _prediction_ceiling(name, cap, paths, res, n_strands, oracle=True) -> tuple[str, str]:
    """One row: % of no motion at Δ = 1 (root on the head) for per-strand and coherent
    prediction on row slices only and coherent on rows + columns, all three with every
    particle predicted from the paths (``min_views_located=0``); the default, whose parts
    no two views see move with the head (``res``); oracle and DIS; and what the capture
    allows (:func:`dynhair.evaluate.prediction_limits.capture_limits`). Second row: the
    same for the particles that two or more views see at t (``point_located``)."""
    from .evaluate.prediction import evaluate_prediction, share_of_no_motion, with_flow
    from .evaluate.prediction_limits import capture_limits
    from .predict.predict import PredictionParams

    def pct(r, m, subset="point"):
        return 100 * share_of_no_motion(r, m, 1, subset)

    rows = {v: [i for i in idx if i.paths.direction == "horizontal"] for v, idx in paths.items()}
    sigma = PredictionParams().coherence_sigma
    # §4.2 on the DIS flow of every view as well as the paths (the spacetime stage's default
    # motion = "both"), and on the flow alone
    both, flow = (evaluate_prediction(cap, with_flow(cap, src), deltas=(1,), frames=res["frames"],
                                      max_strands=n_strands, roots="head",
                                      methods=("paths", "zero"))
                  for src in (paths, None))
    alone, coherent, columns = (
        evaluate_prediction(cap, slices, deltas=(1,), frames=res["frames"],
                            max_strands=n_strands, roots="head", methods=("paths", "zero"),
                            params=PredictionParams(coherence_sigma=sg, min_views_located=0))
        for slices, sg in ((rows, 0.0), (rows, sigma), (paths, sigma)))
    orc = own = orc_loc = own_loc = "–"
    if oracle:
        # the oracle as §4.2 collects paths (all within 2 px), and with each strand's own
        # crossings only (paths within 0.05 px of it at t) solved by plain least squares
        shares = []
        for params in (PredictionParams(), _own_crossings_params()):
            o = evaluate_prediction(cap, paths, deltas=(1,), frames=res["frames"][1:3],
                                    max_strands=min(n_strands, 1000), roots="head",
                                    methods=("oracle", "zero"), params=params)
            shares += [f"{pct(o, 'oracle'):.1f} %", f"{pct(o, 'oracle', 'point_located'):.1f} %"]
        orc, orc_loc, own, own_loc = shares
    lim = {k: 100 * v for k, v in capture_limits(cap, res["frames"]).items()}
    z_all, z_loc = (res["methods"]["zero"][k][1] for k in ("point", "point_located"))
    located = (f"| {name} | {100 * z_loc['n'] / z_all['n']:.0f} % | "
               f"{100 * z_loc['mean'] * z_loc['n'] / (z_all['mean'] * z_all['n']):.0f} % | "
               f"{pct(res, 'paths', 'point_located'):.1f} % | "
               f"{pct(both, 'paths', 'point_located'):.1f} % | "
               f"{pct(flow, 'paths', 'point_located'):.1f} % | {orc_loc} | {own_loc} | "
               f"{pct(res, 'dis', 'point_located'):.1f} % |")
    return (f"| {name} | {pct(alone, 'paths'):.1f} % | {pct(coherent, 'paths'):.1f} % | "
            f"{pct(columns, 'paths'):.1f} % | {pct(res, 'paths'):.1f} % | "
            f"{pct(both, 'paths'):.1f} % | {pct(flow, 'paths'):.1f} % | {orc} | {own} | "
            f"{lim['ideal']:.1f} % | "
            f"{pct(res, 'dis'):.1f} % | {lim['constant_velocity']:.1f} % | "
            f"{lim['incoherence_3d']:.0f} % | {lim['across_2d']:.0f} % |"), located


def _prediction_section(work: Path, quick: bool, blender_dev, blender_shake=None) -> list[str]:
    """§4.2: multi-view prediction along motion paths vs no motion and triangulated DIS."""
    from .evaluate.motion_bench import compute_paths
    from .evaluate.prediction import evaluate_prediction, format_prediction_table, prediction_speed
    from .synth import make_capture

    size = dict(views=4, width=320, height=240, frames=8, strands=500) if quick else \
        dict(views=8, width=320, height=240, frames=16, strands=3000)
    captures = {}
    for name, over in (("head shake", dict(motion="shake")),
                       ("wind", dict(motion="still", wind=4.0)),
                       # the `wind` preset's motion (4 m/s, hair friction) at this size
                       ("wind preset", dict(motion="still", wind=4.0, hair_friction=50.0)),
                       ("wind 10 m/s, hair friction",
                        dict(motion="still", wind=10.0, hair_friction=50.0)),
                       # the same wind blowing for 1.5 s before the first frame: the hair
                       # flutters, lifted, instead of peeling off the scalp
                       ("steady wind 10 m/s, hair friction",
                        dict(motion="still", wind=10.0, hair_friction=50.0, lead_in=1.5))):
        root = work / "prediction" / name.replace(" ", "_").replace("/", "").replace(",", "")
        if not (root / "capture.json").exists():
            make_capture(root, preset="tiny", seed=0, progress=False, points=25,
                         hairstyle="straight_long", **size, **over)
        captures[name] = root
    if blender_dev:
        captures["blender_dev"] = blender_dev
    if blender_shake:
        captures["blender_shake"] = blender_shake
    from .capture import load_capture

    results, ceiling, located = {}, [], []
    n_strands = 300 if quick else 2000
    for name, root in captures.items():
        cap = load_capture(root)
        paths = compute_paths(cap, direction="both")
        for roots in ("free", "head"):
            res = evaluate_prediction(cap, paths, deltas=(-1, 1, 3), max_frames=4,
                                      max_strands=n_strands, roots=roots)
            results[f"{name}, root {roots}"] = res
        row, loc = _prediction_ceiling(name, cap, paths, results[f"{name}, root head"], n_strands)
        ceiling.append(row)
        located.append(loc)
    sp = prediction_speed(n_strands=1000 if quick else 10000, points=25, views=12)
    return ["## Strand prediction along motion paths (§4.2)", "",
            "GT strands at t predicted to t + Δ from the motion paths of every view where they "
            "are visible (Gauss–Newton over the projections, length and Laplacian terms "
            "relative to ξ_t, then spatial coherence over 3D neighbours); baselines: no "
            "motion, and DIS flow (chained) triangulated per particle. Paths of row *and* "
            "column slices (`direction=\"both\"`), each strand using the slices that cross it "
            "best (rows where its projection is steeper than 45°, columns elsewhere: the "
            "paper's remedy of §6 / Fig. 11 for hair lifted by wind). Root *free*, or *head*: "
            "held at its position moved by the head's rigid motion (as §5.3 does), and the "
            "parts of strands that fewer than two views see move with the head too where "
            "the head does not drive the hair (`min_views_located`, `head_driven`). Targets "
            "from the paths alone here; with each view's DIS flow too in the next table. "
            "3D point error in mm:", "",
            format_prediction_table(results), "",
            "What each part gives (Δ = 1, root on the head, % of the no-motion error): "
            "*per strand, rows* is the paper's prediction: row slices (its choice), each "
            "strand alone (`coherence_sigma=0`, its segment lengths restored afterwards), "
            "every particle moved by what the paths and the strand's shape terms say; "
            "*coherent, rows* adds the spatial coherence "
            "over 3D neighbours; *rows + columns* also uses column slices; *+ unseen follow "
            "a still head* is the default (the table above): particles that fewer than two "
            "views see at t (one view leaves the depth free) move with the head instead, "
            "unless the head drives the hair (`head_driven`: it moves the located particles "
            "at least half as far as the prediction does — a shaking or nodding head, where "
            "the hidden hair lags with its seen neighbours; wind on a still head is not); "
            "*oracle* is the same solver on perfect motion paths (the exact row and column "
            "crossings of the GT strands where visible, slices chosen as for the paths; the "
            "middle 2 of the 4 frames, 1000 strands: slow), the ceiling that better paths "
            "could reach; *own crossings* is that oracle with each strand given only its "
            "own crossings (the paths within 0.05 px of it at t) and solved by plain least "
            "squares (no robust weights, density cap or coherence, which only help against "
            "paths of other hair): the ceiling with a perfect assignment of paths to strands "
            "too, where the strand is seen (the oracle and this one also move the parts no "
            "two views see with the head); *ideal* "
            "is what perfect image measurements could give at all: the "
            "exact GT motion less its component along the strand (no view sees a strand "
            "slide along itself), lengths restored from the root as the prediction does "
            "(`along_strand_ceiling`); DIS is the flow baseline above; *constant "
            "velocity* extrapolates each GT strand's motion of the frame before "
            "(`constant_velocity_error`): a tracker with an exact history would get it "
            "without the images — a reference for §5, which has a history, though a "
            "reconstructed one whose errors the extrapolation doubles. "
            "*Incoherence, 3D*: how differently neighbouring hair moves in the GT (error of "
            "predicting a point's displacement by the mean of other strands' points within "
            "2 mm, as a share of the displacement; `motion_incoherence`); *across, 2D*: the "
            "same in each view's image for the motion across the strand, over the visible "
            "hair within 2 px (`image_motion_incoherence`; what even perfect paths near a "
            "strand say about that strand). Without hair–hair friction our simulated strands "
            "under wind flutter on their own (*wind*); *wind preset* couples them "
            "(`hair_friction=50` /s: the motion of the `wind` preset); *wind 10 m/s* "
            "couples them and blows harder so that the hair still moves. These three start as "
            "the wind reaches full strength (0.3 s lead-in): the hair is peeling off the scalp "
            "and sliding along itself. The *steady* one has blown for 1.5 s: the hair "
            "flutters, lifted.", "",
            "*+ DIS flow targets* adds each view's DIS flow (medium) as a second source of "
            "targets beside the paths (`dynhair.motion.flow.DenseFlow`: each visible part of "
            "a projected strand sampled every `flow_spacing` = 10 px, each sample's target "
            "where the flow takes it; the spacetime stage's default `motion=\"both\"`); "
            "*flow only* uses the flow without the paths. Both with the defaults otherwise.", "",
            "| capture | per strand, rows | coherent, rows | rows + columns | + unseen follow "
            "a still head | + DIS flow targets | flow only | oracle | own crossings | ideal | DIS | "
            "constant velocity | incoherence, 3D | across, 2D |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
            *ceiling, "",
            "Where the images can locate hair at all: the particles that two or more views "
            "see at t (*located*; the same runs, Δ = 1, root on the head, % of the no-motion "
            "error on those particles). *Share of motion*: their part of the no-motion error "
            "of all particles. What no two views see moves with the head in the prediction; "
            "under wind the hair moves without it, so that part stays at about its no-motion "
            "error whatever the paths, and the whole-hair share cannot fall much below "
            "100 % less the share of motion.", "",
            "| capture | located particles | share of motion | paths (default) | "
            "+ DIS flow targets | flow only | oracle | own crossings | DIS |",
            "|---|---|---|---|---|---|---|---|---|",
            *located, "",
            f"Speed: {sp.get('strands_per_second', float('nan')):.0f} strands/s per core for "
            f"{sp.get('strands', '?')} strands × 25 points × 12 views (synthetic frame, "
            f"paths from the strands' own crossings, {sp.get('targets_per_strand', float('nan')):.0f} "
            "targets per strand).", ""]


SECTIONS = ("capture", "simulation", "preprocess", "motion", "prediction", "prediction_former",
            "ribbons", "depth_ladder", "static_speed", "strands", "strands_former",
            "calibration")
#: the heading (prefix) of the BENCHMARKS.md section each name of SECTIONS writes
HEADINGS = {"capture": "## Synthetic capture", "simulation": "## Simulation stability",
            "preprocess": "## §3 preprocessing", "motion": "## Motion paths (§4.1)",
            "prediction": "## Strand prediction along motion paths (§4.2)",
            "prediction_former": "## §4.2 prediction against the former code",
            "ribbons": "## Directed hair ribbons (§3)", "depth_ladder": "## §3 depth ladder",
            "static_speed": "## §3 speed against the former code",
            "strands": "## Spacetime strands (§5)",
            "strands_former": "## §5 speed against the former code",
            "calibration": "## Rig calibration"}
#: one-off sections of BENCHMARKS.md that a section's rerun replaces (dropped from the file)
SUPERSEDED = {"ribbons": ("## §3 speed per frame·view (issue 23)",
                          "## §3 ribbons with the issue 23 default")}
FORMER_PREDICT = "ea95bd9"       # the §4.2 solver before the Levenberg–Marquardt one


def _splice(old_text: str, new_lines: list[str], heading: str) -> str:
    """Replace the ``## `` block starting with ``heading`` in ``old_text`` by ``new_lines``
    (appended when the old text has no such block)."""
    lines = old_text.split("\n")
    starts = [i for i, ln in enumerate(lines) if ln.startswith("## ")]
    at = [i for i in starts if lines[i].startswith(heading)]
    if not at:
        return "\n".join([*lines, *new_lines])
    nxt = [i for i in starts if i > at[0]]
    return "\n".join([*lines[:at[0]], *new_lines, *lines[nxt[0] if nxt else len(lines):]])


def run_benchmarks(out_path="BENCHMARKS.md", quick: bool = False, blender_dev=None,
                   workdir=None, blender_shake=None, only=None) -> Path:
    """Run every benchmark and write the Markdown file; returns its path.

    ``quick`` uses a small capture (for a smoke test); ``blender_dev`` is the path of the
    Blender-rendered capture (default: ``../shared/data/blender_dev`` when it exists),
    ``blender_shake`` the Blender head shake (default: ``blender_shake`` beside it).
    ``only``: names of :data:`SECTIONS` to rerun, each replacing its own section of the
    existing file (the rest is kept as it was, and the header says which sections this run
    regenerated); None reruns everything.
    """
    from .synth import make_capture

    only = None if only is None else [str(x) for x in only]
    unknown = sorted(set(only or ()) - set(SECTIONS))
    if unknown:
        raise ValueError(f"unknown benchmark section(s) {unknown}; choose from {list(SECTIONS)}")
    out_path = Path(out_path)
    if only is not None and not out_path.exists():
        raise FileNotFoundError(f"{out_path}: nothing to update; run `dynhair bench` without "
                                "--only first")
    want = set(SECTIONS if only is None else only)
    tmp = tempfile.TemporaryDirectory(prefix="dynhair-bench-") if workdir is None else None
    work = Path(workdir or tmp.name)
    work.mkdir(parents=True, exist_ok=True)
    preset = "tiny" if quick else "standard"
    bdev = Path(blender_dev) if blender_dev else \
        Path(__file__).resolve().parents[2].parent / "shared" / "data" / "blender_dev"
    bdev = bdev if (bdev / "capture.json").exists() else None
    bshake = (bdev or Path("/nonexistent")).parent / "blender_shake" if blender_shake is None \
        else Path(blender_shake)
    bshake = bshake if (bshake / "capture.json").exists() else None
    cycles = {k: v for k, v in (("blender_dev", bdev), ("blender_shake", bshake)) if v}
    machine = (f"{platform.machine()}, {platform.python_version()}, "
               f"{__import__('os').cpu_count()} CPU cores (shared machine: seconds are noisy)")
    header = ["# dynhair benchmarks", "",
              f"Regenerated by `make bench` (`dynhair bench`) on {time.strftime('%Y-%m-%d')}, "
              f"{machine}.", ""]
    blocks = {}                           # heading prefix → lines
    cap = work / f"synth_{preset}"
    if want & {"capture", "preprocess"} and not (cap / "capture.json").exists():
        make_capture(cap, preset=preset, seed=0, progress=False)
    if "capture" in want:
        info = json.loads((cap / "synth.json").read_text())
        cfg, tim = info["config"], info["timings"]
        total = sum(tim.values())
        blocks["## Synthetic capture"] = [
            "## Synthetic capture (`dynhair synth --preset " + preset + "`)", "",
            f"{cfg['views']} views × {cfg['frames']} frames, {cfg['width']}×{cfg['height']}, "
            f"{cfg['strands']} strands × {info['simulation'].get('points', cfg['points'])} points, "
            f"`{cfg['hairstyle']}`, head `{cfg['motion']}`, {cfg['blur_samples']} motion-blur "
            "samples per frame.", "",
            "| step | seconds |", "|---|---|",
            *[f"| {k.removesuffix('_s').replace('_', ' ')} | {v:.1f} |" for k, v in tim.items()],
            f"| **total** | **{total:.1f}** ({total / 60:.1f} min) |", "",
            f"Renderer: {info['render']['seconds_per_view_frame']:.2f} s per view·frame "
            "(one process per view, one numba thread each).", ""]
    if "simulation" in want:
        blocks["## Simulation stability"] = ["## Simulation stability", "",
                                             *_stability_table(quick), ""]
    if "preprocess" in want:
        pre = ["## §3 preprocessing against ground truth", "",
               "| capture | measure | value |", "|---|---|---|",
               *_preprocess_rows(f"synthetic `{preset}`", cap, work / f"run_{preset}")]
        if bdev is not None:
            # two painted masks: train on cam00, score on cam03
            pre += _preprocess_rows("`blender_dev` (Cycles)", bdev, work / "run_blender_dev",
                                    holdout=("cam03",))
        blocks["## §3 preprocessing"] = [
            *pre, "", "Chessboard: OpenCV corners where found in ≥ 2 views, else a model fit "
            "of the board pattern to every facing view (hair hides the corners in "
            "`blender_dev`). Masks: GMM colour+texture classifier trained on the painted masks "
            "only.", ""]
    if "motion" in want:
        blocks["## Motion paths (§4.1)"] = _motion_section(work, quick, bdev, bshake)
    if "prediction" in want:
        blocks["## Strand prediction along motion paths (§4.2)"] = \
            _prediction_section(work, quick, bdev, bshake)
    if "prediction_former" in want:
        blocks["## §4.2 prediction against the former code"] = _prediction_former_section(
            work, quick, bshake)
    rig = (bdev.parent / "blender_rig") if bdev is not None else None
    rig = rig if rig is not None and (rig / "capture.json").exists() else None
    if want & {"ribbons", "depth_ladder"}:
        from .bench_static import depth_ladder_section, ribbons_section

        synth = _strand_captures(work, quick, frames=1)
        # the 21-view rig only in a full run (the quick smoke run keeps to small captures)
        blender = {**cycles, **({"blender_rig": rig} if rig is not None and not quick else {})}
        if "ribbons" in want:
            blocks["## Directed hair ribbons (§3)"] = ribbons_section(work, synth, blender, quick)
        if "depth_ladder" in want:
            blocks["## §3 depth ladder"] = depth_ladder_section(
                {**{k: (v, "gt") for k, v in synth.items()},
                 **{k: (v, "gtproj") for k, v in blender.items()}}, quick)
    if "static_speed" in want:
        from .bench_static import static_speed_section

        blocks["## §3 speed against the former code"] = static_speed_section(work, quick, rig)
    if "calibration" in want:
        from .bench_calibration import calibration_section

        blocks["## Rig calibration"] = calibration_section(work, quick)
    if want & {"strands", "strands_former"}:
        from .bench_strands import former_section, spacetime_section

        std = _strand_captures(work, quick)["standard"]
        if "strands" in want:
            blocks["## Spacetime strands (§5)"] = spacetime_section(
                work, quick, {"standard": std, **cycles}, rig)
        if "strands_former" in want:
            tiny = work / "strands" / "tiny"
            if not (tiny / "capture.json").exists():
                make_capture(tiny, preset="tiny", seed=0, progress=False)
            # the unseen 8-view capture: 8 views at 512×384, 8 frames, 2000 roots
            std8 = work / "strands" / "standard_8x512"
            if not (std8 / "capture.json").exists():
                make_capture(std8, preset="standard", seed=0, progress=False,
                             **(dict(views=2, width=160, height=120, frames=4) if quick else
                                dict(views=8, width=512, height=384, frames=8)))
            pick = {"synthetic standard, 8 views 512×384": (std8, 300 if quick else 2000,
                                                            range(0, 4 if quick else 8))}
            if rig is not None:
                pick["blender_rig"] = (rig, 300 if quick else 500, range(0, 3))
            blocks["## §5 speed against the former code"] = former_section(
                work, quick, pick, tiny)
    # each section names the command that regenerates it, under its heading
    named = {h: n for n, h in HEADINGS.items()}
    blocks = {h: [b[0], "", f"*Regenerate: `dynhair bench --only {named[h]}`.*", *b[1:]]
              for h, b in blocks.items()}
    if only is None:
        text = "\n".join([*header, *[ln for b in blocks.values() for ln in b]])
    else:
        # the old header stays (it dates the full run); each partial run adds a line to it
        old_lines = out_path.read_text().split("\n")
        first = next((i for i, ln in enumerate(old_lines) if ln.startswith("## ")), len(old_lines))
        head = [ln for ln in old_lines[:first] if ln.strip()]
        head.append(f"Sections {', '.join(only)} rerun by `dynhair bench --only "
                    f"{','.join(only)}` on {time.strftime('%Y-%m-%d')}, {machine}; the "
                    "others are from the run above.")
        text = "\n".join([head[0], "", *[ln for h in head[1:] for ln in (h, "")],
                          *old_lines[first:]])
        for heading, lines in blocks.items():
            text = _splice(text, lines, heading)
            for gone in SUPERSEDED.get(named[heading], ()):
                text = _splice(text, [], gone)
    out_path.write_text(text)
    if tmp is not None:
        tmp.cleanup()
    return out_path


# ---------------------------------------------------------------- §3 ribbons and §5 strands

def _strand_captures(work: Path, quick: bool, frames: int | None = None) -> dict:
    """The synthetic captures of the §3 / §5 sections: the standard and wind presets.

    ``frames=1``: the issue's 12 views × 640×480, one frame (§3 is per frame). Otherwise 8
    views × 320×240 × 6 frames, so that §5's EM (every strand warped to 6 neighbouring
    frames per iteration) fits in the benchmark's time."""
    from .synth import make_capture

    if quick:
        small = dict(views=2, width=160, height=120, frames=4, strands=600)
    elif frames == 1:
        small = dict(frames=1)
    else:
        small = dict(views=8, width=320, height=240, frames=6)
    out = {}
    for name, preset, extra in (("standard", "standard", {}), ("wind", "wind", {"strands": 5000})):
        cap = work / ("ribbons" if frames == 1 and not quick else "strands") / name
        if not (cap / "capture.json").exists():
            make_capture(cap, preset=preset, seed=0, progress=False, **{**extra, **small})
        out[name] = cap
    return out


def _prediction_former_section(work: Path, quick: bool, blender_shake=None,
                               former: str = FORMER_PREDICT) -> list[str]:
    """§4.2 prediction of today's code beside ``former``'s: speed on a synthetic frame,
    accuracy on a synthetic 8-view capture and on ``blender_shake`` (their ``paths`` stage)."""
    from .capture import load_capture
    from .evaluate.prediction_former import (
        former_accuracy,
        former_speed,
        former_tables,
        load_former_predict,
    )
    from .stages import run_stages
    from .stages.motion import read_view_paths
    from .synth import make_capture

    old = load_former_predict(former, work / "former")
    speed = former_speed(old, strands=500 if quick else 10000, views=8)
    std = work / "prediction_former" / "std"
    if not (std / "capture.json").exists():
        make_capture(std, preset="tiny" if quick else "standard", seed=0, progress=False,
                     **(dict(frames=5) if quick else dict(views=8, frames=8, width=320,
                                                           height=240)))
    accuracy = {}
    for name, cap in (("std", std), ("blender_shake", blender_shake)):
        if cap is None or (quick and name != "std"):
            continue
        run = work / "prediction_former" / f"run_{name}"
        run_stages(cap, run, only=["paths"], progress=False)
        c = load_capture(cap)
        deltas = (-1, 1) if quick else (-3, -2, -1, 1, 2, 3)
        accuracy[name] = former_accuracy(old, c, {v: read_view_paths(run, v)
                                                  for v in c.view_names},
                                         strands=100 if quick else 1000, deltas=deltas)
    return ["## §4.2 prediction against the former code (speed and accuracy)", "",
            f"`dynhair bench --only prediction_former` "
            "(`dynhair.evaluate.prediction_former`; NUMBA_NUM_THREADS=1 for the CPU seconds): "
            f"`predict_strands` of commit {former} (its `src/dynhair/predict/` from `git "
            "archive`, imported beside today's) and of today, on the same inputs. *std*: "
            "`dynhair synth --preset standard --views 8 --frames 8 --set width=320 --set "
            "height=240`, its motion paths by `dynhair run CAPTURE -o RUN --stages paths`.", "",
            *former_tables(speed, accuracy, former)]
