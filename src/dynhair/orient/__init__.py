"""2D orientation fields: Gabor filter bank, confidence, refinement (shared by §3 and §4.1).

Convention (one for the whole project): an orientation is the *direction of a strand* (or
of a motion path on a spatiotemporal slice), an undirected angle in ``[0, pi)`` radians,
measured in image coordinates (x right, y down) from +x toward +y. 0 = horizontal,
pi/2 = vertical, pi/4 = top-left to bottom-right. Unit direction vector:
``(cos(theta), sin(theta))`` in (x, y).

Only :func:`gabor_kernel` speaks the paper's eq. 2 ``theta`` (the normal of the stripes,
as does :func:`cv2.getGaborKernel`); a strand at ``phi`` responds at ``theta = phi + pi/2``.

Modules
-------
kernels  eq. 2 kernel, strand kernel, steerable harmonic basis
bank     FFT correlation, the bank, its streamed reduction, response at given angles
field    orientation field, confidence normalisation, Chai et al. 2012 refinement
display  undirected angle difference, pseudo-colour pictures
"""

from dynhair.orient._checks import as_gray_image
from dynhair.orient.bank import (
                                 BankReduction,
                                 bank_angles,
                                 correlate_reflect,
                                 filter_bank,
                                 reduce_bank,
                                 reduce_stack,
                                 response_at,
                                 steerable_responses,
)
from dynhair.orient.display import angle_difference, orientation_to_color
from dynhair.orient.field import (
                                 normalize_confidence,
                                 orientation_field,
                                 refine_orientation,
                                 smooth_orientation,
)
from dynhair.orient.kernels import SteerableBasis, gabor_kernel, steerable_basis, strand_kernel

__all__ = [
    "BankReduction", "SteerableBasis", "angle_difference", "as_gray_image", "bank_angles",
    "correlate_reflect", "filter_bank", "gabor_kernel", "normalize_confidence",
    "orientation_field", "orientation_to_color", "reduce_bank", "reduce_stack",
    "refine_orientation", "response_at", "smooth_orientation", "steerable_basis",
    "steerable_responses", "strand_kernel",
]
