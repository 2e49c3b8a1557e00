"""The 3D strand viewer page (dynhair.figures.viewer): subsampling, the inlined three.js at its
pinned version, and ``dynhair view`` on strand files. The page in a real browser:
tests/figures/test_viewer_browser.py."""

import hashlib
import json
import re
from importlib import resources

import numpy as np
import pytest

from dynhair.figures.viewer import (
    MAX_PAGE_BYTES,
    THREE_VERSION,
    ViewerScene,
    camera_frusta,
    polyline_frames,
    three_module_source,
    viewer_html,
)
from dynhair.strands import StrandSet

THREE = resources.files("dynhair") / "data" / "three"


def test_vendored_three_is_the_pinned_version_and_unchanged():
    src = (THREE / "three.module.min.js").read_text(encoding="utf-8")
    revision = re.search(r'const [A-Za-z_$]+="(\d+)"', src).group(1)  # REVISION, first constant
    assert revision == THREE_VERSION.split(".")[1]
    assert (THREE / "VERSION").read_text().strip() == THREE_VERSION
    sums = dict(reversed(line.split()) for line in (THREE / "SHA256SUMS").read_text().splitlines())
    for name in ("three.module.min.js", "OrbitControls.js", "LICENSE"):
        assert hashlib.sha256((THREE / name).read_bytes()).hexdigest() == sums[name], name
    assert "MIT" in (THREE / "LICENSE").read_text() or "Permission is hereby granted" in (
        THREE / "LICENSE").read_text()


def test_three_module_source_defines_three_and_orbit_controls():
    js = three_module_source()
    assert js.startswith("const THREE = (() => {")
    assert "export{" not in js and "export {" not in js and "from 'three'" not in js
    assert "WebGLRenderer:" in js and "REVISION:" in js
    assert "const OrbitControls = (() => {" in js


def _frames(T=3, N=50, K=10, seed=0):
    rng = np.random.default_rng(seed)
    base = rng.normal(size=(N, K, 3)).astype(np.float32)
    return [StrandSet.from_dense(base + t) for t in range(T)]


def test_polyline_frames_keeps_everything_within_budget():
    pf = polyline_frames(_frames(), max_bytes=10**7)
    assert pf.curves_per_frame.tolist() == [50, 50, 50] and pf.point_step == 1
    assert pf.positions.shape == (1500, 3) and (pf.counts == 10).all()
    np.testing.assert_array_equal(pf.ids, np.tile(np.arange(50), 3))


def test_polyline_frames_subsamples_the_same_strands_in_every_frame():
    frames = _frames(T=4, N=1000, K=20)
    budget = 60_000
    pf = polyline_frames(frames, max_bytes=budget, min_curves=100)
    assert pf.nbytes <= budget * 1.05
    ids = pf.ids.reshape(4, -1)
    assert (ids == ids[0]).all() and len(ids[0]) >= 100 and pf.total_curves == 1000
    # the kept points are the source's points of the same strand
    per = pf.curves_per_frame[0]
    first = pf.positions[: pf.counts[0]]
    src = frames[0].points[frames[0].offsets[ids[0, 0]]:frames[0].offsets[ids[0, 0] + 1]]
    assert pf.point_step > 1 and per == len(ids[0])
    np.testing.assert_array_equal(first[:-1], src[::pf.point_step][: len(first) - 1])
    np.testing.assert_array_equal(first[-1], src[-1])   # the tip is kept


def test_polyline_frames_cuts_curves_at_nan_and_drops_empty_ones():
    pts = np.zeros((3, 5, 3), np.float32)
    pts[..., 2] = np.arange(5)
    pts[1, 3:] = np.nan
    pts[2, 1:] = np.nan       # one point left: no segment, dropped
    pf = polyline_frames([StrandSet.from_dense(pts)], max_bytes=10**6)
    assert pf.counts.tolist() == [5, 3, 0]
    assert np.isfinite(pf.positions).all() and len(pf.positions) == 8


def test_camera_frusta_start_at_the_centre():
    class Cam:
        K = np.array([[100, 0, 50], [0, 100, 40], [0, 0, 1.0]])
        R = np.eye(3)
        t = np.array([0, 0, 2.0])
        width, height = 100, 80

    (seg,) = camera_frusta([Cam], depth=0.5)
    assert seg.shape == (8, 2, 3)
    np.testing.assert_allclose(seg[:4, 0], [[0, 0, -2]] * 4)
    np.testing.assert_allclose(seg[:4, 1, 2], -1.5)     # 0.5 m in front of the camera


def test_page_is_self_contained_and_holds_the_scene():
    pf = polyline_frames(_frames(), max_bytes=10**7)
    page = viewer_html(ViewerScene(strands=pf, fps=24.0, title="x</script>"))
    assert len(page.encode()) < MAX_PAGE_BYTES
    assert "http://" not in page.split("/*")[0] and "<script src" not in page
    data = re.search(r'<script type="application/json" id="scene-data">(.*?)</script>', page,
                     re.S).group(1)
    scene = json.loads(data)
    assert scene["frames"] == 3 and scene["fps"] == 24.0 and scene["strands"]["total"] == 50
    assert "all of them" in scene["notes"][-1]


def test_view_cli_on_usd_and_hair(tmp_path):
    from typer.testing import CliRunner

    from dynhair.cli import app
    from dynhair.export import export_strands
    from dynhair.strands import DynamicStrands

    pos = np.stack([f.points.reshape(50, 10, 3) for f in _frames()])
    ds = DynamicStrands(pos, pos[0, :, 0], fps=24.0)
    export_strands(tmp_path / "s.usdc", ds)
    (tmp_path / "hair").mkdir()
    export_strands(tmp_path / "hair" / "%04d.hair", ds)
    runner = CliRunner()
    for src in ("s.usdc", "hair"):
        out = tmp_path / f"{src}.html"
        r = runner.invoke(app, ["view", str(tmp_path / src), "-o", str(out)])
        assert r.exit_code == 0, r.output
        assert out.as_uri() in r.output and "50 of 50 strands × 3 frames" in r.output
        scene = json.loads(re.search(r'id="scene-data">(.*?)</script>', out.read_text(), re.S)[1])
        assert scene["strands"]["perFrame"] == [50, 50, 50]
    r = runner.invoke(app, ["view", str(tmp_path / "nothing.usdc")])
    assert r.exit_code == 2 and "no such file" in r.output
    r = runner.invoke(app, ["view", str(tmp_path / "s.usdc"), "-o", str(tmp_path / "v.png")])
    assert r.exit_code == 2 and "ending in .html" in r.output


@pytest.mark.parametrize("bad", [b"", b"not usd at all", b"PXR-USDC" + b"\0" * 40])
def test_view_cli_bad_file_is_one_clear_error(tmp_path, bad):
    from typer.testing import CliRunner

    from dynhair.cli import app

    path = tmp_path / "bad.usdc"
    path.write_bytes(bad)
    r = CliRunner().invoke(app, ["view", str(path)])
    assert r.exit_code == 2 and "Traceback" not in r.output and str(path) in r.output
