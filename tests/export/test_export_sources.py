"""What ``dynhair export`` reads and writes (issue 19, item 2): every strand source the project
writes, outputs checked before writing, a short summary."""

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dynhair.cli import app
from dynhair.export import read_cyhair, read_ply_strands, read_usd_curves, save_npz
from dynhair.export.sources import ExportPathError, open_strands, resolve_output
from dynhair.export.store import open_dynamic_strands, write_dynamic_strands
from dynhair.strands import DynamicStrands

runner = CliRunner()


@pytest.fixture
def gt_capture(tmp_path):
    """A synthetic capture's ground truth as `dynhair synth` lays it out (no frames needed)."""
    root = tmp_path / "capture"
    (root / "gt").mkdir(parents=True)
    rng = np.random.default_rng(0)
    strands = rng.standard_normal((4, 6, 5, 3)).astype(np.float32)
    np.savez_compressed(root / "gt" / "strands.npz", strands=strands)
    (root / "capture.json").write_text(json.dumps({"format": "dynhair-capture/1", "fps": 60,
                                                   "ground_truth": "gt/strands.npz"}))
    return root, strands


def test_ground_truth_npz(gt_capture):
    root, strands = gt_capture
    ds, kind = open_strands(root / "gt" / "strands.npz")
    assert kind == "ground-truth strands" and ds.fps == 60.0
    np.testing.assert_array_equal(ds.positions, strands)
    np.testing.assert_array_equal(ds.roots, strands[0, :, 0])  # no rest_strands.npz: first points
    rest_roots = np.ones((6, 3), np.float32)
    np.savez(root / "gt" / "rest_strands.npz", roots=rest_roots)
    np.testing.assert_array_equal(open_strands(root / "gt" / "strands.npz")[0].roots, rest_roots)
    assert open_strands(root)[0].positions.shape == (4, 6, 5, 3)  # the capture folder itself
    (root / "capture.json").unlink()
    with pytest.raises(ExportPathError, match="pass --fps"):
        open_strands(root / "gt" / "strands.npz")
    assert open_strands(root / "gt" / "strands.npz", fps=24)[0].fps == 24.0


def test_stores_and_arrays(tmp_path):
    import zarr

    pos = np.random.default_rng(1).standard_normal((3, 4, 5, 3)).astype(np.float32)
    ds = DynamicStrands(pos, np.zeros((4, 3)), fps=30)
    write_dynamic_strands(tmp_path / "run.zarr", ds)
    got, kind = open_strands(tmp_path / "run.zarr")
    assert kind == "dynamic strands" and got.fps == 30
    save_npz(tmp_path / "seq.npz", ds)
    assert open_strands(tmp_path / "seq.npz")[1] == "dynamic strands"
    zarr.save_array(str(tmp_path / "plain.zarr"), pos)
    got, kind = open_strands(tmp_path / "plain.zarr", fps=10)
    assert kind == "zarr strands" and np.array_equal(np.asarray(got.positions[2]), pos[2])
    np.save(tmp_path / "a.npy", pos)
    assert open_strands(tmp_path / "a.npy", fps=10)[0].num_frames == 3


def test_bad_sources(tmp_path):
    (tmp_path / "t.npz").write_text("hello")
    with pytest.raises(ExportPathError, match="not an npz file"):
        open_strands(tmp_path / "t.npz")
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    with pytest.raises(ExportPathError, match=r"without strands \(it has \['a'\]\)"):
        open_strands(tmp_path / "other.npz")
    np.savez(tmp_path / "flat.npz", strands=np.zeros((3, 4, 3)))
    with pytest.raises(ExportPathError, match=r"must be \(T, N, K, 3\)"):
        open_strands(tmp_path / "flat.npz", fps=1)
    (tmp_path / "x.obj").write_text("v 0 0 0")
    with pytest.raises(ExportPathError, match="cannot read strands"):
        open_strands(tmp_path / "x.obj")
    with pytest.raises(FileNotFoundError):
        open_strands(tmp_path / "missing.zarr")


def test_resolve_output(tmp_path):
    assert resolve_output(tmp_path / "a.usdc", None, 5) == (tmp_path / "a.usdc", "usd")
    assert resolve_output(tmp_path / "a.zarr", None, 5) == (tmp_path / "a.zarr", "zarr")
    assert resolve_output(tmp_path / "f" / "%04d.hair", None, 5)[0] == tmp_path / "f" / "%04d.hair"
    assert (tmp_path / "f").is_dir()  # the leaf folder of a per-frame output is made
    assert resolve_output(tmp_path / "plys", "ply", 5)[0] == tmp_path / "plys" / "%04d.ply"
    with pytest.raises(ExportPathError, match=r"one frame per file and there are 5 frame\(s\)"):
        resolve_output(tmp_path / "one.hair", None, 5)
    with pytest.raises(ExportPathError, match="mkdir -p"):
        resolve_output(tmp_path / "x" / "y" / "a.usdc", None, 5)
    with pytest.raises(ExportPathError, match="mkdir -p"):
        resolve_output(tmp_path / "x" / "y" / "%04d.ply", None, 5)
    assert not (tmp_path / "x").exists()  # nothing created on the way
    with pytest.raises(ExportPathError, match="cannot tell the export format"):
        resolve_output(tmp_path / "a.xyz", None, 5)
    with pytest.raises(ExportPathError, match="--format 'obj'"):
        resolve_output(tmp_path / "a.usdc", "obj", 5)


def test_cli_exports_ground_truth_everywhere(gt_capture, tmp_path):
    root, strands = gt_capture
    gt = str(root / "gt" / "strands.npz")
    r = runner.invoke(app, ["export", gt, str(tmp_path / "out.usdc")])
    assert r.exit_code == 0, r.output
    assert r.output.startswith("wrote USD BasisCurves: 4 frames × 6 strands × 5 points")
    assert "[" not in r.output  # a summary, not a Python list
    frames, info = read_usd_curves(tmp_path / "out.usdc")
    assert info["fps"] == 60 and np.allclose(info["widths"], 70e-6)
    np.testing.assert_allclose(frames[3].points, strands[3].reshape(-1, 3), atol=1e-6)
    r = runner.invoke(app, ["export", gt, str(tmp_path / "out.zarr")])
    assert r.exit_code == 0, r.output
    np.testing.assert_array_equal(np.asarray(open_dynamic_strands(tmp_path / "out.zarr").positions),
                                  strands)
    r = runner.invoke(app, ["export", gt, str(tmp_path / "out.zarr")])
    assert r.exit_code == 2 and "--overwrite" in r.output
    assert runner.invoke(app, ["export", gt, str(tmp_path / "out.zarr"), "--overwrite"]).exit_code == 0
    r = runner.invoke(app, ["export", gt, str(tmp_path / "out_dir" / "%04d.hair")])
    assert r.exit_code == 0, r.output and "4 files" in r.output
    s, extras = read_cyhair(tmp_path / "out_dir" / "0002.hair")
    np.testing.assert_allclose(s.points, strands[2].reshape(-1, 3))
    assert extras["default_thickness"] == np.float32(70e-6)  # metres, not the format's 1.0
    r = runner.invoke(app, ["export", gt, str(tmp_path / "plys"), "--format", "ply"])
    assert r.exit_code == 0, r.output
    assert read_ply_strands(tmp_path / "plys" / "0003.ply").num_strands == 6
    r = runner.invoke(app, ["export", gt, str(tmp_path / "thin"), "-f", "hair", "--width-um", "50"])
    assert read_cyhair(tmp_path / "thin" / "0000.hair")[1]["default_thickness"] == np.float32(5e-5)


def test_cli_export_errors(gt_capture, tmp_path):
    root, _ = gt_capture
    gt = str(root / "gt" / "strands.npz")
    (tmp_path / "t.npz").write_text("hello")
    for args, says in ([str(tmp_path / "t.npz"), str(tmp_path / "a.usdc")], "not an npz file"), \
                      ([gt, str(tmp_path / "no" / "such" / "a.usdc")], "mkdir -p"), \
                      ([gt, str(tmp_path / "a.obj")], "cannot tell the export format"), \
                      ([gt, gt], "the output is the input"):
        r = runner.invoke(app, ["export", *args])
        assert r.exit_code == 2 and says in r.output, r.output
        assert "Traceback" not in r.output
    assert not Path(tmp_path / "no").exists()
