"""Geometry shared by the algorithms and the synthetic generator: projection with the one
camera model, rasterising strands and meshes, hair visibility, voxel-grid averaging.

It sits just above :mod:`dynhair.capture` and :mod:`dynhair.strands` and below everything
that reconstructs or renders hair, so that the visibility a real capture gets is defined
here, not by the generator's constants.
"""
