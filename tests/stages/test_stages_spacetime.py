"""`dynhair run --ribbons gt` end to end on a tiny synthetic capture (slow: minutes on a
loaded machine)."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from dynhair.cli import app
from dynhair.export.store import open_dynamic_strands
from dynhair.stages import default_stages
from dynhair.stages.spacetime import SpacetimeConfig, spacetime_stages

runner = CliRunner()


def test_stage_registry_follows_the_ribbons_choice():
    names = [s.name for s in default_stages(ribbons="gt")]
    assert "gt_ribbons" in names and "spacetime" in names
    st = {s.name: s for s in spacetime_stages("gt")}["spacetime"]
    assert "gt_ribbons" in st.inputs and st.granularity.value == "capture"
    # "real" grows §5 from the §3 ribbons stage; the default runs no §5
    real = {s.name: s for s in default_stages(ribbons="real")}
    assert "ribbons" in real and "ribbons" in real["spacetime"].inputs
    assert "spacetime" not in [s.name for s in default_stages()]
    with pytest.raises(ValueError, match="ribbons"):
        SpacetimeConfig(ribbons="mvs")


@pytest.mark.slow
def test_run_with_gt_ribbons_end_to_end(tmp_path):
    from dynhair.synth import make_capture

    cap = tmp_path / "cap"
    make_capture(cap, preset="tiny", frames=4, strands=60, seed=1)
    run = tmp_path / "run"
    result = runner.invoke(app, ["run", str(cap), "-o", str(run), "--ribbons", "gt",
                                 "--strands", "40", "--quiet"])
    assert result.exit_code == 0, result.output
    assert (run / "gt_ribbons" / "f000000" / "ribbons.npz").exists()
    final = open_dynamic_strands(run / "strands.zarr")
    base = open_dynamic_strands(run / "strands_per_frame.zarr")
    assert final.positions.shape[:2] == (4, 40) == base.positions.shape[:2]
    summary = json.loads((run / "spacetime" / "capture" / "summary.json").read_text())
    assert summary["em"]["iterations"] >= 2 and summary["frames"] == 4
    assert np.isfinite(np.asarray(final.positions)[np.asarray(final.valid) > 0]).all()
    again = runner.invoke(app, ["run", str(cap), "-o", str(run), "--ribbons", "gt",
                                "--strands", "40", "--quiet"])
    assert again.exit_code == 0 and "spacetime" in again.output
