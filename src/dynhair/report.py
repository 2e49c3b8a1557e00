"""A Markdown report with pictures of a capture and a run (what ``make demo`` writes).

``write_report(capture_path, run_dir, out_dir)`` scores every stage that has ground truth
(:mod:`dynhair.evaluate.preprocess`), draws overlays a person can check at a glance, and
writes ``out_dir/report.md`` next to the images it references (``out_dir/figures/``, paths
relative to the report, the capture's contact sheet copied there), and the same content as
``out_dir/report.html`` (:func:`markdown_to_html`), which opens from disk in a browser.
"""

from __future__ import annotations

import html
import json
import re
from pathlib import Path

import numpy as np


def _fmt(x, nd=2) -> str:
    return "n/a" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.{nd}f}"


def _overlay_masks(capture, run_dir: Path, view: str, frame: int, path: Path) -> None:
    """Image with the predicted hair mask outlined in green and GT hair (if any) in red."""
    import cv2

    from .pipeline.stage import Item

    img = capture.view(view).source.read(frame)[:, :, ::-1].copy()
    pred = cv2.imread(str(run_dir / "hair_masks" / Item(view=view, frame=frame).name /
                          "mask.png"), cv2.IMREAD_GRAYSCALE)
    gt_path = capture.root / "gt" / "masks" / view / f"{frame:04d}.png"
    if gt_path.exists():
        gt = (cv2.imread(str(gt_path), cv2.IMREAD_GRAYSCALE) > 127).astype(np.uint8)
        cs, _ = cv2.findContours(gt, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(img, cs, -1, (0, 0, 255), 1)
    cs, _ = cv2.findContours((pred > 127).astype(np.uint8), cv2.RETR_EXTERNAL,
                             cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(img, cs, -1, (0, 255, 0), 1)
    cv2.imwrite(str(path), img)


def _overlay_board_and_gt(capture, run_dir: Path, view: str, frame: int, path: Path) -> None:
    """Detected chessboard corners (yellow), the tracked head's board (magenta crosses) and,
    on synthetic captures, visible GT strand points (cyan dots)."""
    import cv2

    from .pipeline.stage import Item

    v = capture.view(view)
    img = v.source.read(frame)[:, :, ::-1].copy()
    scale = max(1, 640 // v.camera.width)
    img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    if (capture.root / "gt" / "visibility").is_dir():
        from .synth.capture import load_visibility

        gt = capture.load_ground_truth(frame, frame + 1)[0].reshape(-1, 3)
        vis = load_visibility(capture.root, view)[frame].ravel()
        uv, _ = v.camera.project(gt[vis])
        for x, y in (uv[:: max(1, len(uv) // 1500)] * scale).astype(int):
            cv2.circle(img, (int(x), int(y)), 1, (255, 255, 0), -1)
    corners = np.load(run_dir / "chessboard" / Item(view=view, frame=frame).name / "corners.npy")
    for x, y in corners[np.isfinite(corners).all(1)] * scale:
        cv2.circle(img, (int(x), int(y)), 3, (0, 255, 255), 1)
    track = run_dir / "head_tracking" / "capture" / "head_track.npz"
    if track.exists() and capture.chessboard:
        with np.load(track) as z:
            R, t = z["R"][frame], z["t"][frame]
        P = np.asarray(capture.chessboard["corners_head"]) @ R.T + t
        uv, depth = v.camera.project(P)
        for x, y in uv[depth > 0] * scale:
            cv2.drawMarker(img, (int(x), int(y)), (255, 0, 255), cv2.MARKER_CROSS, 6, 1)
    cv2.imwrite(str(path), img)


def _hair_mask(cap, run_dir: Path, view: str, frame: int):
    """(H, W) bool hair of a view and frame: the run's mask, else the GT coverage, else None."""
    import cv2

    from .pipeline.stage import Item

    for f in (run_dir / "hair_masks" / Item(view=view, frame=frame).name / "mask.png",
              cap.root / "gt" / "masks" / view / f"{frame:04d}.png"):
        if f.exists():
            m = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
            if m is not None:
                return m > 127
    return None


def _slice_through_hair(cap, run_dir: Path, fallback_view: str):
    """The view and image row to draw as the slice figure: the row with the most motion-path
    samples on hair (the run's hair mask of the middle frame, so that long paths through the
    hair win over the chessboard, skin or neck), and the columns those samples span.

    Returns ``(view, row, (x0, x1) or None, paths on it, mean length in frames)``; the
    middle row of ``fallback_view`` when no view has paths.
    """
    best = None
    mid = cap.num_frames // 2
    for name in cap.view_names:
        f = run_dir / "paths" / name / "paths.npz"
        if not f.exists():
            continue
        with np.load(f) as z:
            rows, path, x = z["slice"], z["path"], z["x"]
        if rows.size == 0:
            continue
        hair = _hair_mask(cap, run_dir, name, mid)
        if hair is not None and hair.shape[0] > rows.max():
            xi = np.clip(np.round(x).astype(np.int64), 0, hair.shape[1] - 1)
            on_hair = hair[rows, xi]
        else:
            on_hair = np.ones(rows.shape, bool)
        if not on_hair.any():
            continue
        per_row = np.bincount(rows[on_hair])
        r = int(np.argmax(per_row))
        if best is None or per_row[r] > best[0]:
            on = (rows == r) & on_hair
            n = len(np.unique(path[on]))
            best = (int(per_row[r]), name, r, (int(np.floor(x[on].min())), int(np.ceil(x[on].max()))),
                    n, float(per_row[r]) / max(n, 1))
    if best is None:
        return fallback_view, cap.view(fallback_view).camera.height // 2, None, 0, 0.0
    return best[1:]


def _frames_list(pairs) -> str:
    """[("cam00", 0), ("cam04", 0)] → "cam00 frame 0, cam04 frame 0"."""
    return ", ".join(f"{v} frame {int(f)}" for v, f in pairs) or "none"


def _and_list(items) -> str:
    """[0, 2, 5] → "0, 2 and 5"."""
    items = [str(i) for i in items]
    return " and ".join([", ".join(items[:-1]), items[-1]]) if len(items) > 1 else "".join(items)


def _seconds_list(timings: dict) -> str:
    """{"simulation_s": 31.2, ...} → "simulation 31.2 s, ..."."""
    return ", ".join(f"{k.removesuffix('_s').replace('_', ' ')} {float(v):.1f} s"
                     for k, v in timings.items())


def _motion_section(cap, run_dir: Path, figs: Path, view: str) -> list[str]:
    """Motion-path statistics, a slice figure (paper Figs. 5–6) and, with GT, the error."""
    if not (run_dir / "paths").is_dir():
        return []
    from .motion.figures import slice_figure_for_view

    stats = [json.loads((run_dir / "paths" / v / "stats.json").read_text())
             for v in cap.view_names if (run_dir / "paths" / v / "stats.json").exists()]
    lines = ["## Motion paths (§4.1)", "",
             f"{sum(s['paths'] for s in stats)} paths over {len(stats)} views, mean length "
             f"{np.mean([s['mean_length'] for s in stats]):.1f} frames, "
             f"{np.mean([s['seconds'] for s in stats]):.2f} s per view.", ""]
    view, row, cols, n_paths, mean_len = _slice_through_hair(cap, run_dir, view)
    v = cap.view(view)
    crop = None if cols is None else (max(0, cols[0] - 10), min(v.camera.width, cols[1] + 11))
    slice_figure_for_view(v.source, row, figs / "motion_paths.png", crop=crop,
                          scale=max(3, 600 // (crop[1] - crop[0]) if crop else 3),
                          title=f"{view} row {row}, frames 0-{cap.num_frames - 1}: slice, "
                                "direction, confidence, paths")
    lines += ["![motion paths](figures/motion_paths.png)", "",
              f"View {view}, image row {row}, over frames 0–{cap.num_frames - 1} (time runs "
              f"down): the slice, the hybrid detector's direction (hue, see the wheel; "
              f"brightness = confidence), its confidence, and the traced paths. The row is the "
              f"one with the most motion-path samples on hair ({n_paths} paths there, mean "
              f"length {mean_len:.1f} frames on hair)." if n_paths else
              f"View {view}, image row {row}, over frames 0–{cap.num_frames - 1} (time runs "
              "down): the slice, the detector's direction (hue, see the wheel), its confidence "
              "and the traced paths.", ""]
    if cap.ground_truth is not None:
        from .evaluate.motion import evaluate_motion

        res = evaluate_motion(cap, run_dir, deltas=(1,), max_points=2000,
                              methods=("paths", "dis", "zero"))
        lines += ["Against ground truth (Δ = 1 frame, point-to-curve error in px; *common*: "
                  "on the points every method predicts):", "",
                  "| method | coverage | median | p90 | common median | common p90 |",
                  "|---|---|---|---|---|---|"]
        for m, r in res["methods"].items():
            c, cc = r["curve"][1], r["curve_common"][1]
            lines.append(f"| {m} | {_fmt(100 * r['coverage'][1], 1)} % | {_fmt(c['median'])} | "
                         f"{_fmt(c['p90'])} | {_fmt(cc['median'])} | {_fmt(cc['p90'])} |")
        lines += ["", f"GT motion at Δ = 1: median {_fmt(res['gt_motion_px'][1]['median'])} px "
                  f"({res['num_points']} query points).", ""]
    return lines


def _prediction_section(cap, run_dir: Path, figs: Path, view: str) -> list[str]:
    """§4.2: GT strands predicted one frame ahead, scored; and a picture (Δ = 3, so that the
    motion shows)."""
    from .evaluate.prediction import evaluate_prediction, share_of_no_motion
    from .evaluate.prediction_figure import prediction_figure
    from .evaluate.prediction_limits import capture_limits, describe_limits

    res = evaluate_prediction(cap, run_dir, deltas=(1,), max_frames=2, max_strands=500,
                              roots="head")
    lines = ["## Strand prediction along motion paths (§4.2)", "",
             f"GT strands at t moved to t + 1 by the motion paths of every view "
             f"({res['num_strands']} strands, frames {_and_list(res['frames'])}, root held on the head, "
             "the parts no two views see moving with it); 3D point error in mm, and as a "
             "share of the no-motion error over all particles and over those two or more "
             "views see (*located*):", "",
             "| method | mean | p90 | % of no motion | located: % of no motion |",
             "|---|---|---|---|---|"]
    for m, r in res["methods"].items():
        p = r["point"][1]
        lines.append(f"| {m} | {_fmt(p['mean'])} | {_fmt(p['p90'])} | "
                     f"{_fmt(100 * share_of_no_motion(res, m, 1), 1)} % | "
                     f"{_fmt(100 * share_of_no_motion(res, m, 1, 'point_located'), 1)} % |")
    lines += ["", describe_limits(capture_limits(cap, res["frames"]))]
    t = min(cap.num_frames // 2, cap.num_frames - 4)
    if t >= 0:
        fig = prediction_figure(cap, run_dir, view, t, figs / "prediction.png", delta=3)
        lines += ["", "![prediction](figures/prediction.png)", "",
                  f"View {view}, {fig['strands']} strands visible there: grey at frame {t}, green "
                  f"where they are at frame {t + 3}, red where the motion paths put them "
                  f"(mean error {_fmt(fig['paths_mm'])} mm; {_fmt(fig['zero_mm'])} mm had they "
                  "not moved).", ""]
    return lines


_INLINE = [
    (re.compile(r"!\[([^\]]*)\]\(([^)\s]+)\)"), r'<img src="\2" alt="\1">'),
    (re.compile(r"\[([^\]]+)\]\(([^)\s]+)\)"), r'<a href="\2">\1</a>'),
    (re.compile(r"`([^`]+)`"), r"<code>\1</code>"),
    (re.compile(r"\*\*([^*]+)\*\*"), r"<strong>\1</strong>"),
    (re.compile(r"(?<![\w*])\*([^*\s][^*]*)\*(?![\w*])"), r"<em>\1</em>"),
]
_CSS = ("body{font-family:system-ui,sans-serif;max-width:60em;margin:2em auto;padding:0 1em;"
        "line-height:1.45;color:#222}img{max-width:100%;height:auto;image-rendering:pixelated}"
        "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:.25em .6em;"
        "text-align:right}td:first-child,th:first-child{text-align:left}code{background:#f3f3f3;"
        "padding:0 .2em}")


def _inline(text: str) -> str:
    out = html.escape(text, quote=False)
    for pattern, repl in _INLINE:
        out = pattern.sub(repl, out)
    return out


def markdown_to_html(markdown: str, title: str = "dynhair report") -> str:
    """The Markdown this module writes, as one self-contained HTML page.

    Handles what :func:`write_report` emits: ``#``–``###`` headings, paragraphs, ``- ``
    lists, pipe tables, images and links (their relative paths kept, so the page opens
    from disk with no server), ``code``, ``**bold**`` and ``*italics*``. Not a general
    Markdown parser.

    >>> print(markdown_to_html("# T\\n\\nSome `x` and *y*.\\n\\n| a | b |\\n|---|---|\\n| 1 | 2 |",
    ...                        "t").split("<body>")[1].split("</body>")[0].strip())
    <h1>T</h1>
    <p>Some <code>x</code> and <em>y</em>.</p>
    <table>
    <tr><th>a</th><th>b</th></tr>
    <tr><td>1</td><td>2</td></tr>
    </table>
    """
    body: list[str] = []
    blocks = re.split(r"\n\s*\n", markdown.strip())
    for block in blocks:
        lines = block.split("\n")
        first = lines[0]
        if m := re.match(r"(#{1,3}) (.*)", first):
            level = len(m.group(1))
            body.append(f"<h{level}>{_inline(m.group(2))}</h{level}>")
            rest = "\n".join(lines[1:]).strip()
            if rest:
                body.append(f"<p>{_inline(rest)}</p>")
        elif all(line.startswith("|") for line in lines):
            rows = [[c.strip() for c in line.strip().strip("|").split("|")] for line in lines]
            body.append("<table>")
            for i, cells in enumerate(rows):
                if all(re.fullmatch(r":?-+:?", c) for c in cells):
                    continue
                tag = "th" if i == 0 and len(rows) > 1 and set(rows[1][0]) <= set(":-") else "td"
                body.append("<tr>" + "".join(f"<{tag}>{_inline(c)}</{tag}>" for c in cells) + "</tr>")
            body.append("</table>")
        elif all(line.startswith("- ") for line in lines):
            body.append("<ul>" + "".join(f"<li>{_inline(line[2:])}</li>" for line in lines) + "</ul>")
        elif len(lines) == 1 and re.fullmatch(r"!\[[^\]]*\]\([^)\s]+\)", first):
            body.append(f"<figure>{_inline(first)}</figure>")
        else:
            body.append(f"<p>{_inline(' '.join(lines))}</p>")
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<title>{html.escape(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
            + "\n".join(body) + "\n</body>\n</html>\n")


def _progress(enabled: bool, total: int):
    """A rich bar on stderr laid out like the pipeline's; ``(bar, advance(label))``."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    bar = Progress(TextColumn("[bold]{task.description:<22}"), BarColumn(), MofNCompleteColumn(),
                   TimeElapsedColumn(), console=Console(stderr=True), disable=not enabled)
    task = bar.add_task("report: scores", total=total)

    def advance(next_label: str) -> None:
        bar.update(task, advance=1, description=f"report: {next_label}")

    return bar, advance


def write_report(capture_path, run_dir, out_dir, progress: bool = False) -> Path:
    """Score the run against ground truth and write ``out_dir/report.md`` with figures, and
    the same as ``out_dir/report.html``.

    Parameters
    ----------
    capture_path : the capture folder.
    run_dir : the run folder.
    out_dir : where ``report.md``, ``report.html``, ``report.json`` and ``figures/`` go.
    progress : show a progress bar (on stderr) over the report's steps.

    Returns the report's path; the figures dict is also written as ``report.json``.
    """
    bar, advance = _progress(progress, 5)
    with bar:
        return _write_report(capture_path, run_dir, out_dir, advance)


def _write_report(capture_path, run_dir, out_dir, advance) -> Path:
    from .capture import load_capture
    from .evaluate.preprocess import evaluate_preprocessing

    cap = load_capture(capture_path)
    run_dir, out_dir = Path(run_dir), Path(out_dir)
    figs = out_dir / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    scores = evaluate_preprocessing(cap, run_dir)
    advance("overlays")
    synth_info = cap.root / "synth.json"
    synth = json.loads(synth_info.read_text()) if synth_info.exists() else None
    (out_dir / "report.json").write_text(json.dumps({"scores": scores, "synth": synth}, indent=1))

    mid = cap.num_frames // 2
    facing = scores["chessboard"].get("facing_views") or cap.view_names[:1]
    back = cap.view_names[len(cap.view_names) // 2]
    _overlay_masks(cap, run_dir, back, mid, figs / "hair_mask.png")
    _overlay_board_and_gt(cap, run_dir, facing[0], mid, figs / "board_and_gt.png")
    advance("motion paths")
    lines = [f"# dynhair report — `{cap.root}`", ""]
    lines += [f"{len(cap.views)} views × {cap.num_frames} frames at {cap.fps:g} fps, "
              f"{cap.views[0].camera.width}×{cap.views[0].camera.height}; run folder `{run_dir}`.",
              ""]
    if (cap.root / "contact_sheet.png").exists():  # copied: the report's pictures travel with it
        import shutil

        shutil.copyfile(cap.root / "contact_sheet.png", figs / "contact_sheet.png")
        lines += ["## The capture", "", "![contact sheet](figures/contact_sheet.png)", "",
                  f"Every view ({', '.join(cap.view_names)}) at frame {mid}.", ""]
    if synth:
        sim, rend, cfg = synth["simulation"], synth["render"], synth["config"]
        ratio = np.asarray(sim["turning_angle_ratio"])
        lines += [f"Synthetic: preset `{synth['preset']}`, seed {synth['seed']}, "
                  f"{cfg['strands']} strands, hairstyle `{cfg['hairstyle']}`, motion `{cfg['motion']}`"
                  f", wind {cfg['wind']} m/s. Simulation: turning angle per joint "
                  f"{_fmt(ratio.min())}–{_fmt(ratio.max())}× rest, segment-length error "
                  f"{sim['max_length_error']:.2e}, max penetration {sim['max_penetration'] * 1e3:.2f} mm. "
                  f"Render {rend['seconds_per_view_frame']:.2f} s per view·frame "
                  f"(synthesis took {_seconds_list(synth['timings'])}).", ""]
    ht = scores["head_tracking"]
    if ht:
        lines += ["## Head tracking (chessboard + multi-view PnP)", "",
                  "| | median | p90 | max |", "|---|---|---|---|",
                  f"| rotation error (deg) | {_fmt(ht['rotation_deg']['median'])} | "
                  f"{_fmt(ht['rotation_deg']['p90'])} | {_fmt(ht['rotation_deg']['max'])} |",
                  f"| translation error (mm) | {_fmt(ht['translation_mm']['median'])} | "
                  f"{_fmt(ht['translation_mm']['p90'])} | {_fmt(ht['translation_mm']['max'])} |",
                  "", f"Source `{ht['source']}`; {ht['frames_ok']}/{ht['frames']} frames measured "
                  "(the rest interpolated).", ""]
    cb = scores["chessboard"]
    if cb:
        per_view = ", ".join(f"{v} {100 * r:.0f} %" for v, r in cb.get("per_view", {}).items())
        lines += [f"OpenCV found the board in {cb['detection_rate'] * 100:.0f} % of the frames of "
                  f"the views facing it ({per_view or 'none'}).", ""]
    lines += ["![board and GT](figures/board_and_gt.png)", "",
              f"View {facing[0]}, frame {mid}. Yellow circles: OpenCV corners; magenta crosses: "
              "the tracked head's board; cyan dots: GT strand points marked visible.", ""]
    hm = scores["hair_masks"]
    lines += ["## Hair masks (GMM background removal)", "",
              f"IoU against {hm['against']}: median {_fmt(hm['iou']['median'], 3)}, worst "
              f"{_fmt(hm['iou']['min'], 3)} over "
              f"{hm['iou']['n']} masks (trained on {_frames_list(hm['trained_on'])}).", "",
              "![hair mask](figures/hair_mask.png)", "",
              f"View {back}, frame {mid}. Green: predicted hair mask; red: ground truth.", ""]
    gp = scores["gt_projection"]
    if gp:
        lines += [f"Ground-truth check: {gp['visible_points_on_hair'] * 100:.1f} % of GT points "
                  "flagged visible fall on rendered hair.", ""]
    lines += _motion_section(cap, run_dir, figs, facing[0])
    advance("strand prediction")
    if cap.ground_truth is not None and (run_dir / "paths").is_dir():
        lines += _prediction_section(cap, run_dir, figs, back)
    advance("writing")
    lines += ["## What is not built yet", "",
              "Directed ribbons (§3), spacetime optimization (§5): see the project's open "
              "issues.", ""]
    path = out_dir / "report.md"
    text = "\n".join(lines)
    path.write_text(text, encoding="utf-8")
    (out_dir / "report.html").write_text(markdown_to_html(text, f"dynhair report — {cap.root.name}"),
                                         encoding="utf-8")
    advance("done")
    return path
