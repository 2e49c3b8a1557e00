import numpy as np

from dynhair.evaluate.strands import resample_polylines_every, score_sequence, score_strands


def _gt(n=20):
    rng = np.random.default_rng(0)
    z = np.linspace(0, -0.12, 25)
    s = np.zeros((n, 25, 3))
    s[:, :, 0] = rng.uniform(-0.05, 0.05, n)[:, None] + 0.01 * np.sin(z * 30)[None]
    s[:, :, 1] = rng.uniform(-0.05, 0.05, n)[:, None]
    s[:, :, 2] = z[None]
    return s


def test_perfect_reversed_and_seen_only():
    gt = _gt()
    k = gt.shape[1]
    perfect = score_strands(gt, np.full(len(gt), k), gt)
    for r in perfect.seen_signed + perfect.all_unsigned:
        assert r.f1 > 0.99
    rev = score_strands(gt[:, ::-1], np.full(len(gt), k), gt)
    assert rev.at(0.003, signed=True).f1 == 0.0 and rev.at(0.003, signed=False).f1 > 0.99
    seen = np.zeros(gt.shape[:2], int)
    seen[:10] = 2                                          # half the strands seen
    half = score_strands(gt[:10], np.full(10, k), gt, seen)
    assert half.at(0.003).recall > 0.99                    # all of the seen hair
    assert abs(half.at(0.003, seen=False).recall - 0.5) < 0.05
    assert abs(half.seen_fraction - 0.5) < 0.05


def test_valid_counts_and_ungrown_roots():
    gt = _gt(4)
    valid = np.array([25, 13, 1, 0])
    sc = score_strands(gt, valid, gt)
    assert sc.num_grown == 2 and sc.at(0.002).precision > 0.99
    assert 0.3 < sc.at(0.002, seen=False).recall < 0.5
    seq = score_sequence(np.stack([gt, gt]), np.stack([valid, valid]), np.stack([gt, gt]))
    assert len(seq) == 2 and seq[1].as_dict()["num_grown"] == 2


def test_resampling_spacing():
    p, o, v = resample_polylines_every(_gt(3).reshape(-1, 3), [0, 25, 50, 75], 0.001)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    inner = np.ones(len(seg), bool)
    inner[o[1:-1] - 1] = False
    assert seg[inner].max() <= 0.001 + 1e-9 and len(o) == 4


def test_match_oriented_agrees_with_brute_force_and_precision_recall():
    from dynhair.evaluate.geometry import THRESHOLDS, match_oriented, precision_recall

    rng = np.random.default_rng(7)
    a, b = rng.uniform(0, 0.02, (3000, 3)), rng.uniform(0, 0.02, (2000, 3))
    ta, tb = rng.normal(size=(3000, 3)), rng.normal(size=(2000, 3))
    ta /= np.linalg.norm(ta, axis=1, keepdims=True)
    tb /= np.linalg.norm(tb, axis=1, keepdims=True)
    hit = match_oriented(a, ta, b, tb)
    dist = np.linalg.norm(a[:, None] - b[None], axis=2)      # every pair, the reference
    dots = ta @ tb.T
    for k, (d, ang) in enumerate(THRESHOLDS):
        cos = np.cos(np.deg2rad(ang))
        for col, signed in ((0, True), (1, False)):
            ref = ((dist <= d) & ((dots if signed else np.abs(dots)) >= cos)).any(1)
            np.testing.assert_array_equal(hit[:, k, col], ref)
            pr = precision_recall(a, ta, b, tb, dist_m=d, angle_deg=ang, signed=signed)
            assert abs(ref.mean() - pr.precision) < 1e-12
