import numpy as np
import pytest
import zarr
from export_samples import random_dynamic

from dynhair.export.store import (
    DynamicStrandsWriter,
    IncompleteStoreError,
    load_npz,
    open_dynamic_strands,
    save_npz,
    write_dynamic_strands,
)
from dynhair.strands import DynamicStrands


def _writer(path, ds, **kw):
    return DynamicStrandsWriter(path, ds.num_frames, ds.num_strands, ds.points_per_strand,
                                ds.roots, ds.fps, **kw)


def test_round_trip_is_lazy_and_exact(tmp_path):
    ds = random_dynamic(0, trimmed=True, fps=60.0)
    path = tmp_path / "seq.zarr"
    write_dynamic_strands(path, ds, attrs={"capture": "synthetic"}, strands_per_chunk=3)
    r = open_dynamic_strands(path)
    assert isinstance(r.positions, zarr.Array)
    assert r.positions.chunks == (1, 3, ds.points_per_strand, 3)
    np.testing.assert_array_equal(r.positions[2], ds.positions[2])
    np.testing.assert_array_equal(np.asarray(r.positions[1:4]), ds.positions[1:4])
    np.testing.assert_array_equal(r.valid, ds.valid)
    np.testing.assert_array_equal(r.roots, ds.roots)
    assert r.fps == 60.0 and r.attrs == {"capture": "synthetic"}
    f = r.frame(3)
    assert f.counts.tolist() == ds.valid[3].tolist()


def test_default_chunk_is_one_frame_and_large_frames_split(tmp_path):
    ds = random_dynamic(1)
    w = _writer(tmp_path / "a.zarr", ds)
    assert w._positions.chunks == (1, ds.num_strands, ds.points_per_strand, 3)
    # 50k strands x 100 points = 60 MB per frame > 32 MiB: split along strands.
    big = DynamicStrandsWriter(tmp_path / "b.zarr", 2, 50_000, 100, np.zeros((50_000, 3)), 120,
                               partial=True)
    spc = big._positions.chunks[1]
    assert spc < 50_000 and spc * 100 * 12 <= 32 << 20


def test_exception_inside_writer_leaves_store_incomplete_then_resume(tmp_path):
    ds = random_dynamic(2, t=6)
    path = tmp_path / "seq.zarr"
    with pytest.raises(RuntimeError, match="simulated crash"):
        with _writer(path, ds) as w:
            for t in (0, 1, 4):
                w.write_frame(t, ds.positions[t])
            raise RuntimeError("simulated crash")
    with pytest.raises(IncompleteStoreError) as err:
        open_dynamic_strands(path)
    assert err.value.missing.tolist() == [2, 3, 5]
    assert "seq.zarr" in str(err.value) and "2-3, 5" in str(err.value)

    partial = open_dynamic_strands(path, allow_incomplete=True)
    assert np.isnan(partial.positions[2]).all() and (partial.valid[2] == 0).all()
    np.testing.assert_array_equal(partial.positions[4], ds.positions[4])

    with _writer(path, ds, resume=True) as w:
        assert w.missing_frames.tolist() == [2, 3, 5]
        for t in w.missing_frames:
            w.write_frame(t, ds.positions[t])
    r = open_dynamic_strands(path)
    np.testing.assert_array_equal(np.asarray(r.positions[...]), ds.positions)


def test_writer_never_closed_is_incomplete(tmp_path):
    ds = random_dynamic(3, t=2)
    w = _writer(tmp_path / "s.zarr", ds)
    for t in range(2):
        w.write_frame(t, ds.positions[t])
    # no close(): the process "died" after the last frame
    with pytest.raises(IncompleteStoreError, match="never closed"):
        open_dynamic_strands(tmp_path / "s.zarr")
    with _writer(tmp_path / "s.zarr", ds, resume=True) as w2:
        assert w2.missing_frames.size == 0
    assert open_dynamic_strands(tmp_path / "s.zarr").num_frames == 2


def test_clean_exit_with_missing_frames(tmp_path):
    ds = random_dynamic(4, t=3)
    with pytest.raises(IncompleteStoreError, match="1 frame"):
        with _writer(tmp_path / "a.zarr", ds) as w:
            w.write_frame(0, ds.positions[0])
            w.write_frame(2, ds.positions[2])
    # two "workers" writing disjoint frames; the last to close commits
    with _writer(tmp_path / "b.zarr", ds, partial=True) as w:
        w.write_frame(1, ds.positions[1])
    with _writer(tmp_path / "b.zarr", ds, resume=True, partial=True) as w:
        w.write_frame(0, ds.positions[0])
        w.write_frame(2, ds.positions[2])
    np.testing.assert_array_equal(open_dynamic_strands(tmp_path / "b.zarr").positions[1],
                                  ds.positions[1])


def test_writer_input_errors(tmp_path):
    ds = random_dynamic(5, t=2)
    path = tmp_path / "a.zarr"
    with _writer(path, ds) as w:
        with pytest.raises(ValueError, match="positions must be"):
            w.write_frame(0, ds.positions[0, :, :3])
        with pytest.raises(ValueError, match="valid must be"):
            w.write_frame(0, ds.positions[0], valid=np.full(ds.num_strands, 99))
        with pytest.raises(IndexError):
            w.write_frame(2, ds.positions[0])
        for t in range(2):
            w.write_frame(t, ds.positions[t])
    with pytest.raises(FileExistsError, match="overwrite=True"):
        _writer(path, ds)
    other = random_dynamic(5, t=3)
    with pytest.raises(ValueError, match="cannot resume"):
        _writer(path, other, resume=True)
    with pytest.raises(ValueError, match="roots"):
        DynamicStrandsWriter(path, 2, 3, 4, np.zeros((2, 3)), 120, overwrite=True)


def test_open_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.zarr"):
        open_dynamic_strands(tmp_path / "nope.zarr")
    zarr.open_group(str(tmp_path / "other.zarr"), mode="w")
    with pytest.raises(ValueError, match="other.zarr: not a dynamic-strands store"):
        open_dynamic_strands(tmp_path / "other.zarr")
    (tmp_path / "junk.zarr").mkdir()
    with pytest.raises(ValueError, match="junk.zarr"):
        open_dynamic_strands(tmp_path / "junk.zarr")


def test_npz_round_trip_and_errors(tmp_path):
    ds = random_dynamic(6, trimmed=True, fps=30.0)
    save_npz(tmp_path / "a.npz", ds)
    r = load_npz(tmp_path / "a.npz")
    assert isinstance(r, DynamicStrands) and r.fps == 30.0
    np.testing.assert_array_equal(r.positions, ds.positions)
    np.testing.assert_array_equal(r.valid, ds.valid)
    np.testing.assert_array_equal(r.roots, ds.roots)
    np.savez(tmp_path / "b.npz", strands=ds.positions)
    with pytest.raises(ValueError, match=r"b.npz: .*lacks \['positions', 'roots', 'fps'\]"):
        load_npz(tmp_path / "b.npz")
    (tmp_path / "c.npz").write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(ValueError, match="c.npz"):
        load_npz(tmp_path / "c.npz")
