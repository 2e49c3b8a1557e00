"""Readers of the preprocessing stages' outputs (dynhair.stages.preprocess)."""

import json

import cv2
import numpy as np
import pytest

from dynhair.evaluate.preprocess import evaluate_chessboard, evaluate_hair_masks
from dynhair.pipeline.stage import Item
from dynhair.stages.preprocess import (
    CHESSBOARD,
    HAIR_CLASSIFIER,
    HAIR_MASKS,
    HEAD_TRACKING,
    SCALP_ROOTS,
    PreprocessRun,
    has_head_track,
    preprocess_stages,
    read_corners,
    read_head_track,
    read_mask,
    read_roots,
    read_trained_on,
)


def _fake_run(run):
    """A run folder laid out as the stages write it (their declared outputs)."""
    outputs = {s.name: s.outputs for s in preprocess_stages()}
    d = run / CHESSBOARD / Item(view="cam00", frame=1).name
    d.mkdir(parents=True)
    np.save(d / outputs[CHESSBOARD][0], np.array([[1.0, 2.0], [np.nan, np.nan]], np.float32))
    d = run / HEAD_TRACKING / Item().name
    d.mkdir(parents=True)
    T = 3
    np.savez(d / outputs[HEAD_TRACKING][0], R=np.tile(np.eye(3), (T, 1, 1)), t=np.zeros((T, 3)),
             rms_px=np.full(T, np.nan), num_views=np.zeros(T, int), ok=np.ones(T, bool),
             source="given")
    d = run / HAIR_CLASSIFIER / Item().name
    d.mkdir(parents=True)
    (d / "trained_on.json").write_text(json.dumps([["cam00", 0]]))
    d = run / HAIR_MASKS / Item(view="cam00", frame=1).name
    d.mkdir(parents=True)
    mask = np.zeros((4, 5), np.uint8)
    mask[1:3, 2:4] = 255
    cv2.imwrite(str(d / outputs[HAIR_MASKS][0]), mask)
    d = run / SCALP_ROOTS / Item().name
    d.mkdir(parents=True)
    np.savez(d / outputs[SCALP_ROOTS][0], roots=np.ones((2, 3)), normals=np.zeros((2, 3)),
             face_index=np.array([4, 5]))
    return mask > 127


def test_readers_read_what_the_stages_declare(tmp_path):
    mask = _fake_run(tmp_path)
    c = read_corners(tmp_path, "cam00", 1)
    assert c.shape == (2, 2) and np.isnan(c[1]).all()
    track = read_head_track(tmp_path)
    assert has_head_track(tmp_path) and track.R.shape == (3, 3, 3) and track.source == "given"
    assert read_trained_on(tmp_path) == [("cam00", 0)]
    m = read_mask(tmp_path, "cam00", 1)
    assert m.dtype == bool and np.array_equal(m, mask)
    roots = read_roots(tmp_path)
    assert roots.roots.shape == (2, 3) and roots.face_index.tolist() == [4, 5]
    run = PreprocessRun(tmp_path)
    assert np.array_equal(run.mask("cam00", 1), mask) and run.trained_on() == [("cam00", 0)]


def test_missing_output_names_the_stage_and_the_command(tmp_path):
    with pytest.raises(FileNotFoundError, match="stage 'hair_masks'.*dynhair run"):
        read_mask(tmp_path, "cam00", 0)
    assert not has_head_track(tmp_path)


def test_scores_take_readers_not_folders():
    class Cap:                                     # the little of a Capture the scores use
        chessboard = None
        view_names = ["cam00"]
        num_frames = 1
        masks = {"cam00": {0: "m.png", 1: "n.png"}}
        root = "/nonexistent"

        def load_mask(self, v, f):
            return np.eye(3, dtype=bool)

    assert evaluate_chessboard(Cap(), lambda v, f: None) == {}
    res = evaluate_hair_masks(Cap(), lambda v, f: np.eye(3, dtype=bool), [("cam00", 0)])
    assert res["iou"]["n"] == 1 and res["iou"]["median"] == 1.0
    assert res["trained_on"] == [("cam00", 0)]
