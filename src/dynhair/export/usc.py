"""USC-HairSalon ``.data`` strand files, read and write.

Layout (little-endian, no header): ``i32 num_strands``, then for every strand ``i32 n``
followed by ``n × (f32 x, f32 y, f32 z)``. Metres, y up. Datasets in this format give
every scalp sample a slot; slots without hair hold a 1-point placeholder strand, which
the reader skips.

Examples
--------
>>> import numpy as np, tempfile, os
>>> from dynhair.strands import StrandSet
>>> s = StrandSet.from_list([np.zeros((2, 3)), np.ones((5, 3))])
>>> path = os.path.join(tempfile.mkdtemp(), "a.data")
>>> write_usc_data(path, s, slots=[3, 0], num_slots=6)   # 4 placeholders
>>> r, slots = read_usc_data(path, return_slots=True)
>>> r.counts.tolist(), slots.tolist()
([5, 2], [0, 3])
"""

from __future__ import annotations

from pathlib import Path

import numba
import numpy as np

from ..strands import StrandSet

__all__ = ["read_usc_data", "write_usc_data"]


@numba.njit(cache=True)
def _scan_headers(words):
    """Walk the per-strand headers of a ``.data`` file given as int32 words.

    Returns (header_word_index (M,), counts (M,), status): status 0 ok, 1 a negative
    count, 2 a strand running past the end; on error the arrays end at the bad strand.
    """
    m = words[0]
    starts = np.empty(m, np.int64)
    counts = np.empty(m, np.int64)
    pos = 1
    for i in range(m):
        if pos >= words.size:
            return starts[:i], counts[:i], 2
        n = words[pos]
        if n < 0:
            return starts[:i], counts[:i], 1
        if pos + 1 + 3 * n > words.size:
            return starts[:i], counts[:i], 2
        starts[i] = pos
        counts[i] = n
        pos += 1 + 3 * n
    return starts, counts, 0


def read_usc_data(path, return_slots: bool = False, min_points: int = 2,
                  scale: float = 1.0):
    """Read a USC-HairSalon ``.data`` file.

    Parameters
    ----------
    path : str or Path.
    return_slots : bool, also return the file index of every strand kept.
    min_points : int, strands with fewer points are placeholders and are skipped
        (default 2: the format's 1-point and empty strands).
    scale : float, multiplies the points (the format has no unit field: USC-HairSalon
        files are in metres, but some files in this layout are not, e.g. Digital
        Salon's ``harolongo.data`` is in centimetres — read it with ``scale=0.01``).

    Returns
    -------
    strands : StrandSet, points ``(P, 3)`` float32, file units × ``scale``.
    slots : (N,) int64, only with ``return_slots``: position of each kept strand among
        all strands of the file (placeholders included).

    Raises
    ------
    ValueError
        For a truncated or corrupt file (the message names the file and the strand).
    """
    path = Path(path)
    data = path.read_bytes()
    if len(data) < 4 or len(data) % 4:
        raise ValueError(f"{path}: not a USC .data file ({len(data)} bytes; expected an "
                         f"i32 strand count followed by 4-byte words)")
    words = np.frombuffer(data, "<i4").astype(np.int32)
    if words[0] < 0:
        raise ValueError(f"{path}: corrupt USC .data file: negative strand count {words[0]}")
    if words[0] > words.size - 1:  # every strand takes a word at least: no huge allocation
        raise ValueError(f"{path}: truncated or corrupt USC .data file: {words[0]} strands "
                         f"claimed, but its {len(data)} bytes hold at most {words.size - 1}")
    starts, counts, status = _scan_headers(words)
    if status:
        i = len(starts)
        what = "a negative point count" if status == 1 else "points past the end of the file"
        raise ValueError(f"{path}: truncated or corrupt USC .data file: strand {i} of "
                         f"{words[0]} has {what} ({len(data)} bytes)")
    trailing = words.size - (starts[-1] + 1 + 3 * counts[-1] if counts.size else 1)
    if trailing:
        raise ValueError(f"{path}: corrupt USC .data file: {4 * trailing} bytes after the "
                         f"last of {words[0]} strands")
    keep = np.flatnonzero(counts >= min_points)
    kc = counts[keep]
    offsets = np.concatenate([[0], np.cumsum(kc)])
    # Float word index of every kept point's x: header + 1 + 3·(point index in strand).
    first = np.repeat(starts[keep] + 1, kc) + 3 * (np.arange(offsets[-1]) - np.repeat(offsets[:-1], kc))
    floats = words.view("<f4")
    points = floats[first[:, None] + np.arange(3)].astype(np.float32)
    if scale != 1.0:
        points *= np.float32(scale)
    strands = StrandSet(points.reshape(-1, 3), offsets)
    return (strands, keep.astype(np.int64)) if return_slots else strands


def write_usc_data(path, strands: StrandSet, slots=None, num_slots: int | None = None,
                   placeholder=(0.0, 0.0, 0.0)) -> None:
    """Write strands as a USC-HairSalon ``.data`` file.

    By default the file holds exactly the strands given, in order, and no placeholders.
    Placeholders are written only when asked: pass ``slots`` (N,) distinct indices in
    ``[0, num_slots)`` and ``num_slots``; strand ``i`` goes to slot ``slots[i]`` and
    every other slot gets a 1-point placeholder strand at ``placeholder`` (what
    datasets that keep a fixed scalp sampling expect).

    Parameters
    ----------
    path : str or Path.
    strands : StrandSet, metres; strands need at least 2 points (a 1-point strand would
        read back as a placeholder).
    slots : (N,) int, optional.
    num_slots : int, optional, total strands in the file (default N, or
        ``max(slots) + 1``).
    placeholder : (3,) float, the point written in empty slots.
    """
    path = Path(path)
    counts = strands.counts
    if np.any(counts < 2):
        bad = np.flatnonzero(counts < 2)
        raise ValueError(f"{path}: USC .data strands need >= 2 points (1-point strands "
                         f"are placeholders); strand(s) {bad[:5].tolist()} have "
                         f"{counts[bad[:5]].tolist()}")
    n = strands.num_strands
    if slots is None:
        if num_slots not in (None, n):
            raise ValueError(f"{path}: num_slots={num_slots} needs slots (where each of "
                             f"the {n} strands goes)")
        slots = np.arange(n)
        num_slots = n
    else:
        slots = np.asarray(slots, dtype=np.int64)
        num_slots = int(slots.max() + 1) if num_slots is None and n else int(num_slots or 0)
        if (slots.shape != (n,) or np.any(slots < 0) or np.any(slots >= num_slots)
                or np.unique(slots).size != n):
            raise ValueError(f"{path}: slots must be ({n},) distinct indices in "
                             f"[0, {num_slots})")
    slot_counts = np.ones(num_slots, dtype=np.int64)
    slot_counts[slots] = counts
    slot_header = np.concatenate([[0], np.cumsum(1 + 3 * slot_counts)])[:-1] + 1
    words = np.empty(1 + num_slots + 3 * slot_counts.sum(), dtype="<i4")
    floats = words.view("<f4")
    words[0] = num_slots
    words[slot_header] = slot_counts
    is_data = np.ones(words.size, bool)
    is_data[0] = False
    is_data[slot_header] = False
    pts = np.empty((slot_counts.sum(), 3), dtype="<f4")
    pts[:] = np.asarray(placeholder, dtype=np.float32)
    point_offsets = np.concatenate([[0], np.cumsum(slot_counts)])
    dest = np.repeat(point_offsets[slots], counts) + (
        np.arange(strands.num_points) - np.repeat(strands.offsets[:-1], counts))
    pts[dest] = strands.points
    floats[is_data] = pts.ravel()
    path.write_bytes(words.tobytes())
