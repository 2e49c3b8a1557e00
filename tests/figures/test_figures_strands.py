"""Strands over the input (issue 17, item 8): colour = strand id, stable over frames; videos."""

import numpy as np

from dynhair.capture import Camera, load_capture
from dynhair.capture.testing import make_tiny_capture
from dynhair.figures.strands import draw_strands, strand_colours, strands_overlay_video
from dynhair.strands import DynamicStrands

CAM = Camera.look_at([0, -0.5, 0], [0, 0, 0], [0, 0, 1], 96, 72, 60.0)


def _line(x, z0, z1, k=6):
    return np.stack([np.full(k, x), np.zeros(k), np.linspace(z0, z1, k)], 1)


def _colours_drawn(img):
    px = img.reshape(-1, 3)
    return {tuple(c) for c in px[px.max(1) > 0]}


def test_each_strand_keeps_its_colour_whoever_is_drawn_beside_it():
    a, b = _line(-0.03, -0.03, 0.03), _line(0.03, -0.03, 0.03)
    black = np.zeros((72, 96, 3), np.uint8)
    both = draw_strands(black, CAM, np.stack([a, b]), ids=[3, 8])
    alone = draw_strands(black, CAM, b[None], ids=[8])   # another frame, strand 8 alone
    ca, cb = (tuple(int(v) for v in c) for c in strand_colours([3, 8]))
    assert ca != cb
    assert _colours_drawn(both) == {ca, cb} and _colours_drawn(alone) == {cb}


def test_invalid_and_nan_points_are_not_drawn():
    s = np.stack([_line(-0.03, -0.03, 0.03), _line(0.03, -0.03, 0.03)])
    s[1, 3:] = np.nan                                 # trimmed strand: only 3 points real
    img = draw_strands(np.zeros((72, 96, 3), np.uint8), CAM, s, valid=[0, 6])
    assert _colours_drawn(img) == {tuple(int(v) for v in strand_colours([1])[0])}  # not strand 0
    uv, _ = CAM.project(s[1, :3])
    rows = np.flatnonzero(img.max(axis=(1, 2)) > 0)
    lo, hi = sorted(uv[[0, 2], 1])
    assert rows.min() >= np.floor(lo) - 1 and rows.max() <= np.ceil(hi) + 1   # stops at the NaN


def test_overlay_video_has_one_frame_per_frame(tmp_path):
    cap = load_capture(make_tiny_capture(tmp_path / "cap", views=2, frames=4))
    gt = cap.load_ground_truth()
    out = strands_overlay_video(cap, DynamicStrands(gt, gt[0, :, 0]), cap.view_names[0],
                                tmp_path / "v.mp4")
    import av

    with av.open(str(out)) as c:
        frames = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
    assert len(frames) == 4 and frames[0].shape[:2] == (48, 64)
