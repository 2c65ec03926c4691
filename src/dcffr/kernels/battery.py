"""Battery ageing hot loops: one pass over a SOC trajectory, and the fade projection.

Called by :mod:`dcffr.replay.battery`; the ageing equations and their sources are there.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .common import FASTMATH

#: |dSOC/dt| below this [1/h] counts as rest, not cycling (BLAST-Lite's storage threshold)
REST_C_RATE_PER_H = 1e-2


@njit(cache=True)
def throughput_scan(ups_power_mw, requested_mw, soc, interval_s, soc_floor):
    """One pass per variant (rows; a single row is shared by all): terminal energy
    discharged and charged [MWh], time with SOC ≤ ``soc_floor[v]`` [s] and the discharge
    requested but not delivered there [MWh]. Sample ``i`` holds for ``interval_s[i]``."""
    variants = soc_floor.size
    out = np.zeros((4, variants))
    for v in range(variants):
        p = ups_power_mw[min(v, ups_power_mw.shape[0] - 1)]
        r = requested_mw[min(v, requested_mw.shape[0] - 1)]
        s = soc[min(v, soc.shape[0] - 1)]
        floor = soc_floor[v]
        dis = 0.0
        chg = 0.0
        at_floor = 0.0
        short = 0.0
        for i in range(interval_s.size):
            dt = interval_s[i]
            if p[i] > 0.0:
                dis += p[i] * dt
            else:
                chg -= p[i] * dt
            if s[i] <= floor:
                at_floor += dt
                if r[i] > p[i]:
                    short += (r[i] - p[i]) * dt
        out[0, v] = dis / 3600.0
        out[1, v] = chg / 3600.0
        out[2, v] = at_floor
        out[3, v] = short / 3600.0
    return out


@njit(cache=True)
def reversal_indices(x):
    """Indices of the reversals of ``x`` with its first and last sample: a sample where the
    direction of the last non-zero step changes; a plateau counts at its last sample (as
    ``rainflow.reversals``). Two passes (count, fill): no sample-sized temporaries."""
    n = x.size
    count = 1 if n == 1 else 2
    for fill in range(2):
        if fill:
            out = np.empty(count, np.int64)
            out[0] = 0
            out[count - 1] = n - 1
        k = 1
        direction = 0.0
        for i in range(1, n):
            d = x[i] - x[i - 1]
            if d == 0.0:
                continue
            s = 1.0 if d > 0.0 else -1.0
            if direction != 0.0 and s != direction:
                if fill:
                    out[k] = i - 1
                k += 1
            direction = s
        count = k + 1 if n > 1 else 1
    return out


@njit(cache=True)
def half_variation(x):
    """sum |x[i+1] − x[i]| / 2: equivalent full cycles of a SOC series (nominal capacity)."""
    total = 0.0
    for i in range(x.size - 1):
        total += abs(x[i + 1] - x[i])
    return 0.5 * total


@njit(cache=True, fastmath=FASTMATH)
def segment_scan(time_s, soc, temperature_c, max_segment_s, max_segment_efc, block_s,
                 max_segments, max_blocks):
    """Split one SOC trajectory into ageing segments (BLAST-Lite's breakpoint rule) and blocks.

    A segment ends at the first SOC reversal after more than ``max_segment_efc`` equivalent
    full cycles (nominal capacity: sum |dSOC| / 2), or once it spans ``max_segment_s``.
    Segments share their boundary sample. Within a segment, blocks of at most ``block_s``
    hold the time-weighted (trapezoidal) means of SOC and temperature, on which the nonlinear
    rate laws are evaluated; everything else is accumulated at full resolution.
    ``temperature_c`` has one value (constant) or one per sample.

    Returns per segment: start and end sample, duration [s], EFC, depth of discharge (max −
    min SOC), mean |C-rate| over the segment [1/h] and mean charge C-rate over the charging
    time [1/h] (both with rest below ``REST_C_RATE_PER_H`` counted as 0, as BLAST-Lite);
    per block: segment index, duration [s], mean SOC, mean temperature [°C].
    """
    n = soc.size
    const_t = temperature_c.size == 1
    seg_start = np.zeros(max_segments, np.int64)
    seg_end = np.zeros(max_segments, np.int64)
    seg_dt = np.zeros(max_segments)
    seg_efc = np.zeros(max_segments)
    seg_dod = np.zeros(max_segments)
    seg_crate = np.zeros(max_segments)
    seg_cchg = np.zeros(max_segments)
    blk_seg = np.zeros(max_blocks, np.int64)
    blk_dt = np.zeros(max_blocks)
    blk_soc = np.zeros(max_blocks)
    blk_temp = np.zeros(max_blocks)

    k = 0                      # current segment
    b = 0                      # current block
    start = 0
    efc = 0.0
    lo = soc[0]
    hi = soc[0]
    crate_int = 0.0            # integral of |C| dt [s/h]
    chg_int = 0.0              # integral of C dt over charging intervals [s/h]
    chg_time = 0.0
    direction = 0.0            # sign of the last non-zero SOC step
    for j in range(n - 1):
        d = soc[j + 1] - soc[j]
        dt = time_s[j + 1] - time_s[j]
        # a reversal at sample j closes the segment if it has cycled enough
        if d != 0.0:
            s = 1.0 if d > 0.0 else -1.0
            if direction != 0.0 and s != direction and efc > max_segment_efc and j > start:
                seg_start[k] = start
                seg_end[k] = j
                seg_dt[k] = time_s[j] - time_s[start]
                seg_efc[k] = efc
                seg_dod[k] = hi - lo
                seg_crate[k] = crate_int / seg_dt[k] if seg_dt[k] > 0.0 else 0.0
                seg_cchg[k] = chg_int / chg_time if chg_time > 0.0 else 0.0
                k += 1
                if blk_dt[b] > 0.0:
                    b += 1
                start = j
                efc = 0.0
                lo = soc[j]
                hi = soc[j]
                crate_int = 0.0
                chg_int = 0.0
                chg_time = 0.0
            direction = s
        # accumulate interval j into segment k and block b
        efc += 0.5 * abs(d)
        lo = min(lo, soc[j + 1])
        hi = max(hi, soc[j + 1])
        if dt > 0.0:
            c = d / (dt / 3600.0)
            if abs(c) >= REST_C_RATE_PER_H:
                crate_int += abs(c) * dt
                if c > 0.0:
                    chg_int += c * dt
                    chg_time += dt
        t0 = temperature_c[0] if const_t else temperature_c[j]
        t1 = temperature_c[0] if const_t else temperature_c[j + 1]
        blk_seg[b] = k
        blk_soc[b] += 0.5 * (soc[j] + soc[j + 1]) * dt
        blk_temp[b] += 0.5 * (t0 + t1) * dt
        blk_dt[b] += dt
        if blk_dt[b] >= block_s:
            b += 1
        if time_s[j + 1] - time_s[start] >= max_segment_s or j + 1 == n - 1:
            seg_start[k] = start
            seg_end[k] = j + 1
            seg_dt[k] = time_s[j + 1] - time_s[start]
            seg_efc[k] = efc
            seg_dod[k] = hi - lo
            seg_crate[k] = crate_int / seg_dt[k] if seg_dt[k] > 0.0 else 0.0
            seg_cchg[k] = chg_int / chg_time if chg_time > 0.0 else 0.0
            k += 1
            if b < max_blocks and blk_dt[b] > 0.0:
                b += 1
            start = j + 1
            efc = 0.0
            lo = soc[j + 1]
            hi = soc[j + 1]
            crate_int = 0.0
            chg_int = 0.0
            chg_time = 0.0
    for i in range(b):
        blk_soc[i] /= blk_dt[i]
        blk_temp[i] /= blk_dt[i]
    return (seg_start[:k], seg_end[:k], seg_dt[:k], seg_efc[:k], seg_dod[:k], seg_crate[:k],
            seg_cchg[:k], blk_seg[:b], blk_dt[:b], blk_soc[:b], blk_temp[:b])


@njit(cache=True)
def _power_law_step(loss, dx, k, p):
    """Advance ``loss = k x^p`` by ``dx`` at rate ``k`` (equivalent-x / virtual-time rule)."""
    if k <= 0.0 or dx <= 0.0:
        return loss
    x_eq = (loss / k) ** (1.0 / p)
    return k * (x_eq + dx) ** p


@njit(cache=True)
def advance_fade(loss_cal, loss_cyc, elapsed_s, segment, dt_s, cal_x, cyc_x, k_cal, k_cyc,
                 p_cal, p_cyc, q_end_of_life, q_refresh, steps):
    """Apply at most ``steps`` segments cyclically from ``segment`` until the capacity
    1 − loss_cal − loss_cyc reaches ``q_end_of_life`` or falls below ``q_refresh`` (the caller
    then recomputes the rates). ``cal_x``/``cyc_x`` are each segment's increments of the
    calendar and cycle variables (days and EFC in the model's scaling).

    Returns (loss_cal, loss_cyc, elapsed_s, next segment, steps left, end-of-life time [s] or
    -1).
    """
    n = dt_s.size
    while steps > 0:
        steps -= 1
        q_before = 1.0 - loss_cal - loss_cyc
        new_cal = _power_law_step(loss_cal, cal_x[segment], k_cal[segment], p_cal)
        new_cyc = _power_law_step(loss_cyc, cyc_x[segment], k_cyc[segment], p_cyc)
        q_after = 1.0 - new_cal - new_cyc
        if q_after <= q_end_of_life:
            frac = (q_before - q_end_of_life) / (q_before - q_after)
            return new_cal, new_cyc, elapsed_s + dt_s[segment], segment, steps, \
                elapsed_s + frac * dt_s[segment]
        loss_cal = new_cal
        loss_cyc = new_cyc
        elapsed_s += dt_s[segment]
        segment = segment + 1 if segment + 1 < n else 0
        if q_after < q_refresh:
            break
    return loss_cal, loss_cyc, elapsed_s, segment, steps, -1.0
