"""Windowed frame items, whole-sequence items and multi-pass stages: results, access, invalidation."""

import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
import pipeline_toy_stages as toy  # noqa: E402
from dynhair.pipeline import (  # noqa: E402
    Item,
    Stage,
    StageFailed,
    item_dependencies,
    read_manifest,
    run_pipeline,
)
from dynhair.pipeline.cache import MARKER_NAME  # noqa: E402
from test_pipeline_resume import output_files  # noqa: E402

V, T = 2, 12


@pytest.fixture
def capture(tmp_path):
    return toy.make_toy_capture(tmp_path / "cap", views=V, frames=T)


@pytest.fixture
def call_log(tmp_path, monkeypatch):
    """calls() -> {stage: set of item names computed since the last call}."""
    log = tmp_path / "calls.log"
    monkeypatch.setenv("TOY_CALL_LOG", str(log))
    for var in ("TOY_FAIL_FRAMES", "TOY_OFFSET_FRAMES", "TOY_SLEEP", "TOY_SLEEP_RELAX"):
        monkeypatch.delenv(var, raising=False)

    def calls():
        names = log.read_text().split() if log.exists() else []
        log.unlink(missing_ok=True)
        out: dict[str, set[str]] = {}
        for n in names:
            stage, _, item = n.rpartition("/")
            out.setdefault(stage or "noise", set()).add(item)
        return out

    return calls


def frames(names, prefix=""):
    return {f"{prefix}f{t:06d}" for t in names}


def run(capture, run_dir, stages=None, **kw):
    return run_pipeline(capture, run_dir, stages or toy.window_stages(), progress=False, **kw)


def test_windowed_sequence_and_passes_compute_what_they_declare(capture, tmp_path, call_log):
    summary = run(capture, tmp_path / "run")
    run_dir = tmp_path / "run"
    assert [s.name for s in summary.stages][-4:] == ["smooth", "seq_bound", "relax", "relax_total"]
    assert (summary["smooth"].computed, summary["seq_bound"].computed, summary["relax"].computed) == (T, 1, 3 * T)
    # windows are clipped to the sequence
    assert json.loads((run_dir / "smooth" / "f000000" / "window.json").read_text()) == [0, 1]
    assert json.loads((run_dir / "smooth" / "f000005" / "window.json").read_text()) == [4, 5, 6]
    assert json.loads((run_dir / "smooth" / f"f{T - 1:06d}" / "window.json").read_text()) == [T - 2, T - 1]
    # one sequence item; every pass of every frame item is its own folder
    assert sorted(p.name for p in (run_dir / "seq_bound").iterdir()) == ["manifest.json", "sequence"]
    relax_items = {p.name for p in (run_dir / "relax").iterdir() if p.is_dir()}
    assert relax_items == {f"p{p:02d}_f{t:06d}" for p in (1, 2, 3) for t in range(T)}
    # the numbers are those of the same recurrence in plain numpy
    noise = np.stack([np.stack([np.load(run_dir / "noise" / f"cam{v:02d}_f{t:06d}" / "x.npy") for t in range(T)])
                      for v in range(V)])
    ref = toy.relax_reference(noise, passes=3)
    for p in (1, 2, 3):
        got = np.stack([np.load(run_dir / "relax" / f"p{p:02d}_f{t:06d}" / "x.npy") for t in range(T)])
        np.testing.assert_allclose(got, ref[p - 1], rtol=1e-6, atol=1e-7)
    assert not np.allclose(ref[2], ref[0])  # the passes do change the result
    # downstream stages read the last pass
    np.testing.assert_allclose(np.load(run_dir / "relax_total" / "capture" / "total.npy"), ref[2].sum(axis=0),
                               rtol=1e-5, atol=1e-6)
    manifest = read_manifest(run_dir, "relax")
    assert (manifest["passes"], manifest["window"], manifest["n_items"]) == (3, 1, 3 * T)
    assert manifest["items"]["p02_f000003"]["timing"]["relax_seconds"] >= 0  # timings the function returned
    assert call_log()["relax"] == relax_items
    again = run(capture, run_dir)
    assert call_log() == {} and again["relax"].skipped == 3 * T


def test_changed_input_recomputes_exactly_the_windows_that_cover_it(capture, tmp_path, call_log, monkeypatch):
    run_dir = tmp_path / "run"
    run(capture, run_dir)
    call_log()
    # recompute every noise item; only frame 3 gets new bytes (TOY_OFFSET_FRAMES leaves the key alone)
    monkeypatch.setenv("TOY_OFFSET_FRAMES", "3")
    run(capture, run_dir, only=["noise"], force=True)
    assert len(call_log()["noise"]) == V * T
    monkeypatch.delenv("TOY_OFFSET_FRAMES")
    summary = run(capture, run_dir)
    calls = call_log()
    assert "noise" not in calls
    assert calls["frame_mean"] == frames([3])  # frame 3's views changed, the other frames' bytes did not
    assert calls["total"] == {"capture"}
    assert calls["smooth"] == frames([2, 3, 4])  # the windows t-1..t+1 that cover frame 3
    # the sequence item re-ran; its result (an integer bound) came out the same bytes ...
    assert calls["seq_bound"] == {"sequence"}
    # ... so relax follows the windows only. An item recomputes when an item in its window got new
    # bytes: pass 1 (smooth t-1..t+1) at 1..5, of which 2..4 change (smooth/bound of a changed frame);
    # pass 2 (smooth and pass 1, t-1..t+1) at 1..5, all changed; pass 3 (pass 2, t-1..t+1) at 0..6
    assert calls["relax"] == frames(range(1, 6), "p01_") | frames(range(1, 6), "p02_") | frames(range(0, 7), "p03_")
    assert summary["relax"].skipped == 3 * T - len(calls["relax"])
    # and the partly recomputed run equals a fresh run on the changed input
    monkeypatch.setenv("TOY_OFFSET_FRAMES", "3")
    run(capture, tmp_path / "fresh")
    assert output_files(run_dir) == output_files(tmp_path / "fresh")


def test_more_passes_reuse_the_passes_done(capture, tmp_path, call_log):
    run(capture, tmp_path / "run", toy.window_stages(passes=2))
    call_log()
    s = run(capture, tmp_path / "run", toy.window_stages(passes=4))
    assert call_log()["relax"] == frames(range(T), "p03_") | frames(range(T), "p04_")
    assert s["relax"].skipped == 2 * T and s["relax_total"].computed == 1
    run(capture, tmp_path / "run", toy.window_stages(passes=3))  # fewer: the extra pass is dropped
    assert call_log() == {"relax_total": {"capture"}}
    assert not list((tmp_path / "run" / "relax").glob("p04_*"))


def test_half_written_pass_items_are_not_trusted(capture, tmp_path, call_log):
    run(capture, tmp_path / "run")
    call_log()
    relax_dir = tmp_path / "run" / "relax"
    (relax_dir / "p02_f000004" / MARKER_NAME).unlink()  # killed between rename and marker
    (relax_dir / ".tmp-p03_f000001-deadbeef").mkdir()
    run(capture, tmp_path / "run")
    # p02 f4 recomputes to the same bytes, so pass 3 stays cached
    assert call_log() == {"relax": {"p02_f000004"}}
    assert not any(p.name.startswith(".tmp-") for p in relax_dir.iterdir())


# --- stages that read more than they declared (module level: workers import them) ---

def peek_ahead(item, config, ctx, out):
    """Reads frame t+2 (t-2 near the end) with window=1."""
    t = item.frame + 2 if item.frame + 2 < ctx.frames else item.frame - 2
    np.save(out / "y.npy", np.load(ctx.input("frame_mean", Item(frame=t)) / "mean.npy"))


def other_view(item, config, ctx, out):
    """A view_frame item reading another view's noise."""
    other = ctx.views[(ctx.views.index(item.view) + 1) % len(ctx.views)]
    np.save(out / "y.npy", np.load(ctx.input("noise", Item(view=other, frame=item.frame)) / "x.npy"))


def previous_in_single_pass(item, config, ctx, out):
    ctx.previous()


def undeclared_stage(item, config, ctx, out):
    ctx.input("noise", Item(view=ctx.views[0], frame=item.frame))


@pytest.mark.parametrize("func, granularity, inputs, message", [
    (peek_ahead, "frame", ("frame_mean",), r"reads 'frame_mean' item f000002, outside what it declared: "
                                           r"frames 0\.\.1 \(window=1\)"),
    (other_view, "view_frame", ("noise",), r"item cam00_f000000 reads 'noise' item cam01_f000000, outside"),
    (previous_in_single_pass, "frame", ("frame_mean",), r"pass 1 has no previous pass"),
    (undeclared_stage, "frame", ("frame_mean",), r"did not declare 'noise' among its inputs"),
], ids=["ahead-of-window", "other-view", "previous-without-passes", "undeclared-stage"])
def test_reads_outside_the_declaration_are_refused(capture, tmp_path, call_log, func, granularity, inputs,
                                                    message):
    bad = Stage("bad", func, None, inputs=inputs, outputs=("y.npy",), granularity=granularity,
                window=1 if granularity == "frame" else 0)
    with pytest.raises(StageFailed, match=message) as err:
        run(capture, tmp_path / "run", toy.toy_stages() + [bad])
    assert "UndeclaredInputError" in str(err.value)
    assert not [p for p in (tmp_path / "run" / "bad").iterdir() if p.is_dir()]  # nothing committed


def test_stage_declarations_are_checked():
    with pytest.raises(ValueError, match="window=2 needs frame items"):
        Stage("a", toy.noise, window=2, granularity="view")
    with pytest.raises(ValueError, match="passes must be >= 1"):
        Stage("a", toy.noise, passes=0)
    with pytest.raises(ValueError, match="lists itself among its inputs"):
        Stage("a", toy.noise, inputs=("a",))
    with pytest.raises(TypeError, match="window must be an int"):
        Stage("a", toy.noise, window=1.5)


def test_dependencies_follow_the_table():
    names = lambda items: [i.name for i in items]  # noqa: E731
    assert names(item_dependencies(Item(frame=5), 2, "frame", ["a"], 7)) == sorted(frames(range(3, 7)))
    assert names(item_dependencies(Item(frame=0), 1, "view_frame", ["a", "b"], 5)) == [
        "a_f000000", "a_f000001", "b_f000000", "b_f000001"]
    assert names(item_dependencies(Item(view="b"), 0, "view_frame", ["a", "b"], 2)) == ["b_f000000", "b_f000001"]
    assert names(item_dependencies(Item(view="b", frame=1), 0, "view", ["a", "b"], 2)) == ["b"]
    assert names(item_dependencies(Item(sequence=True), 0, "frame", ["a"], 3)) == [
        "f000000", "f000001", "f000002"]
    assert names(item_dependencies(Item(frame=1), 3, "sequence", ["a"], 3)) == ["sequence"]
    assert Counter(i.pass_index for i in toy.window_stages()[-2].items(["a"], 4)) == {1: 4, 2: 4, 3: 4}


def count_up(item, config, ctx, out):
    """A whole-sequence item iterated: pass 1 starts from seq_bound, pass p adds 1 to pass p-1."""
    prev = ctx.input("seq_bound") / "bound.npy" if ctx.pass_index == 1 else ctx.previous() / "n.npy"
    np.save(out / "n.npy", np.load(prev) + np.float32(ctx.pass_index > 1))


def read_count(item, config, ctx, out):
    np.save(out / "n.npy", np.load(ctx.input("count_up") / "n.npy"))


def test_a_sequence_item_iterates_and_downstream_reads_its_last_pass(capture, tmp_path, call_log):
    stages = toy.window_stages()[:5] + [
        Stage("count_up", count_up, None, inputs=("seq_bound",), outputs=("n.npy",), granularity="sequence",
              passes=3),
        Stage("read_count", read_count, None, inputs=("count_up",), outputs=("n.npy",), granularity="frame"),
    ]
    run(capture, tmp_path / "run", stages)
    run_dir = tmp_path / "run"
    bound = np.load(run_dir / "seq_bound" / "sequence" / "bound.npy")
    assert sorted(p.name for p in (run_dir / "count_up").iterdir()) == [
        "manifest.json", "p01_sequence", "p02_sequence", "p03_sequence"]
    assert [float(np.load(run_dir / "count_up" / f"p{p:02d}_sequence" / "n.npy")) for p in (1, 2, 3)] == [
        bound, bound + 1, bound + 2]
    assert float(np.load(run_dir / "read_count" / "f000007" / "n.npy")) == bound + 2


def _relax_files(run_dir):
    """({pass: frames whose relax item still holds x.npy}, names of the pruned items)."""
    held, pruned = {}, set()
    for d in (run_dir / "relax").iterdir():
        if not d.is_dir() or d.name.startswith("."):
            continue
        marker = json.loads((d / MARKER_NAME).read_text())
        if marker.get("pruned"):
            pruned.add(d.name)
            assert [p.name for p in d.iterdir()] == [MARKER_NAME]     # nothing but the marker
        else:
            held.setdefault(int(d.name[1:3]), set()).add(int(d.name[-6:]))
    return held, pruned


def test_pruned_passes_keep_two_on_disk_and_give_the_same_result(capture, tmp_path, call_log):
    run_dir = tmp_path / "run"
    s = run(capture, run_dir, toy.window_stages(passes=4, prune=True))
    assert s["relax"].computed == 4 * T
    held, pruned = _relax_files(run_dir)
    assert held == {4: set(range(T))}          # pass p − 1 is deleted once pass p is complete
    assert pruned == {f"p{p:02d}_f{t:06d}" for p in (1, 2, 3) for t in range(T)}
    noise = np.stack([np.stack([np.load(run_dir / "noise" / f"cam{v:02d}_f{t:06d}" / "x.npy")
                                for t in range(T)]) for v in range(V)])
    ref = toy.relax_reference(noise, passes=4)
    np.testing.assert_allclose(np.load(run_dir / "relax_total" / "capture" / "total.npy"),
                               ref[3].sum(axis=0), rtol=1e-5, atol=1e-6)
    call_log()
    again = run(capture, run_dir, toy.window_stages(passes=4, prune=True))
    assert call_log() == {} and again["relax"].skipped == 4 * T      # pruned passes count as done
    run(capture, run_dir, toy.window_stages(passes=5, prune=True))   # one more: reads pass 4
    assert call_log()["relax"] == frames(range(T), "p05_")
    assert _relax_files(run_dir)[0] == {5: set(range(T))}


def test_an_item_that_reads_a_pruned_pass_restarts_the_passes(capture, tmp_path, call_log):
    run_dir = tmp_path / "run"
    run(capture, run_dir, toy.window_stages(passes=4, prune=True))
    total = np.load(run_dir / "relax_total" / "capture" / "total.npy")
    (run_dir / "relax" / "p04_f000005" / "x.npy").unlink()        # lost: pass 3 is pruned
    call_log()
    run(capture, run_dir, toy.window_stages(passes=4, prune=True))
    calls = call_log()["relax"]
    assert calls == {f"p{p:02d}_f{t:06d}" for p in range(1, 5) for t in range(T)}
    np.testing.assert_array_equal(np.load(run_dir / "relax_total" / "capture" / "total.npy"), total)
    run(capture, run_dir, toy.window_stages(passes=3, prune=True))  # fewer: pass 3 was pruned
    assert call_log()["relax"] == {f"p{p:02d}_f{t:06d}" for p in range(1, 4) for t in range(T)}
    assert _relax_files(run_dir)[0] == {3: set(range(T))}
