"""Borrowed array views and data pointers for the hot loops of the compiled kernels (no
reference count).

numba's IR inlining (``inline="always"``) hands every array argument of an inlined helper to
its body as a new variable, with an ``NRT_incref``/``NRT_decref`` pair around it; numba's
reference-count pruning keeps many of these pairs (the body's branches put the decrefs in
several blocks). In a time-step loop they are atomic read-modify-writes of the array's
``MemInfo`` at every call: in the classical network kernel they took 27 % of a 1-thread
batch (``perf`` samples, ``docs/network.md`` §8), and an array shared by the scenarios of a
parallel batch (the governor parameters, the meter positions) has one ``MemInfo`` that both
threads write, so its cache line moves between the cores at every call.

:func:`borrowed` returns the same array (same data, shape and strides, same numba type)
without a ``MemInfo``: numba's reference-count calls on it return at once. The caller must
keep the owning array alive while it uses the view: views of the kernel's arguments are
safe (the caller of the kernel owns them), views of arrays the kernel allocates need the
owner used after the last use of the view (:func:`keep_alive`). :func:`data_pointer`
returns a contiguous array's data pointer, which LLVM can vectorise lane loops over
(the aggregate kernel's block buffers).
"""

from __future__ import annotations

from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic


@intrinsic
def borrowed(typingctx, arr):
    """``arr`` without its ``MemInfo`` (and without its Python parent): a view that numba
    does not reference-count. Valid while the owner of ``arr`` lives."""
    if not isinstance(arr, types.Array):
        return None
    sig = arr(arr)

    def codegen(context, builder, signature, args):
        src = context.make_array(arr)(context, builder, args[0])
        view = context.make_array(arr)(context, builder)
        view.meminfo = cgutils.get_null_value(view.meminfo.type)
        view.parent = cgutils.get_null_value(view.parent.type)
        view.nitems = src.nitems
        view.itemsize = src.itemsize
        view.data = src.data
        view.shape = src.shape
        view.strides = src.strides
        return view._getvalue()

    return sig, codegen


@intrinsic
def data_pointer(typingctx, arr):
    """The data pointer of a contiguous array (a numba ``CPointer``; index it as the array).

    Why the aggregate kernel's block buffers are used through their pointers: numba's IR inlining
    (``inline="always"``) hands an array to an inlined function as a new variable with an
    incref/decref pair (calls into the runtime); in a lane loop those calls sit among the
    branches of the inlined body, numba's reference-count pruning (which runs before LLVM
    turns the branches into selects) keeps them, and a call in the loop stops LLVM's loop
    vectoriser (docs/kernels.md). A pointer has no reference count. The caller keeps the
    array alive while it uses the pointer."""
    sig = types.CPointer(arr.dtype)(arr)

    def codegen(context, builder, signature, args):
        return context.make_array(arr)(context, builder, args[0]).data

    return sig, codegen


@njit(cache=True)
def keep_alive(owners):
    """Use ``owners`` (a tuple of arrays): called after the last use of their borrowed views,
    it keeps numba from freeing them earlier."""
    return len(owners)
