"""What ``dynhair export`` reads and where it writes: any dynamic-strands source the project
writes or holds, and output paths checked before anything is written.

Sources (:func:`open_strands`):

=====================================  ==================================================
``RUN/…/strands.zarr``                 a dynamic-strands store (``dynhair-dynamic-strands/1``)
any zarr store                         an array ``(T, N, K, 3)``, or a group holding one as
                                       ``positions`` or ``strands`` (``roots``, ``valid``
                                       and an ``fps`` attribute used when present)
``seq.npz`` (``save_npz``)             ``positions, roots, valid, fps``
``capture/gt/strands.npz``             a synthetic capture's ground truth: ``strands``
                                       ``(T, N, K, 3)``; roots from ``gt/rest_strands.npz``
                                       when it matches, else each strand's first point in
                                       frame 0; fps from the capture's ``capture.json``
``strands.npy``                        ``(T, N, K, 3)``, memory-mapped
a capture folder                       its ground truth, as above
=====================================  ==================================================

Outputs (:func:`resolve_output`): one file (``.usd/.usda/.usdc``, ``.npz``), one store
(``.zarr``), or one file per frame (``.hair``, ``.data``, ``.ply``) named by a ``%04d`` /
``{frame:04d}`` pattern or put in a folder as ``0000.hair, 0001.hair, …``. Missing parent
folders are not created silently: only the last folder of a per-frame output is made.

Examples
--------
>>> import numpy as np, tempfile, pathlib
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> np.savez(d / "strands.npz", strands=np.zeros((3, 4, 5, 3), np.float32))
>>> ds, kind = open_strands(d / "strands.npz", fps=30)
>>> ds.positions.shape, ds.fps, kind
((3, 4, 5, 3), 30.0, 'ground-truth strands')
>>> target, fmt = resolve_output(d / "frames", "hair", num_frames=3)
>>> target.name, fmt
('%04d.hair', 'hair')
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from ..strands import DynamicStrands

__all__ = ["EXPORT_FORMATS", "PER_FRAME", "ExportPathError", "open_strands", "resolve_output",
           "describe_export"]

#: output suffix → format name
EXPORT_FORMATS = {".usd": "usd", ".usda": "usd", ".usdc": "usd", ".hair": "hair", ".data": "data",
                  ".ply": "ply", ".npz": "npz", ".zarr": "zarr"}
#: formats written one file per frame, and the suffix used inside a folder
PER_FRAME = {"hair": ".hair", "data": ".data", "ply": ".ply"}
_NAMES = {"usd": "USD BasisCurves", "hair": "cyHair .hair", "data": "USC .data", "ply": "PLY",
          "npz": "dynamic-strands .npz", "zarr": "dynamic-strands zarr store"}


class ExportPathError(ValueError):
    """An export source or target that cannot be used as given (the message says why and
    what to do)."""


def _capture_fps(src: Path) -> float | None:
    """fps from the ``capture.json`` of the capture ``src`` belongs to (its folder or the
    one above, as for ``capture/gt/strands.npz``)."""
    for folder in (src.parent, src.parent.parent):
        doc = folder / "capture.json"
        if doc.is_file():
            try:
                fps = json.loads(doc.read_text(encoding="utf-8")).get("fps")
            except (OSError, ValueError, AttributeError):
                return None
            return float(fps) if isinstance(fps, (int, float)) and fps > 0 else None
    return None


def _rest_roots(src: Path, num_strands: int) -> np.ndarray | None:
    """Head-coordinate roots of a synthetic capture (``gt/rest_strands.npz``), if they match."""
    rest = src.parent / "rest_strands.npz"
    if not rest.is_file():
        return None
    try:
        with np.load(rest) as z:
            roots = np.asarray(z["roots"], np.float32)
    except (OSError, KeyError, ValueError):
        return None
    return roots if roots.shape == (num_strands, 3) else None


def _check_positions(src: Path, shape) -> None:
    if len(shape) != 4 or shape[3] != 3:
        raise ExportPathError(f"{src}: strands must be (T, N, K, 3) (frames, strands, points, xyz), "
                              f"got shape {tuple(shape)}")


def _from_array(src: Path, positions, roots, valid, fps, fps_given, kind: str):
    _check_positions(src, positions.shape)
    if fps_given is not None:
        fps = fps_given
    if fps is None:
        fps = _capture_fps(src)
    if fps is None:
        raise ExportPathError(f"{src}: no frame rate stored with these strands and no capture.json "
                              "beside them; pass --fps (e.g. --fps 120)")
    if roots is None:
        roots = _rest_roots(src, positions.shape[1])
    if roots is None:
        roots = np.asarray(positions[0, :, 0], np.float32)  # each strand's first point
    return DynamicStrands(positions=positions, roots=roots, valid=valid, fps=float(fps)), kind


def _open_zarr(src: Path, fps):
    import zarr

    from .store import FORMAT, open_dynamic_strands

    try:
        node = zarr.open(str(src), mode="r")
    except Exception as e:  # zarr raises several types for a folder that is no store
        raise ExportPathError(f"{src}: not a zarr store ({type(e).__name__}); give a .zarr "
                              "store, an .npz file or a capture folder") from None
    if hasattr(node, "attrs") and node.attrs.get("format") == FORMAT:
        ds = open_dynamic_strands(src)
        if fps is not None:
            ds.fps = float(fps)
        return ds, "dynamic strands"
    if hasattr(node, "array_keys"):  # a group
        keys = set(node.array_keys())
        name = next((k for k in ("positions", "strands") if k in keys), None)
        if name is None:
            raise ExportPathError(f"{src}: the zarr group holds no 'positions' or 'strands' array "
                                  f"(it has {sorted(keys) or 'none'})")
        roots = node["roots"][...] if "roots" in keys else None
        valid = node["valid"][...] if "valid" in keys else None
        stored = node.attrs.get("fps")
        return _from_array(src, node[name], roots, valid, stored, fps, "zarr strands")
    return _from_array(src, node, None, None, node.attrs.get("fps"), fps, "zarr strands")


def open_strands(src, fps: float | None = None) -> tuple[DynamicStrands, str]:
    """Open dynamic strands from any source ``dynhair export`` accepts (table above).

    Parameters
    ----------
    src : str or Path, a zarr store, ``.npz``, ``.npy`` or capture folder.
    fps : float, optional, frames per second; overrides the stored one, and is needed for
        bare arrays without a ``capture.json`` beside them.

    Returns
    -------
    (DynamicStrands, str) : the strands (zarr and ``.npy`` positions stay lazy: one frame
        is read at a time) and what kind of source it was, for messages.

    Raises
    ------
    FileNotFoundError
        ``src`` does not exist.
    ExportPathError
        ``src`` is not a strand source: "not an npz file", the wrong shape, no fps, …
    """
    from .store import load_npz

    src = Path(src)
    if not src.exists():
        raise FileNotFoundError(f"{src}: no such file or folder")
    if src.is_dir():
        if (src / "capture.json").is_file() and src.suffix.lower() != ".zarr":
            from ..capture.format import open_ground_truth

            doc = json.loads((src / "capture.json").read_text(encoding="utf-8"))
            gt = doc.get("ground_truth") if isinstance(doc, dict) else None
            if not isinstance(gt, str) or not (src / gt).is_file():
                raise ExportPathError(f"{src}: a capture folder without ground truth; export a "
                                      "run's strands store (RUN/…/*.zarr) instead")
            positions = open_ground_truth(src / gt)
            return _from_array(src / gt, positions, None, None, None, fps, "ground-truth strands")
        return _open_zarr(src, fps)
    suffix = src.suffix.lower()
    if suffix == ".npz":
        if not zipfile.is_zipfile(src):
            raise ExportPathError(f"{src}: not an npz file (numpy .npz files are zip archives); "
                                  "give the strands file written by dynhair")
        with np.load(src, allow_pickle=False) as z:
            files = set(z.files)
            if {"positions", "roots", "fps"} <= files:
                kind = "dynamic strands"
            elif "strands" in files:
                positions = np.asarray(z["strands"], np.float32)
                return _from_array(src, positions, None, None, None, fps, "ground-truth strands")
            else:
                raise ExportPathError(
                    f"{src}: an npz file without strands (it has {sorted(files)}); expected "
                    "'strands' (T, N, K, 3) as in a capture's gt/strands.npz, or positions, "
                    "roots, valid, fps as written by dynhair.export.save_npz")
        ds = load_npz(src)
        if fps is not None:
            ds.fps = float(fps)
        return ds, kind
    if suffix == ".npy":
        try:
            positions = np.load(src, mmap_mode="r", allow_pickle=False)
        except ValueError as e:
            raise ExportPathError(f"{src}: not a .npy array ({e})") from None
        return _from_array(src, positions, None, None, None, fps, "strands array")
    raise ExportPathError(f"{src}: cannot read strands from a {suffix or 'suffix-less'} file; give "
                          "a .zarr store, an .npz (dynamic strands or a capture's gt/strands.npz), "
                          "a .npy array or a capture folder")


def _has_pattern(out: Path) -> bool:
    from . import frame_path

    try:
        frame_path(out, 0)
    except ValueError:
        return False
    return True


def resolve_output(out, fmt: str | None, num_frames: int) -> tuple[Path, str]:
    """Where an export goes, checked before writing: ``(path or pattern, format)``.

    Parameters
    ----------
    out : str or Path, a file (``hair.usdc``, ``seq.zarr``), a per-frame pattern
        (``frames/%04d.hair``) or, for per-frame formats, a folder (``frames/``).
    fmt : str, optional, one of :data:`EXPORT_FORMATS`' values; taken from ``out``'s suffix
        when None.
    num_frames : int, T of the strands to write.

    Returns
    -------
    (Path, str) : the file, store or frame pattern to write, and the format.

    Raises
    ------
    ExportPathError
        Unknown extension or format; a single file named for the frames of a per-frame
        format; a missing parent folder (the fix says ``mkdir -p``). For per-frame output the
        last folder (the pattern's or the one named) is created when its parent exists.
    """
    out = Path(out)
    formats = sorted(set(EXPORT_FORMATS.values()))
    suffix = out.suffix.lower()
    if fmt is None:
        if suffix in EXPORT_FORMATS:
            fmt = EXPORT_FORMATS[suffix]
        else:
            raise ExportPathError(f"{out}: cannot tell the export format from "
                                  f"{suffix or 'a name without extension'!r}; end the name in one "
                                  f"of {' '.join(sorted(EXPORT_FORMATS))} or pass --format "
                                  f"({', '.join(formats)})")
    elif fmt not in formats:
        raise ExportPathError(f"--format {fmt!r}: use one of {', '.join(formats)}")
    if fmt in PER_FRAME:
        if _has_pattern(out):
            target = out
        elif out.is_dir() or suffix not in EXPORT_FORMATS:
            target = out / f"%04d{PER_FRAME[fmt]}"
        else:
            raise ExportPathError(
                f"{out}: {fmt} holds one frame per file and there are {num_frames} frame(s); give "
                f"a folder ({out.with_suffix('')}/) or a pattern ({out.with_suffix('')}_%04d{suffix})")
        from . import frame_path

        folder = frame_path(target, 0).parent
        if not folder.exists():
            if not folder.parent.is_dir():
                raise ExportPathError(f"{folder.parent}: no such folder; create it (mkdir -p "
                                      f"{folder.parent}) or write somewhere else")
            folder.mkdir()
        return target, fmt
    if not out.parent.is_dir():
        raise ExportPathError(f"{out.parent}: no such folder; create it (mkdir -p {out.parent}) "
                              "or write somewhere else")
    return out, fmt


def describe_export(written: list[Path], fmt: str, strands: DynamicStrands, kind: str,
                    width_m: float | None = None) -> str:
    """A short summary of an export: format, frames, strands, where.

    >>> ds = DynamicStrands(np.zeros((2, 3, 4, 3), np.float32), np.zeros((3, 3)), fps=30)
    >>> describe_export([Path("a/0000.ply"), Path("a/0001.ply")], "ply", ds, "dynamic strands")
    'wrote PLY: 2 frames × 3 strands × 4 points (dynamic strands, 30 fps) → 2 files a/0000.ply … a/0001.ply'
    """
    what = (f"{strands.num_frames} frames × {strands.num_strands} strands × "
            f"{strands.points_per_strand} points ({kind}, {strands.fps:g} fps")
    if width_m is not None and fmt in ("usd", "hair"):
        what += f", strands {width_m * 1e6:g} µm wide"
    what += ")"
    if len(written) == 1:
        where = str(written[0])
    else:
        where = f"{len(written)} files {written[0]} … {written[-1]}"
    return f"wrote {_NAMES.get(fmt, fmt)}: {what} → {where}"
