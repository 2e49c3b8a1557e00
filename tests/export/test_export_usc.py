
import numpy as np
import pytest
from export_samples import random_strands

from dynhair.export.usc import read_usc_data, write_usc_data
from dynhair.strands import StrandSet
from shared_data import SHARED_DATA, needs_shared

HAROLONGO = SHARED_DATA / "grooms/digital_salon/harolongo.data"


def test_round_trip_and_layout(tmp_path):
    s = random_strands(0)
    write_usc_data(tmp_path / "a.data", s)
    raw = (tmp_path / "a.data").read_bytes()
    assert len(raw) == 4 + 4 * s.num_strands + 12 * s.num_points
    assert np.frombuffer(raw[:8], "<i4").tolist() == [s.num_strands, s.counts[0]]
    r = read_usc_data(tmp_path / "a.data")
    np.testing.assert_array_equal(r.offsets, s.offsets)
    np.testing.assert_array_equal(r.points, s.points)


def test_placeholders_only_when_asked(tmp_path):
    s = random_strands(1, n=4)
    write_usc_data(tmp_path / "p.data", s, slots=[5, 1, 2, 8], num_slots=10)
    r, slots = read_usc_data(tmp_path / "p.data", return_slots=True)
    assert slots.tolist() == [1, 2, 5, 8]
    np.testing.assert_array_equal(r[0], s[1])
    np.testing.assert_array_equal(r[2], s[0])
    assert np.frombuffer((tmp_path / "p.data").read_bytes()[:4], "<i4")[0] == 10
    with pytest.raises(ValueError, match="distinct"):
        write_usc_data(tmp_path / "q.data", s, slots=[0, 0, 1, 2], num_slots=4)
    with pytest.raises(ValueError, match="placeholders"):
        write_usc_data(tmp_path / "q.data", StrandSet(np.zeros((3, 3)), [0, 1, 3]))


def test_skips_one_point_and_empty_strands(tmp_path):
    words = [3, 1, 0, 0, 0, 0, 2, 1, 2, 3, 4, 5, 6]  # 1-point, empty, 2-point strands
    blob = np.array(words, "<i4")
    blob[7:] = np.arange(1, 7, dtype="<f4").view("<i4")
    (tmp_path / "h.data").write_bytes(blob.tobytes())
    r, slots = read_usc_data(tmp_path / "h.data", return_slots=True)
    assert slots.tolist() == [2] and r.counts.tolist() == [2]
    np.testing.assert_array_equal(r.points, [[1, 2, 3], [4, 5, 6]])


def test_errors_name_the_file(tmp_path):
    write_usc_data(tmp_path / "a.data", random_strands(2))
    raw = (tmp_path / "a.data").read_bytes()
    (tmp_path / "cut.data").write_bytes(raw[:-12])
    with pytest.raises(ValueError, match=r"cut.data: truncated or corrupt .* strand 11 of 12"):
        read_usc_data(tmp_path / "cut.data")
    (tmp_path / "odd.data").write_bytes(raw[:-1])
    with pytest.raises(ValueError, match="odd.data: not a USC"):
        read_usc_data(tmp_path / "odd.data")
    (tmp_path / "tail.data").write_bytes(raw + b"\0" * 8)
    with pytest.raises(ValueError, match="tail.data: corrupt .* 8 bytes after"):
        read_usc_data(tmp_path / "tail.data")
    neg = np.frombuffer(raw, "<i4").copy()
    neg[1] = -5
    (tmp_path / "neg.data").write_bytes(neg.tobytes())
    with pytest.raises(ValueError, match="neg.data: .* negative point count"):
        read_usc_data(tmp_path / "neg.data")


@needs_shared(HAROLONGO)
def test_digital_salon_harolongo(tmp_path):
    s, slots = read_usc_data(HAROLONGO, return_slots=True)
    # 7905 strands of 21 points each, no placeholder strands in this file.
    assert s.num_strands == 7905 and slots.tolist() == list(range(7905))
    assert set(s.counts.tolist()) == {21}
    # Centimetres despite the format's metres: ~23.5 cm mean length, head-sized box.
    assert 20 < s.lengths().mean() < 27
    assert np.all(np.ptp(s.points, axis=0) < 40)
    metres = read_usc_data(HAROLONGO, scale=0.01)
    np.testing.assert_allclose(metres.points, s.points * 0.01, rtol=1e-6)
    write_usc_data(tmp_path / "copy.data", s)
    assert (tmp_path / "copy.data").read_bytes() == HAROLONGO.read_bytes()
