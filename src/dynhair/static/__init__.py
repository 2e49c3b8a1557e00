"""§3 per-frame directed hair ribbons."""

# --- isocurves, ribbons, direction of growth (branch ribbons) ---
from .direction import DirectionParams, DirectionResult, RibbonsConfig, build_ribbons  # noqa: F401
from .direction import orient_ribbons, solve_directions  # noqa: F401
from .isocurves import IsocurveParams, Isocurves, smooth_oriented_points, trace_isocurves  # noqa: F401
from .ribbons import RibbonParams, Ribbons, curve_contacts, group_ribbons  # noqa: F401
from .ribbons import read_ribbons, write_ribbons  # noqa: F401
