"""The viewer page in a real browser: Debian's headless ``chromium`` with software WebGL.

Loads the page from disk, waits for the first frame drawn, takes a screenshot, checks that
strands are drawn (the hair region differs from the white background), moves the slider
(the page's ``#slide=K``: it sets the slider and fires its input event, as a hand would)
and checks that the picture changes, and that the console shows no errors. Skipped where
there is no chromium; under CI (``CI=true``) it fails instead (``.ci/run`` installs it).
"""

import numpy as np
import pytest
from PIL import Image

from dynhair.figures.browser import find_chromium, page_state, screenshot
from dynhair.figures.viewer import ViewerScene, camera_frusta, polyline_frames, write_viewer
from dynhair.strands import StrandSet
from shared_data import in_ci

CHROMIUM = find_chromium()


def _need_chromium():
    if CHROMIUM is None:
        reason = "no chromium on PATH (apt-get install chromium)"
        if in_ci():
            pytest.fail(f"CI run: {reason}")
        pytest.skip(reason)


def _scene(T=6, N=400, K=16):
    """Strands on a sphere swinging from side to side over the frames (frame 0 in the
    middle, frame 2 near one side), a head, a camera."""
    rng = np.random.default_rng(0)
    d = rng.normal(size=(N, 3))
    d[:, 2] = np.abs(d[:, 2])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    roots = 0.09 * d
    s = np.linspace(0, 1, K)[None, :, None]
    frames = []
    for t in range(T):
        swing = np.array([0.25 * np.sin(2 * np.pi * t / T), 0.0, -1.0])
        frames.append(StrandSet.from_dense(roots[:, None] + 0.2 * s * (0.4 * d + swing)[:, None]))
    u, v = np.meshgrid(np.linspace(0, np.pi, 12), np.linspace(0, 2 * np.pi, 16))
    verts = 0.085 * np.stack([np.sin(u) * np.cos(v), np.sin(u) * np.sin(v), np.cos(u)], -1)
    idx = np.arange(12 * 16).reshape(16, 12)
    faces = np.concatenate([np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:]], -1).reshape(-1, 3),
                            np.stack([idx[:-1, :-1], idx[1:, 1:], idx[:-1, 1:]], -1).reshape(-1, 3)])

    class Cam:
        K = np.array([[500, 0, 320], [0, 500, 240], [0, 0, 1.0]])
        R = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0.0]])   # looks along +y, z up
        t = np.array([0, 0, 0.8])
        width, height = 640, 480

    return ViewerScene(strands=polyline_frames(frames, 10**7), fps=12.0, title="browser test",
                       head_vertices=verts.reshape(-1, 3), head_faces=faces,
                       cameras=[("cam00", camera_frusta([Cam], 0.2)[0])])


def _canvas(png) -> np.ndarray:
    """The 3D view of a screenshot: (H, W, 3) int, without the toolbar and the notes."""
    a = np.asarray(Image.open(png).convert("RGB"), np.int32)
    return a[60:-60]


def test_viewer_draws_strands_and_the_slider_changes_the_picture(tmp_path):
    _need_chromium()
    page = write_viewer(_scene(), tmp_path / "viewer.html")
    state = page_state(page, "slide=2", chromium=CHROMIUM)
    assert state.errors == [], state.errors
    assert state.ready and state.frame == 2, state
    shots = {}
    for name, fragment in (("first", "head=0&cameras=0"), ("slid", "head=0&cameras=0&slide=2"),
                           ("all", "")):
        shots[name] = _canvas(screenshot(page, tmp_path / f"{name}.png", fragment,
                                         chromium=CHROMIUM))
    first, slid, full = shots["first"], shots["slid"], shots["all"]
    for name, shot in shots.items():     # the background is the page's white, not black
        corner = shot[:40, :40].reshape(-1, 3)
        assert (corner > 245).all(), f"{name}: background {corner.mean(0)} is not white"
    drawn = (np.abs(first - 255).max(-1) > 40).mean()
    assert drawn > 0.01, f"only {100 * drawn:.2f} % of the view is not background: no strands?"
    changed = (np.abs(first - slid).max(-1) > 40).mean()
    assert changed > 0.005, f"the slider changed only {100 * changed:.3f} % of the picture"
    head = (np.abs(full - first).max(-1) > 40).mean()
    assert head > 0.01, "the head toggle shows no head"


def test_a_broken_page_is_caught(tmp_path):
    """The checks can fail: a page whose module throws is not ready and reports the error."""
    _need_chromium()
    page = write_viewer(_scene(T=2, N=20, K=4), tmp_path / "viewer.html")
    text = page.read_text()
    page.write_text(text.replace("const S = JSON.parse(", "const S = JSON.parse('{' + ", 1))
    state = page_state(page, chromium=CHROMIUM)
    assert not state.ready and state.errors, state
    assert any("JSON" in e for e in state.errors), state.errors
