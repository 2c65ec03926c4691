"""Streaming statistics of a replay (:mod:`dcffr.replay.run`): one compiled pass per chunk.

:func:`fold_chunk` folds one chunk of the prescribed kernel's record (N_REC, lanes, n) into
every per-lane accumulator at once — compute service and activity, UPS energy throughput and
the SOC range, the downsampled time series — in a single read of the record, for a range of
lanes (the GIL is released: the caller's threads take blocks of lanes side by side; a
``prange`` team started per chunk had cost 10–25 ms per chunk on the loaded host). :func:`fold_frequency` does the same for
the lane-independent frequency figures. Definitions of the figures: ``docs/replay.md``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .battery import throughput_sample
from .common import FASTMATH
from .datacenter import O_ACTIVE, O_BACKLOG, O_CMD, O_DEFER, O_P_DC, O_P_IT, O_P_UPS, O_SOC
from .prescribed import O_DEFER_MWH, O_UPS_MEAN, run_one_lane

#: accumulator slots of :func:`fold_chunk` (``acc`` rows)
(A_BACKLOG_MAX, A_DEFERRED_TIME, A_DEFERRED, A_CAUGHT_UP, A_REBOUND, A_IT_REBOUND,
 A_ACTIVE_TIME, A_ACTIVATIONS, A_PREV_ACTIVE, A_OPEN_START) = range(10)
N_ACC = 10
BACKLOG_DECADES = (-9.0, 3.0)   #: log bins of the backlog histogram [log10 MWh]
BACKLOG_BINS_PER_DECADE = 100
#: record rows of the downsampled series, in the order of ``series``' second axis
SERIES_ROWS = (O_SOC, O_P_UPS, O_P_DC, O_BACKLOG, O_DEFER)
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
    bins/decade): time per backlog bin ([0, 1e-9), log bins, >= 1e3 MWh); durations (lanes, n):
    the activations that ended in this chunk [s of analysed time], n_durations (lanes) their
    count; ``clock_s`` is the analysed time at the chunk start. energy (N_ENERGY, lanes): the
    sums of :func:`~dcffr.kernels.battery.throughput_scan` (requested UPS power: the services'
    request less IT's share, ``O_CMD − O_DEFER``, on ``product`` lanes, else the delivered
    mean); soc_range (2, lanes): SOC min and max. series (lanes, 5, 3, buckets): min, max
    and mean of the record rows SERIES_ROWS over buckets of ``bucket_size`` samples (the
    last may be shorter).
    """
    for b in range(lane_lo, lane_hi):
        _fold_lane(b, rec, hold, clock_s, p0[b], it0[b], ups_lo[b], ups_hi[b], deferred_mwh,
                   product[b], soc_floor[b], bucket_size, acc, ups_hist,
                   backlog_hist, durations, n_durations, energy, soc_range, series)


@njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
def step_fold_lane(p, lanes, b, df_hz, trace, hold, max_step_s, x, clock, ring, held, coef, rec,
                   clock_s, p0, it0, ups_lo, ups_hi, deferred_mwh, product, soc_floor,
                   bucket_size, acc, ups_hist, backlog_hist, durations, n_durations, energy,
                   soc_range, series):
    """Step lane ``b`` through the chunk (:func:`~dcffr.kernels.prescribed.run_one_lane`,
    its arguments first: a lane without a product controller, ideal meter) and fold its
    record at once (:func:`fold_chunk`'s arguments after ``rec``): the lane's record (N_REC ×
    chunk × 8 B, ≈ 2 MB) is read back while still in the core's cache, and the lanes of a
    chunk are independent tasks (the GIL is released)."""
    run_one_lane(p, lanes, b, df_hz, trace, hold, max_step_s, x, clock, ring, held, coef, rec)
    _fold_lane(b, rec, hold, clock_s, p0[b], it0[b], ups_lo[b], ups_hi[b], deferred_mwh,
               product[b], soc_floor[b], bucket_size, acc, ups_hist, backlog_hist, durations,
               n_durations, energy, soc_range, series)


@njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
def _fold_lane(b, rec, hold, clock_s, p0, it0, ups_lo, ups_hi, deferred_mwh, product, floor,
               bucket_size, acc, ups_hist, backlog_hist, durations, n_durations, energy,
               soc_range, series):
    n = hold.shape[0]
    nb_ups = ups_hist.shape[1]
    nb_b = backlog_hist.shape[1]
    lo_dec = BACKLOG_DECADES[0]
    span = ups_hi - ups_lo
    log_edge = 10.0 ** lo_dec
    dis, chg, at_floor, short = 0.0, 0.0, 0.0, 0.0
    soc_lo = soc_range[0, b]
    soc_hi = soc_range[1, b]
    count = 0
    t = clock_s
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
    for c in range(series.shape[3]):
        a = c * bucket_size
        e = min(a + bucket_size, n)
        # the series' rows as locals (SERIES_ROWS order): soc, p_ups, p_dc, backlog, defer
        lo0 = hi0 = rec[O_SOC, b, a]
        lo1 = hi1 = rec[O_P_UPS, b, a]
        lo2 = hi2 = rec[O_P_DC, b, a]
        lo3 = hi3 = rec[O_BACKLOG, b, a]
        lo4 = hi4 = rec[O_DEFER, b, a]
        sum0 = sum1 = sum2 = sum3 = sum4 = 0.0
        for k in range(a, e):
            h = hold[k]
            # compute service and activity
            q = rec[O_BACKLOG, b, k]
            backlog_max = max(backlog_max, q)
            if q > deferred_mwh:
                deferred_time += h
            if q < log_edge:
                kb = 0
            else:
                kb = 1 + int(math.floor((math.log10(q) - lo_dec) * BACKLOG_BINS_PER_DECADE))
                kb = min(kb, nb_b - 1)
            backlog_hist[b, kb] += h
            dq = rec[O_DEFER_MWH, b, k]
            deferred += max(dq, 0.0)        # branch-free: the sign flips at random
            caught_up += max(-dq, 0.0)
            p_dc = rec[O_P_DC, b, k]
            rebound = max(rebound, p_dc - p0)
            it_rebound = max(it_rebound, rec[O_P_IT, b, k] - it0)
            u = rec[O_UPS_MEAN, b, k]
            ku = int((u - ups_lo) / span * nb_ups) if span > 0.0 else 0
            ups_hist[b, min(max(ku, 0), nb_ups - 1)] += h
            active = rec[O_ACTIVE, b, k] > 0.5
            if active and not was:
                activations += 1.0
                open_start = t
            elif was and not active:
                durations[b, count] = t - open_start
                count += 1
            if active:
                active_time += h
            was = active
            t += h
            # battery throughput and SOC range
            s = rec[O_SOC, b, k]
            asked = rec[O_CMD, b, k] - rec[O_DEFER, b, k] if product else u
            dis, chg, at_floor, short = throughput_sample(u, asked, s, h, floor, dis, chg,
                                                          at_floor, short)
            soc_lo = min(soc_lo, s)
            soc_hi = max(soc_hi, s)
            # downsampled series
            lo0 = min(lo0, s)
            hi0 = max(hi0, s)
            sum0 += s
            v = rec[O_P_UPS, b, k]
            lo1 = min(lo1, v)
            hi1 = max(hi1, v)
            sum1 += v
            lo2 = min(lo2, p_dc)
            hi2 = max(hi2, p_dc)
            sum2 += p_dc
            lo3 = min(lo3, q)
            hi3 = max(hi3, q)
            sum3 += q
            v = rec[O_DEFER, b, k]
            lo4 = min(lo4, v)
            hi4 = max(hi4, v)
            sum4 += v
        m = e - a
        _bucket(series, b, 0, c, lo0, hi0, sum0 / m)
        _bucket(series, b, 1, c, lo1, hi1, sum1 / m)
        _bucket(series, b, 2, c, lo2, hi2, sum2 / m)
        _bucket(series, b, 3, c, lo3, hi3, sum3 / m)
        _bucket(series, b, 4, c, lo4, hi4, sum4 / m)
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
    n_durations[b] = count
    soc_range[0, b] = soc_lo
    soc_range[1, b] = soc_hi
    energy[0, b] += dis / 3600.0
    energy[1, b] += chg / 3600.0
    energy[2, b] += at_floor
    energy[3, b] += short / 3600.0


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
