"""§3 per-frame hair geometry: oriented points by line-aware stereo, then ribbons."""

# line-aware multi-view stereo and fusion (lpmvs)
from dynhair.static.fusion import (
           consistency_counts,
           fuse_depth_maps,
           reconstruct_hair_points,
           thin_points,
)
from dynhair.static.mvs import DepthMap, MVSParams, ViewStack, depth_map, head_depth, stack_views
from dynhair.static.points import OrientedPoints, read_oriented_points, write_oriented_points

__all__ = ["DepthMap", "MVSParams", "OrientedPoints", "ViewStack", "consistency_counts", "depth_map",
           "fuse_depth_maps", "head_depth", "read_oriented_points", "reconstruct_hair_points",
           "stack_views", "thin_points", "write_oriented_points"]
