"""Pipeline stages of §3's oriented hair points: orientation maps, depth maps, fusion.

Thin adapters over :mod:`dynhair.static.depth` and :mod:`dynhair.static.fusion`. Outputs
under ``RUN/`` (item folder names are the pipeline's, :attr:`dynhair.pipeline.stage.Item.name`)::

    hair_orientation/<view>_f<frame>/orientation.npz   theta (H, W) float16 radians [0, pi),
                                                       confidence (H, W) float16 [0, 1]
    hair_depth/<view>_f<frame>/depth.npz               sparse depth map of the view:
        width, height, view (int), pixels (P,) int32 flat index y * W + x, depth (P,) float32
        camera z metres, points (P, 3) float32 world metres, direction (P, 3) float32 unit
        world, cost (P,) float32 [0, 1], tilt (P,) float32 radians; plus stats.json
    hair_points/f<frame>/points.npz                    :func:`dynhair.static.points.write_oriented_points`
                                                       (+ stats.json)

Masks come from the ``hair_masks`` stage, the head pose from ``head_tracking``.
"""

from __future__ import annotations

import json
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from dynhair.pipeline.stage import Item, Stage
from dynhair.stages.preprocess import load_head_track, load_mask
from dynhair.static.mvs import DepthMap, MVSParams

__all__ = ["HairOrientationConfig", "load_depth_map", "mvs_stages", "read_hair_points",
           "save_depth_map"]


@dataclass(frozen=True)
class HairOrientationConfig:
    """Orientation fields for the stereo: bank size, Chai refinement passes and the
    refinement's final smoothing in pixels (:func:`dynhair.orient.orientation_field`; the Gabor
    sigma, lambda are the paper's 2, 4 px). Smoothing 5 px rather than the field's 1.5 halves
    the median 2D orientation error on blender_dev (18.3° -> 7.9°) and cuts it on the rig
    (31.5° -> 22.2°) and standard (24.3° -> 21.9°); downstream see docs/hair_points.md."""

    n_orientations: int = 36
    refine_passes: int = 1
    smooth_sigma: float = 5.0


def save_depth_map(path, dm: DepthMap) -> Path:
    """Write a DepthMap sparsely (its valid pixels) to ``.npz`` (format in the module doc)."""
    ok = dm.valid.reshape(-1)
    flat = np.flatnonzero(ok).astype(np.int32)
    h, w = dm.depth.shape
    np.savez_compressed(Path(path), width=w, height=h, view=dm.view, pixels=flat,
                        depth=dm.depth.reshape(-1)[flat], points=dm.points.reshape(-1, 3)[flat],
                        direction=dm.direction.reshape(-1, 3)[flat],
                        cost=dm.cost.reshape(-1)[flat], tilt=dm.tilt.reshape(-1)[flat])
    return Path(path)


def load_depth_map(path) -> DepthMap:
    """Read what :func:`save_depth_map` wrote (dense again, NaN off the hypotheses)."""
    with np.load(Path(path), allow_pickle=False) as z:
        w, h, flat = int(z["width"]), int(z["height"]), z["pixels"]
        out = []
        for key, c in (("depth", 1), ("points", 3), ("direction", 3), ("cost", 1), ("tilt", 1)):
            a = np.full((h * w, c), np.nan, np.float32)
            a[flat] = z[key].reshape(len(flat), c)
            out.append(a.reshape(h, w) if c == 1 else a.reshape(h, w, 3))
        return DepthMap(int(z["view"]), *out[:3], out[3], out[4])


def _head_world(cap, ctx, frame):
    """Head mesh at ``frame`` in world metres, posed by the head_tracking stage."""
    track = load_head_track(ctx.input("head_tracking"))
    R, t = track.R[frame], track.t[frame]
    return cap.head.vertices.astype(np.float64) @ R.T + t, cap.head.faces


def _mask(ctx, view, frame):
    return load_mask(ctx.input("hair_masks", Item(view=view, frame=frame)))


def orientation_stage(item: Item, config: HairOrientationConfig, ctx, out: Path) -> None:
    """``hair_orientation`` (per view·frame): the 2D orientation field inside the hair mask."""
    from dynhair.orient import orientation_field
    from dynhair.static.mvs import _gray

    start = time.perf_counter()
    image = ctx.capture().view(item.view).source.read(item.frame)
    mask = _mask(ctx, item.view, item.frame)
    theta, conf = orientation_field(_gray(image), n_orientations=config.n_orientations,
                                    refine_passes=config.refine_passes, mask=mask,
                                    smooth_sigma=config.smooth_sigma)
    np.savez_compressed(out / "orientation.npz", theta=theta.astype(np.float16),
                        confidence=conf.astype(np.float16))
    (out / "stats.json").write_text(json.dumps(
        {"seconds": round(time.perf_counter() - start, 3), "hair_pixels": int(mask.sum())}))


_STACKS: dict = {}                 # (the frame's input files and their mtimes, ...) → stack
_STACKS_LOCK = threading.Lock()


def _frame_stack(ctx, frame, params, head_vertices, head_faces):
    """The frame's ViewStack (cameras, stack, head z-buffers) and its band-passed grey images,
    built once per process and frame: every view·frame item of ``hair_depth`` needs the whole
    frame (21 images, masks, orientation fields and head z-buffers on the rig: 1.7 CPU s).
    Keyed by the input files' paths and modification times, the head pose and the stack's
    parameters; the two most recent frames are kept."""
    from dynhair.static.patch_stereo import PatchStereoParams, bandpass

    cap = ctx.capture()
    files = []
    for v in cap.view_names:
        for stage in ("hair_masks", "hair_orientation"):
            folder = ctx.input(stage, Item(view=v, frame=frame))
            files += [(str(f), f.stat().st_mtime_ns) for f in sorted(folder.iterdir())
                      if f.suffix in (".png", ".npz", ".npy")]
    key = (str(cap.root), frame, tuple(files), params.mask_dilate_px,
           np.asarray(head_vertices, np.float64).tobytes())
    with _STACKS_LOCK:
        if key not in _STACKS:
            cams, stack, hz = _build_frame_stack(ctx, frame, params, head_vertices, head_faces)
            image = bandpass(stack.gray, PatchStereoParams().bandpass_sigmas_px)
            while len(_STACKS) >= 2:
                _STACKS.pop(next(iter(_STACKS)))
            _STACKS[key] = (cams, stack, hz, image)
        return _STACKS[key]


def _build_frame_stack(ctx, frame, params, head_vertices, head_faces):
    from dynhair.static.mvs import head_depth, stack_views

    cap = ctx.capture()
    names = cap.view_names
    cams = [cap.view(v).camera for v in names]
    images, masks, thetas, confs = [], [], [], []
    for v in names:
        images.append(cap.view(v).source.read(frame))
        masks.append(_mask(ctx, v, frame))
        with np.load(ctx.input("hair_orientation", Item(view=v, frame=frame)) / "orientation.npz") as z:
            thetas.append(z["theta"].astype(np.float32))
            confs.append(z["confidence"].astype(np.float32))
    hz = [head_depth(c, head_vertices, head_faces) for c in cams]
    return cams, stack_views(cams, images, masks, thetas, confs, params, hz), hz


def depth_stage(item: Item, config: MVSParams, ctx, out: Path) -> None:
    """``hair_depth`` (per view·frame): one reference view's depth and direction map
    (:func:`dynhair.static.depth.hair_depth_map`)."""
    from dynhair.static.depth import hair_depth_map

    start = time.perf_counter()
    cap = ctx.capture()
    verts, faces = _head_world(cap, ctx, item.frame)
    cams, stack, hz, image = _frame_stack(ctx, item.frame, config, verts, faces)
    ref = cap.view_names.index(item.view)
    loaded = time.perf_counter()
    dm = hair_depth_map(stack, cams, ref, verts.mean(0), hz[ref], config, image=image)
    save_depth_map(out / "depth.npz", dm)
    kept = dm.valid & (dm.cost <= config.max_cost)
    (out / "stats.json").write_text(json.dumps({
        "view": item.view, "frame": item.frame, "hypotheses": int(dm.valid.sum()),
        "below_max_cost": int(kept.sum()), "load_seconds": round(loaded - start, 3),
        "seconds": round(time.perf_counter() - loaded, 3)}))


def points_stage(item: Item, config: MVSParams, ctx, out: Path) -> None:
    """``hair_points`` (per frame): every view's map checked against the others and fused."""
    from dynhair.static.fusion import fuse_depth_maps
    from dynhair.static.points import write_oriented_points

    start = time.perf_counter()
    cap = ctx.capture()
    names = cap.view_names
    maps = [load_depth_map(ctx.input("hair_depth", Item(view=v, frame=item.frame)) / "depth.npz")
            for v in names]
    pts = fuse_depth_maps(maps, [cap.view(v).camera for v in names], config)
    write_oriented_points(out / "points.npz", pts)
    (out / "stats.json").write_text(json.dumps({
        "frame": item.frame, "points": len(pts), "seconds": round(time.perf_counter() - start, 3),
        "config": asdict(config)}))


def mvs_stages(orientation: HairOrientationConfig = HairOrientationConfig(),
               params: MVSParams = MVSParams()) -> list[Stage]:
    """The §3 oriented-points stages: ``hair_orientation``, ``hair_depth``, ``hair_points``."""
    return [
        Stage("hair_orientation", orientation_stage, orientation, inputs=("hair_masks",),
              outputs=("orientation.npz",), granularity="view_frame"),
        Stage("hair_depth", depth_stage, params,
              inputs=("hair_masks", "hair_orientation", "head_tracking"),
              outputs=("depth.npz",), granularity="view_frame", all_views=True),
        Stage("hair_points", points_stage, params, inputs=("hair_depth",),
              outputs=("points.npz",), granularity="frame"),
    ]


def read_hair_points(run, frame: int):
    """The fused oriented points of one frame, as the ``hair_points`` stage wrote them.

    Parameters
    ----------
    run : path
        The run folder ``RUN/``.
    frame : int
        Frame index.

    Returns
    -------
    OrientedPoints
    """
    from dynhair.static.points import read_oriented_points

    path = Path(run) / "hair_points" / Item(frame=frame).name / "points.npz"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no oriented hair points for frame {frame}; run the "
                                "hair_points stage first (`dynhair run CAPTURE -o RUN`)")
    return read_oriented_points(path)
