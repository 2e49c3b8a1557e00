"""Strand storage and exchange formats.

=================  ===========================================  =========================
extension          what                                         module
=================  ===========================================  =========================
``.zarr``          dynamic strands (T, N, K, 3), frame chunks   :mod:`.store`
``.npz``           small dynamic strands, in memory             :mod:`.store`
``.usd[c|a]``      time-sampled USD BasisCurves, one file       :mod:`.usd`
``.hair``          cyHair, one file per frame                   :mod:`.cyhair`
``.data``          USC-HairSalon, one file per frame            :mod:`.usc`
``.ply``           PLY vertices + edges, one file per frame     :mod:`.ply`
=================  ===========================================  =========================

:func:`export_strands` picks the writer from the extension.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..strands import DynamicStrands, StrandSet
from .cyhair import read_cyhair, write_cyhair
from .ply import read_ply_strands, write_ply_strands
from .store import (
    DynamicStrandsWriter,
    IncompleteStoreError,
    load_npz,
    open_dynamic_strands,
    save_npz,
    write_dynamic_strands,
)
from .usc import read_usc_data, write_usc_data
from .usd import read_usd_curves, write_usd_curves

__all__ = [
    "export_strands", "frame_path",
    "DynamicStrandsWriter", "IncompleteStoreError", "write_dynamic_strands",
    "open_dynamic_strands", "save_npz", "load_npz",
    "read_cyhair", "write_cyhair", "read_usc_data", "write_usc_data",
    "read_ply_strands", "write_ply_strands", "read_usd_curves", "write_usd_curves",
]

_FORMATS = {".usd": "usd", ".usdc": "usd", ".usda": "usd", ".hair": "hair",
            ".data": "data", ".ply": "ply", ".npz": "npz", ".zarr": "zarr"}
_PER_FRAME = ("hair", "data", "ply")
_PRINTF = re.compile(r"%0?\d*d")
_BRACES = re.compile(r"\{frame(:[^}]*)?\}")


def frame_path(pattern, t: int) -> Path:
    """The file of frame ``t`` for a ``%04d`` or ``{frame}`` / ``{frame:04d}`` pattern.

    >>> str(frame_path("out/f_%04d.hair", 7)), str(frame_path("out/{frame:03d}.ply", 7))
    ('out/f_0007.hair', 'out/007.ply')
    """
    s = str(pattern)
    if _BRACES.search(s):
        return Path(_BRACES.sub(lambda m: format(t, (m.group(1) or ":")[1:]), s))
    if _PRINTF.search(s):
        return Path(_PRINTF.sub(lambda m: m.group(0) % t, s, count=1))
    raise ValueError(f"{pattern}: one file per frame needs a frame placeholder in the "
                     f"name, e.g. 'frames/hair_%04d.hair' or 'frames/hair_{{frame:04d}}.hair'")


def _frame_with_min_points(ds: DynamicStrands, t: int, min_points: int) -> StrandSet:
    """Frame ``t`` cut to valid lengths, strands kept with at least ``min_points``
    points (the root and its first points) so strand ``i`` stays strand ``i``."""
    counts = np.clip(ds.valid[t].astype(np.int64), min_points, ds.points_per_strand)
    pos = np.asarray(ds.positions[t], dtype=np.float32)
    keep = (np.arange(ds.points_per_strand)[None, :] < counts[:, None]).ravel()
    return StrandSet(pos.reshape(-1, 3)[keep], np.concatenate([[0], np.cumsum(counts)]))


def _write_one(fmt, path, strands, slots=None, num_slots=None, **kwargs):
    if not isinstance(strands, StrandSet):
        raise TypeError(f"{path}: expected a StrandSet, got {type(strands).__name__}")
    path.parent.mkdir(parents=True, exist_ok=True)
    if fmt == "hair":
        write_cyhair(path, strands, **kwargs)
    elif fmt == "ply":
        write_ply_strands(path, strands, **kwargs)
    elif slots is not None:
        write_usc_data(path, strands, slots=slots, num_slots=num_slots, **kwargs)
    else:
        write_usc_data(path, strands, **kwargs)


def export_strands(path, strands, format: str | None = None, **kwargs) -> list[Path]:
    """Write strands in the format the extension of ``path`` names.

    Parameters
    ----------
    path : str or Path. For the per-frame formats (``.hair``, ``.data``, ``.ply``) and a
        sequence, a pattern with ``%04d`` or ``{frame}`` (see :func:`frame_path`).
    strands : DynamicStrands, a StrandSet (one frame) or an iterable of StrandSet.
    format : str, optional, one of usd, hair, data, ply, npz, zarr (overrides the
        extension).
    **kwargs : passed to the writer (e.g. ``widths``, ``up_axis`` for USD,
        ``binary`` for PLY, ``overwrite`` for zarr).

    Returns
    -------
    list of Path, the files (or store) written.

    Notes
    -----
    Per-frame files of a DynamicStrands keep strand identity: strands are cut to their
    valid length but keep at least one point (``.hair``, ``.ply``) or, in ``.data``, a
    strand with fewer than two valid points becomes a placeholder in its slot.
    """
    path = Path(path)
    if format is None:
        suffix = path.suffix.lower()
        if suffix not in _FORMATS:
            raise ValueError(f"{path}: unknown strand format {suffix or '(no extension)'!r};"
                             f" use one of {sorted(_FORMATS)} or pass format=")
        format = _FORMATS[suffix]
    elif format not in set(_FORMATS.values()):
        raise ValueError(f"{path}: unknown format {format!r}; use one of "
                         f"{sorted(set(_FORMATS.values()))}")
    dynamic = isinstance(strands, DynamicStrands)

    if format == "usd":
        write_usd_curves(path, strands if dynamic or not isinstance(strands, StrandSet)
                         else [strands], **kwargs)
        return [path]
    if format in ("zarr", "npz"):
        if not dynamic:
            raise TypeError(f"{path}: .{format} stores DynamicStrands (T, N, K, 3); for "
                            f"per-frame strand sets use .usd, .hair, .data or .ply")
        (write_dynamic_strands if format == "zarr" else save_npz)(path, strands, **kwargs)
        return [path]

    if isinstance(strands, StrandSet):
        try:
            target = frame_path(path, 0)
        except ValueError:
            target = path
        _write_one(format, target, strands, **kwargs)
        return [target]
    frame_path(path, 0)  # check the pattern before writing anything
    written = []
    if dynamic:
        for t in range(strands.num_frames):
            target = frame_path(path, t)
            if format == "data":
                s = _frame_with_min_points(strands, t, 0)
                slots = np.flatnonzero(s.counts >= 2)
                _write_one(format, target, s.subset(slots), slots=slots,
                           num_slots=strands.num_strands, **kwargs)
            else:
                _write_one(format, target, _frame_with_min_points(strands, t, 1), **kwargs)
            written.append(target)
        return written
    for t, s in enumerate(strands):
        target = frame_path(path, t)
        _write_one(format, target, s, **kwargs)
        written.append(target)
    return written
