"""What §5 costs: CPU seconds per strand·frame of a run, today's code beside a former commit's.

The measurement is the pipeline itself, so it holds for any version of §5 whatever its
internal steps: ``dynhair run CAPTURE -o RUN --ribbons gt --strands N --frames A:B --stages
spacetime`` in a subprocess (one worker, one numba thread), then the CPU seconds and peak
memory that the runner recorded in the manifests of the §5 stages (every stage whose name
starts with ``spacetime``), divided by N × frames.

A former commit's code is its ``src/`` tree read with ``git archive`` into the bench's work
folder and put first on ``PYTHONPATH`` of the subprocess; its run folder gets hard links to
the upstream stages of today's run (motion paths, GT ribbons, head tracking, roots, masks:
their cache keys depend on their configs, not on the code), so both codes grow strands from
the very same inputs and only §5 runs twice.

* :func:`spacetime_cost` — the §5 CPU seconds, steps and peak memory of a finished run.
* :func:`run_spacetime` — run §5 of a capture in a subprocess with a given source tree.
* :func:`former_source` — a former commit's ``src/`` tree.
* :func:`measure_spacetime` — both codes on the same capture, side by side.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["spacetime_cost", "run_spacetime", "run_cli", "link_stages", "former_source",
           "measure_spacetime", "one_frame_cost"]

REPO = Path(__file__).resolve().parents[3]


def spacetime_cost(run) -> dict:
    """The §5 part of a finished run, from its manifests.

    Parameters
    ----------
    run : path, a run folder where ``dynhair run`` finished the §5 stages.

    Returns
    -------
    dict: ``cpu_seconds`` and ``wall_seconds`` (summed over the items of every stage named
    ``spacetime*``), ``peak_rss_mb`` (largest item), ``stages`` (per stage: cpu, items),
    ``strands``, ``frames`` and ``steps`` (seconds of each §5 step from the spacetime summary,
    when it has them).
    """
    run = Path(run)
    cpu = wall = peak = 0.0
    stages = {}
    for manifest in sorted(run.glob("spacetime*/manifest.json")):
        doc = json.loads(manifest.read_text())
        items = [(it.get("timing") or {}) for it in doc.get("items", {}).values()]
        c = sum(float(t.get("cpu_seconds") or 0.0) for t in items)
        stages[manifest.parent.name] = {"cpu_seconds": c, "items": len(items)}
        cpu += c
        wall += sum(float(t.get("seconds") or 0.0) for t in items)
        peak = max([peak] + [float(t.get("peak_rss_mb") or 0.0) for t in items])
    if not stages:
        raise FileNotFoundError(f"{run}: no finished §5 stage (spacetime*/manifest.json)")
    summary = {}
    for path in sorted(run.glob("spacetime*/*/summary.json")):
        summary = json.loads(path.read_text())
    return {"cpu_seconds": cpu, "wall_seconds": wall, "peak_rss_mb": peak, "stages": stages,
            "strands": summary.get("strands"), "frames": summary.get("frames"),
            "steps": summary.get("seconds", {}),
            "em_iterations": summary.get("em", {}).get("iterations")}


def former_source(commit: str, dest) -> Path:
    """``src/`` of ``commit`` (``git archive`` of this repository) under ``dest/<commit>``;
    kept, so the numba cache of a former run is reused."""
    out = Path(dest) / commit
    if (out / "src" / "dynhair" / "__init__.py").is_file():
        return out / "src"
    Path(dest).mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{commit}.", dir=Path(dest)))
    try:
        data = subprocess.run(["git", "-C", str(REPO), "archive", "--format=tar", commit, "src"],
                              check=True, capture_output=True).stdout
    except (OSError, subprocess.CalledProcessError) as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise RuntimeError(f"cannot read commit {commit} of {REPO} with git archive ({exc}); "
                           "the former-code comparison needs a git checkout") from None
    with tarfile.open(fileobj=__import__("io").BytesIO(data)) as tar:
        tar.extractall(tmp, filter="data")
    if out.exists():
        shutil.rmtree(out)
    os.replace(tmp, out)
    return out / "src"


def link_stages(src_run: Path, dst_run: Path, keep) -> None:
    """Hard-link the stage folders of ``src_run`` whose name ``keep(name)`` accepts into
    ``dst_run``, where not there yet: a former code's run starts from today's upstream
    outputs (their cache keys depend on configs, not code)."""
    dst_run.mkdir(parents=True, exist_ok=True)
    for stage in src_run.iterdir():
        if stage.is_dir() and keep(stage.name) and not (dst_run / stage.name).exists():
            shutil.copytree(stage, dst_run / stage.name, copy_function=os.link)


def run_cli(args, source=None, timeout: float = 3600.0, what: str = "run") -> None:
    """``dynhair ARGS`` in a subprocess, one numba / OpenMP thread, with ``source`` (a former
    commit's ``src/`` tree) first on its ``PYTHONPATH``; RuntimeError naming ``what`` and the
    output's last lines when it fails."""
    env = {**os.environ, "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    if source is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(source), env.get("PYTHONPATH", "")])
    cmd = [sys.executable, "-m", "dynhair.cli", *map(str, args)]
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)
    if res.returncode != 0:
        tail = (res.stderr or res.stdout).strip().splitlines()[-3:]
        raise RuntimeError(f"{what} failed ({' '.join(cmd[2:])}): {' | '.join(tail)}")


def run_spacetime(capture, run, strands: int, frames: range, source=None,
                  timeout: float = 3600.0, extra=()) -> dict:
    """§5 of ``capture`` (GT-made ribbons) into ``run`` in a subprocess; its :func:`spacetime_cost`.

    Parameters
    ----------
    capture, run : paths.
    strands : roots grown; frames : the capture's frames (``--frames A:B``).
    source : a ``src/`` tree to run (a former commit's), or None for today's.
    timeout : seconds.
    extra : more ``dynhair run`` arguments.
    """
    run_cli(["run", capture, "-o", run, "--ribbons", "gt", "--strands", int(strands),
             "--frames", f"{frames.start}:{frames.stop}", "--stages", "spacetime",
             "--workers", "1", "-q", *extra], source, timeout, "§5 run")
    return spacetime_cost(run)


def measure_spacetime(capture, work, strands: int, frames: range, former: str | None = None,
                      warm_capture=None, timeout: float = 3600.0) -> dict:
    """§5 of today's code (and of ``former``'s, on the same upstream outputs) on one capture.

    Parameters
    ----------
    capture, work : paths (runs go to ``work/run_<capture>_<strands>_<A>-<B>[_<former>]``).
    strands, frames : the run's roots and capture frames.
    former : a commit to compare with, or None.
    warm_capture : a small capture (e.g. ``dynhair synth --preset tiny``) that each code runs
        once first, so that neither pays for compiling its numba kernels in the timed run (a
        former tree's cache starts empty; today's is stale after any change); None: no
        warm-up.
    timeout : seconds per run.

    Returns
    -------
    dict ``{"today": cost, former: cost}`` (:func:`spacetime_cost` plus ``ms_per_strand_frame``
    = CPU ms / (strands × frames)).
    """
    work = Path(work)
    tag = f"{Path(capture).name}_{strands}_{frames.start}-{frames.stop}"
    src = former_source(former, work) if former else None
    codes = {"today": None, **({former: src} if former else {})}
    if warm_capture is not None:
        from ..capture import load_capture

        warm = range(0, min(3, load_capture(warm_capture).num_frames))
        for name, tree in codes.items():
            run_spacetime(warm_capture, work / f"warm_{name}", 50, warm, source=tree,
                          timeout=timeout)
    out = {}
    today = work / f"run_{tag}"
    for name, tree in codes.items():
        run = today if tree is None else work / f"run_{tag}_{name}"
        if tree is not None:
            link_stages(today, run, lambda name: not name.startswith("spacetime"))
        out[name] = run_spacetime(capture, run, strands, frames, source=tree, timeout=timeout)
        out[name]["ms_per_strand_frame"] = (1000.0 * out[name]["cpu_seconds"]
                                            / (strands * len(frames)))
    return out


def one_frame_cost(inputs, t: int, params, em_iterations: float) -> dict:
    """CPU seconds of each §5 step for one frame at any size, and the ms per strand·frame
    they add up to (one process, the caller's numba threads).

    The steps of :mod:`dynhair.spacetime.steps` for frame ``t``: :func:`grow_frame` (ribbon
    warps, fields, growing), :func:`initial_strands` (S_0 and its visibility, with frame t's
    own lengths as the preferred ones) and one :func:`em_frame_pass` whose sources are S_0 of
    frame t standing in for every neighbour t + Δ (as much prediction work as the real
    neighbours: each is warped from its frame t + Δ to t along that frame's paths).

    Parameters
    ----------
    inputs : SequenceInputs (frames ``t − 3 … t + 3`` must exist, ribbons of t ± 2;
        :func:`dynhair.stages.spacetime.run_folder_inputs` of a run folder).
    t : int, the capture's frame number.
    params : SpacetimeParams.
    em_iterations : EM iterations a run spends per frame (e.g. the mean of a small run's
        ``em.iterations``), the factor of the E- and M-step's cost.

    Returns
    -------
    dict: ``seconds`` per step (``warp``, ``fields``, ``grow``, ``initial``, ``e_step``,
    ``m_step``, ``visibility``; the EM ones for one iteration), ``strands`` (grown),
    ``per_frame_s`` (warp + fields), ``ms_per_strand_frame`` (everything, with
    ``em_iterations`` EM iterations, over the roots), ``peak_rss_mb`` of this process.
    """
    import resource
    import time

    from ..spacetime.steps import em_frame_pass, grow_frame, initial_strands

    reach = max([abs(int(d)) for d in params.warp_deltas] or [0])
    ribbons = {f: inputs.ribbons(f) for f in range(t - reach, t + reach + 1)
               if inputs.first_frame <= f < inputs.first_frame + inputs.num_frames}
    sec = {}
    clock = time.process_time()
    grown, _, step = grow_frame(inputs, t, params, ribbons)
    total = time.process_time() - clock
    wall = max(step.get("warp", 0) + step.get("fields", 0) + step.get("grow", 0), 1e-9)
    for k in ("warp", "fields", "grow"):          # the step's CPU split as its wall seconds
        sec[k] = total * step.get(k, 0.0) / wall
    clock = time.process_time()
    s0 = initial_strands(inputs, t, grown, np.asarray(grown.lengths, np.float64), params)
    sec["initial"] = time.process_time() - clock
    sources = {t + int(d): s0 for d in params.em.deltas
               if inputs.first_frame <= t + int(d) < inputs.first_frame + inputs.num_frames}
    clock = time.process_time()
    _, em = em_frame_pass(inputs, t, sources, (grown.grid, grown.direction), params, 1)
    cpu = time.process_time() - clock
    wall = max(sum(em.values()), 1e-9)
    for k in ("e_step", "m_step", "visibility"):
        sec[k] = cpu * em.get(k, 0.0) / wall
    n = len(inputs.roots_head)
    per_frame = sec["warp"] + sec["fields"]
    spent = per_frame + sec["grow"] + sec["initial"] + em_iterations * (
        sec["e_step"] + sec["m_step"] + sec["visibility"])
    return {"seconds": sec, "strands": int((grown.valid >= 2).sum()), "roots": n,
            "per_frame_s": per_frame, "ms_per_strand_frame": 1000.0 * spent / n,
            "em_iterations": float(em_iterations),
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}

