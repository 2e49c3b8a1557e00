"""Read AMD TressFX ``.tfx`` hair files (versions 3 and 4).

TressFX grooms are guide strands, all with the same number of points, in the file's own
units (centimetre-like) with y up; :func:`dynhair.synth.grooms.fit_groom_to_head` puts
them on a head. Two binary layouts exist (little-endian); the header's ``f32 version``
tells them apart:

* **v4** (``sintel_hair.tfx``, ``Ratboy_mohawk.tfx``): a 160-byte header
  ``f32 version, u32 numHairStrands, u32 numVerticesPerStrand, u32 offsetVertexPosition,
  offsetStrandUV, offsetVertexUV, offsetStrandThickness, offsetVertexColor,
  u32 reserved[32]``; positions are ``float4`` (w = inverse mass, 0 at the root).
* **v3** (AMD's ``ponytail/*.tfx``): a 296-byte header ``f32 version,
  u32 numGuideHairStrands, u32 numVerticesPerStrand, u32 numFollowHairsPerGuideHair,
  BOOL bothEndsImmovable, u32 reserved1[31]``, then at byte 144 ``u32 verticesOffset``
  (and further offsets we do not need); positions are ``float3``.

Examples
--------
>>> import struct, tempfile, numpy as np
>>> pts = np.arange(2 * 3 * 4, dtype=np.float32).reshape(6, 4)
>>> header = struct.pack("<fII5I32I", 4.0, 2, 3, 160, 0, 0, 0, 0, *[0] * 32)
>>> with tempfile.NamedTemporaryFile(suffix=".tfx", delete=False) as f:
...     _ = f.write(header + pts.tobytes())
>>> s = read_tfx(f.name)
>>> s.num_strands, s.counts.tolist(), s.points[1].tolist()
(2, [3, 3], [4.0, 5.0, 6.0])
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from dynhair.strands import StrandSet

_V4_HEADER = 160
_V3_HEADER = 296


def read_tfx(path) -> StrandSet:
    """Read the guide strands of a TressFX file.

    Parameters
    ----------
    path : str or Path, a ``.tfx`` file (version 3 or 4, detected from the header).

    Returns
    -------
    StrandSet with ``numStrands`` strands of ``numVerticesPerStrand`` points each,
    root first, in the file's units and axes (y up).

    Raises
    ------
    ValueError
        If the file is not a TressFX file of a known version, or is truncated.
    """
    path = Path(path)
    data = path.read_bytes()
    if len(data) < 16:
        raise ValueError(f"{path}: {len(data)} bytes is too short for a TressFX header")
    version, num_strands, num_vertices = struct.unpack_from("<fII", data, 0)
    if 4.0 <= version < 5.0:
        header, stride = _V4_HEADER, 4
        (offset,) = struct.unpack_from("<I", data, 12)
    elif 2.0 <= version < 4.0:
        header, stride = _V3_HEADER, 3
        if len(data) < 148:
            raise ValueError(f"{path}: truncated TressFX v3 header "
                             f"({len(data)} of {_V3_HEADER} bytes)")
        (offset,) = struct.unpack_from("<I", data, 144)
    else:
        raise ValueError(f"{path}: not a TressFX file (header version {version!r}; "
                         "expected 3.x or 4.x)")
    offset = offset or header  # some exporters leave the offset 0: data follows the header
    if num_strands == 0 or num_vertices < 2:
        raise ValueError(f"{path}: TressFX header declares {num_strands} strands of "
                         f"{num_vertices} points; nothing to read")
    count = num_strands * num_vertices
    need = offset + 4 * stride * count
    if len(data) < need:
        raise ValueError(f"{path}: truncated TressFX v{int(version)} file: "
                         f"{num_strands} strands x {num_vertices} points need {need} bytes, "
                         f"the file has {len(data)}")
    pos = np.frombuffer(data, "<f4", count * stride, offset).reshape(count, stride)[:, :3]
    if not np.isfinite(pos).all():
        raise ValueError(f"{path}: vertex positions contain NaN or infinity")
    return StrandSet(pos.astype(np.float32),
                     np.arange(num_strands + 1, dtype=np.int64) * num_vertices)
