"""Gusty, spatially varying wind for the hair simulation.

The paper's wind captures show nearby strands moving differently; a uniform wind cannot
make that. The wind here is a mean flow plus a few seeded, divergence-free, slowly
travelling Fourier modes with a length scale of a few centimetres::

    u(x, t) = e(t) · g(t) · [ U + Σ_m a_m sin(k_m · (x − c U t) + ω_m t + φ_m) ê_m ]

``U`` the mean wind (world coordinates, m/s), ``g(t)`` a smooth random gust factor,
``e(t)`` an ease-in from calm at ``t = 0``, ``ê_m ⊥ k_m`` (so each mode is
divergence-free, like real air), ``c`` how fast the pattern drifts downstream.
:class:`Wind` is the description (what a config holds); :func:`wind_field` draws the
random modes from a seed; :func:`wind_at` evaluates it inside numba kernels and
:meth:`WindField.velocity` from Python.

Examples
--------
>>> import numpy as np
>>> field = wind_field(Wind(speed=3.0), seed=0)
>>> u = field.velocity(np.zeros((2, 3)), time=1.0)
>>> u.shape, bool(np.all(field.velocity(np.zeros((1, 3)), time=0.0) == 0))
((2, 3), True)
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np


@dataclass(frozen=True)
class Wind:
    """Wind description (world coordinates; the fan is fixed in the world).

    Attributes
    ----------
    direction : (3,) float, where the wind blows *toward*; normalised. The default blows
        from the face (−y) toward the back of the head, slightly upward.
    speed : float, mean speed (m/s).
    gust : float, relative amplitude of the temporal gusting (0 = steady).
    gust_frequency_hz : float, typical gust frequency.
    turbulence : float, spatial variation amplitude relative to ``speed``.
    length_scale : float, typical wavelength of the spatial variation (metres).
    n_modes : int, number of Fourier modes.
    drift : float, speed at which the pattern travels downstream, as a fraction of speed.
    ramp_s : float, seconds over which the wind rises from calm at t = 0.
    """

    direction: tuple = (0.0, 1.0, 0.15)
    speed: float = 5.0
    gust: float = 0.35
    gust_frequency_hz: float = 0.8
    turbulence: float = 0.6
    length_scale: float = 0.05
    n_modes: int = 12
    drift: float = 0.1
    ramp_s: float = 0.3

    def __post_init__(self):
        d = np.asarray(self.direction, np.float64)
        if d.shape != (3,) or not np.all(np.isfinite(d)) or np.linalg.norm(d) == 0:
            raise ValueError(f"Wind.direction must be a non-zero 3-vector, got {self.direction}")
        for name in ("speed", "gust", "turbulence", "drift", "ramp_s", "gust_frequency_hz"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"Wind.{name} must be >= 0, got {getattr(self, name)}")
        if not self.length_scale > 0:
            raise ValueError(f"Wind.length_scale must be > 0 metres, got {self.length_scale}")
        if self.n_modes < 0:
            raise ValueError(f"Wind.n_modes must be >= 0, got {self.n_modes}")


@dataclass(frozen=True)
class WindField:
    """A drawn wind: plain arrays, ready for :func:`wind_at`.

    Attributes
    ----------
    mean : (3,) float64, mean wind velocity U (m/s).
    gusts : (G, 3) float64, rows (frequency Hz, relative amplitude, phase).
    modes : (M, 10) float64, rows (kx, ky, kz, ex, ey, ez, amplitude m/s, phase,
        angular frequency rad/s, drift fraction).
    ramp_s : float, ease-in seconds.
    """

    mean: np.ndarray
    gusts: np.ndarray
    modes: np.ndarray
    ramp_s: float

    def velocity(self, points, time: float) -> np.ndarray:
        """Wind velocity at points.

        Parameters
        ----------
        points : (N, 3) float, world metres.
        time : float, seconds.

        Returns
        -------
        (N, 3) float64, m/s.
        """
        p = np.ascontiguousarray(np.asarray(points, np.float64).reshape(-1, 3))
        out = np.empty_like(p)
        _velocity_many(self.mean, self.gusts, self.modes, self.ramp_s, p, float(time), out)
        return out


def wind_field(wind: Wind, seed: int = 0) -> WindField:
    """Draw the random gusts and modes of ``wind`` (same seed → same field).

    Parameters
    ----------
    wind : Wind, the description.
    seed : int.

    Returns
    -------
    WindField
    """
    rng = np.random.default_rng(seed)
    d = np.asarray(wind.direction, np.float64)
    mean = wind.speed * d / np.linalg.norm(d)
    g = 3
    gusts = np.stack([wind.gust_frequency_hz * rng.uniform(0.5, 1.6, g),
                      wind.gust * rng.uniform(0.5, 1.0, g) / np.sqrt(g),
                      rng.uniform(0, 2 * np.pi, g)], axis=1)
    m = wind.n_modes
    k_dir = rng.normal(size=(m, 3))
    k_dir /= np.linalg.norm(k_dir, axis=1, keepdims=True)
    wavelength = wind.length_scale * rng.uniform(0.6, 1.5, m)
    k = k_dir * (2 * np.pi / wavelength)[:, None]
    # Polarisation perpendicular to k: divergence-free modes.
    e = np.cross(k_dir, rng.normal(size=(m, 3)))
    e /= np.linalg.norm(e, axis=1, keepdims=True)
    amp = wind.turbulence * wind.speed * np.sqrt(2.0 / max(m, 1)) * rng.uniform(0.5, 1.0, m)
    phase = rng.uniform(0, 2 * np.pi, m)
    omega = 2 * np.pi * wind.gust_frequency_hz * rng.uniform(0.5, 2.0, m)
    drift = np.full(m, wind.drift)
    modes = np.concatenate([k, e, amp[:, None], phase[:, None], omega[:, None], drift[:, None]],
                           axis=1)
    return WindField(mean, gusts, np.ascontiguousarray(modes), float(wind.ramp_s))


@numba.njit(cache=True, fastmath=True)
def wind_gain(gusts, ramp_s, time):
    """Ease-in × gust factor at ``time`` (numba). Returns a float ≥ 0."""
    if time <= 0.0:
        return 0.0
    env = 1.0
    if ramp_s > 0.0 and time < ramp_s:
        u = time / ramp_s
        env = u * u * u * (10.0 + u * (-15.0 + 6.0 * u))
    g = 1.0
    for i in range(gusts.shape[0]):
        g += gusts[i, 1] * np.sin(2.0 * np.pi * gusts[i, 0] * time + gusts[i, 2])
    return env * max(g, 0.0)


@numba.njit(cache=True, fastmath=True)
def wind_at(mean, modes, gain, x, y, z, time):
    """Wind velocity ``(ux, uy, uz)`` m/s at a world point (numba; for kernels).

    ``gain`` is :func:`wind_gain` at ``time`` (computed once per time step, not per point).
    """
    ux, uy, uz = mean[0], mean[1], mean[2]
    for m in range(modes.shape[0]):
        c = modes[m, 9] * time
        arg = (modes[m, 0] * (x - c * mean[0]) + modes[m, 1] * (y - c * mean[1])
               + modes[m, 2] * (z - c * mean[2]) + modes[m, 8] * time + modes[m, 7])
        s = modes[m, 6] * np.sin(arg)
        ux += s * modes[m, 3]
        uy += s * modes[m, 4]
        uz += s * modes[m, 5]
    return gain * ux, gain * uy, gain * uz


@numba.njit(cache=True, parallel=True)
def _velocity_many(mean, gusts, modes, ramp_s, p, time, out):
    gain = wind_gain(gusts, ramp_s, time)
    for n in numba.prange(p.shape[0]):
        ux, uy, uz = wind_at(mean, modes, gain, p[n, 0], p[n, 1], p[n, 2], time)
        out[n, 0] = ux
        out[n, 1] = uy
        out[n, 2] = uz
