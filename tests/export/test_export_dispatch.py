import numpy as np
import pytest
from export_samples import random_dynamic, random_strands

from dynhair.export import (
    export_strands,
    frame_path,
    load_npz,
    open_dynamic_strands,
    read_cyhair,
    read_ply_strands,
    read_usc_data,
    read_usd_curves,
)


def test_frame_path_patterns():
    assert str(frame_path("a/f%04d.ply", 12)) == "a/f0012.ply"
    assert str(frame_path("a/f%d.ply", 12)) == "a/f12.ply"
    assert str(frame_path("a/{frame}.hair", 3)) == "a/3.hair"
    assert str(frame_path("a/{frame:05d}.hair", 3)) == "a/00003.hair"
    with pytest.raises(ValueError, match="placeholder"):
        frame_path("a/f.hair", 0)


def test_whole_sequence_formats(tmp_path):
    ds = random_dynamic(0, t=3, trimmed=True)
    assert export_strands(tmp_path / "s.zarr", ds) == [tmp_path / "s.zarr"]
    np.testing.assert_array_equal(open_dynamic_strands(tmp_path / "s.zarr").valid, ds.valid)
    export_strands(tmp_path / "s.npz", ds)
    np.testing.assert_array_equal(load_npz(tmp_path / "s.npz").positions, ds.positions)
    export_strands(tmp_path / "s.usdc", ds, widths=5e-5)
    frames, info = read_usd_curves(tmp_path / "s.usdc")
    assert len(frames) == 3 and info["num_curves"] == ds.num_strands
    export_strands(tmp_path / "one.usda", random_strands(0))
    assert len(read_usd_curves(tmp_path / "one.usda")[0]) == 1
    with pytest.raises(TypeError, match="DynamicStrands"):
        export_strands(tmp_path / "x.zarr", random_strands(0))


def test_per_frame_formats_keep_identity(tmp_path):
    ds = random_dynamic(1, t=3, n=6, trimmed=True)
    files = export_strands(tmp_path / "ply" / "f_%04d.ply", ds)
    assert [f.name for f in files] == ["f_0000.ply", "f_0001.ply", "f_0002.ply"]
    r = read_ply_strands(files[1])
    assert r.num_strands == 6 and r.counts.tolist() == np.maximum(ds.valid[1], 1).tolist()
    files = export_strands(tmp_path / "{frame:02d}.hair", ds)
    s, _ = read_cyhair(files[2])
    np.testing.assert_array_equal(s[0], ds.positions[2, 0, :max(ds.valid[2, 0], 1)])
    files = export_strands(tmp_path / "usc_%03d.data", ds)
    s, slots = read_usc_data(files[0], return_slots=True)
    assert slots.tolist() == np.flatnonzero(ds.valid[0] >= 2).tolist()
    seq = [random_strands(i) for i in range(2)]
    files = export_strands(tmp_path / "seq_%d.ply", seq, binary=False)
    np.testing.assert_allclose(read_ply_strands(files[1]).points, seq[1].points, rtol=1e-7)
    one = export_strands(tmp_path / "single.hair", seq[0])
    assert one == [tmp_path / "single.hair"]


def test_errors(tmp_path):
    ds = random_dynamic(2, t=2)
    with pytest.raises(ValueError, match=r"x.obj: unknown strand format '.obj'"):
        export_strands(tmp_path / "x.obj", ds)
    with pytest.raises(ValueError, match="unknown format 'fbx'"):
        export_strands(tmp_path / "x.hair", ds, format="fbx")
    with pytest.raises(ValueError, match="placeholder"):
        export_strands(tmp_path / "x.hair", ds)
    assert list(tmp_path.iterdir()) == []
    assert export_strands(tmp_path / "x.bin", ds, format="npz") == [tmp_path / "x.bin"]
    np.testing.assert_array_equal(load_npz(tmp_path / "x.bin").positions, ds.positions)
