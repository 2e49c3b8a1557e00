"""The head-fit measure of ``dynhair info``: small for the true head, clearly larger when
the head is displaced by 1 cm or scaled by 10 %."""

import numpy as np
import pytest

from dynhair.capture import load_capture
from dynhair.capture.head import Head
from dynhair.newcapture.hull_fit import (
    board_card_quad,
    capture_fit_views,
    capture_hull_fit,
    spread_views,
)
from dynhair.synth import make_capture


@pytest.fixture(scope="module")
def cap(tmp_path_factory):
    d = make_capture(tmp_path_factory.mktemp("hullfit") / "c", preset="tiny", seed=1,
                     progress=False, workers=1, views=6, frames=1)
    return load_capture(d)


def test_true_head_reads_small_and_a_wrong_head_reads_large(cap):
    views = capture_fit_views(cap)
    h = views.head
    V = h.vertices.astype(np.float64)
    c = V.mean(0)
    true = views.fit()
    assert len(true.rim_to_mesh_mm) > 200
    assert np.median(true.rim_to_mesh_mm) < 4.0 and true.outside_share < 0.02
    assert np.median(true.rim_to_mesh_mm) < 1.2 * true.mm_per_px   # about one pixel
    wrong_heads = {"1 cm aside": (V + [0.01, 0, 0], True), "1 cm forward": (V + [0, -0.01, 0], True),
                   "10 % bigger": (c + 1.1 * (V - c), True), "10 % smaller": (c + 0.9 * (V - c), False)}
    for name, (wrong, sticks_out) in wrong_heads.items():
        fit = views.fit(Head(wrong, h.faces, h.scalp_vertices))
        assert np.median(fit.rim_to_mesh_mm) > 1.8 * np.median(true.rim_to_mesh_mm), name
        assert (fit.outside_share > 0.1) == sticks_out, name
        assert "mm median" in fit.line()
    assert capture_hull_fit(cap).line() == true.line()


def test_views_spread_round_the_head_and_the_card_grows_the_corner_grid(cap):
    cams = [v.camera for v in cap.views]
    chosen = spread_views(cams, cap.head.vertices.mean(0), 3, start=[2])
    assert len(chosen) == 3 and 2 in chosen
    corners = np.asarray(cap.chessboard["corners_head"], np.float64)
    quad = board_card_quad(corners, cap.chessboard["inner_corners"], margin_squares=1.0)
    step = cap.chessboard["square"]
    assert np.allclose(np.linalg.norm(quad[1] - quad[0]), (cap.chessboard["inner_corners"][0] + 1)
                       * step)
