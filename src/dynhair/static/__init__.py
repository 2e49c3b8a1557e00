"""§3 per-frame directed hair ribbons: oriented points by multi-view stereo (line-aware, or
slanted photometric patches on dense rigs; directions lifted from the 2D orientations),
isocurves, ribbons and their direction of growth."""

# line-aware multi-view stereo and fusion
from dynhair.static.depth import hair_depth_map
from dynhair.static.direction import (
    DirectionParams,
    DirectionResult,
    RibbonsConfig,
    build_ribbons,
    orient_ribbons,
    solve_directions,
)
from dynhair.static.fusion import (
    consistency_counts,
    fuse_depth_maps,
    reconstruct_hair_points,
    thin_points,
)

# isocurves, ribbons, direction of growth
from dynhair.static.isocurves import (
    IsocurveParams,
    Isocurves,
    smooth_oriented_points,
    trace_isocurves,
)
from dynhair.static.lift import lift_directions
from dynhair.static.mvs import DepthMap, MVSParams, ViewStack, depth_map, head_depth, stack_views
from dynhair.static.patch_stereo import PatchStereoParams, patch_depth_map
from dynhair.static.points import OrientedPoints, read_oriented_points, write_oriented_points
from dynhair.static.ribbons import (
    RibbonParams,
    Ribbons,
    curve_contacts,
    group_ribbons,
    read_ribbons,
    write_ribbons,
)

__all__ = ["DepthMap", "DirectionParams", "DirectionResult", "IsocurveParams", "Isocurves",
           "MVSParams", "OrientedPoints", "PatchStereoParams", "RibbonParams", "Ribbons",
           "RibbonsConfig", "ViewStack", "build_ribbons", "consistency_counts", "curve_contacts",
           "depth_map", "fuse_depth_maps", "group_ribbons", "hair_depth_map", "head_depth", "lift_directions",
           "orient_ribbons", "patch_depth_map", "read_oriented_points", "read_ribbons",
           "reconstruct_hair_points", "smooth_oriented_points", "solve_directions", "stack_views",
           "thin_points", "trace_isocurves", "write_oriented_points", "write_ribbons"]
