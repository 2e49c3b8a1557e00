"""Prediction evaluation: oracle paths beat no motion, DIS baseline runs, table, errors."""

import numpy as np
import pytest

from dynhair.capture import Camera
from dynhair.evaluate.prediction import (evaluate_prediction, format_prediction_table,
                                         strand_crossing_paths, triangulate_points)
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


def test_triangulation_recovers_points_from_two_views():
    cams = [Camera.look_at(eye, [0, 0, 0], [0, -1, 0], 160, 120, 40.0)
            for eye in ([0, 0, -0.5], [0.4, 0.0, -0.3], [0, 0.4, -0.3])]
    rng = np.random.default_rng(0)
    X = rng.uniform(-0.03, 0.03, (50, 3))
    uv = np.stack([c.project(X)[0] for c in cams])
    valid = np.ones((3, 50), bool)
    valid[1:, :5] = False                                # seen by one view only
    valid[2, 5:10] = False                               # two views
    out, ok = triangulate_points(cams, uv, valid)
    assert not ok[:5].any() and np.isnan(out[:5]).all()
    np.testing.assert_allclose(out[5:], X[5:], atol=1e-9)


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
    from dynhair.evaluate.prediction import motion_incoherence

    rng = np.random.default_rng(0)
    x = np.zeros((400, 6, 3))
    x[..., 2] = np.linspace(0, 0.05, 6)
    x[..., :2] += rng.uniform(0, 0.01, (400, 1, 2))
    together = x + [0.002, 0.0, 0.001]                            # one wisp, one motion
    alone = x + rng.normal(0, 0.002, (400, 1, 3))                 # every strand on its own
    assert motion_incoherence(x, together) < 1e-9
    assert motion_incoherence(x, alone) > 0.8


def test_prediction_figure_draws_and_scores_the_drawn_strands(tiny_capture, tmp_path):
    import cv2

    from dynhair.evaluate.prediction_figure import prediction_figure

    view = tiny_capture.view_names[0]
    out = tmp_path / "fig" / "prediction.png"
    res = prediction_figure(tiny_capture, _oracle(tiny_capture), view, 1, out, delta=2, draw=10,
                            width=400)
    img = cv2.imread(str(out))
    assert img is not None and img.shape[1] == 400
    assert res["strands"] == 10 and res["paths_mm"] < res["zero_mm"]   # oracle paths help
    # the three colours are there: grey start, green truth, red prediction
    b, g, r = (img[..., c].astype(int) for c in range(3))
    assert ((g > 150) & (r < 120) & (b < 120)).sum() > 100
    assert ((r > 150) & (g < 120) & (b < 120)).sum() > 100
    with pytest.raises(KeyError, match="no motion paths"):
        prediction_figure(tiny_capture, {}, view, 1, out)
    with pytest.raises(ValueError, match="must lie in"):
        prediction_figure(tiny_capture, _oracle(tiny_capture), view, 3, out, delta=3)
