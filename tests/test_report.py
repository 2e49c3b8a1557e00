"""Rendering of the report (issue 19, item 5): html beside the markdown, the slice figure's row,
the hue-wheel legend."""

from types import SimpleNamespace

import cv2
import numpy as np

from dynhair.motion.figures import hue_wheel, plot_slice_figure
from dynhair.report import (
    _and_list,
    _frames_list,
    _seconds_list,
    _slice_through_hair,
    markdown_to_html,
)


def test_markdown_to_html_keeps_content_and_relative_pictures():
    md = "\n".join(["# dynhair report — `demo/capture`", "", "## Hair masks", "",
                    "IoU *median* 0.9 over **12** masks.", "", "![hair mask](figures/hair_mask.png)",
                    "", "| method | p90 |", "|---|---|", "| paths | 1.5 |", "| dis | 2.0 |", "",
                    "- one", "- two <b>", ""])
    html = markdown_to_html(md, "t")
    assert html.startswith("<!DOCTYPE html>") and "<title>t</title>" in html
    assert "<h1>dynhair report — <code>demo/capture</code></h1>" in html
    assert "<h2>Hair masks</h2>" in html and "<em>median</em>" in html and "<strong>12</strong>" in html
    assert '<figure><img src="figures/hair_mask.png" alt="hair mask"></figure>' in html
    assert "<tr><th>method</th><th>p90</th></tr>" in html and "<tr><td>dis</td><td>2.0</td></tr>" in html
    assert "---" not in html and "<li>two &lt;b&gt;</li>" in html  # escaped, not injected


def test_prose_helpers():
    assert _frames_list([("cam00", 0), ("cam04", 0)]) == "cam00 frame 0, cam04 frame 0"
    assert (_and_list([0, 2, 5]), _and_list([0, 2]), _and_list([3])) == ("0, 2 and 5", "0 and 2", "3")
    assert _seconds_list({"simulation_s": 31.24, "render_s": 2}) == "simulation 31.2 s, render 2.0 s"


def test_slice_row_follows_the_longest_paths_on_hair(tmp_path):
    views = ["cam00", "cam01"]
    cam = SimpleNamespace(height=100, width=80)
    cap = SimpleNamespace(view_names=views, view=lambda name: SimpleNamespace(camera=cam),
                          num_frames=4, root=tmp_path / "capture")
    # cam00: many short paths on row 90 (neck); cam01: two long paths on row 30 (hair) and
    # many on row 60 (a chessboard: not hair)
    rows = {"cam00": ([90] * 12, np.repeat(np.arange(6), 2), np.arange(12) + 5.0),
            "cam01": ([30] * 20 + [60] * 30, np.r_[np.repeat([0, 1], 10), np.repeat([2, 3, 4], 10)],
                      np.r_[np.linspace(20, 40, 20), np.linspace(50, 70, 30)])}
    for v, (sl, path, x) in rows.items():
        (tmp_path / "paths" / v).mkdir(parents=True)
        np.savez(tmp_path / "paths" / v / "paths.npz", slice=np.array(sl), path=path, x=x)
    assert _slice_through_hair(cap, tmp_path, "cam00")[:2] == ("cam01", 60)  # no masks: all count
    for v in views:
        hair = np.zeros((100, 80), np.uint8)
        hair[20:40, 10:45] = 255
        (tmp_path / "hair_masks" / f"{v}_f000002").mkdir(parents=True)
        cv2.imwrite(str(tmp_path / "hair_masks" / f"{v}_f000002" / "mask.png"), hair)
    view, row, cols, n, mean_len = _slice_through_hair(cap, tmp_path, "cam00")
    assert (view, row, cols, n, mean_len) == ("cam01", 30, (20, 40), 2, 10.0)
    assert _slice_through_hair(cap, tmp_path / "none", "cam00")[:3] == ("cam00", 50, None)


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
