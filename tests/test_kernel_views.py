"""The borrowed array views and the shared work counter of the compiled kernels
(``kernels/borrowed.py``, ``kernels/work_queue.py``), against plain numpy."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from dcffr.kernels.borrowed import borrowed, keep_alive
from dcffr.kernels.work_queue import take_next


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


@njit
def _take_all(n):
    counter = np.zeros(1, dtype=np.int64)
    out = np.empty(n, dtype=np.int64)
    for i in range(n):
        out[i] = take_next(counter)
    return out, counter[0]


def test_take_next_counts_up():
    taken, final = _take_all(5)
    np.testing.assert_array_equal(taken, np.arange(5))
    assert final == 5


@njit(parallel=True)
def _each_once(n):
    counter = np.zeros(1, dtype=np.int64)
    hits = np.zeros(n, dtype=np.int64)
    for _ in prange(n):
        i = take_next(counter)
        while i < n:
            hits[i] += 1
            i = take_next(counter)
    return hits


def test_take_next_hands_each_item_out_once_in_parallel():
    np.testing.assert_array_equal(_each_once(1000), np.ones(1000, dtype=np.int64))
