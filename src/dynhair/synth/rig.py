"""A synthetic multi-view camera rig like the paper's 21-GoPro capture rig.

The paper's rig covers about 270° of longitude and 45° of latitude around the head.
Here longitude is measured around the world z axis (up) from the back of the head
(+y): a camera at longitude φ and latitude θ sits at

    target + distance · (cos θ · sin φ, cos θ · cos φ, sin θ)

so longitudes ``±span/2`` leave the open gap at the front (the face looks toward −y)
and, for the default 270° span, the first and last views see the face from ±45°, where
the chessboard card on the face is visible. Views are spread over 1–3 latitude rings
(adjacent views alternate rings, like a staggered rig) and every camera looks at
``target`` with world z up.

View ``i`` is named ``camera_names(n)[i] == f"cam{i:02d}"``.

Examples
--------
>>> cams = make_rig(num_views=8)
>>> len(cams), cams[0].width, cams[0].height
(8, 640, 480)
>>> import numpy as np
>>> uv, depth = cams[3].project(np.array([[0.0, 0.0, -0.02]]))
>>> bool(np.allclose(uv, [[319.5, 239.5]], atol=1e-6)), bool(abs(depth[0] - 0.8) < 0.05)
(True, True)
"""

from __future__ import annotations

import numpy as np

from dynhair.capture.camera import Camera

MAX_VIEWS = 21


def camera_names(num_views: int) -> list[str]:
    """Names of the rig's views in order: ``['cam00', 'cam01', ...]``."""
    return [f"cam{i:02d}" for i in range(int(num_views))]


def ring_count(num_views: int) -> int:
    """Number of latitude rings used for ``num_views`` cameras (1 below 8, 2 below 14, else 3)."""
    if num_views < 8:
        return 1
    return 2 if num_views < 14 else 3


def rig_angles(num_views: int, longitude_span_deg: float = 270.0,
               latitude_range_deg: tuple[float, float] = (-10.0, 35.0)) -> tuple[np.ndarray, np.ndarray]:
    """Nominal (un-jittered) longitude and latitude of each view, in degrees.

    Returns
    -------
    longitude : (num_views,) float64, degrees, 0 = behind the head (+y), positive toward +x;
        evenly spaced over ``[-span/2, +span/2]``.
    latitude : (num_views,) float64, degrees above the target; view ``i`` is on ring
        ``i % rings`` and the rings are evenly spaced over ``latitude_range_deg`` (a single
        ring sits at its middle).
    """
    n = int(num_views)
    half = 0.5 * float(longitude_span_deg)
    longitude = np.linspace(-half, half, n) if n > 1 else np.zeros(1)
    lo, hi = map(float, latitude_range_deg)
    rings = ring_count(n)
    ring_lat = np.array([0.5 * (lo + hi)]) if rings == 1 else np.linspace(lo, hi, rings)
    latitude = ring_lat[np.arange(n) % rings]
    return longitude, latitude


def make_rig(num_views: int = 12, width: int = 640, height: int = 480, distance: float = 0.8,
             longitude_span_deg: float = 270.0,
             latitude_range_deg: tuple[float, float] = (-10.0, 35.0),
             fov_deg: float | None = None, target=(0.0, 0.0, -0.02), distortion=None,
             seed: int = 0, frame_height_m: float = 0.6, jitter_deg: float = 1.0,
             distance_jitter: float = 0.02) -> list[Camera]:
    """Cameras around the head, all looking at ``target`` (world metres, z up).

    Parameters
    ----------
    num_views : int, 1..21.
    width, height : int, image size in pixels (320×240 to 1280×720 are the intended sizes).
    distance : float, metres from ``target`` to each camera centre (before jitter).
    longitude_span_deg : float, total longitude covered, centred on the back of the head.
    latitude_range_deg : (lo, hi) degrees, latitude range of the rings.
    fov_deg : float or None, horizontal field of view in degrees. ``None`` picks the one
        that fits ``frame_height_m`` of scene vertically at ``distance`` (head and long hair
        down to the shoulders fill the frame; f ≈ 640 px at 480 rows).
    target : (3,) world point every camera looks at; it projects onto the principal point.
    distortion : None or (k1, k2, p1, p2, k3), OpenCV Brown–Conrady, given to every camera.
    seed : int, seeds the small placement jitter (a real rig is not perfectly regular).
    frame_height_m : float, vertical extent in metres covered at ``distance`` when
        ``fov_deg`` is None.
    jitter_deg : float, uniform ± jitter of each view's longitude and latitude in degrees
        (0 for a perfectly regular rig).
    distance_jitter : float, uniform ± relative jitter of the distance.

    Returns
    -------
    cameras : list of :class:`~dynhair.capture.camera.Camera`, in longitude order;
        view ``i`` is named ``f"cam{i:02d}"`` (:func:`camera_names`).
    """
    n = int(num_views)
    if not 1 <= n <= MAX_VIEWS:
        raise ValueError(f"num_views must be in 1..{MAX_VIEWS}, got {num_views}")
    if int(width) < 16 or int(height) < 16:
        raise ValueError(f"image size {width}x{height} is too small (need at least 16x16)")
    if distance <= 0:
        raise ValueError(f"distance must be positive metres, got {distance}")
    lo, hi = map(float, latitude_range_deg)
    if not (-89.0 < lo <= hi < 89.0):
        raise ValueError(f"latitude_range_deg must satisfy -89 < lo <= hi < 89, got {latitude_range_deg}")
    if not 0.0 <= longitude_span_deg <= 360.0:
        raise ValueError(f"longitude_span_deg must be in [0, 360], got {longitude_span_deg}")
    dist = None
    if distortion is not None:
        dist = np.asarray(distortion, dtype=np.float64).ravel()
        if dist.size != 5:
            raise ValueError(f"distortion must be (k1, k2, p1, p2, k3), got {dist.size} values")
    if fov_deg is None:
        half_v = np.arctan(0.5 * frame_height_m / distance)
        fov_deg = float(np.degrees(2 * np.arctan(np.tan(half_v) * width / height)))
    if not 1.0 < fov_deg < 170.0:
        raise ValueError(f"fov_deg must be in (1, 170) degrees, got {fov_deg}")

    longitude, latitude = rig_angles(n, longitude_span_deg, (lo, hi))
    rng = np.random.default_rng(seed)
    longitude = longitude + rng.uniform(-jitter_deg, jitter_deg, n)
    latitude = np.clip(latitude + rng.uniform(-jitter_deg, jitter_deg, n), lo, hi)
    dists = distance * (1.0 + rng.uniform(-distance_jitter, distance_jitter, n))

    target = np.asarray(target, dtype=np.float64).reshape(3)
    lon, lat = np.radians(longitude), np.radians(latitude)
    offsets = np.stack([np.cos(lat) * np.sin(lon), np.cos(lat) * np.cos(lon), np.sin(lat)], axis=1)
    eyes = target + dists[:, None] * offsets
    return [Camera.look_at(eye=e, target=target, up=[0.0, 0.0, 1.0], width=int(width),
                           height=int(height), fov_deg=fov_deg, dist=dist) for e in eyes]


def rig_cameras(cfg, seed: int) -> list[Camera]:
    """The cameras of a synthetic capture made with ``cfg`` (a
    :class:`~dynhair.synth.presets.SynthConfig`) and ``seed``: every preset (the
    ``calibration`` recording too) places its rig through this one function, so a
    calibration recording made with a capture's views, size, distortion and seed films
    exactly that capture's cameras."""
    seeds = np.random.SeedSequence(seed).generate_state(6)
    return make_rig(cfg.views, cfg.width, cfg.height, seed=int(seeds[4]),
                    distortion=None if cfg.distortion == 0 else
                    (cfg.distortion, 0.0, 0.0, 0.0, 0.0))
