"""Compiled passes of the frequency reader's checks (:func:`dcffr.io.frequency.read_frequency`).

Each function is one pass over the recording where numpy made several (a difference array, its
float32 copy, comparison masks, order keys, histograms, each a temporary of the whole block):
the same IEEE operations (no fast-math), so the same counts, indices and median as the numpy
passes they replace. The GIL is released (the reader's decode thread runs meanwhile). The
reader calls them block by block (its recording may be in temporary files: docs/frequency-data.md
"Recordings of any length"); rule 2's sort and rule 3's compaction run in place.
"""

from __future__ import annotations

import numpy as np
from numba import njit

KEY_BINS = 1 << 16      #: bins of each 16-bit half of a float32 order key


@njit(cache=True, nogil=True, inline="always")
def _order_key(d):
    """uint32 key ordered as the float32 ``d`` (sign bit flipped, negatives' bits inverted)."""
    u = d.view(np.uint32)
    if u >= np.uint32(0x80000000):
        return np.uint32(~u)
    return np.uint32(u | np.uint32(0x80000000))


@njit(cache=True, nogil=True, error_model="numpy")
def append_seconds(src, origin, dst, at):
    """dst[at + i] = src[i] - origin [s]; returns (values not finite, min, max of the finite
    ones; NaN when none)."""
    bad, lo, hi = 0, np.inf, -np.inf
    for i in range(src.size):
        x = src[i] - origin
        dst[at + i] = x
        if np.isfinite(x):
            lo = min(lo, x)
            hi = max(hi, x)
        else:
            bad += 1
    if bad == src.size:
        return bad, np.nan, np.nan
    return bad, lo, hi


@njit(cache=True, nogil=True, error_model="numpy")
def append_ns(ns, missing, origin_ns, dst, at):
    """dst[at + i] = float(ns[i] - origin_ns) / 1e9 [s] (the int64 difference exact, then
    rounded), NaN where ``missing`` (empty: none is); returns as :func:`append_seconds`."""
    bad, lo, hi = 0, np.inf, -np.inf
    has_missing = missing.size > 0
    for i in range(ns.size):
        if has_missing and missing[i]:
            dst[at + i] = np.nan
            bad += 1
            continue
        x = np.float64(ns[i] - origin_ns) / 1e9
        dst[at + i] = x
        lo = min(lo, x)
        hi = max(hi, x)
    if bad == ns.size:
        return bad, np.nan, np.nan
    return bad, lo, hi


@njit(cache=True, nogil=True, error_model="numpy")
def interval_summary(t):
    """Over the float32 intervals ``float32(t[i+1] - t[i])``: (how many are negative, how
    many are 0, the smallest and the largest order key; vectorised)."""
    backward, zeros = 0, 0
    low, high = np.uint32(0xFFFFFFFF), np.uint32(0)
    for i in range(t.size - 1):
        d = np.float32(t[i + 1] - t[i])
        backward += d < 0
        zeros += d == 0
        k = _order_key(d)
        low = min(low, k)
        high = max(high, k)
    return backward, zeros, low, high


@njit(cache=True, nogil=True, error_model="numpy")
def first_with_key(t, key):
    """The first i whose float32 interval has the order key ``key`` (-1: none)."""
    for i in range(t.size - 1):
        if _order_key(np.float32(t[i + 1] - t[i])) == key:
            return i
    return -1


@njit(cache=True, nogil=True, error_model="numpy")
def zero_intervals(t, out):
    """i + 1 of each float32 interval t[i+1] - t[i] that is 0, in order, into ``out``
    (int64, the number of them)."""
    count = 0
    for i in range(t.size - 1):
        if np.float32(t[i + 1] - t[i]) == 0 and count < out.size:
            out[count] = i + 1
            count += 1


@njit(cache=True, nogil=True, error_model="numpy")
def key_histogram(t, positive_only, high, hist):
    """Counts of the float32 intervals' order keys (only of the positive intervals with
    ``positive_only``): ``high`` < 0: of the high 16 bits; else of the low 16 bits of the keys
    whose high 16 bits are ``high``. Added to ``hist`` (KEY_BINS int64)."""
    for i in range(t.size - 1):
        d = np.float32(t[i + 1] - t[i])
        if positive_only and not d > 0:
            continue
        k = _order_key(d)
        if high < 0:
            hist[k >> 16] += 1
        elif (k >> 16) == high:
            hist[k & 0xFFFF] += 1


@njit(cache=True, nogil=True, error_model="numpy")
def bad_values(v, nominal_hz, band_hz, keep):
    """(values not finite, finite values with |v - nominal_hz| > band_hz); ``keep`` (bool, the
    size of v, or empty) is set True where a value is finite and within the band."""
    nan, impossible = 0, 0
    with_keep = keep.size > 0
    for i in range(v.size):
        x = v[i]
        finite = np.isfinite(x)
        ok = finite and abs(x - nominal_hz) <= band_hz
        if not finite:
            nan += 1
        elif not ok:
            impossible += 1
        if with_keep:
            keep[i] = ok
    return nan, impossible


@njit(cache=True, nogil=True, error_model="numpy")
def long_intervals(t, threshold_s, out):
    """How many intervals t[i+1] - t[i] (float64) exceed ``threshold_s``; their i written to
    ``out`` (int64, that size, or empty)."""
    count = 0
    with_out = out.size > 0
    for i in range(t.size - 1):
        if t[i + 1] - t[i] > threshold_s:
            if with_out:
                out[count] = i
            count += 1
    return count


@njit(cache=True, nogil=True, error_model="numpy")
def insert_in_order(t, v, w, start, stop, budget):
    """Stable insertion sort, rows ``start``..``stop``-1 (``start`` >= 1) moved into the rows
    before them, which are in order: each row moves back past the rows with a strictly later
    time (the order of ``np.argsort(kind="stable")``); ``v`` and ``w`` (empty: none) move with
    ``t``. Returns (rows moved past, the next row to insert): stops after the row that takes the
    moves past ``budget`` (the rows before it in order, those after it untouched)."""
    moves = 0
    with_w = w.size > 0
    for i in range(start, stop):
        x = t[i]
        if not x < t[i - 1]:
            continue
        y = v[i]
        z = w[i] if with_w else 0.0
        j = i
        while j > 0 and t[j - 1] > x:
            t[j] = t[j - 1]
            v[j] = v[j - 1]
            if with_w:
                w[j] = w[j - 1]
            j -= 1
        t[j] = x
        v[j] = y
        if with_w:
            w[j] = z
        moves += i - j
        if moves > budget:
            return moves, i + 1
    return moves, stop


@njit(cache=True, nogil=True, error_model="numpy")
def drop_repeated_times(t, v, w, start, stop, write, previous_t, kept_v):
    """Rule 3 in place over rows ``start``..``stop``-1 (``start`` >= 1): a row whose float32
    interval to the previous row read is 0 is dropped, and counted as conflicting when its
    value differs from the row kept before its run (NaN equal to NaN); the others are moved to
    ``write``; ``w`` (empty: none) moves with them. ``previous_t`` and ``kept_v`` are the time
    of row ``start`` - 1 and the value of the last row kept (carried from block to block).
    Returns (write, previous_t, kept_v, rows dropped, conflicting)."""
    dropped, conflicting = 0, 0
    with_w = w.size > 0
    for i in range(start, stop):
        x = t[i]
        y = v[i]
        if np.float32(x - previous_t) == 0:
            dropped += 1
            if not (y == kept_v or (np.isnan(y) and np.isnan(kept_v))):
                conflicting += 1
        else:
            t[write] = x
            v[write] = y
            if with_w:
                w[write] = w[i]
            write += 1
            kept_v = y
        previous_t = x
    return write, previous_t, kept_v, dropped, conflicting
