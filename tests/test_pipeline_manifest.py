"""Manifests are reproducible: content hashes cover results, timings live only under "timing"."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
import pipeline_toy_stages as toy  # noqa: E402
from dynhair.pipeline import Stage, StageFailed, read_manifest, run_pipeline  # noqa: E402
from test_pipeline_resume import manifests  # noqa: E402


@pytest.fixture(autouse=True)
def _clean_env(monkeypatch):
    for var in ("TOY_FAIL_FRAMES", "TOY_OFFSET_FRAMES", "TOY_SLEEP", "TOY_SLEEP_RELAX", "TOY_CALL_LOG"):
        monkeypatch.delenv(var, raising=False)


def test_two_identical_runs_write_identical_manifests(tmp_path):
    capture = toy.make_toy_capture(tmp_path / "cap", views=2, frames=4)
    for run in ("a", "b"):
        run_pipeline(capture, tmp_path / run, toy.window_stages(), progress=False)
    a, b = manifests(tmp_path / "a"), manifests(tmp_path / "b")
    assert sorted(a) == ["frame_mean", "noise", "relax", "relax_total", "seq_bound", "smooth", "total"]
    assert a == b
    # the timings are there, apart: per item and per stage
    raw = read_manifest(tmp_path / "a", "relax")
    item = raw["items"]["p03_f000001"]
    assert set(item) == {"status", "files", "content_hash", "inputs_hash", "timing"}
    assert {"seconds", "cpu_seconds", "peak_rss_mb", "finished_at", "relax_seconds"} <= set(item["timing"])
    assert {"wall_seconds", "item_seconds", "mean_item_seconds", "peak_rss_mb"} <= set(raw["timing"])
    marker = json.loads((tmp_path / "a" / "relax" / "p03_f000001" / ".done.json").read_text())
    assert marker["timing"] == item["timing"] and marker["content_hash"] == item["content_hash"]


def test_paths_stage_manifests_are_reproducible(tmp_path):
    from dynhair.capture.testing import make_tiny_capture
    from dynhair.motion.extract import MotionPathsConfig
    from dynhair.stages.motion import motion_stages, read_paths_seconds

    capture = make_tiny_capture(tmp_path / "cap", views=2, frames=6, size=(48, 32))
    stages = motion_stages(MotionPathsConfig(direction="both"))
    for run in ("a", "b"):
        run_pipeline(capture, tmp_path / run, stages, progress=False)
    a, b = manifests(tmp_path / "a"), manifests(tmp_path / "b")
    assert a == b and len(a["paths"]["items"]) == 2
    seconds = read_paths_seconds(tmp_path / "a")
    assert sorted(seconds) == ["cam00", "cam01"] and min(seconds.values()) >= 0
    timing = read_manifest(tmp_path / "a", "paths")["items"]["cam00"]["timing"]
    assert {"horizontal_seconds", "vertical_seconds"} <= set(timing)


def returns_an_array(item, config, ctx, out):
    np.save(out / "x.npy", np.zeros(3))
    return np.zeros(3)


def returns_reserved_timing(item, config, ctx, out):
    np.save(out / "x.npy", np.zeros(3))
    return {"seconds": 1.0}


@pytest.mark.parametrize("func, message", [
    (returns_an_array, r"returns None or a dict of timings"),
    (returns_reserved_timing, r"timings named \['seconds'\], which the runner measures itself"),
])
def test_stage_functions_return_timings_or_nothing(tmp_path, func, message):
    capture = toy.make_toy_capture(tmp_path / "cap", views=1, frames=1)
    with pytest.raises(StageFailed, match=message):
        run_pipeline(capture, tmp_path / "run", [Stage("bad", func, outputs=("x.npy",))], progress=False)
    assert not (tmp_path / "run" / "bad" / "f000000").exists()
