"""Rigid head motion for synthetic captures, as functions of continuous time.

Every function takes the times at which the pose is wanted — frame times, or sub-frame
times for motion blur — and returns the head→world transform at each,
``X_world = R[f] @ X_head + t[f]`` (head coordinates: metres, z up, face toward −y,
origin at the centre of the cranium).

The head turns about a pivot in the neck, not about the cranium centre, so a shake
also swings the head sideways a little, as a real one does. Every motion eases in from
rest: the pose, its velocity and its acceleration are those of the rest pose at
``t = 0``, so hair that starts at rest has no initial jolt. Everything is deterministic
(``wander`` draws its phases from ``seed``).

Examples
--------
>>> import numpy as np
>>> R, t = head_shake(np.array([0.0, 0.5]), amplitude_deg=25, frequency_hz=1.5)
>>> R.shape, t.shape
((2, 3, 3), (2, 3))
>>> bool(np.allclose(R[0], np.eye(3)) and np.allclose(t[0], 0))
True
"""

from __future__ import annotations

import numpy as np

#: Default rotation pivot (head coordinates, metres): the top of the neck, behind and
#: below the cranium centre.
NECK_PIVOT = (0.0, 0.01, -0.11)

MOTION_KINDS = ("still", "shake", "nod", "shake_nod", "wander")


def _times(times) -> np.ndarray:
    t = np.asarray(times, np.float64)
    if t.ndim != 1:
        raise ValueError(f"times must be a 1-D array of seconds, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("times must be finite")
    return t


def ease_in(times, ramp_s: float) -> np.ndarray:
    """Quintic ease-in from 0 (at t ≤ 0) to 1 (at t ≥ ramp_s); C² continuous.

    Parameters
    ----------
    times : (F,) float, seconds.
    ramp_s : float, seconds; 0 means no ramp (1 for t > 0, 0 before).

    Returns
    -------
    (F,) float64 in [0, 1].

    >>> ease_in([-1.0, 0.0, 0.5, 1.0, 2.0], 1.0).tolist()
    [0.0, 0.0, 0.5, 1.0, 1.0]
    """
    t = np.asarray(times, np.float64)
    if ramp_s <= 0:
        return (t > 0).astype(np.float64)
    u = np.clip(t / ramp_s, 0.0, 1.0)
    return u * u * u * (10.0 + u * (-15.0 + 6.0 * u))


def _axis_rotation(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(F,) angles (radians) about a fixed unit axis → (F, 3, 3) rotations (Rodrigues)."""
    x, y, z = axis
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


def _about_pivot(R: np.ndarray, pivot, translation=None) -> tuple[np.ndarray, np.ndarray]:
    """Rotation about ``pivot`` (head coords) → (R, t) with X_w = R X + t."""
    p = np.asarray(pivot, np.float64)
    if p.shape != (3,):
        raise ValueError(f"pivot must be 3 numbers (metres, head coordinates), got {p.shape}")
    t = p[None, :] - R @ p
    if translation is not None:
        t = t + translation
    return R.astype(np.float32), t.astype(np.float32)


def head_still(times) -> tuple[np.ndarray, np.ndarray]:
    """The head at rest: identity rotations and zero translations.

    Parameters
    ----------
    times : (F,) float, seconds.

    Returns
    -------
    R : (F, 3, 3) float32 and t : (F, 3) float32, head → world.
    """
    t = _times(times)
    return (np.broadcast_to(np.eye(3, dtype=np.float32), (len(t), 3, 3)).copy(),
            np.zeros((len(t), 3), np.float32))


def head_shake(times, amplitude_deg: float = 25.0, frequency_hz: float = 1.5,
               ramp_s: float = 0.2, pivot=NECK_PIVOT) -> tuple[np.ndarray, np.ndarray]:
    """Shaking "no": yaw about the vertical axis through the neck pivot.

    The yaw angle is ``amplitude · ease_in(t) · sin(2π f t)``.

    Parameters
    ----------
    times : (F,) float, seconds (any spacing; sub-frame times for motion blur).
    amplitude_deg : float, peak yaw in degrees.
    frequency_hz : float, shakes per second.
    ramp_s : float, seconds over which the amplitude eases in from 0.
    pivot : (3,) float, rotation centre in head coordinates (metres).

    Returns
    -------
    R : (F, 3, 3) float32 and t : (F, 3) float32, head → world.
    """
    t = _times(times)
    angle = np.deg2rad(amplitude_deg) * ease_in(t, ramp_s) * np.sin(2 * np.pi * frequency_hz * t)
    return _about_pivot(_axis_rotation(np.array([0.0, 0.0, 1.0]), angle), pivot)


def head_nod(times, amplitude_deg: float = 15.0, frequency_hz: float = 1.2,
             ramp_s: float = 0.2, pivot=NECK_PIVOT) -> tuple[np.ndarray, np.ndarray]:
    """Nodding "yes": pitch about the left–right (x) axis through the neck pivot.

    Positive angles tip the face (−y) downward first.

    Parameters
    ----------
    times : (F,) float, seconds.
    amplitude_deg : float, peak pitch in degrees.
    frequency_hz : float, nods per second.
    ramp_s : float, ease-in seconds.
    pivot : (3,) float, rotation centre in head coordinates (metres).

    Returns
    -------
    R : (F, 3, 3) float32 and t : (F, 3) float32, head → world.
    """
    t = _times(times)
    angle = np.deg2rad(amplitude_deg) * ease_in(t, ramp_s) * np.sin(2 * np.pi * frequency_hz * t)
    # A positive rotation about +x carries −y (the face) toward −z: the face tips down.
    return _about_pivot(_axis_rotation(np.array([1.0, 0.0, 0.0]), angle), pivot)


def head_shake_nod(times, shake_deg: float = 20.0, shake_hz: float = 1.5,
                   nod_deg: float = 10.0, nod_hz: float = 0.9, ramp_s: float = 0.2,
                   pivot=NECK_PIVOT) -> tuple[np.ndarray, np.ndarray]:
    """Shake and nod together (yaw then pitch, at unrelated frequencies).

    Parameters
    ----------
    times : (F,) float, seconds.
    shake_deg, shake_hz : yaw amplitude (degrees) and frequency (Hz).
    nod_deg, nod_hz : pitch amplitude (degrees) and frequency (Hz).
    ramp_s : float, ease-in seconds.
    pivot : (3,) float, rotation centre in head coordinates (metres).

    Returns
    -------
    R : (F, 3, 3) float32 and t : (F, 3) float32, head → world.
    """
    t = _times(times)
    env = ease_in(t, ramp_s)
    yaw = np.deg2rad(shake_deg) * env * np.sin(2 * np.pi * shake_hz * t)
    pitch = np.deg2rad(nod_deg) * env * np.sin(2 * np.pi * nod_hz * t)
    R = _axis_rotation(np.array([1.0, 0.0, 0.0]), pitch) @ _axis_rotation(
        np.array([0.0, 0.0, 1.0]), yaw)
    return _about_pivot(R, pivot)


def head_wander(times, amplitude_deg: float = 12.0, frequency_hz: float = 0.8,
                sway_m: float = 0.01, ramp_s: float = 0.3, seed: int = 0,
                pivot=NECK_PIVOT) -> tuple[np.ndarray, np.ndarray]:
    """Smooth random head motion: yaw, pitch, roll and a small sway, seeded.

    Each angle is a sum of three sinusoids with seeded phases and frequencies spread
    around ``frequency_hz``; the translation sways by up to about ``sway_m``.

    Parameters
    ----------
    times : (F,) float, seconds.
    amplitude_deg : float, typical peak angle (degrees) per axis.
    frequency_hz : float, typical frequency of the motion.
    sway_m : float, typical translation amplitude (metres).
    ramp_s : float, ease-in seconds.
    seed : int, random seed (same seed → same motion).
    pivot : (3,) float, rotation centre in head coordinates (metres).

    Returns
    -------
    R : (F, 3, 3) float32 and t : (F, 3) float32, head → world.
    """
    t = _times(times)
    rng = np.random.default_rng(seed)
    freq = frequency_hz * rng.uniform(0.5, 1.5, size=(6, 3))
    phase = rng.uniform(0, 2 * np.pi, size=(6, 3))
    weight = rng.uniform(0.5, 1.0, size=(6, 3))
    weight /= weight.sum(1, keepdims=True)
    # sin(2πft + φ) − sin(φ) is 0 at t = 0, so the eased motion starts exactly at rest.
    waves = np.sin(2 * np.pi * freq[None] * t[:, None, None] + phase[None]) - np.sin(phase)[None]
    signal = ease_in(t, ramp_s)[:, None] * np.sum(weight[None] * waves, axis=2)  # (F, 6)
    angles = np.deg2rad(amplitude_deg) * signal[:, :3]
    R = (_axis_rotation(np.array([0.0, 1.0, 0.0]), angles[:, 2])
         @ _axis_rotation(np.array([1.0, 0.0, 0.0]), angles[:, 1])
         @ _axis_rotation(np.array([0.0, 0.0, 1.0]), angles[:, 0]))
    return _about_pivot(R, pivot, translation=sway_m * signal[:, 3:])


def head_motion(kind: str, times, **params) -> tuple[np.ndarray, np.ndarray]:
    """Head motion by name: one of ``MOTION_KINDS``.

    Parameters
    ----------
    kind : "still", "shake", "nod", "shake_nod" or "wander".
    times : (F,) float, seconds.
    **params : passed to the matching function (``head_shake``, ``head_nod``, ...).

    Returns
    -------
    R : (F, 3, 3) float32 and t : (F, 3) float32, head → world.

    >>> R, t = head_motion("nod", [0.0, 0.1, 0.2], amplitude_deg=10)
    >>> R.shape
    (3, 3, 3)
    """
    functions = {"still": head_still, "shake": head_shake, "nod": head_nod,
                 "shake_nod": head_shake_nod, "wander": head_wander}
    if kind not in functions:
        raise ValueError(f"unknown head motion {kind!r}; choose one of {', '.join(MOTION_KINDS)}")
    try:
        return functions[kind](times, **params)
    except TypeError as err:
        raise TypeError(f"head motion {kind!r}: {err}") from None
