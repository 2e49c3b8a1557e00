"""`calibrate --align-to`: a calibration expressed in the world of a reference rig."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dynhair.calibrate.compare import align_to, transform_rig
from dynhair.synth.rig import make_rig


def test_align_to_undoes_a_similarity_and_keeps_every_projection():
    truth = make_rig(num_views=6)
    A = Rotation.from_euler("xyz", [20, -35, 70], degrees=True).as_matrix()
    moved = transform_rig(truth, 0.5, A, np.array([0.3, -1.0, 2.0]))   # the board's world
    X = np.random.default_rng(0).normal(scale=0.05, size=(50, 3))
    X_moved = 0.5 * X @ A.T + np.array([0.3, -1.0, 2.0])
    for c, m in zip(truth, moved):
        assert np.allclose(c.project(X)[0], m.project(X_moved)[0], atol=1e-9)
    names = [f"cam{i:02d}" for i in range(6)]
    back = align_to(names, moved, names, truth)
    for c, b in zip(truth, back):
        assert np.allclose(b.center, c.center, atol=1e-9)
        assert np.allclose(b.R, c.R, atol=1e-9)


def test_align_to_needs_three_shared_views():
    truth = make_rig(num_views=4)
    with pytest.raises(ValueError, match="shares 2 views"):
        align_to(["cam00", "cam01"], truth[:2], ["cam00", "cam01", "x", "y"], truth)
