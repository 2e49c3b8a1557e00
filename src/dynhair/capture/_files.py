"""Atomic file writing shared by the capture writers.

Every writer in :mod:`dynhair.capture` goes through :func:`atomic_write`: the data is
written to a temporary name in the destination folder and moved over the target with
``os.replace``, so a reader never sees a half-written file and an interrupted writer
leaves the old file intact.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO


@contextmanager
def atomic_write(path, mode: str = "w") -> Iterator[IO]:
    """Open a temporary file next to ``path``; on success move it over ``path``.

    Parameters
    ----------
    path : str or Path
        Destination. Its parent folder is created if missing.
    mode : {"w", "wb"}
        Text (UTF-8, ``\\n`` newlines) or binary.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> with atomic_write(d / "a.txt") as f:
    ...     _ = f.write("hello")
    >>> (d / "a.txt").read_text()
    'hello'
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # Keep the real suffix last so tools that sniff by extension still work on the temp file.
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")
    kwargs = {"encoding": "utf-8", "newline": "\n"} if "b" not in mode else {}
    f = open(tmp, mode, **kwargs)
    try:
        yield f
        f.flush()
        os.fsync(f.fileno())
        f.close()
        os.replace(tmp, path)
    except BaseException:
        f.close()
        tmp.unlink(missing_ok=True)
        raise


def write_json(path, obj, indent: int | None = 1) -> Path:
    """Write ``obj`` as JSON atomically; returns the path."""
    with atomic_write(path) as f:
        json.dump(obj, f, indent=indent)
        f.write("\n")
    return Path(path)
