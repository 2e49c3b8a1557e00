"""Head motion: proper rotations, rest at t = 0, neck pivot, amplitude, determinism."""

import numpy as np
import pytest

from dynhair.synth.motion import (
    MOTION_KINDS,
    NECK_PIVOT,
    ease_in,
    head_motion,
    head_nod,
    head_shake,
    head_still,
)

TIMES = np.linspace(0, 2.0, 961)


@pytest.mark.parametrize("kind", MOTION_KINDS)
def test_poses_are_rigid_and_start_at_rest(kind):
    R, t = head_motion(kind, TIMES)
    assert R.shape == (len(TIMES), 3, 3) and t.shape == (len(TIMES), 3)
    assert R.dtype == np.float32 and t.dtype == np.float32
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-5)
    assert np.allclose(np.linalg.det(R), 1, atol=1e-5)
    np.testing.assert_allclose(R[0], np.eye(3), atol=1e-7)
    np.testing.assert_allclose(t[0], 0, atol=1e-7)
    # Eased in: the head barely moves over the first few milliseconds.
    R1, t1 = head_motion(kind, np.array([0.005]))
    assert np.abs(R1[0] - np.eye(3)).max() < 1e-4 and np.abs(t1).max() < 1e-5


def test_shake_turns_about_the_neck_pivot_by_the_amplitude():
    R, t = head_shake(TIMES, amplitude_deg=25, frequency_hz=1.5)
    pivot = np.array(NECK_PIVOT)
    np.testing.assert_allclose(R @ pivot + t, np.broadcast_to(pivot, t.shape), atol=1e-6)
    yaw = np.degrees(np.arctan2(R[:, 1, 0], R[:, 0, 0]))
    assert abs(np.abs(yaw).max() - 25) < 0.5
    np.testing.assert_allclose(R[:, 2], np.broadcast_to([0, 0, 1], (len(TIMES), 3)), atol=1e-6)
    # The cranium centre moves sideways: the pivot is not the head centre.
    assert np.abs(t[:, 0]).max() > 0.002
    # Zero crossings 1.5 times a second once eased in.
    late = yaw[TIMES > 0.5]
    crossings = np.sum(np.sign(late[1:]) != np.sign(late[:-1]))
    assert crossings == pytest.approx(2 * 1.5 * 1.5, abs=1)


def test_nod_tips_the_face_down_first():
    R, t = head_nod(TIMES, amplitude_deg=15, frequency_hz=1.2)
    face = np.array([0.0, -0.09, 0.0])
    z = (R @ face + t)[:, 2]
    first = np.argmax(np.abs(z) > 0.005)
    assert z[first] < 0


def test_continuous_in_time_and_deterministic():
    fine = np.linspace(0, 1, 4801)
    R, t = head_motion("wander", fine, seed=4)
    assert np.abs(np.diff(R, axis=0)).max() < 2e-3 and np.abs(np.diff(t, axis=0)).max() < 1e-4
    R2, t2 = head_motion("wander", fine, seed=4)
    R3, _ = head_motion("wander", fine, seed=5)
    np.testing.assert_array_equal(R, R2)
    np.testing.assert_array_equal(t, t2)
    assert np.abs(R - R3).max() > 0.01
    # Sub-frame samples are the same function: sampling at other times agrees.
    Ra, _ = head_motion("shake_nod", fine[::7])
    Rb, _ = head_motion("shake_nod", fine)
    np.testing.assert_array_equal(Ra, Rb[::7])


def test_still_and_ease_in():
    R, t = head_still(TIMES[:3])
    np.testing.assert_array_equal(R, np.broadcast_to(np.eye(3), (3, 3, 3)))
    assert not np.any(t)
    e = ease_in(np.linspace(0, 1, 101), 1.0)
    assert e[0] == 0 and e[-1] == 1 and np.all(np.diff(e) >= 0)


def test_bad_motion_is_explained():
    with pytest.raises(ValueError, match="unknown head motion 'spin'"):
        head_motion("spin", TIMES)
    with pytest.raises(TypeError, match="head motion 'shake'"):
        head_motion("shake", TIMES, speed=3)
    with pytest.raises(ValueError, match="1-D"):
        head_shake(np.zeros((2, 2)))
