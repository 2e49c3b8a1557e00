"""The ``dynhair`` command: info, run, synth and export wiring and their error paths."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

sys.path.insert(0, str(Path(__file__).parent))
import pipeline_toy_stages as toy  # noqa: E402
from dynhair.cli import app  # noqa: E402

runner = CliRunner()

try:
    from dynhair.capture import CaptureError, describe_capture, load_capture  # noqa: F401

    HAVE_CAPTURE = True
except ImportError:
    HAVE_CAPTURE = False
needs_capture = pytest.mark.skipif(not HAVE_CAPTURE, reason="dynhair.capture (load/describe) not available yet")


def write_png(path: Path, width: int, height: int, value: int) -> None:
    from PIL import Image

    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.full((height, width, 3), value, np.uint8)).save(path)


def make_capture_by_hand(root: Path, views: int = 2, frames: int = 2, width: int = 32, height: int = 24) -> Path:
    """A minimal valid dynhair-capture/1 folder, written from DESIGN.md (not by dynhair)."""
    root.mkdir(parents=True)
    view_docs = []
    for v in range(views):
        for t in range(frames):
            write_png(root / "views" / f"cam{v:02d}" / f"{t:04d}.png", width, height, 40 * v + t)
        angle = np.pi * v / max(views, 1)
        c, s = np.cos(angle), np.sin(angle)
        R = np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]])  # rotation about y, camera looks at the origin
        view_docs.append({
            "name": f"cam{v:02d}",
            "frames": f"views/cam{v:02d}/%04d.png",
            "camera": {"width": width, "height": height,
                       "K": [[40.0, 0, width / 2], [0, 40.0, height / 2], [0, 0, 1]],
                       "dist": [0, 0, 0, 0, 0], "R": R.tolist(), "t": [0.0, 0.0, 1.0]},
        })
    # a tetrahedron as the head, all of it scalp
    (root / "head.obj").write_text(
        "v 0 0.1 0\nv 0.1 0 0\nv -0.1 0 0.05\nv 0 0 -0.1\nf 1 2 3\nf 1 3 4\nf 1 4 2\nf 2 4 3\n")
    (root / "scalp.json").write_text(json.dumps({"vertices": [0, 1, 2, 3]}))
    doc = {"format": "dynhair-capture/1", "fps": 120, "units": "m", "frames": frames, "views": view_docs,
           "head": {"mesh": "head.obj", "scalp_vertices": "scalp.json"}}
    (root / "capture.json").write_text(json.dumps(doc, indent=1))
    return root


@needs_capture
def test_info_describes_a_capture(tmp_path):
    cap = make_capture_by_hand(tmp_path / "cap")
    result = runner.invoke(app, ["info", str(cap)])
    assert result.exit_code == 0, result.output
    assert "cam00" in result.output and "cam01" in result.output


@needs_capture
def test_info_on_corrupt_capture_exits_2_without_traceback(tmp_path):
    cap = make_capture_by_hand(tmp_path / "cap")
    (cap / "views" / "cam01" / "0001.png").unlink()
    (cap / "head.obj").unlink()
    result = runner.invoke(app, ["info", str(cap)])
    assert result.exit_code == 2
    out = result.output + (result.stderr if result.stderr_bytes is not None else "")
    assert "head.obj" in out and "cam01" in out  # every problem at once
    assert "Traceback" not in out
    assert isinstance(result.exception, SystemExit)


@needs_capture
def test_run_uses_registered_stages_and_resumes(tmp_path, monkeypatch):
    for var in ("TOY_FAIL_FRAMES", "TOY_SLEEP", "TOY_CALL_LOG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr("dynhair.stages.default_stages", lambda: toy.toy_stages())
    cap = make_capture_by_hand(tmp_path / "cap")
    args = ["run", str(cap), "-o", str(tmp_path / "run"), "--workers", "2", "--quiet",
            "--ribbons", "none"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert (tmp_path / "run" / "total" / "capture" / "total.npy").is_file()
    assert str(tmp_path / "run") in result.output
    result = runner.invoke(app, args + ["--stages", "frame_mean"])
    assert result.exit_code == 0 and "4 cached" in result.output  # 2 views x 2 frames of noise
    result = runner.invoke(app, args + ["--stages", "nope"])
    assert result.exit_code == 2 and "nope" in result.output


@needs_capture
def test_run_reports_failed_items_without_traceback(tmp_path, monkeypatch):
    monkeypatch.setenv("TOY_FAIL_FRAMES", "1")
    monkeypatch.delenv("TOY_CALL_LOG", raising=False)
    monkeypatch.setattr("dynhair.stages.default_stages", lambda: toy.toy_stages())
    cap = make_capture_by_hand(tmp_path / "cap")
    result = runner.invoke(app, ["run", str(cap), "-o", str(tmp_path / "run"), "--quiet",
                                 "--ribbons", "none"])
    assert result.exit_code == 1
    out = result.output + (result.stderr if result.stderr_bytes is not None else "")
    assert "stage 'noise' failed on 2 of 4 items" in out and "cam00_f000001" in out
    assert "Traceback" not in out


def test_synth_passes_overrides(tmp_path, monkeypatch):
    calls = []

    def fake_make_capture(out, preset, seed, **overrides):
        calls.append((out, preset, seed, overrides))
        return out

    monkeypatch.setattr("dynhair.synth.make_capture", fake_make_capture, raising=False)
    result = runner.invoke(app, ["synth", str(tmp_path / "s"), "--preset", "tiny", "--seed", "3", "--views", "4",
                                 "--size", "64x48", "--set", "wind=2.5", "--set", "hairstyle=curly_long"])
    assert result.exit_code == 0, result.output
    assert calls == [(tmp_path / "s", "tiny", 3,
                      {"views": 4, "width": 64, "height": 48, "wind": 2.5, "hairstyle": "curly_long",
                       "overwrite": False})]
    result = runner.invoke(app, ["synth", str(tmp_path / "s"), "--size", "64by48"])
    assert result.exit_code == 2 and "WIDTHxHEIGHT" in result.output


def test_export_reads_npz_and_infers_format(tmp_path, monkeypatch):
    from dynhair.export.store import save_npz
    from dynhair.strands import DynamicStrands

    rng = np.random.default_rng(0)
    ds = DynamicStrands(positions=rng.standard_normal((3, 4, 5, 3)).astype(np.float32),
                        roots=np.zeros((4, 3), np.float32), valid=np.full((3, 4), 5, np.int16), fps=120.0)
    save_npz(tmp_path / "seq.npz", ds)
    calls = []
    monkeypatch.setattr("dynhair.export.export_strands",
                        lambda out, strands, fmt, **kw: calls.append((out, strands, fmt)) or [out],
                        raising=False)
    result = runner.invoke(app, ["export", str(tmp_path / "seq.npz"), str(tmp_path / "hair.usda")])
    assert result.exit_code == 0, result.output
    (out, strands, fmt), = calls
    assert fmt == "usd" and out == tmp_path / "hair.usda"
    np.testing.assert_array_equal(np.asarray(strands.positions), ds.positions)
    result = runner.invoke(app, ["export", str(tmp_path / "seq.npz"), str(tmp_path / "hair.xyz")])
    assert result.exit_code == 2 and "--format" in result.output


def test_help_is_fast_and_imports_nothing_heavy():
    code = ("import sys; from dynhair.cli import app; "
            "print(sorted(m for m in ('numpy', 'dask', 'distributed', 'zarr', 'cv2') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
    help_text = subprocess.run([sys.executable, "-m", "dynhair.cli", "--help"], capture_output=True, text=True,
                               check=True).stdout
    for command in ("info", "run", "synth", "export"):
        assert command in help_text


def test_paths_command_then_evaluate_paths_and_prediction(tmp_path):
    from dynhair.capture.testing import make_tiny_capture

    cap = make_tiny_capture(tmp_path / "cap", views=2, frames=8, size=(64, 48))  # Δ up to ±3
    run = tmp_path / "run"
    result = runner.invoke(app, ["evaluate", str(cap), str(run), "--paths"])
    assert result.exit_code == 2 and "dynhair paths" in result.output and "Traceback" not in result.output
    result = runner.invoke(app, ["paths", str(cap), "-o", str(run), "--quiet"])
    assert result.exit_code == 0, result.output
    for v in ("cam00", "cam01"):
        d = np.load(run / "paths" / v / "paths.npz")
        assert str(d["direction"]) == "horizontal" and len(d["t"]) == len(d["x"])
        assert (run / "figures" / f"paths_{v}_horizontal.png").stat().st_size > 0
    result = runner.invoke(app, ["evaluate", str(cap), str(run), "--paths"])
    assert result.exit_code == 0, result.output
    assert "| paths |" in result.output and "| dis |" in result.output
    result = runner.invoke(app, ["evaluate", str(cap), str(run), "--prediction",
                                 "--report", str(tmp_path / "rep")])
    assert result.exit_code == 0, result.output
    assert "| paths |" in result.output and "| zero |" in result.output
    assert "What this capture allows" in result.output and '"limits"' in result.output
    # 4 strands on a 64 × 48 image: maybe none is visible enough to draw, which is said
    drawn = (tmp_path / "rep" / "prediction_cam01.png").exists()
    assert ("figure:" in result.output) if drawn else ("no prediction figure" in result.output)
    result = runner.invoke(app, ["paths", str(cap), "-o", str(run), "--direction", "diagonal"])
    assert result.exit_code == 2 and "direction" in result.output


def read_frame_stage(item, config, ctx, out: Path) -> None:
    """A stage that reads its view·frame (for the bad-frame tests)."""
    np.save(out / "img.npy", ctx.capture().view(item.view).source.read(item.frame))


@pytest.fixture
def bad_frames(tmp_path):
    """Issue 19's cases: frame 7 of cam01 the wrong size, frame 5 of cam00 truncated."""
    import cv2

    from dynhair.capture.testing import make_tiny_capture

    root = make_tiny_capture(tmp_path / "cap", views=2, frames=10)
    cv2.imwrite(str(root / "views/cam01/0007.png"), np.zeros((24, 32, 3), np.uint8))
    data = (root / "views/cam00/0005.png").read_bytes()
    (root / "views/cam00/0005.png").write_bytes(data[:len(data) // 2])
    return root


@needs_capture
def test_info_checks_every_frame(bad_frames):
    result = runner.invoke(app, ["info", str(bad_frames)])
    assert result.exit_code == 2, result.output
    out = result.output
    assert "views/cam00/0005.png: view cam00, frame 5 cannot be read: truncated PNG" in out
    assert "views/cam01/0007.png: view cam01, frame 7 is 32x24 but the camera says 64x48" in out
    assert out.count("(fix: ") == 2 and "Traceback" not in out
    assert runner.invoke(app, ["info", str(bad_frames), "--check-frames", "first"]).exit_code == 0
    assert runner.invoke(app, ["info", str(bad_frames), "--check-frames", "some"]).exit_code == 2


@needs_capture
def test_run_caches_nothing_from_bad_frames(bad_frames, tmp_path, monkeypatch):
    from dynhair.pipeline import Stage

    stage = Stage("frames", read_frame_stage, None, outputs=("img.npy",), granularity="view_frame")
    monkeypatch.setattr("dynhair.stages.default_stages", lambda: [stage])
    run = tmp_path / "run"
    result = runner.invoke(app, ["run", str(bad_frames), "-o", str(run), "-q", "--ribbons", "none"])
    assert result.exit_code == 2 and "0007.png" in result.output  # refused before any work
    assert not (run / "frames").exists()
    result = runner.invoke(app, ["run", str(bad_frames), "-o", str(run), "-q", "--ribbons", "none",
                                 "--check-frames", "first", "--workers", "1"])
    assert result.exit_code == 1
    out = result.output
    assert "view cam01, frame 7:" in out and "is 32x24, the camera 64x48 (fix: " in out
    assert "view cam00, frame 5:" in out and "truncated PNG" in out
    assert "Traceback" not in out and ".py:" not in out and "libpng" not in out
    done = sorted(p.name for p in (run / "frames").iterdir() if p.is_dir())
    assert "cam01_f000007" not in done and "cam00_f000005" not in done
    assert len(done) == 18 and "cam01_f000006" in done


def test_evaluate_strands_scores_a_run_and_says_when_there_are_none(tmp_path):
    from dynhair.capture import load_capture
    from dynhair.capture.testing import make_tiny_capture
    from dynhair.export.store import write_dynamic_strands
    from dynhair.strands import DynamicStrands

    cap = make_tiny_capture(tmp_path / "cap", views=2, frames=5)
    run = tmp_path / "run"
    run.mkdir()
    result = runner.invoke(app, ["evaluate", str(cap), str(run), "--strands"])
    assert result.exit_code != 0 and "strands.zarr" in result.output
    assert "Traceback" not in result.output
    gt = load_capture(cap).load_ground_truth()          # the GT itself: perfect scores
    write_dynamic_strands(run / "strands.zarr", DynamicStrands(gt, gt[0, :, 0]))
    result = runner.invoke(app, ["evaluate", str(cap), str(run), "--strands"])
    assert result.exit_code == 0, result.output
    row = [ln for ln in result.output.splitlines() if ln.startswith("| final (EM)")][0]
    assert "| 1.00 |" in row and "100 %" in row
    assert "no coverage:" in result.output and "hair mask" in result.output   # no masks here
