"""On-disk cache of stage items: capture fingerprint, atomic commit, done-markers.

Layout of one stage folder ``RUN/<stage>/``::

    <item>/                 the item's files, as written by the stage function
    <item>/.done.json       done-marker: stage key, inputs hash, content hash, timings (written last)
    <item>.error.txt        full traceback of the last failure of that item (if any)
    .tmp-<item>-<uuid>/     an item being written (removed on the next run if stale)
    manifest.json           summary of the stage (see :mod:`dynhair.pipeline.runner`)

An item is *done* exactly when its marker exists, names the stage's current
key and the current inputs hash (:func:`inputs_hash`: the content hashes of
the upstream items it depends on), and its files have the recorded sizes. The
content hash covers the item's files only; timings live in the marker's
``"timing"`` and in the manifest, never in hashed files, so identical runs give
identical hashes. The commit order makes that safe against a crash or ``SIGKILL`` at any
point: the function writes into ``.tmp-*``; its files are fsync'd; the folder
is renamed into place with :func:`os.replace`; the marker is written to a
temporary name, fsync'd and renamed last. A crash before the marker leaves an
item without one, which the next run recomputes.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import uuid
from pathlib import Path

from dynhair.capture.index import CaptureIndex, capture_json_path, read_capture_index

__all__ = [
    "CaptureIndex",
    "MARKER_NAME",
    "capture_fingerprint",
    "commit_item",
    "content_hash",
    "inputs_hash",
    "new_tmp_dir",
    "read_capture_index",
    "read_marker",
    "remove_tree",
]

MARKER_NAME = ".done.json"
TMP_PREFIX = ".tmp-"
_HASH_CHUNK = 1 << 20


def capture_fingerprint(capture_path: str | os.PathLike) -> str:
    """Cheap fingerprint of a capture: capture.json content + every file's size and mtime.

    Reads only ``capture.json``; the other files are ``stat``-ed, not read
    (about 50 ms for 25k frame images). Touching or copying files changes it,
    which re-runs the pipeline: cheap and safe rather than exact.

    Returns
    -------
    str
        sha256 hex digest.
    """
    cj = capture_json_path(capture_path)
    h = hashlib.sha256(cj.read_bytes())
    root = cj.parent
    entries = []
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        for fn in filenames:
            if fn.startswith("."):
                continue
            p = os.path.join(dirpath, fn)
            st = os.stat(p)
            entries.append(f"{os.path.relpath(p, root)}\0{st.st_size}\0{st.st_mtime_ns}")
    h.update("\n".join(sorted(entries)).encode())
    return h.hexdigest()


def _item_files(folder: Path) -> list[Path]:
    """Files under ``folder`` (recursively), sorted, excluding the marker."""
    files = [p for p in folder.rglob("*") if p.is_file() and not p.name.startswith(MARKER_NAME)]
    return sorted(files, key=lambda p: p.relative_to(folder).as_posix())


def content_hash(folder: Path) -> tuple[str, dict[str, int]]:
    """sha256 over the relative paths and bytes of every file in an item folder.

    Returns
    -------
    digest : str
        sha256 hex digest (same bytes → same digest, whatever the executor).
    sizes : dict of str to int
        Relative path → size in bytes.
    """
    h = hashlib.sha256()
    sizes: dict[str, int] = {}
    for p in _item_files(folder):
        rel = p.relative_to(folder).as_posix()
        fh = hashlib.sha256()
        with open(p, "rb") as f:
            while chunk := f.read(_HASH_CHUNK):
                fh.update(chunk)
        h.update(f"{rel}\0{fh.hexdigest()}\n".encode())
        sizes[rel] = p.stat().st_size
    return h.hexdigest(), sizes


def inputs_hash(entries) -> str:
    """sha256 over ``(stage, item name, content hash)`` of the upstream items an item reads.

    Parameters
    ----------
    entries : iterable of (str, str, str)
        One triple per upstream item the item depends on (any order).

    Returns
    -------
    str
        sha256 hex digest; the same inputs give the same digest in any order.

    Examples
    --------
    >>> inputs_hash([("a", "f000001", "x"), ("a", "f000000", "y")]) == inputs_hash(
    ...     [("a", "f000000", "y"), ("a", "f000001", "x")])
    True
    """
    h = hashlib.sha256()
    for stage, item, digest in sorted(entries):
        h.update(f"{stage}\0{item}\0{digest}\n".encode())
    return h.hexdigest()


def _fsync_path(path: Path, directory: bool = False) -> None:
    fd = os.open(path, os.O_RDONLY | (os.O_DIRECTORY if directory else 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def new_tmp_dir(stage_dir: Path, item_name: str) -> Path:
    """Create ``stage_dir/.tmp-<item>-<uuid>/`` and return it."""
    tmp = stage_dir / f"{TMP_PREFIX}{item_name}-{uuid.uuid4().hex[:12]}"
    tmp.mkdir(parents=True)
    return tmp


def remove_tree(path: Path) -> None:
    """Remove a file or folder if it exists (renamed aside first, so a crash leaves only ``.tmp-*``)."""
    if not os.path.lexists(path):
        return
    if path.is_dir() and not path.is_symlink():
        aside = path.parent / f"{TMP_PREFIX}old-{path.name}-{uuid.uuid4().hex[:12]}"
        os.replace(path, aside)
        shutil.rmtree(aside, ignore_errors=True)
    else:
        path.unlink()


def commit_item(tmp: Path, final: Path, marker: dict) -> dict:
    """Move a finished item into place and write its done-marker last.

    Parameters
    ----------
    tmp : Path
        ``.tmp-*`` folder the stage function wrote.
    final : Path
        ``RUN/<stage>/<item>/``; replaced if it exists.
    marker : dict
        JSON-able fields for the marker (at least ``"key"``); ``"content_hash"``
        and ``"files"`` are added here.

    Returns
    -------
    dict
        The marker as written.
    """
    for p in _item_files(tmp):
        _fsync_path(p)
    digest, sizes = content_hash(tmp)
    marker = {**marker, "content_hash": digest, "files": sizes}
    remove_tree(final)
    os.replace(tmp, final)
    _fsync_path(final.parent, directory=True)
    marker_tmp = final / f"{MARKER_NAME}.{uuid.uuid4().hex[:8]}.tmp"
    with open(marker_tmp, "w") as f:
        json.dump(marker, f, indent=1, sort_keys=True)
        f.flush()
        os.fsync(f.fileno())
    os.replace(marker_tmp, final / MARKER_NAME)
    _fsync_path(final, directory=True)
    return marker


def read_marker(item_dir: Path) -> dict | None:
    """The item's done-marker, or ``None`` if absent or unreadable."""
    try:
        with open(item_dir / MARKER_NAME) as f:
            marker = json.load(f)
    except (OSError, json.JSONDecodeError):
        return None
    return marker if isinstance(marker, dict) else None
