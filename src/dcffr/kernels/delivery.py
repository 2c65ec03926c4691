"""Service delivery of a replay (:mod:`dcffr.replay.delivery`), compiled: one pass per product
and one per lane per chunk, the GIL released.

:func:`requirement_chunk` is a product's required fraction on one chunk (the static curve, a
step product's latch, the timing envelope over the previous chunk's tail);
:func:`score_lanes` scores a range of lanes against it (monitoring instants, tolerance, worst
ratio, failure runs carried across chunks, availability, the sums of the availability
revenue). Definitions: ``docs/replay.md`` "Service delivery".

Each figure is computed with the operations, in the order, of the numpy code it replaces
(``docs/kernels.md`` "Delivery scoring compiled"), so the results are bit-identical: a sum over
the selected samples of a chunk is :func:`pairwise_sum` of them in sample order (numpy's
summation, ``numpy/_core/src/umath/loops_utils.h.src``), ``np.interp``, ``np.round`` and
``np.cumsum`` are restated as numpy computes them, and no fast-math flag is set (it would
reorder sums and turn divisions into multiplications).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_JIT = dict(cache=True, nogil=True, error_model="numpy")
#: the per-sample helpers: inlined by numba (LLVM left the calls)
_INLINE = dict(_JIT, inline="always")

#: numpy's pairwise summation: blocks of at most this many elements are summed in 8 lanes
PAIRWISE_BLOCK = 128
#: deviations are rounded to this many decimals before the curve (dcffr.products.response)
ROUND_SCALE_HZ = 1e9
#: times are compared with this slack [s] (dcffr.products.response._EPS_S, the monitoring
#: instants' search)
EPS_S = 1e-9

#: requirement_chunk's ``step`` parameters: is a step product (1/0), hold time until the
#: ramp-down [s], ramp-down rate [1/s] (NaN: none), re-arm time after an onset [s], sign
(STEP_IS, STEP_HOLD_S, STEP_RATE, STEP_REARM_S, STEP_SIGN) = range(5)
N_STEP = 5
#: requirement_chunk's carried ``latch`` state: frequency beyond the trigger (curve: the
#: requirement non-zero) at the last sample (1/0), open onset [s], armed from [s], onsets
(LATCH_BEYOND, LATCH_ONSET, LATCH_ARMED, LATCH_ONSETS) = range(4)
N_LATCH = 4

#: score_lanes' per-lane parameters (``par`` columns); interval 0: every sample is an instant
(PAR_POWER, PAR_INTERVAL, PAR_TOLERANCE, PAR_FLOOR_MW, PAR_MW_LOW, PAR_MW_HIGH, PAR_E_LOW,
 PAR_E_HIGH, PAR_SOC_FLOOR, PAR_SOC_TAPER, PAR_SOC_MAX, PAR_UPS_MAX, PAR_EXPORT, PAR_UPS_CH_MAX,
 PAR_RESUME_MW, PAR_BACKLOG_TAPER, PAR_CURTAILABLE, PAR_ENERGY, PAR_ETA_DIS, PAR_ETA_CH,
 PAR_FAST_LO, PAR_FAST_HI, PAR_OK_LO, PAR_OK_HI) = range(24)
N_PAR = 24
#: (PAR_FAST_*, PAR_OK_*): for an SOC in [FAST_LO, FAST_HI] (and a backlog >= 0) the site is
#: available iff the SOC is in [OK_LO, OK_HI] (dcffr.replay.delivery.availability_bands)
#: score_lanes' carried per-lane state (``state`` columns): next monitoring instant [s] (NaN:
#: the chunk's first sample), required, within-tolerance time [s], required, delivered energy
#: [MWh · 3600], worst ratio, its time [s] (NaN: none), available time [s], failures, the open
#: failure run (1/0, start [s], duration [s], worst ratio)
(ST_NEXT, ST_REQUIRED_S, ST_OK_S, ST_REQUIRED_MWH, ST_DELIVERED_MWH, ST_WORST, ST_WORST_T,
 ST_AVAILABLE_S, ST_FAILURES, ST_OPEN, ST_OPEN_START, ST_OPEN_DURATION, ST_OPEN_WORST) = range(13)
N_STATE = 13
#: a failure run in ``runs``: start [s], duration [s], worst ratio
(RUN_START, RUN_DURATION, RUN_WORST) = range(3)


@njit(**_JIT)
def _block_sum(a, lo, n):
    """numpy's sum of at most PAIRWISE_BLOCK elements ``a[lo:lo + n]``: in order below 8,
    else 8 partial sums combined pairwise, then the rest in order."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = lo + 8
    stop = lo + n - n % 8
    while i < stop:
        r0 += a[i]
        r1 += a[i + 1]
        r2 += a[i + 2]
        r3 += a[i + 3]
        r4 += a[i + 4]
        r5 += a[i + 5]
        r6 += a[i + 6]
        r7 += a[i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < lo + n:
        res += a[i]
        i += 1
    return res


@njit(**_JIT)
def pairwise_sum(a, lo, n):
    """Sum of ``a[lo:lo + n]`` as numpy sums a contiguous float64 array (``a.sum()`` is
    ``0.0 + pairwise_sum``): :func:`_block_sum` up to PAIRWISE_BLOCK elements, above it the
    sum of the two halves (the first rounded down to a multiple of 8). The recursion is
    unrolled on a stack (a cached numba function must not call itself)."""
    if n <= PAIRWISE_BLOCK:
        return _block_sum(a, lo, n)
    los = np.empty(64, dtype=np.int64)
    sizes = np.empty(64, dtype=np.int64)
    stage = np.zeros(64, dtype=np.int64)     # 0 new, 1 left half pending, 2 right pending
    left = np.empty(64)
    top = 0
    v = 0.0
    los[0], sizes[0] = lo, n
    while True:
        first, size = los[top], sizes[top]
        half = size // 2
        half -= half % 8
        if size <= PAIRWISE_BLOCK:
            v = _block_sum(a, first, size)
        elif stage[top] < 2:
            stage[top] += 1
            top += 1
            los[top] = first if stage[top - 1] == 1 else first + half
            sizes[top] = half if stage[top - 1] == 1 else size - half
            stage[top] = 0
            continue
        else:
            v = left[top] + v
        top -= 1
        if top < 0:
            return v
        if stage[top] == 1:
            left[top] = v


@njit(**_INLINE)
def _interp3(x, x0, x1, x2, y1, slope0, slope1):
    """``np.interp(x, [x0, x1, x2], [0, y1, 1])`` as numpy computes it (``slope0``,
    ``slope1``: its slopes, ``(y1 - 0) / (x1 - x0)`` and ``(1 - y1) / (x2 - x1)``)."""
    if x != x:
        return x
    if x > x2:
        return 1.0
    if x < x0:
        return 0.0
    if x >= x1:
        if x >= x2:
            return 1.0
        xa, xb, ya, yb, slope = x1, x2, y1, 1.0, slope1
    else:
        xa, xb, ya, yb, slope = x0, x1, 0.0, y1, slope0
    if xa == x:
        return ya
    res = slope * (x - xa) + ya
    if res != res:
        res = slope * (x - xb) + yb
        if res != res and ya == yb:
            res = ya
    return res


@njit(**_JIT)
def curve_constants(curve):
    """The curve's (:func:`~dcffr.products.curve_array`) slopes as np.interp computes them
    (NaN or inf for a step) and the deviations, in 1 nHz units after the rounding, over which
    it is surely at its inactive value (inside the deadband; a step: on the near side of the
    trigger), with 2 nHz to spare: (slope0, slope1, band_lo, band_hi)."""
    slope0 = (curve[4] - 0.0) / (curve[3] - curve[2])
    slope1 = (1.0 - curve[4]) / (curve[5] - curve[3])
    scale = ROUND_SCALE_HZ
    if curve[0] == 1.0:
        if curve[1] > 0:
            return slope0, slope1, math.ceil(curve[6] * scale) + 2.0, np.inf
        return slope0, slope1, -np.inf, math.floor(curve[6] * scale) - 2.0
    guard = math.floor(curve[2] * scale) - 2.0
    return slope0, slope1, -guard, guard


@njit(**_INLINE)
def curve_fraction(delta_f_hz, is_step, side, deadband, knee, knee_fraction, full, trigger,
                   slope0, slope1, band_lo, band_hi):
    """:func:`dcffr.products.fraction_from_curve` of one deviation [Hz], rounded to 1 nHz
    first as there (the curve: :func:`~dcffr.products.curve_array`'s 7 numbers as scalars, an
    array argument would cost a reference count per call; its slopes; its
    :func:`curve_constants`, where the value is known without the rounding's division)."""
    y = np.rint(delta_f_hz * ROUND_SCALE_HZ)
    if band_lo <= y <= band_hi:
        if is_step == 1.0 or side > 0:
            return 0.0
        if side < 0:
            return -0.0
        return 0.0 if y < 0 else -0.0
    df = y / ROUND_SCALE_HZ
    if is_step == 1.0:
        if side > 0:
            return 1.0 if df <= trigger else 0.0
        return -1.0 if df >= trigger else 0.0
    if side > 0:
        return _interp3(-df, deadband, knee, full, knee_fraction, slope0, slope1)
    if side < 0:
        return -_interp3(df, deadband, knee, full, knee_fraction, slope0, slope1)
    sgn = 1.0 if df > 0 else (-1.0 if df < 0 else (0.0 if df == 0 else df))
    return -sgn * _interp3(abs(df), deadband, knee, full, knee_fraction, slope0, slope1)


@njit(**_INLINE)
def _last_at_or_before(tt, k, q):
    """The last index from ``k`` on (``tt`` ascending) with ``tt[index] <= q``, or ``k``: the
    sample held at time ``q`` [s], searched forward from the last one found."""
    while k + 1 < tt.size and tt[k + 1] <= q:
        k += 1
    return k


@njit(**_JIT)
def requirement_chunk(t, f, f_nominal_hz, curve, step, points_s, points_fraction, memory_s,
                      t_prev, r_prev, latch, out):
    """Required fraction of one product on a chunk (times ``t`` [s], frequency ``f`` [Hz])
    into ``out`` (n,): ``sign(r) min(|m|, |r|)`` where the envelope ``m`` agrees in sign with
    the requirement ``r`` (the curve; a step product: its latched level), else 0.

    The envelope is :func:`dcffr.products.response.timing_envelope` of ``r`` on the chunk
    prefixed with the previous chunk's tail (``t_prev``, ``r_prev``); ``latch`` (N_LATCH) is
    carried and updated. Returns the tail to carry (the samples within ``memory_s`` of the
    last one, and the one before)."""
    n, p = t.size, t_prev.size
    size = n + p
    tt = np.empty(size)
    rr = np.empty(size)
    tt[:p] = t_prev
    rr[:p] = r_prev
    tt[p:] = t
    c0, c1, c2, c3, c4, c5, c6 = (curve[0], curve[1], curve[2], curve[3], curve[4], curve[5],
                                  curve[6])
    slope0, slope1, band_lo, band_hi = curve_constants(curve)
    beyond_prev = latch[LATCH_BEYOND] != 0.0
    onsets = latch[LATCH_ONSETS]
    if step[STEP_IS] == 1.0:
        onset, armed = latch[LATCH_ONSET], latch[LATCH_ARMED]
        hold_s, rate, rearm_s, sign = (step[STEP_HOLD_S], step[STEP_RATE], step[STEP_REARM_S],
                                       step[STEP_SIGN])
        for i in range(n):
            beyond = curve_fraction(f[i] - f_nominal_hz, c0, c1, c2, c3, c4, c5, c6, slope0,
                                  slope1, band_lo, band_hi) != 0.0
            if beyond and not beyond_prev and t[i] >= armed:
                onset = t[i]
                armed = t[i] + rearm_s
                onsets += 1.0
            beyond_prev = beyond
            hold_end = onset + hold_s
            level = 1.0 if t[i] < hold_end else 0.0
            if rate == rate:
                down = 1.0 - rate * (t[i] - hold_end)
                level = level if level >= down else down
            level = min(max(level, 0.0), 1.0)
            rr[p + i] = sign * level * (1.0 if t[i] >= onset else 0.0)
        latch[LATCH_ONSET], latch[LATCH_ARMED] = onset, armed
    else:
        for i in range(n):
            r = curve_fraction(f[i] - f_nominal_hz, c0, c1, c2, c3, c4, c5, c6, slope0,
                                  slope1, band_lo, band_hi)
            rr[p + i] = r
            on = r != 0.0
            if on and not beyond_prev:
                onsets += 1.0
            beyond_prev = on
    latch[LATCH_BEYOND] = 1.0 if beyond_prev else 0.0
    latch[LATCH_ONSETS] = onsets
    # timing envelope: the integral of the zero-order hold r, as np.cumsum(r[:-1] * dt)
    integral = np.empty(size)
    integral[0] = 0.0
    if size > 1:
        acc = rr[0] * (tt[1] - tt[0])
        integral[1] = acc
        for i in range(2, size):
            acc = acc + rr[i - 1] * (tt[i] - tt[i - 1])
            integral[i] = acc
    # y(t) = sum over the segments of the step response: slope × (∫ r over [t - b, t - a]),
    # or jump × r(t - a); each term added in the order of timing_envelope. Only where r != 0:
    # elsewhere the result is 0 whatever y is
    y = np.zeros(n)
    for j in range(points_s.size - 1):
        a, b = points_s[j], points_s[j + 1]
        fa, fb = points_fraction[j], points_fraction[j + 1]
        if fb == fa:
            continue
        ka = 0
        kb = 0
        if b > a:
            slope = (fb - fa) / (b - a)
            for i in range(p, size):
                if rr[i] == 0.0:
                    continue
                ka = _last_at_or_before(tt, ka, (tt[i] - a) + EPS_S)
                kb = _last_at_or_before(tt, kb, (tt[i] - b) + EPS_S)
                ia = integral[ka] + rr[ka] * ((tt[i] - a) - tt[ka])
                ib = integral[kb] + rr[kb] * ((tt[i] - b) - tt[kb])
                y[i - p] += slope * (ia - ib)
        else:
            jump = fb - fa
            for i in range(p, size):
                if rr[i] == 0.0:
                    continue
                ka = _last_at_or_before(tt, ka, (tt[i] - a) + EPS_S)
                y[i - p] += jump * rr[ka]
    for i in range(n):
        r = rr[p + i]
        if y[i] * r > 0.0:
            out[i] = (1.0 if r > 0.0 else -1.0) * min(abs(y[i]), abs(r))
        else:
            out[i] = 0.0
    keep = size - 1
    while keep >= 0 and tt[keep] > tt[size - 1] - memory_s:
        keep -= 1
    keep = max(keep, 0)
    return tt[keep:].copy(), rr[keep:].copy()


@njit(**_INLINE)
def _clip01_ratio(x, scale):
    """``np.clip(x / scale, 0, 1)`` for ``scale`` > 0, dividing only inside the band: x >= scale
    gives x / scale >= 1 and x <= 0 gives x / scale <= 0 (a correctly rounded division is
    monotone and 0 and 1 are exact), so the clip is the same."""
    if x >= scale:
        return 1.0
    if x <= 0.0:
        return 0.0
    return min(max(x / scale, 0.0), 1.0)


@njit(**_INLINE)
def _at_least_quotient(z, eta, threshold, z_sure, z_never):
    """``z / eta >= threshold`` for eta > 0, dividing only where z is within 1e-12 of
    ``threshold * eta`` (``z_sure``, ``z_never``: that band's ends)."""
    if z >= z_sure:
        return True
    if z < z_never:
        return False
    return z / eta >= threshold


@njit(**_INLINE)
def _available(soc, load, backlog, floor, taper, soc_max, ups_max, export, ch_max, resume_mw,
               backlog_taper, curtailable, energy, eta_dis, eta_ch, mw_low, mw_high, e_low,
               e_high_sure, e_high_never, e_high):
    """Whether the site can deliver its full contracted MW at one sample (docs/replay.md
    "availability"; the lane's PAR_* as scalars: an array argument would cost a reference
    count per call)."""
    eps = 1e-9
    ok = True
    if mw_low > 0.0:
        hi = ups_max * _clip01_ratio(soc - floor, taper)
        if export == 0.0:
            hi = min(hi, max(load, 0.0))
        ok = (hi + curtailable >= mw_low - eps) and (
            (soc - floor) * energy * eta_dis >= e_low - eps)
    if ok and mw_high > 0.0:
        lo = -ch_max * _clip01_ratio(soc_max - soc, taper)
        resume = resume_mw * _clip01_ratio(backlog, backlog_taper)
        ok = (-lo + resume >= mw_high - eps) and _at_least_quotient(
            (soc_max - soc) * energy, eta_ch, e_high - eps, e_high_sure, e_high_never)
    return ok


@njit(**_JIT)
def _reduceat_sum(a, lo, hi):
    """``np.add.reduceat`` of one segment ``a[lo:hi]``: its first element plus the pairwise
    sum of the rest."""
    if hi - lo > 1:
        return a[lo] + pairwise_sum(a, lo + 1, hi - lo - 1)
    return a[lo]


@njit(**_JIT)
def _grown(a):
    """``a`` copied into an array twice as long."""
    out = np.empty(2 * a.size, dtype=a.dtype)
    out[:a.size] = a
    return out


@njit(**_JIT)
def _close_run(state, j, start, duration, worst, runs, n_runs, room):
    state[j, ST_FAILURES] += 1.0
    if n_runs[j] < room[j]:
        runs[j, n_runs[j], RUN_START] = start
        runs[j, n_runs[j], RUN_DURATION] = duration
        runs[j, n_runs[j], RUN_WORST] = worst
        n_runs[j] += 1


@njit(**_JIT)
def score_lanes(lane_lo, lane_hi, t, hold, frac, active, n_active, rows, par, svc_row, svc_mw,
                p_dc, soc, load, backlog, price, state, room, runs, n_runs, worst_at, per_mw):
    """Score lanes ``lane_lo..lane_hi-1`` of the tally on one chunk (t, hold [s], (n,),
    contiguous).

    frac (products, n): :func:`requirement_chunk` of each product, ``active[:n_active]`` the
    samples where one of them is non-zero (:func:`active_samples`); lane j reads record row
    ``rows[j]`` of p_dc, soc, load, backlog (record lanes, n) [MW, 1, MW, MWh], its services
    ``svc_row[j, :]`` (product rows of ``frac``, -1 past the last) of ``svc_mw[j, :]``
    contracted MW, its parameters ``par[j]`` (PAR_*); ``state`` (lanes, N_STATE) is carried.
    Out: the failure runs closed in this chunk are counted in ``state``, the first
    ``room[j]`` of them written to ``runs[j]`` (their number to ``n_runs[j]``); ``worst_at[j]``
    the sample of a new worst ratio (else -1); ``per_mw[j, k]``: ∫ price[k] dt over the
    available samples / 3600 [currency per MW] (price (keys, n))."""
    n = t.size
    w_scored = np.empty(n)
    w_ok = np.empty(n)
    e_required = np.empty(n)
    e_delivered = np.empty(n)
    w_inst = np.empty(n)
    sample = np.empty(n, dtype=np.int64)
    cand_inst = np.empty(n, dtype=np.int64)
    kept = np.empty(n)
    avail = np.empty(n, dtype=np.bool_)
    n_svc = svc_row.shape[1]
    whole_done = False
    whole_hold = 0.0
    whole_price = np.zeros(price.shape[0])
    for j in range(lane_lo, lane_hi):
        b = rows[j]
        p_dc_b, soc_b, load_b, backlog_b = p_dc[b], soc[b], load[b], backlog[b]
        row0, mw0 = svc_row[j, 0], svc_mw[j, 0]
        row1 = svc_row[j, 1] if n_svc > 1 else -1
        mw1 = svc_mw[j, 1] if n_svc > 1 else 0.0
        power, interval = par[j, PAR_POWER], par[j, PAR_INTERVAL]
        limit = 1.0 - par[j, PAR_TOLERANCE]
        floor_mw = par[j, PAR_FLOOR_MW]
        # the monitoring instants: every sample (weights: the holds), or the sample held at
        # each instant (weights: the interval, 0 on a gap)
        every = interval == 0.0
        if every:
            m = n
            weight = hold
        else:
            start = t[0] if state[j, ST_NEXT] != state[j, ST_NEXT] else state[j, ST_NEXT]
            end = t[n - 1] + hold[n - 1]
            count = max(int(math.floor((end - start) / interval - 1e-9)) + 1, 0)
            m = 0
            k = 0
            last = start
            for c in range(count):
                x = start + interval * c
                if not (x < end if hold[n - 1] > 0 else x <= t[n - 1]):
                    break
                q = x + EPS_S
                while k + 1 < n and t[k + 1] <= q:
                    k += 1
                last = x
                # an instant before the chunk's first sample lies in the gap the last chunk
                # ended on (a zero hold): weight 0, as an instant in a gap inside the chunk
                w = interval if hold[k] > 0.0 and t[0] <= q else 0.0
                # consecutive instants of weight 0 on one sample (a gap) act as one: the first
                # ends a failure run, the others change nothing (kept, they would need memory
                # in proportion to the gap: 50 instants a second of a 20 ms trace's gap)
                if w == 0.0 and m > 0 and sample[m - 1] == k and w_inst[m - 1] == 0.0:
                    continue
                if m == sample.size:    # a held gap (--gaps hold): more instants than samples
                    sample = _grown(sample)
                    w_inst = _grown(w_inst)
                sample[m] = k
                w_inst[m] = w
                m += 1
            state[j, ST_NEXT] = last + interval if m else start
            weight = w_inst
            if m > cand_inst.size:
                cand_inst = np.empty(m, dtype=np.int64)
                w_scored = np.empty(m)
                w_ok = np.empty(m)
                e_required = np.empty(m)
                e_delivered = np.empty(m)
        # candidates: the instants where a product requires something (every other instant is
        # not scored, so not bad: it only ends a failure run)
        if every:
            cand, n_cand = active, n_active
        else:
            n_cand = 0
            for c in range(m):
                k = sample[c]
                for s in range(n_svc):
                    row = svc_row[j, s]
                    if row < 0:
                        break
                    if frac[row, k] != 0.0:
                        cand_inst[n_cand] = c
                        n_cand += 1
                        break
            cand = cand_inst
        ns = 0
        no = 0
        best = np.inf
        best_k = -1
        # failure runs: consecutive bad instants; the run open at the last chunk's end goes on
        # if this chunk's first instant is bad, a run open at this chunk's end is carried
        carried = state[j, ST_OPEN] == 1.0
        n_runs[j] = 0
        in_run = False
        run_first = 0
        run_worst = np.inf
        prev = -2
        for q in range(n_cand + 1):
            c = cand[q] if q < n_cand else m
            bad = False
            ratio = np.inf
            if c < m:
                k = c if every else sample[c]
                w = weight[c]
                r = 0.0 + mw0 * frac[row0, k]     # the sum over the services, in their order
                if row1 >= 0:
                    r = r + mw1 * frac[row1, k]
                    for s in range(2, n_svc):
                        row = svc_row[j, s]
                        if row < 0:
                            break
                        r = r + svc_mw[j, s] * frac[row, k]
                ar = abs(r)
                if ar >= floor_mw and w > 0.0:
                    sd = (power - p_dc_b[k]) if r > 0.0 else -(power - p_dc_b[k])
                    ratio = sd / ar
                    w_scored[ns] = w
                    e_required[ns] = ar * w
                    e_delivered[ns] = sd * w
                    ns += 1
                    if ratio >= limit:
                        w_ok[no] = w
                        no += 1
                    else:
                        bad = True
                    if ratio < best:
                        best, best_k = ratio, k
            # a run ends at the first instant after it that is not bad (skipped or scored ok)
            end = -1
            if in_run and (c != prev + 1 or not bad):
                end = prev + 1
            if end >= 0:
                in_run = False
                k0 = run_first if every else sample[run_first]
                start_s, duration = t[k0], _reduceat_sum(weight, run_first, end)
                worst = run_worst
                if carried:
                    carried = False
                    state[j, ST_OPEN] = 0.0
                    if run_first == 0:      # the run of the last chunk goes on
                        start_s = state[j, ST_OPEN_START]
                        duration += state[j, ST_OPEN_DURATION]
                        worst = min(worst, state[j, ST_OPEN_WORST])
                    else:
                        _close_run(state, j, state[j, ST_OPEN_START],
                                   state[j, ST_OPEN_DURATION], state[j, ST_OPEN_WORST], runs,
                                   n_runs, room)
                if end == m:                # open at the chunk's end: carried
                    state[j, ST_OPEN] = 1.0
                    state[j, ST_OPEN_START] = start_s
                    state[j, ST_OPEN_DURATION] = duration
                    state[j, ST_OPEN_WORST] = worst
                else:
                    _close_run(state, j, start_s, duration, worst, runs, n_runs, room)
            if bad:
                if in_run:
                    run_worst = min(run_worst, ratio)
                else:
                    in_run, run_first, run_worst = True, c, ratio
            prev = c
        if carried and m > 0:
            # a chunk with instants and no bad one ends the carried run (a chunk without
            # instants leaves it open)
            state[j, ST_OPEN] = 0.0
            _close_run(state, j, state[j, ST_OPEN_START], state[j, ST_OPEN_DURATION],
                       state[j, ST_OPEN_WORST], runs, n_runs, room)
        state[j, ST_REQUIRED_S] += 0.0 + pairwise_sum(w_scored, 0, ns)
        state[j, ST_OK_S] += 0.0 + pairwise_sum(w_ok, 0, no)
        state[j, ST_REQUIRED_MWH] += (0.0 + pairwise_sum(e_required, 0, ns)) / 3600.0
        state[j, ST_DELIVERED_MWH] += (0.0 + pairwise_sum(e_delivered, 0, ns)) / 3600.0
        worst_at[j] = -1
        if best_k >= 0 and best < state[j, ST_WORST]:
            state[j, ST_WORST], state[j, ST_WORST_T] = best, t[best_k]
            worst_at[j] = best_k
        # availability and its revenue
        floor, taper, soc_max = par[j, PAR_SOC_FLOOR], par[j, PAR_SOC_TAPER], par[j, PAR_SOC_MAX]
        ups_max, export, ch_max = par[j, PAR_UPS_MAX], par[j, PAR_EXPORT], par[j, PAR_UPS_CH_MAX]
        resume_mw, backlog_taper = par[j, PAR_RESUME_MW], par[j, PAR_BACKLOG_TAPER]
        curtailable, energy = par[j, PAR_CURTAILABLE], par[j, PAR_ENERGY]
        eta_dis, eta_ch = par[j, PAR_ETA_DIS], par[j, PAR_ETA_CH]
        mw_low, mw_high = par[j, PAR_MW_LOW], par[j, PAR_MW_HIGH]
        e_low, e_high = par[j, PAR_E_LOW], par[j, PAR_E_HIGH]
        z = (e_high - 1e-9) * eta_ch
        z_sure, z_never = z + 1e-12 * abs(z) + 1e-300, z - 1e-12 * abs(z) - 1e-300
        fast_lo, fast_hi = par[j, PAR_FAST_LO], par[j, PAR_FAST_HI]
        ok_lo, ok_hi = max(fast_lo, par[j, PAR_OK_LO]), min(fast_hi, par[j, PAR_OK_HI])
        # the common case first: the whole chunk in the band where the SOC alone decides and
        # available (one branch-free pass)
        everywhere = True
        for i in range(n):
            x = soc_b[i]
            everywhere &= (x >= ok_lo) & (x <= ok_hi) & (backlog_b[i] >= 0.0)
        if everywhere:                  # the sums over every sample: the same for all lanes
            if not whole_done:
                whole_done = True
                whole_hold = 0.0 + pairwise_sum(hold, 0, n)
                for key in range(price.shape[0]):
                    for i in range(n):
                        kept[i] = price[key, i] * hold[i]
                    whole_price[key] = (0.0 + pairwise_sum(kept, 0, n)) / 3600.0
            state[j, ST_AVAILABLE_S] += whole_hold
            for key in range(price.shape[0]):
                per_mw[j, key] = whole_price[key]
            continue
        na = 0
        for i in range(n):
            x = soc_b[i]
            if fast_lo <= x <= fast_hi and backlog_b[i] >= 0.0:
                ok = ok_lo <= x <= ok_hi
            else:
                ok = _available(x, load_b[i], backlog_b[i], floor, taper, soc_max, ups_max,
                                export, ch_max, resume_mw, backlog_taper, curtailable, energy,
                                eta_dis, eta_ch, mw_low, mw_high, e_low, z_sure, z_never, e_high)
            avail[i] = ok
            if ok:
                kept[na] = hold[i]
                na += 1
        state[j, ST_AVAILABLE_S] += 0.0 + pairwise_sum(kept, 0, na)
        for key in range(price.shape[0]):
            na = 0
            for i in range(n):
                if avail[i]:
                    kept[na] = price[key, i] * hold[i]
                    na += 1
            per_mw[j, key] = (0.0 + pairwise_sum(kept, 0, na)) / 3600.0


@njit(**_JIT)
def active_samples(frac, active):
    """Write the samples where a row of ``frac`` (products, n) is non-zero to ``active``;
    returns their number."""
    count = 0
    for i in range(frac.shape[1]):
        for p in range(frac.shape[0]):
            if frac[p, i] != 0.0:
                active[count] = i
                count += 1
                break
    return count
