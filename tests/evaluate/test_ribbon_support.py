"""The strands' length near the ribbons (measured) vs inferred, and each part's precision."""

import numpy as np

from dynhair.evaluate.strands import ribbon_support
from dynhair.evaluate.temporal import format_sequence_table


def _strand(x0, n=101):
    z = np.linspace(0.0, -0.1, n)
    return np.stack([np.full(n, x0), np.zeros(n), z], 1)


def test_support_splits_length_by_distance_to_the_ribbons_and_scores_each_part():
    gt = _strand(0.0)[None]
    on = _strand(0.0005)                       # on the hair, ribbons along its root half
    off = _strand(0.03)                        # 3 cm away: inferred, and wrong
    strands = np.stack([on, off])
    ribbons = _strand(0.0)[:51]
    r = ribbon_support(strands, [101, 101], ribbons, gt_strands=gt)
    assert np.isclose(r["near"], 0.25, atol=0.02)             # half of one of two strands
    assert np.isclose(r["near"] + r["band"] + r["hull"], 1.0)
    assert r["hull"] > 0.45                                    # the far strand, beyond 10 mm
    assert r["precision_near"] == 1.0 and np.isclose(r["precision_inferred"], 1 / 3, atol=0.03)
    assert np.isclose(r["length_m"], 0.2, atol=0.002)
    none = ribbon_support(strands, [0, 0], ribbons)
    assert none["length_m"] == 0.0


def test_the_strands_table_shows_the_support_when_scored():
    row = {"f1": 0.5, "precision": 0.8, "recall": 0.4, "jitter_ratio": 1.0, "identity": 1.0,
           "motion": {"share": 0.5},
           "ribbon_support": {"near": 0.4, "precision_near": 0.9, "precision_inferred": 0.6}}
    table = format_sequence_table({"gt_jitter_mm": 0.1, "strands.zarr": row})
    assert "length near ribbons" in table.splitlines()[0]
    assert "| 40 % (0.90) | 60 % (0.60) |" in table
    plain = format_sequence_table({"strands.zarr": {k: v for k, v in row.items()
                                                    if k != "ribbon_support"}})
    assert "near ribbons" not in plain
