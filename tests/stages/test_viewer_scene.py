"""The viewer of a run folder (dynhair.stages.viewer): strands, the head on its pose, the
cameras, each frame's ribbons and the GT strands, from a hand-made run folder."""

import json

import numpy as np
import pytest

from dynhair.capture import load_capture
from dynhair.capture.testing import make_tiny_capture
from dynhair.export.store import write_dynamic_strands
from dynhair.stages.viewer import run_capture, viewer_report_section, viewer_scene
from dynhair.static.ribbons import Ribbons, write_ribbons
from dynhair.strands import DynamicStrands


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("viewer")
    cap = load_capture(make_tiny_capture(root / "cap", views=2, frames=3))
    run = root / "run"
    run.mkdir()
    (run / "run.json").write_text(json.dumps({"capture": str(cap.root), "stages": []}))
    gt = cap.load_ground_truth()
    write_dynamic_strands(run / "strands.zarr", DynamicStrands(gt, gt[0, :, 0], fps=cap.fps))
    (run / "ribbons" / "f000001").mkdir(parents=True)
    write_ribbons(run / "ribbons" / "f000001" / "ribbons.npz",
                  Ribbons(np.zeros((4, 3)), [0, 2, 4], [0, 1], np.ones(4)))
    return run, cap


def test_run_scene_has_every_layer(run):
    run, cap = run
    assert run_capture(run) == cap.root
    scene = viewer_scene(run)
    T, N = cap.num_frames, cap.load_ground_truth().shape[1]
    assert scene.strands.curves_per_frame.tolist() == [N] * T and scene.fps == cap.fps
    assert scene.gt.curves_per_frame.tolist() == [N] * T
    assert scene.ribbons.curves_per_frame.tolist() == [0, 2, 0]
    assert scene.head_R.shape == (T, 3, 3) and len(scene.head_faces) == len(cap.head.faces)
    np.testing.assert_allclose(scene.head_R[1], cap.head_pose(1)[0], atol=1e-6)
    assert [n for n, _ in scene.cameras] == cap.view_names
    # without the capture (another folder, no run.json capture): strands alone
    alone = viewer_scene(run / "strands.zarr")
    assert alone.gt is None and alone.head_vertices is None and alone.cameras == []


def test_run_without_strands_says_what_to_run(run, tmp_path):
    (tmp_path / "run.json").write_text("{}")
    with pytest.raises(FileNotFoundError, match="--ribbons real"):
        viewer_scene(tmp_path)


def test_report_section_without_chromium(run, tmp_path):
    run, cap = run
    text = viewer_report_section(cap, run, tmp_path, screenshot=False)
    assert '<iframe src="figures/viewer.html"' in text and "No screenshot" in text
    assert (tmp_path / "figures" / "viewer.html").stat().st_size < 20_000_000
