"""The per-frame steps of §5 give the same bytes on any worker (what the Dask test relies on)."""

import numpy as np

from dynhair.spacetime.fields import solve_laplace


def test_the_laplace_solve_does_not_depend_on_numpys_global_rng():
    # 24³ voxels: enough for pyamg to build a hierarchy, whose smoothers it weights by
    # spectral radii estimated from np.random.rand vectors
    shape = (24, 24, 24)
    fixed = np.zeros(shape, bool)
    fixed[::5, ::5, ::5] = True
    values = np.random.default_rng(0).standard_normal(shape + (3,))
    out, after = [], []
    for seed in (1, 2):
        np.random.seed(seed)
        out.append(solve_laplace(shape, ~fixed, fixed, values, tol=1e-3))
        after.append(np.random.rand())
    assert np.array_equal(out[0], out[1])
    np.random.seed(1)
    assert after[0] == np.random.rand()           # the caller's RNG state is left as it was
