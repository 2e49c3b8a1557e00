"""The ``dynhair`` command.

::

    dynhair info CAPTURE [--check-frames all|first]
                                              check a capture folder (every frame's header
                                              by default) and describe it
    dynhair new-capture VIDEOS --cameras cameras.json -o CAPTURE
        [--head head.obj --scalp scalp.json | --template-head] [--board 6x4 --square 0.012]
        [--masks DIR] [--fps F]              a capture folder from per-view videos
    dynhair run CAPTURE -o RUN                run the reconstruction into RUN/: §3, §4, §5,
                                              ending in RUN/strands.zarr
        [--ribbons real|gt|none] [--frames A:B] [--strands N] [--baseline]
        [--scheduler tcp://HOST:8786 | local-cluster] [--workers N] [--processes]
        [--stages a,b] [--force] [--quiet] [--check-frames all|first]
    dynhair synth OUT [--preset demo] [--seed 0] [--views N] [--frames T] [--strands N]
        [--size WxH] [--set key=value ...]    write a synthetic capture with ground truth
    dynhair calibrate RECORDING -o cameras.json [--squares 7x5 --square-mm 50 --marker-mm 37
        | --chessboard 9x6 --square-mm 25 | --board board.json] [--truth capture.json]
                                              cameras from a board moved through the rig
    dynhair paths CAPTURE -o RUN [--direction horizontal|vertical|both]
                                              motion paths of every view (§4.1) + figures
    dynhair evaluate CAPTURE RUN [--paths] [--prediction] [--ribbons] [--strands] [--report R]
                                              score against ground truth (--strands: also
                                              coverage / containment, any capture)
    dynhair export SRC OUT [--format usd|zarr|npz|hair|data|ply] [--fps F] [--width-um 70]
                                              convert dynamic strands (a .zarr store, .npz,
                                              a capture's gt/strands.npz) to USD, zarr, .npz
                                              or per-frame .hair/.data/.ply (DIR/%04d.hair)

``dynhair run`` is resumable: run the same command again after an interruption
and only the missing items are computed; see :mod:`dynhair.pipeline` for what
``RUN/`` holds and how to run on a Dask cluster. Heavy modules are imported
inside the commands, so ``dynhair --help`` stays fast.
"""

from __future__ import annotations

import json
from pathlib import Path

import typer

app = typer.Typer(
    name="dynhair",
    help="Dynamic hair capture from synchronized multi-view video (Xu et al. 2014).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

def _fail(message: str, code: int = 2) -> typer.Exit:
    """Print a user-facing error in red on stderr and return the Exit to raise."""
    from rich.console import Console

    Console(stderr=True).print(message, style="red", markup=False, highlight=False, soft_wrap=True)
    return typer.Exit(code)


STRANDS_HELP = ("Scalp roots §5 grows strands from (0 = the count that fits the views: the "
                "paper's 30 000 at 1280×720, scaled by their pixels; 2500 at 320×240).")


CHECK_FRAMES_HELP = ("all: read the header of every frame (size, a real image, not truncated; "
                     "a few hundred bytes each); first: decode only the first and last frame "
                     "of each view.")


def _check_frames_option(value: str) -> str:
    if value not in ("all", "first"):
        raise _fail(f"--check-frames {value!r}: use all or first")
    return value


def _frame_check_progress(enabled: bool):
    """``(context manager, callback(done, total))`` drawing a progress bar on stderr while
    every frame's header is read; the bar is removed when done."""
    import contextlib

    if not enabled:
        return contextlib.nullcontext(), None
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    bar = Progress(TextColumn("[bold]{task.description:<18}"), BarColumn(), MofNCompleteColumn(),
                   TimeElapsedColumn(), console=Console(stderr=True), transient=True)
    task = bar.add_task("checking frames", total=None)
    return bar, lambda done, total: bar.update(task, completed=done, total=total)


def _load_checked(capture: Path, check_frames: str, quiet: bool, describe: bool = False):
    """Load (or describe) a capture with every frame's header checked; CaptureError → exit 2."""
    from dynhair.capture import CaptureError, describe_capture, load_capture

    bar, progress = _frame_check_progress(not quiet and check_frames == "all")
    try:
        with bar:
            return (describe_capture if describe else load_capture)(capture, check_frames, progress)
    except CaptureError as exc:
        raise _fail(str(exc)) from None


@app.command()
def info(
    capture: Path = typer.Argument(..., help="Capture folder (dynhair-capture/1) or its capture.json."),
    check_frames: str = typer.Option("all", help=CHECK_FRAMES_HELP),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
    head_fit: bool = typer.Option(True, help="Say how well the head fits the images: skin "
                                  "outline → mesh distance and face/neck vertices outside "
                                  "the foreground, in ≤ 8 views of the painted frame "
                                  "(5–10 s)."),
):
    """Validate a capture and describe it (views, frames, cameras, head, ground truth)."""
    typer.echo(_load_checked(capture, _check_frames_option(check_frames), quiet, describe=True))
    if head_fit:
        from dynhair.capture import load_capture
        from dynhair.newcapture.hull_fit import head_fit_line

        line = head_fit_line(load_capture(capture, check_frames="first"))
        if line:
            typer.echo(f"  {'head fit':<13}{line}")


@app.command("new-capture")
def new_capture(
    videos: Path = typer.Argument(..., help="Folder with one video (or one folder of numbered "
                                  "frames) per view, named like the views in --cameras."),
    cameras: Path = typer.Option(..., help="Calibration: the views list of a capture.json "
                                 "(what `dynhair calibrate` writes)."),
    output: Path = typer.Option(..., "--output", "-o", help="Capture folder to write."),
    head: Path | None = typer.Option(None, help="Head mesh (OBJ), world metres at frame 0."),
    scalp: Path | None = typer.Option(None, help="scalp.json of --head."),
    template_head: bool = typer.Option(False, help="Place the project's template head on the "
                                       "chessboard on the face instead of --head."),
    board: str | None = typer.Option(None, help="Face chessboard inner corners COLSxROWS, e.g. 6x4."),
    square: float | None = typer.Option(None, help="Face chessboard square side, metres."),
    masks: Path | None = typer.Option(None, help="Painted hair masks <view>_<frame>.png."),
    fps: float | None = typer.Option(None, help="Frame rate (overrides the videos')."),
    overwrite: bool = typer.Option(False, help="Replace OUTPUT if it exists."),
):
    """Build a capture folder from per-view videos, a calibration and a head."""
    from dynhair.newcapture.assemble import NewCaptureError
    from dynhair.newcapture.assemble import new_capture as build

    spec = None
    if board is not None or square is not None:
        try:
            cols, rows = (int(n) for n in (board or "").lower().split("x"))
        except ValueError:
            raise _fail(f"--board {board!r}: give the inner corners as COLSxROWS, e.g. 6x4") from None
        if square is None:
            raise _fail("--board needs --square (the side of one square, metres)")
        spec = {"inner_corners": [cols, rows], "square": float(square)}
    try:
        out = build(videos, cameras, output, head=head, scalp=scalp, template_head=template_head,
                    board=spec, masks=masks, fps=fps, overwrite=overwrite, fit_report=typer.echo)
    except (NewCaptureError, ValueError) as exc:
        raise _fail(str(exc)) from None
    typer.echo(f"wrote capture {out}; check it with `dynhair info {out}`")


@app.command()
def run(
    capture: Path = typer.Argument(..., help="Capture folder (dynhair-capture/1)."),
    output: Path = typer.Option(..., "-o", "--output", help="Run folder RUN/ (created; reused to resume)."),
    scheduler: str | None = typer.Option(
        None, help="Dask scheduler address (tcp://HOST:8786), or 'local-cluster'. Default: local threads."),
    workers: int | None = typer.Option(None, min=1, help="Local workers (default: all CPUs)."),
    processes: bool = typer.Option(False, help="Local worker processes instead of threads."),
    stages: str | None = typer.Option(
        None, help="Comma-separated stages to run (plus the stages they need)."),
    force: bool = typer.Option(False, help="Recompute the selected stages even if cached."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bars."),
    ribbons: str = typer.Option(
        "real", help="§5 strands (RUN/strands.zarr) from: 'real' (the §3 ribbons of the "
                     "images, the default), 'gt' (cut from the GT strands; synthetic captures "
                     "only) or 'none' (stop after §3 and §4)."),
    strands: int = typer.Option(0, min=0, help=STRANDS_HELP),
    frames: str | None = typer.Option(
        None, help="Run frames A..B-1 only (A:B, capture frame numbers; A: or :B open-ended): "
                   "try a short piece of a long capture first. Frame items of the range are "
                   "cached by frame, so a later run over an overlapping range reuses them."),
    baseline: bool = typer.Option(False, help="Also write RUN/strands_per_frame.zarr, the "
                                  "per-frame baseline (a measurement, not the product)."),
    check_frames: str = typer.Option("all", help=CHECK_FRAMES_HELP),
):
    """Run the reconstruction on a capture into RUN/ (ending in RUN/strands.zarr); re-run the
    same command to resume."""
    from dynhair.pipeline import make_executor
    from dynhair.stages import default_stages
    from dynhair.stages.spacetime import SpacetimeConfig

    if ribbons not in ("none", "real", "gt"):
        raise _fail(f"--ribbons {ribbons!r}: use 'real', 'gt' or 'none'")
    # --ribbons none calls default_stages() plainly (tests and plug-ins replace it by a
    # 0-arg one)
    registered = (default_stages() if ribbons == "none"
                  else default_stages(ribbons=ribbons, spacetime=SpacetimeConfig(
                      strands=strands, baseline=baseline)))
    if not registered:
        raise _fail("no reconstruction stages are registered in dynhair.stages.default_stages()", 1)
    only = [s.strip() for s in stages.split(",") if s.strip()] if stages else None
    known = {s.name for s in registered}
    if only is not None and (not only or set(only) - known):
        raise _fail(f"unknown stage(s) {sorted(set(only) - known) or only}; the stages are {sorted(known)}")
    # every problem of the capture at once (every frame's header too), before any work
    cap = _load_checked(capture, _check_frames_option(check_frames), quiet)
    span = _parse_frames(frames, cap.num_frames)
    try:
        executor = make_executor(scheduler, workers, processes=processes)
    except (ConnectionError, ValueError) as exc:
        raise _fail(str(exc)) from None
    if ribbons != "none" and (only is None or "spacetime" in only) and not quiet:
        typer.echo(_spacetime_cost_line(cap, registered, strands, span, executor))
    summary = _run_stages(capture, output, registered, executor, only, force, quiet, span)
    typer.echo(f"outputs: {summary.run_dir}/<stage>/<item>/ (each stage's manifest.json lists them)")
    store = Path(summary.run_dir) / "strands.zarr"
    if ribbons != "none" and store.exists():
        typer.echo(f"strands: {store} (`dynhair export {store} out.usdc`; "
                   f"`dynhair evaluate {capture} {output} --strands` scores them)")


def _spacetime_cost_line(cap, stages, strands: int, span, executor) -> str:
    """What §5 will grow and about how long it takes (:mod:`dynhair.spacetime.budget`)."""
    from dynhair.spacetime.budget import default_strand_count, describe_cost

    roots = next((getattr(s.config, "num_roots", None) for s in stages if s.name == "scalp_roots"),
                 None) or 30000
    sizes = [(cap.view(v).camera.width, cap.view(v).camera.height) for v in cap.view_names]
    n = min(strands, roots) if strands else default_strand_count(roots, sizes)
    frames = len(span) if span is not None else cap.num_frames
    workers = getattr(executor, "workers", 0)
    if not workers and getattr(executor, "client", None) is not None:   # Dask: its workers now
        workers = len(executor.client.scheduler_info().get("workers", {}))
    workers = max(int(workers or 1), 1)
    return describe_cost(n, roots, frames, len(sizes), workers, chosen=bool(strands))


def _parse_frames(text: str | None, num_frames: int) -> range | None:
    """``--frames A:B`` → ``range(A, B)`` inside the capture's ``num_frames`` (None: all)."""
    if text is None:
        return None
    a, sep, b = text.partition(":")
    try:
        start = int(a) if a.strip() else 0
        stop = int(b) if b.strip() else num_frames
    except ValueError:
        start = stop = -1
    if not sep or not 0 <= start < stop <= num_frames:
        raise _fail(f"--frames {text!r}: use A:B with 0 <= A < B <= {num_frames} (the "
                    f"capture has frames 0..{num_frames - 1}), e.g. --frames 0:{min(num_frames, 10)}")
    return range(start, stop)


def _run_stages(capture, output, stages, executor, only, force: bool, quiet: bool,
                frames: range | None = None):
    """Run the pipeline, close the executor, print the summary; failures exit 1 without a traceback."""
    from dynhair.pipeline import PipelineError, StageFailed, run_pipeline

    try:
        summary = run_pipeline(capture, output, stages, executor=executor, only=only, force=force,
                               progress=not quiet, frames=frames)
    except StageFailed as exc:
        raise _fail(_stage_failed_message(exc), 1) from None
    except (PipelineError, ValueError) as exc:
        raise _fail(str(exc), 1) from None
    finally:
        executor.close()
    typer.echo(str(summary))
    return summary


def _stage_failed_message(exc) -> str:
    """A failed stage's message, with an unreadable frame's one-line error (view, frame, file,
    fix) instead of a traceback summary."""
    bad = [(item, summary.split("\n", 1)[0].removeprefix("FrameReadError: "))
           for item, summary in exc.failures if summary.startswith("FrameReadError: ")]
    if not bad:
        return str(exc)
    n = len(exc.failures)
    lines = [f"stage {exc.stage!r}: {len(bad)} of its failed items could not read a frame "
             "(nothing was cached for them; fix the frames and run again to resume):"]
    lines += [f"  - {message}" for _, message in bad[:10]]
    if len(bad) > 10:
        lines.append(f"  ... and {len(bad) - 10} more")
    if n > len(bad):
        lines.append(f"  ({n - len(bad)} other failed items: see <item>.error.txt in the stage "
                     "folder)")
    return "\n".join(lines)


def _parse_size(size: str) -> tuple[int, int]:
    try:
        w, h = size.lower().split("x")
        return int(w), int(h)
    except ValueError:
        raise _fail(f"--size {size!r}: use WIDTHxHEIGHT, e.g. 640x480") from None


def _parse_assignments(pairs: list[str]) -> dict:
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise _fail(f"--set {pair!r}: use KEY=VALUE, e.g. --set wind=4.0")
        try:
            out[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            out[key.strip()] = value  # a bare string such as hairstyle=curly_long
    return out


@app.command()
def synth(
    out: Path = typer.Argument(..., help="Folder to write the synthetic capture into."),
    preset: str = typer.Option(
        "demo", help="Named configuration (demo, tiny, standard, wind, curly, ponytail, paper; "
        "calibration: a board moved through the rig)."),
    seed: int = typer.Option(0, help="Random seed; the same preset and seed give the same bytes."),
    views: int | None = typer.Option(None, help="Number of cameras."),
    frames: int | None = typer.Option(None, help="Number of frames."),
    strands: int | None = typer.Option(None, help="Number of hair strands."),
    size: str | None = typer.Option(None, help="Image size WIDTHxHEIGHT, e.g. 640x480."),
    set_: list[str] = typer.Option([], "--set", help="Any other preset field, KEY=VALUE (repeatable)."),
    overwrite: bool = typer.Option(False, help="Replace OUT if it exists."),
):
    """Write a synthetic capture with ground-truth strands and motion."""
    from dynhair.synth import make_capture

    overrides = _parse_assignments(set_)
    overrides.update({k: v for k, v in (("views", views), ("frames", frames), ("strands", strands)) if v is not None})
    if size is not None:
        overrides["width"], overrides["height"] = _parse_size(size)
    try:
        result = make_capture(out, preset=preset, seed=seed, overwrite=overwrite, **overrides)
    except (ValueError, FileExistsError) as exc:
        raise _fail(str(exc)) from None
    typer.echo(f"wrote synthetic capture {result if result is not None else out}")


@app.command()
def calibrate(
    recording: Path = typer.Argument(..., help="Folder of per-view videos or image folders of a "
                                     "board moved through the rig (or a capture folder)."),
    output: Path = typer.Option(..., "-o", "--output", help="cameras.json to write (the views "
                                "list of a capture.json); the report goes beside it."),
    board: Path | None = typer.Option(None, help="board.json describing the board."),
    squares: str | None = typer.Option(None, help="ChArUco squares COLSxROWS, e.g. 7x5."),
    square_mm: float | None = typer.Option(None, help="Printed square side, mm."),
    marker_mm: float | None = typer.Option(None, help="Printed ArUco marker side, mm."),
    dictionary: str = typer.Option("DICT_4X4_50", help="ArUco dictionary of the markers."),
    chessboard: str | None = typer.Option(None, help="Chessboard inner corners COLSxROWS, e.g. 9x6."),
    step: int = typer.Option(1, help="Look at every STEP-th frame."),
    distortion: str = typer.Option("k1k2p", help="Distortion model: none, k1, k1k2, k1k2p, full."),
    world_frame: int | None = typer.Option(None, help="Frame whose board pose is the world "
                                           "(default: the frame the most views saw)."),
    bundle: bool = typer.Option(True, help="Joint bundle adjustment (--no-bundle: OpenCV per camera)."),
    truth: Path | None = typer.Option(None, help="capture.json with true cameras: print the errors."),
    align_to: Path | None = typer.Option(None, help="capture.json or cameras.json of the same "
                                         "rig: write the cameras in its world (one similarity)."),
    quiet: bool = typer.Option(False, help="No progress bar."),
):
    """Calibrate the rig (intrinsics, distortion, poses) from a recording of a board."""
    import dataclasses

    from dynhair.calibrate import (
        BoardError,
        CalibrationError,
        RecordingError,
        board_from_options,
        calibrate_recording,
        write_cameras_json,
    )
    from dynhair.calibrate.compare import align_to as align_rig
    from dynhair.calibrate.compare import compare_cameras, format_comparison, read_cameras
    from dynhair.calibrate.report import format_report
    from dynhair.capture.views import FrameReadError

    try:
        b = board_from_options(board, squares, square_mm, marker_mm, dictionary, chessboard)
        cal = calibrate_recording(recording, b, step=step, model=distortion,
                                  world_frame=world_frame, bundle=bundle, progress=not quiet)
    except (BoardError, RecordingError, CalibrationError, FrameReadError) as exc:
        raise _fail(str(exc)) from None
    if align_to is not None:
        try:
            cal = dataclasses.replace(cal, cameras=align_rig(cal.names, cal.cameras,
                                                             *read_cameras(align_to)))
        except (OSError, ValueError, KeyError) as exc:
            raise _fail(f"--align-to {align_to}: {exc}") from None
    write_cameras_json(output, cal)
    typer.echo(format_report(cal.report))
    if truth is not None:
        cmp = compare_cameras(cal.names, cal.cameras, *read_cameras(truth))
        typer.echo(format_comparison(cmp, {r["name"]: r["rms_px"] for r in cal.report["views"]}))
    typer.echo(f"wrote {output}")


@app.command()
def export(
    src: Path = typer.Argument(..., help="Dynamic strands: a run's .zarr store, any zarr store, an .npz "
                               "(dynhair's, or a capture's gt/strands.npz), a .npy or a capture folder."),
    out: Path = typer.Argument(..., help="out.usdc|.usda|.usd, out.zarr, out.npz, or per frame: "
                               "DIR/%04d.hair (.data, .ply) or a folder DIR with --format."),
    format: str | None = typer.Option(
        None, "--format", "-f", help="usd, zarr, npz, hair, data or ply (default: from OUT's suffix)."),
    fps: float | None = typer.Option(None, min=0.001, help="Frames per second, for arrays that do "
                                     "not store it and have no capture.json beside them."),
    width_um: float = typer.Option(70.0, "--width-um", min=0.0, help="Strand width in micrometres "
                                   "(USD widths, .hair thickness)."),
    overwrite: bool = typer.Option(False, help="Replace an existing .zarr store."),
):
    """Convert dynamic strands to USD, zarr, .npz, or per-frame cyHair .hair, USC .data, PLY."""
    from dynhair.export import export_strands
    from dynhair.export.sources import (
        ExportPathError,
        describe_export,
        open_strands,
        resolve_output,
    )

    if out.resolve() == src.resolve():
        raise _fail(f"{out}: the output is the input; write to another path")
    try:
        strands, kind = open_strands(src, fps)
        target, fmt = resolve_output(out, format, strands.num_frames)
        kwargs = {"usd": {"widths": width_um * 1e-6}, "hair": {"thickness": width_um * 1e-6},
                  "zarr": {"overwrite": overwrite}}.get(fmt, {})
        written = export_strands(target, strands, fmt, **kwargs)
    except FileExistsError:
        raise _fail(f"{out} already exists; pass --overwrite to replace it") from None
    except (ExportPathError, ValueError, OSError, RuntimeError) as exc:  # incomplete store, bad data
        raise _fail(str(exc)) from None
    typer.echo(describe_export(written, fmt, strands, kind, width_um * 1e-6))


@app.command()
def view(
    src: Path = typer.Argument(..., help="A run folder (its strands.zarr), or strands: a .zarr "
                               "store, an .npz, a .usd/.usda/.usdc, a .hair/.data/.ply sequence "
                               "(a file, a folder of them or DIR/%04d.hair), a capture folder (GT)."),
    capture: Path | None = typer.Option(None, "--capture", "-c", help="Capture folder: adds the "
                                        "head, cameras and GT strands (a run's own by default)."),
    output: Path | None = typer.Option(None, "-o", "--output", help="The page to write "
                                       "(default: SRC's folder / viewer.html)."),
    store: str = typer.Option("strands.zarr", help="Which strands of a run folder: strands.zarr "
                              "(§5) or strands_per_frame.zarr (the per-frame baseline)."),
    fps: float | None = typer.Option(None, min=0.001, help="Playback frames per second "
                                     "(default: the source's)."),
):
    """Write an interactive 3D viewer (one HTML file, works offline) of a run's or a file's
    strands, and print the path to open."""
    from dynhair.figures.viewer import write_viewer
    from dynhair.stages.viewer import viewer_scene

    if output is None:
        base = src if src.is_dir() and src.suffix.lower() != ".zarr" else src.parent
        output = base / "viewer.html"
    if output.suffix.lower() not in (".html", ".htm"):
        raise _fail(f"-o {output}: the viewer is an HTML page; give a path ending in .html")
    if not output.parent.is_dir():
        raise _fail(f"-o {output}: folder {output.parent} does not exist; create it first")
    try:
        scene = viewer_scene(src, capture, store=store, fps=fps)
        path = write_viewer(scene, output)
    except (ValueError, OSError, RuntimeError, KeyError) as exc:
        raise _fail(str(exc)) from None
    pf = scene.strands
    typer.echo(f"{int(pf.curves_per_frame.max(initial=0))} of {pf.total_curves} strands × "
               f"{pf.num_frames} frames, {path.stat().st_size / 1e6:.1f} MB; open in a browser:")
    typer.echo(path.resolve().as_uri())


@app.command()
def paths(
    capture: Path = typer.Argument(..., help="Capture folder (dynhair-capture/1)."),
    output: Path = typer.Option(..., "-o", "--output", help="Run folder RUN/ (created; reused to resume)."),
    direction: str = typer.Option("horizontal", help="Slices: horizontal (the paper's), vertical or both."),
    workers: int | None = typer.Option(None, min=1, help="Local workers, one view each (default: all CPUs)."),
    figures: bool = typer.Option(True, help="Also draw each view's middle slice (Figs. 5–6 style) into RUN/figures/."),
    force: bool = typer.Option(False, help="Recompute even if cached."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bars."),
):
    """Trace the motion paths of every view (§4.1) into RUN/paths/<view>/paths.npz."""
    from dynhair.capture import CaptureError, load_capture
    from dynhair.figures.paths import slice_figure_for_view
    from dynhair.motion import MotionPathsConfig
    from dynhair.pipeline import make_executor
    from dynhair.stages import default_stages
    from dynhair.stages.motion import PATHS

    try:
        config = MotionPathsConfig(direction=direction)
        cap = load_capture(capture)
    except (CaptureError, ValueError) as exc:
        raise _fail(str(exc)) from None
    _run_stages(capture, output, default_stages(paths=config), make_executor(None, workers),
                [PATHS], force, quiet)
    typer.echo(f"paths: {Path(output) / 'paths'}/<view>/paths.npz (format in the README)")
    if figures:
        for view in cap.views:
            for d in config.directions:
                extent = view.source.size[1] if d == "horizontal" else view.source.size[0]
                png = Path(output) / "figures" / f"paths_{view.name}_{d}.png"
                png.parent.mkdir(parents=True, exist_ok=True)
                slice_figure_for_view(view.source, extent // 2, png, config, direction=d,
                                      title=f"{view.name} {d} slice {extent // 2}: slice, direction, "
                                            "confidence, paths")
        typer.echo(f"figures: {Path(output) / 'figures'}/paths_<view>_<direction>.png")


@app.command()
def evaluate(
    capture: Path = typer.Argument(..., help="Capture folder with ground truth."),
    run_dir: Path = typer.Argument(..., help="Run folder written by `dynhair run` or `dynhair paths`."),
    paths: bool = typer.Option(False, "--paths", help="Score the motion paths against GT motion and "
                               "OpenCV Farneback / DIS flow (§4.1) instead of the preprocessing."),
    prediction: bool = typer.Option(False, "--prediction", help="Score strand prediction along the "
                                    "motion paths against no motion and DIS (§4.2)."),
    ribbons: bool = typer.Option(False, "--ribbons", help="Score the §3 directed ribbons (and the "
                                 "points before linking) per frame: P/R/F1, direction of growth."),
    strands: bool = typer.Option(False, "--strands", help="Score the §5 strands (final and "
                                 "per-frame baseline): F1, jitter, identity, motion."),
    report: Path | None = typer.Option(None, help="Also write a Markdown report with pictures here "
                                          "(with --prediction: a picture of predicted strands)."),
    motion: str = typer.Option("both", help="§4.2 target sources for --prediction: 'both' (motion "
                               "paths + each view's DIS flow, the spacetime default), 'paths' or "
                               "'flow'."),
):
    """Score a run's stages against the capture's ground truth (prints JSON, and tables for --paths/--prediction)."""
    from dynhair.capture import CaptureError, load_capture
    from dynhair.stages.motion import has_paths, read_view_paths

    try:
        cap = load_capture(capture)
    except CaptureError as exc:
        raise _fail(str(exc)) from None
    if cap.ground_truth is None and (paths or prediction or ribbons
                                     or (not strands and report is None)):
        raise _fail(f"{capture}: no ground truth (gt/strands.npz); only synthetic or "
                    "GT-annotated captures can be scored (`--strands` alone scores the "
                    "strands' coverage of the hair masks on any capture; --report DIR writes "
                    "the report of any capture, saying where a figure needs GT)")
    if (paths or prediction) and not has_paths(run_dir):
        raise _fail(f"{run_dir}: no motion paths; run `dynhair paths {capture} -o {run_dir}` first")
    try:
        if ribbons:
            from dynhair.evaluate.ribbons import format_ribbons_table
            from dynhair.stages.ribbons import evaluate_run_ribbons

            rows = evaluate_run_ribbons(cap, run_dir)
            typer.echo(json.dumps(rows, indent=1, default=float))
            typer.echo(format_ribbons_table(rows, cap.root.name))
        if strands:
            from dynhair.evaluate.coverage import format_coverage_table
            from dynhair.evaluate.temporal import evaluate_sequence, format_sequence_table
            from dynhair.stages.evaluation import run_coverage, run_ribbon_support
            from dynhair.stages.spacetime import read_strands

            stores = read_strands(run_dir)
            if not stores:
                raise FileNotFoundError(f"{run_dir}: no strands.zarr; run `dynhair run "
                                        f"{capture} -o {run_dir}` first")
            try:
                res = {"coverage": run_coverage(cap, run_dir)}
            except FileNotFoundError as exc:       # no hair masks to score against
                res, missing = {"coverage": None}, str(exc)
            scored = evaluate_sequence(cap, stores) if cap.ground_truth is not None else {}
            res.update(scored)
            res["ribbon_support"] = run_ribbon_support(cap, run_dir)
            typer.echo(json.dumps(res, indent=1, default=float))
            if res["coverage"] is not None:
                typer.echo(format_coverage_table(res["coverage"], "Coverage of the hair masks "
                                                 "(no ground truth needed):"))
            else:
                typer.echo(f"no coverage: {missing}")
            if scored:
                typer.echo(format_sequence_table(scored))
            for name, sup in (res["ribbon_support"] or {}).items():
                prec = (f" (precision {sup['precision_near']:.2f} near, "
                        f"{sup['precision_inferred']:.2f} inferred)"
                        if "precision_near" in sup else "")
                typer.echo(f"{name}: {sup['near']:.0%} of the strand length within "
                           f"{sup['near_m'] * 1000:.0f} mm of a ribbon (measured), "
                           f"{sup['band'] + sup['hull']:.0%} farther (inferred: "
                           f"{sup['hull']:.0%} in the hull only){prec}")
        view_paths = ({v: read_view_paths(run_dir, v) for v in cap.view_names}
                      if paths or prediction else None)
        if paths:
            from dynhair.evaluate.motion_bench import format_motion_table
            from dynhair.evaluate.motion_eval import evaluate_motion

            res = evaluate_motion(cap, view_paths)
            typer.echo(json.dumps(res, indent=1, default=float))
            typer.echo(format_motion_table({"conditions": {cap.root.name: res}}))
        if prediction:
            from dynhair.evaluate.prediction import (
                evaluate_prediction,
                format_prediction_table,
                prediction_sample,
                target_sources,
            )
            from dynhair.evaluate.prediction_limits import capture_limits, describe_limits
            from dynhair.figures.prediction import draw_prediction

            if motion not in ("both", "paths", "flow"):
                raise _fail(f"--motion {motion!r}: use 'both', 'paths' or 'flow'")
            view_paths = target_sources(cap, view_paths, motion)
            res = evaluate_prediction(cap, view_paths, roots="head")
            res["limits"] = capture_limits(cap, res["frames"])   # every frame has a t + Δ > 0
            typer.echo(json.dumps(res, indent=1, default=float))
            typer.echo(format_prediction_table(res, cap.root.name))
            typer.echo(describe_limits(res["limits"]))
            if report is not None:
                view = cap.view_names[len(cap.view_names) // 2]
                t = max(0, min(cap.num_frames // 2, cap.num_frames - 2))
                png = Path(report) / f"prediction_{view}.png"
                try:
                    sample = prediction_sample(cap, view_paths, view, t, delta=1)
                    draw_prediction(cap.view(view).camera, cap.view(view).source.read(t + 1),
                                    sample, png)
                    typer.echo(f"figure: {png} (grey: frame {t}, green: GT at {t + 1}, red: predicted)")
                except ValueError as exc:          # e.g. no strand visible enough to draw
                    typer.echo(f"no prediction figure: {exc}")
    except (ValueError, FileNotFoundError, KeyError) as exc:
        raise _fail(f"{capture}, {run_dir}: {exc}") from None
    if paths or prediction or ribbons or strands:
        return
    from dynhair.evaluate.preprocess import evaluate_preprocessing
    from dynhair.stages import has_stage_output
    from dynhair.stages.preprocess import CHESSBOARD, HAIR_MASKS, HEAD_TRACKING, PreprocessRun

    missing = [s for s in (CHESSBOARD, HEAD_TRACKING, HAIR_MASKS) if not has_stage_output(run_dir, s)]
    if missing:
        raise _fail(f"{run_dir}: no output of stage(s) {missing}; run `dynhair run {capture} -o {run_dir}` first")
    try:
        scores = evaluate_preprocessing(cap, PreprocessRun(run_dir))
    except FileNotFoundError as exc:
        raise _fail(f"{capture}, {run_dir}: {exc}") from None
    typer.echo(json.dumps(scores, indent=1))
    if report is not None:
        from dynhair.pipeline import make_executor
        from dynhair.report import write_report
        from dynhair.stages import default_stages
        from dynhair.stages.evaluation import EVALUATION, evaluation_stages

        _run_stages(capture, run_dir, [*default_stages(), *evaluation_stages()],
                    make_executor(None, None), [EVALUATION], False, True)
        typer.echo(f"report: {write_report(capture, run_dir, report, progress=True)}")


def _demo_spacetime(strands: int = 0):
    from dynhair.stages.spacetime import EMParams, GrowParams, SpacetimeConfig

    # strands=0: the default count for the views (2500 at the demo's 320×240)
    return SpacetimeConfig(strands=strands, points=24, grow=GrowParams(distance_method="euclidean"),
                           em=EMParams(max_iterations=6), baseline=False)


@app.command()
def demo(
    folder: Path = typer.Argument(Path("demo"), help="Where to put the capture, the run and the report."),
    preset: str = typer.Option("demo", help="Synthetic preset to capture."),
    seed: int = typer.Option(0),
    strands: int = typer.Option(0, min=0, help=STRANDS_HELP),
):
    """Synthesise a capture, run every stage, export, and write a report (`make demo`)."""
    import numpy as np

    from dynhair.capture import load_capture
    from dynhair.pipeline import make_executor, run_pipeline
    from dynhair.report import write_report
    from dynhair.stages import default_stages
    from dynhair.stages.evaluation import evaluation_stages
    from dynhair.synth import make_capture

    capture = folder / "capture"
    if (capture / "capture.json").exists():
        typer.echo(f"reusing the capture in {capture} (delete it to synthesise a new one)")
    else:
        typer.echo(f"synthesising a capture (preset {preset!r}) into {capture} ...")
        make_capture(capture, preset=preset, seed=seed)
    run_dir = folder / "run"
    executor = make_executor(None, None, processes=False)
    try:
        # the whole pipeline, as `dynhair run` does: §5 on the §3 ribbons from the images,
        # the default strand count; the evaluation scores the strands' coverage of the hair masks too
        stages = default_stages(ribbons="real", spacetime=_demo_spacetime(strands))
        summary = run_pipeline(capture, run_dir, [*stages, *evaluation_stages(strands=True)],
                               executor=executor)
    finally:
        executor.close()
    from dynhair.export import export_strands

    cap = load_capture(capture)
    gt_usd = folder / "ground_truth.usdc"
    from dynhair.strands import DynamicStrands

    gt = cap.load_ground_truth()
    rest_file = capture / "gt" / "rest_strands.npz"
    roots = np.load(rest_file)["roots"] if rest_file.exists() else gt[0, :, 0]
    export_strands(gt_usd, DynamicStrands(gt, roots, fps=cap.fps))
    from dynhair.stages.spacetime import read_strands

    final = read_strands(run_dir).get("strands.zarr")
    usd = folder / "strands.usdc"
    if final is not None:
        export_strands(usd, final)
    report = write_report(capture, run_dir, folder, progress=True)
    typer.echo(str(summary))
    typer.echo(f"capture:  {capture}  (contact sheet: {capture / 'contact_sheet.png'}, videos: {capture / 'previews'})")
    typer.echo(f"run:      {run_dir}  (each stage's manifest.json lists its items)")
    if final is not None:
        typer.echo(f"strands:  {usd}  ({final.positions.shape[1]} reconstructed strands × "
                   f"{final.num_frames} frames, time-sampled USD BasisCurves)")
    typer.echo(f"export:   {gt_usd}  (ground-truth strands as time-sampled USD BasisCurves)")
    typer.echo(f"report:   {report}  and {report.with_suffix('.html')} (open in a browser)")
    typer.echo(f"figures:  {report.parent / 'figures'}/  scores: {report.parent / 'report.json'}")


@app.command()
def bench(
    out: Path = typer.Option(Path("BENCHMARKS.md"), help="Markdown file to (re)write."),
    quick: bool = typer.Option(False, help="Small captures only (a smoke run, minutes less)."),
    blender_dev: Path | None = typer.Option(None, help="Blender-rendered capture to score too "
                                               "(default ../shared/data/blender_dev when present)."),
    workdir: Path | None = typer.Option(None, help="Keep the benchmark captures and runs here."),
    only: str | None = typer.Option(None, help="Rerun only these sections (comma-separated: "
                                    "capture, simulation, preprocess, motion, prediction, "
                                    "prediction_former, ribbons, depth_ladder, strands, "
                                    "strands_former), replacing them in the existing file."),
):
    """Measure accuracy against ground truth and speed; write BENCHMARKS.md."""
    from dynhair.bench import run_benchmarks

    sections = None if only is None else [x.strip() for x in only.split(",") if x.strip()]
    try:
        path = run_benchmarks(out, quick=quick, blender_dev=blender_dev, workdir=workdir,
                              only=sections)
    except (ValueError, FileNotFoundError) as exc:
        raise _fail(str(exc)) from None
    typer.echo(f"wrote {path}")


if __name__ == "__main__":      # last, so that every command above is registered
    app()
