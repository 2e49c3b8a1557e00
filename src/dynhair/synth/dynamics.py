"""Hair dynamics for synthetic captures: rest strands + head motion → strands over time.

Ground truth for a dynamic capture needs moving hair whose identity is exact: strand
``i`` at one output time is the same hair at the next. :func:`simulate_hair` makes it
with a small position-based strand simulator (world coordinates, fixed internal step):

* **Shape** — two kinds of constraint, both conservative, so the simulation is stable
  for any rest shape and step size (frame-based "follow the parent" bending targets
  are not: they act as follower loads and blew up on wavy grooms):
  a pull of every point toward its rest position carried rigidly by the head
  (*global shape*, strong at the root, weak at the tip: it keeps long hair up and
  makes it swing back), and XPBD springs that keep each point at its rest distance
  from the points two and three further along (*local shape*: joint angles, waves,
  curls). One Gauss–Seidel sweep per step, root to tip.
* **Inextensible segments** — dynamic follow-the-leader (Müller et al. 2012, "Fast
  simulation of inextensible hair and fur"): each point is put back at its rest
  distance from its parent, root to tip, and gives its correction back to the
  parent's velocity (s_damping = 1; plain follow-the-leader pumps energy into long
  strands), so segment lengths hold to float precision.
* **Gravity, air drag and damping** — drag acts on the velocity relative to the air
  (wind, :mod:`dynhair.synth.wind`, or still air) *across* the strand (hair is pushed
  broadside, not along its length), integrated implicitly; a small global damping and a
  relaxation of each point's velocity toward its neighbours' remove jitter.
* **Collisions with head, neck and shoulders** — from the head's signed distance grid
  (head coordinates): points are pushed out to a clearance (a couple of millimetres, or
  their rest distance if the groom sits closer), lose their velocity along the surface
  normal relative to the moving head, and their sliding velocity is reduced by Coulomb
  friction.
* **Roots ride on the head** — the root point and the first segment are rigid with it.

* **Hair–hair friction** (``hair_friction`` > 0; off by default): between kernel calls,
  every 1/240 s, each point's velocity relaxes toward the mean velocity of the hair
  within a few millimetres (Petrovic et al. 2005's volumetric friction,
  :func:`dynhair.geometry.volume.neighbour_average`), so hair moves in wisps. Without it strands
  are independent, and neighbours under wind flutter on their own.

There are no hair–hair collisions; the kernel runs in parallel over strands, the
interaction step is serial, and the result does not depend on the number of threads.
Randomness (the wind's modes, a small per-strand variation of stiffness and drag) comes
from ``seed`` only. Segments are assumed near-uniform (unit point masses).

The head pose is given at the output times; between them it is interpolated with a C²
rotation spline and a cubic translation spline. Pass the motion-blur sub-sample times
as output times (they are dense) and the interpolation error is negligible.

Examples
--------
>>> import numpy as np
>>> from dynhair.synth.sdf import SDFGrid
>>> from dynhair.synth.motion import head_shake
>>> sdf = SDFGrid.from_function(lambda p: np.linalg.norm(p, axis=-1) - 0.09,
...                             lo=[-0.2] * 3, hi=[0.2] * 3, spacing=0.01)
>>> root, out = np.array([0.0, 0.0, 0.09]), np.array([0.0, 0.0, 1.0])
>>> rest = (root + np.linspace(0, 0.05, 6)[:, None] * out)[None].astype(np.float32)
>>> times = np.linspace(0, 0.1, 13)
>>> R, t = head_shake(times)
>>> pos = simulate_hair(rest, times, R, t, sdf)
>>> pos.shape, pos.dtype.name
((13, 1, 6, 3), 'float32')
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from dynhair.geometry.volume import neighbour_average

from ._strand_step import advance_strands
from .sdf import SDFGrid
from .wind import Wind, WindField, wind_field, wind_gain

_WINDOW_BYTES = 256 * 2**20  # output frames are produced in windows of at most this size


@dataclass(frozen=True)
class HairSimParams:
    """Physical and numerical parameters of :func:`simulate_hair` (SI units).

    Attributes
    ----------
    max_dt : float, longest internal time step (s); each interval between output
        times is split into equal steps no longer than this.
    gravity : (3,) float, m/s², world coordinates (z up).
    bend_frequency_root_hz, bend_frequency_tip_hz : float, local bending stiffness at
        the root and at the tip (geometric interpolation in between), as the natural
        frequency of one of the springs that keep each point at its rest distance from
        the points two and three further along (they hold joint angles and curls).
    global_frequency_root_hz, global_frequency_tip_hz : float, stiffness of the pull of
        every point toward its rest position carried rigidly by the head, as a
        frequency (geometric in between; 0 = none). Keeps long hair up and straight
        hair straight, and sets how far hair lags behind the head and how it swings
        back; too high and the hair moves like jelly.
    iterations : int, constraint sweeps per step (more = stiffer).
    air_drag : float, 1/s, drag rate on velocity relative to the air, normal to the strand.
    damping : float, 1/s, global velocity damping.
    strand_smoothing : float, 1/s, rate at which each point's velocity relaxes toward
        its neighbours' (internal friction of the strand).
    ftl_damping : float in [0.9, 1], share of each length correction given back to the
        parent's velocity (Müller 2012's s_damping); below ~0.9 follow-the-leader
        feeds energy into long strands.
    clearance : float, metres kept between hair and head surface.
    friction : float, Coulomb friction coefficient against the head.
    strand_variation : float, log-normal spread of per-strand stiffness and drag
        (0 = all strands alike).
    settle_s : float, seconds of heavily damped pre-roll with the head held at its first
        pose and no wind, so that the first output frame is already at equilibrium
        under gravity (0 = first frame is exactly the rest shape).
    settle_damping : float, 1/s, global damping during the pre-roll.
    wind_update_hz : float, how often the wind is re-evaluated at each point.
    hair_friction : float, 1/s, hair–hair interaction (0 = strands independent): the rate
        at which each point's velocity relaxes toward the mean velocity of the hair around
        it (a Gaussian of ``hair_friction_radius``), the volumetric friction of Petrovic,
        Henne & Anderson 2005 ("Volumetric methods for simulation and rendering of hair").
        It makes hair move in coherent wisps, as real hair does through contact, instead
        of each strand fluttering on its own.
    hair_friction_radius : float, metres, σ of that neighbourhood.
    hair_friction_hz : float, how often the interaction is applied (it couples all
        strands, so it runs between calls of the per-strand kernel).
    """

    max_dt: float = 1.0 / 960.0
    gravity: tuple = (0.0, 0.0, -9.81)
    bend_frequency_root_hz: float = 300.0
    bend_frequency_tip_hz: float = 150.0
    global_frequency_root_hz: float = 8.0
    global_frequency_tip_hz: float = 1.5
    iterations: int = 1
    air_drag: float = 2.5
    damping: float = 0.5
    strand_smoothing: float = 30.0
    ftl_damping: float = 1.0
    clearance: float = 0.002
    friction: float = 0.3
    strand_variation: float = 0.15
    settle_s: float = 0.2
    settle_damping: float = 30.0
    wind_update_hz: float = 240.0
    hair_friction: float = 0.0
    hair_friction_radius: float = 0.005
    hair_friction_hz: float = 240.0

    def __post_init__(self):
        for f in fields(self):
            if f.name == "gravity":
                g = np.asarray(self.gravity, np.float64)
                if g.shape != (3,) or not np.all(np.isfinite(g)):
                    raise ValueError(f"HairSimParams.gravity must be a 3-vector, got {self.gravity}")
            elif not (np.isfinite(getattr(self, f.name)) and getattr(self, f.name) >= 0):
                raise ValueError(f"HairSimParams.{f.name} must be finite and >= 0, "
                                 f"got {getattr(self, f.name)}")
        if not self.max_dt > 0:
            raise ValueError("HairSimParams.max_dt must be > 0 seconds")
        if self.hair_friction > 0 and not (self.hair_friction_radius > 0 and self.hair_friction_hz > 0):
            raise ValueError("HairSimParams: hair_friction needs hair_friction_radius > 0 metres "
                             "and hair_friction_hz > 0")
        if not 0.9 <= self.ftl_damping <= 1.0:
            raise ValueError(f"HairSimParams.ftl_damping must lie in [0.9, 1] (stability), "
                             f"got {self.ftl_damping}")
        if int(self.iterations) != self.iterations or self.iterations < 1:
            raise ValueError(f"HairSimParams.iterations must be an integer >= 1, "
                             f"got {self.iterations}")
        if not (self.bend_frequency_root_hz > 0 and self.bend_frequency_tip_hz > 0):
            raise ValueError("HairSimParams bending frequencies must be > 0 Hz")
        fastest = 2 * np.pi * max(self.global_frequency_root_hz, self.global_frequency_tip_hz)
        if fastest * self.max_dt > 0.5:
            raise ValueError(f"HairSimParams: a {fastest / (2 * np.pi):.0f} Hz stiffness needs "
                             f"max_dt <= {0.5 / fastest:.2e} s (got {self.max_dt:.2e})")


# --------------------------------------------------------------------------- schedule
def _step_schedule(times: np.ndarray, params: HairSimParams):
    """Internal steps: per-step (dt, time), and after how many steps each output is due."""
    n_settle = int(math.ceil(params.settle_s / params.max_dt - 1e-9))
    gaps = np.diff(times)
    n_sub = np.ceil(gaps / params.max_dt - 1e-9).astype(np.int64).clip(min=1)
    step_dt = np.concatenate([np.full(n_settle, params.settle_s / max(n_settle, 1)),
                              np.repeat(gaps / n_sub, n_sub)])
    # Interval j's steps end at times[j] + (m + 1) * gap / n_sub.
    interval = np.repeat(np.arange(len(gaps)), n_sub)
    within = np.arange(n_sub.sum()) - np.repeat(np.cumsum(n_sub) - n_sub, n_sub)
    end_times = times[interval] + (within + 1) * (gaps / n_sub)[interval]
    end_times[np.cumsum(n_sub) - 1] = times[1:]  # exactly the output times
    step_end_time = np.concatenate([np.full(n_settle, times[0]), end_times])
    out_step = n_settle + np.concatenate([[0], np.cumsum(n_sub)]).astype(np.int64)
    return step_dt, step_end_time, out_step, n_settle


def _interpolate_pose(times, head_R, head_t, query):
    """Head pose at ``query`` times from samples at ``times`` (C² splines)."""
    from scipy.interpolate import CubicSpline
    from scipy.spatial.transform import Rotation, RotationSpline

    if len(times) < 2:
        return (np.repeat(head_R[:1].astype(np.float64), len(query), 0),
                np.repeat(head_t[:1].astype(np.float64), len(query), 0))
    query = np.clip(query, times[0], times[-1])
    rot = RotationSpline(times, Rotation.from_matrix(head_R.astype(np.float64)))(query)
    trans = CubicSpline(times, head_t.astype(np.float64), axis=0)(query)
    # Exact at the samples: the roots must follow the given pose to the last bit.
    idx = np.searchsorted(times, query)
    exact = (idx < len(times)) & (times[np.minimum(idx, len(times) - 1)] == query)
    R = rot.as_matrix()
    R[exact] = head_R[idx[exact]]
    trans[exact] = head_t[idx[exact]]
    return np.ascontiguousarray(R), np.ascontiguousarray(trans)


# --------------------------------------------------------------------------- public API
def _check_inputs(rest, times, head_R, head_t, sdf):
    rest = np.asarray(rest)
    if rest.ndim != 3 or rest.shape[2] != 3 or rest.shape[1] < 3:
        raise ValueError(f"rest strands must be (N, K, 3) with K >= 3 points, got {rest.shape}")
    if not np.all(np.isfinite(rest)):
        raise ValueError("rest strands contain NaN or infinite coordinates")
    seg = np.linalg.norm(np.diff(rest.astype(np.float64), axis=1), axis=2)
    if rest.shape[0] and seg.min() < 1e-6:
        bad = int(np.argmin(seg.min(1)))
        raise ValueError(f"rest strand {bad} has a zero-length segment; resample the strands "
                         "(StrandSet.resample) so points are distinct")
    times = np.asarray(times, np.float64)
    if times.ndim != 1 or len(times) < 1 or not np.all(np.isfinite(times)):
        raise ValueError(f"times must be a non-empty 1-D array of seconds, got shape {times.shape}")
    if np.any(np.diff(times) <= 0):
        raise ValueError("times must be strictly increasing")
    head_R = np.asarray(head_R, np.float64)
    head_t = np.asarray(head_t, np.float64)
    if head_R.shape != (len(times), 3, 3) or head_t.shape != (len(times), 3):
        raise ValueError(f"head_R must be ({len(times)}, 3, 3) and head_t ({len(times)}, 3), one "
                         f"pose per output time; got {head_R.shape} and {head_t.shape}")
    ortho = np.abs(head_R @ np.swapaxes(head_R, 1, 2) - np.eye(3)).max()
    if ortho > 1e-3 or np.any(np.linalg.det(head_R) < 0):
        raise ValueError(f"head_R are not rotations (|R Rᵀ − I| up to {ortho:.2g}); pass proper "
                         "rotation matrices, head → world")
    if not isinstance(sdf, SDFGrid):
        raise TypeError(f"sdf must be a dynhair.synth.sdf.SDFGrid, got {type(sdf).__name__}")
    return rest, times, head_R, head_t, seg


def _strand_constants(rest, seg, sdf, params, rng):
    """Per-strand arrays the kernel needs (float64, head coordinates)."""
    n, k = rest.shape[:2]
    r = rest.astype(np.float64)
    d_rest, _ = sdf.query(r.reshape(-1, 3))
    # Keep the groom's own distance where it sits closer than the clearance.
    clear = np.clip(d_rest.reshape(n, k), 0.0, params.clearance)
    u = np.concatenate([np.zeros((n, 1)), np.cumsum(seg, 1)], 1)
    u /= np.maximum(u[:, -1:], 1e-12)
    vary = np.exp(params.strand_variation * rng.standard_normal((2, n)))

    def profile(root_hz, tip_hz):
        # (2π f)² per point, geometric in arc length from root to tip.
        if root_hz <= 0 or tip_hz <= 0:
            f = root_hz * (1 - u) + tip_hz * u
        else:
            f = root_hz ** (1 - u) * tip_hz ** u
        return np.ascontiguousarray((2 * np.pi * f) ** 2 * vary[0][:, None] ** 2)

    bend2 = profile(params.bend_frequency_root_hz, params.bend_frequency_tip_hz)
    glob2 = profile(params.global_frequency_root_hz, params.global_frequency_tip_hz)
    if np.any(glob2 * params.max_dt**2 > 0.5):
        raise ValueError("HairSimParams.strand_variation makes some strands' global shape "
                         "too stiff for max_dt; lower one of them")
    # XPBD compliance of one spring between unit masses: ω² = 2 / α.
    compliance = np.ascontiguousarray(2.0 / bend2)
    # Rest distances from each point to the next three (0 past the tip, never used).
    span = np.zeros((n, k, 3))
    for hop in range(1, 4):
        span[:, : k - hop, hop - 1] = np.linalg.norm(r[:, hop:] - r[:, :-hop], axis=2)
    drag = params.air_drag * vary[1]
    return (np.ascontiguousarray(r), span, np.ascontiguousarray(seg), clear, compliance, glob2,
            drag)


def simulate_hair(rest, times, head_R, head_t, sdf: SDFGrid,
                  params: HairSimParams = HairSimParams(), wind: Wind | WindField | None = None,
                  seed: int = 0, progress=None, out=None):
    """Simulate hair on a moving head and return world positions at the output times.

    Parameters
    ----------
    rest : (N, K, 3) float, rest strands in head coordinates (metres), root first, K ≥ 3.
    times : (F,) float, strictly increasing output times (seconds); frame times or
        motion-blur sub-sample times. The simulation starts at ``times[0]`` with the hair
        at rest (after ``params.settle_s`` of pre-roll) and zero velocity.
    head_R : (F, 3, 3) float, head → world rotations at ``times``.
    head_t : (F, 3) float, head → world translations (metres) at ``times``.
    sdf : SDFGrid, head + neck + shoulders, head coordinates.
    params : HairSimParams.
    wind : Wind (drawn with ``seed``), a drawn WindField, or None for still air.
        World coordinates; wind time is the same clock as ``times``.
    seed : int, seeds the wind's modes and the per-strand variation.
    progress : callable(done_frames, total_frames), optional, called after each window.
    out : (F, N, K, 3) array-like, optional (numpy, np.memmap, zarr array) to write into,
        by blocks of whole frames; returned. Otherwise a new float32 array is returned.

    Returns
    -------
    (F, N, K, 3) float32, world metres; ``[f, i]`` is strand ``i`` at ``times[f]``.
    """
    rest, times, head_R, head_t, seg = _check_inputs(rest, times, head_R, head_t, sdf)
    n, k = rest.shape[:2]
    n_out = len(times)
    if out is None:
        out = np.empty((n_out, n, k, 3), np.float32)
    elif tuple(out.shape) != (n_out, n, k, 3):
        raise ValueError(f"out must have shape {(n_out, n, k, 3)}, got {tuple(out.shape)}")
    strand_seed, wind_seed = np.random.SeedSequence(seed).spawn(2)
    consts = _strand_constants(rest, seg, sdf, params, np.random.default_rng(strand_seed))

    step_dt, step_time, out_step, n_settle = _step_schedule(times, params)
    n_steps = len(step_dt)
    pose_times = np.concatenate([np.full(n_settle + 1, times[0]), step_time[n_settle:]])
    step_R, step_t = _interpolate_pose(times, head_R, head_t, pose_times)
    step_damp = np.where(np.arange(n_steps) < n_settle, params.settle_damping, params.damping)

    if isinstance(wind, Wind):
        wind = wind_field(wind, int(np.random.default_rng(wind_seed).integers(2**31)))
    has_wind = wind is not None
    if has_wind and not isinstance(wind, WindField):
        raise TypeError(f"wind must be a Wind, a WindField or None, got {type(wind).__name__}")
    mean = wind.mean if has_wind else np.zeros(3)
    modes = wind.modes if has_wind else np.zeros((0, 10))
    step_gain = np.zeros(n_steps)
    if has_wind:
        step_gain[n_settle:] = [wind_gain(wind.gusts, wind.ramp_s, t) for t in step_time[n_settle:]]
    wind_stride = max(1, int(round(1.0 / (params.wind_update_hz * params.max_dt))))

    x = np.einsum("fij,nkj->nki", step_R[:1], rest.astype(np.float64)) + step_t[0]
    x = np.ascontiguousarray(x)
    v = np.zeros_like(x)
    w = np.zeros_like(x)
    window = max(1, int(_WINDOW_BYTES // max(1, n * k * 12)))
    stride = n_steps + 1          # steps per kernel call: all of a window, unless strands interact
    if params.hair_friction > 0:
        stride = max(1, int(round(1.0 / (params.hair_friction_hz * params.max_dt))))
    chunks = getattr(out, "chunks", None)
    if chunks and window >= chunks[0]:
        window -= window % chunks[0]  # whole output chunks per write (zarr)
    for f0 in range(0, n_out, window):
        f1 = min(n_out, f0 + window)
        s0 = 0 if f0 == 0 else int(out_step[f0 - 1])
        buf = np.empty((f1 - f0, n, k, 3), np.float32)
        s_end = int(out_step[f1 - 1])
        for a in range(s0, s_end, stride) or [s0]:     # [s0]: a window of no steps
            b = min(a + stride, s_end)
            # first output still due from step a on (earlier ones are written already)
            j = max(f0, int(np.searchsorted(out_step[:f1], a)))
            advance_strands(x, v, w, *consts, step_R, step_t, step_dt, step_time, step_gain,
                            step_damp, a, b, out_step[:f1], j, buf[j - f0:], mean, modes,
                            has_wind, wind_stride, np.asarray(params.gravity, np.float64),
                            params.strand_smoothing, params.ftl_damping, params.friction,
                            int(params.iterations), sdf.values, sdf.origin, sdf.spacing)
            if params.hair_friction > 0:
                _hair_friction(x, v, float(step_dt[a:b].sum()), params)
        if not np.all(np.isfinite(buf)):
            raise FloatingPointError(
                f"hair simulation diverged before t = {times[f1 - 1]:.3f} s; lower "
                "HairSimParams.max_dt or raise the damping")
        out[f0:f1] = buf
        if progress is not None:
            progress(f1, n_out)
    return out


def _hair_friction(x, v, dt: float, params: HairSimParams) -> None:
    """Relax the velocities ``v`` (N, K, 3) of the free points (not the root and first
    segment, which ride on the head) toward the mean velocity of the hair around them (in
    place), at rate ``params.hair_friction`` over ``dt`` s."""
    n, k = x.shape[:2]
    mean, _ = neighbour_average(x.reshape(-1, 3), v.reshape(-1, 3), np.ones(n * k),
                                params.hair_friction_radius)
    a = 1.0 - math.exp(-params.hair_friction * dt)
    v[:, 2:] += a * (mean.reshape(n, k, 3)[:, 2:] - v[:, 2:])


# --------------------------------------------------------------------------- checks
def turning_angles(strands) -> np.ndarray:
    """Angle between consecutive segments at every interior point.

    Parameters
    ----------
    strands : (..., K, 3) float, polylines.

    Returns
    -------
    (..., K-2) float64, radians.
    """
    s = np.asarray(strands, np.float64)
    d = np.diff(s, axis=-2)
    d /= np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-30)
    return np.arccos(np.clip(np.sum(d[..., 1:, :] * d[..., :-1, :], axis=-1), -1.0, 1.0))


def mean_turning_angle(strands) -> float:
    """Mean turning angle per segment joint (radians) of ``(..., K, 3)`` strands.

    A kinked or crumpled simulation has a much larger value than its rest shape.

    >>> s = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [2, 1, 0]], float)
    >>> round(mean_turning_angle(s), 4)  # joints of 0 and 90 degrees
    0.7854
    """
    return float(np.mean(turning_angles(strands)))


def simulation_report(rest, positions, times=None, head_R=None, head_t=None, sdf=None) -> dict:
    """Health figures of a simulation, frame by frame (streams ``positions`` by frame).

    Parameters
    ----------
    rest : (N, K, 3) float, rest strands, head coordinates.
    positions : (F, N, K, 3) float array-like (numpy, memmap, zarr), world metres.
    times : (F,) float, seconds; needed for ``max_speed``.
    head_R, head_t : (F, 3, 3), (F, 3), head → world; needed with ``sdf`` for the
        penetration and root figures.
    sdf : SDFGrid, optional.

    Returns
    -------
    dict with
        ``turning_angle_rest`` (rad), ``turning_angle_ratio`` ((F,) mean turning angle of
        each frame over the rest's), ``max_length_error`` (largest relative segment-length
        error), ``max_speed`` (m/s between outputs, or None), ``max_penetration`` (metres
        below the head surface over simulated points, index ≥ 2, or None) and
        ``max_root_error`` (metres between roots and the moved rest roots, or None).
    """
    rest = np.asarray(rest, np.float64)
    rest_len = np.linalg.norm(np.diff(rest, axis=1), axis=2)
    base = mean_turning_angle(rest)
    ratio, len_err, speed, pen, root_err = [], 0.0, None, None, None
    prev = None
    for f in range(positions.shape[0]):
        pf = np.asarray(positions[f], np.float64)
        ratio.append(mean_turning_angle(pf) / max(base, 1e-12))
        seg = np.linalg.norm(np.diff(pf, axis=1), axis=2)
        len_err = max(len_err, float(np.max(np.abs(seg / rest_len - 1))))
        if times is not None and prev is not None:
            v = np.linalg.norm(pf - prev, axis=-1).max() / (times[f] - times[f - 1])
            speed = max(speed or 0.0, float(v))
        prev = pf
        if head_R is not None and head_t is not None:
            R, t = np.asarray(head_R[f], np.float64), np.asarray(head_t[f], np.float64)
            e = np.linalg.norm(pf[:, 0] - (rest[:, 0] @ R.T + t), axis=-1).max()
            root_err = max(root_err or 0.0, float(e))
            if sdf is not None:
                local = (pf[:, 2:].reshape(-1, 3) - t) @ R
                d, _ = sdf.query(local)
                pen = max(pen or 0.0, float(max(0.0, -d.min())))
    return {"turning_angle_rest": base, "turning_angle_ratio": np.array(ratio),
            "max_length_error": len_err, "max_speed": speed, "max_penetration": pen,
            "max_root_error": root_err}
