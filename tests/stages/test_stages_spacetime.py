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
    st = {s.name: s for s in spacetime_stages("gt")}
    assert "gt_ribbons" in st["spacetime_grow"].inputs and st["spacetime"].granularity.value == "capture"
    # §5 as frame tasks: grow (window 2), EM (window 3, one pass per iteration, pruned)
    assert (st["spacetime_grow"].granularity.value, st["spacetime_grow"].window) == ("frame", 2)
    em = st["spacetime_em"]
    assert (em.granularity.value, em.window, em.prune_passes) == ("frame", 3, True)
    assert em.passes == SpacetimeConfig().em.max_iterations
    assert "gt_ribbons" in em.inputs               # the M-step's ribbon data term reads them
    assert st["spacetime_lengths"].granularity.value == "sequence"
    # "real" grows §5 from the §3 ribbons stage; the registry's default runs no §5 (the
    # command's default is --ribbons real)
    real = {s.name: s for s in default_stages(ribbons="real")}
    assert "ribbons" in real and "ribbons" in real["spacetime_grow"].inputs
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
                                 "--strands", "40", "--baseline", "--quiet"])
    assert result.exit_code == 0, result.output
    assert (run / "gt_ribbons" / "f000000" / "ribbons.npz").exists()
    final = open_dynamic_strands(run / "strands.zarr")
    base = open_dynamic_strands(run / "strands_per_frame.zarr")
    assert final.positions.shape[:2] == (4, 40) == base.positions.shape[:2]
    summary = json.loads((run / "spacetime" / "capture" / "summary.json").read_text())
    assert summary["em"]["iterations"] >= 2 and summary["frames"] == 4
    assert np.isfinite(np.asarray(final.positions)[np.asarray(final.valid) > 0]).all()
    again = runner.invoke(app, ["run", str(cap), "-o", str(run), "--ribbons", "gt",
                                "--strands", "40", "--baseline", "--quiet"])
    assert again.exit_code == 0 and "spacetime" in again.output


@pytest.mark.slow
def test_run_over_frame_ranges_reuses_the_frames_they_share(tmp_path):
    from dynhair.synth import make_capture

    cap = tmp_path / "cap"
    make_capture(cap, preset="tiny", frames=5, strands=60, seed=1)
    run = tmp_path / "run"
    args = ["run", str(cap), "-o", str(run), "--ribbons", "gt", "--strands", "30", "--quiet"]
    result = runner.invoke(app, args + ["--frames", "0:3"])
    assert result.exit_code == 0, result.output
    first = open_dynamic_strands(run / "strands.zarr")
    assert first.positions.shape[:2] == (3, 30) and first.attrs["first_frame"] == 0
    assert not (run / "strands_per_frame.zarr").exists()            # only with --baseline
    marker = run / "gt_ribbons" / "f000002" / ".done.json"
    stamp = marker.stat().st_mtime_ns
    result = runner.invoke(app, args + ["--frames", "2:5"])
    assert result.exit_code == 0, result.output
    assert marker.stat().st_mtime_ns == stamp                        # frame 2 reused
    assert (run / "gt_ribbons" / "f000000" / ".done.json").exists()  # frames 0, 1 kept
    second = open_dynamic_strands(run / "strands.zarr")
    assert second.positions.shape[:2] == (3, 30) and second.attrs["first_frame"] == 2
    bad = runner.invoke(app, args + ["--frames", "3:9"])
    assert bad.exit_code == 2 and "--frames" in bad.output
