"""Assemble a synthetic capture with exact ground truth: ``dynhair synth``.

Head → hairstyle (rest shape) → strand simulation (head motion, wind) → camera rig →
per-view rendering with motion blur → a ``dynhair-capture/1`` folder, plus ground truth
(strands with identity, head motion, hair masks, per-point visibility) and pictures
(contact sheet, one preview video per view).

The capture is built in ``OUT.partial-*`` and renamed to ``OUT`` only when complete, so an
interrupted run never leaves a folder that looks like a capture.

Layout written (in addition to the capture format itself)::

    gt/strands.npz             strands (T, N, K, 3) float32 world metres (frame centres)
    gt/rest_strands.npz        rest (N, K, 3) head coords; colors (N, 3) linear RGB
    gt/visibility/<view>.npz   bits: packed (T, N*K) visibility; shape (T, N, K)
                               (read with dynhair.capture.ground_truth.read_gt_visibility)
    gt/masks/<view>/%04d.png   hair coverage, 8-bit (255 = pixel fully covered)
    synth.json                 config, seed, timings, simulation report
    contact_sheet.png          every view of the middle frame
    previews/<view>.mp4        a short video per view
"""

from __future__ import annotations

import json
import os
import shutil
import time
import uuid
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from .presets import SynthConfig, get_preset
from .rig import rig_cameras

SAMPLES_FILE = "_samples.npy"  # simulation output, deleted once rendered


@dataclass(frozen=True)
class _RenderJob:
    """Everything a worker process needs to render one view (small, picklable)."""

    root: str
    view_index: int
    name: str
    camera: dict
    blur_samples: int
    frames: int
    first_sample: int  # simulation samples before the first filmed one (lead-in)
    head_vertices: np.ndarray
    head_faces: np.ndarray
    face_albedo: np.ndarray
    head_R: np.ndarray  # (T*S, 3, 3)
    head_t: np.ndarray  # (T*S, 3)
    colors: np.ndarray
    noise: float
    seed: int


def sample_times(cfg: SynthConfig) -> np.ndarray:
    """Simulation output times (seconds), ``(T * S,)``: S sub-frame samples per frame.

    Frame ``f`` is exposed around ``lead_in + f * frame_step / fps``; its S samples sit at the centres
    of S equal parts of the ``shutter / fps`` exposure (S is odd, so the middle sample is the
    frame's own time, the GT pose).
    """
    s = cfg.blur_samples if cfg.shutter > 0 else 1
    centres = cfg.lead_in_s + np.arange(cfg.frames) * cfg.frame_step / cfg.fps
    if s == 1:
        return centres
    # centres of S equal slices of the exposure: never shared with the next frame's samples,
    # even with the shutter fully open
    offsets = ((np.arange(s) + 0.5) / s - 0.5) * cfg.shutter / cfg.fps
    return (centres[:, None] + offsets[None, :]).ravel()


def make_capture(out, preset: str = "demo", seed: int = 0, *, progress: bool = True,
                 workers: int | None = None, overwrite: bool = False, **overrides) -> Path:
    """Generate a synthetic capture folder.

    Parameters
    ----------
    out : path of the capture folder to create.
    preset : a key of :data:`dynhair.synth.presets.PRESETS`.
    seed : int; the same preset, overrides and seed give the same capture.
    progress : show rich progress bars.
    workers : render processes (default: CPU count, at most the number of views).
    overwrite : replace ``out`` if it exists.
    **overrides : any :class:`SynthConfig` field (``views=6, width=320, ...``).

    Returns
    -------
    Path of the finished capture folder.
    """
    cfg = get_preset(preset).with_overrides(**overrides)
    out = Path(out)
    if out.exists() and not overwrite:
        raise FileExistsError(f"{out} exists; choose another folder or pass overwrite=True "
                              "(--overwrite on the command line)")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f"{out.name}.partial-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    try:
        if preset == "calibration":  # a board moved through the rig, no head or hair
            from .calibration import build_calibration_recording

            build_calibration_recording(tmp, cfg, seed, progress)
        else:
            _build(tmp, cfg, preset, seed, progress, workers)
        if out.exists():
            shutil.rmtree(out)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def _build(root: Path, cfg: SynthConfig, preset: str, seed: int, progress: bool,
           workers: int | None) -> None:
    from ..capture.format import write_capture_json, write_ground_truth
    from ..capture.head import write_head_motion_json, write_obj, write_scalp_json
    from .dynamics import HairSimParams, simulate_hair, simulation_report
    from .hairstyle import make_hairstyle
    from .head import make_head
    from .motion import head_motion
    from .render import strand_colors
    from .wind import Wind

    seeds = np.random.SeedSequence(seed).generate_state(6)
    timings: dict[str, float] = {}
    clock = time.perf_counter()

    def lap(name):
        nonlocal clock
        now = time.perf_counter()
        timings[name] = round(now - clock, 3)
        clock = now

    with progress_bar(progress) as bar:
        task = bar.add_task("head and hairstyle", total=1)
        head = make_head(seed=int(seeds[0]))
        rest = make_hairstyle(head, cfg.hairstyle, num_strands=cfg.strands,
                              points_per_strand=cfg.points, seed=int(seeds[1]))
        colors = strand_colors(len(rest), seed=int(seeds[2]))
        lap("head_and_hairstyle_s")
        bar.update(task, completed=1)

        times = sample_times(cfg)
        s = len(times) // cfg.frames
        # the lead-in is simulated (the motion and wind ramp up, the hair gets moving) but
        # not filmed: its samples come first in the simulation output
        first = times[0]
        lead = np.arange(0.0, first, 1.0 / cfg.fps)
        lead = lead[lead < first - 1e-9]
        n_lead = len(lead)
        all_times = np.concatenate([lead, times])
        kind = cfg.motion
        params = {} if kind == "still" else {"amplitude_deg": cfg.motion_amplitude_deg,
                                              "frequency_hz": cfg.motion_frequency_hz}
        all_R, all_t = head_motion(kind, all_times, **params)
        head_R, head_t = all_R[n_lead:], all_t[n_lead:]
        wind = Wind(speed=cfg.wind) if cfg.wind > 0 else None
        samples = np.lib.format.open_memmap(root / SAMPLES_FILE,
                                            mode="w+", dtype=np.float32,
                                            shape=(len(all_times), *rest.shape))
        task = bar.add_task("simulating hair", total=len(all_times))
        simulate_hair(rest, all_times, all_R, all_t, head.sdf,
                      HairSimParams(hair_friction=cfg.hair_friction), wind=wind, seed=int(seeds[3]),
                      out=samples, progress=lambda done, total: bar.update(task, completed=done))
        samples.flush()
        centre = np.arange(cfg.frames) * s + s // 2
        gt = np.asarray(samples[n_lead + centre])
        report = simulation_report(rest, gt, sdf=head.sdf, times=times[centre],
                                   head_R=head_R[centre], head_t=head_t[centre])
        lap("simulation_s")

        cameras = rig_cameras(cfg, seed)
        names = [f"cam{i:02d}" for i in range(cfg.views)]
        jobs = [_RenderJob(str(root), i, names[i], cameras[i].to_dict(), s,
                           cfg.frames, n_lead, head.vertices, head.faces, head.face_albedo, head_R,
                           head_t, colors, cfg.noise, int(seeds[5]) + 1000 * i)
                for i in range(cfg.views)]
        del samples
        task = bar.add_task("rendering view·frames", total=cfg.views * cfg.frames)
        n_workers = max(1, min(workers or os.cpu_count() or 1, cfg.views))
        stats = _render_all(jobs, n_workers, lambda k: bar.advance(task, k))
        lap("render_s")

        task = bar.add_task("writing capture", total=2 + cfg.views)
        write_obj(root / "head.obj", head.vertices, head.faces[:head.num_skin_faces])
        write_obj(root / "chessboard.obj", head.vertices, head.faces[head.num_skin_faces:])
        write_scalp_json(root / "scalp.json", head.scalp_vertices)
        write_head_motion_json(root / "head_motion.json", head_R[centre], head_t[centre])
        write_ground_truth(root / "gt" / "strands.npz", gt)
        np.savez_compressed(root / "gt" / "rest_strands.npz", rest=rest, colors=colors,
                            roots=rest[:, 0])
        masks = _write_painted_masks(root, names, cfg)
        chessboard = {"inner_corners": list(head.chessboard_inner_corners),
                      "square": float(head.chessboard_square),
                      "corners_head": head.chessboard_corners.tolist()}
        write_capture_json(
            root, fps=cfg.fps / cfg.frame_step, num_frames=cfg.frames,
            views=[{"name": n, "camera": c, "frames": f"views/{n}/%04d.png"}
                   for n, c in zip(names, cameras)],
            head={"mesh": "head.obj", "scalp_vertices": "scalp.json",
                  "parting_line": head.parting_line},
            head_motion="head_motion.json", chessboard=chessboard, masks=masks,
            ground_truth="gt/strands.npz")
        os.remove(root / SAMPLES_FILE)
        bar.advance(task, 2)
        _write_pictures(root, names, cfg, lambda: bar.advance(task, 1))
        lap("write_s")

    info = {"generator": "dynhair.synth", "preset": preset, "seed": seed,
            "config": cfg.to_dict(), "timings": timings, "simulation": _plain(report),
            "render": stats}
    (root / "synth.json").write_text(json.dumps(info, indent=1))


def _plain(d: dict) -> dict:
    out = {}
    for k, v in d.items():
        v = np.asarray(v)
        out[k] = v.item() if v.size == 1 else v.tolist()
    return out


def progress_bar(enabled: bool):
    """Rich progress bars on stderr, laid out like the pipeline's; they stay on screen (a
    transient bar shows nothing where stderr is not a terminal, e.g. under ``make``
    in a log). A disabled one accepts the same calls and prints nothing."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(TextColumn("[bold]{task.description:<22}"), BarColumn(),
                    MofNCompleteColumn(), TimeElapsedColumn(), TimeRemainingColumn(),
                    console=Console(stderr=True), disable=not enabled)


def _count_rendered(root: Path, names: list[str]) -> int:
    """Frames rendered so far: GT coverage masks on disk (written after each frame's image)."""
    n = 0
    for name in names:
        try:
            n += sum(1 for e in os.scandir(root / "gt" / "masks" / name) if e.name.endswith(".png"))
        except FileNotFoundError:
            pass
    return n


def _render_all(jobs, n_workers: int, advance) -> dict:
    """Render every view; ``advance(k)`` is called as frames finish (per view·frame, also
    when views render in worker processes: the main process counts the frames on disk)."""
    per_view = {}
    if n_workers == 1:
        for job in jobs:
            per_view[job.name] = _render_view(job, advance)
    else:
        from concurrent.futures import FIRST_COMPLETED, wait

        ctx = get_context("spawn")  # numba's threads do not survive fork
        root, names = Path(jobs[0].root), [job.name for job in jobs]
        shown = 0
        with ProcessPoolExecutor(n_workers, mp_context=ctx, initializer=_one_thread) as pool:
            futures = {pool.submit(_render_view, job): job for job in jobs}
            pending = set(futures)
            while pending:
                _, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
                now = _count_rendered(root, names)
                if now > shown:
                    advance(now - shown)
                    shown = now
            for fut, job in futures.items():
                per_view[job.name] = fut.result()
        total = sum(job.frames for job in jobs)
        if total > shown:
            advance(total - shown)
    secs = [v["seconds_per_frame"] for v in per_view.values()]
    return {"seconds_per_view_frame": float(np.mean(secs)), "views": per_view}


def _one_thread() -> None:
    """Render workers run one numba thread each: views in parallel scale better than
    threads inside one render on a shared machine (the renderer is deterministic either way)."""
    os.environ["NUMBA_NUM_THREADS"] = "1"


def _render_view(job: _RenderJob, advance=None) -> dict:
    """Render every frame of one view; write images, GT masks and visibility bits."""
    import cv2

    from ..capture.camera import Camera
    from ..geometry.visibility import project_visible
    from .render import RenderParams, render_frame

    root = Path(job.root)
    cam = Camera.from_dict(job.camera)
    samples = np.load(root / SAMPLES_FILE, mmap_mode="r")
    s = job.blur_samples
    n, k = samples.shape[1:3]
    params = RenderParams(noise_sigma=job.noise)
    img_dir = root / "views" / job.name
    mask_dir = root / "gt" / "masks" / job.name
    img_dir.mkdir(parents=True, exist_ok=True)
    mask_dir.mkdir(parents=True, exist_ok=True)
    bits = np.zeros((job.frames, (n * k + 7) // 8), np.uint8)
    t0 = time.perf_counter()
    for f in range(job.frames):
        sl = slice(f * s, (f + 1) * s)
        strands = np.asarray(samples[job.first_sample + f * s:job.first_sample + (f + 1) * s])
        R, t = job.head_R[sl], job.head_t[sl]
        verts = np.einsum("sij,vj->svi", R, job.head_vertices) + t[:, None, :]
        res = render_frame(cam, strands, verts.astype(np.float32), job.head_faces,
                           job.face_albedo, job.colors, params, seed=job.seed + f)
        cv2.imwrite(str(img_dir / f"{f:04d}.png"), res.image[:, :, ::-1])
        cov = np.clip(np.round(res.hair_coverage * 255), 0, 255).astype(np.uint8)
        cv2.imwrite(str(mask_dir / f"{f:04d}.png"), cov)
        _, vis = project_visible(cam, strands[s // 2].reshape(-1, 3), res.depth)
        bits[f] = np.packbits(vis)
        if advance is not None:
            advance(1)
    elapsed = time.perf_counter() - t0
    vis_dir = root / "gt" / "visibility"
    vis_dir.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(vis_dir / f"{job.name}.npz", bits=bits,
                        shape=np.array([job.frames, n, k]))
    return {"seconds_per_frame": elapsed / job.frames}


def _write_painted_masks(root: Path, names: list[str], cfg: SynthConfig) -> dict:
    """Binary hair masks for a few (view, frame 0) pairs, as a user would paint them."""
    import cv2

    picks = np.linspace(0, len(names) - 1, num=min(cfg.masks, len(names))).round().astype(int)
    masks = {}
    (root / "masks").mkdir(exist_ok=True)
    for i in dict.fromkeys(picks.tolist()):
        cov = cv2.imread(str(root / "gt" / "masks" / names[i] / "0000.png"), cv2.IMREAD_GRAYSCALE)
        painted = (cov > 20).astype(np.uint8) * 255
        painted = cv2.morphologyEx(painted, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
        path = root / "masks" / f"{names[i]}_0000.png"
        cv2.imwrite(str(path), painted)
        masks[names[i]] = {0: f"masks/{names[i]}_0000.png"}
    return masks


def _write_pictures(root: Path, names: list[str], cfg: SynthConfig, advance=None) -> None:
    """Contact sheet (all views of the middle frame) and one preview video per view."""
    import cv2

    from ..capture.video import write_video

    mid = cfg.frames // 2
    tiles = []
    for n in names:
        img = cv2.imread(str(root / "views" / n / f"{mid:04d}.png"))
        cv2.putText(img, n, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1,
                    cv2.LINE_AA)
        tiles.append(img)
    cols = int(np.ceil(np.sqrt(len(tiles) * 4 / 3)))
    rows = int(np.ceil(len(tiles) / cols))
    blank = np.zeros_like(tiles[0])
    tiles += [blank] * (rows * cols - len(tiles))
    sheet = np.vstack([np.hstack(tiles[r * cols:(r + 1) * cols]) for r in range(rows)])
    cv2.imwrite(str(root / "contact_sheet.png"), sheet)
    (root / "previews").mkdir(exist_ok=True)
    for n in names:
        frames = (cv2.imread(str(root / "views" / n / f"{f:04d}.png"))[:, :, ::-1]
                  for f in range(cfg.frames))
        write_video(root / "previews" / f"{n}.mp4", frames, fps=min(cfg.fps, 30.0))
        if advance is not None:
            advance()
