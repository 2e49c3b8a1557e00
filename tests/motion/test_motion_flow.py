"""DenseFlow: DIS flows of a view as a §4.2 target source (advection, caching, targets)."""

import numpy as np
import pytest

from dynhair.motion.flow import DenseFlow
from dynhair.predict.predict import predict_strands_2d
from dynhair.predict.targets import collect_targets


class _Frames:
    """A textured image translated by (vx, vy) px per frame."""

    def __init__(self, n=4, vx=1.5, vy=-0.5, size=(96, 72), seed=0):
        import cv2

        w, h = size
        rng = np.random.default_rng(seed)
        big = cv2.GaussianBlur(rng.uniform(0, 255, (h + 40, w + 40)).astype(np.float32), (0, 0), 1.5)
        self.frames = []
        for t in range(n):
            m = np.float32([[1, 0, -20 + vx * t], [0, 1, -20 + vy * t]])
            g = cv2.warpAffine(big, m, (w, h), flags=cv2.INTER_CUBIC)
            g = np.clip((g - g.min()) / (np.ptp(g) + 1e-9) * 255, 0, 255).astype(np.uint8)
            self.frames.append(np.repeat(g[..., None], 3, axis=2))
        self.reads = 0

    def read(self, t):
        self.reads += 1
        return self.frames[t]


def _constant_flows(n, vx, vy, size=(40, 30)):
    w, h = size
    f = np.zeros((h, w, 2), np.float32)
    f[..., 0], f[..., 1] = vx, vy
    fwd = {(t, t + 1): f for t in range(n - 1)}
    back = {(t + 1, t): -f for t in range(n - 1)}
    return {**fwd, **back}


def test_advect_chains_given_flows_both_ways():
    flow = DenseFlow(flows=_constant_flows(4, 1.0, 0.5))
    pts = np.array([[10.0, 10.0], [20.0, 5.0]])
    np.testing.assert_allclose(flow.advect(pts, 0, 3), pts + [3.0, 1.5], atol=1e-5)
    np.testing.assert_allclose(flow.advect(pts, 3, 1), pts - [2.0, 1.0], atol=1e-5)
    np.testing.assert_array_equal(flow.advect(pts, 2, 2), pts)
    # a point pushed out of the image has no target
    assert np.isnan(flow.advect(np.array([[39.2, 10.0]]), 0, 2)).all()


def test_dis_flows_are_computed_once_per_ordered_pair_and_track_a_translation():
    src = _Frames()
    flow = DenseFlow(src)
    pts = np.array([[48.0, 36.0], [30.0, 40.0]])
    out = flow.advect(pts, 0, 2)
    np.testing.assert_allclose(out, pts + 2 * np.array([1.5, -0.5]), atol=0.25)
    flow.advect(pts, 1, 2)                       # (1, 2) already computed
    assert flow.computed == 2
    flow.advect(pts, 2, 1)                       # backward: its own flow
    assert flow.computed == 3 and src.reads == 3  # each frame decoded once


def test_cache_is_bounded():
    flow = DenseFlow(_Frames(n=4), max_cached=1)
    flow.advect(np.array([[48.0, 36.0]]), 0, 3)
    assert len(flow._flows) == 1 and len(flow._grey) == 1


def test_flow_targets_are_the_advected_polyline_samples():
    flow = DenseFlow(flows=_constant_flows(2, 2.0, 0.0))
    strand = np.stack([np.full(5, 20.0), np.linspace(5, 25, 5)], axis=1)[None]
    tg = collect_targets(strand, None, 0, 1, [flow], spacing=1.0)
    assert tg.counts[0] == 20                   # one per px of the 20 px polyline
    np.testing.assert_allclose(tg.target - tg.anchor, np.tile([2.0, 0.0], (20, 1)), atol=1e-5)
    np.testing.assert_allclose(tg.anchor[:, 0], 20.0)
    # hidden segments give no target
    seg_ok = np.array([[True, True, False, False]])
    assert collect_targets(strand, seg_ok, 0, 1, [flow]).counts[0] == 10


def test_prediction_moves_a_strand_with_the_flow():
    flow = DenseFlow(flows=_constant_flows(2, 2.0, 1.0))
    a = np.linspace(0, 20, 9)
    strand = np.stack([15 + 0.02 * a ** 2, 5 + a], axis=1)[None]
    # the root held where it goes (as §5.3 holds it): the rest follows the flow targets
    moved, support = predict_strands_2d(strand, 0, 1, [flow], fix_root=strand[:, 0] + [2.0, 1.0])
    assert support[0] > 0
    np.testing.assert_allclose(moved[0], strand[0] + [2.0, 1.0], atol=0.2)  # of 2.2 px


def test_only_consecutive_pairs():
    with pytest.raises(ValueError, match="consecutive"):
        DenseFlow(flows={}).flow(0, 2)


def test_flows_stored_on_disk_are_read_by_a_later_flow_with_the_same_targets(tmp_path):
    frames = _Frames(n=4)
    first = DenseFlow(frames, cache_dir=tmp_path / "cam00")
    uv = np.array([[[20.0, 20.0], [40.0, 30.0], [60.0, 40.0]]])
    before = collect_targets(uv, None, 0, 3, [first], flow_spacing=5.0)
    back = collect_targets(uv, None, 3, 1, [first], flow_spacing=5.0)
    assert first.computed == 5 and first.read == 0
    assert len(list((tmp_path / "cam00").glob("*.npz"))) == 5
    assert not list((tmp_path / "cam00").glob(".*"))        # no temporary file left
    reads = frames.reads
    later = DenseFlow(frames, cache_dir=tmp_path / "cam00")  # another pass or process
    again = collect_targets(uv, None, 0, 3, [later], flow_spacing=5.0)
    again_back = collect_targets(uv, None, 3, 1, [later], flow_spacing=5.0)
    assert later.computed == 0 and later.read == 5 and frames.reads == reads
    for a, b in ((before, again), (back, again_back)):
        assert np.array_equal(a.target, b.target) and np.array_equal(a.offsets, b.offsets)
    # float16 storage: within a hundredth of a pixel of the float32 flow
    plain = collect_targets(uv, None, 0, 3, [DenseFlow(frames)], flow_spacing=5.0)
    assert np.abs(plain.target - before.target).max() < 0.01
    # a damaged file is recomputed and replaced
    victim = sorted((tmp_path / "cam00").glob("*.npz"))[0]
    victim.write_bytes(b"not a flow")
    fixer = DenseFlow(frames, cache_dir=tmp_path / "cam00")
    fixer.advect(np.array([[20.0, 20.0]]), 0, 3)
    fixer.advect(np.array([[20.0, 20.0]]), 3, 1)
    assert fixer.computed == 1 and fixer.read == 4
    assert DenseFlow(frames, cache_dir=tmp_path / "cam00")._read_cached((0, 1)) is not None


def test_threads_with_their_own_flows_share_one_cache_folder(tmp_path):
    """§5's items keep one DenseFlow per thread over one cache folder: writers of the same
    pair at the same moment must not take each other's temporary file."""
    from concurrent.futures import ThreadPoolExecutor

    frames = _Frames(n=6)
    pts = np.array([[20.0, 20.0], [50.0, 35.0]])

    def advect(_):
        flow = DenseFlow(frames, cache_dir=tmp_path / "cam00")
        return flow.advect(pts, 0, 5), flow.advect(pts, 5, 0)

    with ThreadPoolExecutor(4) as pool:
        results = list(pool.map(advect, range(8)))
    for fwd, back in results[1:]:
        assert np.array_equal(fwd, results[0][0]) and np.array_equal(back, results[0][1])
    assert len(list((tmp_path / "cam00").glob("*.npz"))) == 10
    assert not list((tmp_path / "cam00").glob(".*"))
