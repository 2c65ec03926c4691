"""Product lanes of the prescribed-frequency kernel stepped together, the lanes in SIMD vectors.

:func:`~dcffr.kernels.prescribed_product.run_product_lane` steps one lane with a product
controller and an ideal meter through a chunk, its states in registers: one long chain of
dependent operations per sample (two ``dc_response``, the service requests, the lag step,
the limits). :func:`run_product_block` steps lanes ``b0 .. b0 + nb - 1`` in groups of
:data:`~dcffr.kernels.prescribed_block.GROUP_LANES`, in the buffer layout of
:mod:`~dcffr.kernels.prescribed_block` (its rows first, then the service slots' parameter
rows and states), per sample and sub-step lane loops that LLVM vectorises:

1. the sample's evaluation (deviation, the slots' targets, ``dc_response``: the record) and
   whether each lane needs product sub-steps;
2. per sub-step: the evaluation at its start (from the second sub-step), the requests'
   exponential pass (:func:`~dcffr.kernels.prescribed_product.slot_exponential`, a select),
   which flags a request that needs :func:`~dcffr.kernels.prescribed_product.slot_rest`
   (a linear phase, a sign reversal, a step product's hold ending: a scalar pass over the
   flagged slots); the response at the advanced requests and the exact lag step; the UPS
   zero crossings (scalar, as prescribed_block's); the limits, the re-arm and the flush.

A sample in which the group's lanes need different sub-step counts is stepped lane by lane
with the same per-lane functions (each lane its own step and coefficients). Lanes that
have services only in the first two slots step those two (:data:`TWO_SLOTS`, a second
compiled version, :func:`slots_for`; the same bits: an off slot's request counts 0). The
operations per lane are run_product_lane's, so are the results, bit for bit
(``tests/test_product_block.py``). Every product lane has a service (the scenario loader
requires one), which this kernel assumes.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .blocks import flush_tiny, lane, set_lane
from .borrowed import data_pointer
from .common import FASTMATH
from .datacenter import (N_SLOTS, O_P_UPS, P_SLOT0, S_BACKLOG, S_E_BATT, S_FMEAS, S_P_COOL,
                         S_P_UPS, S_R_FAST, S_R_SCHED, S_SLOT0, SL_INV_TAU, SL_ON, SL_REARM_S,
                         SLOT_SIZE, dc_measured, dc_response)
from .prescribed import (C_SAMPLE, C_STEP_S, N_COEF, N_REC, O_DEFER_MWH, O_UPS_MEAN,
                         product_step_s, step_coefficients, substep_count)
from .prescribed_block import (_GROUP, _REC_STRIDE, GROUP_LANES, N_ROWS, R_C, R_DEFER_E,
                               R_HELD, R_OUT, R_RAW, R_UPS_E, R_X, _crossings, _rows_from,
                               crossing_into_rows, delay_pass, flush_buffer, lag_into_rows,
                               limit_into_rows, load_group, REC_SAMPLES)
from .prescribed_product import (opaque_reciprocal, slot_bands, slot_exponential,
                                 slot_fraction, slot_needs_substeps, slot_rest, slot_target)

# rows after prescribed_block's (row r of lane i at [r * L + i]); N_SLOTS rows each from R_Y
R_SLOTS = N_ROWS                         #: the slots' parameters (SLOT_SIZE rows per slot)
R_Y = R_SLOTS + N_SLOTS * SLOT_SIZE      #: the slots' requests [MW]
R_T = R_Y + N_SLOTS                      #: their step timers [s]
R_CS = R_T + N_SLOTS                     #: their targets at the last evaluation [MW]
R_RUNS = R_CS + N_SLOTS                  #: 1 where their timer runs (the last evaluation)
R_FR = R_RUNS + N_SLOTS                  #: their curves' fractions at the deviation
R_EXPH = R_FR + N_SLOTS                  #: exp(-inv_tau h) at the lane's step h
R_TFULL = R_EXPH + N_SLOTS               #: time to a step product's hold end [s]
R_FIX = R_TFULL + N_SLOTS                #: 1 where the request needs slot_rest
R_BAND = R_FIX + N_SLOTS                 #: their exponential bands, up and down (2 rows) [MW]
R_DMEAS = R_BAND + 2 * N_SLOTS           #: the measurement filter's derivative [Hz/s]
R_DF = R_DMEAS + 1                       #: the deviation the controller acts on [Hz]
R_FINE = R_DF + 1                        #: 1 where the sample needs product sub-steps
R_FIXANY = R_FINE + 1                    #: 1 where any slot of the lane needs slot_rest
N_PROWS = R_FIXANY + 1

_JIT = dict(cache=True, error_model="numpy", fastmath=FASTMATH)
_INLINE = dict(inline="always", **_JIT)

#: the slots the groups of a call step, as the length of a tuple (a constant of the compiled
#: code, like the group's lanes ``len(_GROUP)``, so that the slot loops unroll and the lane
#: loops vectorise): the first two where no lane has a service in a later slot (one or two
#: services: the common case, ~25 % less work per sample), else all N_SLOTS
#: (:func:`slots_for`). Each is compiled on its first use.
TWO_SLOTS = (0,) * 2
ALL_SLOTS = (0,) * N_SLOTS


@njit(**_INLINE)
def _targets(B, L, i, slots, df, fresh):
    """Lane i's slots at the deviation ``df`` [Hz]: targets, timer flags and (``fresh``,
    else read) curve fractions into their rows; returns (the summed request [MW], any target
    non-zero). An off slot's values are computed and not counted (selects)."""
    request = 0.0
    required = False
    for k in range(len(slots)):
        so = R_SLOTS + k * SLOT_SIZE
        on = lane(B, so + SL_ON, L, i) > 0.0
        frac = slot_fraction(B, so, L, i, df) if fresh else lane(B, R_FR + k, L, i)
        target, running = slot_target(B, so, L, i, frac, lane(B, R_T + k, L, i))
        set_lane(B, R_FR + k, L, i, frac)
        set_lane(B, R_CS + k, L, i, target)
        set_lane(B, R_RUNS + k, L, i, 1.0 if running else 0.0)
        request += lane(B, R_Y + k, L, i) if on else 0.0
        required = required | (on & (target != 0.0))
    return request, required


@njit(**_INLINE)
def _evaluate(B, L, i, slots):
    """Lane i's deviation (rows R_DMEAS, R_DF) and slots at its states; returns
    (df [Hz], request [MW], required)."""
    d_meas, df = dc_measured(lane(B, R_X + S_FMEAS, L, i), lane(B, R_RAW, L, i),
                             lane(B, R_HELD, L, i), B, 0, L, i)
    set_lane(B, R_DMEAS, L, i, d_meas)
    set_lane(B, R_DF, L, i, df)
    request, required = _targets(B, L, i, slots, df, True)
    return df, request, required


@njit(**_INLINE)
def _sample_one(B, L, i, slots, h_total):
    """Lane i at the sample: the evaluation, its outputs into the record rows, whether a
    hold of ``h_total`` [s] needs product sub-steps (R_FINE)."""
    df, request, required = _evaluate(B, L, i, slots)
    backlog = lane(B, R_X + S_BACKLOG, L, i)
    (d_fast, d_sched, d_cool, d_ups, d_e, d_backlog, p_dc, p_it, p_cool, p_ups, soc, command,
     active, r_it) = dc_response(df, lane(B, R_X + S_R_FAST, L, i),
                                 lane(B, R_X + S_R_SCHED, L, i), lane(B, R_X + S_P_UPS, L, i),
                                 lane(B, R_X + S_P_COOL, L, i), lane(B, R_X + S_E_BATT, L, i),
                                 backlog, request, required, B, 0, L, i, True)
    set_lane(B, R_OUT + 0, L, i, p_dc)
    set_lane(B, R_OUT + 1, L, i, p_it)
    set_lane(B, R_OUT + 2, L, i, p_cool)
    set_lane(B, R_OUT + 3, L, i, p_ups)
    set_lane(B, R_OUT + 4, L, i, soc)
    set_lane(B, R_OUT + 5, L, i, backlog)
    set_lane(B, R_OUT + 6, L, i, command)
    set_lane(B, R_OUT + 7, L, i, active)
    set_lane(B, R_OUT + 8, L, i, df)
    set_lane(B, R_OUT + 9, L, i, r_it)
    fine = False
    for k in range(len(slots)):
        so = R_SLOTS + k * SLOT_SIZE
        fine = fine | ((lane(B, so + SL_ON, L, i) > 0.0) & slot_needs_substeps(
            B, so, L, i, lane(B, R_CS + k, L, i), lane(B, R_Y + k, L, i),
            lane(B, R_RUNS + k, L, i) != 0.0, lane(B, R_T + k, L, i), h_total))
    set_lane(B, R_FINE, L, i, 1.0 if fine else 0.0)


@njit(**_INLINE)
def _advance_one(B, L, i, slots, h):
    """Lane i's requests and timers over a sub-step of ``h`` [s] where the exponential pass
    is final; the others flagged (R_FIX, R_FIXANY) with their time to the hold's end."""
    fix_any = False
    for k in range(len(slots)):
        so = R_SLOTS + k * SLOT_SIZE
        on = lane(B, so + SL_ON, L, i) > 0.0
        y = lane(B, R_Y + k, L, i)
        timer = lane(B, R_T + k, L, i)
        y1, final, t_full = slot_exponential(
            B, so, L, i, y, lane(B, R_CS + k, L, i), timer, h, lane(B, R_EXPH + k, L, i),
            lane(B, R_BAND + 2 * k, L, i), lane(B, R_BAND + 2 * k + 1, L, i))
        set_lane(B, R_Y + k, L, i, y1 if (on & final) else y)
        set_lane(B, R_T + k, L, i,
                 timer + h if (on & (lane(B, R_RUNS + k, L, i) != 0.0)) else timer)
        set_lane(B, R_TFULL + k, L, i, t_full)
        fix = on & (not final)
        set_lane(B, R_FIX + k, L, i, 1.0 if fix else 0.0)
        fix_any = fix_any | fix
    set_lane(B, R_FIXANY, L, i, 1.0 if fix_any else 0.0)


@njit(**_INLINE)
def _fix_one(B, L, i, slots, h):
    """Lane i's flagged requests by slot_rest (scalar: the lags' linear phases, logs)."""
    if lane(B, R_FIXANY, L, i) != 0.0:
        for k in range(len(slots)):
            if lane(B, R_FIX + k, L, i) != 0.0:
                set_lane(B, R_Y + k, L, i, slot_rest(
                    B, R_SLOTS + k * SLOT_SIZE, L, i, lane(B, R_Y + k, L, i),
                    lane(B, R_CS + k, L, i), lane(B, R_TFULL + k, L, i), h,
                    lane(B, R_EXPH + k, L, i)))


@njit(**_INLINE)
def _respond_one(B, C, L, i, slots, h):
    """Lane i's response at the advanced requests (the deviation of the sub-step's start)
    and its exact lag step of ``h`` [s] into prescribed_block's rows R_NEW.. R_CROSS."""
    df = lane(B, R_DF, L, i)
    request, required = _targets(B, L, i, slots, df, False)
    f_meas = lane(B, R_X + S_FMEAS, L, i)
    r_fast = lane(B, R_X + S_R_FAST, L, i)
    r_sched = lane(B, R_X + S_R_SCHED, L, i)
    x_ups = lane(B, R_X + S_P_UPS, L, i)
    x_cool = lane(B, R_X + S_P_COOL, L, i)
    e_batt = lane(B, R_X + S_E_BATT, L, i)
    backlog = lane(B, R_X + S_BACKLOG, L, i)
    (d_fast, d_sched, d_cool, d_ups, d_e, d_backlog, p_dc, p_it, p_cool, p_ups, soc, command,
     active, r_it) = dc_response(df, r_fast, r_sched, x_ups, x_cool, e_batt, backlog, request,
                                 required, B, 0, L, i, True)
    lag_into_rows(B, C, L, i, h, f_meas, r_fast, r_sched, x_ups, x_cool, e_batt, backlog,
                  lane(B, R_DMEAS, L, i), d_fast, d_sched, d_cool, d_ups, active)


@njit(**_INLINE)
def _limit_one(B, L, i, slots):
    """Lane i's limits after the sub-step (prescribed_block's), the slots' re-arm and flush."""
    limit_into_rows(B, L, i)
    for k in range(len(slots)):
        timer = lane(B, R_T + k, L, i)
        set_lane(B, R_T + k, L, i, 0.0 if timer >= lane(
            B, R_SLOTS + k * SLOT_SIZE + SL_REARM_S, L, i) else timer)
        set_lane(B, R_Y + k, L, i, flush_tiny(lane(B, R_Y + k, L, i)))


@njit(**_JIT)
def _sample_lanes(B, group, slots, h_total):
    L = len(group)
    for i in range(L):
        _sample_one(B, L, i, slots, h_total)


@njit(**_JIT)
def _evaluate_lanes(B, group, slots):
    L = len(group)
    for i in range(L):
        _evaluate(B, L, i, slots)


@njit(**_JIT)
def _advance_lanes(B, group, slots, h):
    L = len(group)
    for i in range(L):
        _advance_one(B, L, i, slots, h)


@njit(**_JIT)
def _fix_lanes(B, group, slots, h):
    L = len(group)
    for i in range(L):
        _fix_one(B, L, i, slots, h)


@njit(**_JIT)
def _respond_lanes(B, group, slots, h):
    L = len(group)
    C = _rows_from(B, R_C * L)
    for i in range(L):
        _respond_one(B, C, L, i, slots, h)


@njit(**_JIT)
def _limit_lanes(B, group, slots):
    L = len(group)
    for i in range(L):
        _limit_one(B, L, i, slots)


@njit(**_JIT)
def slots_used(p, lanes, g0, ng):
    """1 + the last slot with a service in lanes ``g0 .. g0 + ng - 1`` (0 without any): the
    slots after it are off in every lane, and a request of an off slot is counted as 0, so
    skipping them gives the bits of stepping them."""
    used = 0
    for b in range(g0, g0 + ng):
        for k in range(N_SLOTS):
            if p[(P_SLOT0 + k * SLOT_SIZE + SL_ON) * lanes + b] > 0.0:
                used = max(used, k + 1)
    return used


def slots_for(p, lanes, b0, nb):
    """The slots tuple of a call stepping lanes ``b0 .. b0 + nb - 1``: TWO_SLOTS where they
    sell services in the first two slots only, else ALL_SLOTS."""
    return TWO_SLOTS if slots_used(p, lanes, b0, nb) <= len(TWO_SLOTS) else ALL_SLOTS


@njit(**_INLINE)
def _set_step(p, lanes, b, coef, B, L, i, h):
    """Lane i (lane b of the call) at the step ``h`` [s]: its coefficients into ``coef`` and
    its rows, exp(-inv_tau h) of its slots into R_EXPH (run_product_lane's)."""
    step_coefficients(p, coef, lanes, b, h)
    for j in range(N_COEF):
        B[(R_C + j) * L + i] = coef[j * lanes + b]
    for j in range(N_SLOTS):
        so = R_SLOTS + j * SLOT_SIZE
        B[(R_EXPH + j) * L + i] = math.exp(-B[(so + SL_INV_TAU) * L + i] * h) \
            if B[(so + SL_ON) * L + i] > 0.0 else 0.0


@njit(**_INLINE)
def _copy_lane(B, L, src, dst, r0, r1):
    for r in range(r0, r1):
        B[r * L + dst] = B[r * L + src]


@njit(**_JIT)
def _run_product_group(group, slots, p, lanes, g0, ng, df_hz, trace, hold_s, max_step_s, x,
                       clock, ring, held, coef, sink):
    """:func:`run_product_block` for lanes ``g0 .. g0 + ng - 1``, ``ng <= len(group)``: a
    short group repeats its last lane in the spare vector lanes (stepped, never flushed)."""
    L = len(group)
    n = hold_s.shape[0]
    owner = np.zeros(N_PROWS * L)
    B = data_pointer(owner)                   # the owner is used at the end (below)
    C = _rows_from(B, R_C * L)
    rows = np.empty(L, dtype=np.int64)
    delay = np.zeros(L, dtype=np.int64)
    filtered = np.zeros(L, dtype=np.bool_)
    any_delay = load_group(B, L, p, lanes, g0, ng, x, coef, held, trace, rows, delay, filtered)
    h_product = np.empty(L)
    for i in range(L):
        b = g0 + min(i, ng - 1)
        for j in range(N_SLOTS * SLOT_SIZE):
            B[(R_SLOTS + j) * L + i] = p[(P_SLOT0 + j) * lanes + b]
        for k in range(N_SLOTS):
            B[(R_Y + k) * L + i] = x[(S_SLOT0 + 2 * k) * lanes + b]
            B[(R_T + k) * L + i] = x[(S_SLOT0 + 2 * k + 1) * lanes + b]
            so = R_SLOTS + k * SLOT_SIZE
            if B[(so + SL_ON) * L + i] > 0.0:
                B[(R_BAND + 2 * k) * L + i], B[(R_BAND + 2 * k + 1) * L + i] = slot_bands(
                    B, so, L, i)
        h_product[i] = product_step_s(p, lanes, b)
    h_coef = np.full(L, -1.0)                 # each lane's step of its coefficients [s]
    m_lane = np.ones(L, dtype=np.int64)       # each lane's sub-steps of the sample
    buffered = np.empty((N_REC, L, _REC_STRIDE))
    S = data_pointer(buffered)
    sample = int(clock[C_SAMPLE])
    last = ng - 1
    for k in range(n):
        for i in range(L):
            B[R_RAW * L + i] = df_hz[rows[i], k]
        if any_delay:
            delay_pass(B, L, g0, ng, ring, sample, delay, filtered)
        sample += 1
        h_total = hold_s[k]
        _sample_lanes(B, group, slots, h_total)
        m0 = substep_count(h_total, max_step_s)
        uniform = True
        for i in range(ng):
            m = m0
            if h_total > 0.0 and B[R_FINE * L + i] != 0.0:
                m = max(m, int(math.ceil(h_total / h_product[i] - 1e-9)))
            m_lane[i] = m
            uniform = uniform and m == m_lane[0]
        for i in range(L):
            B[R_UPS_E * L + i] = 0.0
            B[R_DEFER_E * L + i] = 0.0
        if uniform:                           # the group's lanes together
            m = m_lane[0]
            h = h_total / m
            for i in range(ng):
                if h != h_coef[i]:
                    _set_step(p, lanes, g0 + i, coef, B, L, i, h)
                    h_coef[i] = h
                    if i == last:             # the spare lanes: its coefficients
                        for s in range(ng, L):
                            _copy_lane(B, L, last, s, R_C, R_C + N_COEF)
                            _copy_lane(B, L, last, s, R_EXPH, R_EXPH + N_SLOTS)
            if h_total > 0.0:
                for sub in range(m):
                    if sub > 0:
                        _evaluate_lanes(B, group, slots)
                    _advance_lanes(B, group, slots, h)
                    _fix_lanes(B, group, slots, h)
                    _respond_lanes(B, group, slots, h)
                    _crossings(B, group)
                    _limit_lanes(B, group, slots)
        else:                                 # lane by lane, each its own sub-steps
            for i in range(ng):
                m = m_lane[i]
                h = h_total / m
                if h != h_coef[i]:
                    _set_step(p, lanes, g0 + i, coef, B, L, i, h)
                    h_coef[i] = h
                for sub in range(m):
                    if sub > 0:
                        _evaluate(B, L, i, slots)
                    _advance_one(B, L, i, slots, h)
                    _fix_one(B, L, i, slots, h)
                    _respond_one(B, C, L, i, slots, h)
                    crossing_into_rows(B, L, i)
                    _limit_one(B, L, i, slots)
        # run_product_lane's mean UPS power: ups_e times the opaque 1 / h_total
        recip = opaque_reciprocal(h_total) if h_total > 0.0 else 0.0
        for i in range(L):
            B[(R_OUT + O_UPS_MEAN) * L + i] = B[R_UPS_E * L + i] * recip \
                if h_total > 0.0 else B[(R_OUT + O_P_UPS) * L + i]
            B[(R_OUT + O_DEFER_MWH) * L + i] = B[R_DEFER_E * L + i]
        kb = k % REC_SAMPLES
        for r in range(N_REC * L):
            S[np.uint64(r * _REC_STRIDE + kb)] = B[R_OUT * L + r]
        if kb == REC_SAMPLES - 1 or k == n - 1:
            flush_buffer(sink, buffered, hold_s, k - kb, k + 1, g0, ng)
    for i in range(ng):
        b = g0 + i
        for j in range(S_SLOT0):
            x[j * lanes + b] = B[(R_X + j) * L + i]
        for j in range(N_SLOTS):
            x[(S_SLOT0 + 2 * j) * lanes + b] = B[(R_Y + j) * L + i]
            x[(S_SLOT0 + 2 * j + 1) * lanes + b] = B[(R_T + j) * L + i]
        held[b] = B[R_HELD * L + i]
    clock[C_SAMPLE] = float(sample)
    if n > 0:
        clock[C_STEP_S] = h_coef[last]
    owner[0] = 0.0                             # B and S are not used after this line
    buffered[0, 0, 0] = 0.0


@njit(nogil=True, **_JIT)
def run_product_block(p, lanes, b0, nb, df_hz, trace, hold_s, max_step_s, x, clock, ring,
                      held, coef, rec, slots):
    """:func:`~dcffr.kernels.prescribed_product.run_product_lane` for lanes ``b0 .. b0 + nb
    - 1`` (lanes with a product controller and an ideal meter): the same arguments, ``b0,
    nb`` in place of ``b``, and the same results as calling it for each lane from the same
    ``clock`` (the states ``x``, ``ring``, ``held``, ``coef``, the record ``rec`` (N_REC,
    lanes, >= n) of those lanes, or any sink of
    :func:`~dcffr.kernels.prescribed_block.flush_buffer`: each group's buffered samples as
    its buffer fills; ``clock`` as each call leaves it). ``slots``: the slots
    stepped, :func:`slots_for` of the lanes (or ALL_SLOTS). The lanes run in groups of
    GROUP_LANES stepped together (SIMD over the lanes). The GIL is released."""
    c_sample = clock[C_SAMPLE]
    c_step = clock[C_STEP_S]
    for g0 in range(b0, b0 + nb, GROUP_LANES):
        clock[C_SAMPLE] = c_sample             # every group from the chunk's first clock
        clock[C_STEP_S] = c_step
        _run_product_group(_GROUP, slots, p, lanes, g0, min(GROUP_LANES, b0 + nb - g0),
                           df_hz, trace, hold_s, max_step_s, x, clock, ring, held, coef, rec)
