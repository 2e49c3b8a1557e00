"""The ``ribbons`` stage on a tiny synthetic capture, with stand-in points."""

import json

import numpy as np
import pytest

from dynhair.pipeline import run_pipeline
from dynhair.stages.preprocess import preprocess_stages
from dynhair.stages.ribbons import load_frame_ribbons, ribbons_stages
from ribbons_standin_stage import standin_stages


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    from dynhair.synth import make_capture

    return make_capture(tmp_path_factory.mktemp("synth") / "cap", preset="tiny", seed=0, progress=False,
                        workers=1, frames=2, strands=400)


def test_stage_writes_directed_ribbons_for_every_frame(tiny, tmp_path):
    pre = [s for s in preprocess_stages() if s.name in ("chessboard", "head_tracking", "scalp_roots")]
    stages = pre + standin_stages() + ribbons_stages()
    run_pipeline(tiny, tmp_path / "run", stages, progress=False)
    from dynhair.stages.ribbons import evaluate_run_ribbons

    rows = evaluate_run_ribbons(tiny, tmp_path / "run")
    assert [r["frame"] for r in rows] == [0, 1]
    for r in rows:
        rib = load_frame_ribbons(tmp_path / "run", r["frame"])
        stats = json.loads((tmp_path / "run" / "ribbons" / f"f{r['frame']:06d}" / "stats.json").read_text())
        assert rib.num_curves == stats["curves"] > 0 and stats["head_pose"]
        assert r["ribbons"]["p@3mm"] > 0.8 and r["ribbons"]["direction_right"] > 0.8
        assert 0 <= r["points"]["located_r@3mm"] <= 1
        assert np.all(np.diff(rib.offsets) >= 2)
    again = run_pipeline(tiny, tmp_path / "run", stages, progress=False)
    assert {s.name: s.skipped for s in again.stages}["ribbons"] == 2      # cached
    from dynhair.stages.ribbons import ribbons_report_section

    section = ribbons_report_section(tiny, tmp_path / "run", tmp_path / "report")
    png = next((tmp_path / "report").glob("ribbons_*.png"))
    assert png.name in section and "| points (" in section
    from PIL import Image

    img = np.asarray(Image.open(png))
    red = (img[..., 0] == 255) & (img[..., 2] == 0)
    assert red.sum() > 20
    from typer.testing import CliRunner

    from dynhair.cli import app

    res = CliRunner().invoke(app, ["evaluate", str(tiny), str(tmp_path / "run"), "--ribbons"])
    assert res.exit_code == 0, res.output
    assert "| ribbons (" in res.output and "direction right" in res.output


def test_ribbons_stage_is_registered_with_the_points():
    from dynhair.stages import default_stages

    names = {s.name for s in default_stages()}
    assert ("ribbons" in names) == ("hair_points" in names)
    stage = ribbons_stages()[0]
    assert stage.granularity.value == "frame" and "ribbons.npz" in stage.outputs
    assert set(stage.upstream) == {"hair_points", "head_tracking", "scalp_roots"}
