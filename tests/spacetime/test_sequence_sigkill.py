"""SIGKILL inside §5: the store is never left looking complete, and the rerun resumes."""

import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_sequence import PARAMS, _inputs

from dynhair.export.store import IncompleteStoreError, open_dynamic_strands, partial_store_path
from dynhair.spacetime.sequence import reconstruct_sequence

HELPER = Path(__file__).with_name("sequence_kill_helper.py")


def _run_and_kill(work, store, when: str):
    """Start the helper, SIGKILL it when it prints a line starting with ``when``."""
    import dynhair

    src = str(Path(dynhair.__file__).resolve().parents[1])
    path = os.pathsep.join([src, str(HELPER.parent), str(HELPER.parents[1]),
                            os.environ.get("PYTHONPATH", "")])
    proc = subprocess.Popen([sys.executable, str(HELPER), str(work), str(store), "0.3"],
                            stdout=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": path, "NUMBA_NUM_THREADS": "1"})
    seen = []
    try:
        for line in proc.stdout:
            seen.append(line.strip())
            if line.startswith(when):
                os.kill(proc.pid, signal.SIGKILL)
                break
    finally:
        proc.wait(timeout=120)
    assert proc.returncode == -signal.SIGKILL, seen
    return seen


@pytest.mark.slow
def test_sigkill_mid_stage_leaves_no_complete_store_and_the_rerun_completes(tmp_path):
    _, inp = _inputs()
    clean = tmp_path / "clean.zarr"
    reconstruct_sequence(inp, tmp_path / "w0", clean, None, PARAMS)
    store, work = tmp_path / "strands.zarr", tmp_path / "work"
    # killed while growing frame 2's strands: no store at all
    _run_and_kill(work, store, "frame 2:")
    assert not store.exists()
    # killed while the store is written (frame 2 of 5): the final name is still absent, the
    # partial store beside it does not open as complete
    seen = _run_and_kill(work, store, "write 2")
    assert "frame 0:" not in seen                  # the rerun resumed past the grown frames
    assert not store.exists()
    with pytest.raises(IncompleteStoreError):
        open_dynamic_strands(partial_store_path(store))
    # the rerun completes, equal to a run never killed
    reconstruct_sequence(inp, work, store, None, PARAMS)
    assert not partial_store_path(store).exists()
    a = np.asarray(open_dynamic_strands(store).positions)
    b = np.asarray(open_dynamic_strands(clean).positions)
    assert np.allclose(a, b, equal_nan=True)
