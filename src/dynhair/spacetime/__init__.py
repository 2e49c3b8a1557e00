"""§5 spacetime optimisation: per-frame fields and strands (§5.1–§5.2), EM (§5.3)."""

# §5.1–§5.2 per frame (roots, fields, growing, lengths, frame)
from .fields import direction_field, interior_distance  # noqa: E402,F401
from .frame import FrameStrands, GrowParams, frame_strands  # noqa: E402,F401
from .growing import grow_strands  # noqa: E402,F401
from .lengths import correct_lengths, preferred_lengths, strand_lengths, trim_strands  # noqa: E402,F401
from .roots import root_directions  # noqa: E402,F401
