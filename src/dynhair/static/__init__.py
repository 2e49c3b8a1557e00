"""§3 per-frame directed hair ribbons."""

# --- isocurves, ribbons, direction of growth (branch ribbons) ---
from .direction import (  # noqa: F401
    DirectionParams,
    DirectionResult,
    RibbonsConfig,
    build_ribbons,
    orient_ribbons,
    solve_directions,
)
from .isocurves import IsocurveParams, Isocurves, smooth_oriented_points, trace_isocurves  # noqa: F401
from .ribbons import (  # noqa: F401
    RibbonParams,
    Ribbons,
    curve_contacts,
    group_ribbons,
    read_ribbons,
    write_ribbons,
)
