"""§5's cost from a run's manifests, and a former commit's source tree to compare with."""

import json
import subprocess
from pathlib import Path

import pytest

from dynhair.evaluate.spacetime_speed import former_source, spacetime_cost

REPO = Path(__file__).resolve().parents[2]


def _manifest(run: Path, stage: str, items: dict) -> None:
    (run / stage).mkdir(parents=True)
    doc = {"items": {k: {"timing": {"cpu_seconds": c, "seconds": 2 * c, "peak_rss_mb": m}}
                     for k, (c, m) in items.items()}}
    (run / stage / "manifest.json").write_text(json.dumps(doc))


def test_spacetime_cost_sums_the_spacetime_stages_only(tmp_path):
    _manifest(tmp_path, "paths", {"cam00": (100.0, 900.0)})            # upstream: not §5
    _manifest(tmp_path, "spacetime_grow", {"f000000": (3.0, 500.0), "f000001": (4.0, 700.0)})
    _manifest(tmp_path, "spacetime", {"capture": (1.0, 300.0)})
    (tmp_path / "spacetime" / "capture").mkdir()
    (tmp_path / "spacetime" / "capture" / "summary.json").write_text(json.dumps(
        {"strands": 10, "frames": 2, "seconds": {"warp": 1.0}, "em": {"iterations": 4}}))
    cost = spacetime_cost(tmp_path)
    assert cost["cpu_seconds"] == 8.0 and cost["wall_seconds"] == 16.0
    assert cost["peak_rss_mb"] == 700.0 and set(cost["stages"]) == {"spacetime_grow", "spacetime"}
    assert cost["em_iterations"] == 4 and cost["strands"] == 10


def test_spacetime_cost_says_when_no_spacetime_stage_finished(tmp_path):
    _manifest(tmp_path, "paths", {"cam00": (1.0, 1.0)})
    with pytest.raises(FileNotFoundError, match="no finished §5 stage"):
        spacetime_cost(tmp_path)


def test_former_source_is_that_commits_tree(tmp_path):
    try:
        first = subprocess.run(["git", "-C", str(REPO), "rev-list", "--max-parents=0", "HEAD"],
                               check=True, capture_output=True, text=True).stdout.split()[0]
    except (OSError, subprocess.CalledProcessError, IndexError):
        pytest.skip("not a git checkout")
    src = former_source("HEAD", tmp_path / "former")              # the folder is made
    assert (src / "dynhair" / "evaluate" / "spacetime_speed.py").is_file()
    assert former_source("HEAD", tmp_path / "former") == src      # kept, not extracted again
    with pytest.raises(RuntimeError, match="git archive"):
        former_source("no-such-commit-" + first[:6], tmp_path / "former")
