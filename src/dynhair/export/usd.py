"""Animated strands as time-sampled USD ``BasisCurves`` (usd-core), read and write.

One file holds the whole animation: a ``/hair`` Xform (the default prim) with a
``/hair/strands`` BasisCurves whose ``points`` (and ``extent``) carry one time sample per
frame at time code ``start_frame + t``. For :class:`~dynhair.strands.DynamicStrands`
curve ``i`` is strand ``i`` in every frame and ``curveVertexCounts`` is set once —
unless strands are trimmed, then the counts are time-sampled too. An iterable of
:class:`~dynhair.strands.StrandSet` (per-frame topology) always time-samples the counts.

usd-core's defaults are centimetres, 24 fps, Y up and cubic curves, so every one of
``metersPerUnit``, ``upAxis``, ``timeCodesPerSecond``, ``framesPerSecond``,
``startTimeCode``/``endTimeCode``, ``type``, ``wrap`` and ``widths`` is written.

Memory: ``.usdc``/``.usd`` (binary crate) layers are saved every ``flush_bytes`` of new
samples; usd-core appends to the crate file and pages saved samples out, so a long
sequence needs about ``flush_bytes`` of memory, not the whole animation. ``.usda`` (text)
is built in memory and written once — use it only for small files.

Examples
--------
>>> import numpy as np, tempfile, os
>>> from dynhair.strands import DynamicStrands
>>> rng = np.random.default_rng(0)
>>> ds = DynamicStrands(rng.standard_normal((3, 4, 5, 3)).astype(np.float32),
...                     roots=np.zeros((4, 3)), fps=120)
>>> path = os.path.join(tempfile.mkdtemp(), "hair.usdc")
>>> write_usd_curves(path, ds)
>>> frames, info = read_usd_curves(path)
>>> len(frames), info["num_curves"], info["fps"], info["up_axis"], info["time_codes"]
(3, 4, 120.0, 'Z', [0.0, 1.0, 2.0])
>>> bool(np.allclose(frames[1].points, ds.positions[1].reshape(-1, 3)))
True
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from ..strands import DynamicStrands, StrandSet

__all__ = ["write_usd_curves", "read_usd_curves"]

_CUBIC_BASES = ("catmullRom", "bspline", "bezier")


def _pxr():
    try:
        from pxr import Sdf, Usd, UsdGeom, Vt
    except ImportError as e:  # pragma: no cover - usd-core is a pinned dependency
        raise ImportError("USD export needs usd-core (pip install usd-core)") from e
    return Sdf, Usd, UsdGeom, Vt


def _dynamic_frames(ds: DynamicStrands, min_vertices: int):
    """Yield (points (P, 3), counts (N,) or None when untrimmed, vertex index (P,) into
    the strand's K points or None) per frame, reading one frame at a time."""
    t_count, n, k = ds.num_frames, ds.num_strands, ds.points_per_strand
    trimmed = bool(np.any(ds.valid != k))
    for t in range(t_count):
        pos = np.asarray(ds.positions[t], dtype=np.float32)
        if not trimmed:
            yield pos.reshape(-1, 3), None, None
            continue
        valid = ds.valid[t].astype(np.int64)
        # Curves shorter than the type allows keep their identity as degenerate curves:
        # the last real point (the root when nothing is valid) repeated.
        counts = np.maximum(valid, min_vertices)
        offsets = np.concatenate([[0], np.cumsum(counts)])
        local = np.arange(offsets[-1]) - np.repeat(offsets[:-1], counts)
        local = np.minimum(local, np.repeat(np.maximum(valid - 1, 0), counts))
        strand = np.repeat(np.arange(n), counts)
        yield pos[strand, local], counts, local


def _strandset_frames(frames: Iterable[StrandSet], min_vertices: int, path):
    for t, s in enumerate(frames):
        if not isinstance(s, StrandSet):
            raise TypeError(f"{path}: frame {t} is a {type(s).__name__}, expected StrandSet")
        counts = s.counts
        if np.any(counts < min_vertices):
            bad = np.flatnonzero(counts < min_vertices)[:5]
            raise ValueError(f"{path}: frame {t}: strand(s) {bad.tolist()} have "
                             f"{counts[bad].tolist()} points; these curves need >= "
                             f"{min_vertices}")
        yield s.points, counts, None


def write_usd_curves(path, frames, fps: float = 120.0, widths=7e-5, up_axis: str = "Z",
                     meters_per_unit: float = 1.0, curve_type: str = "linear",
                     start_frame: int = 0, *, basis: str = "catmullRom",
                     prim_path: str = "/hair/strands", flush_bytes: int = 256 << 20) -> None:
    """Write an animation of strands as one USD file of time-sampled BasisCurves.

    Parameters
    ----------
    path : str or Path, ``.usdc``/``.usd`` (binary) or ``.usda`` (text).
    frames : DynamicStrands (constant topology; ``positions`` may be lazy, read one frame
        at a time; ``fps`` is taken from it) or an iterable of StrandSet, one per frame.
        Points in world metres.
    fps : float, frames per second when ``frames`` is an iterable.
    widths : float or (K,) float, strand diameter in metres; a scalar is one
        ``constant`` width, a (K,) root-to-tip profile (DynamicStrands only) becomes
        ``vertex`` widths.
    up_axis : "Y" or "Z", declares which world axis is up (points are not rotated).
    meters_per_unit : float, the stage unit; points and widths are converted to it
        (e.g. 0.01 writes centimetres).
    curve_type : "linear" or "cubic" (then ``basis``: catmullRom, bspline or bezier).
    start_frame : int, time code of frame 0.
    prim_path : str, the BasisCurves prim; its parent becomes the default prim.
    flush_bytes : int, save a binary layer after this many bytes of new samples.

    Notes
    -----
    Trimmed strands (``valid < K``) get per-frame counts; a strand with fewer valid points
    than the curve type needs (2 linear, 4 cubic) is written as a degenerate curve (its
    last valid point repeated) so curve ``i`` stays strand ``i``.
    """
    _pxr()  # fail early without usd-core
    path = Path(path)
    if up_axis not in ("Y", "Z"):
        raise ValueError(f"{path}: up_axis must be 'Y' or 'Z', got {up_axis!r}")
    if curve_type not in ("linear", "cubic"):
        raise ValueError(f"{path}: curve_type must be 'linear' or 'cubic', got {curve_type!r}")
    if curve_type == "cubic" and basis not in _CUBIC_BASES:
        raise ValueError(f"{path}: basis must be one of {_CUBIC_BASES}, got {basis!r}")
    if not meters_per_unit > 0:
        raise ValueError(f"{path}: meters_per_unit must be > 0, got {meters_per_unit}")
    min_vertices = 2 if curve_type == "linear" else 4
    scale = np.float32(1.0 / meters_per_unit)
    widths = np.asarray(widths, dtype=np.float32) * scale
    dynamic = isinstance(frames, DynamicStrands)
    if dynamic:
        fps = frames.fps
        if widths.ndim == 1 and widths.shape != (frames.points_per_strand,):
            raise ValueError(f"{path}: widths must be a scalar or (K,) = "
                             f"({frames.points_per_strand},), got {widths.shape}")
        if frames.points_per_strand < min_vertices:
            raise ValueError(f"{path}: {curve_type} curves need >= {min_vertices} points per "
                             f"strand, the strands have {frames.points_per_strand}")
        source = _dynamic_frames(frames, min_vertices)
    else:
        if widths.ndim != 0:
            raise ValueError(f"{path}: per-vertex widths need DynamicStrands; for StrandSet "
                             f"frames give one diameter")
        source = _strandset_frames(frames, min_vertices, path)
    if not fps > 0:
        raise ValueError(f"{path}: fps must be > 0, got {fps}")

    path.parent.mkdir(parents=True, exist_ok=True)
    # Write under a temporary name and rename at the end, so an interrupted export
    # never leaves a truncated file under the final name.
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.partial{path.suffix}")
    try:
        _write_layer(path, tmp, source, frames if dynamic else None, fps, widths, up_axis,
                     meters_per_unit, curve_type, basis, start_frame, prim_path,
                     flush_bytes, scale)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _write_layer(path, tmp, source, dynamic, fps, widths, up_axis, meters_per_unit, curve_type,
                 basis, start_frame, prim_path, flush_bytes, scale):
    """Stream ``source`` frames into a new layer at ``tmp`` (messages name ``path``)."""
    Sdf, Usd, UsdGeom, Vt = _pxr()
    layer = Sdf.Layer.CreateNew(str(tmp))
    if layer is None:
        raise OSError(f"{path}: usd-core could not create a layer (extension must be "
                      f".usd, .usdc or .usda)")
    binary = layer.GetFileFormat().formatId != "usda"
    stage = Usd.Stage.Open(layer)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z if up_axis == "Z" else UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, float(meters_per_unit))
    stage.SetTimeCodesPerSecond(float(fps))
    stage.SetFramesPerSecond(float(fps))
    parent = Sdf.Path(prim_path).GetParentPath()
    root = UsdGeom.Xform.Define(stage, parent)
    stage.SetDefaultPrim(root.GetPrim())
    curves = UsdGeom.BasisCurves.Define(stage, prim_path)
    curves.CreateTypeAttr(UsdGeom.Tokens.linear if curve_type == "linear"
                          else UsdGeom.Tokens.cubic)
    if curve_type == "cubic":
        curves.CreateBasisAttr(basis)
    curves.CreateWrapAttr(UsdGeom.Tokens.nonperiodic)
    points_attr = curves.CreatePointsAttr()
    counts_attr = curves.CreateCurveVertexCountsAttr()
    widths_attr = curves.CreateWidthsAttr()
    extent_attr = curves.CreateExtentAttr()
    vertex_widths = widths.ndim == 1
    curves.SetWidthsInterpolation(UsdGeom.Tokens.vertex if vertex_widths
                                  else UsdGeom.Tokens.constant)
    if not vertex_widths:
        widths_attr.Set(Vt.FloatArray([float(widths)]))
    half_width = float(widths.max()) / 2 if widths.size else 0.0

    pending = 0
    t = -1
    for t, (points, counts, local) in enumerate(source):
        time = Usd.TimeCode(start_frame + t)
        pts = np.ascontiguousarray(points * scale, dtype=np.float32)
        points_attr.Set(Vt.Vec3fArray.FromNumpy(pts), time)
        if counts is None and t == 0:  # constant topology: counts (and widths) once
            n, k = dynamic.num_strands, dynamic.points_per_strand
            counts_attr.Set(Vt.IntArray.FromNumpy(np.full(n, k, dtype=np.int32)))
            if vertex_widths:
                widths_attr.Set(Vt.FloatArray.FromNumpy(np.tile(widths, n)))
        elif counts is not None:
            counts_attr.Set(Vt.IntArray.FromNumpy(counts.astype(np.int32)), time)
            if vertex_widths:
                widths_attr.Set(Vt.FloatArray.FromNumpy(widths[local]), time)
        if len(pts):
            lo, hi = pts.min(axis=0) - half_width, pts.max(axis=0) + half_width
        else:
            lo = hi = np.zeros(3, np.float32)
        extent_attr.Set(Vt.Vec3fArray.FromNumpy(np.stack([lo, hi]).astype(np.float32)), time)
        pending += pts.nbytes
        if binary and pending >= flush_bytes:
            layer.Save()  # appends to the crate file; saved samples stop using memory
            pending = 0
    if t < 0:
        raise ValueError(f"{path}: no frames to write")
    stage.SetStartTimeCode(float(start_frame))
    stage.SetEndTimeCode(float(start_frame + t))
    layer.Save()


def read_usd_curves(path, prim_path: str | None = None) -> tuple[list[StrandSet], dict]:
    """Read BasisCurves from a USD file, one StrandSet per time sample.

    Parameters
    ----------
    path : str or Path.
    prim_path : str, optional, the BasisCurves prim (default: the first one found).

    Returns
    -------
    frames : list of StrandSet, points in world metres (the prim's transform and the
        stage's ``metersPerUnit`` applied), one per time code (one StrandSet for a file
        without time samples).
    info : dict with ``fps`` (timeCodesPerSecond), ``frames_per_second``, ``up_axis``,
        ``meters_per_unit``, ``num_curves`` (in the first sample), ``time_codes`` (list of
        float), ``start_time_code``, ``end_time_code``, ``curve_type``, ``basis`` (None
        unless authored), ``wrap``, ``widths`` (first sample, metres),
        ``widths_interpolation`` and ``prim_path``.
    """
    _, Usd, UsdGeom, _ = _pxr()
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file")
    try:
        stage = Usd.Stage.Open(str(path))
    except Exception as e:  # pxr raises Tf.ErrorException for corrupt files
        raise ValueError(f"{path}: not a readable USD file ({str(e).strip()[:200]})") from e
    if stage is None:
        raise ValueError(f"{path}: not a readable USD file")
    if prim_path is None:
        prim = next((p for p in stage.Traverse() if p.IsA(UsdGeom.BasisCurves)), None)
        if prim is None:
            raise ValueError(f"{path}: no BasisCurves prim in the file")
    else:
        prim = stage.GetPrimAtPath(prim_path)
        if not prim or not prim.IsA(UsdGeom.BasisCurves):
            raise ValueError(f"{path}: {prim_path} is not a BasisCurves prim")
    curves = UsdGeom.BasisCurves(prim)
    mpu = float(UsdGeom.GetStageMetersPerUnit(stage))
    points_attr, counts_attr = curves.GetPointsAttr(), curves.GetCurveVertexCountsAttr()
    times = sorted(set(points_attr.GetTimeSamples()) | set(counts_attr.GetTimeSamples()))
    codes = [Usd.TimeCode(t) for t in times] or [Usd.TimeCode.Default()]
    cache = UsdGeom.XformCache()
    frames = []
    for code in codes:
        pts = np.asarray(points_attr.Get(code) or [], dtype=np.float64).reshape(-1, 3)
        counts = np.asarray(counts_attr.Get(code) or [], dtype=np.int64)
        if counts.sum() != len(pts):
            raise ValueError(f"{path}: {prim.GetPath()} at time {code.GetValue()}: "
                             f"curveVertexCounts sum to {counts.sum()} but there are "
                             f"{len(pts)} points")
        cache.SetTime(code)
        m = np.array(cache.GetLocalToWorldTransform(prim), dtype=np.float64)
        if not np.allclose(m, np.eye(4)):  # USD matrices act on row vectors
            pts = pts @ m[:3, :3] + m[3, :3]
        frames.append(StrandSet((pts * mpu).astype(np.float32),
                                np.concatenate([[0], np.cumsum(counts)])))
    w = curves.GetWidthsAttr().Get(codes[0])
    info = {
        "fps": float(stage.GetTimeCodesPerSecond()),
        "frames_per_second": float(stage.GetFramesPerSecond()),
        "up_axis": str(UsdGeom.GetStageUpAxis(stage)),
        "meters_per_unit": mpu,
        "num_curves": frames[0].num_strands,
        "time_codes": [float(t) for t in times],
        "start_time_code": float(stage.GetStartTimeCode()),
        "end_time_code": float(stage.GetEndTimeCode()),
        "curve_type": str(curves.GetTypeAttr().Get()),
        "basis": (str(curves.GetBasisAttr().Get())
                  if curves.GetBasisAttr().HasAuthoredValue() else None),
        "wrap": str(curves.GetWrapAttr().Get()),
        "widths": (np.asarray(w, dtype=np.float32) * np.float32(mpu)) if w else None,
        "widths_interpolation": str(curves.GetWidthsInterpolation()),
        "prim_path": str(prim.GetPath()),
    }
    return frames, info
