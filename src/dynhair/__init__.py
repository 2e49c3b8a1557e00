"""dynhair: dynamic hair capture from synchronized multi-view video.

An open implementation of Xu et al., *Dynamic Hair Capture using Spacetime
Optimization* (SIGGRAPH Asia 2014). Units: metres in 3D, pixels in 2D, frames as
integers; cameras in OpenCV convention (see :mod:`dynhair.capture.camera`).
"""

__version__ = "0.1.0"
