"""§5.3 EM: E-step average, M-step (eq. 7), and the streamed sequence optimisation."""

import numpy as np
import pytest
from spacetime_samples import cameras, oracle_indices, swinging_sequence, tangent_field

from dynhair.evaluate.temporal import jitter
from dynhair.predict.predict import PredictionParams
from dynhair.spacetime.em import (
    EMParams,
    e_step_average,
    e_step_spread,
    gaussian_weights,
    m_step,
    m_step_energy,
    make_warp,
    optimize_sequence,
    resample_uniform,
)


def test_e_step_average_of_identical_strands_returns_them():
    x = np.random.default_rng(1).normal(size=(5, 8, 3))
    stack = np.repeat(x[None], 7, 0)
    avg, ok = e_step_average(stack, gaussian_weights(range(-3, 4), 2.0))
    assert ok.all() and np.allclose(avg, x)
    # a missing neighbour is left out and the weights renormalised
    stack[2, 1] = 1e6
    present = np.ones((7, 5), bool)
    present[2, 1] = False
    avg, ok = e_step_average(stack, gaussian_weights(range(-3, 4), 2.0), present)
    assert np.allclose(avg, x)
    present[:, 3] = False
    avg, ok = e_step_average(stack, np.ones(7), present)
    assert not ok[3] and np.isnan(avg[3]).all() and ok[[0, 1, 2, 4]].all()


def test_e_step_spread_is_zero_for_agreeing_warps_and_weighted_otherwise():
    x = np.random.default_rng(2).normal(size=(3, 6, 3))
    stack = np.repeat(x[None], 3, 0)
    w = np.array([0.25, 0.5, 0.25])
    present = np.ones((3, 3), bool)
    avg, _ = e_step_average(stack, w, present)
    assert np.allclose(e_step_spread(stack, w, present, avg), 0.0)
    stack[0, 1, 1:] += 0.01                      # one warp off by 1 cm on points 1..5
    present[2, 1] = False                         # and one missing: weights 1/3, 2/3
    avg, _ = e_step_average(stack, w, present)
    # avg is 1/3 cm off the agreeing warp, 2/3 off the other: (1/3 (2/3)² + 2/3 (1/3)²) 3·5 cm²
    expect = (1 / 3 * (2 / 3) ** 2 + 2 / 3 * (1 / 3) ** 2) * 15 * 1e-4
    spread = e_step_spread(stack, w, present, avg)
    assert np.isclose(spread[1], expect) and np.allclose(spread[[0, 2]], 0.0)


def test_gaussian_weights_are_normalised_and_symmetric():
    w = gaussian_weights(range(-3, 4), 2.0)
    assert np.isclose(w.sum(), 1) and np.allclose(w, w[::-1]) and w.argmax() == 3


def test_m_step_lowers_eq7_energy_and_keeps_roots_fixed():
    seq = swinging_sequence(n=10, k=16, frames=1)
    gt = seq[0]
    grid, field = tangent_field(gt)
    rng = np.random.default_rng(0)
    noisy = gt + rng.normal(0, 0.002, gt.shape)
    noisy[:, 0] = gt[:, 0]
    noisy = resample_uniform(noisy)
    roots = gt[:, 0] + 0.0005
    x, energy = m_step(noisy, grid, field, roots=roots, iterations=3)
    assert np.array_equal(x[:, 0], roots)
    before = m_step_energy(np.concatenate([roots[:, None], noisy[:, 1:]], 1), noisy, grid, field)
    assert np.all(energy < before)
    # the direction term pulls the strand toward the field's shape: closer to the GT
    assert np.linalg.norm(x - gt, axis=2).mean() < np.linalg.norm(noisy - gt, axis=2).mean()
    with pytest.raises(ValueError, match="NaN"):
        m_step(np.full((1, 4, 3), np.nan), grid, field)


def test_em_on_jittered_sequence_lowers_jitter_toward_gt():
    T, N, K = 8, 10, 16
    gt = swinging_sequence(n=N, k=K, frames=T)
    cams = cameras()
    idx = oracle_indices(cams, gt)
    rng = np.random.default_rng(3)
    s = np.linspace(0, 1, K)[None, :, None]
    # per-frame flicker: a random smooth bend of each strand in each frame (root unchanged)
    noisy = gt + rng.normal(0, 0.004, (T, N, 1, 3)) * np.sin(np.pi * s / 2)
    noisy = np.stack([resample_uniform(f) for f in noisy])
    fields = [tangent_field(g) for g in gt]
    out = np.full_like(noisy, np.nan)
    messages = []
    warp = make_warp(cams, idx, PredictionParams(coherence_sigma=0.0))
    res = optimize_sequence(noisy, gt[:, :, 0], lambda t: fields[t], warp, out,
                            EMParams(max_iterations=4, min_iterations=2), log=messages.append)
    assert res.iterations >= 2 and len(messages) == res.iterations
    assert res.energies[-1] < res.energies[0]
    for e, terms in zip(res.energies, res.terms):
        assert np.isclose(e, terms["direction"] + terms["data"])
        assert terms["spread"] > 0 and terms["start"] > 0
    assert np.allclose(out[:, :, 0], gt[:, :, 0], atol=1e-6)     # roots held
    j_gt, j_noisy, j_em = jitter(gt), jitter(noisy), jitter(out)
    assert j_em < 0.5 * j_noisy, (j_gt, j_noisy, j_em)
    err = lambda x: np.linalg.norm(x - gt, axis=-1).mean()      # noqa: E731
    assert err(out) < err(noisy)


def test_streaming_reads_frames_from_any_array_like_and_fills_missing_strands():
    T, N, K = 6, 4, 10
    gt = swinging_sequence(n=N, k=K, frames=T)
    cams = cameras()
    init = np.stack([resample_uniform(f) for f in gt])
    init[2, 1] = np.nan                                   # strand 1 did not grow at frame 2
    fields = [tangent_field(g) for g in gt]
    out = np.full_like(init, np.nan)
    res = optimize_sequence(init, gt[:, :, 0], lambda t: fields[t],
                            make_warp(cams, oracle_indices(cams, gt)), out,
                            EMParams(max_iterations=1, min_iterations=1))
    assert res.valid[2, 1] and np.isfinite(out[2, 1]).all()
    assert np.linalg.norm(out[2, 1] - gt[2, 1], axis=1).mean() < 0.004


def test_summary_counts_the_em_iterations_that_ran_not_the_copied_passes():
    from dynhair.spacetime.sequence import sequence_summary

    def entry(change, converged):
        return {"energy": 1.0 + change, "direction": 0.5, "data": 0.5, "spread": 0.1,
                "start": 2.0, "change": change, "converged": converged, "refreshed": False}

    # frame 0 copies its input from pass 3, frame 1 from pass 4; 5 passes in all
    histories = [[entry(3e-3, False), entry(1e-4, False)] + [entry(0.0, True)] * 3,
                 [entry(3e-3, False), entry(4e-4, False), entry(2e-4, False)]
                 + [entry(0.0, True)] * 2]
    valid = [np.ones(4, bool)] * 2
    s = sequence_summary({"e_step": 2.0}, histories, [{}, {}], 1.0, valid, 8)["em"]
    assert (s["iterations"], s["passes"]) == (3, 5)
    assert len(s["energies"]) == len(s["changes"]) == len(s["terms"]) == 3
    assert s["terms"][2]["converged_frames"] == 1
    assert np.isclose(s["changes"][0], 3e-3)
