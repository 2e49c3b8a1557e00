"""Coverage and containment of projected strands in the hair masks (no GT needed)."""

import numpy as np

from dynhair.capture import Camera
from dynhair.evaluate.coverage import format_coverage_table, strand_coverage, view_coverage


def _camera():
    return Camera.look_at([0, -1, 0], [0, 0, 0], [0, 0, 1], 64, 48, 60)


def _strand(x):
    z = np.linspace(-0.4, 0.4, 25)        # past the image's top and bottom
    return np.stack([np.full_like(z, x), np.zeros_like(z), z], 1)


def test_coverage_counts_mask_pixels_near_a_strand():
    cam = _camera()
    u0 = int(round(cam.project(np.array([[0.0, 0, 0]]))[0][0, 0]))
    mask = np.zeros((48, 64), bool)
    mask[:, u0 - 2:u0 + 3] = True          # 5 px wide: one strand covers it within 2 px
    mask[:, u0 + 10:u0 + 15] = True        # a second band no strand reaches
    c, inside = view_coverage(cam, mask, _strand(0.0)[None], np.array([25]))
    assert abs(c - 0.5) < 0.03 and inside > 0.95
    # a strand half outside the mask: containment ~ its share inside
    off = _strand(0.0)
    off[:12, 0] += 0.1                          # 6 px to the side, between the bands
    c2, inside2 = view_coverage(cam, mask, off[None], np.array([25]))
    assert 0.3 < inside2 < 0.7 and c2 < c
    # invalid points and NaN strands are ignored
    pos = np.stack([_strand(0.0), np.full((25, 3), np.nan)])
    assert view_coverage(cam, mask, pos, np.array([25, 0]))[0] == c


def test_head_hidden_points_are_not_counted_for_containment():
    cam = _camera()
    mask = np.zeros((48, 64), bool)
    hidden = np.zeros((48, 64), np.float32) + 0.5     # a "head" 0.5 m away covers the view
    _, inside = view_coverage(cam, mask, _strand(0.0)[None], np.array([25]), head_z=hidden)
    assert np.isnan(inside)                          # every point is behind it
    _, inside = view_coverage(cam, mask, _strand(0.0)[None], np.array([25]))
    assert inside == 0.0


def test_summary_has_views_mean_and_worst():
    cams = [_camera(), _camera()]
    full = np.ones((48, 64), bool)
    pos = np.stack([_strand(x) for x in np.linspace(-0.3, 0.3, 40)])[None]
    res = strand_coverage(cams, ["a", "b"], [(0, 7)], lambda t: pos[t],
                          lambda t: np.full(40, 25), lambda v, f: full if v == "a" else full[::-1])
    assert set(res["views"]) == {"a", "b"} and res["frames"] == [7]
    assert res["worst"]["coverage"] <= res["mean"]["coverage"] <= 1.0
    assert res["mean"]["containment"] == 1.0
    assert "**mean**" in format_coverage_table(res)


def test_run_coverage_scores_a_run_against_its_masks(tmp_path):
    """The evaluation stage's figure on a run folder: the GT strands drawn as the masks
    cover them and stay inside; a store over frames 2..3 is scored against those frames."""
    import cv2

    from dynhair.capture import load_capture
    from dynhair.capture.testing import make_tiny_capture
    from dynhair.export.store import write_dynamic_strands
    from dynhair.pipeline.stage import Item
    from dynhair.stages.evaluation import run_coverage
    from dynhair.strands import DynamicStrands

    cap = load_capture(make_tiny_capture(tmp_path / "cap", views=2, frames=4))
    gt = cap.load_ground_truth()
    run = tmp_path / "run"
    for v in cap.view_names:
        cam = cap.view(v).camera
        for t in range(4):
            m = np.zeros((cam.height, cam.width), np.uint8)
            uv = cam.project(gt[t].reshape(-1, 3))[0].reshape(gt.shape[1], -1, 2)
            cv2.polylines(m, [np.round(u).astype(np.int32) for u in uv], False, 255, 3)
            folder = run / "hair_masks" / Item(view=v, frame=t).name
            folder.mkdir(parents=True)
            cv2.imwrite(str(folder / "mask.png"), m)
    assert run_coverage(cap, run) is None                     # no strands yet
    write_dynamic_strands(run / "strands.zarr", DynamicStrands(gt[2:], gt[0, :, 0]),
                          attrs={"first_frame": 2})
    res = run_coverage(cap, run)
    assert res["frames"] == [2, 3] and res["grown"] == 1.0
    assert res["mean"]["coverage"] > 0.9 and res["mean"]["containment"] > 0.95
    # the same strands scored against the wrong frames' masks would do worse
    write_dynamic_strands(run / "strands.zarr", DynamicStrands(gt[:2], gt[0, :, 0]),
                          attrs={"first_frame": 2}, overwrite=True)
    assert run_coverage(cap, run)["mean"]["containment"] <= res["mean"]["containment"]
