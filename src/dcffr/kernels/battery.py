"""Battery ageing hot loops: one pass over a SOC trajectory, and the fade projection.

Called by :mod:`dcffr.replay.battery`; the ageing equations and their sources are there.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .common import FASTMATH

#: |dSOC/dt| below this [1/h] counts as rest, not cycling (BLAST-Lite's storage threshold)
REST_C_RATE_PER_H = 1e-2


@njit(cache=True, inline="always")
def throughput_sample(p, requested, soc, dt, soc_floor, discharged, charged, at_floor, short):
    """The running sums after one sample of delivered UPS power ``p`` and ``requested`` [MW]
    at SOC ``soc`` held ``dt`` [s]: discharged and charged terminal energy [MW s], time with
    SOC <= ``soc_floor`` [s] and the discharge requested but not delivered there [MW s]."""
    # branch-free (the sign of p flips at random): adding 0 leaves a sum unchanged
    discharged += max(p, 0.0) * dt
    charged += max(-p, 0.0) * dt
    if soc <= soc_floor:
        at_floor += dt
        # discharge only: charging while a discharge of 0 is asked is no shortfall
        missing = max(requested, 0.0) - max(p, 0.0)
        if missing > 0.0:
            short += missing * dt
    return discharged, charged, at_floor, short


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
        dis, chg, at_floor, short = 0.0, 0.0, 0.0, 0.0
        for i in range(interval_s.size):
            dis, chg, at_floor, short = throughput_sample(p[i], r[i], s[i], interval_s[i],
                                                          soc_floor[v], dis, chg, at_floor,
                                                          short)
        out[0, v] = dis / 3600.0
        out[1, v] = chg / 3600.0
        out[2, v] = at_floor
        out[3, v] = short / 3600.0
    return out


@njit(cache=True, nogil=True)
def reversal_indices(x):
    """Indices of the reversals of ``x`` with its first and last sample: a sample where the
    direction of the last non-zero step changes; a plateau counts at its last sample (as
    ``rainflow.reversals``)."""
    n = x.size
    out = np.empty(max(n, 2), np.int64)
    out[0] = 0
    k = 1
    direction = 0.0
    for i in range(1, n):
        d = x[i] - x[i - 1]
        if d == 0.0:
            continue
        s = 1.0 if d > 0.0 else -1.0
        if direction != 0.0 and s != direction:
            out[k] = i - 1
            k += 1
        direction = s
    if n > 1:
        out[k] = n - 1
        k += 1
    return out[:k].copy()


#: slots of the cycling scan's carried state (one float array per variant): the open ageing
#: segment and block, the last sample fed (SOC, held duration [s], temperature [°C]), the
#: number of samples fed and the rainflow stack's bounds
(ST_SEG_DT, ST_SEG_EFC, ST_SEG_LO, ST_SEG_HI, ST_CRATE_INT, ST_CHG_INT, ST_CHG_TIME,
 ST_DIRECTION, ST_SEG_STEPS, ST_BLK_DT, ST_BLK_SOC, ST_BLK_TEMP, ST_LAST_SOC, ST_LAST_DT,
 ST_LAST_TEMP, ST_SAMPLES, ST_RF_HEAD, ST_RF_TOP) = range(18)
N_STATE = 18
#: rows of the closed-segment output: duration [s], EFC, DOD, mean |C| [1/h], charge C [1/h]
SEG_DT, SEG_EFC, SEG_DOD, SEG_CRATE, SEG_CCHG = range(5)
#: rows of the closed-block output: segment index, duration [s], mean SOC, mean temperature
BLK_SEG, BLK_DT, BLK_SOC, BLK_TEMP = range(4)
#: most segments, blocks and rainflow stack entries one sample can add (:func:`cycling_scan`)
SEG_PER_SAMPLE, BLK_PER_SAMPLE, STACK_PER_SAMPLE = 2, 3, 1


@njit(cache=True)
def close_segment(state, seg_out, k):
    """Write the open segment's stressors into column ``k`` and start a new one."""
    _emit_segment(seg_out, k, state[ST_SEG_DT], state[ST_SEG_EFC], state[ST_SEG_LO],
                  state[ST_SEG_HI], state[ST_CRATE_INT], state[ST_CHG_INT], state[ST_CHG_TIME])
    for slot in (ST_SEG_DT, ST_SEG_EFC, ST_CRATE_INT, ST_CHG_INT, ST_CHG_TIME, ST_SEG_STEPS):
        state[slot] = 0.0


@njit(cache=True)
def close_block(state, blk_out, b, segment):
    """Write the open block's means into column ``b`` (if it holds time); return b + 1 or b."""
    b, state[ST_BLK_DT], state[ST_BLK_SOC], state[ST_BLK_TEMP] = _emit_block(
        blk_out, b, segment, state[ST_BLK_DT], state[ST_BLK_SOC], state[ST_BLK_TEMP])
    return b


@njit(cache=True, nogil=True, fastmath=FASTMATH)
def cycling_scan(soc, start, interval_s, temperature_c, state, stack, edges, counts,
                 max_segment_s, max_segment_efc, block_s, seg_out, k, blk_out, b):
    """Feed samples ``start..`` of the next chunk of a SOC series to its rainflow count and its
    ageing scan in one pass; ``state`` (N_STATE) carries both and the last sample fed, so that
    the chunks need not overlap. Sample ``i`` holds ``interval_s[i]`` [s] (the interval to the
    next sample, the last one's to the next chunk); ``temperature_c`` [°C] has one value
    (constant) or one per sample.

    Rainflow (ASTM E1049-85 §5.4.4): as one pass over the whole series would count
    (:func:`reversal_indices`, then :func:`rainflow_turning_cycles`), each closed cycle added
    to ``counts`` at its range's bin of ``edges`` (``np.histogram``'s rule: the last bin
    includes its right edge, ranges outside are not counted), count 1 for a full cycle; the
    turning points not yet closed are ``stack[head:top]`` (slots ST_RF_HEAD/TOP);
    :func:`rainflow_finish` adds the last sample and the residue's half cycles.

    Ageing, BLAST-Lite's breakpoint rule: a segment ends at the first SOC reversal after more
    than ``max_segment_efc`` equivalent full cycles (nominal capacity: sum |dSOC| / 2), or once
    it holds ``max_segment_s``. Per segment: held time, EFC, depth of discharge (max − min
    SOC), mean |C-rate| over the segment and mean charge C-rate over the charging time [1/h]
    (rest below ``REST_C_RATE_PER_H`` counts as 0, as BLAST-Lite). Blocks of at most
    ``block_s`` inside a segment hold the time-weighted (trapezoidal) means of SOC and
    temperature. Closed segments are written to ``seg_out[:, k:]``, closed blocks to
    ``blk_out[:, b:]`` (a block's segment index counts from the chunk's first, open, segment).

    Returns (next sample, k, b): the next sample is ``soc.size`` unless ``seg_out``,
    ``blk_out`` or ``stack`` ran short of room (``SEG_PER_SAMPLE``, ... per sample): the
    caller then grows them and calls again from there (same bits as one call).
    """
    n = soc.size
    const_t = temperature_c.size == 1
    head = int(state[ST_RF_HEAD])
    top = int(state[ST_RF_TOP])
    for p in range(head, top):                   # compact: the stack starts at 0 again
        stack[p - head] = stack[p]
    top -= head
    head = 0
    i = start
    if state[ST_SAMPLES] == 0.0 and i < n:       # the first sample: a turning point
        stack[top] = soc[i]                      # (on an empty stack: no cycle yet)
        top += 1
        state[ST_SEG_LO] = state[ST_SEG_HI] = state[ST_LAST_SOC] = soc[i]
        state[ST_LAST_DT] = interval_s[i]
        state[ST_LAST_TEMP] = temperature_c[0] if const_t else temperature_c[i]
        state[ST_SAMPLES] = 1.0
        i += 1
    # the carried state as locals for the loop (an array slot per sample would be a store and
    # a reload on every dependency chain), written back at the end
    seg_dt, seg_efc = state[ST_SEG_DT], state[ST_SEG_EFC]
    seg_lo, seg_hi = state[ST_SEG_LO], state[ST_SEG_HI]
    crate_int, chg_int, chg_time = state[ST_CRATE_INT], state[ST_CHG_INT], state[ST_CHG_TIME]
    direction, seg_steps = state[ST_DIRECTION], state[ST_SEG_STEPS]
    blk_dt, blk_soc, blk_temp = state[ST_BLK_DT], state[ST_BLK_SOC], state[ST_BLK_TEMP]
    # the interval from the last sample x0 (held dt, temperature t0) to the next
    x0, dt = state[ST_LAST_SOC], state[ST_LAST_DT]
    t_const = temperature_c[0]
    t0 = t_const if const_t else state[ST_LAST_TEMP]
    t1 = t0
    first = i
    while i < n:
        # samples that fit the outputs' room without a check per sample
        m = min(n - i, (seg_out.shape[1] - k) // SEG_PER_SAMPLE,
                (blk_out.shape[1] - b) // BLK_PER_SAMPLE, (stack.size - top) // STACK_PER_SAMPLE)
        if m <= 0:
            break
        for j in range(i, i + m):
            x1 = soc[j]
            t1 = t_const if const_t else temperature_c[j]
            d = x1 - x0
            if d != 0.0:
                s = 1.0 if d > 0.0 else -1.0
                if direction != 0.0 and s != direction:         # x0 is a reversal
                    # the three-point rule of rainflow_turning_cycles for x0 (written out: an
                    # inlined function's array arguments cost reference counts per reversal)
                    stack[top] = x0
                    top += 1
                    while top - head >= 3:
                        p_first, p_middle, p_last = stack[top - 3], stack[top - 2], stack[top - 1]
                        if abs(p_last - p_middle) < abs(p_middle - p_first):
                            break
                        if top - head == 3:          # Y holds the starting point: a half cycle
                            _histogram_add(abs(stack[head] - stack[head + 1]), 0.5, edges,
                                           counts)
                            head += 1
                        else:                        # a full cycle: drop its peak and valley
                            _histogram_add(abs(p_first - p_middle), 1.0, edges, counts)
                            top -= 3
                            stack[top] = p_last
                            top += 1
                    if seg_efc > max_segment_efc and seg_steps > 0.0:
                        b, blk_dt, blk_soc, blk_temp = _emit_block(blk_out, b, k, blk_dt,
                                                                   blk_soc, blk_temp)
                        _emit_segment(seg_out, k, seg_dt, seg_efc, seg_lo, seg_hi, crate_int,
                                      chg_int, chg_time)
                        seg_dt = seg_efc = crate_int = chg_int = chg_time = seg_steps = 0.0
                        k += 1
                        seg_lo = x0
                        seg_hi = x0
                direction = s
                # x0 is within [seg_lo, seg_hi]: a step of 0 changes neither these nor the EFC
                seg_efc += 0.5 * abs(d)
                seg_lo = min(seg_lo, x1)
                seg_hi = max(seg_hi, x1)
                if dt > 0.0:                                    # a step of 0 is rest
                    c = d / (dt / 3600.0)
                    if abs(c) >= REST_C_RATE_PER_H:
                        crate_int += abs(c) * dt
                        if c > 0.0:
                            chg_int += c * dt
                            chg_time += dt
            seg_steps += 1.0
            seg_dt += dt
            if dt > 0.0:
                blk_soc += 0.5 * (x0 + x1) * dt
                blk_temp += 0.5 * (t0 + t1) * dt
                blk_dt += dt
                if blk_dt >= block_s:
                    b, blk_dt, blk_soc, blk_temp = _emit_block(blk_out, b, k, blk_dt, blk_soc,
                                                               blk_temp)
            if seg_dt >= max_segment_s:
                b, blk_dt, blk_soc, blk_temp = _emit_block(blk_out, b, k, blk_dt, blk_soc,
                                                           blk_temp)
                _emit_segment(seg_out, k, seg_dt, seg_efc, seg_lo, seg_hi, crate_int, chg_int,
                              chg_time)
                seg_dt = seg_efc = crate_int = chg_int = chg_time = seg_steps = 0.0
                k += 1
                seg_lo = x1
                seg_hi = x1
            x0 = x1
            t0 = t1
            dt = interval_s[j]
        i += m
    state[ST_SEG_DT], state[ST_SEG_EFC] = seg_dt, seg_efc
    state[ST_SEG_LO], state[ST_SEG_HI] = seg_lo, seg_hi
    state[ST_CRATE_INT], state[ST_CHG_INT], state[ST_CHG_TIME] = crate_int, chg_int, chg_time
    state[ST_DIRECTION], state[ST_SEG_STEPS] = direction, seg_steps
    state[ST_BLK_DT], state[ST_BLK_SOC], state[ST_BLK_TEMP] = blk_dt, blk_soc, blk_temp
    if i > first:
        state[ST_LAST_SOC], state[ST_LAST_DT], state[ST_LAST_TEMP] = x0, dt, t1
    state[ST_SAMPLES] += i - first
    state[ST_RF_HEAD] = head
    state[ST_RF_TOP] = top
    return i, k, b


@njit(cache=True, inline="always")
def _emit_block(blk_out, b, segment, dt, soc_int, temp_int):
    """:func:`close_block` on the scan's locals: (b + 1 or b, and the block's reset sums)."""
    if dt <= 0.0:
        return b, dt, soc_int, temp_int
    blk_out[BLK_SEG, b] = segment
    blk_out[BLK_DT, b] = dt
    blk_out[BLK_SOC, b] = soc_int / dt
    blk_out[BLK_TEMP, b] = temp_int / dt
    return b + 1, 0.0, 0.0, 0.0


@njit(cache=True, inline="always")
def _emit_segment(seg_out, k, dt, efc, lo, hi, crate_int, chg_int, chg_time):
    """:func:`close_segment` on the scan's locals (the caller resets them)."""
    seg_out[SEG_DT, k] = dt
    seg_out[SEG_EFC, k] = efc
    seg_out[SEG_DOD, k] = hi - lo
    seg_out[SEG_CRATE, k] = crate_int / dt if dt > 0.0 else 0.0
    seg_out[SEG_CCHG, k] = chg_int / chg_time if chg_time > 0.0 else 0.0


@njit(cache=True)
def _power_law_step(loss, dx, k, p):
    """Advance ``loss = k x^p`` by ``dx`` at rate ``k`` (equivalent-x / virtual-time rule)."""
    if k <= 0.0 or dx <= 0.0:
        return loss
    x_eq = (loss / k) ** (1.0 / p)
    return k * (x_eq + dx) ** p


@njit(cache=True)
def _period_increment(x, k, p):
    """Increment of u = loss^(1/p) over one pass of the segments: each step
    loss <- k (x_eq + dx)^p, x_eq = (loss/k)^(1/p), is u <- u + k^(1/p) dx, so the steps of
    fixed rates commute and n passes add n times this sum."""
    total = 0.0
    for i in range(x.size):
        if k[i] > 0.0 and x[i] > 0.0:
            total += k[i] ** (1.0 / p) * x[i]
    return total


@njit(cache=True)
def _capacity_after(u_cal, u_cyc, n, a_cal, a_cyc, p_cal, p_cyc):
    """Relative capacity after ``n`` passes from u_cal, u_cyc (see :func:`_period_increment`)."""
    return 1.0 - (u_cal + n * a_cal) ** p_cal - (u_cyc + n * a_cyc) ** p_cyc


@njit(cache=True)
def advance_fade(loss_cal, loss_cyc, elapsed_s, segment, dt_s, cal_x, cyc_x, k_cal, k_cyc,
                 p_cal, p_cyc, q_end_of_life, q_refresh, steps, stop_s):
    """Apply at most ``steps`` segments cyclically from ``segment`` until the capacity
    1 − loss_cal − loss_cyc reaches ``q_end_of_life``, falls below ``q_refresh`` (the caller
    then recomputes the rates) or ``elapsed_s`` reaches ``stop_s`` (the last segment applied
    in proportion to its time). ``cal_x``/``cyc_x`` are each segment's increments of the
    calendar and cycle variables (days and EFC in the model's scaling).

    Whole passes over the segments that stay above both capacities are taken at once, in the
    closed form of :func:`_period_increment` (equal to stepping them up to rounding), so the
    cost does not grow with the number of repetitions of a short period.

    Returns (loss_cal, loss_cyc, elapsed_s, next segment, steps left, end-of-life time [s] or
    -1).
    """
    n = dt_s.size
    period_s = 0.0
    for i in range(n):
        period_s += dt_s[i]
    a_cal = _period_increment(cal_x, k_cal, p_cal)
    a_cyc = _period_increment(cyc_x, k_cyc, p_cyc)
    # whole passes by bisection on the count (the capacity falls monotonically with it)
    passes = steps // n
    if period_s > 0.0 and (stop_s - elapsed_s) / period_s < passes:
        passes = int(max(0.0, (stop_s - elapsed_s) / period_s))
    if passes > 1:
        u_cal = loss_cal ** (1.0 / p_cal)
        u_cyc = loss_cyc ** (1.0 / p_cyc)
        q_floor = max(q_refresh, q_end_of_life)
        lo, hi = 0, passes
        if _capacity_after(u_cal, u_cyc, hi, a_cal, a_cyc, p_cal, p_cyc) <= q_floor:
            while hi - lo > 1:
                mid = (lo + hi) // 2
                if _capacity_after(u_cal, u_cyc, mid, a_cal, a_cyc, p_cal, p_cyc) > q_floor:
                    lo = mid
                else:
                    hi = mid
        else:
            lo = hi
        # the last pass before the threshold is stepped, so that the threshold is met at
        # the same segment as without the closed form
        lo = max(lo - 1, 0)
        if lo > 0:
            loss_cal = (u_cal + lo * a_cal) ** p_cal
            loss_cyc = (u_cyc + lo * a_cyc) ** p_cyc
            elapsed_s += lo * period_s
            steps -= lo * n
    while steps > 0:
        steps -= 1
        dt = dt_s[segment]
        share = 1.0
        if elapsed_s + dt > stop_s:
            share = (stop_s - elapsed_s) / dt if dt > 0.0 else 0.0
        q_before = 1.0 - loss_cal - loss_cyc
        new_cal = _power_law_step(loss_cal, share * cal_x[segment], k_cal[segment], p_cal)
        new_cyc = _power_law_step(loss_cyc, share * cyc_x[segment], k_cyc[segment], p_cyc)
        q_after = 1.0 - new_cal - new_cyc
        if q_after <= q_end_of_life:
            frac = (q_before - q_end_of_life) / (q_before - q_after)
            return new_cal, new_cyc, elapsed_s + share * dt, segment, steps, \
                elapsed_s + frac * share * dt
        loss_cal = new_cal
        loss_cyc = new_cyc
        elapsed_s = stop_s if share < 1.0 else elapsed_s + dt
        segment = segment + 1 if segment + 1 < n else 0
        if share < 1.0 or q_after < q_refresh:
            break
    return loss_cal, loss_cyc, elapsed_s, segment, steps, -1.0


@njit(cache=True)
def rainflow_turning_cycles(x, out):
    """Rainflow cycles of a series of turning points ``x`` (ASTM E1049-85 §5.4.4, the
    three-point rule), a compiled port of ``rainflow.extract_cycles`` 3.2 (same order, same
    cycles; tested against the package, which stays the reference). Written by hand because
    the package's pure-Python loop takes ≈ 4 s per site-year of turning points. Writes rows (range, mean, count 1 or 0.5, start
    index, end index) into ``out`` (at least ``x.size`` rows); returns the number of rows."""
    n = x.size
    stack = np.empty(n, dtype=np.int64)          # the package's deque: stack[head:top]
    head = 0
    top = 0
    m = 0
    for i in range(n):
        stack[top] = i
        top += 1
        while top - head >= 3:
            a, b, c = stack[top - 3], stack[top - 2], stack[top - 1]
            if abs(x[c] - x[b]) < abs(x[b] - x[a]):
                break
            if top - head == 3:                  # Y holds the starting point: a half cycle
                m = _cycle_row(x, stack[head], stack[head + 1], 0.5, out, m)
                head += 1
            else:                                # a full cycle: drop its peak and valley
                m = _cycle_row(x, a, b, 1.0, out, m)
                top -= 3
                stack[top] = c
                top += 1
    while top - head > 1:                        # the residue: half cycles
        m = _cycle_row(x, stack[head], stack[head + 1], 0.5, out, m)
        head += 1
    return m


@njit(cache=True, inline="always")
def _cycle_row(x, i, j, count, out, m):
    out[m, 0] = abs(x[i] - x[j])
    out[m, 1] = 0.5 * (x[i] + x[j])
    out[m, 2] = count
    out[m, 3] = i
    out[m, 4] = j
    return m + 1


@njit(cache=True, nogil=True)
def rainflow_finish(state, stack, edges, counts):
    """Close the rainflow count of a :func:`cycling_scan` into ``counts``: the series' last
    sample is a turning point, the points then left are half cycles (0.5 each). Counted by
    :func:`rainflow_turning_cycles` on the stack's residue and the last sample: the residue
    is stable under the three-point rule (each of its triples was tested when its top point
    was placed, and nothing below the top changes), so a fresh count of it closes nothing
    before the last sample, which then closes what pushing it would. ``state`` and ``stack``
    are left unchanged: the stream may go on."""
    head = int(state[ST_RF_HEAD])
    top = int(state[ST_RF_TOP])
    m = top - head + (1 if state[ST_SAMPLES] > 1.0 else 0)
    points = np.empty(m)
    points[:top - head] = stack[head:top]
    if m > top - head:
        points[m - 1] = state[ST_LAST_SOC]
    cycles = np.empty((max(m, 1), 5))
    for r in range(rainflow_turning_cycles(points, cycles)):
        _histogram_add(cycles[r, 0], cycles[r, 2], edges, counts)


@njit(cache=True, inline="always")
def _histogram_add(value, weight, edges, counts):
    """``counts[k] += weight`` at the bin ``edges[k] <= value < edges[k + 1]`` (the last bin
    includes its right edge; outside the edges nothing): np.histogram's rule, the bin found by
    counting the inner edges <= value (branch-free; a binary search mispredicts)."""
    n = edges.size
    if value < edges[0] or value > edges[n - 1]:
        return
    k = 0
    for e in range(1, n - 1):
        k += value >= edges[e]
    counts[k] += weight
