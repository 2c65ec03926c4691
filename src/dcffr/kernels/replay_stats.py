"""Streaming statistics of a replay (:mod:`dcffr.replay.run`): one compiled pass per chunk.

:func:`fold_chunk` folds one chunk of the prescribed kernel's record (N_REC, lanes, n) into
every per-lane accumulator at once — compute service and activity, UPS energy throughput and
the SOC range, the downsampled time series — in a single read of the record, for a range of
lanes (the GIL is released: the caller's threads take lanes side by side; a ``prange`` team
started per chunk had cost 10–25 ms per chunk on the loaded host). :func:`step_fold_lanes`
steps plain lanes and folds them with the same fold: a SIMD group's buffer of 256 samples as
it fills (:func:`~dcffr.kernels.prescribed_block.run_blocks`, no record written), one lane
alone sub-chunk by sub-chunk of a record in the core's cache; :func:`step_fold_product_lanes`
the same for product lanes (and the rows of the delivery scoring kept). :func:`fold_frequency`
does the same for the lane-independent frequency figures. Definitions of the figures:
``docs/replay.md``."""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types
from numba.extending import overload

from .battery import throughput_sample
from .common import FASTMATH
from .datacenter import (O_ACTIVE, O_BACKLOG, O_CMD, O_DEFER, O_P_COOL, O_P_DC, O_P_IT, O_P_UPS,
                         O_SOC)
from .prescribed import O_DEFER_MWH, O_UPS_MEAN, run_one_lane
from .prescribed_block import GROUP_LANES, flush_buffer, run_blocks
from .prescribed_product import run_product_lane
from .prescribed_product_block import run_product_block

#: accumulator slots of :func:`fold_chunk` (``acc`` rows)
(A_BACKLOG_MAX, A_DEFERRED_TIME, A_DEFERRED, A_CAUGHT_UP, A_REBOUND, A_IT_REBOUND,
 A_ACTIVE_TIME, A_ACTIVATIONS, A_PREV_ACTIVE, A_OPEN_START) = range(10)
N_ACC = 10
BACKLOG_DECADES = (-9.0, 3.0)   #: log bins of the backlog histogram [log10 MWh]
BACKLOG_BINS_PER_DECADE = 100
#: record rows of the downsampled series, in the order of ``series``' second axis
SERIES_ROWS = (O_SOC, O_P_UPS, O_P_DC, O_BACKLOG, O_DEFER)
#: lanes one task of :func:`step_fold_lanes` steps together (prescribed_block's SIMD group)
TASK_LANES = GROUP_LANES
#: samples per sub-chunk of a one-lane task of :func:`step_fold_lanes` (run_one_lane writes
#: a record): N_REC × 8 B × this (0.8 MB), folded while in the core's L2 (2 MB on this host)
SUB_CHUNK_SAMPLES = 8192
#: samples per sub-chunk of a one-lane task of :func:`step_fold_product_lanes`
#: (run_product_lane writes a record: N_REC × 8 B × this, 0.2 MB, folded while in L2)
PRODUCT_SUB_CHUNK_SAMPLES = 2048
#: rows of the chunk :func:`step_fold_product_lanes` keeps for the delivery scoring
#: (``kept``): site draw P_dc [MW], SOC, facility load P_it + P_cool [MW], backlog [MWh]
(K_P_DC, K_SOC, K_LOAD, K_BACKLOG) = range(4)
N_KEEP = 4
#: slots of the energy accumulator (``energy`` rows, :func:`dcffr.kernels.battery.throughput_scan`)
N_ENERGY = 4


@njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
def fold_chunk(lane_lo, lane_hi, rec, hold, clock_s, p0, it0, ups_lo, ups_hi, deferred_mwh,
               product, soc_floor, bucket_size, acc, ups_hist, backlog_hist, durations,
               n_durations, energy, soc_range, series):
    """Fold one chunk of the record (N_REC, lanes, n), samples held ``hold`` [s], into the
    per-lane accumulators of lanes ``lane_lo..lane_hi-1`` (all carried across chunks except
    ``durations``/``series``).

    acc (N_ACC, lanes): A_* slots; ups_hist (lanes, bins): time [s] per uniform bin of the
    mean UPS power on [ups_lo, ups_hi] (clipped into it); backlog_hist (lanes, 2 + decades ×
    bins/decade): time per backlog bin ([0, 1e-9), log bins, >= 1e3 MWh); durations
    (lanes, >= (n + 1) // 2): the activations that ended in this chunk [s of analysed time],
    n_durations (lanes) their count; ``clock_s`` is the analysed time at the chunk start.
    energy (N_ENERGY, lanes): the sums of :func:`~dcffr.kernels.battery.throughput_scan`
    (requested UPS power: the services' request less IT's share, ``O_CMD − O_DEFER``, on
    ``product`` lanes, else the delivered mean); soc_range (2, lanes): SOC min and max.
    series (lanes, 5, 3, buckets): min, max and mean of the record rows SERIES_ROWS over
    buckets of ``bucket_size`` samples (the last may be shorter).
    """
    n = hold.shape[0]
    soc = rec[O_SOC]                  # the fold's SOC copy lands on itself (_fold_span)
    for b in range(lane_lo, lane_hi):
        carry = _fold_start(clock_s)
        _fold_span(b, rec, 0, n, hold, p0[b], it0[b], ups_lo[b], ups_hi[b], deferred_mwh,
                   product[b], soc_floor[b], bucket_size, acc, ups_hist, backlog_hist,
                   durations, soc_range, series, soc, carry)
        _fold_end(b, carry, n_durations, energy)


@njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
def step_fold_lanes(b0, b1, p, lanes, df_hz, trace, hold, max_step_s, x, clocks, ring, held,
                    coef, rec, soc_out, clock_s, p0, it0, ups_lo, ups_hi, deferred_mwh,
                    product, soc_floor, bucket_size, acc, ups_hist, backlog_hist, durations,
                    n_durations, energy, soc_range, series):
    """Step lanes ``b0..b1-1`` through the chunk and fold them (:func:`fold_chunk`'s
    accumulators, after ``soc_out``); ``soc_out`` (lanes, >= n) receives each lane's SOC for
    the cycling and ageing feeds. Several lanes: stepped in SIMD groups, each group's buffered
    samples folded as the buffer fills (:func:`~dcffr.kernels.prescribed_block.run_blocks`
    with a fold tuple: :func:`fold_buffer`; ``rec`` is not used). One lane:
    :func:`~dcffr.kernels.prescribed.run_one_lane` sub-chunk by sub-chunk into ``rec``
    (N_REC, lanes, sub), lane b0's rows, each folded while in the cache. The kernel's
    arguments as ``run_one_lane``'s (lanes without a product controller, ideal meter),
    ``clocks`` (lanes, N_CLOCK) each lane's clock (all end as the first's). The fold's
    running sums carry across the flushes or sub-chunks, so that the figures are those of
    one pass over the chunk. Lanes of a chunk are independent tasks (the GIL is released)."""
    n = hold.shape[0]
    carry = np.empty((b1 - b0, N_CARRY))
    for b in range(b0, b1):
        carry[b - b0] = _fold_start(clock_s)
    if b1 - b0 == 1:
        sub = rec.shape[2]
        for s0 in range(0, n, sub):
            s1 = min(s0 + sub, n)
            _step_one_lane(b0, s0, s1, p, lanes, df_hz, trace, hold, max_step_s, x, clocks,
                           ring, held, coef, rec)
            _fold_span(b0, rec, s0, s1, hold, p0[b0], it0[b0], ups_lo[b0], ups_hi[b0],
                       deferred_mwh, product[b0], soc_floor[b0], bucket_size, acc, ups_hist,
                       backlog_hist, durations, soc_range, series, soc_out, carry[0])
    else:
        fold = (b0, carry, soc_out, p0, it0, ups_lo, ups_hi, deferred_mwh, product, soc_floor,
                bucket_size, acc, ups_hist, backlog_hist, durations, soc_range, series)
        run_blocks(p, lanes, b0, b1 - b0, df_hz, trace, hold, max_step_s, x, clocks[b0], ring,
                   held, coef, fold)
        for b in range(b0 + 1, b1):
            clocks[b, :] = clocks[b0, :]
    for b in range(b0, b1):
        _fold_end(b, carry[b - b0], n_durations, energy)


@njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
def step_fold_product_lanes(b0, b1, slots, p, lanes, df_hz, trace, hold, max_step_s, x, clocks,
                            ring, held, coef, rec, kept, clock_s, p0, it0, ups_lo, ups_hi,
                            deferred_mwh, product, soc_floor, bucket_size, acc, ups_hist,
                            backlog_hist, durations, n_durations, energy, soc_range, series):
    """:func:`step_fold_lanes` for product lanes with an ideal meter, and what the delivery
    scoring needs copied into ``kept`` (N_KEEP, lanes, >= n: the K_* rows, K_SOC also the
    cycling and ageing feeds'). Several lanes: stepped by
    :func:`~dcffr.kernels.prescribed_product_block.run_product_block` (``slots``: its
    ``slots_for`` of the lanes), each group's buffered samples folded and copied as the buffer
    fills (a sink of :func:`fold_product_buffer`; ``rec`` is not used). One lane:
    :func:`~dcffr.kernels.prescribed_product.run_product_lane` sub-chunk by sub-chunk into
    ``rec`` (N_REC, lanes, sub), each sub-chunk folded while in the cache. The fold's carry
    runs across the flushes or sub-chunks: the figures of one pass over the chunk.
    ``clocks[b0]`` is the task's clock (lanes b0 + 1..b1 - 1 get it at the end: all end
    equal). The GIL is released."""
    n = hold.shape[0]
    carry = np.empty((b1 - b0, N_CARRY))
    for b in range(b0, b1):
        carry[b - b0] = _fold_start(clock_s)
    soc_out = kept[K_SOC]
    if b1 - b0 == 1:        # a group would step 8 vector lanes for it
        sub = rec.shape[2]
        for s0 in range(0, n, sub):
            s1 = min(s0 + sub, n)
            run_product_lane(p, lanes, b0, df_hz[:, s0:s1], trace, hold[s0:s1], max_step_s, x,
                             clocks[b0], ring, held, coef, rec[:, :, :s1 - s0])
            _fold_span(b0, rec, s0, s1, hold, p0[b0], it0[b0], ups_lo[b0], ups_hi[b0],
                       deferred_mwh, product[b0], soc_floor[b0], bucket_size, acc, ups_hist,
                       backlog_hist, durations, soc_range, series, soc_out, carry[0])
            _keep_rows(kept, b0, rec, b0, s0, s1)
    else:
        fold = (b0, carry, soc_out, p0, it0, ups_lo, ups_hi, deferred_mwh, product, soc_floor,
                bucket_size, acc, ups_hist, backlog_hist, durations, soc_range, series)
        run_product_block(p, lanes, b0, b1 - b0, df_hz, trace, hold, max_step_s, x,
                          clocks[b0], ring, held, coef, (fold, kept), slots)
        for b in range(b0 + 1, b1):
            clocks[b, :] = clocks[b0, :]
    for b in range(b0, b1):
        _fold_end(b, carry[b - b0], n_durations, energy)


@njit(cache=True, inline="always")
def _keep_rows(kept, b, rec, i, k0, k1):
    """Lane b's rows of the delivery scoring for chunk samples k0..k1-1 into ``kept``, from
    its record row i at ``rec[:, i, k - k0]``."""
    for k in range(k1 - k0):
        kept[K_P_DC, b, k0 + k] = rec[O_P_DC, i, k]
        kept[K_LOAD, b, k0 + k] = rec[O_P_IT, i, k] + rec[O_P_COOL, i, k]
        kept[K_BACKLOG, b, k0 + k] = rec[O_BACKLOG, i, k]


@njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
def fold_buffer(fold, buffered, hold, k0, k1, g0, ng):
    """Fold chunk samples ``k0..k1-1`` of lanes ``g0..g0+ng-1``, lane g0 + i's record at
    ``buffered[:, i, k - k0]`` (a SIMD group's buffer: the flush of
    :func:`~dcffr.kernels.prescribed_block.run_blocks`), by :func:`_fold_span`.
    ``fold``: ``(c0, carry, soc_out, p0, …, series)``, :func:`step_fold_lanes`' fold
    arguments, lane b's carry at ``carry[b - c0]``."""
    (c0, carry, soc_out, p0, it0, ups_lo, ups_hi, deferred_mwh, product, soc_floor,
     bucket_size, acc, ups_hist, backlog_hist, durations, soc_range, series) = fold
    # the accumulators from lane g0 on: lane g0 + i is the buffer's lane i
    acc_g = acc[:, g0:]
    ups_g = ups_hist[g0:]
    backlog_g = backlog_hist[g0:]
    durations_g = durations[g0:]
    soc_range_g = soc_range[:, g0:]
    series_g = series[g0:]
    soc_g = soc_out[g0:]
    for i in range(ng):
        b = g0 + i
        _fold_span(i, buffered, k0, k1, hold, p0[b], it0[b], ups_lo[b], ups_hi[b],
                   deferred_mwh, product[b], soc_floor[b], bucket_size, acc_g, ups_g,
                   backlog_g, durations_g, soc_range_g, series_g, soc_g, carry[b - c0])


@njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
def fold_product_buffer(fold_kept, buffered, hold, k0, k1, g0, ng):
    """:func:`fold_buffer` of ``fold_kept = (fold, kept)``, and the rows of the delivery
    scoring of lanes g0..g0+ng-1 copied into ``kept`` (:func:`step_fold_product_lanes`)."""
    fold, kept = fold_kept
    fold_buffer(fold, buffered, hold, k0, k1, g0, ng)
    for i in range(ng):
        _keep_rows(kept, g0 + i, buffered, i, k0, k1)


@overload(flush_buffer, jit_options=dict(error_model="numpy", fastmath=FASTMATH))
def _flush_to_fold(sink, buffered, hold_s, k0, k1, g0, ng):
    """prescribed_block.flush_buffer for a sink of :func:`fold_buffer`'s tuple, or of
    :func:`fold_product_buffer`'s (that tuple and ``kept``)."""
    if isinstance(sink, types.BaseTuple) and len(sink) == 2:
        return lambda sink, buffered, hold_s, k0, k1, g0, ng: fold_product_buffer(
            sink, buffered, hold_s, k0, k1, g0, ng)
    if isinstance(sink, types.BaseTuple):
        return lambda sink, buffered, hold_s, k0, k1, g0, ng: fold_buffer(
            sink, buffered, hold_s, k0, k1, g0, ng)
    return None


@njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
def _step_one_lane(b, s0, s1, p, lanes, df_hz, trace, hold, max_step_s, x, clocks, ring, held,
                   coef, rec):
    """Lane b through samples s0..s1-1 of the chunk into ``rec[:, b, :s1 - s0]`` by
    :func:`~dcffr.kernels.prescribed.run_one_lane` (its state, ring and coefficients carry
    over: the same bits as one call over the chunk)."""
    one_trace = np.zeros(lanes, np.int64)        # the (1, m) view below is lane b's trace row
    df = df_hz[trace[b], s0:s1].reshape((1, s1 - s0))
    run_one_lane(p, lanes, b, df, one_trace, hold[s0:s1], max_step_s, x, clocks[b], ring,
                 held, coef, rec)


#: slots of a lane's fold state carried across flushes or sub-chunks (:func:`_fold_span`):
#: analysed time [s], the chunk's energy sums (throughput_sample's), the count of ended
#: activations, and the open bucket's min, max and sum of each SERIES_ROWS row
(C_T, C_DIS, C_CHG, C_AT_FLOOR, C_SHORT, C_COUNT) = range(6)
C_LO, C_HI, C_SUM = 6, 11, 16
N_CARRY = 21


@njit(cache=True, inline="always")
def _fold_start(clock_s):
    carry = np.zeros(N_CARRY)
    carry[C_T] = clock_s
    return carry


@njit(cache=True, inline="always")
def _fold_end(b, carry, n_durations, energy):
    n_durations[b] = int(carry[C_COUNT])
    energy[0, b] += carry[C_DIS] / 3600.0
    energy[1, b] += carry[C_CHG] / 3600.0
    energy[2, b] += carry[C_AT_FLOOR]
    energy[3, b] += carry[C_SHORT] / 3600.0


@njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
def _fold_span(b, rec, s0, s1, hold, p0, it0, ups_lo, ups_hi, deferred_mwh, product, floor,
               bucket_size, acc, ups_hist, backlog_hist, durations, soc_range, series, soc_out,
               carry):
    """Fold samples s0..s1-1 of the chunk (n = hold.size samples), their record at
    ``rec[:, b, k - s0]``, into lane b's accumulators; ``carry`` (N_CARRY) holds what runs on
    to the next span (the open bucket, the chunk's sums); the accumulators are locals within
    the span, so one span or many give the same bits. Copies the SOC into ``soc_out[b, k]``.

    Each bucket's part of the span in two loops over its samples, each in the record's
    order and with its running values in registers: the series (:func:`_series_part`), then
    the histograms, the activations and the energy sums."""
    n = hold.shape[0]
    nb_ups = ups_hist.shape[1]
    nb_b = backlog_hist.shape[1]
    span = ups_hi - ups_lo
    log_edge = 10.0 ** BACKLOG_DECADES[0]
    keys = BIN_BASE.size if nb_b == BIN_BASE[-1] + 1 else 0   # the tables' bins, else none
    ups_bins = span > 0.0
    ku = np.zeros(min(bucket_size, s1 - s0), np.int64)      # a part's UPS power bins
    ups_row = ups_hist[b]
    backlog_row = backlog_hist[b]
    dur_row = durations[b]
    t = carry[C_T]
    dis = carry[C_DIS]
    chg = carry[C_CHG]
    at_floor = carry[C_AT_FLOOR]
    short = carry[C_SHORT]
    count = int(carry[C_COUNT])
    soc_lo = soc_range[0, b]
    soc_hi = soc_range[1, b]
    # the accumulators as locals: no store per sample, no false sharing between lanes
    backlog_max = acc[A_BACKLOG_MAX, b]
    deferred_time = acc[A_DEFERRED_TIME, b]
    deferred = acc[A_DEFERRED, b]
    caught_up = acc[A_CAUGHT_UP, b]
    rebound = acc[A_REBOUND, b]
    it_rebound = acc[A_IT_REBOUND, b]
    active_time = acc[A_ACTIVE_TIME, b]
    activations = acc[A_ACTIVATIONS, b]
    was = acc[A_PREV_ACTIVE, b] > 0.5
    open_start = acc[A_OPEN_START, b]
    a = s0
    while a < s1:
        c = a // bucket_size
        start = c * bucket_size
        end = min(start + bucket_size, n)      # the bucket's end in the chunk
        e = min(end, s1)
        i0 = a - s0
        i1 = e - s0
        # this part's samples (views: indices from 0)
        soc = rec[O_SOC, b, i0:i1]
        q = rec[O_BACKLOG, b, i0:i1]
        h = hold[a:e]
        # the series' rows (SERIES_ROWS order: soc, p_ups, p_dc, backlog, defer): the open
        # bucket's min, max and sum
        if a == start:
            lo0 = hi0 = soc[0]
            lo1 = hi1 = rec[O_P_UPS, b, i0]
            lo2 = hi2 = rec[O_P_DC, b, i0]
            lo3 = hi3 = q[0]
            lo4 = hi4 = rec[O_DEFER, b, i0]
            sum0 = sum1 = sum2 = sum3 = sum4 = 0.0
        else:                                  # the bucket began in an earlier span
            lo0, lo1, lo2, lo3, lo4 = (carry[C_LO], carry[C_LO + 1], carry[C_LO + 2],
                                       carry[C_LO + 3], carry[C_LO + 4])
            hi0, hi1, hi2, hi3, hi4 = (carry[C_HI], carry[C_HI + 1], carry[C_HI + 2],
                                       carry[C_HI + 3], carry[C_HI + 4])
            sum0, sum1, sum2, sum3, sum4 = (carry[C_SUM], carry[C_SUM + 1], carry[C_SUM + 2],
                                            carry[C_SUM + 3], carry[C_SUM + 4])
        # the part's min and max from +-inf: merged into a running min (max) as the samples
        # one by one would be (Python's min keeps the first of equal values and passes a
        # NaN sample over)
        (m_soc, x_soc, m_ups, x_ups, m_dc, x_dc, m_q, x_q, m_def, x_def, x_it, sum0, sum1,
         sum2, sum3, sum4) = _series_part(soc, rec[O_P_UPS, b, i0:i1], rec[O_P_DC, b, i0:i1],
                                          q, rec[O_DEFER, b, i0:i1], rec[O_P_IT, b, i0:i1],
                                          sum0, sum1, sum2, sum3, sum4)
        lo0 = min(lo0, m_soc)
        hi0 = max(hi0, x_soc)
        soc_lo = min(soc_lo, m_soc)
        soc_hi = max(soc_hi, x_soc)
        lo1 = min(lo1, m_ups)
        hi1 = max(hi1, x_ups)
        lo2 = min(lo2, m_dc)
        hi2 = max(hi2, x_dc)
        rebound = max(rebound, x_dc - p0)      # rounding is monotone: max(p_dc - p0)
        lo3 = min(lo3, m_q)
        hi3 = max(hi3, x_q)
        backlog_max = max(backlog_max, x_q)
        lo4 = min(lo4, m_def)
        hi4 = max(hi4, x_def)
        it_rebound = max(it_rebound, x_it - it0)
        # compute service, activity, battery throughput
        dqs = rec[O_DEFER_MWH, b, i0:i1]
        ups = rec[O_UPS_MEAN, b, i0:i1]
        act = rec[O_ACTIVE, b, i0:i1]
        cmd = rec[O_CMD, b, i0:i1]
        defer = rec[O_DEFER, b, i0:i1]
        q_bits = q.view(np.int64)
        soc_copy = soc_out[b, a:e]
        if ups_bins:
            _ups_bins(ups, ups_lo, span, nb_ups, ku)
        for j in range(e - a):
            hj = h[j]
            qj = q[j]
            if qj > deferred_mwh:
                deferred_time += hj
            backlog_row[_backlog_bin(qj, log_edge, nb_b, keys, q_bits[j])] += hj
            dq = dqs[j]
            deferred += max(dq, 0.0)        # branch-free: the sign flips at random
            caught_up += max(-dq, 0.0)
            u = ups[j]
            ups_row[ku[j]] += hj
            active = act[j] > 0.5
            if active and not was:
                activations += 1.0
                open_start = t
            elif was and not active:
                dur_row[count] = t - open_start
                count += 1
            if active:
                active_time += hj
            was = active
            t += hj
            s = soc[j]
            soc_copy[j] = s
            asked = cmd[j] - defer[j] if product else u
            dis, chg, at_floor, short = throughput_sample(u, asked, s, hj, floor, dis, chg,
                                                          at_floor, short)
        if e == end:
            m = end - start
            _bucket(series, b, 0, c, lo0, hi0, sum0 / m)
            _bucket(series, b, 1, c, lo1, hi1, sum1 / m)
            _bucket(series, b, 2, c, lo2, hi2, sum2 / m)
            _bucket(series, b, 3, c, lo3, hi3, sum3 / m)
            _bucket(series, b, 4, c, lo4, hi4, sum4 / m)
        else:                                  # the bucket goes on in the next span
            carry[C_LO], carry[C_LO + 1], carry[C_LO + 2] = lo0, lo1, lo2
            carry[C_LO + 3], carry[C_LO + 4] = lo3, lo4
            carry[C_HI], carry[C_HI + 1], carry[C_HI + 2] = hi0, hi1, hi2
            carry[C_HI + 3], carry[C_HI + 4] = hi3, hi4
            carry[C_SUM], carry[C_SUM + 1], carry[C_SUM + 2] = sum0, sum1, sum2
            carry[C_SUM + 3], carry[C_SUM + 4] = sum3, sum4
        a = e
    acc[A_BACKLOG_MAX, b] = backlog_max
    acc[A_DEFERRED_TIME, b] = deferred_time
    acc[A_DEFERRED, b] = deferred
    acc[A_CAUGHT_UP, b] = caught_up
    acc[A_REBOUND, b] = rebound
    acc[A_IT_REBOUND, b] = it_rebound
    acc[A_ACTIVE_TIME, b] = active_time
    acc[A_ACTIVATIONS, b] = activations
    acc[A_PREV_ACTIVE, b] = 1.0 if was else 0.0
    acc[A_OPEN_START, b] = open_start
    soc_range[0, b] = soc_lo
    soc_range[1, b] = soc_hi
    carry[C_T] = t
    carry[C_DIS] = dis
    carry[C_CHG] = chg
    carry[C_AT_FLOOR] = at_floor
    carry[C_SHORT] = short
    carry[C_COUNT] = count


@njit(cache=True, nogil=True, error_model="numpy", fastmath=False)
def _ups_bins(u, lo, span, bins, out):
    """The bins of UPS powers ``u`` [MW] on [lo, lo + span] (``bins`` of them, clipped into
    it) into ``out``: ``((u − lo) · bins) · (1 / span)``, the operations fast-math compiled
    ``(u − lo) / span · bins`` to, in this order: ``fastmath=False`` set, as numba compiles a
    callee with its caller's fast-math otherwise (the fold's, which would reassociate)."""
    scale = float(bins)
    inv = 1.0 / span
    for j in range(u.size):
        out[j] = min(max(int(((u[j] - lo) * scale) * inv), 0), bins - 1)


@njit(cache=True, inline="always")
def _series_part(soc, p_ups, p_dc, q, defer, p_it, sum0, sum1, sum2, sum3, sum4):
    """Min and max (from +-inf, Python's min / max sample by sample) of the rows of one
    bucket's part of a span, the max of ``p_it``, and the series' running sums continued."""
    m_soc = m_ups = m_dc = m_q = m_def = np.inf
    x_soc = x_ups = x_dc = x_q = x_def = x_it = -np.inf
    for j in range(soc.size):
        v = soc[j]
        m_soc = min(m_soc, v)
        x_soc = max(x_soc, v)
        sum0 += v
        v = p_ups[j]
        m_ups = min(m_ups, v)
        x_ups = max(x_ups, v)
        sum1 += v
        v = p_dc[j]
        m_dc = min(m_dc, v)
        x_dc = max(x_dc, v)
        sum2 += v
        v = q[j]
        m_q = min(m_q, v)
        x_q = max(x_q, v)
        sum3 += v
        v = defer[j]
        m_def = min(m_def, v)
        x_def = max(x_def, v)
        sum4 += v
        x_it = max(x_it, p_it[j])
    return (m_soc, x_soc, m_ups, x_ups, m_dc, x_dc, m_q, x_q, m_def, x_def, x_it, sum0, sum1,
            sum2, sum3, sum4)


def _backlog_bin_tables():
    """Tables of :func:`_backlog_bin`, per key ``bits(q) >> KEY_SHIFT`` from 1e-9 MWh to
    ``BIN_KEY_TOP``: the base bin (the count of edges 10^(lo + m / BINS) below the key's
    range widened by ``BIN_GUARD``, relative: the bin ``1 + floor(BINS × (log10 q − lo))``
    of its points below an edge in it) and the guard band [lo, hi) of the one edge in the
    widened range (none: an empty band at +inf)."""
    lo_dec, hi_dec = BACKLOG_DECADES
    m = np.arange(int(round((hi_dec - lo_dec) * BACKLOG_BINS_PER_DECADE)) + 1)
    edges = 10.0 ** (lo_dec + m / BACKLOG_BINS_PER_DECADE)
    k0 = np.array([edges[0]]).view(np.int64)[0] >> KEY_SHIFT
    k1 = np.array([BIN_KEY_TOP]).view(np.int64)[0] >> KEY_SHIFT
    bounds = (np.arange(k0, k1 + 1, dtype=np.int64) << KEY_SHIFT).view(np.float64)
    first = np.searchsorted(edges, bounds[:-1] * (1.0 - BIN_GUARD))
    after = np.searchsorted(edges, bounds[1:] * (1.0 + BIN_GUARD))
    assert np.all(after - first <= 1), "a key spans two bin edges"
    edge = np.where(after > first, edges[np.minimum(first, m.size - 1)], np.inf)
    return k0, first, edge * (1.0 - BIN_GUARD), edge * (1.0 + BIN_GUARD)


#: backlog bins by table (:func:`_backlog_bin`): key = the double's exponent and first
#: 6 mantissa bits (a key spans ≤ 1.6 %, a bin 2.3 %: one edge at most)
KEY_SHIFT = 46
BIN_GUARD = 1e-12          #: relative band around an edge where the formula decides
BIN_KEY_TOP = 2048.0       #: backlogs from here [MWh] by the formula (the top bin)
BIN_KEY0, BIN_BASE, BIN_GUARD_LO, BIN_GUARD_HI = _backlog_bin_tables()


@njit(cache=True, inline="always")
def _backlog_bin_formula(q, nb_b):
    """The backlog bin of q >= 1e-9 [MWh]: ``1 + floor(BINS × (log10 q − lo))``, clipped to
    the top bin ``nb_b − 1``."""
    kb = 1 + int(math.floor((math.log10(q) - BACKLOG_DECADES[0]) * BACKLOG_BINS_PER_DECADE))
    return min(kb, nb_b - 1)


@njit(cache=True, inline="always")
def _backlog_bin(q, log_edge, nb_b, keys, bits):
    """The bin of :func:`_backlog_bin_formula` (0 below ``log_edge``) from the tables (their
    first ``keys`` keys; ``bits``: q's bits as int64): the key's base bin, + 1 above its
    edge's guard band; the formula itself in the band (a relative 10⁻¹² around an edge, far
    wider than log10's error) and beyond the table."""
    if q < log_edge:
        return 0
    key = (bits >> KEY_SHIFT) - BIN_KEY0
    if key >= 0 and key < keys:
        hi = BIN_GUARD_HI[key]
        if q < BIN_GUARD_LO[key] or q >= hi:
            return BIN_BASE[key] + (1 if q >= hi else 0)
    return _backlog_bin_formula(q, nb_b)


@njit(cache=True, inline="always")
def _bucket(series, b, r, c, lo, hi, mean):
    series[b, r, 0, c] = lo
    series[b, r, 1, c] = hi
    series[b, r, 2, c] = mean


@njit(cache=True, nogil=True, error_model="numpy")
def fold_frequency(f_hz, hold, nominal_hz, bin_hz, abs_df_time, bucket_size, f_min, f_max):
    """Time [s] per |f − f0| bin of width ``bin_hz`` (the last bin open) added to
    ``abs_df_time``; min and max of the frequency over buckets of ``bucket_size`` samples
    into ``f_min``/``f_max``. Exact division (no fast-math): the bin of a sample on an edge is
    the one ``floor(|f − f0| / bin_hz)`` gives."""
    nb = abs_df_time.size
    chunk_time = np.zeros(nb)
    for k in range(f_hz.size):
        kb = min(int(abs(f_hz[k] - nominal_hz) / bin_hz), nb - 1)
        chunk_time[kb] += hold[k]
    for i in range(nb):
        abs_df_time[i] += chunk_time[i]
    for c in range(f_min.size):
        a = c * bucket_size
        e = min(a + bucket_size, f_hz.size)
        lo = f_hz[a]
        hi = lo
        for k in range(a + 1, e):
            lo = min(lo, f_hz[k])
            hi = max(hi, f_hz[k])
        f_min[c] = lo
        f_max[c] = hi
