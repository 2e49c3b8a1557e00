"""§5 over a real Dask cluster on this machine: a scheduler and two workers (subprocesses),
one worker SIGKILLed while the EM passes run; the run completes and its strands equal a
local run's bit for bit (slow: a tiny synthetic capture, ~4 min on a loaded 2-core machine)."""

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from dynhair.export.store import open_dynamic_strands
from dynhair.pipeline import DaskExecutor, LocalExecutor
from dynhair.spacetime.em import EMParams
from dynhair.stages import default_stages, run_stages
from dynhair.stages.spacetime import SpacetimeConfig

CONFIG = SpacetimeConfig(strands=40, em=EMParams(max_iterations=3, min_iterations=2))
UPSTREAM = ["gt_ribbons", "paths", "head_tracking", "scalp_roots", "hair_masks"]


def _env():
    import dynhair

    src = str(Path(dynhair.__file__).resolve().parents[1])
    return {**os.environ, "PYTHONPATH": os.pathsep.join([src, os.environ.get("PYTHONPATH", "")]),
            "NUMBA_NUM_THREADS": "1"}


def _dask(*args, log):
    return subprocess.Popen([str(Path(sys.executable).with_name("dask")), *args], env=_env(),
                            stdout=log, stderr=subprocess.STDOUT)


def _wait_for(predicate, timeout, what):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return
        time.sleep(0.2)
    raise TimeoutError(f"{what} within {timeout} s")


@pytest.mark.slow
def test_two_dask_workers_one_killed_mid_em_give_the_local_strands(tmp_path):
    from dynhair.synth import make_capture

    cap = tmp_path / "cap"
    make_capture(cap, preset="tiny", frames=5, strands=60, seed=1)
    stages = default_stages(ribbons="gt", spacetime=CONFIG)
    local = tmp_path / "local"
    with LocalExecutor(1) as ex:
        run_stages(cap, local, stages, executor=ex, only=UPSTREAM, progress=False)
    cluster_run = tmp_path / "cluster"
    shutil.copytree(local, cluster_run)             # the same upstream items, cached
    with LocalExecutor(1) as ex:
        run_stages(cap, local, stages, executor=ex, only=["spacetime"], progress=False)

    sched_file = tmp_path / "scheduler.json"
    log = open(tmp_path / "dask.log", "w")
    procs = [_dask("scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                   "--scheduler-file", str(sched_file), log=log)]
    try:
        _wait_for(sched_file.exists, 60, "the scheduler did not start")
        workers = [_dask("worker", "--scheduler-file", str(sched_file), "--nthreads", "1",
                         "--no-nanny", "--no-dashboard", "--host", "127.0.0.1", log=log)
                   for _ in range(2)]
        procs += workers
        import json

        address = json.loads(sched_file.read_text())["address"]
        killed = {}

        def kill_mid_em():                   # once the first EM pass item is committed
            em = cluster_run / "spacetime_em"
            try:
                _wait_for(lambda: any(em.glob("p01_*/.done.json")), 600, "no EM item")
            except TimeoutError:
                return
            os.kill(workers[0].pid, signal.SIGKILL)
            killed["at"] = sorted(p.parent.name for p in em.glob("*/.done.json"))

        watcher = threading.Thread(target=kill_mid_em, daemon=True)
        with DaskExecutor(address) as ex:
            _wait_for(lambda: len(ex.client.scheduler_info()["workers"]) == 2, 60,
                      "two workers did not connect")
            watcher.start()
            run_stages(cap, cluster_run, stages, executor=ex, only=["spacetime"],
                       progress=False)
        watcher.join(timeout=5)
        assert killed and workers[0].wait(timeout=10) == -signal.SIGKILL
        # killed mid-§5: the EM had not finished its passes
        assert not any(n.startswith(f"p{CONFIG.em.max_iterations:02d}") for n in killed["at"])
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)
        log.close()
    a = open_dynamic_strands(cluster_run / "strands.zarr")
    b = open_dynamic_strands(local / "strands.zarr")
    # bit for bit: nothing in §5 depends on the worker, its thread counts or the order
    # in which the items ran
    assert np.array_equal(np.asarray(a.positions), np.asarray(b.positions), equal_nan=True)
    assert np.array_equal(np.asarray(a.valid), np.asarray(b.valid))
