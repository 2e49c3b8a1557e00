"""A former commit's §4.2 code loaded beside today's, swapped in, and its tables."""

import subprocess
from pathlib import Path

import pytest

from dynhair.evaluate.prediction_former import former_tables, load_former_predict, using

REPO = Path(__file__).resolve().parents[2]


def test_former_predict_is_its_own_package_and_swaps_in(tmp_path):
    try:
        subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], check=True,
                       capture_output=True)
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    import dynhair.predict.predict as today

    old = load_former_predict("HEAD", tmp_path)
    assert old.__name__ == "former_predict_HEAD.predict" and old is not today
    assert Path(old.__file__).is_relative_to(tmp_path)
    before = today.predict_strands
    with using(old):
        assert today.predict_strands is old.predict_strands
    assert today.predict_strands is before


def test_former_tables():
    speed = {"strands": 10000, "views": 8, "targets_per_strand": 50.0, "cpu_s_before": 6.74,
             "cpu_s_after": 2.88, "strands_per_s_before": 1483.0, "strands_per_s_after": 3467.0,
             "mean_change_mm": 0.065, "max_change_mm": 1.32, "error_mm_after": 3.73,
             "zero_error_mm": 6.68}
    acc = {"std": {"before": {-1: 33.0, 1: 32.5}, "after": {-1: 32.7, 1: 32.3}}}
    text = "\n".join(former_tables(speed, acc, "ea95bd9"))
    assert "| ea95bd9 | 6.74 | 1483 |" in text and "| today | 2.88 | 3467 |" in text
    assert "| capture | code | Δ = -1 | Δ = 1 | mean |" in text
    assert "| std | today | 32.7 % | 32.3 % | 32.5 % |" in text
