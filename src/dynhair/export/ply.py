"""Strands as PLY polylines: a ``vertex`` element (x, y, z) and an ``edge`` element
(vertex1, vertex2), one edge per segment, root first.

The reader accepts ASCII, binary little- and big-endian files, extra vertex properties
and other elements (faces, ...), and rebuilds strands as the chains the edges form; a
vertex with no edge is a 1-point strand.

Examples
--------
>>> import numpy as np, tempfile, os
>>> from dynhair.strands import StrandSet
>>> s = StrandSet.from_list([np.zeros((2, 3)), np.arange(9.0).reshape(3, 3)])
>>> path = os.path.join(tempfile.mkdtemp(), "a.ply")
>>> write_ply_strands(path, s)
>>> r = read_ply_strands(path)
>>> r.counts.tolist(), bool(np.array_equal(r.points, s.points))
([2, 3], True)
"""

from __future__ import annotations

import io
from pathlib import Path

import numba
import numpy as np

from ..strands import StrandSet

__all__ = ["write_ply_strands", "read_ply_strands"]

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def write_ply_strands(path, strands: StrandSet, binary: bool = True) -> None:
    """Write strands as a PLY with ``vertex`` (float x, y, z) and ``edge`` (int vertex1,
    vertex2) elements.

    Parameters
    ----------
    path : str or Path.
    strands : StrandSet, ``points (P, 3)`` in metres (written as float32).
    binary : bool, binary little-endian (default) or ASCII.
    """
    path = Path(path)
    p = strands.num_points
    if p >= 2**31:
        raise ValueError(f"{path}: {p} points exceed PLY int32 vertex indices")
    seg_start = np.flatnonzero(strands.segment_mask()).astype(np.int32)
    edges = np.stack([seg_start, seg_start + 1], axis=1)
    header = (f"ply\nformat {'binary_little_endian' if binary else 'ascii'} 1.0\n"
              f"comment dynhair strands: one edge per segment, root first\n"
              f"element vertex {p}\nproperty float x\nproperty float y\nproperty float z\n"
              f"element edge {len(edges)}\nproperty int vertex1\nproperty int vertex2\n"
              f"end_header\n")
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        if binary:
            f.write(strands.points.astype("<f4").tobytes())
            f.write(edges.astype("<i4").tobytes())
        else:
            np.savetxt(f, strands.points, fmt="%.9g")
            np.savetxt(f, edges, fmt="%d")


def _parse_header(path, data: bytes):
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise ValueError(f"{path}: not a PLY file (no 'ply' magic or 'end_header')")
    newline = data.find(b"\n", end)
    if newline < 0:
        raise ValueError(f"{path}: truncated PLY file (nothing after 'end_header')")
    body = newline + 1
    fmt, elements = None, []
    for lineno, raw in enumerate(data[:end].decode("ascii", "replace").splitlines()[1:], 2):
        words = raw.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        try:
            if words[0] == "format":
                fmt = words[1]
            elif words[0] == "element":
                count = int(words[2])
                if count < 0:
                    raise ValueError
                elements.append({"name": words[1], "count": count, "props": []})
            elif words[0] == "property" and elements:
                if words[1] == "list":
                    elements[-1]["props"].append((words[-1], None))
                elif words[1] in _PLY_TYPES:
                    elements[-1]["props"].append((words[-1], _PLY_TYPES[words[1]]))
                else:
                    raise ValueError(f"{path}: unknown PLY property type {words[1]!r}")
        except (IndexError, ValueError) as exc:
            if str(exc).startswith(str(path)):
                raise
            raise ValueError(f"{path}: corrupt PLY header, line {lineno}: {raw.strip()!r}") from None
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise ValueError(f"{path}: unsupported PLY format {fmt!r}")
    return fmt, elements, body


def _read_elements(path, data, fmt, elements, body, wanted):
    """{element name: {property: (count,) array}} for the elements in ``wanted``."""
    out = {}
    if fmt == "ascii":
        lines = data[body:].splitlines()
        row = 0
        for el in elements:
            if el["name"] in wanted:
                block = lines[row:row + el["count"]]
                if len(block) < el["count"]:
                    raise ValueError(f"{path}: truncated PLY: element {el['name']!r} has "
                                     f"{len(block)} of {el['count']} lines")
                cols = [n for n, _ in el["props"]]
                if any(t is None for _, t in el["props"]):
                    raise ValueError(f"{path}: PLY element {el['name']!r} has list "
                                     f"properties; unsupported")
                try:
                    table = np.zeros((0, len(cols))) if not block else np.loadtxt(
                        io.BytesIO(b"\n".join(block)), dtype=np.float64, ndmin=2).reshape(len(block), len(cols))
                except ValueError as e:
                    raise ValueError(f"{path}: corrupt ASCII PLY element {el['name']!r} "
                                     f"({e})") from e
                out[el["name"]] = {c: table[:, i] for i, c in enumerate(cols)}
            row += el["count"]
        return out
    order = "<" if fmt == "binary_little_endian" else ">"
    pos = body
    for el in elements:
        if any(t is None for _, t in el["props"]):
            if any(e["name"] in wanted and e["name"] not in out for e in elements):
                raise ValueError(f"{path}: binary PLY element {el['name']!r} has list "
                                 f"properties before the vertex/edge data; unsupported")
            break
        dt = np.dtype([(n, order + t) for n, t in el["props"]])
        nbytes = dt.itemsize * el["count"]
        if pos + nbytes > len(data):
            raise ValueError(f"{path}: truncated PLY: element {el['name']!r} needs "
                             f"{nbytes} bytes at offset {pos}, file has {len(data)}")
        if el["name"] in wanted:
            arr = np.frombuffer(data, dt, count=el["count"], offset=pos)
            out[el["name"]] = {n: arr[n] for n in dt.names}
        pos += nbytes
    return out


@numba.njit(cache=True)
def _chains(num_vertices, a, b):
    """Order vertices into chains from edges ``a[i] → b[i]`` (each vertex degree ≤ 2).

    Returns (order (P,), counts (N,), status): status 0 ok, 1 a vertex of degree > 2,
    2 a closed loop. A chain starts at its endpoint that is an edge source (the lower
    index when both or neither are), chains sorted by their start vertex.
    """
    nb = -np.ones((num_vertices, 2), np.int64)
    src = np.zeros(num_vertices, np.bool_)
    for i in range(a.size):
        for u, v in ((a[i], b[i]), (b[i], a[i])):
            if nb[u, 0] < 0:
                nb[u, 0] = v
            elif nb[u, 1] < 0:
                nb[u, 1] = v
            else:
                return np.zeros(0, np.int64), np.zeros(0, np.int64), 1
        src[a[i]] = True
    # Pass 1: from every endpoint, find the chain's other end and pick the start.
    visited = np.zeros(num_vertices, np.bool_)
    starts = np.empty(num_vertices, np.int64)
    n_chains = 0
    for v in range(num_vertices):
        if visited[v] or nb[v, 1] >= 0:
            continue
        prev, cur = -1, v
        visited[v] = True
        while True:
            nxt = nb[cur, 0] if nb[cur, 0] != prev else nb[cur, 1]
            if nxt < 0:
                break
            if visited[nxt]:  # duplicate edge or a loop through an endpoint
                return np.zeros(0, np.int64), np.zeros(0, np.int64), 2
            prev, cur = cur, nxt
            visited[cur] = True
        start = v
        if cur != v and src[cur] and not src[v]:
            start = cur
        starts[n_chains] = start
        n_chains += 1
    for v in range(num_vertices):
        if not visited[v]:
            return np.zeros(0, np.int64), np.zeros(0, np.int64), 2
    starts = np.sort(starts[:n_chains])
    order = np.empty(num_vertices, np.int64)
    counts = np.empty(n_chains, np.int64)
    k = 0
    for c in range(n_chains):
        prev, cur = -1, starts[c]
        first = k
        while cur >= 0:
            order[k] = cur
            k += 1
            nxt = nb[cur, 0] if nb[cur, 0] != prev else nb[cur, 1]
            prev, cur = cur, nxt
        counts[c] = k - first
    return order, counts, 0


def read_ply_strands(path) -> StrandSet:
    """Read strands from a PLY whose ``edge`` element links consecutive strand points.

    Returns
    -------
    StrandSet, points ``(P, 3)`` float32 in the file's units, strands ordered by their
    first vertex; a chain starts at the end its edges point away from (root first).

    Raises
    ------
    ValueError
        For a non-PLY, truncated or corrupt file, edges that do not form open polylines
        (a vertex with more than two edges, a closed loop) or indices out of range.
    """
    path = Path(path)
    data = path.read_bytes()
    fmt, elements, body = _parse_header(path, data)
    names = [e["name"] for e in elements]
    if "vertex" not in names:
        raise ValueError(f"{path}: PLY has no vertex element (elements {names})")
    tables = _read_elements(path, data, fmt, elements, body, {"vertex", "edge"})
    v = tables["vertex"]
    if not {"x", "y", "z"} <= v.keys():
        raise ValueError(f"{path}: PLY vertex element lacks x, y, z (has {sorted(v)})")
    points = np.stack([v["x"], v["y"], v["z"]], axis=1).astype(np.float32)
    p = len(points)
    e = tables.get("edge", {})
    if e and not {"vertex1", "vertex2"} <= e.keys():
        raise ValueError(f"{path}: PLY edge element lacks vertex1, vertex2 (has {sorted(e)})")
    a = np.asarray(e.get("vertex1", np.zeros(0)), dtype=np.int64)
    b = np.asarray(e.get("vertex2", np.zeros(0)), dtype=np.int64)
    if a.size and (min(a.min(), b.min()) < 0 or max(a.max(), b.max()) >= p):
        raise ValueError(f"{path}: PLY edge indices outside [0, {p})")
    if np.any(a == b):
        raise ValueError(f"{path}: PLY has edges from a vertex to itself")
    if a.size and np.all(b == a + 1) and np.all(np.diff(a) > 0):
        # Fast path (our writer and most tools): consecutive points, root first.
        starts = np.ones(p, bool)
        starts[b] = False
        offsets = np.concatenate([np.flatnonzero(starts), [p]])
        return StrandSet(points, offsets)
    order, counts, status = _chains(p, a, b)
    if status == 1:
        raise ValueError(f"{path}: PLY edges are not polylines (a vertex has > 2 edges)")
    if status == 2:
        raise ValueError(f"{path}: PLY edges form a closed loop or repeat an edge; "
                         f"strands must be open polylines")
    return StrandSet(points[order], np.concatenate([[0], np.cumsum(counts)]))
