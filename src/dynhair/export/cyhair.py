"""cyHair ``.hair`` files (Cem Yuksel's hair model format), read and write.

Layout (little-endian): a 128-byte header ``"HAIR"``, ``u32 hair_count``,
``u32 point_count``, ``u32 arrays`` (bit flags: segments 1, points 2, thickness 4,
transparency 8, colours 16), ``u32 d_segments``, ``f32 d_thickness``,
``f32 d_transparency``, ``f32 d_color[3]``, ``char info[88]``; then, each only if its
bit is set, ``u16 segments[hair_count]`` (points per strand = segments + 1),
``f32 points[3 * point_count]``, ``f32 thickness[point_count]``,
``f32 transparency[point_count]``, ``f32 colors[3 * point_count]``. Without the segments
array every strand has ``d_segments`` segments.

The format has no units; dynhair writes points as given (metres) and reads them back
unchanged.

Examples
--------
>>> import numpy as np, tempfile, os
>>> from dynhair.strands import StrandSet
>>> s = StrandSet.from_list([np.zeros((2, 3)), np.ones((4, 3))])
>>> path = os.path.join(tempfile.mkdtemp(), "a.hair")
>>> write_cyhair(path, s, thickness=1e-4)
>>> r, extras = read_cyhair(path)
>>> r.counts.tolist(), bool(extras["default_thickness"] == np.float32(1e-4))
([2, 4], True)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..strands import StrandSet

__all__ = ["read_cyhair", "write_cyhair"]

SEGMENTS, POINTS, THICKNESS, TRANSPARENCY, COLORS = 1, 2, 4, 8, 16
HEADER = np.dtype([
    ("signature", "S4"), ("hair_count", "<u4"), ("point_count", "<u4"), ("arrays", "<u4"),
    ("d_segments", "<u4"), ("d_thickness", "<f4"), ("d_transparency", "<f4"),
    ("d_color", "<f4", (3,)), ("info", "S88"),
])
assert HEADER.itemsize == 128


def read_cyhair(path) -> tuple[StrandSet, dict]:
    """Read a ``.hair`` file.

    Returns
    -------
    strands : StrandSet, points ``(P, 3)`` float32 in the file's units.
    extras : dict with ``thickness (P,)``, ``transparency (P,)``, ``colors (P, 3)``
        float32 (only those present in the file), ``default_thickness``,
        ``default_transparency``, ``default_color (3,)``, ``default_segments`` and
        ``info`` (str).

    Raises
    ------
    ValueError
        For a file that is not cyHair, has no points array, or is truncated (the
        message names the file and which array is short).
    """
    path = Path(path)
    data = path.read_bytes()
    if len(data) < HEADER.itemsize or data[:4] != b"HAIR":
        raise ValueError(f"{path}: not a cyHair .hair file (needs a 128-byte header "
                         f"starting with 'HAIR', found {data[:4]!r}, {len(data)} bytes)")
    h = np.frombuffer(data, HEADER, count=1)[0]
    n, p, flags = int(h["hair_count"]), int(h["point_count"]), int(h["arrays"])
    if not flags & POINTS:
        raise ValueError(f"{path}: cyHair file has no points array (arrays flags {flags})")
    pos = HEADER.itemsize

    def take(name, dtype, count):
        nonlocal pos
        nbytes = np.dtype(dtype).itemsize * count
        if pos + nbytes > len(data):
            raise ValueError(f"{path}: truncated cyHair file: the {name} array needs "
                             f"{nbytes} bytes at offset {pos}, file has {len(data)} bytes")
        a = np.frombuffer(data, dtype, count=count, offset=pos)
        pos += nbytes
        return a

    if flags & SEGMENTS:
        counts = take("segments", "<u2", n).astype(np.int64) + 1
    else:
        counts = np.full(n, int(h["d_segments"]) + 1, dtype=np.int64)
    if counts.sum() != p:
        raise ValueError(f"{path}: corrupt cyHair file: the strands hold {counts.sum()} "
                         f"points but the header says point_count = {p}")
    points = take("points", "<f4", 3 * p).reshape(p, 3)
    extras: dict = {
        "default_segments": int(h["d_segments"]),
        "default_thickness": np.float32(h["d_thickness"]),
        "default_transparency": np.float32(h["d_transparency"]),
        "default_color": np.array(h["d_color"], dtype=np.float32),
        "info": h["info"].split(b"\0", 1)[0].decode("utf-8", "replace"),
    }
    if flags & THICKNESS:
        extras["thickness"] = take("thickness", "<f4", p).astype(np.float32)
    if flags & TRANSPARENCY:
        extras["transparency"] = take("transparency", "<f4", p).astype(np.float32)
    if flags & COLORS:
        extras["colors"] = take("colors", "<f4", 3 * p).reshape(p, 3).astype(np.float32)
    strands = StrandSet(points.astype(np.float32), np.concatenate([[0], np.cumsum(counts)]))
    return strands, extras


def _per_point(name, value, num_points, width, path):
    """Split a scalar/default or per-point value into (default, array-or-None)."""
    a = np.asarray(value, dtype=np.float32)
    if a.shape == ((width,) if width > 1 else ()):
        return a, None
    want = (num_points, width) if width > 1 else (num_points,)
    if a.shape != want:
        single = f"({width},)" if width > 1 else "a scalar"
        raise ValueError(f"{path}: {name} must be {single} or per point {want}, "
                         f"got {a.shape}")
    return None, a


STRAND_WIDTH_M = 7e-5  # 70 µm, a typical human hair's diameter


def write_cyhair(path, strands: StrandSet, thickness=STRAND_WIDTH_M, colors=None, transparency=None,
                 info: str = "dynhair") -> None:
    """Write a StrandSet as a cyHair ``.hair`` file.

    Parameters
    ----------
    path : str or Path.
    strands : StrandSet, every strand with 1 to 65536 points (segments are ``u16``).
    thickness : float or (P,) float, strand width in metres (default 70 µm, a typical
        human hair; the format's own default of 1.0 would be 1 m in our units); a scalar
        becomes the file default, an array is stored per point.
    colors : (3,) or (P, 3) float in [0, 1], optional, likewise.
    transparency : float or (P,) float, optional, likewise.
    info : str, up to 87 UTF-8 bytes of free text.

    Notes
    -----
    When all strands have the same number of points the segments array is left out and
    ``d_segments`` says it (smaller files, as the format intends).
    """
    path = Path(path)
    counts = strands.counts
    if np.any(counts < 1) or np.any(counts > 65536):
        bad = np.flatnonzero((counts < 1) | (counts > 65536))
        raise ValueError(f"{path}: cyHair strands need 1 to 65536 points; strand(s) "
                         f"{bad[:5].tolist()} have {counts[bad[:5]].tolist()}")
    p = strands.num_points
    header = np.zeros(1, HEADER)
    header["signature"] = b"HAIR"
    header["hair_count"] = strands.num_strands
    header["point_count"] = p
    header["d_thickness"], header["d_transparency"] = 1.0, 0.0
    header["d_color"] = 1.0
    info_bytes = info.encode("utf-8")[:87]
    header["info"] = info_bytes
    flags = POINTS
    uniform = counts.size > 0 and np.all(counts == counts[0])
    if uniform:
        header["d_segments"] = counts[0] - 1
    else:
        flags |= SEGMENTS
    blocks = []
    for name, value, width, bit, field in (
            ("thickness", thickness, 1, THICKNESS, "d_thickness"),
            ("transparency", transparency, 1, TRANSPARENCY, "d_transparency"),
            ("colors", colors, 3, COLORS, "d_color")):
        if value is None:
            continue
        default, array = _per_point(name, value, p, width, path)
        if array is None:
            header[field] = default
        else:
            flags |= bit
            blocks.append(array.astype("<f4"))
    header["arrays"] = flags
    with open(path, "wb") as f:
        f.write(header.tobytes())
        if flags & SEGMENTS:
            f.write((counts - 1).astype("<u2").tobytes())
        f.write(strands.points.astype("<f4").tobytes())
        for b in blocks:  # already in format order: thickness, transparency, colours
            f.write(b.tobytes())
