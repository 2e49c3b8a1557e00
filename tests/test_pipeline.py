"""Stage pipeline: cache keys, invalidation, stale tmp cleanup, failures, selection."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
import pipeline_toy_stages as toy  # noqa: E402
from dynhair.pipeline import (  # noqa: E402
    Item,
    PipelineError,
    Stage,
    StageFailed,
    canonical_config_json,
    enumerate_items,
    run_pipeline,
)
from dynhair.pipeline.cache import MARKER_NAME  # noqa: E402
from dynhair.pipeline.runner import _run_lock  # noqa: E402


@pytest.fixture
def capture(tmp_path):
    return toy.make_toy_capture(tmp_path / "cap", views=2, frames=4)


@pytest.fixture
def call_log(tmp_path, monkeypatch):
    log = tmp_path / "calls.log"
    monkeypatch.setenv("TOY_CALL_LOG", str(log))
    monkeypatch.delenv("TOY_FAIL_FRAMES", raising=False)
    monkeypatch.delenv("TOY_SLEEP", raising=False)

    def calls():  # the noise items computed since the last call
        names = log.read_text().split() if log.exists() else []
        log.unlink(missing_ok=True)
        return sorted(n for n in names if "/" not in n)

    return calls


def run(capture, run_dir, **kw):
    stage_kw = {k: kw.pop(k) for k in ("seed", "scale") if k in kw}
    return run_pipeline(capture, run_dir, toy.toy_stages(**stage_kw), progress=False, **kw)


ALL_NOISE = sorted(f"cam{v:02d}_f{t:06d}" for v in range(2) for t in range(4))


def test_items_and_layout(capture, tmp_path, call_log):
    summary = run(capture, tmp_path / "run")
    assert [s.name for s in summary.stages] == ["noise", "frame_mean", "total"]  # sorted by inputs
    assert summary["noise"].computed == 8 and summary["frame_mean"].computed == 4
    assert call_log() == ALL_NOISE
    run_dir = tmp_path / "run"
    assert (run_dir / "run.json").is_file()
    assert sorted(p.name for p in (run_dir / "frame_mean").iterdir()) == [
        "f000000", "f000001", "f000002", "f000003", "manifest.json"]
    # the reduction is what the upstream files say it is
    means = [np.load(run_dir / "frame_mean" / f"f{t:06d}" / "mean.npy") for t in range(4)]
    np.testing.assert_array_equal(np.load(run_dir / "total" / "capture" / "total.npy"),
                                  np.sum(means, axis=0).astype(np.float32))
    import json

    manifest = json.loads((run_dir / "noise" / "manifest.json").read_text())
    assert manifest["complete"] and manifest["n_items"] == 8
    assert manifest["items"]["cam01_f000003"]["files"] == {"x.npy": 4096 * 4 + 128}
    assert manifest["config"] == {"n": 4096, "seed": 0}


def test_rerun_skips_everything(capture, tmp_path, call_log):
    run(capture, tmp_path / "run")
    call_log()
    summary = run(capture, tmp_path / "run")
    assert call_log() == []
    assert [s.skipped for s in summary.stages] == [8, 4, 1]


def test_config_change_invalidates_downstream_only(capture, tmp_path, call_log):
    run(capture, tmp_path / "run")
    call_log()
    before = np.load(tmp_path / "run" / "total" / "capture" / "total.npy")
    s = run(capture, tmp_path / "run", scale=2.0)  # only the last stage's config changes
    assert call_log() == [] and (s["noise"].skipped, s["frame_mean"].skipped, s["total"].computed) == (8, 4, 1)
    np.testing.assert_array_equal(np.load(tmp_path / "run" / "total" / "capture" / "total.npy"), 2 * before)
    s = run(capture, tmp_path / "run", seed=5, scale=2.0)  # first stage changes: all downstream too
    assert call_log() == ALL_NOISE
    assert (s["frame_mean"].computed, s["total"].computed) == (4, 1)
    assert not np.array_equal(np.load(tmp_path / "run" / "total" / "capture" / "total.npy"), 2 * before)


def test_capture_change_invalidates(capture, tmp_path, call_log):
    run(capture, tmp_path / "run")
    call_log()
    (capture / "notes.txt").write_text("a new file in the capture")
    run(capture, tmp_path / "run")
    assert call_log() == ALL_NOISE


def test_stale_tmp_and_unmarked_items_are_cleaned(capture, tmp_path, call_log):
    run(capture, tmp_path / "run")
    call_log()
    noise_dir = tmp_path / "run" / "noise"
    (noise_dir / ".tmp-cam00_f000001-deadbeef").mkdir()
    (noise_dir / ".tmp-cam00_f000001-deadbeef" / "x.npy").write_bytes(b"partial")
    (noise_dir / "cam00_f000002" / MARKER_NAME).unlink()  # as if killed between rename and marker
    with open(noise_dir / "cam01_f000000" / "x.npy", "ab") as f:  # truncated/extended file: size mismatch
        f.write(b"x")
    (noise_dir / "cam09_f000000").mkdir()  # an item that is not part of the capture any more
    run(capture, tmp_path / "run")
    assert call_log() == ["cam00_f000002", "cam01_f000000"]
    assert not any(p.name.startswith(".tmp-") for p in noise_dir.iterdir())
    assert not (noise_dir / "cam09_f000000").exists()


def test_failing_item_reports_and_keeps_finished_work(capture, tmp_path, call_log, monkeypatch):
    monkeypatch.setenv("TOY_FAIL_FRAMES", "2")
    with pytest.raises(StageFailed) as err:
        run(capture, tmp_path / "run")
    msg = str(err.value)
    assert err.value.stage == "noise"
    assert [item for item, _ in err.value.failures] == ["cam00_f000002", "cam01_f000002"]
    assert "ValueError: toy failure at frame 2" in msg and "in noise" in msg
    noise_dir = tmp_path / "run" / "noise"
    assert "Traceback" in (noise_dir / "cam00_f000002.error.txt").read_text()
    assert (noise_dir / "cam00_f000001" / MARKER_NAME).is_file()
    assert not (tmp_path / "run" / "frame_mean").exists()  # downstream did not run
    assert not any(p.name.startswith(".tmp-") for p in noise_dir.iterdir())
    call_log()
    monkeypatch.delenv("TOY_FAIL_FRAMES")
    run(capture, tmp_path / "run")
    assert call_log() == ["cam00_f000002", "cam01_f000002"]  # only the failed ones
    assert not (noise_dir / "cam00_f000002.error.txt").exists()


def test_only_runs_needed_upstream_and_force(capture, tmp_path, call_log):
    s = run(capture, tmp_path / "run", only=["frame_mean"])
    assert [x.name for x in s.stages] == ["noise", "frame_mean"]
    assert not (tmp_path / "run" / "total").exists()
    call_log()
    s = run(capture, tmp_path / "run", only=["frame_mean"], force=True)
    assert call_log() == []  # upstream reused
    assert s["frame_mean"].computed == 4
    with pytest.raises(PipelineError, match="unknown stage"):
        run(capture, tmp_path / "run", only=["nope"])


def test_missing_declared_output_fails_item(capture, tmp_path):
    stage = Stage("noise", toy.noise, toy.NoiseConfig(), outputs=("y.npy",), granularity="view_frame")
    with pytest.raises(StageFailed, match="did not write the declared outputs"):
        run_pipeline(capture, tmp_path / "run", [stage], progress=False)


def test_locked_run_folder_is_refused(capture, tmp_path):
    (tmp_path / "run").mkdir()
    with _run_lock(tmp_path / "run"):
        with pytest.raises(PipelineError, match="in use"):
            run(capture, tmp_path / "run")


def test_stage_validation():
    with pytest.raises(ValueError, match="module-level"):
        Stage("a", lambda item, config, ctx, out: None)
    with pytest.raises(TypeError, match="frozen dataclass"):
        Stage("a", toy.noise, config={"seed": 1})
    with pytest.raises(ValueError, match="folder"):
        Stage("a/b", toy.noise)
    from dynhair.pipeline.stage import topological_order

    with pytest.raises(ValueError, match="cycle"):
        topological_order([Stage("a", toy.noise, inputs=("b",)), Stage("b", toy.noise, inputs=("a",))])
    with pytest.raises(ValueError, match="not among the stages"):
        topological_order([Stage("a", toy.noise, inputs=("missing",))])


def test_canonical_config_and_items():
    assert canonical_config_json(toy.NoiseConfig(seed=3)) == '{"n":4096,"seed":3}'
    assert canonical_config_json(None) == "null"
    assert [i.name for i in enumerate_items("view", ["a", "b"], 3)] == ["a", "b"]
    assert [i.name for i in enumerate_items("capture", ["a"], 3)] == ["capture"]
    assert Item(frame=7).name == "f000007"


def test_bad_capture_json(tmp_path):
    (tmp_path / "cap").mkdir()
    (tmp_path / "cap" / "capture.json").write_text('{"frames": 0, "views": []}')
    with pytest.raises(ValueError, match="frames") as err:
        run(tmp_path / "cap", tmp_path / "run")
    assert "views" in str(err.value)  # every problem at once
    with pytest.raises(ValueError, match="no capture.json"):
        run(tmp_path / "nothing", tmp_path / "run")
