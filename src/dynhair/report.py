"""A Markdown report with pictures of a capture and a run (what ``make demo`` writes).

``write_report(capture_path, run_dir, out_dir)`` only reads: the scores and pictures that
the ``evaluation`` stage computed (:mod:`dynhair.stages.evaluation`), the stages' outputs
through their readers (:mod:`dynhair.stages`), and the capture; it draws overlays a person
can check at a glance and writes ``out_dir/report.md`` next to the images it references
(``out_dir/figures/``, paths relative to the report, the capture's contact sheet and the
evaluation's pictures copied there), and the same content as ``out_dir/report.html``
(:func:`markdown_to_html`), which opens from disk in a browser. It runs no reconstruction
or evaluation step, so writing it is fast and repeatable.
"""

from __future__ import annotations

import html
import json
import re
import shutil
from pathlib import Path

import numpy as np

from .capture import has_gt_visibility, load_capture, read_gt_mask, read_gt_visibility
from .stages import read_stage_timings
from .stages.evaluation import evaluation_figure, read_evaluation
from .stages.motion import has_paths, read_path_stats, read_paths_seconds
from .stages.preprocess import has_head_track, read_corners, read_head_track, read_mask
from .stages.ribbons import ribbons_report_section
from .stages.spacetime import strands_report_section
from .stages.viewer import viewer_report_section

NEEDS_GT = "needs GT"   # what the report says where a figure or score needs ground truth


def _fmt(x, nd=2) -> str:
    return "n/a" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.{nd}f}"


def _overlay_masks(capture, run_dir: Path, view: str, frame: int, path: Path) -> None:
    """Image with the predicted hair mask outlined in green and GT hair (if any) in red."""
    import cv2

    img = capture.view(view).source.read(frame)[:, :, ::-1].copy()
    pred = read_mask(run_dir, view, frame)
    cov = read_gt_mask(capture, view, frame)
    if cov is not None:
        gt = (cov > 127).astype(np.uint8)
        cs, _ = cv2.findContours(gt, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(img, cs, -1, (0, 0, 255), 1)
    cs, _ = cv2.findContours(pred.astype(np.uint8), cv2.RETR_EXTERNAL,
                             cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(img, cs, -1, (0, 255, 0), 1)
    cv2.imwrite(str(path), img)


def _overlay_board_and_gt(capture, run_dir: Path, view: str, frame: int, path: Path) -> None:
    """Detected chessboard corners (yellow), the tracked head's board (magenta crosses) and,
    on synthetic captures, visible GT strand points (cyan dots)."""
    import cv2

    v = capture.view(view)
    img = v.source.read(frame)[:, :, ::-1].copy()
    scale = max(1, 640 // v.camera.width)
    img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    if has_gt_visibility(capture):
        gt = capture.load_ground_truth(frame, frame + 1)[0].reshape(-1, 3)
        vis = read_gt_visibility(capture, view, [frame])[0].ravel()
        uv, _ = v.camera.project(gt[vis])
        for x, y in (uv[:: max(1, len(uv) // 1500)] * scale).astype(int):
            cv2.circle(img, (int(x), int(y)), 1, (255, 255, 0), -1)
    corners = read_corners(run_dir, view, frame)
    for x, y in corners[np.isfinite(corners).all(1)] * scale:
        cv2.circle(img, (int(x), int(y)), 3, (0, 255, 255), 1)
    if has_head_track(run_dir) and capture.chessboard:
        track = read_head_track(run_dir)
        R, t = track.R[frame], track.t[frame]
        P = np.asarray(capture.chessboard["corners_head"]) @ R.T + t
        uv, depth = v.camera.project(P)
        for x, y in uv[depth > 0] * scale:
            cv2.drawMarker(img, (int(x), int(y)), (255, 0, 255), cv2.MARKER_CROSS, 6, 1)
    cv2.imwrite(str(path), img)


def _copy_figure(run_dir: Path, name: str, figs: Path) -> bool:
    src = evaluation_figure(run_dir, name)
    if src is None:
        return False
    shutil.copyfile(src, figs / f"{name}.png")
    return True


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


def _motion_section(cap, run_dir: Path, figs: Path, ev: dict) -> list[str]:
    """Motion-path statistics, a slice figure (paper Figs. 5–6) and, with GT, the error."""
    if not has_paths(run_dir):
        return []
    stats = [s for s in (read_path_stats(run_dir, v) for v in cap.view_names) if s]
    lines = ["## Motion paths (§4.1)", "",
             f"{sum(s['paths'] for s in stats)} paths over {len(stats)} views, mean length "
             f"{np.mean([s['mean_length'] for s in stats]):.1f} frames, "
             f"{np.mean(list(read_paths_seconds(run_dir).values()) or [0.0]):.2f} s per view.",
             ""]
    fig = ev["figures"].get("motion_paths")
    if fig and _copy_figure(run_dir, "motion_paths", figs):
        view, row, T = fig["view"], fig["row"], fig.get("frames", cap.num_frames)
        n_paths, mean_len = fig.get("paths_on_hair", 0), fig.get("mean_length_on_hair", 0.0)
        lines += ["![motion paths](figures/motion_paths.png)", "",
                  f"View {view}, image row {row}, over frames 0–{T - 1} (time runs down): the "
                  "slice, the hybrid detector's direction (hue, see the wheel; brightness = "
                  "confidence), its confidence, and the traced paths. The row is the one with "
                  f"the most motion-path samples on hair ({n_paths} paths there, mean length "
                  f"{mean_len:.1f} frames on hair)." if n_paths else
                  f"View {view}, image row {row}, over frames 0–{T - 1} (time runs down): the "
                  "slice, the detector's direction (hue, see the wheel), its confidence and the "
                  "traced paths.", ""]
    res = ev.get("motion")
    if res is None:
        lines += [f"Error against GT motion (and OpenCV DIS, no motion): *{NEEDS_GT}*.", ""]
    else:
        lines += ["Against ground truth (Δ = 1 frame, point-to-curve error in px; *common*: "
                  "on the points every method predicts):", "",
                  "| method | coverage | median | p90 | common median | common p90 |",
                  "|---|---|---|---|---|---|"]
        for m, r in res["methods"].items():
            c, cc = r["curve"]["1"], r["curve_common"]["1"]
            lines.append(f"| {m} | {_fmt(100 * r['coverage']['1'], 1)} % | {_fmt(c['median'])} | "
                         f"{_fmt(c['p90'])} | {_fmt(cc['median'])} | {_fmt(cc['p90'])} |")
        lines += ["", f"GT motion at Δ = 1: median {_fmt(res['gt_motion_px']['1']['median'])} px "
                  f"({res['num_points']} query points).", ""]
    return lines


def _share_of_no_motion(res: dict, method: str, subset: str = "point") -> float:
    """Mean error of ``method`` at Δ = 1 as a share of no motion's (the evaluation's
    ``share_of_no_motion``, on the stored result)."""
    r = res["methods"][method][subset]["1"]["mean"]
    z = res["methods"]["zero"][subset]["1"]["mean"]
    return r / z if z > 0 else float("nan")


def _prediction_section(run_dir: Path, figs: Path, ev: dict) -> list[str]:
    """§4.2: GT strands predicted one frame ahead, scored; and a picture (Δ = 3, so that the
    motion shows)."""
    res = ev["prediction"]
    lines = ["## Strand prediction along motion paths (§4.2)", "",
             f"GT strands at t moved to t + 1 by the motion paths of every view "
             f"({res['num_strands']} strands, frames {_and_list(res['frames'])}, root held on the head, "
             "the parts no two views see moving with it); 3D point error in mm, and as a "
             "share of the no-motion error over all particles and over those two or more "
             "views see (*located*):", "",
             "| method | mean | p90 | % of no motion | located: % of no motion |",
             "|---|---|---|---|---|"]
    for m, r in res["methods"].items():
        p = r["point"]["1"]
        lines.append(f"| {m} | {_fmt(p['mean'])} | {_fmt(p['p90'])} | "
                     f"{_fmt(100 * _share_of_no_motion(res, m), 1)} % | "
                     f"{_fmt(100 * _share_of_no_motion(res, m, 'point_located'), 1)} % |")
    lines += ["", ev["limits_text"]]
    fig = ev["figures"].get("prediction")
    if fig and _copy_figure(run_dir, "prediction", figs):
        t, d = fig["frame"], fig["delta"]
        lines += ["", "![prediction](figures/prediction.png)", "",
                  f"View {fig['view']}, {fig['strands']} strands visible there: grey at frame "
                  f"{t}, green where they are at frame {t + d}, red where the motion paths put them "
                  f"(mean error {_fmt(fig['paths_mm'])} mm; {_fmt(fig['zero_mm'])} mm had they "
                  "not moved).", ""]
    return lines


def _bar_chart_svg(labels, values, unit: str = "s", note: str = "") -> str:
    """A horizontal bar chart as a standalone SVG (no plotting library): one bar per label,
    its value written beside it."""
    bar_h, gap, left, width = 18, 6, 150, 420
    top = 10
    vmax = max([float(v) for v in values] + [1e-9])
    rows = []
    for i, (lab, v) in enumerate(zip(labels, values)):
        y = top + i * (bar_h + gap)
        w = max(1.0, width * float(v) / vmax)
        rows.append(f'<text x="{left - 6}" y="{y + 13}" text-anchor="end">{html.escape(lab)}</text>'
                    f'<rect x="{left}" y="{y}" width="{w:.1f}" height="{bar_h}" fill="#4a7ab5"/>'
                    f'<text x="{left + w + 5:.1f}" y="{y + 13}">{float(v):.1f} {unit}</text>')
    h = top + len(labels) * (bar_h + gap) + (20 if note else 4)
    foot = (f'<text x="{left}" y="{h - 6}" fill="#666">{html.escape(note)}</text>' if note else "")
    return (f'<svg xmlns="http://www.w3.org/2000/svg" width="{left + width + 90}" height="{h}" '
            'font-family="sans-serif" font-size="12">' + "".join(rows) + foot + "</svg>\n")


def _timings_section(run_dir: Path, figs: Path) -> list[str]:
    """Where the time went: compute seconds per stage (summed over its items, from the stages'
    manifests), as a bar chart."""
    timings = read_stage_timings(run_dir)
    if not timings:
        return []
    order = sorted(timings, key=lambda k: -timings[k]["item_seconds"])
    secs = [timings[k]["item_seconds"] for k in order]
    total = sum(secs)
    (figs / "stage_times.svg").write_text(_bar_chart_svg(
        order, secs, note=f"{total:.0f} s in all, summed over each stage's items"), encoding="utf-8")
    top = ", ".join(f"{k} {100 * timings[k]['item_seconds'] / max(total, 1e-9):.0f} %"
                    for k in order[:3])
    return ["## Where the time went", "", "![time per stage](figures/stage_times.svg)", "",
            f"Compute seconds per stage, summed over its items (view·frames, frames, …) as "
            f"each stage's manifest recorded them when they were computed ({total:.0f} s in "
            f"all; most in {top}). Items run in parallel, so the wall time is shorter.", ""]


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
        elif first.startswith("<iframe") and block.rstrip().endswith("</iframe>"):
            body.append(block)  # the viewer, written by this module: passed through as is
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
    task = bar.add_task("report: reading", total=total)

    def advance(next_label: str) -> None:
        bar.update(task, advance=1, description=f"report: {next_label}")

    return bar, advance


def write_report(capture_path, run_dir, out_dir, progress: bool = False) -> Path:
    """Write ``out_dir/report.md`` with figures from an evaluated run, and the same as
    ``out_dir/report.html``.

    Parameters
    ----------
    capture_path : the capture folder.
    run_dir : the run folder, with the ``evaluation`` stage's output
        (:func:`dynhair.stages.evaluation.evaluation_stages`).
    out_dir : where ``report.md``, ``report.html``, ``report.json`` (the preprocessing scores
        and the synthetic capture's description) and ``figures/`` go.
    progress : show a progress bar (on stderr) over the report's steps.

    Returns
    -------
    Path of ``report.md``.
    """
    bar, advance = _progress(progress, 8)
    with bar:
        return _write_report(capture_path, run_dir, out_dir, advance)


def _write_report(capture_path, run_dir, out_dir, advance) -> Path:
    cap = load_capture(capture_path)
    run_dir, out_dir = Path(run_dir), Path(out_dir)
    ev = read_evaluation(run_dir)
    figs = out_dir / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    scores = ev["preprocess"]
    advance("overlays")
    synth_info = cap.root / "synth.json"
    synth = json.loads(synth_info.read_text()) if synth_info.exists() else None
    (out_dir / "report.json").write_text(json.dumps({"scores": scores, "synth": synth}, indent=1))

    mid = cap.num_frames // 2
    facing, back = [ev["views"]["facing"]], ev["views"]["back"]
    _overlay_masks(cap, run_dir, back, mid, figs / "hair_mask.png")
    _overlay_board_and_gt(cap, run_dir, facing[0], mid, figs / "board_and_gt.png")
    advance("motion paths")
    lines = [f"# dynhair report — `{cap.root}`", ""]
    lines += [f"{len(cap.views)} views × {cap.num_frames} frames at {cap.fps:g} fps, "
              f"{cap.views[0].camera.width}×{cap.views[0].camera.height}; run folder `{run_dir}`"
              + ("." if cap.ground_truth is not None else
                 f"; no ground truth, so the scores against it read *{NEEDS_GT}*."), ""]
    viewer = viewer_report_section(cap, run_dir, out_dir, figures=figs.name)
    lines += [viewer] if viewer else []
    lines += _timings_section(run_dir, figs)
    if (cap.root / "contact_sheet.png").exists():  # copied: the report's pictures travel with it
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
    else:
        lines += ["## Head tracking (chessboard + multi-view PnP)", "",
                  f"Head pose error: *{NEEDS_GT}* (the capture gives no head motion to compare "
                  "the tracked head with).", ""]
    cb = scores["chessboard"]
    if cb:
        per_view = ", ".join(f"{v} {100 * r:.0f} %" for v, r in cb.get("per_view", {}).items())
        lines += [f"OpenCV found the board in {cb['detection_rate'] * 100:.0f} % of the frames of "
                  f"the views facing it ({per_view or 'none'}).", ""]
    lines += ["![board and GT](figures/board_and_gt.png)", "",
              f"View {facing[0]}, frame {mid}. Yellow circles: OpenCV corners; magenta crosses: "
              "the tracked head's board" + ("; cyan dots: GT strand points marked visible."
                                            if has_gt_visibility(cap) else "."), ""]
    hm = scores["hair_masks"]
    iou = (f"IoU against {hm['against']}: median {_fmt(hm['iou']['median'], 3)}, worst "
           f"{_fmt(hm['iou']['min'], 3)} over {hm['iou']['n']} masks"
           if hm["iou"].get("n") else
           f"IoU: *{NEEDS_GT}*: no GT coverage masks, and every painted mask trained the "
           "classifier (paint one more to score it)")
    lines += ["## Hair masks (GMM background removal)", "",
              f"{iou}; trained on {_frames_list(hm['trained_on'])}.", "",
              "![hair mask](figures/hair_mask.png)", "",
              f"View {back}, frame {mid}. Green: predicted hair mask"
              + ("; red: ground truth." if cap.ground_truth is not None else "."), ""]
    gp = scores["gt_projection"]
    if gp:
        lines += [f"Ground-truth check: {gp['visible_points_on_hair'] * 100:.1f} % of GT points "
                  "flagged visible fall on rendered hair.", ""]
    lines += _motion_section(cap, run_dir, figs, ev)
    advance("strand prediction")
    if ev.get("prediction") is not None:
        lines += _prediction_section(run_dir, figs, ev)
    else:
        lines += ["## Strand prediction along motion paths (§4.2)", "",
                  f"Scores and picture: *{NEEDS_GT}* (they move GT strands along the motion "
                  "paths and compare them with where GT puts them next).", ""]
    advance("ribbons")
    ribbons = ribbons_report_section(cap, run_dir, out_dir, figures=figs.name)
    no_gt = cap.ground_truth is None
    lines += [ribbons] + ([f"Precision, recall and direction against the GT hair: *{NEEDS_GT}*.",
                           ""] if no_gt else []) if ribbons else [
        "## Directed hair ribbons (§3)", "", "This run has no ribbons (the `ribbons` stage did "
        "not run, or the line stereo found no hair points that two views agree on).", ""]
    advance("strands")
    strands = strands_report_section(cap, run_dir, out_dir, figures=figs.name)
    lines += [strands] + ([f"F1, jitter, identity and motion against the GT strands: "
                           f"*{NEEDS_GT}*.", ""] if no_gt else []) if strands else [
        "## Strands (§5)", "", "This run has no strands: `dynhair run CAPTURE -o RUN` makes them "
        "(it was run with `--ribbons none`).",
        ""]
    advance("writing")
    path = out_dir / "report.md"
    text = "\n".join(lines)
    path.write_text(text, encoding="utf-8")
    (out_dir / "report.html").write_text(markdown_to_html(text, f"dynhair report — {cap.root.name}"),
                                         encoding="utf-8")
    advance("done")
    return path
