import numpy as np

from dynhair.evaluate.strands import score_strands
from dynhair.spacetime.frame import GrowParams, frame_strands


def _curtain(n=12):
    """Vertical GT strands 10 cm long hanging from z = 0, 4 mm apart, with a gentle bend."""
    z = np.linspace(0, -0.1, 51)
    x = np.arange(n) * 0.004
    s = np.zeros((n, 51, 3))
    s[:, :, 0] = x[:, None]
    s[:, :, 1] = 0.02 * np.sin(-z * 10)[None]
    s[:, :, 2] = z[None]
    return s


def test_per_frame_strands_follow_the_ribbons_and_warm_start():
    gt = _curtain()
    ribbons = gt.reshape(-1, 3)
    offsets = np.arange(len(gt) + 1) * gt.shape[1]
    roots = gt[:, 0]
    dirs = gt[:, 1] - gt[:, 0]
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    for method in ("euclidean", "diffusion"):
        fs = frame_strands(ribbons, offsets, roots, dirs, None, None,
                           GrowParams(distance_method=method))
        assert fs.strands.shape == (12, 100, 3) and fs.valid.dtype == np.int16
        assert fs.direction.shape == fs.grid.shape + (3,)
        sc = score_strands(fs.strands, fs.valid, gt).at(0.003, signed=True)
        assert sc.precision > 0.8 and sc.recall > 0.8, (method, sc)
    again = frame_strands(ribbons, offsets, roots, dirs, None, None, GrowParams(), init_field=fs)
    np.testing.assert_allclose(again.strands, fs.strands, atol=2e-3)
    assert set(again.seconds) == {"grid", "direction", "distance", "grow"}
