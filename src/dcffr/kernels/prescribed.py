"""Open-loop data centers driven by a prescribed frequency (the replay and the prescribed grid).

The frequency is an input, not a state: every lane is one data center (a site variant, or one
data center of a scenario) with its own packed parameter row (layout of
:mod:`dcffr.kernels.datacenter`: entry ``j`` of lane ``b`` is ``a[j * lanes + b]``). The model
is :func:`~dcffr.kernels.datacenter.dc_eval`, the same as the grid kernels'.

Discretisation (exponential integration, ``docs/replay.md``): sample ``k`` holds the controller
input ``df_hz[trace[b], k]`` for ``hold_s[k]`` seconds (0: the state is carried unchanged, e.g.
across a gap), cut into equal sub-steps of at most ``max_step_s``. On each sub-step of length
``h``, dc_eval gives each first-order lag its derivative ``dx = a (c - x)`` with ``a`` the
lag's inverse time constant (a packed parameter); with the target ``c`` held over the step the
exact solution is ``x(t) = x + dx * phi(a, t)``, ``phi(a, t) = (1 - exp(-a t)) / a``. The
battery energy and the work queue integrate the exponential trajectories of the UPS power and
of the IT reduction exactly (``psi(a, t) = integral of phi``), the UPS discharge and charge
parts each with its efficiency (split at the zero crossing). Targets that depend on other
moving states (the scheduler handing over the UPS share, cooling following IT, catch-up
following the queue, a filtered measurement feeding the droop) and the SOC-dependent limits
are held at their values at the start of the sub-step and switch only at its end.

The controller delay is a ring buffer of samples (``P_DELAY_STEPS``, the delay rounded to the
sampling interval by the caller's packing), as in the grid kernels.

Product controllers (``strategy = "product"``): each service request is advanced first by its
exact solution for the held input (:func:`rate_limited_lag`; a step product's timer by ``h``,
its hold end splitting the sub-step), then dc_eval is called again so that the rest of the site
follows the request at the end of the sub-step. A sample is cut into product sub-steps
(:func:`product_step_s`) while a request is more than PRODUCT_STEP_FRACTION of its contracted
MW from its target or a step product's hold ends within it (docs/replay.md).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .datacenter import (FASTMATH, N_OUT, N_PARAMS, N_SLOTS, N_STATES, O_ACTIVE,
                         O_F_MEAS, O_P_UPS, P_DELAY_STEPS, P_ETA_CH,
                         P_INV_ETA_DIS, P_INV_TAU_IT, P_INV_TAU_COOL, P_INV_TAU_MEAS,
                         P_INV_TAU_RESTORE, P_INV_TAU_SCHED, P_INV_TAU_UPS, P_SLOT0, P_STRATEGY,
                         P_TAU_MEAS,
                         S_BACKLOG, S_E_BATT, S_FMEAS, S_P_COOL, S_P_UPS, S_R_FAST, S_R_SCHED,
                         S_SLOT0, SL_DEADBAND, SL_FULL, SL_HOLD_S, SL_INV_TAU, SL_KNEE,
                         SL_KNEE_FRACTION, SL_MW, SL_ON, SL_RATE_DOWN, SL_RATE_UP, SL_SIDE,
                         SL_STEP, SL_TRIGGER, SLOT_SIZE, curve_fraction, dc_clamp, dc_eval,
                         battery_window, dc_limit_window, dc_measured, dc_response,
                         dc_initial_state, measured_hz, P_MEAS0)
from .blocks import FLUSH_BELOW, lane, set_lane
from .measurement import MS_HOLD, meas_sample, meas_value, meas_width
from .metrics import (D_SIZE, G_HEADER, dc_metrics_init, dc_metrics_update, grid_metrics_init,
                      grid_metrics_update, write_scenario_metrics)

#: rows of the per-sample record: the N_OUT outputs of dc_eval at the sample, then
O_UPS_MEAN = N_OUT            #: mean UPS terminal power over the sample's hold [MW]
O_DEFER_MWH = N_OUT + 1       #: change of the work queue over the hold (< 0: caught up) [MWh]
N_REC = N_OUT + 2
#: carried-state slots of ``clock`` (besides x, ring, held)
C_SAMPLE, C_STEP_S = range(2)
N_CLOCK = 2
_RATES = (P_INV_TAU_MEAS, P_INV_TAU_IT, P_INV_TAU_RESTORE, P_INV_TAU_SCHED, P_INV_TAU_UPS,
          P_INV_TAU_COOL)
N_RATES = 6
N_COEF = 2 * N_RATES   #: rows of ``coef``: phi and psi of each rate
_SERIES_BELOW = 1e-3   # a*h below this: phi and psi from their Taylor series (no cancellation)
#: product sub-steps (docs/replay.md): a service's request moves at most this fraction of its
#: contracted MW per sub-step, and a sample is sub-stepped so while any request is farther than
#: this fraction from its target (or a step product's hold ends within the sample)
PRODUCT_STEP_FRACTION = 0.01
_STRATEGY_PRODUCT = 3.0
#: samples of the record buffered per lane block before they are written out: the record's
#: rows are far apart in memory, writing each sample into all of them at once thrashes the TLB
REC_BLOCK = 64


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def _phi_psi(a, h):
    """(phi, psi) = (integral_0^h e^{-a s} ds, integral_0^h phi(a, t) dt) [s, s^2]; a >= 0."""
    z = a * h
    if z < _SERIES_BELOW:
        return (h * (1.0 - z / 2.0 + z * z / 6.0 - z * z * z / 24.0),
                h * h * (0.5 - z / 6.0 + z * z / 24.0 - z * z * z / 120.0))
    em1 = math.expm1(-z)
    return -em1 / a, (z + em1) / (a * a)


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def rate_limited_lag(y, c, inv_tau, rate_up, rate_down, h, exp_h):
    """Exact value after ``h`` [s] of ``dy/dt = clip((c - y) inv_tau, -r, r)`` for a held
    target ``c``, ``r = rate_up`` while ``|c| > |y|``, else ``rate_down`` [unit/s]: linear at the
    rate until ``|c - y| = r / inv_tau``, then exponential; the rate switches where ``y``
    passes ``-c`` (a request reversing its sign). A service request of
    :func:`dcffr.kernels.datacenter.service_step`. ``exp_h = exp(-inv_tau h)``, given by the
    caller (a constant of the step where it is the same for many calls)."""
    t = h
    passed = False                        # beyond -c: |c| > |y| from here on
    for _ in range(8):                    # at most: linear, switch, linear, exponential
        gap = c - y
        if t <= 0.0 or gap == 0.0:
            break
        up = passed or abs(c) > abs(y)
        r = rate_up if up else rate_down
        s = 1.0 if gap > 0.0 else -1.0
        # distance to the rate switch at y = -c (only while |y| > |c| on the far side of 0)
        d_switch = abs(y + c) if ((not up) and y * c < 0.0) else math.inf
        band = r / inv_tau
        if abs(gap) > band * (1.0 + 1e-12):   # linear phase (to rounding: then exponential)
            d = min(abs(gap) - band, d_switch)
            if d >= r * t:
                return y + s * r * t
            y = -c if d == d_switch else y + s * d
            passed = passed or d == d_switch
            t -= d / r
        else:                             # exponential phase: y = c - gap e^{-inv_tau t}
            if d_switch < math.inf:
                t_switch = math.log(abs(gap) / abs(2.0 * c)) / inv_tau
                if t_switch < t:
                    y = -c
                    passed = True
                    t -= t_switch
                    continue
            return c - gap * (exp_h if t == h else math.exp(-inv_tau * t))
    return y


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _service_target(p, so, lanes, b, df_hz, timer, running):
    """Target [MW] of the service slot at row ``so`` for the controller input ``df_hz`` [Hz]:
    the curve, or a step product's full contracted MW while its timer is below the hold time
    (the latch of :func:`~dcffr.kernels.datacenter.service_step`; ``running`` is its timer's
    derivative from dc_eval)."""
    mw = p[(so + SL_MW) * lanes + b]
    if p[(so + SL_STEP) * lanes + b] == 1.0:
        side = 1.0 if p[(so + SL_SIDE) * lanes + b] > 0.0 else -1.0
        return side * mw if (running and timer < p[(so + SL_HOLD_S) * lanes + b]) else 0.0
    return mw * curve_fraction(df_hz, 0.0, p[(so + SL_SIDE) * lanes + b],
                               p[(so + SL_DEADBAND) * lanes + b], p[(so + SL_KNEE) * lanes + b],
                               p[(so + SL_KNEE_FRACTION) * lanes + b],
                               p[(so + SL_FULL) * lanes + b], p[(so + SL_TRIGGER) * lanes + b])


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _needs_substeps(p, x, dx, out, lanes, b, h_total):
    """Whether lane b's sample of ``h_total`` [s] needs product sub-steps: a service request
    farther than PRODUCT_STEP_FRACTION of its contracted MW from its target, or a step
    product's hold ending within the sample."""
    for k in range(N_SLOTS):
        so = P_SLOT0 + k * SLOT_SIZE
        if p[(so + SL_ON) * lanes + b] > 0.0:
            y = x[(S_SLOT0 + 2 * k) * lanes + b]
            timer = x[(S_SLOT0 + 2 * k + 1) * lanes + b]
            running = dx[(S_SLOT0 + 2 * k + 1) * lanes + b] > 0.5
            c = _service_target(p, so, lanes, b, out[O_F_MEAS * lanes + b], timer, running)
            if abs(c - y) > PRODUCT_STEP_FRACTION * p[(so + SL_MW) * lanes + b]:
                return True
            hold = p[(so + SL_HOLD_S) * lanes + b]
            if running and timer < hold and timer + h_total > hold:
                return True
    return False


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def substep_count(h_total, max_step_s):
    """Equal sub-steps of a sample held ``h_total`` [s], each at most ``max_step_s`` [s]
    (1 for a zero hold; a hold within 1e-9 of a multiple of the step takes that many)."""
    return max(1, int(math.ceil(h_total / max_step_s - 1e-9))) if h_total > 0.0 else 1


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def product_step_s(p, lanes, b):
    """Lane b's product sub-step [s]: PRODUCT_STEP_FRACTION of a contracted MW over the fastest
    ramp rate (up or down) of its services; inf without services."""
    h = math.inf
    if p[P_STRATEGY * lanes + b] == _STRATEGY_PRODUCT:
        for k in range(N_SLOTS):
            so = P_SLOT0 + k * SLOT_SIZE
            if p[(so + SL_ON) * lanes + b] > 0.0:
                rate = max(p[(so + SL_RATE_UP) * lanes + b], p[(so + SL_RATE_DOWN) * lanes + b])
                h = min(h, PRODUCT_STEP_FRACTION * p[(so + SL_MW) * lanes + b] / rate)
    return h


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _advance_services(p, x, dx, out, lanes, b, h):
    """Advance lane b's service requests and step timers over a sub-step of ``h`` [s],
    exactly for the controller input held over it; a step product's hold that ends within the
    sub-step splits it (full target, then 0). The re-arm (timer reset) is dc_clamp's."""
    df = out[O_F_MEAS * lanes + b]
    for k in range(N_SLOTS):
        so = P_SLOT0 + k * SLOT_SIZE
        if p[(so + SL_ON) * lanes + b] > 0.0:
            iy = (S_SLOT0 + 2 * k) * lanes + b
            it = (S_SLOT0 + 2 * k + 1) * lanes + b
            y = x[iy]
            timer = x[it]
            running = dx[it] > 0.5
            inv_tau = p[(so + SL_INV_TAU) * lanes + b]
            up = p[(so + SL_RATE_UP) * lanes + b]
            down = p[(so + SL_RATE_DOWN) * lanes + b]
            c = _service_target(p, so, lanes, b, df, timer, running)
            hold = p[(so + SL_HOLD_S) * lanes + b]
            t_full = hold - timer if (c != 0.0 and p[(so + SL_STEP) * lanes + b] == 1.0) \
                else h
            if t_full < h:                # the hold ends within the sub-step
                y = rate_limited_lag(y, c, inv_tau, up, down, t_full,
                                     math.exp(-inv_tau * t_full))
                y = rate_limited_lag(y, 0.0, inv_tau, up, down, h - t_full,
                                     math.exp(-inv_tau * (h - t_full)))
            else:
                y = rate_limited_lag(y, c, inv_tau, up, down, h, math.exp(-inv_tau * h))
            x[iy] = y
            x[it] = timer + h if running else timer


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def lag_step(f_meas, r_fast, r_sched, x_ups, x_cool, backlog, d_meas, d_fast, d_sched, d_cool,
             d_ups, active, p, coef, L, b, h):
    """One (sub-)step of ``h`` [s] of lane b's lags, exact for targets held over it: each
    ``x + dx * phi`` (``coef``: phi and psi of the N_RATES rates at ``h``, row ``2 r`` and
    ``2 r + 1``). The IT fast loop runs at tau_it while a coordinated or product controller is
    ``active`` (dc_eval's fast_on), else at restore_tau. The work queue integrates the two IT
    reduction lags exactly (never below empty: catch-up beyond the queue is not counted as work
    done). Returns the states (measurement [Hz], fast and scheduled IT reduction, UPS and
    cooling power [MW], queue [MWh]), the integral of the UPS power [MW s] and the change of
    the queue [MWh]."""
    strategy = lane(p, P_STRATEGY, L, b)
    fast = ((strategy == 2.0) | (strategy == _STRATEGY_PRODUCT)) & (active > 0.5)
    # both rows loaded, then the values selected: a select of two rows would be one load from
    # a selected address (a gather), which keeps prescribed_block's lane loops scalar
    ph_on, ph_off = lane(coef, 2, L, b), lane(coef, 4, L, b)
    ps_on, ps_off = lane(coef, 3, L, b), lane(coef, 5, L, b)
    ph_fast = ph_on if fast else ph_off
    ps_fast = ps_on if fast else ps_off
    total = x_ups * h + d_ups * lane(coef, 9, L, b)
    q = (r_fast * h + d_fast * ps_fast + r_sched * h + d_sched * lane(coef, 7, L, b)) * (
        1.0 / 3600.0)
    q1 = max(backlog + q, 0.0)
    return (f_meas + d_meas * lane(coef, 0, L, b), r_fast + d_fast * ph_fast,
            r_sched + d_sched * lane(coef, 6, L, b), x_ups + d_ups * lane(coef, 8, L, b),
            x_cool + d_cool * lane(coef, 10, L, b), q1, total, q1 - backlog)


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def battery_step(e_batt, u0, du, u1, total, p, L, b):
    """Lane b's battery energy [MWh] after a (sub-)step in which the UPS power went
    exponentially from ``u0`` to ``u1`` [MW] (derivative ``du`` [MW/s] at the start, integral
    ``total`` [MW s]): discharge divided by eta_dis, charge times eta_ch, split at the zero
    crossing if there is one."""
    if u0 * u1 < 0.0:                                 # zero crossing at t_zero
        a_ups = lane(p, P_INV_TAU_UPS, L, b)
        t_zero = -math.log1p(a_ups * u0 / du) / a_ups
        ph0, ps0 = _phi_psi(a_ups, t_zero)
        first = u0 * t_zero + du * ps0
        dis = first if u0 > 0.0 else total - first
        chg = dis - total
    else:
        dis = max(total, 0.0)
        chg = max(-total, 0.0)
    return e_batt - (dis * lane(p, P_INV_ETA_DIS, L, b) - chg * lane(p, P_ETA_CH, L, b)) * (
        1.0 / 3600.0)


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def prescribed_init(p, lanes, x, clock, ring, held):
    """Initial (steady pre-event) state of every lane; clears the delay ring and the clock."""
    for b in range(lanes):
        dc_initial_state(x, 0, p, 0, lanes, b)
        held[b] = 0.0
    ring[:, :] = 0.0
    clock[C_SAMPLE] = 0.0
    clock[C_STEP_S] = -1.0


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def lane_blocks(p, lanes, threads, ideal):
    """Lanes stepped together in one thread (SIMD over the lanes of a block): contiguous runs
    of lanes without a product controller, cut into blocks of at most ceil(plain lanes /
    ``threads``); likewise contiguous runs of product lanes with an ideal meter (``ideal[b]``;
    prescribed_product_block steps each lane with its own sub-steps); and each other product
    lane in a block of its own (its sub-steps would otherwise be imposed on its block mates).
    Returns the block starts, ``starts[-1] = lanes``."""
    kinds = np.empty(lanes, dtype=np.int64)   # 0 plain, 1 product and ideal meter, 2 product
    count = np.zeros(2, dtype=np.int64)
    for b in range(lanes):
        product = p[P_STRATEGY * lanes + b] == _STRATEGY_PRODUCT
        kinds[b] = (1 if ideal[b] else 2) if product else 0
        if kinds[b] < 2:
            count[kinds[b]] += 1
    starts = np.empty(lanes + 1, dtype=np.int64)
    n = 0
    run = 0                                   # lanes in the open block
    for b in range(lanes):
        kind = kinds[b]
        size = max(1, -(-count[kind] // max(threads, 1))) if kind < 2 else 1
        if run == 0 or run == size or kind != kinds[b - 1]:
            starts[n] = b
            n += 1
            run = 0
        run += 1
    starts[n] = lanes
    return starts[:n + 1].copy()


@njit(cache=True, parallel=True, error_model="numpy", fastmath=FASTMATH)
def prescribed_run(p, lanes, df_hz, trace, hold_s, max_step_s, x, clock, ring, held, coef, rec,
                   mst, mring, starts, fast, product):
    """Step all lanes through the samples of ``df_hz`` ((n_traces, n) deviations [Hz], lane b
    reads row ``trace[b]``) held for ``hold_s`` [s] each; write ``rec`` (N_REC, lanes, n).

    ``x`` (N_STATES * lanes), ``clock`` (N_CLOCK), ``ring`` (lanes, max delay + 1), ``held``
    (lanes), ``coef`` (2 * N_RATES * lanes: phi and psi at the cached step) and the
    measurement's ``mst`` (lanes, N_MEAS_STATES), ``mring`` (lanes, 2, width) carry the state
    from one call to the next, so that consecutive chunks give the result of one pass.

    The lanes are independent: they run in blocks of lanes ``starts[c]..starts[c + 1] - 1``
    (:func:`lane_blocks`), a thread per block, each block's whole time loop in
    :func:`run_lanes` with the lane loop innermost (SIMD) — or, where ``fast[c]`` (no lane
    of the block has a product controller or a meter model), in
    :func:`~dcffr.kernels.prescribed_block.run_plain_block` (the results of
    :func:`run_one_lane` lane by lane, the lanes in SIMD groups), where ``product[c]`` (lanes
    with a product controller and an ideal meter) in
    :func:`~dcffr.kernels.prescribed_product.run_product_lane` (one lane) or
    :func:`~dcffr.kernels.prescribed_product_block.run_product_block` (several, in SIMD
    groups, every slot stepped; both run_lanes' results).

    The clock's step of the coefficients is the first block's: blocks of other kinds may end
    a chunk at another sub-step, so where the kinds are mixed every block recomputes its
    coefficients at its first step (they depend on the step alone: the same values).
    """
    n_blocks = starts.size - 1
    clocks = np.zeros((n_blocks, N_CLOCK))
    mixed = False
    for c in range(n_blocks):
        mixed = mixed or not fast[c]
    for c in prange(n_blocks):
        lo = starts[c]
        hi = starts[c + 1]
        m = hi - lo
        if fast[c]:                            # the lanes in SIMD groups, in place
            clocks[c, :] = clock
            if mixed:
                clocks[c, C_STEP_S] = -1.0
            run_plain_block(p, lanes, lo, m, df_hz, trace, hold_s, max_step_s, x, clocks[c],
                            ring, held, coef, rec)
            continue
        if product[c]:                         # product lanes with ideal meters
            clocks[c, :] = clock
            if m == 1:                         # its states in registers
                run_product_lane(p, lanes, lo, df_hz, trace, hold_s, max_step_s, x,
                                 clocks[c], ring, held, coef, rec)
            else:                              # in SIMD groups
                run_product_block(p, lanes, lo, m, df_hz, trace, hold_s, max_step_s, x,
                                  clocks[c], ring, held, coef, rec, ALL_SLOTS)
            continue
        p1 = np.empty(N_PARAMS * m)
        x1 = np.empty(N_STATES * m)
        coef1 = np.empty(2 * N_RATES * m)
        for i in range(m):
            for j in range(N_PARAMS):
                p1[j * m + i] = p[j * lanes + lo + i]
            for j in range(N_STATES):
                x1[j * m + i] = x[j * lanes + lo + i]
            for j in range(2 * N_RATES):
                coef1[j * m + i] = coef[j * lanes + lo + i]
        clock1 = clock.copy()
        clock1[C_STEP_S] = -1.0                # this block's coefficients (docstring)
        run_lanes(p1, m, df_hz, trace[lo:hi], hold_s, max_step_s, x1, clock1, ring[lo:hi],
                  held[lo:hi], coef1, rec[:, lo:hi], mst[lo:hi], mring[lo:hi])
        for i in range(m):
            for j in range(N_STATES):
                x[j * lanes + lo + i] = x1[j * m + i]
            for j in range(2 * N_RATES):
                coef[j * lanes + lo + i] = coef1[j * m + i]
        for j in range(N_CLOCK):
            clocks[c, j] = clock1[j]
    if n_blocks > 0:
        for j in range(N_CLOCK):
            clock[j] = clocks[0, j]


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def run_lanes(p, lanes, df_hz, trace, hold_s, max_step_s, x, clock, ring, held, coef, rec,
              mst, mring):
    """:func:`prescribed_run`'s time loop for ``lanes`` lanes stepped together (same
    arguments); called directly for a single lane (no thread start per call)."""
    n = hold_s.shape[0]
    raw = np.zeros(lanes)
    dx = np.zeros(N_STATES * lanes)
    out = np.zeros(N_OUT * lanes)
    ups_e = np.zeros(lanes)
    defer_e = np.zeros(lanes)
    ups_u0 = np.zeros(lanes)                   # UPS power at the sub-step start [MW]
    ups_du = np.zeros(lanes)                   # its derivative [MW/s]
    ups_total = np.zeros(lanes)                # its integral over the sub-step [MW s]
    width = ring.shape[1]
    blk = np.empty((REC_BLOCK, N_REC, lanes))   # the record of the last samples, time-major
    meas_on = meas_width(p, 1, 0, P_MEAS0, lanes)[0]
    h_product = math.inf                       # the product sub-step of the fastest lane
    for b in range(lanes):
        h_product = min(h_product, product_step_s(p, lanes, b))
    for k in range(n):
        sample = int(clock[C_SAMPLE])
        for b in range(lanes):
            raw[b] = df_hz[trace[b], k]
        if meas_on:                                # the meters, on the held input
            for b in range(lanes):
                h_last = mst[b, MS_HOLD] if sample > 0 else hold_s[k]
                meas_sample(mst, mring, b, p, P_MEAS0, lanes, b, sample, raw[b], h_last, True)
                mst[b, MS_HOLD] = hold_s[k]
                raw[b] = meas_value(mst, b, p, P_MEAS0, lanes, b, raw[b])
        if width > 1:                              # delayed controller input, held over the sample
            for b in range(lanes):
                dd = int(p[P_DELAY_STEPS * lanes + b])
                if dd > 0:
                    ring[b, sample % (dd + 1)] = measured_hz(x, 0, p, 0, raw[b], lanes, b)
                    held[b] = ring[b, (sample + 1) % (dd + 1)] if sample >= dd else 0.0
        clock[C_SAMPLE] = sample + 1.0
        dc_eval(x, 0, p, 0, raw, 0, held, 0, dx, out, 0, lanes)
        kb = k % REC_BLOCK
        for j in range(N_OUT):
            for b in range(lanes):
                blk[kb, j, b] = out[j * lanes + b]
        h_total = hold_s[k]
        m = substep_count(h_total, max_step_s)
        if h_product < math.inf and h_total > 0.0:
            fine = False
            for b in range(lanes):
                if p[P_STRATEGY * lanes + b] == _STRATEGY_PRODUCT:
                    fine = fine or _needs_substeps(p, x, dx, out, lanes, b, h_total)
            if fine:
                m = max(m, int(math.ceil(h_total / h_product - 1e-9)))
        h = h_total / m
        if h != clock[C_STEP_S]:                   # the lags' step coefficients at this h
            for b in range(lanes):
                step_coefficients(p, coef, lanes, b, h)
            clock[C_STEP_S] = h
        for b in range(lanes):
            ups_e[b] = 0.0
            defer_e[b] = 0.0
        for sub in range(m):
            if sub > 0:
                dc_eval(x, 0, p, 0, raw, 0, held, 0, dx, out, 0, lanes)
            if h_total <= 0.0:
                break
            if h_product < math.inf:
                # the service requests first (exact for the held input), then the rest of the
                # site follows the request at the end of the sub-step, held over it
                for b in range(lanes):
                    if p[P_STRATEGY * lanes + b] == _STRATEGY_PRODUCT:
                        _advance_services(p, x, dx, out, lanes, b, h)
                dc_eval(x, 0, p, 0, raw, 0, held, 0, dx, out, 0, lanes)
            for b in range(lanes):
                u0 = x[S_P_UPS * lanes + b]
                du = dx[S_P_UPS * lanes + b]
                (x[S_FMEAS * lanes + b], x[S_R_FAST * lanes + b], x[S_R_SCHED * lanes + b],
                 x[S_P_UPS * lanes + b], x[S_P_COOL * lanes + b], x[S_BACKLOG * lanes + b],
                 total, dq) = lag_step(
                    x[S_FMEAS * lanes + b], x[S_R_FAST * lanes + b], x[S_R_SCHED * lanes + b],
                    u0, x[S_P_COOL * lanes + b], x[S_BACKLOG * lanes + b],
                    dx[S_FMEAS * lanes + b], dx[S_R_FAST * lanes + b],
                    dx[S_R_SCHED * lanes + b], dx[S_P_COOL * lanes + b], du,
                    out[O_ACTIVE * lanes + b], p, coef, lanes, b, h)
                ups_u0[b] = u0
                ups_du[b] = du
                ups_total[b] = total
                ups_e[b] += total
                defer_e[b] += dq
            # the battery energy (a loop of its own: the zero crossing's logarithm would keep
            # the loop above from vectorising)
            for b in range(lanes):
                x[S_E_BATT * lanes + b] = battery_step(
                    x[S_E_BATT * lanes + b], ups_u0[b], ups_du[b], x[S_P_UPS * lanes + b],
                    ups_total[b], p, lanes, b)
            dc_clamp(x, 0, p, 0, lanes)
        for b in range(lanes):
            blk[kb, O_UPS_MEAN, b] = ups_e[b] / h_total if h_total > 0.0 else blk[kb, O_P_UPS, b]
            blk[kb, O_DEFER_MWH, b] = defer_e[b]
        if kb == REC_BLOCK - 1 or k == n - 1:
            k0 = k - kb
            for j in range(N_REC):
                for b in range(lanes):
                    for i in range(kb + 1):
                        rec[j, b, k0 + i] = blk[i, j, b]


# --- the fast path: lanes without a product controller, with an ideal meter ----------------
# The same steps as run_lanes (one dc_response per sub-step, lag_step, battery_step,
# dc_limit_lane's body dc_limit_window: the same operations, so the same results), without its
# general parts: no service slots, no meter models, no derivative and output arrays (the record
# is written from the values), and the sub-step count and coefficients recomputed only when a
# sample's hold changes.

@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def _plain_response(f_meas, r_fast, r_sched, x_ups, x_cool, e_batt, backlog, raw, held, p,
                    L, b):
    """dc_eval of lane b without a product controller, from its states: the derivatives
    (measurement, fast and scheduled IT reduction, cooling, UPS) and the N_OUT outputs in
    O_* order."""
    d_meas, df = dc_measured(f_meas, raw, held, p, 0, L, b)
    (d_fast, d_sched, d_cool, d_ups, d_e, d_backlog, p_dc, p_it, p_cool, p_ups, soc, command,
     active, r_it) = dc_response(df, r_fast, r_sched, x_ups, x_cool, e_batt, backlog, 0.0,
                                 False, p, 0, L, b, False)
    return (d_meas, d_fast, d_sched, d_cool, d_ups,
            (p_dc, p_it, p_cool, p_ups, soc, backlog, command, active, df, r_it))


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def step_coefficients(p, coef, L, b, h):
    """phi and psi of lane b's N_RATES rates at the step ``h`` [s] into ``coef``."""
    for r in range(N_RATES):
        ph, ps = _phi_psi(lane(p, _RATES[r], L, b), h)
        coef[(2 * r) * L + b] = ph
        coef[(2 * r + 1) * L + b] = ps


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _lane_row(a, rows, L, b):
    """Lane b's entries of the first ``rows`` rows of a structure-of-arrays block, contiguous."""
    out = np.empty(rows)
    for j in range(rows):
        out[j] = lane(a, j, L, b)
    return out


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def store_site_states(x, L, b, f_meas, r_fast, r_sched, x_ups, x_cool, e_batt, backlog):
    """Lane b's seven site states (S_FMEAS .. S_BACKLOG, the units of S_*) into ``x``."""
    set_lane(x, S_FMEAS, L, b, f_meas)
    set_lane(x, S_R_FAST, L, b, r_fast)
    set_lane(x, S_R_SCHED, L, b, r_sched)
    set_lane(x, S_P_UPS, L, b, x_ups)
    set_lane(x, S_P_COOL, L, b, x_cool)
    set_lane(x, S_E_BATT, L, b, e_batt)
    set_lane(x, S_BACKLOG, L, b, backlog)


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def run_one_lane(p, lanes, b, df_hz, trace, hold_s, max_step_s, x, clock, ring, held, coef,
                 rec):
    """:func:`run_lanes` for lane ``b`` alone, a lane without a product controller and with an
    ideal meter (same arguments but the meter's; ``clock`` this lane's): its states stay in
    registers through the time loop, its record is written sample by sample. The lanes of a
    block stepped together cost more per lane than this (docs/replay.md, "Speed")."""
    L = lanes
    # the lane's parameters and step coefficients, contiguous (read as lane(., ., 1, 0)):
    # addresses at constant offsets instead of one index per parameter kept on the stack
    pt = _lane_row(p, N_PARAMS, L, b)
    ct = _lane_row(coef, N_COEF, L, b)
    e_lo, e_hi = battery_window(pt, 0, 1, 0)
    state = (lane(x, S_FMEAS, L, b), lane(x, S_R_FAST, L, b), lane(x, S_R_SCHED, L, b),
             lane(x, S_P_UPS, L, b), lane(x, S_P_COOL, L, b), lane(x, S_E_BATT, L, b),
             lane(x, S_BACKLOG, L, b), held[b], int(clock[C_SAMPLE]), clock[C_STEP_S])
    # two compiled copies of the time loop: where the battery window's ends are both at least
    # FLUSH_BELOW the clipped energy is never tiny, and its flush is left out (one compare and
    # select less on the step's dependency chain); the same bits either way
    if e_lo >= FLUSH_BELOW and e_hi >= FLUSH_BELOW:
        state = _one_lane_steps(p, L, b, df_hz, trace[b], hold_s, max_step_s, ring, coef, rec,
                                pt, ct, e_lo, e_hi, False, state)
    else:
        state = _one_lane_steps(p, L, b, df_hz, trace[b], hold_s, max_step_s, ring, coef, rec,
                                pt, ct, e_lo, e_hi, True, state)
    f_meas, r_fast, r_sched, x_ups, x_cool, e_batt, backlog, held_hz, sample, h_coef = state
    store_site_states(x, L, b, f_meas, r_fast, r_sched, x_ups, x_cool, e_batt, backlog)
    held[b] = held_hz
    clock[C_SAMPLE] = float(sample)
    clock[C_STEP_S] = h_coef


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def _one_lane_steps(p, L, b, df_hz, row, hold_s, max_step_s, ring, coef, rec, pt, ct, e_lo,
                    e_hi, flush_e, state):
    """:func:`run_one_lane`'s time loop from ``state`` (the lane's seven states, the held
    delayed input [Hz], the sample count, the step of the coefficients [s]); returns the
    state after the last sample. ``e_lo``, ``e_hi``, ``flush_e``: :func:`dc_limit_window`'s."""
    f_meas, r_fast, r_sched, x_ups, x_cool, e_batt, backlog, held_hz, sample, h_coef = state
    n = hold_s.shape[0]
    dd = int(lane(pt, P_DELAY_STEPS, 1, 0))
    filtered = lane(pt, P_TAU_MEAS, 1, 0) > 0.0
    h_last = -1.0                              # the last hold, its sub-steps m of h
    m = 1
    h = 0.0
    for k in range(n):
        raw = df_hz[row, k]
        if dd > 0:                             # delayed controller input, held over the sample
            ring[b, sample % (dd + 1)] = f_meas if filtered else raw
            held_hz = ring[b, (sample + 1) % (dd + 1)] if sample >= dd else 0.0
        sample += 1
        h_total = hold_s[k]
        if h_total != h_last:
            h_last = h_total
            m = substep_count(h_total, max_step_s)
            h = h_total / m
            if h_total > 0.0 and h != h_coef:
                step_coefficients(p, coef, L, b, h)
                ct = _lane_row(coef, N_COEF, L, b)
                h_coef = h
        ups_e = 0.0
        defer_e = 0.0
        p_ups0 = 0.0                           # UPS power at the sample [MW]
        for sub in range(m):
            d_meas, d_fast, d_sched, d_cool, d_ups, o = _plain_response(
                f_meas, r_fast, r_sched, x_ups, x_cool, e_batt, backlog, raw, held_hz, pt, 1, 0)
            if sub == 0:
                for j in range(N_OUT):
                    rec[j, b, k] = o[j]
                p_ups0 = o[O_P_UPS]
            if h_total <= 0.0:
                break
            u0 = x_ups
            f_meas, r_fast, r_sched, x_ups, x_cool, backlog, total, dq = lag_step(
                f_meas, r_fast, r_sched, x_ups, x_cool, backlog, d_meas, d_fast, d_sched,
                d_cool, d_ups, o[O_ACTIVE], pt, ct, 1, 0, h)
            ups_e += total
            defer_e += dq
            e_batt = battery_step(e_batt, u0, d_ups, x_ups, total, pt, 1, 0)
            f_meas, r_fast, r_sched, x_ups, x_cool, e_batt, backlog = dc_limit_window(
                f_meas, r_fast, r_sched, x_ups, x_cool, e_batt, backlog, e_lo, e_hi, flush_e,
                pt, 0, 1, 0)
        rec[O_UPS_MEAN, b, k] = ups_e / h_total if h_total > 0.0 else p_ups0
        rec[O_DEFER_MWH, b, k] = defer_e
    return f_meas, r_fast, r_sched, x_ups, x_cool, e_batt, backlog, held_hz, sample, h_coef


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def prescribed_metrics(rec, lane, n_dc, rows, f_hz, f0_hz, t_event_s, step_s, rocof_lag,
                       metrics_grid, metrics_dc):
    """The simulator's event metrics (:mod:`dcffr.kernels.metrics`) of each scenario i from
    its prescribed frequency ``f_hz[i]`` [Hz] and the record of its data centers (lane
    ``lane[i, d]`` of ``rec``, parameter rows ``rows[lane]``), samples ``step_s`` apart."""
    n_sc, n = f_hz.shape
    nd = lane.shape[1]
    gsz = G_HEADER + rocof_lag
    out = np.zeros(N_OUT)
    for i in range(n_sc):
        g = np.zeros(gsz)
        m = np.zeros((nd, D_SIZE))
        mf = m.reshape(-1)
        p_sc = np.zeros((nd, rows.shape[1]))
        grid_metrics_init(g, 0, t_event_s[i])
        for d in range(n_dc[i]):
            dc_metrics_init(mf, d * D_SIZE, t_event_s[i])
            p_sc[d, :] = rows[lane[i, d], :]
        for k in range(n):
            grid_metrics_update(g, 0, k, k * step_s, f_hz[i, k], f0_hz[i], rocof_lag, step_s)
            for d in range(n_dc[i]):
                for j in range(N_OUT):
                    out[j] = rec[j, lane[i, d], k]
                dc_metrics_update(mf, d * D_SIZE, k * step_s, step_s, out, 0, p_sc[d], 0, 1, 0)
        write_scenario_metrics(g, m, n_dc[i], p_sc, step_s, True, i, metrics_grid, metrics_dc)


# the fast blocks' kernel (prescribed_run) imports this module's functions: imported last
from .prescribed_block import run_plain_block  # noqa: E402
from .prescribed_product import run_product_lane  # noqa: E402
from .prescribed_product_block import ALL_SLOTS, run_product_block  # noqa: E402
