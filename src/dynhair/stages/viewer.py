"""The 3D viewer of a run folder (:mod:`dynhair.figures.viewer`) from what the stages wrote:
the §5 strands (``RUN/strands.zarr``), the tracked head, the cameras, each frame's §3 ribbons
and, on a synthetic capture, the GT strands; and the report's section that shows it.

:func:`viewer_scene` takes anything ``dynhair view`` accepts: a run folder, or a strand file
(then only the strands, unless a capture is given too).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from dynhair.figures.viewer import (
    ViewerScene,
    camera_frusta,
    layer_budget,
    polyline_frames,
    read_strand_frames,
    write_viewer,
)
from dynhair.strands import StrandSet

from .preprocess import has_head_track, read_head_track
from .ribbons import load_frame_ribbons, ribbon_frames
from .spacetime import STRAND_STORES

__all__ = ["is_run_folder", "run_capture", "viewer_report_section", "viewer_scene"]

_MAX_HEAD_FACES = 200_000


def is_run_folder(path) -> bool:
    """Whether ``path`` is a ``dynhair run`` folder (it has ``run.json``)."""
    return (Path(path) / "run.json").is_file()


def run_capture(run) -> Path | None:
    """The capture folder a run was made from (``run.json``), if it still exists."""
    try:
        cap = json.loads((Path(run) / "run.json").read_text()).get("capture")
    except (OSError, ValueError, AttributeError):
        return None
    return Path(cap) if isinstance(cap, str) and Path(cap).is_dir() else None


def _head_pose(cap, run, T: int):
    if run is not None and has_head_track(run):
        track = read_head_track(run)
        R, t = np.asarray(track.R), np.asarray(track.t)
    else:
        poses = [cap.head_pose(min(f, cap.num_frames - 1)) for f in range(T)]
        R, t = np.stack([p[0] for p in poses]), np.stack([p[1] for p in poses])
    n = len(R)
    idx = np.minimum(np.arange(T), n - 1)
    return R[idx], t[idx]


def _ribbon_layer(run, T: int, present: set[str]):
    frames = set(ribbon_frames(run))
    if not frames:
        return None
    sets = []
    for f in range(T):
        if f in frames:
            r = load_frame_ribbons(run, f)
            sets.append(StrandSet(r.points, r.offsets))
        else:
            sets.append(StrandSet(np.zeros((0, 3), np.float32), np.zeros(1, np.int64)))
    return polyline_frames(sets, layer_budget("ribbons", present), same_curves=False)


def viewer_scene(src, capture=None, store: str = "strands.zarr", fps: float | None = None,
                 ribbons: bool = True, gt: bool = True) -> ViewerScene:
    """The viewer scene of a run folder or strand file.

    Parameters
    ----------
    src : a run folder (its ``store``; the capture from ``run.json`` unless given) or any
        strand file :func:`dynhair.figures.viewer.read_strand_frames` reads.
    capture : capture folder: the head, cameras and GT strands come from it (a loaded
        :class:`~dynhair.capture.Capture` is accepted too).
    store : which of the run's strand stores (``strands.zarr``, ``strands_per_frame.zarr``).
    ribbons, gt : add the run's §3 ribbons and the capture's GT strands where there are.
    """
    from dynhair.capture import Capture, load_capture

    src = Path(src)
    run = src if is_run_folder(src) else None
    if run is not None:
        if store not in STRAND_STORES:
            raise ValueError(f"store {store!r}: use one of {', '.join(STRAND_STORES)}")
        if not (run / store).exists():
            raise FileNotFoundError(f"{run / store}: this run has no §5 strands yet; run "
                                    f"`dynhair run CAPTURE -o {run} --ribbons real` first")
        capture = capture if capture is not None else run_capture(run)
    frames, info = read_strand_frames(run / store if run is not None else src, fps)
    T = len(frames)
    cap = None
    if capture is not None:
        cap = capture if isinstance(capture, Capture) else load_capture(capture)
    present = {"strands"}
    gt_frames = None
    if cap is not None and gt and cap.ground_truth is not None:
        gt_frames = [StrandSet.from_dense(d) for d in cap.load_ground_truth(0, min(T, cap.num_frames))]
        present.add("gt")
    if ribbons and run is not None and ribbon_frames(run):
        present.add("ribbons")
    rate = info["fps"] if fps is not None or run is None or cap is None else cap.fps
    scene = ViewerScene(strands=polyline_frames(frames, layer_budget("strands", present)),
                        fps=rate, title=str(run.name if run is not None else src.name),
                        up=info["up"], notes=info["notes"])
    if cap is None:
        return scene
    if gt_frames is not None:
        scene.gt = polyline_frames(gt_frames, layer_budget("gt", present))
    if "ribbons" in present:
        scene.ribbons = _ribbon_layer(run, T, present)
        if scene.ribbons.total_curves == 0:
            scene.ribbons = None
            scene.notes.append("§3 ribbons: none (the run's ribbons stage found no curves)")
    if len(cap.head.faces) <= _MAX_HEAD_FACES:
        scene.head_vertices, scene.head_faces = cap.head.vertices, cap.head.faces
        scene.head_R, scene.head_t = _head_pose(cap, run, T)
    else:
        scene.notes.append(f"head mesh left out ({len(cap.head.faces)} faces)")
    cams = [v.camera for v in cap.views]
    pts = scene.strands.positions
    centre = pts.mean(axis=0) if len(pts) else np.zeros(3)
    dist = float(np.median([np.linalg.norm(c.center - centre) for c in cams]))
    scene.cameras = list(zip(cap.view_names, camera_frusta(cams, 0.25 * dist)))
    tracked = run is not None and has_head_track(run)
    scene.notes.append(f"capture {cap.root}: {len(cams)} cameras, head pose "
                       + ("tracked by the run" if tracked else "from the capture"))
    return scene


def viewer_report_section(capture, run_dir, report_dir, figures: str = "figures",
                          screenshot: bool = True) -> str:
    """Markdown for the report: the 3D viewer of the run (``figures/viewer.html``, in an
    ``<iframe>`` of ``report.html``) and its screenshot in headless Chromium
    (``figures/viewer.png``), or a line saying why there is none."""
    from dynhair.figures.browser import find_chromium
    from dynhair.figures.browser import screenshot as take_screenshot

    run_dir = Path(run_dir)
    if not (run_dir / "strands.zarr").exists():
        return ""
    figs = Path(report_dir) / figures
    figs.mkdir(parents=True, exist_ok=True)
    scene = viewer_scene(run_dir, capture)
    write_viewer(scene, figs / "viewer.html", embedded=True)
    pf = scene.strands
    lines = ["## The strands in 3D", "",
             f'<iframe src="{figures}/viewer.html" title="3D strand viewer" width="100%" '
             'height="640" style="border:1px solid #bbb"></iframe>', "",
             f"[Open the viewer on its own]({figures}/viewer.html): drag to orbit, scroll to "
             "zoom, right-drag to pan; the slider and play button go through the frames. It "
             f"shows {int(pf.curves_per_frame.max())} of the {pf.total_curves} §5 strands of "
             f"each of {pf.num_frames} frames ("
             + ("subsampled so that the page stays under 20 MB" if pf.point_step > 1
                or pf.curves_per_frame.max() < pf.total_curves else "all of them: the page "
                "stays under 20 MB; larger runs are subsampled") + "), "
             "coloured by strand id (the same hair keeps its colour) or root → tip; the head, "
             "cameras, §3 ribbons and GT strands can be switched on and off.", ""]
    exe = find_chromium() if screenshot else None
    if exe is None:
        lines += ["(No screenshot: " + ("this machine has no Chromium — `apt-get install "
                  "chromium` and rewrite the report to get one.)" if screenshot else
                  "not asked for.)"), ""]
        return "\n".join(lines)
    try:
        take_screenshot(figs / "viewer.html", figs / "viewer.png", chromium=exe)
    except (RuntimeError, TimeoutError, OSError) as e:
        lines += [f"(No screenshot: headless Chromium failed: {e}.)", ""]
        return "\n".join(lines)
    lines += [f"![the viewer in headless Chromium]({figures}/viewer.png)", "",
              "The viewer at frame 0 as headless Chromium (software WebGL) drew it.", ""]
    return "\n".join(lines)
