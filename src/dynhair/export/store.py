"""Dynamic strands on disk: a zarr store chunked by frame, and ``.npz`` for small sequences.

A capture's output is dense, ``positions (T, N, K, 3)`` float32, and too big to hold in
memory at the paper's scale (1200 frames × 50k strands × 100 points ≈ 72 GB). The zarr
store is written one frame at a time and read lazily:

``path.zarr/`` (zarr v3 group, attrs ``format = "dynhair-dynamic-strands/1"``, ``fps``,
``complete``, user ``attrs``)

* ``positions`` (T, N, K, 3) float32, world metres; one chunk per frame, split along
  strands when a frame is larger than ``max_chunk_bytes``; unwritten frames read as NaN.
* ``valid`` (T, N) int16, leading points of each strand that are real in the frame.
* ``roots`` (N, 3) float32, root positions in head coordinates (metres).
* ``written`` (T,) uint8, 1 once every chunk of frame ``t`` is on disk.

Crash safety: each chunk file is replaced atomically by zarr, ``written[t]`` is cleared
before frame ``t`` is (re)written and set only after it is, and the group's ``complete``
flag is set only when the writer is closed cleanly with every frame written. A store
left by an interrupted run therefore never opens as complete: :func:`open_dynamic_strands`
names the missing frames, and ``DynamicStrandsWriter(path, ..., resume=True)`` writes
them. Frame flags live in their own chunks (not in one attrs document), so several
processes may write disjoint frames of one store at once (``partial=True``). A pipeline
writes its stores at :func:`partial_store_path` and moves them into place with
:func:`commit_store` once complete, so the final name only ever holds a finished store.

Examples
--------
>>> import numpy as np, tempfile, os
>>> rng = np.random.default_rng(0)
>>> pos = rng.standard_normal((4, 10, 5, 3)).astype(np.float32)
>>> path = os.path.join(tempfile.mkdtemp(), "seq.zarr")
>>> with DynamicStrandsWriter(path, 4, 10, 5, roots=pos[0, :, 0], fps=120) as w:
...     for t in range(4):
...         w.write_frame(t, pos[t])
>>> ds = open_dynamic_strands(path)
>>> ds.positions.shape, bool(np.array_equal(ds.positions[2], pos[2]))
((4, 10, 5, 3), True)
"""

from __future__ import annotations

import math
import os
import shutil
from pathlib import Path

import numpy as np
import zarr
from zarr.codecs import BloscCodec

from ..strands import DynamicStrands

__all__ = [
    "FORMAT",
    "IncompleteStoreError",
    "DynamicStrandsWriter",
    "write_dynamic_strands",
    "open_dynamic_strands",
    "partial_store_path",
    "commit_store",
    "save_npz",
    "load_npz",
]

FORMAT = "dynhair-dynamic-strands/1"
# Byte-shuffled LZ4: neighbouring points share exponents and high bits; as small as
# zstd on strand positions (~0.8) at twice the write speed.
_COMPRESSORS = (BloscCodec(cname="lz4", clevel=5, shuffle="shuffle"),)


class IncompleteStoreError(RuntimeError):
    """A dynamic-strands store whose writer did not finish (missing frames)."""

    def __init__(self, path, missing):
        self.path = str(path)
        self.missing = np.asarray(missing, dtype=np.int64)
        what = (f"{len(self.missing)} frame(s) missing: {_format_ranges(self.missing)}"
                if self.missing.size else "all frames written but the writer never closed")
        super().__init__(
            f"{self.path}: incomplete dynamic-strands store, {what}. Finish it with "
            f"DynamicStrandsWriter(path, ..., resume=True), or open it with "
            f"allow_incomplete=True to read the frames that are there.")


def _format_ranges(frames, limit: int = 8) -> str:
    """[0, 1, 2, 5, 7, 8] → '0-2, 5, 7-8' (first ``limit`` runs)."""
    frames = np.asarray(frames, dtype=np.int64)
    if frames.size == 0:
        return "none"
    breaks = np.flatnonzero(np.diff(frames) != 1) + 1
    starts = np.concatenate([[0], breaks])
    ends = np.concatenate([breaks, [frames.size]]) - 1
    runs = [f"{frames[a]}" if a == b else f"{frames[a]}-{frames[b]}"
            for a, b in zip(starts[:limit], ends[:limit])]
    more = f", … ({len(starts) - limit} more runs)" if len(starts) > limit else ""
    return ", ".join(runs) + more


def _auto_strands_per_chunk(num_strands: int, points_per_strand: int, max_bytes: int) -> int:
    """Strands per chunk: the whole frame, or equal parts of at most ``max_bytes``."""
    frame_bytes = num_strands * points_per_strand * 12
    parts = max(1, math.ceil(frame_bytes / max_bytes))
    return max(1, math.ceil(num_strands / parts))


class DynamicStrandsWriter:
    """Stream a ``(T, N, K, 3)`` dynamic-strand sequence into a zarr store, frame by frame.

    Parameters
    ----------
    path : str or Path, the store directory (conventionally ``*.zarr``).
    num_frames, num_strands, points_per_strand : int, T, N, K.
    roots : (N, 3) float, root positions in head coordinates, metres.
    fps : float, frames per second.
    attrs : dict, optional, JSON-serialisable metadata kept in the group attrs.
    overwrite : bool, replace an existing store at ``path``.
    resume : bool, reopen an existing (possibly incomplete) store with the same T, N, K
        and roots, keeping the frames already written (see :attr:`missing_frames`).
        Creates the store if there is none.
    partial : bool, allow a clean close with frames still missing (for several
        processes writing disjoint frames; the last one to close marks it complete).
        Without it, leaving the ``with`` block with frames missing raises
        :class:`IncompleteStoreError`.
    strands_per_chunk : int, optional, split each frame's chunk along strands; by
        default a frame is one chunk unless it exceeds ``max_chunk_bytes``.
    max_chunk_bytes : int, target size of one positions chunk (default 32 MiB).

    Notes
    -----
    Memory use is one frame (N·K·12 bytes) regardless of T. Closing cleanly (end of the
    ``with`` block or :meth:`close`) commits the store; an exception inside the block
    leaves it incomplete and resumable.
    """

    def __init__(self, path, num_frames: int, num_strands: int, points_per_strand: int,
                 roots, fps: float, attrs: dict | None = None, *, overwrite: bool = False,
                 resume: bool = False, partial: bool = False,
                 strands_per_chunk: int | None = None, max_chunk_bytes: int = 32 << 20):
        self.path = Path(path)
        self.shape = (int(num_frames), int(num_strands), int(points_per_strand))
        t, n, k = self.shape
        if t < 1 or n < 0 or k < 1:
            raise ValueError(f"{self.path}: need num_frames >= 1, num_strands >= 0 and "
                             f"points_per_strand >= 1, got T={t}, N={n}, K={k}")
        if k > np.iinfo(np.int16).max:
            raise ValueError(f"{self.path}: points_per_strand {k} exceeds the int16 valid counts")
        roots = np.asarray(roots, dtype=np.float32)
        if roots.shape != (n, 3):
            raise ValueError(f"{self.path}: roots must be (N, 3) = ({n}, 3), got {roots.shape}")
        self.partial = partial
        self._closed = False
        exists = self.path.exists()
        if exists and resume:
            self._group = self._reopen(roots, fps)
        else:
            if exists and not overwrite:
                raise FileExistsError(
                    f"{self.path} already exists; pass overwrite=True to replace it or "
                    f"resume=True to finish writing it")
            if exists:
                shutil.rmtree(self.path) if self.path.is_dir() else os.remove(self.path)
            self._group = self._create(roots, fps, attrs or {}, strands_per_chunk,
                                       max_chunk_bytes)
        self._positions = self._group["positions"]
        self._valid = self._group["valid"]
        self._written = self._group["written"]

    # ---------------------------------------------------------------- set-up
    def _create(self, roots, fps, attrs, strands_per_chunk, max_chunk_bytes):
        t, n, k = self.shape
        spc = strands_per_chunk or _auto_strands_per_chunk(n, k, max_chunk_bytes)
        spc = int(min(max(spc, 1), max(n, 1)))
        g = zarr.open_group(str(self.path), mode="w-", attributes={
            "format": FORMAT, "fps": float(fps), "complete": False, "attrs": dict(attrs)})
        g.create_array("positions", shape=(t, n, k, 3), chunks=(1, spc, k, 3),
                       dtype="float32", fill_value=np.nan, compressors=_COMPRESSORS,
                       dimension_names=("frame", "strand", "point", "xyz"))
        g.create_array("valid", shape=(t, n), chunks=(1, max(n, 1)), dtype="int16",
                       fill_value=0, dimension_names=("frame", "strand"))
        g.create_array("written", shape=(t,), chunks=(1,), dtype="uint8", fill_value=0,
                       dimension_names=("frame",))
        r = g.create_array("roots", shape=(n, 3), chunks=(max(n, 1), 3), dtype="float32",
                           dimension_names=("strand", "xyz"))
        r[...] = roots
        return g

    def _reopen(self, roots, fps):
        g = _open_group(self.path, mode="r+")
        t, n, k = self.shape
        found = tuple(g["positions"].shape[:3])
        if found != self.shape:
            raise ValueError(f"{self.path}: cannot resume, the store holds (T, N, K) = "
                             f"{found}, not {self.shape}")
        if not np.allclose(g["roots"][...], roots, atol=1e-6, equal_nan=True):
            raise ValueError(f"{self.path}: cannot resume, the store's roots differ from "
                             f"the roots given (a different strand set?)")
        if not math.isclose(float(g.attrs["fps"]), float(fps)):
            raise ValueError(f"{self.path}: cannot resume, the store is at "
                             f"{g.attrs['fps']} fps, not {fps}")
        g.attrs["complete"] = False
        return g

    # ---------------------------------------------------------------- writing
    @property
    def missing_frames(self) -> np.ndarray:
        """(M,) int64 indices of frames not yet written."""
        return np.flatnonzero(self._written[...] == 0)

    def write_frame(self, t: int, positions, valid=None) -> None:
        """Write frame ``t``.

        Parameters
        ----------
        t : int, frame index in ``[0, T)``.
        positions : (N, K, 3) float, world metres (not modified).
        valid : (N,) int, optional, number of leading real points per strand
            (default K, untrimmed).
        """
        if self._closed:
            raise RuntimeError(f"{self.path}: writer is closed")
        nt, n, k = self.shape
        if not 0 <= int(t) < nt:
            raise IndexError(f"{self.path}: frame {t} out of range [0, {nt})")
        pos = np.asarray(positions, dtype=np.float32)
        if pos.shape != (n, k, 3):
            raise ValueError(f"{self.path}: frame {t} positions must be (N, K, 3) = "
                             f"({n}, {k}, 3), got {pos.shape}")
        if valid is None:
            counts = np.full(n, k, dtype=np.int16)
        else:
            counts = np.asarray(valid)
            if counts.shape != (n,) or np.any(counts < 0) or np.any(counts > k):
                raise ValueError(f"{self.path}: frame {t} valid must be (N,) = ({n},) counts "
                                 f"in [0, {k}], got shape {counts.shape}")
            counts = counts.astype(np.int16)
        t = int(t)
        # Clear the flag first so a crash while overwriting never leaves a half-new
        # frame marked as written.
        if self._written[t] != 0:
            self._written[t] = 0
        self._positions[t] = pos
        self._valid[t] = counts
        self._written[t] = 1

    def close(self) -> bool:
        """Commit: mark the store complete if every frame is written. Returns that flag.

        Raises :class:`IncompleteStoreError` when frames are missing, unless the
        writer was made with ``partial=True``.
        """
        if self._closed:
            return bool(self._group.attrs.get("complete", False))
        self._closed = True
        missing = self.missing_frames
        complete = missing.size == 0
        if complete:
            self._group.attrs["complete"] = True
        elif not self.partial:
            raise IncompleteStoreError(self.path, missing)
        return complete

    def __enter__(self) -> DynamicStrandsWriter:
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            # Leave the store resumable and unmarked; the exception propagates.
            self._closed = True
        return False


def write_dynamic_strands(path, strands: DynamicStrands, attrs: dict | None = None,
                          overwrite: bool = False, **writer_kwargs) -> None:
    """Write a :class:`DynamicStrands` to a zarr store frame by frame.

    ``strands.positions`` may itself be lazy (zarr, memmap): only one frame is in memory
    at a time. Extra keyword arguments go to :class:`DynamicStrandsWriter`.
    """
    t, n, k = strands.num_frames, strands.num_strands, strands.points_per_strand
    with DynamicStrandsWriter(path, t, n, k, strands.roots, strands.fps, attrs,
                              overwrite=overwrite, **writer_kwargs) as w:
        for f in range(t):
            w.write_frame(f, strands.positions[f], strands.valid[f])


def partial_store_path(path) -> Path:
    """Where a store meant for ``path`` is written until it is complete:
    ``.<name>.partial`` beside it (see :func:`commit_store`)."""
    path = Path(path)
    return path.with_name(f".{path.name}.partial")


def commit_store(partial, path) -> Path:
    """Move a complete store written at ``partial`` into place at ``path``.

    The store is written away from its final name (:func:`partial_store_path`) and renamed
    only once its writer closed it complete, so ``path`` either does not exist or holds a
    complete store: a run killed at any moment (``SIGKILL``) never leaves one there that
    looks finished. An older store at ``path`` is moved aside first and removed after the
    rename.

    Raises
    ------
    IncompleteStoreError
        When ``partial`` is not complete (nothing is moved).
    """
    partial, path = Path(partial), Path(path)
    g = _open_group(partial, mode="r")
    if not g.attrs.get("complete", False):
        raise IncompleteStoreError(partial, np.flatnonzero(g["written"][...] == 0))
    old = path.with_name(f".{path.name}.old")
    if old.exists():
        shutil.rmtree(old)
    if path.exists():
        os.replace(path, old)
    os.replace(partial, path)
    _fsync_dir(path.parent)
    if old.exists():
        shutil.rmtree(old)
    return path


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _open_group(path, mode="r"):
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such dynamic-strands store")
    try:
        g = zarr.open_group(str(path), mode=mode)
    except Exception as e:  # zarr raises several types for a non-group directory
        raise ValueError(f"{path}: not a zarr group ({type(e).__name__}: {e})") from e
    if g.attrs.get("format") != FORMAT:
        raise ValueError(f"{path}: not a dynamic-strands store (format "
                         f"{g.attrs.get('format')!r}, expected {FORMAT!r})")
    missing = [a for a in ("positions", "valid", "roots", "written") if a not in g]
    if missing:
        raise ValueError(f"{path}: dynamic-strands store lacks array(s) {missing}")
    return g


def open_dynamic_strands(path, allow_incomplete: bool = False) -> DynamicStrands:
    """Open a store written by :class:`DynamicStrandsWriter`, lazily.

    Returns
    -------
    DynamicStrands whose ``positions`` is the zarr array ``(T, N, K, 3)`` (slicing reads
    only the chunks asked for; ``np.asarray(ds.positions[t])`` for frame ``t``),
    ``roots (N, 3)`` and ``valid (T, N)`` in memory, and ``fps``. ``ds.attrs`` (set on
    the returned object) holds the user attrs.

    Raises
    ------
    IncompleteStoreError
        If the writer did not finish; the message lists the missing frames. With
        ``allow_incomplete=True`` the store opens anyway, missing frames read as NaN
        with ``valid = 0``.
    """
    g = _open_group(path, mode="r")
    if not g.attrs.get("complete", False):
        missing = np.flatnonzero(g["written"][...] == 0)
        if not allow_incomplete:
            raise IncompleteStoreError(path, missing)
    valid = g["valid"][...]
    ds = DynamicStrands(positions=g["positions"], roots=g["roots"][...], valid=valid,
                        fps=float(g.attrs["fps"]))
    ds.attrs = dict(g.attrs.get("attrs", {}))
    return ds


def save_npz(path, strands: DynamicStrands) -> None:
    """Save a small :class:`DynamicStrands` as ``.npz`` (``positions, roots, valid, fps``).

    Everything is loaded into memory; use the zarr store for long sequences. The file is
    written exactly at ``path`` (no ``.npz`` appended) via a temporary file, so an
    interrupted save leaves no truncated file.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.partial")
    try:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, positions=np.asarray(strands.positions, dtype=np.float32),
                                roots=strands.roots, valid=strands.valid,
                                fps=np.float64(strands.fps))
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def load_npz(path) -> DynamicStrands:
    """Load a :class:`DynamicStrands` saved by :func:`save_npz`."""
    path = Path(path)
    try:
        z = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such file") from None
    except Exception as e:
        raise ValueError(f"{path}: not a readable .npz file ({e})") from e
    with z:
        missing = [key for key in ("positions", "roots", "fps") if key not in z.files]
        if missing:
            raise ValueError(f"{path}: dynamic-strands .npz lacks {missing} (has "
                             f"{z.files}); expected keys positions, roots, valid, fps "
                             f"as written by save_npz")
        try:
            return DynamicStrands(positions=z["positions"].astype(np.float32),
                                  roots=z["roots"],
                                  valid=z["valid"] if "valid" in z.files else None,
                                  fps=float(z["fps"]))
        except ValueError as e:
            raise ValueError(f"{path}: inconsistent arrays ({e})") from e
