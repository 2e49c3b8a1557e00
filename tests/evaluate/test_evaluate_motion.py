"""GT 2D motion, point-to-curve error, visibility from geometry and the motion evaluation."""

import numpy as np
import pytest

from dynhair.capture import Camera
from dynhair.evaluate.motion import (
    gt_motion_2d,
    point_to_curve_distance,
    project_strands,
    score_predictions,
    summarize_errors,
)
from dynhair.geometry.visibility import hair_visibility


def _camera(w=160, h=120):
    return Camera.look_at(eye=[0, -1.0, 0], target=[0, 0, 0], up=[0, 0, 1], width=w, height=h,
                          fov_deg=40)


def _strands(n=6, k=5, seed=0):
    rng = np.random.default_rng(seed)
    roots = rng.uniform(-0.08, 0.08, (n, 1, 3)) * [1, 0.2, 1]
    along = np.linspace(0, 0.06, k)[None, :, None] * np.array([0.3, 0.0, -1.0])
    return (roots + along).astype(np.float32)


def test_point_to_curve_on_hand_made_polylines():
    curves = np.array([[[0, 0], [10, 0], [10, 10]],          # an L
                       [[0, 0], [0, 0], [3, 4]]], np.float32)  # a repeated vertex, then a 3-4-5 leg
    pts = np.array([[5, 3], [12, 5], [-3, -4], [10, 12], [3, 4], [6, 8], [np.nan, 0], [-1, 0]],
                   np.float32)
    idx = np.array([0, 0, 0, 0, 1, 1, 1, 1])
    d = point_to_curve_distance(pts, curves, idx)
    np.testing.assert_allclose(d[:6], [3, 2, 5, 2, 0, 5], atol=1e-6)
    assert np.isnan(d[6])
    np.testing.assert_allclose(d[7], 1.0, atol=1e-6)
    # segments with a NaN vertex are skipped
    holey = np.array([[[0, 0], [np.nan, np.nan], [10, 10], [20, 10]]], np.float32)
    np.testing.assert_allclose(point_to_curve_distance(np.array([[15, 13]], np.float32), holey,
                                                       np.zeros(1, np.int64)), [3.0], atol=1e-6)


def test_point_to_curve_rejects_bad_index():
    with pytest.raises(ValueError, match="out of range"):
        point_to_curve_distance(np.zeros((1, 2)), np.zeros((1, 3, 2)), np.array([1]))


def test_gt_motion_of_rigidly_translating_strands():
    cam = _camera()
    s0 = _strands()
    v = np.array([0.004, 0.0, 0.002], np.float32)   # metres per frame
    window = np.stack([s0 + d * v for d in range(4)])
    visible = np.ones(window.shape[:3], bool)
    visible[3, 0, 1] = False    # hidden at t+3 → not a query point
    visible[2, 0, 2] = False    # hidden at t+2, which is not asked for → still a query point
    gt = gt_motion_2d(cam, window, visible, t=7, deltas=(1, 3))
    assert gt.t == 7 and gt.deltas == (1, 3) and gt.num_points == 6 * 5 - 1
    assert not ((gt.strand == 0) & (gt.point == 1)).any()
    uv, _ = cam.project(s0[gt.strand, gt.point])
    np.testing.assert_allclose(gt.uv, uv, atol=1e-3)
    for i, d in enumerate((1, 3)):
        uvd, _ = cam.project(s0[gt.strand, gt.point] + d * v)
        np.testing.assert_allclose(gt.target[:, i], uvd, atol=1e-3)
        np.testing.assert_allclose(gt.curves[i][gt.curve_index, gt.point], uvd, atol=1e-3)
    # the exact answer scores zero; "no motion" scores the projected displacement
    s = score_predictions(gt.target, gt)
    assert np.abs(s["curve"]).max() < 1e-3 and np.abs(s["point"]).max() < 1e-3
    zero = score_predictions(np.repeat(gt.uv[:, None], 2, axis=1), gt)
    np.testing.assert_allclose(zero["point"], np.linalg.norm(gt.target - gt.uv[:, None], axis=2),
                               rtol=1e-5)
    assert (zero["curve"][:, 1] > 2).all()   # 12 mm at 1 m with f ≈ 220 px: ≈ 3 px


def test_point_to_curve_ignores_motion_along_the_strand():
    """The barber pole: a straight strand sliding along itself looks static."""
    cam = _camera()
    k = 11
    line = np.stack([np.zeros(k), np.zeros(k), np.linspace(0.05, -0.05, k)], 1)[None]
    window = np.stack([line, line + [0, 0, -0.01]]).astype(np.float32)   # 1 cm along the strand
    inner = np.zeros((2, 1, k), bool)
    inner[:, 0, 2:-2] = True   # interior points: their GT neighbourhood exists at t+1
    gt = gt_motion_2d(cam, window, inner, deltas=(1,))
    zero = score_predictions(gt.uv[:, None], gt)
    assert zero["curve"].max() < 1e-3 and zero["point"].min() > 1.5


def test_max_points_subsets_deterministically():
    cam = _camera()
    window = np.stack([_strands(n=40)] * 2)
    vis = np.ones(window.shape[:3], bool)
    a = gt_motion_2d(cam, window, vis, deltas=(1,), max_points=17, seed=3)
    b = gt_motion_2d(cam, window, vis, deltas=(1,), max_points=17, seed=3)
    assert a.num_points == 17 and np.array_equal(a.strand, b.strand)
    assert np.array_equal(a.point, b.point)


def test_hair_visibility_hair_hides_what_is_behind_once_half_opaque_and_head_hides_hair():
    import trimesh

    cam = _camera()                                  # ~3.6 mm per pixel at the strands
    k = 9
    z = np.linspace(0.03, -0.03, k)
    front = np.stack([np.zeros(k), np.full(k, -0.2), z], 1)
    behind = front + [0, 0.05, 0]                    # same pixels, 5 cm further
    aside = front + [0.05, 0.05, 0]                  # further, but nothing in front of it
    strands = np.stack([front, behind, aside]).astype(np.float32)
    # a strand two pixels wide is opaque enough to hide the one behind it
    vis = hair_visibility(cam, strands, strand_width_m=0.008)
    assert vis[0].all() and not vis[1].any() and vis[2].all()
    # one thin fibre (the default 0.21 mm, ~0.06 px here) is a veil: what is behind shows
    assert hair_visibility(cam, strands).all()
    # ... and a layer of 60 of them across about a pixel is not
    layer = front[None] + np.linspace(-0.002, 0.002, 60)[:, None, None] * np.array([1, 0, 0])
    vis = hair_visibility(cam, np.concatenate([layer, strands[1:]]).astype(np.float32))
    assert vis[:60].all() and not vis[60].any() and vis[61].all()
    ball = trimesh.creation.icosphere(subdivisions=2, radius=0.03)
    head = np.asarray(ball.vertices) + [0.05, -0.25, 0]   # in front of `aside`
    vis = hair_visibility(cam, strands, head, ball.faces, strand_width_m=0.008)
    assert vis[0].all() and not vis[2][k // 2]


def test_summary_ignores_nan():
    s = summarize_errors([1.0, np.nan, 3.0, 2.0])
    assert s["n"] == 3 and s["median"] == 2.0


def test_project_strands_shapes():
    uv, d = project_strands(_camera(), _strands(n=3, k=4))
    assert uv.shape == (3, 4, 2) and uv.dtype == np.float32 and d.shape == (3, 4)


# --------------------------------------------------------------------------- end to end
def _drawn_capture(root, frames=6, views=2, w=128, h=96):
    """A capture without GT visibility: dark strands drifting right over a smooth background."""
    import cv2
    import trimesh

    from dynhair.capture import write_capture_json, write_ground_truth, write_obj, write_scalp_json

    rng = np.random.default_rng(1)
    n, k = 40, 8
    roots = np.stack([rng.uniform(-0.12, 0.12, n), rng.uniform(-0.05, 0.05, n),
                      rng.uniform(-0.02, 0.1, n)], 1)
    bend = rng.uniform(-0.3, 0.3, n)
    s = np.linspace(0, 0.08, k)
    rest = roots[:, None] + np.stack([bend[:, None] * s, 0 * s[None].repeat(n, 0),
                                      -s[None].repeat(n, 0)], 2)
    v = np.array([0.004, 0, 0.001])   # m/frame: ≈ 1 px/frame at 128 px width
    gt = np.stack([rest + f * v for f in range(frames)]).astype(np.float32)
    ball = trimesh.creation.icosphere(subdivisions=1, radius=0.02)
    write_obj(root / "head.obj", np.asarray(ball.vertices) + [0, 0.3, 0], ball.faces)
    write_scalp_json(root / "scalp.json", np.arange(5))
    bg = cv2.GaussianBlur(rng.uniform(150, 230, (h, w)).astype(np.float32), (0, 0), 6)
    docs = []
    for c in range(views):
        a = 0.4 * (c - 0.5)
        cam = Camera.look_at(eye=[np.sin(a), -np.cos(a), 0.05], target=[0, 0, 0.03], up=[0, 0, 1],
                             width=w, height=h, fov_deg=35)
        (root / "views" / f"cam{c:02d}").mkdir(parents=True)
        for f in range(frames):
            img = bg.copy()
            uv, _ = project_strands(cam, gt[f])
            cv2.polylines(img, [np.round(p * 16).astype(np.int32) for p in uv], False, 40.0, 1,
                          cv2.LINE_AA, shift=4)
            rgb = np.repeat(np.clip(img, 0, 255).astype(np.uint8)[..., None], 3, 2)
            cv2.imwrite(str(root / "views" / f"cam{c:02d}" / f"{f:04d}.png"), rgb)
        docs.append({"name": f"cam{c:02d}", "camera": cam, "frames": f"views/cam{c:02d}/%04d.png"})
    write_ground_truth(root / "gt" / "strands.npz", gt)
    write_capture_json(root, fps=120, num_frames=frames, views=docs,
                       head={"mesh": "head.obj", "scalp_vertices": "scalp.json"},
                       ground_truth="gt/strands.npz")
    return root


class _OracleIndex:
    """Test double of a PathIndex: "paths" that follow the GT exactly, but only through the
    left half of the image (so coverage is partial)."""

    def __init__(self, camera, gt, half_width, side="left"):
        self.camera, self.gt, self.half, self.side = camera, gt, half_width, side

    def query(self, x, y, t, deltas=(1,), radius=2.0):
        from types import SimpleNamespace

        pos = np.full((len(x), len(deltas), 2), np.nan, np.float32)
        for i in range(len(x)):
            uv, _ = project_strands(self.camera, self.gt[t[i]])
            d = np.hypot(uv[..., 0] - x[i], uv[..., 1] - y[i])
            s, p = np.unravel_index(np.argmin(d), d.shape)
            if d[s, p] <= radius and (x[i] < self.half) == (self.side == "left"):
                for j, dl in enumerate(deltas):
                    pos[i, j] = project_strands(self.camera, self.gt[t[i] + dl])[0][s, p]
        return SimpleNamespace(positions=pos)


def test_evaluate_motion_end_to_end_on_a_drawn_capture(tmp_path):
    from dynhair.capture import load_capture
    from dynhair.evaluate.motion_bench import format_motion_table
    from dynhair.evaluate.motion_eval import evaluate_motion

    cap = load_capture(_drawn_capture(tmp_path / "cap"))
    gt = cap.load_ground_truth()
    index = {v.name: _OracleIndex(v.camera, gt, v.camera.width / 2) for v in cap.views}
    res = evaluate_motion(cap, index, deltas=(1, 2), max_points=300, max_frames=3)
    assert res["num_points"] > 100 and len(res["frames"]) == 3
    m = res["methods"]
    assert set(m) == {"paths", "farneback", "dis", "zero"}
    # the oracle is exact where it answers and answers for about the left half
    assert 0.2 < m["paths"]["coverage"][1] < 0.8
    assert m["paths"]["curve"][1]["median"] < 1e-3 and m["paths"]["point"][2]["median"] < 1e-3
    assert m["dis"]["coverage"][1] > 0.95 and m["zero"]["coverage"][2] == 1.0
    # hair moves ≈ 1 px/frame: not moving is wrong by about that; DIS must do better
    assert res["gt_motion_px"][2]["median"] > 1.5
    assert m["zero"]["point"][2]["median"] > 1.5
    assert m["dis"]["point"][2]["median"] < m["zero"]["point"][2]["median"]
    # common points are those every method covers: the oracle's share
    assert res["common_coverage"][1] == pytest.approx(m["paths"]["coverage"][1])
    # one index per slice direction: each query takes the nearest path of any of them
    both = {v.name: [_OracleIndex(v.camera, gt, v.camera.width / 2, side)
                     for side in ("left", "right")] for v in cap.views}
    res2 = evaluate_motion(cap, both, deltas=(1,), max_points=100, max_frames=1,
                           methods=("paths",))
    assert res2["methods"]["paths"]["coverage"][1] > 0.95
    table = format_motion_table({"conditions": {"drawn": res}})
    assert "| drawn | 2 |" in table and "dis" in table


def test_speed_timing():
    from dynhair.evaluate.motion_bench import _InMemorySource, time_paths_vs_dis

    rng = np.random.default_rng(0)
    frames = rng.integers(0, 255, (5, 48, 64, 3), dtype=np.uint8)
    calls = []
    sp = time_paths_vs_dis(_InMemorySource(frames), paths_fn=lambda src: calls.append(src.num_frames))
    # a warm-up on 3 frames, the timed run on all, then again reading from the source
    assert calls == [3, 5, 5]
    assert sp["frames"] == 5 and sp["size"] == [64, 48]
    assert sp["dis_fps"] > 0 and sp["paths_fps"] > 0 and sp["dis_over_paths"] > 0
    assert sp["dis_read_fps"] > 0 and sp["paths_read_fps"] > 0
