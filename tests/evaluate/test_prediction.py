"""Prediction evaluation: oracle paths beat no motion, DIS baseline runs, table, errors."""

import numpy as np
import pytest

from dynhair.capture import Camera
from dynhair.evaluate.prediction import (
    evaluate_prediction,
    format_prediction_table,
    share_of_no_motion,
    strand_crossing_paths,
)
from dynhair.motion import PathIndex


@pytest.fixture(scope="module")
def tiny_capture(tmp_path_factory):
    from dynhair.capture import load_capture
    from dynhair.synth import make_capture

    root = make_capture(tmp_path_factory.mktemp("pred") / "cap", preset="tiny", seed=1,
                        progress=False, frames=5, strands=150, points=10)
    return load_capture(root)


def _oracle(capture):
    gt = capture.load_ground_truth()
    out = {}
    for v in capture.view_names:
        cam = capture.view(v).camera
        uv = np.stack([cam.project(f.reshape(-1, 3))[0].reshape(*f.shape[:2], 2) for f in gt])
        out[v] = PathIndex.build(strand_crossing_paths(uv, cam.width, cam.height))
    return out


def test_oracle_paths_beat_no_motion_and_table_formats(tiny_capture):
    res = evaluate_prediction(tiny_capture, _oracle(tiny_capture), deltas=(-1, 1), max_strands=60,
                              frames=[2])
    assert res["num_strands"] == 60 and res["points_per_strand"] == 10
    for d in (-1, 1):
        paths = res["methods"]["paths"]["point"][d]
        zero = res["methods"]["zero"]["point"][d]
        assert paths["n"] == zero["n"] == 600
        assert paths["mean"] < zero["mean"]
        # the located particles (≥ 2 views see them) are a subset, scored the same way
        located = res["methods"]["zero"]["point_located"][d]
        assert 0 < located["n"] <= zero["n"]
        assert share_of_no_motion(res, "paths", d, "point_located") < 1
        assert np.isfinite(res["methods"]["dis"]["point"][d]["mean"])
        assert 0 <= res["dis_coverage"][d] <= 1
    table = format_prediction_table(res, "tiny")
    assert "| tiny | 1 | paths |" in table and "| tiny | -1 | dis |" in table


def test_head_roots_are_held(tiny_capture):
    res = evaluate_prediction(tiny_capture, _oracle(tiny_capture), deltas=(1,), max_strands=20,
                              frames=[1], methods=("paths", "zero"), roots="head")
    assert res["roots"] == "head" and "dis" not in res["methods"]
    with pytest.raises(ValueError, match="roots"):
        evaluate_prediction(tiny_capture, {}, deltas=(1,), roots="fixed")
    with pytest.raises(ValueError, match="unknown method"):
        evaluate_prediction(tiny_capture, {}, deltas=(1,), methods=("zero", "flow"))


def test_too_few_frames_is_a_clear_error(tiny_capture):
    with pytest.raises(ValueError, match="too few"):
        evaluate_prediction(tiny_capture, {}, deltas=(-3, 3), methods=("zero",))


def test_oracle_method_is_the_ceiling_of_noisy_paths(tiny_capture):
    # paths = the oracle's crossings with 1.5 px of noise: the built-in oracle must do better
    rng = np.random.default_rng(3)
    noisy = {}
    for v, idx in _oracle(tiny_capture).items():
        p = idx.paths
        from dynhair.motion.paths import MotionPaths

        x = p.x + rng.normal(0, 1.5, p.x.shape).astype(np.float32)
        noisy[v] = PathIndex.build(MotionPaths(p.path, p.slice, p.t, x, p.confidence, p.direction,
                                               p.width, p.height, p.num_frames))
    res = evaluate_prediction(tiny_capture, noisy, deltas=(-1, 1), max_strands=60, frames=[2],
                              methods=("paths", "oracle", "zero"), roots="head")
    for d in (-1, 1):
        m = {k: res["methods"][k]["point"][d]["mean"] for k in ("paths", "oracle", "zero")}
        assert m["oracle"] < m["paths"] and m["oracle"] < m["zero"], m
    assert "| tiny | 1 | oracle |" in format_prediction_table(res, "tiny")


def test_motion_incoherence_tells_wisps_from_independent_strands():
    from dynhair.evaluate.prediction_limits import motion_incoherence

    rng = np.random.default_rng(0)
    x = np.zeros((400, 6, 3))
    x[..., 2] = np.linspace(0, 0.05, 6)
    x[..., :2] += rng.uniform(0, 0.01, (400, 1, 2))
    together = x + [0.002, 0.0, 0.001]                            # one wisp, one motion
    alone = x + rng.normal(0, 0.002, (400, 1, 3))                 # every strand on its own
    assert motion_incoherence(x, together) < 1e-9
    assert motion_incoherence(x, alone) > 0.8


def test_oracle_has_column_paths_that_see_a_flat_strand_move():
    from dynhair.evaluate.prediction import _oracle_index

    cam = Camera.look_at([0, -1, 0], [0, 0, 0], [0, 0, 1], 120, 90, 50.0)
    flat = np.stack([np.linspace(-0.1, 0.1, 9), np.zeros(9), np.zeros(9)], 1)
    gt = np.stack([flat, flat + [0, 0, -0.01]])[:, None]           # (2, 1, 9, 3): moves down
    rows, cols = _oracle_index(cam, gt, np.ones((1, 9), bool), 0, 1, 2)
    assert (rows.paths.direction, cols.paths.direction) == ("horizontal", "vertical")
    assert rows.paths.num_paths == 0 and cols.paths.num_paths > 20     # one per column
    y = cols.paths.x.reshape(-1, 2)                                # (path, frame) image y
    uv = cam.project(gt[:, 0].reshape(-1, 3))[0].reshape(2, 9, 2)
    assert np.allclose(y[:, 0], uv[0, :, 1].mean(), atol=0.05)     # on the strand at t
    assert np.allclose(y[:, 1], uv[1, :, 1].mean(), atol=0.05)     # and where it is at t + 1


def test_along_strand_ceiling_recovers_lifting_and_not_sliding():
    from dynhair.evaluate.prediction_limits import along_strand_ceiling

    # a strand along the scalp that bends round and hangs down; lifting the scalp part pulls
    # the hanging part up *along itself* (no view sees that), yet its lengths from the root
    # tell where it went
    th = np.linspace(0, np.pi / 2, 8)[1:-1]
    s = np.r_[np.c_[np.linspace(0, 0.05, 6), np.zeros(6), np.zeros(6)],
              np.c_[0.05 + 0.01 * np.sin(th), np.zeros(6), -0.01 + 0.01 * np.cos(th)],
              np.c_[np.full(6, 0.06), np.zeros(6), -np.linspace(0.01, 0.06, 6)]][None]
    a = 0.05
    R = np.array([[np.cos(a), 0, -np.sin(a)], [0, 1, 0], [np.sin(a), 0, np.cos(a)]])
    lift = s.copy()
    lift[0, :6] = s[0, :6] @ R.T
    lift[0, 6:] = s[0, 6:] + (lift[0, 5] - s[0, 5])              # the rest follows rigidly
    assert along_strand_ceiling(s, lift) < 0.15
    # a circular arc sliding along its own circle: nothing across, nothing to recover
    th = np.linspace(0, np.pi / 2, 12)
    arc = 0.05 * np.c_[np.cos(th), np.sin(th), np.zeros(12)][None]
    th2 = th + 0.1
    slid = 0.05 * np.c_[np.cos(th2), np.sin(th2), np.zeros(12)][None]
    assert along_strand_ceiling(arc, slid) > 0.3


def test_image_motion_incoherence_counts_motion_across_strands_only():
    from dynhair.evaluate.prediction_limits import image_motion_incoherence

    cam = Camera.look_at([0, -1, 0], [0, 0, 0], [0, 0, 1], 200, 200, 40.0)
    rng = np.random.default_rng(0)
    x = np.zeros((60, 8, 3))
    x[..., 0] = rng.uniform(-0.02, 0.02, (60, 1))                # vertical strands
    x[..., 2] = np.linspace(-0.03, 0.03, 8)
    seen = np.ones((60, 8), bool)
    slide = np.zeros_like(x)
    slide[..., 2] = rng.normal(0, 0.003, (60, 1))                  # each slides its own way
    across = np.zeros_like(x)
    across[..., 0] = 0.001
    assert image_motion_incoherence(cam, x, x + across + slide, seen) < 1e-6
    alone = np.zeros_like(x)
    alone[..., 0] = rng.normal(0, 0.001, (60, 1))                  # each moves across alone
    assert image_motion_incoherence(cam, x, x + alone, seen) > 0.8
    hidden = seen.copy()
    hidden[:30] = False                                            # only visible hair counts
    assert np.isfinite(image_motion_incoherence(cam, x, x + alone, hidden))


def test_capture_limits_of_a_synthetic_capture(tiny_capture):
    from dynhair.evaluate.prediction_limits import capture_limits

    lim = capture_limits(tiny_capture, [1, 2])
    assert set(lim) == {"ideal", "constant_velocity", "incoherence_3d", "across_2d"}
    assert 0 <= lim["ideal"] < 1 and 0 <= lim["constant_velocity"] < 1, lim
    with pytest.raises(ValueError, match="frames"):
        capture_limits(tiny_capture, [tiny_capture.num_frames - 1])


def test_constant_velocity_error_of_uniform_acceleration():
    from dynhair.evaluate.prediction_limits import constant_velocity_error

    x = np.zeros((3, 2, 4, 3))
    for i, t in enumerate((0.5, 1.5, 2.5)):                        # x = a t² / 2, a = 2 mm
        x[i, ..., 0] = 0.002 * t * t / 2
    # |2x(t) - x(t-1) - x(t+1)| = a; no motion: x(t+1) - x(t) = a (t + 1/2) = 2a
    assert constant_velocity_error(*x) == pytest.approx(0.5)


def test_prediction_figure_draws_and_scores_the_drawn_strands(tiny_capture, tmp_path):
    import cv2

    from dynhair.evaluate.prediction import prediction_sample
    from dynhair.figures.prediction import draw_prediction

    view = tiny_capture.view_names[0]
    out = tmp_path / "fig" / "prediction.png"
    res = prediction_sample(tiny_capture, _oracle(tiny_capture), view, 1, delta=2, draw=10)
    draw_prediction(tiny_capture.view(view).camera, tiny_capture.view(view).source.read(3), res,
                    out, width=400)
    img = cv2.imread(str(out))
    assert img is not None and img.shape[1] == 400
    assert len(res.start) == 10 and res.paths_mm < res.zero_mm   # oracle paths help
    # the three colours are there: grey start, green truth, red prediction
    b, g, r = (img[..., c].astype(int) for c in range(3))
    assert ((g > 150) & (r < 120) & (b < 120)).sum() > 100
    assert ((r > 150) & (g < 120) & (b < 120)).sum() > 100
    with pytest.raises(KeyError, match="no motion paths"):
        prediction_sample(tiny_capture, {}, view, 1)
    with pytest.raises(ValueError, match="must lie in"):
        prediction_sample(tiny_capture, _oracle(tiny_capture), view, 3, delta=3)


def test_visibility_from_geometry_is_the_renderers(tiny_capture):
    """Visibility from geometry (what captures without GT visibility and reconstructed
    strands use) sees what the synthetic renderer's GT visibility says is seen."""
    from dynhair.capture import read_gt_visibility
    from dynhair.geometry.visibility import strand_visibility

    cap, t = tiny_capture, 2
    strands = cap.load_ground_truth(t, t + 1)[0]
    R, T = cap.head_pose(t)
    head = cap.head.vertices.astype(np.float64) @ R.T + T
    ours = strand_visibility([cap.view(v).camera for v in cap.view_names], strands, head,
                             cap.head.faces)
    assert ours.shape == (len(cap.view_names),) + strands.shape[:2]
    for v, seen in zip(cap.view_names, ours):
        gt = read_gt_visibility(cap, v, [t])[0]
        assert 0.05 < gt.mean() < 0.95                  # some hair is hidden, some seen
        assert (seen == gt).mean() > 0.99
