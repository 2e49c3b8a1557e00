"""Capture folders (``dynhair-capture/1``): cameras, views, head, masks, ground truth.

Read a capture with :func:`load_capture` (validates first, every problem at once), check
one with :func:`validate_capture`, summarise it with :func:`describe_capture`, write one
with :func:`write_capture_json` and the file writers. See :mod:`dynhair.capture.format`
for the folder layout and :mod:`dynhair.capture.colmap` for COLMAP cameras.
"""

from .camera import Camera
from .colmap import ColmapError, read_colmap_cameras, write_colmap_cameras
from .describe import describe_capture
from .format import (
                     FORMAT,
                     Capture,
                     View,
                     open_ground_truth,
                     read_mask,
                     write_capture_json,
                     write_ground_truth,
)
from .ground_truth import has_gt_masks, has_gt_visibility, read_gt_mask, read_gt_visibility
from .head import (
                     Head,
                     HeadMotion,
                     head_to_world,
                     read_head_motion_json,
                     read_obj,
                     read_scalp_json,
                     write_head_motion_json,
                     write_obj,
                     write_scalp_json,
)
from .load import load_capture
from .slices import SliceVolume, iter_col_slices, iter_row_slices
from .validate import CaptureError, Problem, validate_capture
from .video import VideoFile, open_frames, write_video
from .views import FrameReadError, FrameSource, ImageSequence, read_image

__all__ = [
    "Camera", "Capture", "CaptureError", "ColmapError", "FORMAT", "FrameReadError", "FrameSource",
    "Head", "HeadMotion", "ImageSequence", "Problem", "SliceVolume", "VideoFile", "View",
    "describe_capture", "has_gt_masks", "has_gt_visibility", "head_to_world", "iter_col_slices",
    "iter_row_slices", "load_capture", "open_frames", "open_ground_truth", "read_colmap_cameras",
    "read_gt_mask", "read_gt_visibility", "read_head_motion_json", "read_image", "read_mask",
    "read_obj", "read_scalp_json", "validate_capture", "write_capture_json",
    "write_colmap_cameras", "write_ground_truth", "write_head_motion_json", "write_obj",
    "write_scalp_json", "write_video",
]
