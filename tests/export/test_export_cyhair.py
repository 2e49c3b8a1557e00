import numpy as np
import pytest
from export_samples import random_strands

from dynhair.export.cyhair import HEADER, read_cyhair, write_cyhair
from dynhair.strands import StrandSet


def test_round_trip_varying_lengths_with_arrays(tmp_path):
    s = random_strands(0)
    rng = np.random.default_rng(1)
    thick = rng.uniform(1e-5, 1e-4, s.num_points).astype(np.float32)
    transp = rng.uniform(0, 1, s.num_points).astype(np.float32)
    cols = rng.uniform(0, 1, (s.num_points, 3)).astype(np.float32)
    write_cyhair(tmp_path / "a.hair", s, thickness=thick, colors=cols, transparency=transp,
                 info="test groom")
    r, extras = read_cyhair(tmp_path / "a.hair")
    np.testing.assert_array_equal(r.offsets, s.offsets)
    np.testing.assert_array_equal(r.points, s.points)
    np.testing.assert_array_equal(extras["thickness"], thick)
    np.testing.assert_array_equal(extras["transparency"], transp)
    np.testing.assert_array_equal(extras["colors"], cols)
    assert extras["info"] == "test groom"
    assert (tmp_path / "a.hair").stat().st_size == 128 + 2 * s.num_strands + 4 * 8 * s.num_points


def test_uniform_strands_use_default_segments_and_scalar_defaults(tmp_path):
    s = StrandSet.from_dense(np.random.default_rng(2).normal(size=(5, 4, 3)))
    write_cyhair(tmp_path / "u.hair", s, thickness=7e-5, colors=(0.2, 0.1, 0.05))
    header = np.frombuffer((tmp_path / "u.hair").read_bytes()[:128], HEADER)[0]
    assert header["arrays"] == 2 and header["d_segments"] == 3  # points only
    r, extras = read_cyhair(tmp_path / "u.hair")
    assert r.counts.tolist() == [4] * 5
    np.testing.assert_array_equal(r.points, s.points)
    assert extras["default_thickness"] == np.float32(7e-5)
    np.testing.assert_allclose(extras["default_color"], [0.2, 0.1, 0.05], rtol=1e-6)
    assert "thickness" not in extras and "colors" not in extras


def test_reads_handmade_file_without_segments_array(tmp_path):
    header = np.zeros(1, HEADER)
    header["signature"], header["hair_count"], header["point_count"] = b"HAIR", 2, 6
    header["arrays"], header["d_segments"] = 2 | 4, 2  # points + thickness
    pts = np.arange(18, dtype="<f4")
    thick = np.linspace(1, 2, 6).astype("<f4")
    (tmp_path / "h.hair").write_bytes(header.tobytes() + pts.tobytes() + thick.tobytes())
    r, extras = read_cyhair(tmp_path / "h.hair")
    assert r.counts.tolist() == [3, 3]
    np.testing.assert_array_equal(r[1], pts.reshape(6, 3)[3:])
    np.testing.assert_array_equal(extras["thickness"], thick)


def test_errors_name_the_file(tmp_path):
    s = random_strands(3)
    write_cyhair(tmp_path / "a.hair", s, thickness=np.ones(s.num_points))
    data = (tmp_path / "a.hair").read_bytes()
    (tmp_path / "cut.hair").write_bytes(data[:-10])
    with pytest.raises(ValueError, match=r"cut.hair: truncated cyHair file: the thickness"):
        read_cyhair(tmp_path / "cut.hair")
    (tmp_path / "cut2.hair").write_bytes(data[:160])
    with pytest.raises(ValueError, match=r"cut2.hair: truncated .* the points"):
        read_cyhair(tmp_path / "cut2.hair")
    (tmp_path / "bad.hair").write_bytes(b"PLY!" + data[4:])
    with pytest.raises(ValueError, match="bad.hair: not a cyHair"):
        read_cyhair(tmp_path / "bad.hair")
    wrong = bytearray(data)
    wrong[8:12] = np.uint32(s.num_points + 1).tobytes()  # point_count
    (tmp_path / "count.hair").write_bytes(bytes(wrong))
    with pytest.raises(ValueError, match="count.hair: corrupt"):
        read_cyhair(tmp_path / "count.hair")
    with pytest.raises(ValueError, match="thickness must be"):
        write_cyhair(tmp_path / "x.hair", s, thickness=np.ones(3))
    with pytest.raises(ValueError, match="1 to 65536 points"):
        write_cyhair(tmp_path / "x.hair", StrandSet(np.zeros((2, 3)), [0, 0, 2]))
