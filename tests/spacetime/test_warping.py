"""§5.1 ribbon warping: neighbours' isocurves moved to t, kept only with enough path support."""

import numpy as np
import pytest
from spacetime_samples import cameras, oracle_indices, swinging_sequence

from dynhair.spacetime.em import resample_uniform
from dynhair.spacetime.warping import RibbonSet, load_ribbons, save_ribbons, warp_ribbons


def _ribbons(seq, t, ids):
    return RibbonSet.from_curves(seq[t, ids], ribbon=np.asarray(ids) // 2)


def test_warping_moves_supported_isocurves_and_drops_unsupported_ones():
    seq = swinging_sequence(n=6, k=14, frames=5)
    cams = cameras()
    # motion paths exist only for strands 0-3: strands 4, 5 have none of their own; move them
    # away from the others so that no path crosses them
    seq[:, 4:] += [0.0, -0.13, 0.0]
    idx = oracle_indices(cams, seq[:, :4])
    ribbons = {t: _ribbons(seq, t, range(6)) for t in range(5)}
    out, stats = warp_ribbons(ribbons, 2, cams, idx, return_stats=True)
    assert stats.tried == {-2: 6, -1: 6, 1: 6, 2: 6}
    assert all(v == 4 for v in stats.kept.values()), stats.kept
    own = out.subset(out.source == 0)
    assert own.num_curves == 6 and np.array_equal(own.points, ribbons[2].points)
    for d in (-2, -1, 1, 2):
        w = out.subset(out.source == d)
        assert w.num_curves == 4
        curves = w.points.reshape(4, -1, 3)
        target = resample_uniform(seq[2, :4], 300)              # dense: ~0.3 mm apart
        # warped isocurves land on frame 2's curves (resampled, so compare to the polyline)
        dist = np.linalg.norm(curves[:, :, None] - target[:, None], axis=3).min(2).mean()
        still = np.linalg.norm(seq[2 + d, :4, :, None] - target[:, None], axis=3).min(2).mean()
        assert still > 5e-4 and dist < 0.35 * still, (d, dist, still)


def test_a_ribbon_is_dropped_when_one_of_its_isocurves_lacks_paths():
    seq = swinging_sequence(n=4, k=14, frames=3)
    cams = cameras()
    seq[:, 3:] += [0.0, -0.13, 0.0]                # strand 3 has no paths; ribbon 1 = {2, 3}
    idx = oracle_indices(cams, seq[:, :3])
    ribbons = {t: _ribbons(seq, t, range(4)) for t in range(3)}
    whole = warp_ribbons(ribbons, 1, cams, idx, deltas=(-1, 1))
    each = warp_ribbons(ribbons, 1, cams, idx, deltas=(-1, 1), whole_ribbon=False)
    assert (whole.source != 0).sum() == 4        # ribbon 0 (2 isocurves) from each side
    assert (each.source != 0).sum() == 6         # isocurves 0, 1, 2 from each side
    stricter = warp_ribbons(ribbons, 1, cams, idx, deltas=(-1, 1), min_paths=10 ** 6)
    assert (stricter.source != 0).sum() == 0


def test_sequence_ends_and_roundtrip(tmp_path):
    seq = swinging_sequence(n=2, k=6, frames=2)
    r = {0: _ribbons(seq, 0, [0, 1])}
    assert warp_ribbons(r, 0, cameras(), oracle_indices(cameras(), seq)).num_curves == 2
    with pytest.raises(KeyError, match="frame 5"):
        warp_ribbons(r, 5, [], [])
    save_ribbons(tmp_path / "ribbons.npz", r[0])
    back = load_ribbons(tmp_path / "ribbons.npz")
    assert np.array_equal(back.points, r[0].points) and np.array_equal(back.offsets, r[0].offsets)
    np.savez(tmp_path / "bad.npz", points=np.zeros((2, 3)))
    with pytest.raises(ValueError, match="missing"):
        load_ribbons(tmp_path / "bad.npz")


class _ShiftFlow:
    """A stand-in dense flow: every image point moves 0.5 px right per frame."""

    direction = "flow"

    def advect(self, points, t, t_prime):
        return np.asarray(points, np.float64) + [0.5 * (t_prime - t), 0.0]


def test_the_filter_counts_motion_paths_not_dense_flow_samples():
    seq = swinging_sequence(n=4, k=14, frames=3)
    cams = cameras()
    seq[:, 3:] += [0.0, -0.13, 0.0]                # strand 3 has no motion path
    paths = oracle_indices(cams, seq[:, :3])
    both = [list(v) if isinstance(v, (list, tuple)) else [v] for v in paths]
    both = [v + [_ShiftFlow()] for v in both]
    ribbons = {t: _ribbons(seq, t, range(4)) for t in range(3)}
    kw = dict(deltas=(-1, 1), whole_ribbon=False, return_stats=True)
    _, by_paths = warp_ribbons(ribbons, 1, cams, both, **kw)
    _, by_targets = warp_ribbons(ribbons, 1, cams, both, count="targets", **kw)
    _, paths_alone = warp_ribbons(ribbons, 1, cams, paths, **kw)
    assert by_paths.kept == paths_alone.kept == {-1: 3, 1: 3}    # the flow adds no path
    assert by_targets.kept == {-1: 4, 1: 4}        # its samples pass the pathless isocurve
    with pytest.raises(ValueError, match="count"):
        warp_ribbons(ribbons, 1, cams, both, count="flows")


def test_a_cache_computes_each_source_frames_visibility_once_with_the_same_result():
    seq = swinging_sequence(n=4, k=10, frames=6)
    cams = cameras()
    idx = oracle_indices(cams, seq)
    ribbons = {t: _ribbons(seq, t, range(4)) for t in range(6)}
    calls = {"plain": [], "cached": []}

    def counting(name):
        def visibility(curves, frame):
            calls[name].append(frame)
            return np.ones((len(cams),) + curves.shape[:2], bool)
        return visibility

    cache = {}
    for t in range(6):
        window = {f: ribbons[f] for f in range(max(0, t - 2), min(6, t + 3))}
        plain = warp_ribbons(window, t, cams, idx, visibility=counting("plain"))
        cached = warp_ribbons(window, t, cams, idx, visibility=counting("cached"), cache=cache)
        assert np.array_equal(plain.points, cached.points)
        assert np.array_equal(plain.source, cached.source)
        assert set(cache) <= set(range(t - 2, t + 3))          # pruned to the window
    assert len(calls["plain"]) == 2 * 2 + 2 * 3 + 2 * 4         # once per (t, Δ)
    assert sorted(calls["cached"]) == list(range(6))          # once per source frame
    # another RibbonSet for a cached frame is not mistaken for the cached one
    moved = {f: RibbonSet.from_curves(seq[f] + 0.001) for f in (4, 5)}
    again = warp_ribbons({5: ribbons[5], 4: moved[4]}, 5, cams, idx, deltas=(-1,),
                         visibility=counting("cached"), cache=cache)
    fresh = warp_ribbons({5: ribbons[5], 4: moved[4]}, 5, cams, idx, deltas=(-1,),
                         visibility=counting("plain"))
    assert calls["cached"][-1] == 4 and np.array_equal(again.points, fresh.points)
