"""The evaluation stage's slice figure: which view and row it draws (the report only reads
the choice, see tests/test_report.py)."""

from types import SimpleNamespace

import cv2
import numpy as np

from dynhair.motion.paths import MotionPaths
from dynhair.pipeline.stage import Item
from dynhair.stages.evaluation import _slice_figure
from dynhair.stages.motion import PATHS
from dynhair.stages.preprocess import HAIR_MASKS


def _fake_capture(tmp_path, views):
    cam = SimpleNamespace(height=100, width=80)
    return SimpleNamespace(view_names=views, num_frames=4, root=tmp_path / "capture",
                           view=lambda name: SimpleNamespace(camera=cam, source=name))


def test_slice_figure_on_the_row_with_most_path_samples_on_hair(tmp_path, monkeypatch):
    drawn = []
    monkeypatch.setattr("dynhair.figures.paths.slice_figure_for_view",
                        lambda source, row, path, **kw: drawn.append((source, row, kw["crop"])))
    run, out = tmp_path / "run", tmp_path / "out"
    cap = _fake_capture(tmp_path, ["cam00", "cam01"])
    # cam00: six short paths on row 90 (the neck); cam01: two long paths on row 30 (hair) and
    # three on row 60 (a chessboard, not hair)
    lists = {"cam00": [(90, 0, [5.0 + 2 * i, 6.0 + 2 * i]) for i in range(6)],
             "cam01": [(30, 0, list(np.linspace(20, 30, 10))), (30, 0, list(np.linspace(30, 40, 10))),
                       *[(60, 0, list(np.linspace(50 + 7 * i, 57 + 7 * i, 10))) for i in range(3)]]}
    for v, paths in lists.items():
        MotionPaths.from_lists(paths, width=80, height=100, num_frames=10).save(
            run / PATHS / Item(view=v).name / "paths.npz")
    fig = _slice_figure(cap, run, "cam00", out)
    assert (fig["view"], fig["row"]) == ("cam01", 60)  # no hair masks: every sample counts
    hair = np.zeros((100, 80), np.uint8)
    hair[20:40, 10:45] = 255
    for v in cap.view_names:
        (run / HAIR_MASKS / Item(view=v, frame=2).name).mkdir(parents=True)
        cv2.imwrite(str(run / HAIR_MASKS / Item(view=v, frame=2).name / "mask.png"), hair)
    fig = _slice_figure(cap, run, "cam00", out)
    assert (fig["view"], fig["row"], fig["columns"]) == ("cam01", 30, [20, 40])
    assert (fig["paths_on_hair"], fig["mean_length_on_hair"], fig["frames"]) == (2, 10.0, 4)
    assert drawn[-1] == ("cam01", 30, (10, 51))
    fig = _slice_figure(cap, tmp_path / "no_run", "cam00", out)  # no paths, no GT: middle row
    assert (fig["view"], fig["row"], fig["columns"], drawn[-1][2]) == ("cam00", 50, None, None)
