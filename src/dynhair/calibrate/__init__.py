"""Rig calibration from a recording of a board (``dynhair calibrate``)."""
