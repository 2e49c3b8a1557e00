"""One end-to-end run on a tiny synthetic capture: synth → every stage → evaluate → export."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from dynhair.cli import app

runner = CliRunner()


@pytest.mark.slow  # the whole demo: synth, every stage, report, exports
def test_demo_end_to_end(tmp_path):
    folder = tmp_path / "demo"
    result = runner.invoke(app, ["demo", str(folder), "--preset", "tiny", "--strands", "300"])
    assert result.exit_code == 0, result.output
    run = folder / "run"
    for stage in ("chessboard", "head_tracking", "hair_masks", "scalp_roots", "paths"):
        assert (run / stage / "manifest.json").exists(), stage
    with np.load(run / "scalp_roots" / "capture" / "roots.npz") as z:
        assert z["roots"].shape == (30000, 3)
    scores = json.loads((folder / "report.json").read_text())["scores"]
    # the head is tracked from the chessboard in every frame (a ~20 px board: loose bounds)
    ht = scores["head_tracking"]
    assert ht["source"] == "chessboard" and ht["frames_ok"] == ht["frames"] == 4
    assert ht["rotation_deg"]["max"] < 2.0 and ht["translation_mm"]["max"] < 5.0
    report = (folder / "report.md").read_text()
    assert report.count("![") >= 4 and "Strand prediction along motion paths" in report
    assert "What this capture allows" in report
    assert (folder / "figures" / "prediction.png").exists()
    # the strands' coverage of the hair masks, computed by the evaluation stage
    cov = json.loads((run / "evaluation" / "capture" / "evaluation.json").read_text())["coverage"]
    assert cov["strands"] == 300 and set(cov["views"]) and 0 < cov["mean"]["coverage"] <= 1
    # ... and the strands' GT scores once, which the report shows without scoring again
    seq = json.loads((run / "evaluation" / "capture" / "evaluation.json").read_text())["strands"]
    assert 0 < seq["strands.zarr"]["f1"] <= 1 and seq["frames"]
    assert f"| final (EM) | {seq['strands.zarr']['f1']:.2f} |" in report
    # §3 → §5 end to end: strands from the images' ribbons, in the report and exported
    assert (run / "ribbons" / "manifest.json").exists() and (run / "strands.zarr").exists()
    assert "## Strands (§5)" in report and "## Directed hair ribbons (§3)" in report
    assert (folder / "strands.usdc").is_file()
    assert len(list((folder / "figures").glob("strands_*.mp4"))) == 3   # one video per view
    # the report travels: every picture relative to it and present; the html says the same
    import re

    pictures = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", report)
    assert pictures and all(not p.startswith("/") and (folder / p).is_file() for p in pictures)
    html = (folder / "report.html").read_text()
    assert all(f'src="{p}"' in html for p in pictures) and "Strand prediction" in html
    assert "{'" not in report and "[('" not in report  # no raw Python dicts or lists
    # the 3D viewer opens the report, and the demo's own page draws in a real browser
    assert (folder / "figures" / "viewer.html").is_file() and "figures/viewer.html" in html
    from dynhair.figures.browser import find_chromium, page_state

    if find_chromium():
        state = page_state(folder / "figures" / "viewer.html", "slide=2")
        assert state.ready and state.errors == [] and state.frame == 2, state
    assert "report.json" in result.output and "cached" in result.output  # the run's summary table

    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(folder / "ground_truth.usdc"))
    curves = UsdGeom.BasisCurves(stage.GetPrimAtPath("/hair/strands"))
    assert len(curves.GetCurveVertexCountsAttr().Get()) == 200
    assert len(curves.GetPointsAttr().GetTimeSamples()) == 4
    assert UsdGeom.GetStageUpAxis(stage) == "Z" and UsdGeom.GetStageMetersPerUnit(stage) == 1.0

    # a second run reuses every cached item
    again = runner.invoke(app, ["run", str(folder / "capture"), "-o", str(run), "--quiet"])
    assert again.exit_code == 0, again.output
