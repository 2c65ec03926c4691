"""Plain lanes of the prescribed-frequency kernel stepped together, the lanes in SIMD vectors.

:func:`~dcffr.kernels.prescribed.run_one_lane` steps one lane (no product controller, ideal
meter) through a chunk with its states in registers; one step is one chain of ≈ 90 cycles of
dependent operations, so the lane runs at the latency of that chain (docs/kernels.md, "The
one-lane prescribed loop"). :func:`run_plain_block` steps lanes ``b0 .. b0 + nb - 1`` of the
same arguments through the chunk in groups of :data:`GROUP_LANES`: per (sub-)step, lane loops
over the group's states in one small buffer, which LLVM vectorises (one chain, several lanes
per vector register):

1. the response (:func:`~dcffr.kernels.prescribed._plain_response`), the exact lag step
   (:func:`~dcffr.kernels.prescribed.lag_step`) and the battery energy without a zero
   crossing of the UPS power, which flags the lanes whose UPS power crosses zero;
2. the exact crossing (:func:`~dcffr.kernels.prescribed.battery_step`: ``log1p``/``expm1``,
   which cannot be vectorised) for the flagged lanes alone, a scalar loop;
3. the limits after the step (:func:`~dcffr.kernels.datacenter.dc_limit_lane`).

The controller delay ring (``P_DELAY_STEPS > 0``) is a scalar pass per sample before the
lane loops, and the record is buffered for :data:`REC_SAMPLES` samples, then flushed to the
caller's sink (:func:`run_blocks`; :func:`flush_buffer` has one compiled form per type of
sink, so one body serves both): :func:`run_plain_block` writes the buffer out into the
record row by row, a replay folds it (:func:`~dcffr.kernels.replay_stats.step_fold_lanes`,
no record). The operations per lane are those of ``run_one_lane`` (the same functions), and
so are the results (states, record, clock, ring, held, coef):
``tests/test_prescribed_block.py``, ``tests/test_replay_fused.py``.
"""

from __future__ import annotations

import numpy as np
from numba import njit, types
from numba.extending import intrinsic, overload

from .blocks import lane, set_lane
from .borrowed import data_pointer
from .common import FASTMATH
from .datacenter import (O_ACTIVE, O_P_UPS, P_DELAY_STEPS, P_ETA_CH, P_INV_ETA_DIS, P_P0,
                         P_SLOT0, P_TAU_MEAS, S_BACKLOG, S_E_BATT, S_FMEAS,
                         S_P_COOL, S_P_UPS, S_R_FAST, S_R_SCHED, S_SLOT0, dc_limit_lane)
from .prescribed import (C_SAMPLE, C_STEP_S, N_COEF, N_REC, O_DEFER_MWH, O_UPS_MEAN,
                         _plain_response, battery_step, lag_step, step_coefficients,
                         substep_count)

#: lanes of a group (a compile-time constant: the lane loops' trip count)
GROUP_LANES = 8
_GROUP = (0,) * GROUP_LANES

# rows of a group's buffer (row r of lane i at [r * L + i]); parameters first, read as rows
# P_* (< P_SLOT0: the service slots and meter rows are not used without a product controller
# and with an ideal meter), so the model's functions read them with offset 0
R_C = P_SLOT0                  #: N_COEF step coefficients (prescribed.step_coefficients)
R_X = R_C + N_COEF             #: the states S_FMEAS .. S_BACKLOG (S_* order)
R_NEW = R_X + S_SLOT0          #: the states after the lag step, before the limits (S_* order)
R_RAW = R_NEW + S_SLOT0        #: the controller input of the sample [Hz]
R_HELD = R_RAW + 1             #: the delayed input held over the sample [Hz]
R_U0 = R_HELD + 1              #: UPS power at the sub-step start [MW]
R_DU = R_U0 + 1                #: its derivative [MW/s]
R_TOTAL = R_DU + 1             #: its integral over the sub-step [MW s]
R_DQ = R_TOTAL + 1             #: change of the queue over the sub-step [MWh]
R_CROSS = R_DQ + 1             #: 1 where the UPS power crosses zero in the sub-step
R_UPS_E = R_CROSS + 1          #: UPS energy over the sample's hold so far [MW s]
R_DEFER_E = R_UPS_E + 1        #: queue change over the sample's hold so far [MWh]
R_OUT = R_DEFER_E + 1          #: N_REC rows: the sample's record
N_ROWS = R_OUT + N_REC

#: samples of the record buffered before they are written out, row by row: a sample written
#: into all N_REC x lanes rows of the record at once (rows far apart in memory) ran at half the
#: speed on a day's chunk
REC_SAMPLES = 256
#: the buffer's row stride: one cache line more than REC_SAMPLES, so that its rows fall into
#: different cache sets (rows a multiple of 1 KiB apart share 4 sets of the L1 cache)
_REC_STRIDE = REC_SAMPLES + 8

_JIT = dict(cache=True, error_model="numpy", fastmath=FASTMATH)
_INLINE = dict(inline="always", **_JIT)


@intrinsic
def _rows_from(typingctx, ptr, offset):
    """``ptr + offset`` (a data pointer and an element offset): the rows of a buffer from
    ``offset`` on, for a function that reads its rows from 0 (``lag_step``'s coefficients)."""
    if not isinstance(ptr, types.CPointer) or not isinstance(offset, types.Integer):
        return None
    sig = ptr(ptr, offset)

    def codegen(context, builder, signature, args):
        off = context.cast(builder, args[1], signature.args[1], types.intp)
        return builder.gep(args[0], [off], inbounds=True)

    return sig, codegen


@njit(**_JIT)
def _battery_no_crossing(e_batt, total, p, L, b):
    """:func:`~dcffr.kernels.prescribed.battery_step` without a zero crossing (the same
    operations): discharge ``max(total, 0)`` over eta_dis, charge times eta_ch [MWh]."""
    dis = max(total, 0.0)
    chg = max(-total, 0.0)
    return e_batt - (dis * lane(p, P_INV_ETA_DIS, L, b) - chg * lane(p, P_ETA_CH, L, b)) * (
        1.0 / 3600.0)


@njit(**_JIT)
def _respond_and_lag(B, first, h, group):
    """Lane loop 1 of a sub-step of ``h`` [s]: every lane's response at its states (rows
    R_X), at the first sub-step its outputs into the record rows (a select of loaded values:
    no branch in the loop), the exact lag step into rows R_NEW and R_U0..R_DQ, the battery
    energy without a zero crossing (R_NEW + S_E_BATT) and the crossing flag (R_CROSS)."""
    L = len(group)
    C = _rows_from(B, R_C * L)
    for i in range(L):
        f_meas = lane(B, R_X + S_FMEAS, L, i)
        r_fast = lane(B, R_X + S_R_FAST, L, i)
        r_sched = lane(B, R_X + S_R_SCHED, L, i)
        x_ups = lane(B, R_X + S_P_UPS, L, i)
        x_cool = lane(B, R_X + S_P_COOL, L, i)
        e_batt = lane(B, R_X + S_E_BATT, L, i)
        backlog = lane(B, R_X + S_BACKLOG, L, i)
        d_meas, d_fast, d_sched, d_cool, d_ups, o = _plain_response(
            f_meas, r_fast, r_sched, x_ups, x_cool, e_batt, backlog, lane(B, R_RAW, L, i),
            lane(B, R_HELD, L, i), B, L, i)
        # literal indices (a tuple index numba cannot see as a constant is a switch)
        set_lane(B, R_OUT + 0, L, i, o[0] if first else lane(B, R_OUT + 0, L, i))
        set_lane(B, R_OUT + 1, L, i, o[1] if first else lane(B, R_OUT + 1, L, i))
        set_lane(B, R_OUT + 2, L, i, o[2] if first else lane(B, R_OUT + 2, L, i))
        set_lane(B, R_OUT + 3, L, i, o[3] if first else lane(B, R_OUT + 3, L, i))
        set_lane(B, R_OUT + 4, L, i, o[4] if first else lane(B, R_OUT + 4, L, i))
        set_lane(B, R_OUT + 5, L, i, o[5] if first else lane(B, R_OUT + 5, L, i))
        set_lane(B, R_OUT + 6, L, i, o[6] if first else lane(B, R_OUT + 6, L, i))
        set_lane(B, R_OUT + 7, L, i, o[7] if first else lane(B, R_OUT + 7, L, i))
        set_lane(B, R_OUT + 8, L, i, o[8] if first else lane(B, R_OUT + 8, L, i))
        set_lane(B, R_OUT + 9, L, i, o[9] if first else lane(B, R_OUT + 9, L, i))
        lag_into_rows(B, C, L, i, h, f_meas, r_fast, r_sched, x_ups, x_cool, e_batt, backlog,
                      d_meas, d_fast, d_sched, d_cool, d_ups, o[O_ACTIVE])


@njit(**_INLINE)
def lag_into_rows(B, C, L, i, h, f_meas, r_fast, r_sched, x_ups, x_cool, e_batt, backlog,
                  d_meas, d_fast, d_sched, d_cool, d_ups, active):
    """Lane i's exact lag step of ``h`` [s] from its states and derivatives (``C``: its
    step coefficient rows) into rows R_NEW and R_U0..R_DQ, the battery energy without a zero
    crossing into R_NEW + S_E_BATT and the crossing flag into R_CROSS."""
    n_meas, n_fast, n_sched, n_ups, n_cool, n_backlog, total, dq = lag_step(
        f_meas, r_fast, r_sched, x_ups, x_cool, backlog, d_meas, d_fast, d_sched, d_cool,
        d_ups, active, B, C, L, i, h)
    set_lane(B, R_NEW + S_FMEAS, L, i, n_meas)
    set_lane(B, R_NEW + S_R_FAST, L, i, n_fast)
    set_lane(B, R_NEW + S_R_SCHED, L, i, n_sched)
    set_lane(B, R_NEW + S_P_UPS, L, i, n_ups)
    set_lane(B, R_NEW + S_P_COOL, L, i, n_cool)
    set_lane(B, R_NEW + S_BACKLOG, L, i, n_backlog)
    set_lane(B, R_NEW + S_E_BATT, L, i, _battery_no_crossing(e_batt, total, B, L, i))
    set_lane(B, R_U0, L, i, x_ups)
    set_lane(B, R_DU, L, i, d_ups)
    set_lane(B, R_TOTAL, L, i, total)
    set_lane(B, R_DQ, L, i, dq)
    set_lane(B, R_CROSS, L, i, 1.0 if x_ups * n_ups < 0.0 else 0.0)


@njit(**_JIT)
def _crossings(B, group):
    """Lane loop 2 (scalar): the battery energy of the lanes whose UPS power crossed zero,
    by :func:`~dcffr.kernels.prescribed.battery_step`'s split at the crossing."""
    L = len(group)
    for i in range(L):
        crossing_into_rows(B, L, i)


@njit(**_INLINE)
def crossing_into_rows(B, L, i):
    """Lane i of :func:`_crossings`: its battery energy by ``battery_step`` if flagged."""
    if lane(B, R_CROSS, L, i) != 0.0:
        set_lane(B, R_NEW + S_E_BATT, L, i, battery_step(
            lane(B, R_X + S_E_BATT, L, i), lane(B, R_U0, L, i), lane(B, R_DU, L, i),
            lane(B, R_NEW + S_P_UPS, L, i), lane(B, R_TOTAL, L, i), B, L, i))


@njit(**_JIT)
def _limit_lanes(B, group):
    """Lane loop 3: the states of rows R_NEW with the limits after the step
    (:func:`~dcffr.kernels.datacenter.dc_limit_lane`) into rows R_X; the sub-step's UPS
    energy and queue change added to the sample's sums."""
    L = len(group)
    for i in range(L):
        limit_into_rows(B, L, i)


@njit(**_INLINE)
def limit_into_rows(B, L, i):
    """Lane i of :func:`_limit_lanes`: rows R_NEW limited into rows R_X, the sums."""
    f_meas, r_fast, r_sched, x_ups, x_cool, e_batt, backlog = dc_limit_lane(
        lane(B, R_NEW + S_FMEAS, L, i), lane(B, R_NEW + S_R_FAST, L, i),
        lane(B, R_NEW + S_R_SCHED, L, i), lane(B, R_NEW + S_P_UPS, L, i),
        lane(B, R_NEW + S_P_COOL, L, i), lane(B, R_NEW + S_E_BATT, L, i),
        lane(B, R_NEW + S_BACKLOG, L, i), B, 0, L, i)
    set_lane(B, R_X + S_FMEAS, L, i, f_meas)
    set_lane(B, R_X + S_R_FAST, L, i, r_fast)
    set_lane(B, R_X + S_R_SCHED, L, i, r_sched)
    set_lane(B, R_X + S_P_UPS, L, i, x_ups)
    set_lane(B, R_X + S_P_COOL, L, i, x_cool)
    set_lane(B, R_X + S_E_BATT, L, i, e_batt)
    set_lane(B, R_X + S_BACKLOG, L, i, backlog)
    set_lane(B, R_UPS_E, L, i, lane(B, R_UPS_E, L, i) + lane(B, R_TOTAL, L, i))
    set_lane(B, R_DEFER_E, L, i, lane(B, R_DEFER_E, L, i) + lane(B, R_DQ, L, i))


@njit(**_INLINE)
def load_group(B, L, p, lanes, g0, ng, x, coef, held, trace, rows, delay, filtered):
    """A group's lanes ``g0 .. g0 + ng - 1`` into its buffer ``B`` (parameter rows below
    P_SLOT0, step coefficients, site states, held input; the spare vector lanes repeat lane
    ``g0 + ng - 1``), their trace rows into ``rows``, the real lanes' controller delay
    [samples] and filter flag into ``delay`` and ``filtered``; returns whether any is
    delayed."""
    any_delay = False
    for i in range(L):
        b = g0 + min(i, ng - 1)
        for j in range(P_SLOT0):
            B[j * L + i] = p[j * lanes + b]
        for j in range(N_COEF):
            B[(R_C + j) * L + i] = coef[j * lanes + b]
        for j in range(S_SLOT0):
            B[(R_X + j) * L + i] = x[j * lanes + b]
        B[R_HELD * L + i] = held[b]
        rows[i] = trace[b]
        if i < ng:
            delay[i] = int(lane(p, P_DELAY_STEPS, lanes, b))
            filtered[i] = lane(p, P_TAU_MEAS, lanes, b) > 0.0
            any_delay = any_delay or delay[i] > 0
    return any_delay


@njit(**_INLINE)
def delay_pass(B, L, g0, ng, ring, sample, delay, filtered):
    """The delayed controller input of the group's delayed lanes at sample ``sample``: the
    filtered or raw input into the ring, the input ``delay`` samples old into row R_HELD."""
    for i in range(ng):
        dd = delay[i]
        if dd > 0:
            b = g0 + i
            ring[b, sample % (dd + 1)] = B[(R_X + S_FMEAS) * L + i] if filtered[i] \
                else B[R_RAW * L + i]
            B[R_HELD * L + i] = ring[b, (sample + 1) % (dd + 1)] if sample >= dd \
                else 0.0


@njit(**_JIT)
def _run_group(group, p, lanes, g0, ng, df_hz, trace, hold_s, max_step_s, x, clock, ring,
               held, coef, sink):
    """:func:`run_blocks` for lanes ``g0 .. g0 + ng - 1``, ``ng <= len(group)``: a short
    group repeats its last lane in the remaining vector lanes (stepped, never flushed)."""
    L = len(group)
    n = hold_s.shape[0]
    owner = np.zeros(N_ROWS * L)
    B = data_pointer(owner)                   # the owner is used at the end (below)
    rows = np.empty(L, dtype=np.int64)
    delay = np.zeros(L, dtype=np.int64)
    filtered = np.zeros(L, dtype=np.bool_)
    any_delay = load_group(B, L, p, lanes, g0, ng, x, coef, held, trace, rows, delay, filtered)
    # the last REC_SAMPLES samples, row-major: record row j of lane i at [j, i, :]
    buffered = np.empty((N_REC, L, _REC_STRIDE))
    S = data_pointer(buffered)
    sample = int(clock[C_SAMPLE])
    h_coef = clock[C_STEP_S]                   # the step of the coefficients in coef
    h_last = -1.0                              # the last hold, its sub-steps m of h
    m = 1
    h = 0.0
    for k in range(n):
        for i in range(L):
            B[R_RAW * L + i] = df_hz[rows[i], k]
        if any_delay:                          # delayed controller input, held over the sample
            delay_pass(B, L, g0, ng, ring, sample, delay, filtered)
        sample += 1
        h_total = hold_s[k]
        if h_total != h_last:
            h_last = h_total
            m = substep_count(h_total, max_step_s)
            h = h_total / m
            if h_total > 0.0 and h != h_coef:
                for i in range(ng):
                    step_coefficients(p, coef, lanes, g0 + i, h)
                for i in range(L):
                    b = g0 + min(i, ng - 1)
                    for j in range(N_COEF):
                        B[(R_C + j) * L + i] = coef[j * lanes + b]
                h_coef = h
        for i in range(L):
            B[R_UPS_E * L + i] = 0.0
            B[R_DEFER_E * L + i] = 0.0
        for sub in range(m):
            _respond_and_lag(B, sub == 0, h, group)
            if h_total <= 0.0:
                break
            _crossings(B, group)
            _limit_lanes(B, group)
        for i in range(L):
            # the divisor made a lane's own value (+ 0 * its finite P_P0: exact): LLVM turns
            # divisions by one value into a reciprocal and products (arcp), run_one_lane's
            # single division per sample stays one -- the same bits need the division
            hold_i = h_total + 0.0 * B[P_P0 * L + i]
            ups_mean = B[R_UPS_E * L + i] / hold_i if h_total > 0.0 else \
                B[(R_OUT + O_P_UPS) * L + i]
            B[(R_OUT + O_UPS_MEAN) * L + i] = ups_mean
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
        held[b] = B[R_HELD * L + i]
    clock[C_SAMPLE] = float(sample)
    clock[C_STEP_S] = h_coef
    owner[0] = 0.0                             # B and S are not used after this line
    buffered[0, 0, 0] = 0.0


def flush_buffer(sink, buffered, hold_s, k0, k1, g0, ng):
    """Chunk samples ``k0 .. k1 - 1`` of lanes ``g0 .. g0 + ng - 1`` of a group's buffer
    (record row j of lane g0 + i at ``buffered[j, i, k - k0]``) to ``sink``: compiled code
    only, an overload per type of sink (a record array: :func:`_write_record`; a replay's fold
    tuple: :func:`dcffr.kernels.replay_stats.fold_buffer`)."""
    raise NotImplementedError("flush_buffer is compiled code only")


@overload(flush_buffer, jit_options=_JIT)
def _flush_to_record(sink, buffered, hold_s, k0, k1, g0, ng):
    if isinstance(sink, types.Array):
        return lambda sink, buffered, hold_s, k0, k1, g0, ng: _write_record(
            sink, buffered, k0, k1, g0, ng)
    return None


@njit(**_JIT)
def _write_record(rec, buffered, k0, k1, g0, ng):
    """:func:`run_plain_block`'s flush: chunk samples ``k0 .. k1 - 1`` of lanes ``g0 ..
    g0 + ng - 1`` from the buffer (``buffered[j, i, k - k0]``) into ``rec[j, g0 + i, k]``,
    row by row, through the data pointers (any layout of rec)."""
    R = data_pointer(rec)
    S = data_pointer(buffered)
    L = buffered.shape[1]
    rec_k = rec.strides[2] // 8                # a row's samples rec_k elements apart
    for j in range(N_REC):
        for i in range(ng):
            r = j * L + i
            row = (j * rec.strides[0] + (g0 + i) * rec.strides[1]) // 8 + k0 * rec_k
            if rec_k == 1:                     # contiguous rows: a copy LLVM vectorises
                for t in range(k1 - k0):
                    R[np.uint64(row + t)] = S[np.uint64(r * _REC_STRIDE + t)]
            else:
                for t in range(k1 - k0):
                    R[np.uint64(row + t * rec_k)] = S[np.uint64(r * _REC_STRIDE + t)]


@njit(nogil=True, **_JIT)
def run_plain_block(p, lanes, b0, nb, df_hz, trace, hold_s, max_step_s, x, clock, ring, held,
                    coef, rec):
    """:func:`~dcffr.kernels.prescribed.run_one_lane` for lanes ``b0 .. b0 + nb - 1`` (lanes
    without a product controller, with an ideal meter): the same arguments, ``b0, nb`` in
    place of ``b``, and the same results as calling it for each lane from the same ``clock``
    (the states ``x``, ``ring``, ``held``, ``coef``, the record ``rec`` (N_REC, lanes, >= n)
    of those lanes; ``clock`` as each call leaves it). The lanes run in groups of
    :data:`GROUP_LANES` stepped together (SIMD over the lanes). The GIL is released."""
    run_blocks(p, lanes, b0, nb, df_hz, trace, hold_s, max_step_s, x, clock, ring, held,
               coef, rec)


@njit(nogil=True, **_JIT)
def run_blocks(p, lanes, b0, nb, df_hz, trace, hold_s, max_step_s, x, clock, ring, held, coef,
               sink):
    """:func:`run_plain_block` with any sink: each group's buffered record of at most
    :data:`REC_SAMPLES` samples goes to :func:`flush_buffer` ``(sink, …)`` in sample order
    (numba compiles the body once per type of sink: no branch per sample)."""
    c_sample = clock[C_SAMPLE]
    c_step = clock[C_STEP_S]
    for g0 in range(b0, b0 + nb, GROUP_LANES):
        clock[C_SAMPLE] = c_sample             # every group from the chunk's first clock
        clock[C_STEP_S] = c_step
        _run_group(_GROUP, p, lanes, g0, min(GROUP_LANES, b0 + nb - g0), df_hz, trace, hold_s,
                   max_step_s, x, clock, ring, held, coef, sink)
