"""What §3 costs: CPU seconds per view·frame of each §3 stage, today's code beside a former one's.

The measurement is the pipeline itself: ``dynhair run CAPTURE -o RUN --stages ribbons
--workers 1`` in a subprocess (one numba thread), then the CPU seconds that the runner recorded
per item in the manifests of the four §3 stages (``hair_orientation``, ``hair_depth``,
``hair_points``, ``ribbons``), summed per stage and divided by views × frames. A former commit's
code is its ``src/`` tree (:func:`dynhair.evaluate.spacetime_speed.former_source`) first on the
subprocess' ``PYTHONPATH``; its run folder gets hard links to the stages before §3 of today's
run (chessboard, masks, head tracking, roots: their cache keys depend on their configs, not on
the code), so both codes run §3 from the very same inputs.

* :func:`section3_cost` — CPU seconds per view·frame of each §3 stage of a finished run.
* :func:`measure_section3` — both codes on one capture, side by side.

The first item of a stage pays for compiling its numba kernels where the code's cache is cold
(a fresh ``src/`` tree, or today's after an edit); ``warm_capture`` runs each code once on a
small capture first so that the timed runs do not.
"""

from __future__ import annotations

import json
from pathlib import Path

from .spacetime_speed import former_source, link_stages, run_cli

__all__ = ["SECTION3_STAGES", "measure_section3", "section3_cost"]

SECTION3_STAGES = ("hair_orientation", "hair_depth", "hair_points", "ribbons")


def section3_cost(run, views: int, frames: int) -> dict:
    """CPU seconds per view·frame of each §3 stage of a finished run, from its manifests.

    Parameters
    ----------
    run : path, a run folder where ``dynhair run`` finished the ``ribbons`` stage.
    views, frames : the capture's views and the frames run (the divisor).

    Returns
    -------
    dict: stage name → CPU s per view·frame (``total``: their sum), and ``wall`` → the same of
    wall seconds (noisy on a shared machine).
    """
    run = Path(run)
    out, wall = {}, {}
    for stage in SECTION3_STAGES:
        path = run / stage / "manifest.json"
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no finished {stage} stage; run `dynhair run "
                                    "CAPTURE -o RUN --stages ribbons` first")
        items = [(it.get("timing") or {}) for it in
                 json.loads(path.read_text()).get("items", {}).values()]
        out[stage] = sum(float(t.get("cpu_seconds") or 0.0) for t in items) / (views * frames)
        wall[stage] = sum(float(t.get("seconds") or 0.0) for t in items) / (views * frames)
    out["total"] = sum(out[s] for s in SECTION3_STAGES)
    wall["total"] = sum(wall[s] for s in SECTION3_STAGES)
    return {**out, "wall": wall}


def _run_section3(capture, run, source, frames: range, timeout: float) -> None:
    run_cli(["run", capture, "-o", run, "--stages", "ribbons", "--frames",
             f"{frames.start}:{frames.stop}", "--workers", "1", "-q"], source, timeout, "§3 run")


def measure_section3(capture, work, frames: range = range(0, 1),
                     former: str | None = "572969b", warm_capture=None,
                     timeout: float = 7200.0) -> dict:
    """§3 of today's code (and of ``former``'s, from the same upstream outputs) on one capture.

    Parameters
    ----------
    capture : path of a capture (e.g. ``blender_rig``).
    work : folder of the runs (``work/run_<capture>`` and ``work/run_<capture>_<former>``).
    frames : the capture's frames run (``--frames A:B``; frame 0 by default).
    former : a commit of this repository to compare with, or None.
    warm_capture : a small capture each code runs first (compiling its kernels), or None.
    timeout : seconds per run.

    Returns
    -------
    dict ``{"today": cost, former: cost}`` of :func:`section3_cost`.
    """
    from ..capture import load_capture

    work = Path(work)
    cap = load_capture(capture)
    views = len(cap.view_names)
    codes = {"today": None, **({former: former_source(former, work)} if former else {})}
    out = {}
    today = work / f"run_{Path(capture).name}"
    for name, tree in codes.items():
        if warm_capture is not None:
            _run_section3(warm_capture, work / f"warm_{name}", tree, range(0, 1), timeout)
        run = today if tree is None else work / f"run_{Path(capture).name}_{name}"
        if tree is not None:
            link_stages(today, run, lambda name: name not in SECTION3_STAGES)
        _run_section3(capture, run, tree, frames, timeout)
        out[name] = section3_cost(run, views, len(frames))
    return out
