"""The ``paths`` pipeline stage (dynhair.stages.motion) on tiny captures, and its readers."""

import numpy as np
import pytest

from dynhair.capture.testing import make_tiny_capture
from dynhair.motion.extract import MotionPathsConfig
from dynhair.pipeline import run_pipeline
from dynhair.stages.motion import (
    motion_stages,
    read_path_stats,
    read_paths,
    read_paths_seconds,
    read_view_paths,
)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    # every view is a random texture moving 1 px per frame to the right
    return make_tiny_capture(tmp_path_factory.mktemp("cap"), views=2, frames=8, size=(64, 48))


def test_stage_writes_paths_that_follow_the_motion(tiny, tmp_path):
    summary = run_pipeline(tiny, tmp_path / "run", motion_stages(MotionPathsConfig(direction="both")),
                           progress=False)
    assert [s.name for s in summary.stages] == ["paths"]
    for view in ("cam00", "cam01"):
        run = tmp_path / "run"
        stats = read_path_stats(run, view)
        paths = read_paths(run, view)
        assert paths.direction == "horizontal" and (paths.width, paths.height, paths.num_frames) == (64, 48, 8)
        assert stats["paths"] == paths.num_paths > 20 and stats["samples"] == paths.num_samples
        assert "seconds" not in stats and stats["mean_length"] == pytest.approx(paths.lengths().mean())
        assert read_paths_seconds(run)[view] >= 0  # timings are in the manifest
        # the texture moves +1 px per frame: consecutive samples of a path step by ~1
        same = paths.path[1:] == paths.path[:-1]
        step = np.diff(paths.x)[same]
        inside = (paths.x[1:][same] > 8) & (paths.x[1:][same] < 56)  # away from the roll's seam
        assert np.median(np.abs(step[inside] - 1.0)) < 0.3
        vertical = read_paths(run, view, "vertical")
        assert vertical.direction == "vertical" and vertical.num_samples >= 0
        both = read_view_paths(run, view)
        assert [p.direction for p in both] == ["horizontal", "vertical"]
        assert np.array_equal(both[0].x, paths.x) and np.array_equal(both[1].x, vertical.x)
    again = run_pipeline(tiny, tmp_path / "run", motion_stages(MotionPathsConfig(direction="both")),
                         progress=False)
    assert again.stages[0].skipped == 2  # cached


def test_paths_stage_is_registered():
    from dynhair.stages import default_stages

    stage = {s.name: s for s in default_stages()}["paths"]
    assert stage.granularity.value == "view" and "paths.npz" in stage.outputs


@pytest.mark.slow  # synthesis + stage; test_stage_writes_paths_... covers the stage
def test_stage_runs_on_a_tiny_synthetic_capture(tmp_path):
    from dynhair.synth import make_capture

    cap = make_capture(tmp_path / "synth", preset="tiny", seed=0, progress=False, workers=1, views=1)
    run_pipeline(cap, tmp_path / "run", motion_stages(), progress=False)
    paths = read_paths(tmp_path / "run", "cam00")
    assert paths.num_frames == 4 and paths.width == 320 and paths.height == 240
    assert paths.num_paths > 0


def test_readers_say_what_is_missing(tmp_path):
    with pytest.raises(FileNotFoundError, match="no motion paths for view 'cam07'"):
        read_paths(tmp_path, "cam07")
    assert read_path_stats(tmp_path, "cam07") == {}
