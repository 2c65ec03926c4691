"""Python threads that run compiled kernels side by side, one per core numba uses.

A kernel compiled with ``nogil=True`` releases the GIL, so these threads run its calls in
parallel: the fused batch blocks of the aggregate grid, the network's scenarios, the replay's
tasks. A batch driver that calls its block function once per block from here, instead of a
``prange`` over a parallel function that calls it, runs every block of any batch through the
one compiled entry point a single block uses, and compiles no parallel wrapper (~31 s each
for the two network ones on the 2-core machine). numba optimises a function linked into a
caller again in the caller's context, and not the same way when the caller is compiled fresh
and when it is loaded from the on-disk cache (numba issue #10617): a block inside a cached
parallel kernel differed in the last bits from the same block called from Python
(``tests/test_batch_blocks.py::test_block_boundaries``, warm cache, 2026-12-17). The work
queue is the executor's: each thread takes the next block when it is done with one.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from typing import Callable

import numba

_POOLS: dict[tuple[int, int], ThreadPoolExecutor] = {}


def pool() -> ThreadPoolExecutor:
    """The threads, as many as numba uses (``numba.get_num_threads()``, so that
    ``numba.set_num_threads`` limits these too); one pool per process and count (a forked
    worker inherits the parent's pool object but not its threads)."""
    key = (os.getpid(), numba.get_num_threads())
    if key not in _POOLS:
        _POOLS[key] = ThreadPoolExecutor(max_workers=key[1])
    return _POOLS[key]


def run_blocks(kernel: Callable, n: int, block: int, *args) -> None:
    """``kernel(i0, *args)`` for ``i0 = 0, block, 2·block, ... < n``: one call on the calling
    thread, more on :func:`pool`'s threads (``kernel`` is compiled with ``nogil=True``), each
    thread taking the next when it is done with one. Re-raises a call's exception."""
    starts = range(0, n, block)
    if len(starts) == 1:
        kernel(0, *args)
        return
    for job in [pool().submit(kernel, i0, *args) for i0 in starts]:
        job.result()
