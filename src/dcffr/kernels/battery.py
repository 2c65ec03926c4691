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


@njit(cache=True, nogil=True, fastmath=FASTMATH)
def half_variation(x):
    """sum |x[i+1] − x[i]| / 2: equivalent full cycles of a SOC series (nominal capacity; any
    summation order: it sizes the ageing scan's output, with a margin)."""
    total = 0.0
    for i in range(x.size - 1):
        total += abs(x[i + 1] - x[i])
    return 0.5 * total


#: slots of the ageing scan's carried state (one float array per variant)
(ST_SEG_DT, ST_SEG_EFC, ST_SEG_LO, ST_SEG_HI, ST_CRATE_INT, ST_CHG_INT, ST_CHG_TIME,
 ST_DIRECTION, ST_SEG_STEPS, ST_BLK_DT, ST_BLK_SOC, ST_BLK_TEMP) = range(12)
N_STATE = 12
#: rows of the closed-segment output: duration [s], EFC, DOD, mean |C| [1/h], charge C [1/h]
SEG_DT, SEG_EFC, SEG_DOD, SEG_CRATE, SEG_CCHG = range(5)
#: rows of the closed-block output: segment index, duration [s], mean SOC, mean temperature
BLK_SEG, BLK_DT, BLK_SOC, BLK_TEMP = range(4)


@njit(cache=True)
def new_scan_state(soc0):
    """Ageing-scan state before the first interval, at SOC ``soc0``."""
    state = np.zeros(N_STATE)
    state[ST_SEG_LO] = soc0
    state[ST_SEG_HI] = soc0
    return state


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
def segment_scan(soc, interval_s, temperature_c, state, max_segment_s, max_segment_efc,
                 block_s, seg_out, blk_out):
    """Advance the ageing scan over the intervals ``soc[j] → soc[j+1]`` of held duration
    ``interval_s[j]`` (``soc[0]`` is the previous chunk's last sample); ``state`` carries the
    open segment and block between chunks.

    BLAST-Lite's breakpoint rule: a segment ends at the first SOC reversal after more than
    ``max_segment_efc`` equivalent full cycles (nominal capacity: sum |dSOC| / 2), or once it
    holds ``max_segment_s``. Per segment: held time, EFC, depth of discharge (max − min SOC),
    mean |C-rate| over the segment and mean charge C-rate over the charging time [1/h] (rest
    below ``REST_C_RATE_PER_H`` counts as 0, as BLAST-Lite). Blocks of at most ``block_s``
    inside a segment hold the time-weighted (trapezoidal) means of SOC and temperature [°C];
    ``temperature_c`` has one value (constant) or one per sample of ``soc``.

    Returns the number of closed segments and blocks written to ``seg_out``/``blk_out``
    (a block's segment index counts from this chunk's first, still open, segment).
    """
    const_t = temperature_c.size == 1
    # the carried state as locals for the loop (an array slot per sample would be a store and
    # a reload on every dependency chain), written back at the end
    seg_dt, seg_efc = state[ST_SEG_DT], state[ST_SEG_EFC]
    seg_lo, seg_hi = state[ST_SEG_LO], state[ST_SEG_HI]
    crate_int, chg_int, chg_time = state[ST_CRATE_INT], state[ST_CHG_INT], state[ST_CHG_TIME]
    direction, seg_steps = state[ST_DIRECTION], state[ST_SEG_STEPS]
    blk_dt, blk_soc, blk_temp = state[ST_BLK_DT], state[ST_BLK_SOC], state[ST_BLK_TEMP]
    k = 0
    b = 0
    for j in range(soc.size - 1):
        d = soc[j + 1] - soc[j]
        dt = interval_s[j]
        if d != 0.0:
            s = 1.0 if d > 0.0 else -1.0
            if (direction != 0.0 and s != direction and seg_efc > max_segment_efc
                    and seg_steps > 0.0):
                b, blk_dt, blk_soc, blk_temp = _emit_block(blk_out, b, k, blk_dt, blk_soc,
                                                           blk_temp)
                _emit_segment(seg_out, k, seg_dt, seg_efc, seg_lo, seg_hi, crate_int, chg_int,
                              chg_time)
                seg_dt = seg_efc = crate_int = chg_int = chg_time = seg_steps = 0.0
                k += 1
                seg_lo = soc[j]
                seg_hi = soc[j]
            direction = s
        seg_steps += 1.0
        seg_efc += 0.5 * abs(d)
        seg_lo = min(seg_lo, soc[j + 1])
        seg_hi = max(seg_hi, soc[j + 1])
        seg_dt += dt
        if dt > 0.0:
            c = d / (dt / 3600.0)
            if abs(c) >= REST_C_RATE_PER_H:
                crate_int += abs(c) * dt
                if c > 0.0:
                    chg_int += c * dt
                    chg_time += dt
            t0 = temperature_c[0] if const_t else temperature_c[j]
            t1 = temperature_c[0] if const_t else temperature_c[j + 1]
            blk_soc += 0.5 * (soc[j] + soc[j + 1]) * dt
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
            seg_lo = soc[j + 1]
            seg_hi = soc[j + 1]
    state[ST_SEG_DT], state[ST_SEG_EFC] = seg_dt, seg_efc
    state[ST_SEG_LO], state[ST_SEG_HI] = seg_lo, seg_hi
    state[ST_CRATE_INT], state[ST_CHG_INT], state[ST_CHG_TIME] = crate_int, chg_int, chg_time
    state[ST_DIRECTION], state[ST_SEG_STEPS] = direction, seg_steps
    state[ST_BLK_DT], state[ST_BLK_SOC], state[ST_BLK_TEMP] = blk_dt, blk_soc, blk_temp
    return k, b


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


#: slots of the streamed rainflow count's state (:func:`rainflow_stream`)
RF_SAMPLES, RF_LAST, RF_DIRECTION, RF_HEAD, RF_TOP = range(5)
N_RF_STATE = 5


@njit(cache=True, nogil=True)
def rainflow_stream(x, state, stack, edges, counts):
    """Rainflow-count the next chunk ``x`` of a series as one pass over the whole series
    would (:func:`reversal_indices`, then :func:`rainflow_turning_cycles`), each closed cycle
    added to ``counts`` at its range's bin of ``edges`` (``np.histogram``'s rule: the last bin
    includes its right edge, ranges outside are not counted); count 1 for a full cycle.
    ``state`` (N_RF_STATE) and the turning-point stack (values; ``stack[head:top]``, room for
    ``top − head + x.size + 1`` values) carry over; :func:`rainflow_finish` adds the last
    sample and the residue's half cycles."""
    head = int(state[RF_HEAD])
    top = int(state[RF_TOP])
    for i in range(head, top):                   # compact: the stack starts at 0 again
        stack[i - head] = stack[i]
    top -= head
    head = 0
    samples = state[RF_SAMPLES]
    last = state[RF_LAST]
    direction = state[RF_DIRECTION]
    for i in range(x.size):
        v = x[i]
        if samples == 0.0:                       # the first sample is a turning point
            head, top = _rainflow_push(v, stack, head, top, edges, counts)
        else:
            d = v - last
            if d != 0.0:
                s = 1.0 if d > 0.0 else -1.0
                if direction != 0.0 and s != direction:
                    head, top = _rainflow_push(last, stack, head, top, edges, counts)
                direction = s
        last = v
        samples += 1.0
    state[RF_SAMPLES] = samples
    state[RF_LAST] = last
    state[RF_DIRECTION] = direction
    state[RF_HEAD] = head
    state[RF_TOP] = top


@njit(cache=True, nogil=True)
def rainflow_finish(state, stack, edges, counts):
    """Close a :func:`rainflow_stream` count: the series' last sample is a turning point, the
    points left on the stack are half cycles (0.5 each). ``state`` is left unchanged: the
    stream may go on (``counts`` is then a copy's)."""
    head = int(state[RF_HEAD])
    top = int(state[RF_TOP])
    if state[RF_SAMPLES] > 1.0:
        head, top = _rainflow_push(state[RF_LAST], stack, head, top, edges, counts)
    while top - head > 1:
        _histogram_add(abs(stack[head] - stack[head + 1]), 0.5, edges, counts)
        head += 1


@njit(cache=True, inline="always")
def _rainflow_push(v, stack, head, top, edges, counts):
    """The three-point rule of :func:`rainflow_turning_cycles` for one more turning point."""
    stack[top] = v
    top += 1
    while top - head >= 3:
        a, b, c = stack[top - 3], stack[top - 2], stack[top - 1]
        if abs(c - b) < abs(b - a):
            break
        if top - head == 3:                      # Y holds the starting point: a half cycle
            _histogram_add(abs(stack[head] - stack[head + 1]), 0.5, edges, counts)
            head += 1
        else:                                    # a full cycle: drop its peak and valley
            _histogram_add(abs(a - b), 1.0, edges, counts)
            top -= 3
            stack[top] = c
            top += 1
    return head, top


@njit(cache=True, inline="always")
def _histogram_add(value, weight, edges, counts):
    n = edges.size
    if value < edges[0] or value > edges[n - 1]:
        return
    k = np.searchsorted(edges, value, side="right") - 1
    counts[min(k, n - 2)] += weight
