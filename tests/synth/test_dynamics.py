"""Hair simulator: physics sanity, exact roots, determinism, streaming output, errors."""

import numba
import numpy as np
import pytest

from dynhair.synth.dynamics import (
    HairSimParams,
    mean_turning_angle,
    simulate_hair,
    simulation_report,
    turning_angles,
)
from dynhair.synth.motion import head_shake, head_still
from dynhair.synth.sdf import SDFGrid
from dynhair.synth.wind import Wind

HEAD_R = 0.09


def body_sdf(p):
    """Sphere head ∪ capsule neck ∪ ellipsoid shoulders (head coordinates, metres)."""
    head = np.linalg.norm(p, axis=-1) - HEAD_R
    a, b = np.array([0.0, 0.01, -0.05]), np.array([0.0, 0.01, -0.2])
    h = np.clip(((p - a) @ (b - a)) / ((b - a) @ (b - a)), 0, 1)
    neck = np.linalg.norm(p - a - h[..., None] * (b - a), axis=-1) - 0.05
    radii = np.array([0.2, 0.1, 0.06])
    shoulders = (np.linalg.norm((p - np.array([0.0, 0.01, -0.24])) / radii, axis=-1) - 1) * radii.min()
    return np.minimum(np.minimum(head, neck), shoulders)


@pytest.fixture(scope="module")
def sdf():
    return SDFGrid.from_function(body_sdf, lo=[-0.3, -0.25, -0.34], hi=[0.3, 0.3, 0.2],
                                 spacing=0.006)


def grow_strands(n, k=16, length=0.18, wave=0.0):
    """Roots on the upper head (not the face); strands combed back, draped, then hanging.

    ``wave`` > 0 bends each step sideways by that much × sin, making wavy strands.
    """
    i = np.arange(4 * n)
    z = 1 - (i + 0.5) / (2 * n)
    phi = i * np.pi * (3 - np.sqrt(5))
    d = np.stack([np.sqrt(1 - z**2) * np.cos(phi), np.sqrt(1 - z**2) * np.sin(phi), z], 1)
    d = d[(d[:, 2] > 0.25) & ~((d[:, 1] < -0.3) & (d[:, 2] < 0.8))][:n]
    comb = np.array([0.0, 0.4, -1.0])
    comb = comb - (d @ comb)[:, None] * d
    step = d + 1.5 * comb / np.linalg.norm(comb, axis=1, keepdims=True)
    seg = length / (k - 1)
    pts = np.zeros((len(d), k, 3))
    pts[:, 0] = HEAD_R * d
    for j in range(1, k):
        step = step / np.linalg.norm(step, axis=1, keepdims=True) + 0.35 * np.array([0, 0, -1.0])
        side = np.cross(step, [0.0, 0.0, 1.0])
        step = step + wave * np.sin(1.3 * j) * side / np.maximum(
            np.linalg.norm(side, axis=1, keepdims=True), 1e-9)
        q = pts[:, j - 1] + seg * step / np.linalg.norm(step, axis=1, keepdims=True)
        r = np.linalg.norm(q, axis=1, keepdims=True)
        lift = HEAD_R + 0.0022 + 0.0005 * j  # drape over the head, a little off it
        q = np.where(r < lift, q / r * lift, q)
        step = q - pts[:, j - 1]
        pts[:, j] = pts[:, j - 1] + seg * step / np.linalg.norm(step, axis=1, keepdims=True)
    return pts.astype(np.float32)


@pytest.fixture(scope="module")
def rest():
    return grow_strands(150)


@pytest.fixture(scope="module")
def wavy():
    return grow_strands(150, wave=1.2)


TIMES = np.arange(0, 0.5, 1 / 240)


def test_head_shake_no_penetration_no_stretch_no_kinks(wavy, sdf):
    rest = wavy
    assert mean_turning_angle(rest) > 0.15  # waves the simulation must keep
    R, t = head_shake(TIMES, amplitude_deg=25, frequency_hz=1.5)
    pos = simulate_hair(rest, TIMES, R, t, sdf)
    rep = simulation_report(rest, pos, TIMES, R, t, sdf)
    assert rep["max_penetration"] < 1e-3
    local = np.einsum("fji,fnkj->fnki", R, pos - t[:, None, None])
    d, _ = sdf.query(local[:, :, 2:].reshape(-1, 3))
    assert np.sum(d < 0.0021) > 100  # the hair does touch the head (clearance 2 mm)
    assert rep["max_length_error"] < 0.01
    lo, hi = rep["turning_angle_ratio"].min(), rep["turning_angle_ratio"].max()
    assert 0.7 < lo and hi < 1.5, (lo, hi)
    assert np.max(turning_angles(pos) - turning_angles(rest)) < 0.8  # no single kink
    # The hair really moves relative to the head (it lags and swings).
    swing = np.linalg.norm(local[:, :, -1] - local[0, :, -1], axis=-1).max(0)
    assert np.median(swing) > 0.01


def test_straight_hair_swings_without_crumpling(rest, sdf):
    R, t = head_shake(TIMES, amplitude_deg=25, frequency_hz=1.5)
    pos = simulate_hair(rest, TIMES, R, t, sdf)
    rep = simulation_report(rest, pos, TIMES, R, t, sdf)
    assert rep["max_penetration"] < 1e-3 and rep["max_length_error"] < 0.01
    # Nearly straight rest hair really bends as it swings, so bound the turning per
    # joint in absolute terms: gentle arcs, no zigzag.
    base = rep["turning_angle_rest"]
    assert base * rep["turning_angle_ratio"].max() < base + 0.08
    assert np.max(turning_angles(pos) - turning_angles(rest)) < 0.8


def test_hair_at_rest_stays_near_rest(rest, sdf):
    R, t = head_still(TIMES)
    pos = simulate_hair(rest, TIMES, R, t, sdf, params=HairSimParams(settle_s=0.0))
    np.testing.assert_array_equal(pos[0], rest)  # no pre-roll: first frame is the rest shape
    drift = np.linalg.norm(pos[-1] - rest, axis=-1)
    assert drift.mean() < 0.005 and drift.max() < 0.02
    # With the default pre-roll the first frame is already at equilibrium.
    pos = simulate_hair(rest, TIMES, R, t, sdf)
    assert np.linalg.norm(pos[-1] - pos[0], axis=-1).max() < 0.005


def test_collisions_hold_hair_on_the_shoulder(sdf):
    """A strand sticking out sideways over the shoulder falls onto it, not through it."""
    k = 12
    s = np.linspace(0, 0.12, k)
    strand = np.stack([0.06 + s, np.full(k, 0.01), np.full(k, -0.16)], 1)[None].astype(np.float32)
    floppy = HairSimParams(bend_frequency_root_hz=5.0, bend_frequency_tip_hz=5.0,
                           global_frequency_root_hz=0.0, global_frequency_tip_hz=0.0,
                           settle_s=0.0)
    times = np.arange(0, 0.6, 1 / 120)
    R, t = head_still(times)
    pos = simulate_hair(strand, times, R, t, sdf, params=floppy)
    d, _ = sdf.query(pos.reshape(-1, 3))
    assert d.min() > -1e-3
    # Without the body the same strand swings down well below the shoulder line.
    empty = SDFGrid(np.ones((4, 4, 4), np.float32), np.full(3, -1.0), 1.0)
    free = simulate_hair(strand, times, R, t, empty, params=floppy)
    assert free[:, 0, -1, 2].min() < pos[:, 0, -1, 2].min() - 0.03


def test_wind_moves_tips_and_varies_in_space(rest, sdf):
    R, t = head_still(TIMES)
    calm = simulate_hair(rest, TIMES, R, t, sdf)
    params = HairSimParams(strand_variation=0.0)
    gusty = simulate_hair(rest, TIMES, R, t, sdf, params=params, wind=Wind(speed=4.0))
    uniform = simulate_hair(rest, TIMES, R, t, sdf, params=params,
                            wind=Wind(speed=4.0, turbulence=0.0))
    assert np.linalg.norm(gusty[-1, :, -1] - calm[-1, :, -1], axis=-1).mean() > 0.01
    # Pairs of strands rooted within 2 cm of each other: their tips move differently
    # in turbulent wind, much more than in a uniform wind.
    roots = rest[:, 0]
    dist = np.linalg.norm(roots[:, None] - roots[None], axis=-1)
    i, j = np.nonzero(np.triu(dist < 0.02, 1))
    assert len(i) > 20

    def pair_spread(pos):
        disp = pos[:, :, -1] - calm[:, :, -1]
        return np.linalg.norm(disp[:, i] - disp[:, j], axis=-1).mean()

    assert pair_spread(gusty) > 1.5 * pair_spread(uniform)


def test_same_seed_same_hair_other_seed_other_hair(rest, sdf):
    R, t = head_shake(TIMES[:40])
    wind = Wind(speed=3.0)
    a = simulate_hair(rest, TIMES[:40], R, t, sdf, wind=wind, seed=3)
    b = simulate_hair(rest, TIMES[:40], R, t, sdf, wind=wind, seed=3)
    c = simulate_hair(rest, TIMES[:40], R, t, sdf, wind=wind, seed=4)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 1e-4
    threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        d = simulate_hair(rest, TIMES[:40], R, t, sdf, wind=wind, seed=3)
    finally:
        numba.set_num_threads(threads)
    np.testing.assert_array_equal(a, d)


def test_roots_follow_the_head_exactly(rest, sdf):
    R, t = head_shake(TIMES, amplitude_deg=30)
    pos = simulate_hair(rest, TIMES, R, t, sdf)
    for k in (0, 1):
        moved = np.einsum("fij,nj->fni", R.astype(np.float64), rest[:, k]) + t[:, None]
        np.testing.assert_allclose(pos[:, :, k], moved, atol=1e-6)


def test_sub_frame_outputs_do_not_change_the_motion(rest, sdf):
    """Asking for motion-blur sub-samples must not change the hair at frame times."""
    frames = np.arange(0, 0.3, 1 / 120)
    dense = (frames[:, None] + np.array([0.0, 1, 2, 3]) / 960).ravel()
    Rf, tf = head_shake(frames)
    Rd, td = head_shake(dense)
    coarse = simulate_hair(rest, frames, Rf, tf, sdf)
    fine = simulate_hair(rest, dense, Rd, td, sdf)[::4]
    assert np.linalg.norm(coarse - fine, axis=-1).max() < 0.002


def test_writes_into_out_in_windows_and_reports_progress(rest, sdf, tmp_path, monkeypatch):
    import dynhair.synth.dynamics as dyn

    R, t = head_shake(TIMES[:30])
    expected = simulate_hair(rest, TIMES[:30], R, t, sdf)
    monkeypatch.setattr(dyn, "_WINDOW_BYTES", rest.nbytes * 7)  # force several windows
    out = np.lib.format.open_memmap(tmp_path / "pos.npy", "w+", np.float32, (30,) + rest.shape)
    calls = []
    got = simulate_hair(rest, TIMES[:30], R, t, sdf, out=out,
                        progress=lambda done, total: calls.append((done, total)))
    assert got is out and len(calls) > 2 and calls[-1] == (30, 30)
    np.testing.assert_array_equal(np.asarray(out), expected)


def test_bad_input_is_explained(rest, sdf):
    R, t = head_still(TIMES[:5])
    with pytest.raises(ValueError, match="rest strands must be"):
        simulate_hair(rest[:, :, :2], TIMES[:5], R, t, sdf)
    with pytest.raises(ValueError, match="strictly increasing"):
        simulate_hair(rest, TIMES[:5][::-1], R, t, sdf)
    with pytest.raises(ValueError, match="one pose per output time"):
        simulate_hair(rest, TIMES[:5], R[:4], t, sdf)
    with pytest.raises(ValueError, match="not rotations"):
        simulate_hair(rest, TIMES[:5], 2 * R, t, sdf)
    bad = rest.copy()
    bad[3, 5] = bad[3, 4]
    with pytest.raises(ValueError, match="strand 3 has a zero-length segment"):
        simulate_hair(bad, TIMES[:5], R, t, sdf)
    with pytest.raises(ValueError, match="out must have shape"):
        simulate_hair(rest, TIMES[:5], R, t, sdf, out=np.empty((4,) + rest.shape, np.float32))
    with pytest.raises(ValueError, match="max_dt"):
        HairSimParams(max_dt=0.0)


def test_turning_angle_metrics():
    zigzag = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [2, 1, 0]], float)
    np.testing.assert_allclose(turning_angles(zigzag), [np.pi / 2, np.pi / 2])
    assert mean_turning_angle(np.stack([zigzag, zigzag])) == pytest.approx(np.pi / 2)
    straight = np.stack([np.linspace(0, 1, 5), np.zeros(5), np.zeros(5)], 1)
    assert mean_turning_angle(straight) == pytest.approx(0.0, abs=1e-7)


def _neighbour_spread(pos, calm, roots, radius=0.02):
    """Mean difference of tip displacement between strands rooted within ``radius``."""
    dist = np.linalg.norm(roots[:, None] - roots[None], axis=-1)
    i, j = np.nonzero(np.triu(dist < radius, 1))
    disp = pos[:, :, -1] - calm[:, :, -1]
    return np.linalg.norm(disp[:, i] - disp[:, j], axis=-1).mean()


def test_hair_friction_makes_neighbours_move_together(rest, sdf):
    R, t = head_still(TIMES)
    calm = simulate_hair(rest, TIMES, R, t, sdf)
    wind = Wind(speed=4.0)
    alone = simulate_hair(rest, TIMES, R, t, sdf, wind=wind)
    together = simulate_hair(rest, TIMES, R, t, sdf, HairSimParams(hair_friction=100.0), wind=wind)
    assert _neighbour_spread(together, calm, rest[:, 0]) < 0.7 * _neighbour_spread(alone, calm, rest[:, 0])
    # still blown by the wind, still inextensible, roots still on the head
    assert np.linalg.norm(together[-1, :, -1] - calm[-1, :, -1], axis=-1).mean() > 0.005
    seg = np.linalg.norm(np.diff(together.astype(np.float64), axis=2), axis=-1)
    rest_seg = np.linalg.norm(np.diff(rest.astype(np.float64), axis=1), axis=-1)
    assert np.abs(seg / rest_seg - 1).max() < 1e-3
    np.testing.assert_allclose(together[:, :, 0], calm[:, :, 0], atol=1e-6)


@pytest.mark.slow  # windows: test_writes_into_out_in_windows_...
def test_hair_friction_output_is_the_same_in_windows_and_on_one_thread(rest, sdf, monkeypatch):
    import dynhair.synth.dynamics as dyn

    R, t = head_shake(TIMES[:30])
    params = HairSimParams(hair_friction=50.0)
    expected = simulate_hair(rest, TIMES[:30], R, t, sdf, params, wind=Wind(speed=3.0))
    monkeypatch.setattr(dyn, "_WINDOW_BYTES", rest.nbytes * 7)  # several windows
    threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        got = simulate_hair(rest, TIMES[:30], R, t, sdf, params, wind=Wind(speed=3.0))
    finally:
        numba.set_num_threads(threads)
    np.testing.assert_array_equal(got, expected)
    with pytest.raises(ValueError, match="hair_friction_radius"):
        HairSimParams(hair_friction=10.0, hair_friction_radius=0.0)
