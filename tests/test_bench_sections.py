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
    # no lines: the block is dropped (a one-off section a rerun supersedes), or nothing happens
    assert "B two" not in _splice(OLD, [], "## B two") and _splice(OLD, [], "## D") == OLD


def test_only_checks_its_arguments(tmp_path):
    with pytest.raises(ValueError, match="unknown benchmark section"):
        run_benchmarks(tmp_path / "B.md", only=["ribons"])
    with pytest.raises(FileNotFoundError, match="without --only"):
        run_benchmarks(tmp_path / "B.md", only=["ribbons"])


def test_every_benchmarks_section_names_its_command_or_says_it_is_a_one_off():
    """Each ``## `` section of BENCHMARKS.md either comes from a bench section and names
    ``dynhair bench --only NAME`` under its heading, or says it is a one-off measurement."""
    from pathlib import Path

    from dynhair.bench import HEADINGS, SECTIONS, SUPERSEDED

    assert set(HEADINGS) == set(SECTIONS) and set(SUPERSEDED) <= set(SECTIONS)
    text = (Path(__file__).resolve().parents[1] / "BENCHMARKS.md").read_text()
    for block in text.split("\n## ")[1:]:
        heading = "## " + block.split("\n", 1)[0]
        names = [n for n, h in HEADINGS.items() if heading.startswith(h)]
        if names:
            assert f"*Regenerate: `dynhair bench --only {names[0]}`.*" in block, heading
        else:
            assert "One-off measurement" in block, heading


def test_static_cpu_row_reads_the_manifests(tmp_path):
    import json

    from dynhair.bench_static import STATIC_STAGES, static_cpu_row

    per_item = {"hair_orientation": (1.0, 4), "hair_depth": (3.0, 4), "hair_points": (8.0, 1),
                "ribbons": (4.0, 1)}
    for stage, (cpu, n) in per_item.items():
        (tmp_path / stage).mkdir()
        items = {f"i{k}": {"timing": {"cpu_seconds": cpu, "seconds": 9.0}} for k in range(n)}
        (tmp_path / stage / "manifest.json").write_text(json.dumps({"items": items}))
    # 4 views: orientation and depth are per view·frame, fusion and ribbons per frame
    assert static_cpu_row(tmp_path, 4) == [1.0, 3.0, 2.0, 1.0, 7.0]
    assert len(STATIC_STAGES) == 4
    (tmp_path / "hair_points" / "manifest.json").unlink()
    with pytest.raises(FileNotFoundError, match="no finished hair_points"):
        static_cpu_row(tmp_path, 4)


def test_em_terms_rows_table_the_summary():
    from dynhair.bench_strands import em_terms_rows

    em = {"terms": [{"energy": 0.01195, "spread": 3.67}, {"energy": 0.01123, "spread": 0.5}],
          "changes": [0.004, 0.00096], "iterations": 2}
    assert em_terms_rows("standard, gt", em) == [
        "| standard, gt | 2 | 0.01195, 0.01123 | 3.67, 0.5 | 4.00, 0.96 |"]
    assert em_terms_rows("x", {}) == ["| x | 0 | – | – | – |"]
