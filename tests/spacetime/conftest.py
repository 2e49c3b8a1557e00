"""The §5 tests call many small batched predictions: numba's thread pool costs more than it
gives there (measured 8x slower on a loaded 2-core machine), so they run single-threaded."""

import numba
import pytest


@pytest.fixture(autouse=True)
def _one_numba_thread():
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(before)
