"""The slice figure (issue 19, item 5): the row it shows and the hue-wheel legend."""

import cv2
import numpy as np

from dynhair.figures.paths import SliceChoice, hue_wheel, plot_slice_figure, slice_through_hair


def test_slice_row_follows_the_longest_paths_on_hair():
    # cam00: many short paths on row 90 (neck); cam01: two long paths on row 30 (hair) and
    # many on row 60 (a chessboard: not hair)
    samples = {"cam00": (np.array([90] * 12), np.repeat(np.arange(6), 2), np.arange(12) + 5.0),
               "cam01": (np.array([30] * 20 + [60] * 30),
                         np.r_[np.repeat([0, 1], 10), np.repeat([2, 3, 4], 10)],
                         np.r_[np.linspace(20, 40, 20), np.linspace(50, 70, 30)])}
    no_masks = slice_through_hair(samples, {"cam00": None, "cam01": None})
    assert (no_masks.view, no_masks.row) == ("cam01", 60)  # no masks: every sample counts
    hair = np.zeros((100, 80), bool)
    hair[20:40, 10:45] = True
    got = slice_through_hair(samples, {"cam00": hair, "cam01": hair})
    assert got == SliceChoice("cam01", 30, (20, 40), 2, 10.0)
    assert slice_through_hair({}, {}) is None
    assert slice_through_hair({"cam00": samples["cam00"]}, {"cam00": hair}) is None  # none on hair


def test_direction_panel_has_the_hue_wheel(tmp_path):
    T, W, s = 40, 60, 3
    rng = np.random.default_rng(0)
    png = plot_slice_figure(rng.integers(0, 255, (T, W, 3), dtype=np.uint8),
                            rng.uniform(-2, 2, (T, W)), np.full((T, W), 0.8),
                            (np.array([0]), np.zeros(0), np.zeros(0)), tmp_path / "f.png", scale=s)
    fig = cv2.imread(str(png))[:, :, ::-1]
    d = min(64, T * s // 3, W * s // 3)
    x0 = 2 * W * s + 6 - d - 2  # end of the second panel (panels side by side, 6 px gaps)
    got = fig[18 + 2:18 + 2 + d, x0:x0 + d].astype(int)
    assert np.abs(got - hue_wheel(d).astype(int)).max() <= 1
