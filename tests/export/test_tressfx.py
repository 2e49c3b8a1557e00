"""Tests for dynhair.export.tressfx.read_tfx."""

import struct

import numpy as np
import pytest

from dynhair.export.tressfx import read_tfx
from shared_data import SHARED_DATA, needs_shared

GROOMS = SHARED_DATA / "grooms"


def _write_v4(path, pos):
    n, k, _ = pos.shape
    w = np.ones((n, k, 1), np.float32)
    w[:, 0] = 0  # roots are immovable
    header = struct.pack("<fII5I32I", 4.0, n, k, 160, 0, 0, 0, 0, *[0] * 32)
    path.write_bytes(header + np.concatenate([pos, w], 2).astype("<f4").tobytes())


def _write_v3(path, pos):
    n, k, _ = pos.shape
    header = struct.pack("<fIIII31I", 3.0, n, k, 2, 0, *[0] * 31)
    header += struct.pack("<6I", 296, 0, 0, 0, 0, 0)
    header += b"\0" * (296 - len(header))
    path.write_bytes(header + pos.astype("<f4").tobytes())


@pytest.mark.parametrize("writer", [_write_v3, _write_v4])
def test_round_trip_synthetic(tmp_path, writer):
    rng = np.random.default_rng(0)
    pos = rng.normal(size=(7, 5, 3)).astype(np.float32)
    writer(tmp_path / "h.tfx", pos)
    s = read_tfx(tmp_path / "h.tfx")
    assert s.num_strands == 7 and (s.counts == 5).all()
    assert np.array_equal(s.points.reshape(7, 5, 3), pos)


def test_truncated_and_foreign_files_are_explained(tmp_path):
    pos = np.zeros((4, 6, 3), np.float32)
    _write_v4(tmp_path / "a.tfx", pos)
    data = (tmp_path / "a.tfx").read_bytes()
    (tmp_path / "cut.tfx").write_bytes(data[:-10])
    with pytest.raises(ValueError, match="truncated"):
        read_tfx(tmp_path / "cut.tfx")
    (tmp_path / "head.tfx").write_bytes(data[:8])
    with pytest.raises(ValueError, match="too short"):
        read_tfx(tmp_path / "head.tfx")
    (tmp_path / "obj.tfx").write_bytes(b"v 0.0 1.0 2.0\n" * 20)
    with pytest.raises(ValueError, match="not a TressFX file"):
        read_tfx(tmp_path / "obj.tfx")


@needs_shared(GROOMS)
@pytest.mark.parametrize("name,strands,points", [
    ("sintel_hair.tfx", 228, 32), ("Ratboy_mohawk.tfx", 2226, 32),
    ("ponytail/front_top.tfx", 876, 16), ("ponytail/side.tfx", 3066, 16),
    ("ponytail/back.tfx", 517, 16), ("ponytail/tail.tfx", 474, 16)])
def test_shared_grooms(name, strands, points):
    s = read_tfx(GROOMS / name)
    assert s.num_strands == strands and (s.counts == points).all()
    lengths = s.lengths()
    assert np.median(lengths) > 3 and lengths.max() < 150      # centimetre-like units
    if "mohawk" not in name:                                   # a mohawk stands up
        y = s.points[:, 1].reshape(strands, points)
        assert np.mean(y[:, -1] < y[:, 0]) > 0.6               # y up: hair falls
