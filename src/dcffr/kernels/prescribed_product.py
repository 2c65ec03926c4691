"""One product lane of the prescribed-frequency kernel with its states in registers.

:func:`~dcffr.kernels.prescribed.run_lanes` steps any lane (states in arrays, ``dc_eval``
two or three times per sub-step, the service requests through array rows). A lane with a
product controller (``strategy = "product"``) and an ideal meter takes
:func:`run_product_lane` instead: the same operations in the same order, so the same results
bit for bit (``tests/test_product_lanes.py``), with

* the lane's states, service requests and step timers as values (the requests and timers of
  the N_SLOTS service slots in two small arrays), its parameters contiguous;
* each slot's target computed once per evaluation of the model (:func:`_slot_targets`, the
  operations of :func:`~dcffr.kernels.datacenter.service_step`) and used by the sub-step
  decision and the request's advance (``_needs_substeps`` and ``_advance_services``
  recompute the same value from the same inputs);
* the evaluation at the start of a later sub-step reduced to what it is used for there (the
  deviation and the slots' targets: its derivatives and outputs are overwritten by the
  evaluation after the requests' advance before anything reads them);
* ``exp(-inv_tau h)`` of each slot computed when the step ``h`` changes, used where the
  request's exact solution (:func:`~dcffr.kernels.prescribed.rate_limited_lag`) is
  exponential over the whole sub-step (the same expression, so the same value).

The slot functions ``slot_*`` are the same operations per slot in select form with strided
rows, for the lane loops of :mod:`~dcffr.kernels.prescribed_product_block` (SIMD groups of
product lanes); the one lane keeps its branches (``_slot_targets``, ``_advance_slots``:
computed through the slot functions it ran ≈ 15 % slower, docs/kernels.md "Product lanes in
SIMD groups"). ``tests/test_product_block.py`` checks the two forms bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from .blocks import flush_tiny, lane, set_lane
from .common import FASTMATH
from .datacenter import (N_PARAMS, N_SLOTS, O_P_UPS, P_DELAY_STEPS,
                         P_SLOT0, P_TAU_MEAS, S_BACKLOG, S_E_BATT, S_FMEAS, S_P_COOL, S_P_UPS,
                         S_R_FAST, S_R_SCHED, S_SLOT0, SL_DEADBAND, SL_FULL, SL_HOLD_S,
                         SL_INV_TAU, SL_KNEE, SL_KNEE_FRACTION, SL_MW, SL_ON, SL_RATE_DOWN,
                         SL_RATE_UP, SL_REARM_S, SL_SIDE, SL_STEP, SL_TRIGGER, SLOT_SIZE,
                         battery_window, curve_fraction, dc_limit_window, dc_measured,
                         dc_response)
from .prescribed import (C_SAMPLE, C_STEP_S, N_COEF, O_DEFER_MWH, O_UPS_MEAN,
                         PRODUCT_STEP_FRACTION, _lane_row, battery_step, lag_step,
                         product_step_s, rate_limited_lag, step_coefficients, store_site_states,
                         substep_count)

_JIT = dict(cache=True, error_model="numpy", fastmath=FASTMATH)
_INLINE = dict(inline="always", **_JIT)


@intrinsic
def _times_reciprocal(typingctx, x, y):
    """``x * (1 / y)`` as two operations: run_lanes' mean UPS power, whose division by the
    hold in a loop over the lanes LLVM turns into a product by the hoisted reciprocal (arcp).
    The reciprocal passes an empty inline assembly statement, which LLVM cannot see through
    (else the fast-math code generator folds the two back into one division)."""
    if not (isinstance(x, types.Float) and isinstance(y, types.Float)):
        return None
    sig = types.float64(types.float64, types.float64)

    def codegen(context, builder, signature, args):
        recip = builder.fdiv(context.get_constant(types.float64, 1.0), args[1])
        fnty = ir.FunctionType(ir.DoubleType(), [ir.DoubleType()])
        recip = builder.asm(fnty, "", "=x,0", [recip], side_effect=False)
        return builder.fmul(args[0], recip)

    return sig, codegen


def _opaque(builder, value):
    """``value`` (a double) through an empty inline assembly statement: LLVM cannot see
    what it is (no folding of the operations around it)."""
    fnty = ir.FunctionType(ir.DoubleType(), [ir.DoubleType()])
    return builder.asm(fnty, "", "=x,0", [value], side_effect=False)


@intrinsic
def opaque_reciprocal(typingctx, y):
    """``1 / y`` as :func:`_times_reciprocal` makes it, for a caller that multiplies many
    values by it (the same products, so the same bits)."""
    if not isinstance(y, types.Float):
        return None
    sig = types.float64(types.float64)

    def codegen(context, builder, signature, args):
        return _opaque(builder, builder.fdiv(context.get_constant(types.float64, 1.0),
                                             args[0]))

    return sig, codegen


@njit(**_INLINE)
def slot_fraction(pt, so, L, b, df):
    """The signed curve fraction at the deviation ``df`` [Hz] of lane b's service slot at
    rows ``so``: ``curve_fraction`` of the slot's curve rows with its two piecewise-linear
    segments' divisions made one (the operands of the segment ``df`` is on, so the same
    value; the curve in a lane loop is then one vector division instead of two). The one
    lane (:func:`run_product_lane`) calls ``curve_fraction`` itself (its branches are
    cheaper there); the two agree bit for bit (``tests/test_product_block.py``)."""
    step = lane(pt, so + SL_STEP, L, b)
    side = lane(pt, so + SL_SIDE, L, b)
    deadband = lane(pt, so + SL_DEADBAND, L, b)
    knee = lane(pt, so + SL_KNEE, L, b)
    knee_fraction = lane(pt, so + SL_KNEE_FRACTION, L, b)
    full = lane(pt, so + SL_FULL, L, b)
    hit = (df <= lane(pt, so + SL_TRIGGER, L, b)) if side > 0.0 else \
        (df >= lane(pt, so + SL_TRIGGER, L, b))
    a = -df if side > 0.0 else (df if side < 0.0 else abs(df))
    lower = a < knee
    q = (knee_fraction * (a - deadband) if lower else (1.0 - knee_fraction) * (a - knee)) / (
        (knee - deadband) if lower else (full - knee))
    frac = 0.0 if a <= deadband else (q if lower else (knee_fraction + q if a < full else 1.0))
    sgn = 1.0 if side > 0.0 else (-1.0 if side < 0.0 else (-1.0 if df > 0.0 else 1.0))
    return (((1.0 if side > 0.0 else -1.0) if hit else 0.0) if step == 1.0 else sgn * frac)


@njit(**_INLINE)
def slot_target(pt, so, L, b, frac, timer):
    """(target [MW], the step timer runs) of lane b's slot at rows ``so`` with the curve
    fraction ``frac`` and the step timer ``timer`` [s] (service_step's operations; selects
    only, so that a lane loop around it vectorises)."""
    mw = lane(pt, so + SL_MW, L, b)
    side = lane(pt, so + SL_SIDE, L, b)
    is_step = lane(pt, so + SL_STEP, L, b) == 1.0
    running = is_step & ((frac != 0.0) | (timer > 0.0))
    holding = running & (timer < lane(pt, so + SL_HOLD_S, L, b))
    target = ((1.0 if side > 0.0 else -1.0) * mw if holding else 0.0) if is_step \
        else mw * frac
    return target, running


@njit(**_INLINE)
def slot_needs_substeps(pt, so, L, b, c, y, running, timer, h_total):
    """Whether lane b's slot at rows ``so`` (target ``c``, request ``y`` [MW], timer
    ``timer`` [s], running or not) asks for product sub-steps over a sample of ``h_total``
    [s] (``kernels.prescribed._needs_substeps`` for one slot)."""
    hold = lane(pt, so + SL_HOLD_S, L, b)
    far = abs(c - y) > PRODUCT_STEP_FRACTION * lane(pt, so + SL_MW, L, b)
    return far | (running & (timer < hold) & (timer + h_total > hold))


@njit(**_INLINE)
def slot_bands(pt, so, L, b):
    """The exponential band [MW] of lane b's slot at rows ``so`` while its request grows and
    while it shrinks: its up and down ramp rates over its inverse time constant
    (:func:`rate_limited_lag`'s ``r / inv_tau``; constants of the lane)."""
    inv_tau = lane(pt, so + SL_INV_TAU, L, b)
    return lane(pt, so + SL_RATE_UP, L, b) / inv_tau, lane(pt, so + SL_RATE_DOWN, L, b) / inv_tau


@njit(**_INLINE)
def slot_exponential(pt, so, L, b, y, c, timer, h, exp_h, band_up, band_down):
    """The request ``y`` [MW] of lane b's slot at rows ``so`` after a sub-step of ``h`` [s]
    towards the target ``c`` [MW] where that is :func:`rate_limited_lag`'s first pass alone
    (exponential over the whole sub-step within the band, no sign reversal, no hold ending;
    ``exp_h = exp(-inv_tau h)``, the bands :func:`slot_bands`). Returns (the request, whether
    it is final, the time to the hold's end ``t_full`` [s]); where not final,
    :func:`slot_rest` gives it. Selects only."""
    t_full = lane(pt, so + SL_HOLD_S, L, b) - timer \
        if ((c != 0.0) & (lane(pt, so + SL_STEP, L, b) == 1.0)) else h
    gap = c - y
    grow = abs(c) > abs(y)
    band = band_up if grow else band_down
    exponential = (gap != 0.0) & (abs(gap) <= band * (1.0 + 1e-12)) & (grow | (y * c >= 0.0))
    final = (not (t_full < h)) & (exponential | (gap == 0.0))
    return (c - gap * exp_h if exponential else y), final, t_full


@njit(**_JIT)
def slot_rest(pt, so, L, b, y, c, t_full, h, exp_h):
    """The request [MW] after the sub-step of ``h`` [s] where :func:`slot_exponential` is
    not final: a step product's hold ending after ``t_full`` [s] (full target, then 0), else
    :func:`rate_limited_lag` from ``y`` towards ``c`` [MW] (``exp_h = exp(-inv_tau h)``)."""
    inv_tau = lane(pt, so + SL_INV_TAU, L, b)
    up = lane(pt, so + SL_RATE_UP, L, b)
    down = lane(pt, so + SL_RATE_DOWN, L, b)
    if t_full < h:
        y = rate_limited_lag(y, c, inv_tau, up, down, t_full, math.exp(-inv_tau * t_full))
        return rate_limited_lag(y, 0.0, inv_tau, up, down, h - t_full,
                                math.exp(-inv_tau * (h - t_full)))
    return rate_limited_lag(y, c, inv_tau, up, down, h, exp_h)


@njit(**_INLINE)
def _slot_targets(pt, on, df, ys, ts, cs, runs, fr, fresh):
    """The service slots at the deviation ``df`` [Hz]: each slot's target [MW] into ``cs``
    and whether its step timer runs into ``runs`` (service_step's operations); returns the
    summed request [MW] and whether any target is non-zero (dc_eval's request, required).
    The curves' fractions at ``df`` go into ``fr`` (``fresh``), or are read from it (the
    same ``df`` as the call that wrote them)."""
    request = 0.0
    required = False
    for k in range(N_SLOTS):
        if on[k]:
            so = P_SLOT0 + k * SLOT_SIZE
            mw = pt[so + SL_MW]
            step = pt[so + SL_STEP]
            side = pt[so + SL_SIDE]
            if fresh:
                fr[k] = curve_fraction(df, step, side, pt[so + SL_DEADBAND], pt[so + SL_KNEE],
                                       pt[so + SL_KNEE_FRACTION], pt[so + SL_FULL],
                                       pt[so + SL_TRIGGER])
            frac = fr[k]
            is_step = step == 1.0
            timer = ts[k]
            running = is_step & ((frac != 0.0) | (timer > 0.0))
            holding = running & (timer < pt[so + SL_HOLD_S])
            target = ((1.0 if side > 0.0 else -1.0) * mw if holding else 0.0) if is_step \
                else mw * frac
            cs[k] = target
            runs[k] = running
            request += ys[k]
            required = required | (target != 0.0)
    return request, required


@njit(**_INLINE)
def _advance_slots(pt, on, ys, ts, cs, runs, exp_h, h):
    """``_advance_services`` of the lane's slots over a sub-step of ``h`` [s] from the
    targets ``cs`` and timer flags ``runs`` of the evaluation before it."""
    for k in range(N_SLOTS):
        if on[k]:
            so = P_SLOT0 + k * SLOT_SIZE
            y = ys[k]
            timer = ts[k]
            inv_tau = pt[so + SL_INV_TAU]
            up = pt[so + SL_RATE_UP]
            down = pt[so + SL_RATE_DOWN]
            c = cs[k]
            hold = pt[so + SL_HOLD_S]
            t_full = hold - timer if (c != 0.0 and pt[so + SL_STEP] == 1.0) else h
            if t_full < h:
                y = rate_limited_lag(y, c, inv_tau, up, down, t_full,
                                     math.exp(-inv_tau * t_full))
                y = rate_limited_lag(y, 0.0, inv_tau, up, down, h - t_full,
                                     math.exp(-inv_tau * (h - t_full)))
            else:
                # rate_limited_lag's first pass, inline: where the request is within the
                # exponential band and does not reverse its sign, exponential to the end
                gap = c - y
                grow = abs(c) > abs(y)
                band = (up if grow else down) / inv_tau
                if gap != 0.0 and abs(gap) <= band * (1.0 + 1e-12) and (grow or y * c >= 0.0):
                    y = c - gap * exp_h[k]
                elif gap != 0.0:
                    y = rate_limited_lag(y, c, inv_tau, up, down, h, exp_h[k])
            ys[k] = y
            ts[k] = timer + h if runs[k] else timer


@njit(**_INLINE)
def _needs_substeps(pt, on, ys, ts, cs, runs, h_total):
    """``kernels.prescribed._needs_substeps`` from the slots' targets and timer flags."""
    fine = False
    for k in range(N_SLOTS):
        if on[k]:
            so = P_SLOT0 + k * SLOT_SIZE
            fine = fine or abs(cs[k] - ys[k]) > PRODUCT_STEP_FRACTION * pt[so + SL_MW]
            hold = pt[so + SL_HOLD_S]
            timer = ts[k]
            fine = fine or (runs[k] and timer < hold and timer + h_total > hold)
    return fine


@njit(nogil=True, **_JIT)
def run_product_lane(p, lanes, b, df_hz, trace, hold_s, max_step_s, x, clock, ring, held,
                     coef, rec):
    """:func:`~dcffr.kernels.prescribed.run_lanes` for lane ``b`` alone, a lane with a
    product controller and an ideal meter (the arguments of
    :func:`~dcffr.kernels.prescribed.run_one_lane`; ``clock`` this lane's): the same states,
    record (N_REC, lanes, >= n), clock, ring, held input and step coefficients."""
    L = lanes
    pt = _lane_row(p, N_PARAMS, L, b)
    e_lo, e_hi = battery_window(pt, 0, 1, 0)
    on = np.zeros(N_SLOTS, dtype=np.bool_)
    ys = np.zeros(N_SLOTS)                     # the slots' requests [MW]
    ts = np.zeros(N_SLOTS)                     # their step timers [s]
    cs = np.zeros(N_SLOTS)                     # their targets at the last evaluation [MW]
    runs = np.zeros(N_SLOTS, dtype=np.bool_)   # their timers run (the last evaluation)
    fr = np.zeros(N_SLOTS)                     # their curves' fractions at the deviation
    exp_h = np.zeros(N_SLOTS)                  # exp(-inv_tau h) at the step h of coef
    rearm = np.zeros(N_SLOTS)
    for k in range(N_SLOTS):
        so = P_SLOT0 + k * SLOT_SIZE
        on[k] = pt[so + SL_ON] > 0.0
        ys[k] = lane(x, S_SLOT0 + 2 * k, L, b)
        ts[k] = lane(x, S_SLOT0 + 2 * k + 1, L, b)
        rearm[k] = pt[so + SL_REARM_S]
    h_product = product_step_s(pt, 1, 0)
    services = h_product < math.inf
    f_meas = lane(x, S_FMEAS, L, b)
    r_fast = lane(x, S_R_FAST, L, b)
    r_sched = lane(x, S_R_SCHED, L, b)
    x_ups = lane(x, S_P_UPS, L, b)
    x_cool = lane(x, S_P_COOL, L, b)
    e_batt = lane(x, S_E_BATT, L, b)
    backlog = lane(x, S_BACKLOG, L, b)
    held_hz = held[b]
    sample = int(clock[C_SAMPLE])
    dd = int(pt[P_DELAY_STEPS])
    filtered = pt[P_TAU_MEAS] > 0.0
    row = trace[b]
    n = hold_s.shape[0]
    # the coefficients are recomputed at the chunk's first step: the clock is shared by the
    # lanes of a call (prescribed_run keeps the first block's), coef is this lane's
    h_coef = math.nan
    ct = _lane_row(coef, N_COEF, L, b)
    for k in range(n):
        raw = df_hz[row, k]
        if dd > 0:
            ring[b, sample % (dd + 1)] = f_meas if filtered else raw
            held_hz = ring[b, (sample + 1) % (dd + 1)] if sample >= dd else 0.0
        sample += 1
        # the sample's evaluation (recorded)
        d_meas, df = dc_measured(f_meas, raw, held_hz, pt, 0, 1, 0)
        request, required = _slot_targets(pt, on, df, ys, ts, cs, runs, fr, True)
        (d_fast, d_sched, d_cool, d_ups, d_e, d_backlog, p_dc, p_it, p_cool, p_ups, soc,
         command, active, r_it) = dc_response(df, r_fast, r_sched, x_ups, x_cool, e_batt,
                                              backlog, request, required, pt, 0, 1, 0, True)
        rec[0, b, k] = p_dc
        rec[1, b, k] = p_it
        rec[2, b, k] = p_cool
        rec[3, b, k] = p_ups
        rec[4, b, k] = soc
        rec[5, b, k] = backlog
        rec[6, b, k] = command
        rec[7, b, k] = active
        rec[8, b, k] = df
        rec[9, b, k] = r_it
        h_total = hold_s[k]
        m = substep_count(h_total, max_step_s)
        if services and h_total > 0.0:
            if _needs_substeps(pt, on, ys, ts, cs, runs, h_total):
                m = max(m, int(math.ceil(h_total / h_product - 1e-9)))
        h = h_total / m
        if h != h_coef:
            step_coefficients(p, coef, L, b, h)
            ct = _lane_row(coef, N_COEF, L, b)
            for j in range(N_SLOTS):
                exp_h[j] = math.exp(-pt[P_SLOT0 + j * SLOT_SIZE + SL_INV_TAU] * h) \
                    if on[j] else 0.0
            h_coef = h
        ups_e = 0.0
        defer_e = 0.0
        for sub in range(m):
            if sub > 0:                        # the deviation and the slots' targets
                d_meas, df = dc_measured(f_meas, raw, held_hz, pt, 0, 1, 0)
                request, required = _slot_targets(pt, on, df, ys, ts, cs, runs, fr, True)
            if h_total <= 0.0:
                break
            if services:
                # the requests first, then the rest of the site follows them (run_lanes)
                _advance_slots(pt, on, ys, ts, cs, runs, exp_h, h)
                request, required = _slot_targets(pt, on, df, ys, ts, cs, runs, fr, False)
                (d_fast, d_sched, d_cool, d_ups, d_e, d_backlog, p_dc, p_it, p_cool, p_ups,
                 soc, command, active, r_it) = dc_response(
                    df, r_fast, r_sched, x_ups, x_cool, e_batt, backlog, request, required,
                    pt, 0, 1, 0, True)
            elif sub > 0:
                (d_fast, d_sched, d_cool, d_ups, d_e, d_backlog, p_dc, p_it, p_cool, p_ups,
                 soc, command, active, r_it) = dc_response(
                    df, r_fast, r_sched, x_ups, x_cool, e_batt, backlog, request, required,
                    pt, 0, 1, 0, True)
            u0 = x_ups
            f_meas, r_fast, r_sched, x_ups, x_cool, backlog, total, dq = lag_step(
                f_meas, r_fast, r_sched, x_ups, x_cool, backlog, d_meas, d_fast, d_sched,
                d_cool, d_ups, active, pt, ct, 1, 0, h)
            ups_e += total
            defer_e += dq
            e_batt = battery_step(e_batt, u0, d_ups, x_ups, total, pt, 1, 0)
            f_meas, r_fast, r_sched, x_ups, x_cool, e_batt, backlog = dc_limit_window(
                f_meas, r_fast, r_sched, x_ups, x_cool, e_batt, backlog, e_lo, e_hi, True,
                pt, 0, 1, 0)
            for j in range(N_SLOTS):           # dc_limit: the re-arm and the flush
                ts[j] = 0.0 if ts[j] >= rearm[j] else ts[j]
                ys[j] = flush_tiny(ys[j])
        rec[O_UPS_MEAN, b, k] = _times_reciprocal(ups_e, h_total) if h_total > 0.0 else \
            rec[O_P_UPS, b, k]
        rec[O_DEFER_MWH, b, k] = defer_e
    store_site_states(x, L, b, f_meas, r_fast, r_sched, x_ups, x_cool, e_batt, backlog)
    for k in range(N_SLOTS):
        set_lane(x, S_SLOT0 + 2 * k, L, b, ys[k])
        set_lane(x, S_SLOT0 + 2 * k + 1, L, b, ts[k])
    held[b] = held_hz
    clock[C_SAMPLE] = float(sample)
    if n > 0:
        clock[C_STEP_S] = h_coef
