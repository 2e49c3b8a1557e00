"""A pipeline killed with SIGKILL mid-stage resumes and ends byte-identical to an uninterrupted run."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
import pipeline_toy_stages as toy  # noqa: E402
from dynhair.pipeline import run_pipeline  # noqa: E402
from dynhair.pipeline.cache import MARKER_NAME  # noqa: E402

HELPER = Path(__file__).parent / "pipeline_toy_stages.py"
N_VIEWS, N_FRAMES = 2, 8


def output_files(run_dir: Path) -> dict[str, bytes]:
    """Every output file of a run (not markers, manifests or run.json), by relative path."""
    out = {}
    for p in sorted(run_dir.rglob("*")):
        if p.is_file() and p.name not in (MARKER_NAME, "manifest.json", "run.json", ".lock"):
            out[p.relative_to(run_dir).as_posix()] = p.read_bytes()
    return out


def without_timing(obj):
    """A manifest (or any JSON) with every ``"timing"`` entry removed, recursively."""
    if isinstance(obj, dict):
        return {k: without_timing(v) for k, v in obj.items() if k != "timing"}
    if isinstance(obj, list):
        return [without_timing(v) for v in obj]
    return obj


def manifests(run_dir: Path) -> dict[str, dict]:
    """Every stage's ``manifest.json`` without its timings, by stage name."""
    return {p.parent.name: without_timing(json.loads(p.read_text())) for p in sorted(run_dir.glob("*/manifest.json"))}


def helper_env(**env) -> dict[str, str]:
    """Environment for the helper process: it imports the same ``dynhair`` as this test does."""
    import dynhair

    src = str(Path(dynhair.__file__).resolve().parents[1])
    path = os.pathsep.join(p for p in (src, os.environ.get("PYTHONPATH", "")) if p)
    return {**os.environ, "PYTHONPATH": path, **env}


def done_items(stage_dir: Path) -> dict[str, int]:
    """Item name → mtime_ns of its done-marker."""
    if not stage_dir.is_dir():
        return {}
    return {p.parent.name: p.stat().st_mtime_ns for p in stage_dir.glob(f"*/{MARKER_NAME}")}


@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs POSIX signals")
def test_sigkill_mid_stage_then_resume(tmp_path, monkeypatch):
    capture = toy.make_toy_capture(tmp_path / "cap", views=N_VIEWS, frames=N_FRAMES)
    monkeypatch.delenv("TOY_FAIL_FRAMES", raising=False)
    monkeypatch.delenv("TOY_SLEEP", raising=False)
    monkeypatch.delenv("TOY_CALL_LOG", raising=False)
    reference = tmp_path / "reference"
    run_pipeline(capture, reference, toy.toy_stages(), progress=False)

    run_dir = tmp_path / "run"
    env = helper_env(TOY_SLEEP="0.15", TOY_CALL_LOG=str(tmp_path / "first.log"))
    proc = subprocess.Popen([sys.executable, str(HELPER), str(capture), str(run_dir), "--workers", "2"], env=env)
    n_items = N_VIEWS * N_FRAMES
    deadline = time.monotonic() + 30
    try:
        while len(done_items(run_dir / "noise")) < 3:
            assert proc.poll() is None, "the pipeline ended before it could be killed"
            assert time.monotonic() < deadline, "the pipeline made no progress"
            time.sleep(0.005)
        proc.send_signal(signal.SIGKILL)
        assert proc.wait(10) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
    finished = done_items(run_dir / "noise")
    assert 3 <= len(finished) < n_items
    assert not (run_dir / "frame_mean").exists()

    log = tmp_path / "second.log"
    monkeypatch.setenv("TOY_CALL_LOG", str(log))
    summary = run_pipeline(capture, run_dir, toy.toy_stages(), progress=False)
    recomputed = {n for n in log.read_text().split() if "/" not in n}  # noise items
    all_items = {f"cam{v:02d}_f{t:06d}" for v in range(N_VIEWS) for t in range(N_FRAMES)}
    assert recomputed == all_items - set(finished)  # finished items were not recomputed ...
    after = done_items(run_dir / "noise")
    assert {k: after[k] for k in finished} == finished  # ... nor rewritten
    assert summary["noise"].skipped == len(finished)
    assert not any(p.name.startswith(".tmp-") for p in (run_dir / "noise").iterdir())
    assert output_files(run_dir) == output_files(reference)


@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs POSIX signals")
def test_sigkill_mid_pass_of_a_windowed_stage_then_resume(tmp_path, monkeypatch):
    """Killed inside pass 2 of the windowed 3-pass stage: pass 1 and the finished part of pass 2 are kept."""
    capture = toy.make_toy_capture(tmp_path / "cap", views=N_VIEWS, frames=N_FRAMES)
    for var in ("TOY_FAIL_FRAMES", "TOY_OFFSET_FRAMES", "TOY_SLEEP", "TOY_SLEEP_RELAX", "TOY_CALL_LOG"):
        monkeypatch.delenv(var, raising=False)
    reference = tmp_path / "reference"
    run_pipeline(capture, reference, toy.window_stages(), progress=False)

    run_dir, relax = tmp_path / "run", tmp_path / "run" / "relax"
    env = helper_env(TOY_SLEEP_RELAX="0.1")
    proc = subprocess.Popen([sys.executable, str(HELPER), str(capture), str(run_dir), "--workers", "2", "--window"],
                            env=env)
    deadline = time.monotonic() + 60
    try:
        while len([n for n in done_items(relax) if n.startswith("p02_")]) < 2:
            assert proc.poll() is None, "the pipeline ended before it could be killed"
            assert time.monotonic() < deadline, "the pipeline made no progress"
            time.sleep(0.005)
        proc.send_signal(signal.SIGKILL)
        assert proc.wait(10) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
    finished = done_items(relax)
    all_relax = {f"p{p:02d}_f{t:06d}" for p in (1, 2, 3) for t in range(N_FRAMES)}
    assert {f"p01_f{t:06d}" for t in range(N_FRAMES)} <= set(finished)  # pass 1 was complete ...
    assert not any(n.startswith("p03_") for n in finished)  # ... pass 3 not started
    assert len(finished) < 2 * N_FRAMES
    assert not (run_dir / "relax_total").exists()

    log = tmp_path / "second.log"
    monkeypatch.setenv("TOY_CALL_LOG", str(log))
    summary = run_pipeline(capture, run_dir, toy.window_stages(), progress=False)
    recomputed = {n.split("/")[1] for n in log.read_text().split() if n.startswith("relax/")}
    assert recomputed == all_relax - set(finished)  # finished passes were not recomputed ...
    after = done_items(relax)
    assert {k: after[k] for k in finished} == finished  # ... nor rewritten
    assert summary["relax"].skipped == len(finished) and summary["noise"].computed == 0
    assert not any(p.name.startswith(".tmp-") for p in relax.iterdir())
    assert output_files(run_dir) == output_files(reference)
