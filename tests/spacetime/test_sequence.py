"""§5 over a sequence: per-frame strands, length correction, EM, stores; resume after a kill."""

from dataclasses import replace

import numpy as np
import pytest
from spacetime_samples import cameras, oracle_indices, swinging_sequence

from dynhair.evaluate.temporal import jitter
from dynhair.export.store import (
    DynamicStrandsWriter,
    IncompleteStoreError,
    open_dynamic_strands,
    partial_store_path,
)
from dynhair.spacetime.em import EMParams
from dynhair.spacetime.frame import GrowParams
from dynhair.spacetime.sequence import SequenceInputs, SpacetimeParams, reconstruct_sequence
from dynhair.spacetime.warping import RibbonSet

T, N, K = 5, 6, 12


def _inputs(noise=0.0015):
    gt = swinging_sequence(n=N, k=K, frames=T)
    cams = cameras()
    rng = np.random.default_rng(5)
    ribbons = {t: RibbonSet.from_curves(gt[t] + rng.normal(0, noise, (N, 1, 3))) for t in range(T)}
    d0 = gt[0, :, 1] - gt[0, :, 0]
    d0 /= np.linalg.norm(d0, axis=1, keepdims=True)
    inp = SequenceInputs(T, ribbons.__getitem__, gt[0, :, 0], d0, lambda t: (np.eye(3), np.zeros(3)),
                         cams, oracle_indices(cams, gt), fps=30.0)
    return gt, inp


PARAMS = SpacetimeParams(grow=GrowParams(max_points=45, distance_method="euclidean", margin_m=0.01),
                         em=EMParams(max_iterations=2, min_iterations=2), points=12,
                         visibility=False)


def test_sequence_writes_final_and_baseline_stores(tmp_path):
    gt, inp = _inputs()
    summary = reconstruct_sequence(inp, tmp_path / "work", tmp_path / "s.zarr", tmp_path / "b.zarr",
                                   replace(PARAMS, baseline=True))
    final = open_dynamic_strands(tmp_path / "s.zarr")
    base = open_dynamic_strands(tmp_path / "b.zarr")
    assert final.positions.shape == (T, N, 12, 3) == base.positions.shape
    f, b = np.asarray(final.positions), np.asarray(base.positions)
    assert np.isfinite(f).all() and summary["em"]["iterations"] == 2
    assert np.allclose(f[:, :, 0], gt[:, :, 0], atol=1e-6)              # roots held
    # strands follow the hair: within a few mm of the GT curves
    dense = np.stack([np.linalg.norm(f[t][:, :, None] - gt[t][:, None], axis=3).min(2)
                      for t in range(T)])
    assert np.nanmean(dense) < 0.006, np.nanmean(dense)
    assert jitter(f) <= jitter(b) + 1e-9
    assert set(summary["seconds"]) >= {"warp", "fields", "grow", "lengths", "e_step", "m_step"}


@pytest.mark.slow  # 35 s: kills §5 mid-run and resumes; the store writer's own resume test is fast
def test_a_killed_run_resumes_without_corrupting_the_store(tmp_path, monkeypatch):
    gt, inp = _inputs()
    clean = tmp_path / "clean.zarr"
    reconstruct_sequence(inp, tmp_path / "w0", clean, None, PARAMS)
    # kill 1: during the per-frame pass (after frame 2)
    calls = []

    def die(msg):
        calls.append(msg)
        if msg.startswith("frame 2:"):
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        reconstruct_sequence(inp, tmp_path / "w", tmp_path / "s.zarr", None, PARAMS, log=die)
    assert not (tmp_path / "s.zarr").exists()
    # kill 2: while the store is being written (after 3 frames)
    real = DynamicStrandsWriter.write_frame
    count = {"n": 0}

    def dying_write(self, t, *a, **k):
        if count["n"] == 3:
            raise KeyboardInterrupt
        count["n"] += 1
        return real(self, t, *a, **k)

    monkeypatch.setattr(DynamicStrandsWriter, "write_frame", dying_write)
    with pytest.raises(KeyboardInterrupt):
        reconstruct_sequence(inp, tmp_path / "w", tmp_path / "s.zarr", None, PARAMS)
    assert not (tmp_path / "s.zarr").exists()           # the final name: absent until complete
    with pytest.raises(IncompleteStoreError, match=r"frame\(s\) missing: 3-4"):
        open_dynamic_strands(partial_store_path(tmp_path / "s.zarr"))
    monkeypatch.setattr(DynamicStrandsWriter, "write_frame", real)
    summary = reconstruct_sequence(inp, tmp_path / "w", tmp_path / "s.zarr", None, PARAMS)
    a = np.asarray(open_dynamic_strands(tmp_path / "s.zarr").positions)
    b = np.asarray(open_dynamic_strands(clean).positions)
    assert np.allclose(a, b, equal_nan=True) and summary["em"]["iterations"] == 2
    # other parameters: the checkpoints and the store are redone, not mixed
    other = SpacetimeParams(grow=PARAMS.grow, em=EMParams(max_iterations=1, min_iterations=1),
                            points=10, visibility=False, baseline=False)
    reconstruct_sequence(inp, tmp_path / "w", tmp_path / "s.zarr", None, other)
    assert open_dynamic_strands(tmp_path / "s.zarr").positions.shape == (T, N, 10, 3)


def test_other_roots_do_not_resume_from_the_checkpoints(tmp_path):
    # a rerun with another root subset (--strands) and the same parameters starts afresh
    # instead of mixing N-strand checkpoints into M-strand arrays
    _, inp = _inputs()
    reconstruct_sequence(inp, tmp_path / "w", tmp_path / "s.zarr", None, PARAMS)
    fewer = replace(inp, roots_head=inp.roots_head[:4], root_dirs_head=inp.root_dirs_head[:4])
    reconstruct_sequence(fewer, tmp_path / "w", tmp_path / "s.zarr", None, PARAMS)
    assert open_dynamic_strands(tmp_path / "s.zarr").positions.shape == (T, 4, 12, 3)
