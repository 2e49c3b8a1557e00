import numpy as np
import pytest
from export_samples import random_strands

from dynhair.export.ply import read_ply_strands, write_ply_strands
from dynhair.strands import StrandSet


@pytest.mark.parametrize("binary", [True, False])
def test_round_trip(tmp_path, binary):
    s = random_strands(0)
    write_ply_strands(tmp_path / "a.ply", s, binary=binary)
    r = read_ply_strands(tmp_path / "a.ply")
    np.testing.assert_array_equal(r.offsets, s.offsets)
    if binary:
        np.testing.assert_array_equal(r.points, s.points)
    else:
        np.testing.assert_allclose(r.points, s.points, rtol=1e-7, atol=1e-9)


def test_one_point_strand_is_an_isolated_vertex(tmp_path):
    s = StrandSet.from_list([np.zeros((1, 3)), np.ones((3, 3)), np.full((1, 3), 2.0)])
    write_ply_strands(tmp_path / "a.ply", s)
    assert read_ply_strands(tmp_path / "a.ply").counts.tolist() == [1, 3, 1]


def _ascii_ply(vertices, edges, extra_header="", extra_lines=()):
    head = (f"ply\nformat ascii 1.0\nelement vertex {len(vertices)}\n"
            "property double x\nproperty double y\nproperty double z\nproperty uchar red\n"
            f"{extra_header}element edge {len(edges)}\nproperty int vertex1\n"
            "property int vertex2\nend_header\n")
    body = "".join(f"{x} {y} {z} 255\n" for x, y, z in vertices)
    body += "".join(extra_lines)
    body += "".join(f"{a} {b}\n" for a, b in edges)
    return head + body


def test_foreign_file_with_shuffled_reversed_edges_and_faces(tmp_path):
    v = np.arange(21, dtype=float).reshape(7, 3)
    # strand A: 4 -> 2 -> 6 (edges listed out of order), strand B: 0 -> 1, strand C: 5 -> 3
    edges = [(2, 6), (0, 1), (5, 3), (4, 2)]
    faces = "element face 1\nproperty list uchar int vertex_indices\n"
    text = _ascii_ply(v, edges, extra_header=faces, extra_lines=["3 0 1 2\n"])
    (tmp_path / "f.ply").write_text(text)
    r = read_ply_strands(tmp_path / "f.ply")
    assert [np.asarray(x[:, 0] / 3, int).tolist() for x in r.to_list()] == [[0, 1], [4, 2, 6], [5, 3]]


def test_big_endian(tmp_path):
    v = np.array([[0, 0, 0], [0, 0, 1], [0, 0, 2]], ">f4")
    e = np.array([[0, 1], [1, 2]], ">i4")
    head = (b"ply\nformat binary_big_endian 1.0\nelement vertex 3\nproperty float x\n"
            b"property float y\nproperty float z\nelement edge 2\nproperty int vertex1\n"
            b"property int vertex2\nend_header\n")
    (tmp_path / "b.ply").write_bytes(head + v.tobytes() + e.tobytes())
    r = read_ply_strands(tmp_path / "b.ply")
    assert r.counts.tolist() == [3] and r.points[2, 2] == 2


def test_errors_name_the_file(tmp_path):
    v = np.zeros((4, 3))
    (tmp_path / "star.ply").write_text(_ascii_ply(v, [(0, 1), (0, 2), (0, 3)]))
    with pytest.raises(ValueError, match="star.ply: PLY edges are not polylines"):
        read_ply_strands(tmp_path / "star.ply")
    (tmp_path / "loop.ply").write_text(_ascii_ply(v, [(0, 1), (1, 2), (2, 0)]))
    with pytest.raises(ValueError, match="loop.ply: .*closed loop"):
        read_ply_strands(tmp_path / "loop.ply")
    (tmp_path / "dup.ply").write_text(_ascii_ply(v, [(0, 1), (1, 0)]))
    with pytest.raises(ValueError, match="dup.ply"):
        read_ply_strands(tmp_path / "dup.ply")
    (tmp_path / "range.ply").write_text(_ascii_ply(v, [(0, 9)]))
    with pytest.raises(ValueError, match="range.ply: PLY edge indices outside"):
        read_ply_strands(tmp_path / "range.ply")
    write_ply_strands(tmp_path / "a.ply", random_strands(1))
    raw = (tmp_path / "a.ply").read_bytes()
    (tmp_path / "cut.ply").write_bytes(raw[:-6])
    with pytest.raises(ValueError, match="cut.ply: truncated PLY: element 'edge'"):
        read_ply_strands(tmp_path / "cut.ply")
    (tmp_path / "no.ply").write_bytes(b"solid ascii stl\n")
    with pytest.raises(ValueError, match="no.ply: not a PLY"):
        read_ply_strands(tmp_path / "no.ply")
    write_ply_strands(tmp_path / "t.ply", random_strands(1), binary=False)
    lines = (tmp_path / "t.ply").read_text().splitlines()
    (tmp_path / "tcut.ply").write_text("\n".join(lines[:-3]) + "\n")
    with pytest.raises(ValueError, match="tcut.ply: truncated PLY"):
        read_ply_strands(tmp_path / "tcut.ply")
