"""Every executor writes byte-identical outputs and manifests (timings aside): threads, processes, Dask.

The stages are :func:`pipeline_toy_stages.window_stages`: every granularity, a windowed
stage, a whole-sequence stage and a 3-pass windowed stage.
"""

import pickle
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
import pipeline_toy_stages as toy  # noqa: E402
from dynhair.pipeline import DaskExecutor, LocalExecutor, run_pipeline  # noqa: E402
from test_pipeline_resume import manifests, output_files  # noqa: E402

V, T = 2, 5
N_TASKS = V * T + T + 1 + T + 1 + 3 * T + 1  # noise, frame_mean, total, smooth, seq_bound, relax, relax_total


@pytest.fixture
def reference(tmp_path_factory, monkeypatch):
    for var in ("TOY_FAIL_FRAMES", "TOY_OFFSET_FRAMES", "TOY_SLEEP", "TOY_SLEEP_RELAX", "TOY_CALL_LOG"):
        monkeypatch.delenv(var, raising=False)
    tmp = tmp_path_factory.mktemp("ref")
    capture = toy.make_toy_capture(tmp / "cap", views=V, frames=T)
    with LocalExecutor(1) as ex:
        run_pipeline(capture, tmp / "run", toy.window_stages(), executor=ex, progress=False)
    return capture, (output_files(tmp / "run"), manifests(tmp / "run"))


@pytest.mark.parametrize("processes", [False, True], ids=["threads", "processes"])
def test_dask_local_cluster_matches_local(reference, tmp_path, processes):
    capture, expected = reference
    with DaskExecutor("local-cluster", n_workers=2, processes=processes) as ex:
        summary = run_pipeline(capture, tmp_path / "run", toy.window_stages(), executor=ex, progress=False)
    assert summary["noise"].computed == V * T and summary["relax"].computed == 3 * T
    assert (output_files(tmp_path / "run"), manifests(tmp_path / "run")) == expected


def test_process_pool_matches_local(reference, tmp_path):
    capture, expected = reference
    with LocalExecutor(2, processes=True) as ex:
        run_pipeline(capture, tmp_path / "run", toy.window_stages(), executor=ex, progress=False)
    assert (output_files(tmp_path / "run"), manifests(tmp_path / "run")) == expected


def test_tasks_are_small_and_picklable(reference, tmp_path):
    from dynhair.pipeline.executor import ItemTask

    captured = []

    class Recorder(LocalExecutor):
        def run(self, fn, tasks):
            tasks = list(tasks)
            captured.extend(tasks)
            return super().run(fn, tasks)

    capture, _ = reference
    with Recorder(1) as ex:
        run_pipeline(capture, tmp_path / "run", toy.window_stages(), executor=ex, progress=False)
    assert len(captured) == N_TASKS
    for task in captured:
        assert isinstance(task, ItemTask)
        blob = pickle.dumps(task)
        assert len(blob) < 4096  # paths and names, never arrays
        assert pickle.loads(blob) == task
