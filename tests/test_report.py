"""Rendering of the report (issue 19, item 5): html beside the markdown, prose without raw
Python lists or dicts. The slice figure's row and its hue wheel: tests/figures."""

from dynhair.report import _and_list, _frames_list, _seconds_list, markdown_to_html


def test_markdown_to_html_keeps_content_and_relative_pictures():
    md = "\n".join(["# dynhair report — `demo/capture`", "", "## Hair masks", "",
                    "IoU *median* 0.9 over **12** masks.", "", "![hair mask](figures/hair_mask.png)",
                    "", "| method | p90 |", "|---|---|", "| paths | 1.5 |", "| dis | 2.0 |", "",
                    "- one", "- two <b>", ""])
    html = markdown_to_html(md, "t")
    assert html.startswith("<!DOCTYPE html>") and "<title>t</title>" in html
    assert "<h1>dynhair report — <code>demo/capture</code></h1>" in html
    assert "<h2>Hair masks</h2>" in html and "<em>median</em>" in html and "<strong>12</strong>" in html
    assert '<figure><img src="figures/hair_mask.png" alt="hair mask"></figure>' in html
    assert "<tr><th>method</th><th>p90</th></tr>" in html and "<tr><td>dis</td><td>2.0</td></tr>" in html
    assert "---" not in html and "<li>two &lt;b&gt;</li>" in html  # escaped, not injected


def test_prose_helpers():
    assert _frames_list([("cam00", 0), ("cam04", 0)]) == "cam00 frame 0, cam04 frame 0"
    assert (_and_list([0, 2, 5]), _and_list([0, 2]), _and_list([3])) == ("0, 2 and 5", "0 and 2", "3")
    assert _seconds_list({"simulation_s": 31.24, "render_s": 2}) == "simulation 31.2 s, render 2.0 s"


def test_viewer_iframe_passes_through_and_other_html_is_escaped():
    md = ('## The strands in 3D\n\n<iframe src="figures/viewer.html" title="v" width="100%" '
          'height="640"></iframe>\n\n<script>alert(1)</script>\n')
    html = markdown_to_html(md, "t")
    assert '<iframe src="figures/viewer.html"' in html
    assert "<script>alert" not in html and "&lt;script&gt;" in html


def test_stage_times_chart_and_coverage_hook(tmp_path):
    import json
    import re

    from dynhair.report import _bar_chart_svg, _timings_section

    for name, secs in (("hair_depth", [3.0, 4.5]), ("paths", [1.0])):
        (tmp_path / name).mkdir()
        items = {f"i{k}": {"status": "computed", "timing": {"seconds": s}}
                 for k, s in enumerate(secs)}
        (tmp_path / name / "manifest.json").write_text(json.dumps({"items": items}))
    figs = tmp_path / "figures"
    figs.mkdir()
    lines = _timings_section(tmp_path, figs)
    svg = (figs / "stage_times.svg").read_text()
    assert "![time per stage](figures/stage_times.svg)" in lines
    assert svg.index("hair_depth") < svg.index("paths") and "7.5 s" in svg and "1.0 s" in svg
    widths = [float(w) for w in re.findall(r'<rect x="150" y="\d+" width="([\d.]+)"', svg)]
    assert widths[0] / widths[1] == 7.5
    assert "<svg" in _bar_chart_svg(["a"], [0.0])
