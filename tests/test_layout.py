"""kernels/layout.py: the views the step reads its records and state rows through."""

import gc

import numpy as np
import pytest
from numba import njit
from numba.core.errors import TypingError

from swarm_cov_env.kernels.layout import view_of


@njit
def _rows(flat, start, n, k):
    return view_of(flat, start, (n, k))


@njit
def _blocks(flat, start, n, k, m):
    return view_of(flat, start, (n, k, m))


@njit
def _view_of_a_fresh_array(size, n):
    flat = np.arange(size) * 1.5  # owned by the view alone once this returns
    return view_of(flat, 3, (n, 2))


@njit
def _write_through(flat, start, n):
    rows = view_of(flat, start, (n, 2))
    for i in range(n):
        rows[i, 1] = -i
    return rows.strides[0]


@pytest.mark.parametrize("dtype", [np.float64, np.int64, np.bool_, np.float32])
@pytest.mark.parametrize("start", [0, 1, 7])
def test_views_equal_the_reshaped_slice(dtype, start):
    flat = (np.arange(64) % 5).astype(dtype)
    for n, k in [(4, 2), (1, 3), (0, 2), (7, 8)]:
        got = _rows(flat, start, n, k)
        want = flat[start:start + n * k].reshape(n, k)
        assert got.shape == want.shape and got.strides == want.strides and got.dtype == want.dtype
        np.testing.assert_array_equal(got, want)
        if n * k:
            assert np.shares_memory(got, flat)
    got = _blocks(flat, start, 3, 2, 2)
    np.testing.assert_array_equal(got, flat[start:start + 12].reshape(3, 2, 2))
    assert got.strides == flat[start:start + 12].reshape(3, 2, 2).strides


def test_a_view_keeps_its_array_alive_and_writes_through():
    view = _view_of_a_fresh_array(40, 5)
    gc.collect()
    np.testing.assert_array_equal(view, (np.arange(40) * 1.5)[3:13].reshape(5, 2))
    flat = np.zeros(20)
    assert _write_through(flat, 4, 3) == 16
    np.testing.assert_array_equal(flat[4:10], [0, 0, 0, -1, 0, -2])
    assert (flat[:4] == 0).all() and (flat[10:] == 0).all()


def test_only_a_contiguous_flat_array_has_views():
    with pytest.raises(TypingError):
        _rows(np.zeros((4, 4)), 0, 2, 2)
    with pytest.raises(TypingError):
        _rows(np.zeros(16)[::2], 0, 2, 2)


LEAK_CHECK = """
import gc
import numpy as np
from numba import njit
from numba.core.runtime import rtsys
from swarm_cov_env.kernels.layout import view_of

@njit
def returned(size, n):
    return view_of(np.arange(size) * 1.5, 3, (n, 2))

@njit
def dropped(size, n):
    return view_of(np.arange(size) * 1.5, 3, (n, 2))[1, 1]

returned(40, 5), dropped(40, 5)
gc.collect()
before = rtsys.get_allocation_stats()
for _ in range(500):
    view = returned(40, 5)
    del view
    dropped(40, 5)
gc.collect()
after = rtsys.get_allocation_stats()
print(after.mi_alloc - before.mi_alloc, after.mi_free - before.mi_free)
"""


def test_views_hold_exactly_one_reference():
    """Every array a view was made of is freed once the view is gone (no reference leaked, none
    missing): numba's allocation counters, which need NUMBA_NRT_STATS before numba starts."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "NUMBA_NRT_STATS": "1"}
    done = subprocess.run([sys.executable, "-c", LEAK_CHECK], env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    allocated, freed = map(int, done.stdout.split())
    assert allocated >= 1000 and allocated == freed
