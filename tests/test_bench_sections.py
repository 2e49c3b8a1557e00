"""`dynhair bench --only`: rerun some sections, keep the rest of BENCHMARKS.md as it was."""

import pytest

from dynhair.bench import _splice, run_benchmarks

OLD = "\n".join(["# dynhair benchmarks", "", "old header", "", "## A one", "a1", "",
                 "## B two", "b1", "b2", "", "## C three", "c1"])


def test_splice_replaces_only_its_block_and_appends_new_ones():
    text = _splice(OLD, ["## B two (new)", "B"], "## B two")
    assert text.split("\n")[4:] == ["## A one", "a1", "", "## B two (new)", "B", "## C three",
                                    "c1"]
    assert _splice(OLD, ["## C three", "C"], "## C").endswith("## C three\nC")
    assert _splice(OLD, ["## D", "d"], "## D").endswith("c1\n## D\nd")


def test_only_checks_its_arguments(tmp_path):
    with pytest.raises(ValueError, match="unknown benchmark section"):
        run_benchmarks(tmp_path / "B.md", only=["ribons"])
    with pytest.raises(FileNotFoundError, match="without --only"):
        run_benchmarks(tmp_path / "B.md", only=["ribbons"])
