"""A ``hair_points`` stage made from the GT (the stand-in MVS) for the ribbons-stage tests."""

from __future__ import annotations

from dynhair.pipeline import Stage
from dynhair.static.points import write_oriented_points


def standin_points_stage(item, config, ctx, out) -> None:
    from dynhair.evaluate.ribbons import gt_frame
    from dynhair.synth.hair_points import standin_hair_points

    cap = ctx.capture()
    strands, vis = gt_frame(cap, item.frame)
    pts = standin_hair_points(strands, vis, [cap.view(v).camera for v in cap.view_names],
                              seed=item.frame)
    write_oriented_points(out / "points.npz", pts)


def standin_stages() -> list[Stage]:
    return [Stage("hair_points", standin_points_stage, None, outputs=("points.npz",),
                  granularity="frame")]
