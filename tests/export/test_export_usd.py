import numpy as np
import pytest
from export_samples import random_dynamic, random_strands
from pxr import Usd, UsdGeom

from dynhair.export.usd import read_usd_curves, write_usd_curves


def _curves(path):
    stage = Usd.Stage.Open(str(path))
    return stage, UsdGeom.BasisCurves(stage.GetPrimAtPath("/hair/strands"))


def test_dynamic_constant_topology(tmp_path):
    ds = random_dynamic(0, t=4, n=6, k=5, fps=120.0)
    path = tmp_path / "hair.usdc"
    write_usd_curves(path, ds, widths=7e-5)
    stage, c = _curves(path)
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert UsdGeom.GetStageUpAxis(stage) == "Z"
    assert stage.GetTimeCodesPerSecond() == 120 and stage.GetFramesPerSecond() == 120
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0, 3)
    assert stage.GetDefaultPrim().GetPath() == "/hair"
    assert c.GetTypeAttr().Get() == "linear" and not c.GetBasisAttr().HasAuthoredValue()
    assert c.GetWrapAttr().Get() == "nonperiodic"
    assert c.GetPointsAttr().GetNumTimeSamples() == 4
    assert c.GetExtentAttr().GetNumTimeSamples() == 4
    assert c.GetCurveVertexCountsAttr().GetNumTimeSamples() == 0  # set once
    assert list(c.GetCurveVertexCountsAttr().Get()) == [5] * 6
    assert c.GetWidthsInterpolation() == "constant"
    np.testing.assert_allclose(c.GetWidthsAttr().Get(), [7e-5])
    ext = np.array(c.GetExtentAttr().Get(2))
    p2 = ds.positions[2].reshape(-1, 3)
    np.testing.assert_allclose(ext, [p2.min(0) - 3.5e-5, p2.max(0) + 3.5e-5], rtol=1e-6)
    del stage

    frames, info = read_usd_curves(path)
    assert info["num_curves"] == 6 and info["time_codes"] == [0, 1, 2, 3]
    assert info["fps"] == 120 and info["up_axis"] == "Z" and info["meters_per_unit"] == 1
    for t, f in enumerate(frames):
        np.testing.assert_array_equal(f.points, ds.positions[t].reshape(-1, 3))
        assert f.counts.tolist() == [5] * 6


def test_trimmed_strands_time_sample_counts(tmp_path):
    ds = random_dynamic(1, t=3, n=8, k=6, trimmed=True)
    profile = np.linspace(1e-4, 2e-5, 6)
    write_usd_curves(tmp_path / "t.usdc", ds, widths=profile)
    stage, c = _curves(tmp_path / "t.usdc")
    assert c.GetCurveVertexCountsAttr().GetNumTimeSamples() == 3
    assert c.GetWidthsInterpolation() == "vertex"
    del stage
    frames, info = read_usd_curves(tmp_path / "t.usdc")
    for t, f in enumerate(frames):
        valid = ds.valid[t].astype(int)
        assert f.counts.tolist() == np.maximum(valid, 2).tolist()
        for i in range(ds.num_strands):
            if valid[i] >= 2:  # real points round-trip exactly
                np.testing.assert_array_equal(f[i], ds.positions[t, i, :valid[i]])
            else:  # degenerate curve at the last real point / the root
                np.testing.assert_array_equal(f[i], ds.positions[t, i, [0, 0]])
    # widths follow each written vertex: the profile at its index along the strand
    local = np.concatenate([np.minimum(np.arange(max(v, 2)), max(v - 1, 0))
                            for v in ds.valid[0].astype(int)])
    np.testing.assert_allclose(info["widths"], profile[local], rtol=1e-6)


def test_strandset_sequence_units_axis_start_and_flush(tmp_path):
    seq = [random_strands(s, n=5 + s) for s in range(4)]  # topology changes every frame
    path = tmp_path / "s.usd"
    write_usd_curves(path, (s for s in seq), fps=30, up_axis="Y", meters_per_unit=0.01,
                     start_frame=10, flush_bytes=1)  # save after every frame
    stage, c = _curves(path)
    assert UsdGeom.GetStageUpAxis(stage) == "Y" and UsdGeom.GetStageMetersPerUnit(stage) == 0.01
    assert c.GetCurveVertexCountsAttr().GetNumTimeSamples() == 4
    np.testing.assert_allclose(np.array(c.GetPointsAttr().Get(11)), seq[1].points * 100,
                               rtol=1e-6)
    np.testing.assert_allclose(c.GetWidthsAttr().Get(), [7e-3], rtol=1e-6)
    del stage
    frames, info = read_usd_curves(path)
    assert info["time_codes"] == [10, 11, 12, 13] and info["fps"] == 30
    assert (info["start_time_code"], info["end_time_code"]) == (10, 13)
    for f, s in zip(frames, seq):
        np.testing.assert_array_equal(f.offsets, s.offsets)
        np.testing.assert_allclose(f.points, s.points, rtol=1e-6, atol=1e-9)
    assert not list(tmp_path.glob(".*partial*"))


def test_cubic_and_text_format(tmp_path):
    ds = random_dynamic(2, t=2, k=5)
    write_usd_curves(tmp_path / "c.usda", ds, curve_type="cubic", basis="bspline")
    text = (tmp_path / "c.usda").read_text()
    assert 'type = "cubic"' in text and 'basis = "bspline"' in text
    frames, info = read_usd_curves(tmp_path / "c.usda")
    assert info["curve_type"] == "cubic" and info["basis"] == "bspline" and len(frames) == 2
    with pytest.raises(ValueError, match="need >= 4"):
        write_usd_curves(tmp_path / "x.usdc", [random_strands(0)], curve_type="cubic")


def test_errors(tmp_path):
    with pytest.raises(ValueError, match="up_axis"):
        write_usd_curves(tmp_path / "a.usdc", [random_strands(0)], up_axis="X")
    with pytest.raises(ValueError, match="a.usdc: no frames"):
        write_usd_curves(tmp_path / "a.usdc", [])

    def crashing():
        yield random_strands(0)
        raise RuntimeError("simulated crash")

    with pytest.raises(RuntimeError):
        write_usd_curves(tmp_path / "b.usdc", crashing())
    assert list(tmp_path.iterdir()) == []  # no truncated file left, no temp file
    (tmp_path / "bad.usdc").write_bytes(b"PXR-USDC" + b"\0" * 40)
    with pytest.raises(ValueError, match="bad.usdc: not a readable USD"):
        read_usd_curves(tmp_path / "bad.usdc")
    stage = Usd.Stage.CreateNew(str(tmp_path / "empty.usda"))
    UsdGeom.Xform.Define(stage, "/x")
    stage.Save()
    with pytest.raises(ValueError, match="empty.usda: no BasisCurves"):
        read_usd_curves(tmp_path / "empty.usda")
