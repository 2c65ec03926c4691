"""A shared work counter for the parallel batch drivers (dynamic scheduling of scenarios).

numba's ``prange`` hands each thread a fixed, equal share of the iterations (the OpenMP
layer's static schedule). When the threads do not run at the same speed (another process
on one of the cores, or scenarios of unequal cost) the batch waits for the slowest share. A
batch driver that runs ``prange`` over its *workers* and lets each worker take the next
scenario from :func:`take_next` keeps both cores busy to the end. The scenario each thread
runs changes from call to call, not what it computes: every scenario is independent.
"""

from __future__ import annotations

from numba import types
from numba.extending import intrinsic


@intrinsic
def take_next(typingctx, counter):
    """``counter[0] += 1`` as one atomic operation; returns the value before (``counter``: a
    1-element int64 array shared by the workers)."""
    if not (isinstance(counter, types.Array) and counter.dtype == types.int64
            and counter.ndim == 1):
        return None
    sig = types.int64(counter)

    def codegen(context, builder, signature, args):
        array = context.make_array(counter)(context, builder, args[0])
        one = context.get_constant(types.int64, 1)
        return builder.atomic_rmw("add", array.data, one, "monotonic")

    return sig, codegen
