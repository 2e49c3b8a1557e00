"""Check that a dynhair USD export imports into Blender as animated hair curves.

Standalone: runs in a Python that has Blender's ``bpy`` module (not the dynhair venv),
e.g.::

    python3 -m venv /work/bpyenv && /work/bpyenv/bin/pip install bpy==5.0.1
    .venv/bin/python -c "from dynhair.export import write_usd_curves; ..."   # write FILE
    /work/bpyenv/bin/python scripts/check_usd_in_blender.py FILE.usdc \\
        --curves 300 --frame-range 0 9 --frames 0 5 --expect FILE.npz

It imports FILE with ``bpy.ops.wm.usd_import`` into an empty scene and checks that

* exactly one object of type ``CURVES`` (Blender's hair curves) was created, with the
  expected number of curves (``--curves``) and points (``--points``) if given;
* the scene's frame range follows the file's start/end time codes (``--frame-range``);
* evaluated point positions differ between the two ``--frames`` (the animation is read,
  not just the first sample), and, with ``--expect`` (a ``.npz`` from
  ``dynhair.export.save_npz`` of the same untrimmed sequence, frame 0 at time code
  ``--start``), equal the written positions at those frames.

Blender 5.0.1 maps USD time codes 1:1 to frames and does not take the scene frame rate
from the file (the report shows the scene's fps; set it to the capture's fps by hand).

Prints a JSON report and exits 1 if a check fails.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np


def evaluated_positions(obj, scene, frame: int) -> np.ndarray:
    """(P, 3) float32 point positions of a Curves object at ``frame`` (after modifiers,
    in object space, Blender units)."""
    import bpy

    scene.frame_set(frame)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    curves = obj.evaluated_get(depsgraph).data
    out = np.empty(len(curves.points) * 3, np.float32)
    curves.attributes["position"].data.foreach_get("vector", out)
    return out.reshape(-1, 3)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("usd", help="USD file written by dynhair.export.write_usd_curves")
    ap.add_argument("--curves", type=int, help="expected number of curves")
    ap.add_argument("--points", type=int, help="expected number of points")
    ap.add_argument("--frame-range", type=int, nargs=2, help="expected first and last frame")
    ap.add_argument("--expect", help="save_npz file of the positions that were written")
    ap.add_argument("--start", type=int, default=0, help="time code of frame 0 (--expect)")
    ap.add_argument("--frames", type=int, nargs=2, default=(0, 1),
                    help="two frames whose positions must differ")
    args = ap.parse_args(argv)

    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    result = bpy.ops.wm.usd_import(filepath=args.usd, set_frame_range=True)
    report = {"blender": bpy.app.version_string, "import": sorted(result),
              "objects": {o.name: o.type for o in scene.objects}}
    checks = {}
    hair = [o for o in scene.objects if o.type == "CURVES"]
    checks["one CURVES object"] = len(hair) == 1
    if hair:
        obj = hair[0]
        data = obj.data
        report.update(curves=len(data.curves), points=len(data.points),
                      modifiers=[m.type for m in obj.modifiers],
                      scene_fps=scene.render.fps / scene.render.fps_base,
                      frame_range=[scene.frame_start, scene.frame_end])
        if args.curves is not None:
            checks["curve count"] = len(data.curves) == args.curves
        if args.points is not None:
            checks["point count"] = len(data.points) == args.points
        if args.frame_range is not None:
            checks["frame range"] = report["frame_range"] == list(args.frame_range)
        a = evaluated_positions(obj, scene, args.frames[0])
        b = evaluated_positions(obj, scene, args.frames[1])
        report["max_motion_between_frames"] = float(np.abs(a - b).max()) if a.shape == b.shape \
            else None
        report["bbox_frame0"] = [a.min(0).tolist(), a.max(0).tolist()] if len(a) else None
        checks["positions change between frames"] = bool(
            a.shape != b.shape or np.abs(a - b).max() > 0)
        if args.expect:
            written = np.load(args.expect)["positions"]
            errors = []
            for frame, got in zip(args.frames, (a, b)):
                want = written[frame - args.start].reshape(-1, 3)
                errors.append(float(np.abs(got - want).max()) if got.shape == want.shape
                              else float("inf"))
            report["max_error_vs_written"] = errors
            checks["positions equal the written ones"] = max(errors) < 1e-6
    report["checks"] = checks
    report["ok"] = all(checks.values())
    print(json.dumps(report, indent=2))
    return 0 if report["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
