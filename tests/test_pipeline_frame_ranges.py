"""Runs over part of a capture's frames (`dynhair run --frames A:B`): frame items keyed by their
capture frame are shared between overlapping ranges, capture items are keyed by the range."""

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
import pipeline_toy_stages as toy  # noqa: E402
from dynhair.pipeline import PipelineError, run_pipeline  # noqa: E402


@pytest.fixture
def capture(tmp_path):
    return toy.make_toy_capture(tmp_path / "cap", views=2, frames=8)


@pytest.fixture
def call_log(tmp_path, monkeypatch):
    log = tmp_path / "calls.log"
    monkeypatch.setenv("TOY_CALL_LOG", str(log))

    def calls():
        names = log.read_text().split() if log.exists() else []
        log.unlink(missing_ok=True)
        return names

    return calls


def test_an_overlapping_range_reuses_the_frames_it_shares(capture, tmp_path, call_log):
    run = tmp_path / "run"
    s = run_pipeline(capture, run, toy.toy_stages(), frames=range(2, 5), progress=False)
    assert s["noise"].computed == 6 and s["frame_mean"].computed == 3
    first = call_log()
    assert sorted(n for n in first if "/" not in n) == sorted(
        f"cam0{v}_f00000{t}" for v in (0, 1) for t in (2, 3, 4))
    total_a = np.load(run / "total" / "capture" / "total.npy")
    # frames 3..6: frames 3 and 4 are reused, 5 and 6 computed; 2 stays on disk
    s = run_pipeline(capture, run, toy.toy_stages(), frames=range(3, 7), progress=False)
    assert (s["noise"].computed, s["noise"].skipped) == (4, 4)
    assert (s["frame_mean"].computed, s["frame_mean"].skipped) == (2, 2)
    assert s["total"].computed == 1                       # the capture item is the range's
    assert sorted(n for n in call_log() if "/" not in n) == sorted(
        f"cam0{v}_f00000{t}" for v in (0, 1) for t in (5, 6))
    assert (run / "noise" / "cam00_f000002" / "x.npy").is_file()
    assert not np.array_equal(np.load(run / "total" / "capture" / "total.npy"), total_a)
    # the whole capture: the 5 frames already there (2..6) are reused
    s = run_pipeline(capture, run, toy.toy_stages(), progress=False)
    assert (s["frame_mean"].computed, s["frame_mean"].skipped) == (3, 5)
    # and the frame items of a range are those of a whole run, byte for byte
    whole = tmp_path / "whole"
    run_pipeline(capture, whole, toy.toy_stages(), progress=False)
    for t in range(8):
        a = (run / "frame_mean" / f"f{t:06d}" / "mean.npy").read_bytes()
        assert a == (whole / "frame_mean" / f"f{t:06d}" / "mean.npy").read_bytes()
    assert np.array_equal(np.load(run / "total" / "capture" / "total.npy"),
                          np.load(whole / "total" / "capture" / "total.npy"))


def test_capture_items_read_only_their_range(capture, tmp_path):
    run = tmp_path / "run"
    run_pipeline(capture, run, toy.toy_stages(), frames=range(1, 4), progress=False)
    import json

    assert json.loads((run / "total" / "capture" / "stats.json").read_text())["frames"] == 3


def test_whole_capture_stages_ignore_the_range(capture, tmp_path):
    stages = [replace(s, whole_capture=True) if s.name == "noise" else s
              for s in toy.toy_stages()]
    s = run_pipeline(capture, tmp_path / "run", stages, frames=range(0, 2), progress=False)
    assert s["noise"].computed == 16 and s["frame_mean"].computed == 2
    bad = [replace(s, whole_capture=True) if s.name == "total" else s for s in toy.toy_stages()]
    with pytest.raises(PipelineError, match="whole capture but reads"):
        run_pipeline(capture, tmp_path / "run2", bad, frames=range(0, 2), progress=False)


def test_a_range_past_the_capture_is_refused(capture, tmp_path):
    with pytest.raises(PipelineError, match="run past the capture's 8 frames"):
        run_pipeline(capture, tmp_path / "run", toy.toy_stages(), frames=range(4, 9),
                     progress=False)
