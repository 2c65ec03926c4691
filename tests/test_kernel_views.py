"""The borrowed array views of the compiled kernels (``kernels/borrowed.py``), against plain
numpy, and the threads that run their blocks (``kernels/threads.py``)."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from dcffr.kernels.borrowed import borrowed, keep_alive
from dcffr.kernels.threads import run_blocks


@njit
def _scaled_through_view(a, k):
    owner = a.copy()
    view = borrowed(owner)
    for i in range(view.shape[0]):
        for j in range(view.shape[1]):
            view[i, j] *= k
    total = 0.0
    for i in range(owner.shape[0]):        # the owner sees the writes through the view
        for j in range(owner.shape[1]):
            total += owner[i, j]
    keep_alive((owner,))
    return owner, total, view.shape[0], view.strides[0]


def test_borrowed_view_is_the_same_array():
    a = np.arange(12.0).reshape(3, 4)
    owner, total, rows, row_stride = _scaled_through_view(a, 2.0)
    np.testing.assert_array_equal(owner, 2.0 * a)
    assert total == 2.0 * a.sum()
    assert (rows, row_stride) == (3, 32)


@njit(nogil=True)
def _mark_block(i0, block, hits, threads, thread_id):
    for i in range(i0, min(i0 + block, hits.shape[0])):
        hits[i] += 1
        threads[i] = thread_id


def test_run_blocks_runs_each_block_once_on_the_pool_and_one_block_in_place():
    import threading

    hits, owner = np.zeros(1003, dtype=np.int64), np.zeros(1003, dtype=np.int64)
    run_blocks(lambda i0, *a: _mark_block(i0, *a, threading.get_ident()), 1003, 16, 16, hits,
               owner)
    np.testing.assert_array_equal(hits, np.ones(1003, dtype=np.int64))
    assert threading.get_ident() not in set(owner.tolist())          # on the pool's threads
    one = np.zeros(10, dtype=np.int64)
    run_blocks(lambda i0, *a: _mark_block(i0, *a, threading.get_ident()), 10, 16, 16, one,
               owner)
    assert one.tolist() == [1] * 10 and owner[0] == threading.get_ident()   # in place


def test_run_blocks_reraises_a_blocks_error():
    def kernel(i0):
        if i0 == 32:
            raise ValueError("block 32")
    with pytest.raises(ValueError, match="block 32"):
        run_blocks(kernel, 64, 16)
