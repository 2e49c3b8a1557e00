"""One path search for several target frames: the same targets as one search per frame."""

import numpy as np
import pytest

from dynhair.evaluate.prediction import strand_crossing_paths
from dynhair.motion import PathIndex
from dynhair.motion.flow import DenseFlow
from dynhair.predict.targets import collect_targets, collect_targets_multi

W, H = 160, 120


def _strands(n=6, k=9, frames=5, seed=0):
    """(F, N, K, 2) wavy image strands swinging over ``frames`` frames."""
    rng = np.random.default_rng(seed)
    a = np.linspace(0, 1, k)
    x0 = rng.uniform(30, 130, n)
    out = []
    for f in range(frames):
        x = x0[:, None] + 12 * np.sin(3 * a + 0.3 * f + x0[:, None])[...] + 1.5 * f * a
        y = 15 + 80 * a[None].repeat(n, 0) + 0.5 * f
        out.append(np.stack([x, y], 2))
    return np.stack(out)


@pytest.mark.parametrize("transport", [True, False])
def test_multi_frame_targets_equal_separate_calls(transport):
    seq = _strands()
    rows = PathIndex.build(strand_crossing_paths(seq, W, H))
    cols = PathIndex.build(strand_crossing_paths(seq, W, H, direction="vertical"))
    flows = {}
    for f in range(4):
        flows[(f, f + 1)] = np.full((H, W, 2), [0.7, 0.2], np.float32)
        flows[(f + 1, f)] = np.full((H, W, 2), [-0.7, -0.2], np.float32)
    indices = [rows, cols, DenseFlow(flows=flows)]
    t, t_primes = 2, [0, 1, 3, 4, 2]
    seg_ok = np.ones((seq.shape[1], seq.shape[2] - 1), bool)
    seg_ok[0, 3:] = False                                   # a partly hidden strand
    many = collect_targets_multi(seq[t], seg_ok, t, t_primes, indices, transport=transport,
                                 flow_spacing=4.0)
    assert len(many) == len(t_primes)
    for tp, got in zip(t_primes, many):
        one = collect_targets(seq[t], seg_ok, t, tp, indices, transport=transport,
                              flow_spacing=4.0)
        for name in ("offsets", "target", "anchor", "path"):
            assert np.array_equal(getattr(one, name), getattr(got, name)), (tp, name)
    assert many[0].counts.sum() > 0 and many[-2].counts.sum() > 0
    # a frame beyond the paths' reach: no path reaches it
    far = collect_targets_multi(seq[t], seg_ok, t, [9], indices[:2])[0]
    assert far.counts.sum() == 0


def test_path_counts_leave_out_the_dense_flow_samples():
    seq = _strands(n=3)
    rows = PathIndex.build(strand_crossing_paths(seq, W, H))
    flow = DenseFlow(flows={(2, 3): np.full((H, W, 2), [0.5, 0.0], np.float32)})
    both = collect_targets(seq[2], None, 2, 3, [rows, flow], flow_spacing=2.0)
    paths = collect_targets(seq[2], None, 2, 3, [rows])
    assert np.array_equal(both.path_counts, paths.counts)
    assert (both.counts > both.path_counts).all()          # the flow adds samples, no paths
    assert np.array_equal(paths.path_counts, paths.counts)
