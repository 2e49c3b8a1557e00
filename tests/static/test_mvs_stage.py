"""The hair_orientation / hair_depth / hair_points stages on a drawn 5-view capture."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
import line_scene  # noqa: E402

from dynhair.evaluate.geometry import precision_recall  # noqa: E402
from dynhair.pipeline import run_pipeline  # noqa: E402
from dynhair.pipeline.stage import Stage  # noqa: E402
from dynhair.stages.preprocess import HeadTrackingConfig, track_head_stage  # noqa: E402
from dynhair.stages.static import (  # noqa: E402
    HairOrientationConfig,
    load_depth_map,
    mvs_stages,
    save_depth_map,
)
from dynhair.static.mvs import MVSParams  # noqa: E402
from dynhair.static.points import read_oriented_points  # noqa: E402


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    return line_scene.write_scene_capture(tmp_path_factory.mktemp("lines"))


def _stages():
    return [Stage("hair_masks", line_scene.painted_mask_stage, None, outputs=("mask.png",),
                  granularity="view_frame"),
            Stage("chessboard", line_scene.painted_mask_stage, None, granularity="view_frame",
                  outputs=("mask.png",)),
            Stage("head_tracking", track_head_stage, HeadTrackingConfig(source="given"),
                  inputs=("chessboard",), outputs=("head_track.npz",), granularity="capture"),
            # the drawn scene's isolated curves: the field's own 1.5 px smoothing (test_mvs.py)
            *mvs_stages(HairOrientationConfig(smooth_sigma=1.5), MVSParams(min_confidence=0.1))]


def test_stages_write_points_and_resume(capture, tmp_path):
    root, cams, curves = capture
    run = tmp_path / "run"
    summary = run_pipeline(root, run, _stages(), progress=False)
    assert {"hair_orientation", "hair_depth", "hair_points"} <= {s.name for s in summary.stages}
    pts = read_oriented_points(run / "hair_points" / "f000000" / "points.npz")
    tg = np.gradient(curves, axis=1)
    tg /= np.linalg.norm(tg, axis=-1, keepdims=True)
    r = precision_recall(pts.points, pts.tangents, curves.reshape(-1, 3), tg.reshape(-1, 3))
    assert len(pts) > 500 and r.precision > 0.7      # lifted directions: see test_mvs.py
    stats = json.loads((run / "hair_depth" / "cam02_f000000" / "stats.json").read_text())
    assert stats["hypotheses"] > 0
    again = run_pipeline(root, run, _stages(), progress=False)
    assert all(s.computed == 0 for s in again.stages if s.name.startswith("hair_"))


def test_depth_map_file_round_trip(capture, tmp_path):
    root, cams, _ = capture
    run = tmp_path / "run"
    run_pipeline(root, run, _stages(), only=["hair_depth"], progress=False)
    dm = load_depth_map(run / "hair_depth" / "cam01_f000000" / "depth.npz")
    again = load_depth_map(save_depth_map(tmp_path / "d.npz", dm))
    assert dm.depth.shape == (cams[1].height, cams[1].width)
    assert np.array_equal(dm.valid, again.valid) and dm.valid.any()
    np.testing.assert_array_equal(dm.points[dm.valid], again.points[again.valid])


def test_registered_in_default_stages():
    from dynhair.stages import default_stages

    names = {s.name for s in default_stages()}
    assert {"hair_orientation", "hair_depth", "hair_points"} <= names
