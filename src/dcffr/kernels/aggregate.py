"""Compiled batch kernel of the aggregated grid with governors, AGC and data centers.

One call simulates ``n`` scenarios (fixed step, RK4 or implicit trapezoidal). Scenarios are
stepped together in blocks of ``LANES`` (``prange`` over blocks, the time loop inside): every
block array is laid out as structure of arrays, row ``j`` of lane ``b`` at ``[j * LANES + b]``,
and every lane loop is branch-free, so that LLVM vectorises it (SIMD across scenarios). State
rows of a scenario::

    [omega, p_agc_pu, (valve_g, leadlag_g) for g < G, dc states (N_STATES each) for d < ND]

Arguments come in three named groups: :class:`Inputs` (parameter arrays built by
:mod:`dcffr.aggregate.pack`), :class:`Run` (settings) and :class:`Outputs` (the arrays
the kernel fills).
:func:`simulate_batch` runs the blocks on numba's threads; :func:`simulate_block`, called
directly, runs one block on the calling thread (a single scenario then compiles no parallel
code).

Unused governor groups (padding: share 0, T1 = 0, limits 0) and data centers (all
parameters 0) contribute exactly zero, so a block may mix scenarios of different sizes; a
short last block repeats its last scenario in the spare lanes.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, prange

from .blocks import clip, flush_tiny, lane, nonwindup_lag, nonwindup_rate
from .common import FASTMATH, MAX_DEVIATION_PU, STATUS_DIVERGED, STATUS_OK, TRAPEZOID_TOL
from .datacenter import (N_OUT, N_PARAMS, N_STATES, P_DELAY_STEPS, P_MEAS0, P_P0,
                         P_STRATEGY, S_SLOT0, STRATEGIES, dc_clamp, dc_initial_state,
                         dc_rhs_lanes, measured_hz)
from .measurement import N_MEAS_STATES, meas_sample, meas_value, meas_width
from .metrics import (D_SIZE, G_HEADER, dc_metrics_reset, dc_metrics_sample, grid_metrics_reset,
                      grid_metrics_sample, write_lane_metrics)
from .trip import N_TRIP, lane_connected_fraction, scale_to_connected

(GR_F0, GR_BASE, GR_H, GR_D, GR_AGC_ON, GR_AGC_KI, GR_AGC_BETA, GR_AGC_MIN, GR_AGC_MAX,
 GR_SUM_SHARE, GR_N_GOV, GR_T_EVENT, GR_INV_2H, GR_INV_BASE, GR_INV_SUM_SHARE) = range(15)
N_GRID = 15
(GV_SHARE, GV_PREF, GV_R, GV_T1, GV_T2, GV_T3, GV_VMAX, GV_VMIN, GV_DT, GV_KM,
 GV_KM_OVER_R, GV_INV_T1, GV_INV_T3, GV_T2_OVER_T3) = range(14)
N_GOV = 14

GRID_SIGNALS = ("frequency_hz", "p_mech_mw", "p_disturbance_mw", "p_agc_mw")
N_GRID_SIG = len(GRID_SIGNALS)
# Scenarios stepped together. A compile-time constant: LLVM then groups each array's rows into
# one alias check and vectorises the lane loops; 16 is also above its full-unroll limit.
LANES = 16
#: lane-count tokens for :func:`simulate_block`: the block width is the length of a tuple, a
#: compile-time constant (one specialisation each), so the lane loops of a batch vectorise
#: and a single scenario runs as one lane with its loops gone
BLOCK_LANES = (0,) * LANES
ONE_LANE = (0,)
#: product tokens: a batch with a product controller in any scenario (non-empty tuple) or
#: without (the service code is then not compiled); chosen in Python by
#: :func:`products_token`, one specialisation each
WITH_PRODUCTS = (0,)
WITHOUT_PRODUCTS = ()
TRAPEZOID_MAX_ITER = 50
STRATEGY_PRODUCT = float(STRATEGIES["product"])


def products_token(dc_params: np.ndarray) -> tuple:
    """WITH_PRODUCTS if any data center of the packed rows (n, ND, N_PARAMS) has the
    product strategy, else WITHOUT_PRODUCTS."""
    return WITH_PRODUCTS if np.any(dc_params[..., P_STRATEGY] == STRATEGY_PRODUCT) \
        else WITHOUT_PRODUCTS


class Inputs(NamedTuple):
    """Per-scenario kernel inputs (built by :mod:`dcffr.aggregate.pack`)."""

    grid: np.ndarray      # (n, N_GRID) rows GR_*
    gov: np.ndarray       # (n, G, N_GOV) rows GV_*
    dc: np.ndarray        # (n, ND, N_PARAMS) rows datacenter.P_*
    n_dc: np.ndarray      # (n,) int64 data centers in use
    step_t: np.ndarray    # (n, S) step-event times [s] (inf: padding)
    step_mw: np.ndarray   # (n, S) step sizes [MW of extra load]
    prof_t: np.ndarray    # (n, K) power-profile breakpoints [s]
    prof_mw: np.ndarray   # (n, K) extra load [MW], piecewise linear
    n_prof: np.ndarray    # (n,) int64 breakpoints in use
    trip: np.ndarray      # (n, ND, N_TRIP) data-center trips (kernels.trip rows)


class Run(NamedTuple):
    """Settings shared by the batch."""

    step_s: float         # fixed step [s]
    n_steps: int
    method: int           # index into METHODS
    record_every: int     # record every k-th sample
    record: bool          # fill Outputs.rec
    rocof_lag: int        # samples of the RoCoF window


class Outputs(NamedTuple):
    """Arrays the kernel fills."""

    rec: np.ndarray           # (n, n_rec, N_GRID_SIG + ND * N_OUT) if Run.record
    metrics_grid: np.ndarray  # (n, len(GRID_METRICS))
    metrics_dc: np.ndarray    # (n, ND, len(DC_METRICS))
    status: np.ndarray        # (n,) STATUS_*
    fail_time: np.ndarray     # (n,) [s], NaN if ok


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _row(i):
    """Row offset i, visibly non-negative to LLVM: numba wraps negative indices, and that
    select makes the addresses of a lane loop non-affine, which stops vectorisation."""
    return i & 0x3FFFFFFF


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def _profile_mw(t, prof_t, prof_mw, i, n_prof):
    """Piecewise-linear extra load of scenario i at stage time t [MW] (held beyond the ends)."""
    if t <= prof_t[i, 0]:
        return prof_mw[i, 0]
    if t >= prof_t[i, n_prof - 1]:
        return prof_mw[i, n_prof - 1]
    j = np.searchsorted(prof_t[i, :n_prof], t) - 1
    w = (t - prof_t[i, j]) / (prof_t[i, j + 1] - prof_t[i, j])
    return prof_mw[i, j] + w * (prof_mw[i, j + 1] - prof_mw[i, j])


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def agc_rate(omega, p_agc, grid_params, L, b):
    """AGC, lane b: d p_agc/dt [pu/s], the integral of the area control error (frequency
    bias), with its non-windup limits; 0 without AGC."""
    d_agc = -lane(grid_params, GR_AGC_KI, L, b) * lane(grid_params, GR_AGC_BETA, L, b) * omega
    d_agc = d_agc if lane(grid_params, GR_AGC_ON, L, b) > 0.0 else 0.0
    return nonwindup_rate(d_agc, p_agc, lane(grid_params, GR_AGC_MIN, L, b),
                          lane(grid_params, GR_AGC_MAX, L, b))


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def governor_rates(omega, p_agc, v_state, z, grid_params, governor_params, o, L, b):
    """Governor group of rows from ``o`` of ``governor_params``, lane b: (d valve/dt,
    d lead-lag/dt [pu/s], its mechanical power change share * (p_m - p_ref) [pu]) at frequency
    deviation omega and AGC output p_agc [pu]. A group with T1 = 0 has no valve state (valve =
    clipped input)."""
    pref = lane(governor_params, o + GV_PREF, L, b)
    agc_group = p_agc * lane(grid_params, GR_INV_SUM_SHARE, L, b)
    u = pref + agc_group - lane(governor_params, o + GV_KM_OVER_R, L, b) * omega
    v_max = lane(governor_params, o + GV_VMAX, L, b)
    v_min = lane(governor_params, o + GV_VMIN, L, b)
    dv = nonwindup_lag(v_state, u, lane(governor_params, o + GV_INV_T1, L, b), v_min, v_max)
    has_lag = lane(governor_params, o + GV_T1, L, b) > 0.0
    v = v_state if has_lag else clip(u, v_min, v_max)
    dz = (v - z) * lane(governor_params, o + GV_INV_T3, L, b)
    pm = (z + lane(governor_params, o + GV_T2_OVER_T3, L, b) * (v - z)
          - lane(governor_params, o + GV_DT, L, b) * omega)
    return (dv if has_lag else 0.0), dz, lane(governor_params, o + GV_SHARE, L, b) * (pm - pref)


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def swing_rate(omega, p_mech, p_dist_mw, p_dc_change_mw, grid_params, L, b):
    """Swing equation, lane b: d omega/dt [pu/s] from the mechanical power change [pu], the
    disturbance and the data centers' change of draw [MW]."""
    return (p_mech - (p_dist_mw + p_dc_change_mw) * lane(grid_params, GR_INV_BASE, L, b)
            - lane(grid_params, GR_D, L, b) * omega) * lane(grid_params, GR_INV_2H, L, b)


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def _rhs(t, t_step, x, grid_params, governor_params, n_gov, dc_params, n_dcs, held,
         step_times_s, step_sizes_mw, n_stp, scen, prof_t, prof_mw, n_prof, any_prof, dx, dxo,
         out, sig, acc, lanes, with_products, tr, meas_on, mst, mdf):
    """State derivatives of all lanes of a block, into the rows from ``dxo`` of ``dx``; fills
    ``out`` and the grid signals ``sig``.

    A step event acts from the first integration step starting at or after its time (t_step
    is the start of the current step), so no stage of the preceding step sees it.
    ``acc`` is scratch: rows 0..3 = p_mech [pu], data-center change [MW], disturbance [MW],
    frequency deviation [Hz]. ``tr``: the data centers' trip rows (kernels.trip), lanes
    innermost; a site's outputs are its connected part. ``meas_on``: some site has a
    measurement (kernels.measurement; its state ``mst``, ``mdf`` scratch for the values its
    chain receives).
    """
    L = lanes
    for b in range(L):
        omega = x[b]
        dx[(dxo + 1) * L + b] = agc_rate(omega, x[L + b], grid_params, L, b)
        acc[b] = 0.0
        acc[L + b] = 0.0
        acc[2 * L + b] = 0.0
        acc[3 * L + b] = omega * grid_params[GR_F0 * L + b]
    for g in range(n_gov):
        o = _row(g * N_GOV)
        iv = _row(2 + 2 * g)
        for b in range(L):
            dv, dz, p_mech = governor_rates(x[b], x[L + b], x[iv * L + b], x[(iv + 1) * L + b],
                                            grid_params, governor_params, o, L, b)
            dx[(dxo + iv) * L + b] = dv
            dx[(dxo + iv + 1) * L + b] = dz
            acc[b] += p_mech
    for d in range(n_dcs):                       # data centers, all seeing the system frequency
        po = _row(d * N_PARAMS)
        oo = _row(d * N_OUT)
        xo = _row(2 + 2 * n_gov + d * N_STATES)
        if meas_on:
            for b in range(L):
                mdf[d * L + b] = meas_value(mst, d * L + b, dc_params, po + P_MEAS0, L, b,
                                            acc[3 * L + b])
        dc_rhs_lanes(x, xo, dc_params, po, mdf if meas_on else acc,
                     _row(d * L) if meas_on else 3 * L, held, _row(d * L), dx, dxo + xo, out, oo,
                     L, with_products)
        for b in range(L):
            c = lane_connected_fraction(tr, _row(d * N_TRIP), L, b, t, t_step)
            acc[L + b] += scale_to_connected(out, oo, L, b, c) - dc_params[(po + P_P0) * L + b]
    for j in range(n_stp):
        r = _row(j)
        for b in range(L):
            size = step_sizes_mw[r * L + b]
            acc[2 * L + b] += size if t_step >= step_times_s[r * L + b] - 1e-9 else 0.0
    if any_prof:
        for b in range(L):
            if n_prof[scen[b]] > 0:
                acc[2 * L + b] += _profile_mw(t, prof_t, prof_mw, scen[b], n_prof[scen[b]])
    for b in range(L):
        omega = x[b]
        p_mech = acc[b]
        p_dist = acc[2 * L + b]
        dx[dxo * L + b] = swing_rate(omega, p_mech, p_dist, acc[L + b], grid_params, L, b)
        base = grid_params[GR_BASE * L + b]
        sig[b] = grid_params[GR_F0 * L + b] * (1.0 + omega)
        sig[L + b] = p_mech * base
        sig[2 * L + b] = p_dist
        sig[3 * L + b] = x[L + b] * base


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _clamp(x, grid_params, governor_params, n_gov, dc_params, n_dcs, lanes):
    """Limits after a step (AGC, governor valves, data centers) and the subnormal flush;
    ``lanes`` is the lane-count token of :func:`simulate_block` (this function is compiled for
    its constant width: LLVM does not inline it, and a run-time width stops vectorisation)."""
    L = len(lanes)
    for b in range(L):
        x[L + b] = clip(x[L + b], grid_params[GR_AGC_MIN * L + b],
                        grid_params[GR_AGC_MAX * L + b])
    for g in range(n_gov):
        o = _row(g * N_GOV)
        iv = _row(2 + 2 * g)
        for b in range(L):
            v = x[iv * L + b]
            v_lim = clip(v, governor_params[(o + GV_VMIN) * L + b],
                         governor_params[(o + GV_VMAX) * L + b])
            x[iv * L + b] = v_lim if governor_params[(o + GV_T1) * L + b] > 0.0 else v
    for d in range(n_dcs):
        dc_clamp(x, _row(2 + 2 * n_gov + d * N_STATES), dc_params, _row(d * N_PARAMS), L)
    for b in range(L):
        x[b] = flush_tiny(x[b])


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def simulate_block(i0, lanes, products, grid, gov, dcp, n_dc, step_t, step_mw, prof_t, prof_mw, n_prof,
                   trip, step_s, n_steps, method, record_every, record, rocof_lag,
                   rec, metrics_grid, metrics_dc, status, fail_time):
    """Simulate the block of scenarios from i0 (at most ``len(lanes)`` of them: ``lanes`` is
    :data:`BLOCK_LANES` or :data:`ONE_LANE`; ``products`` is :func:`products_token` of the
    batch); the other arguments are the fields of :class:`Inputs`, :class:`Run` and
    :class:`Outputs`, in order.

    Inlined into the parallel loop of :func:`simulate_batch`; called directly (from Python)
    for a single block, it compiles without the thread pool and its passes.
    """
    n = grid.shape[0]
    n_gov = gov.shape[1]
    nd = dcp.shape[1]
    n_stp = step_t.shape[1]
    ns = 2 + 2 * n_gov + nd * N_STATES
    L = len(lanes)
    with_products = len(products) > 0
    gsz = G_HEADER + rocof_lag
    nl = min(L, n - i0)
    scen = np.empty(L, dtype=np.int64)
    for b in range(L):
        scen[b] = i0 + min(b, nl - 1)
    # the block's inputs, transposed to lanes: parameter rows GR_*, GV_*, datacenter.P_*;
    # step-event times [s] and sizes [MW]; trip rows
    grid_params = np.empty(N_GRID * L)
    governor_params = np.empty(n_gov * N_GOV * L)
    dc_params = np.empty(nd * N_PARAMS * L)
    step_times_s = np.empty(n_stp * L)
    step_sizes_mw = np.empty(n_stp * L)
    tr = np.empty(nd * N_TRIP * L)
    any_prof = False
    max_delay = 0
    for b in range(L):
        i = scen[b]
        for j in range(N_GRID):
            grid_params[j * L + b] = grid[i, j]
        for g in range(n_gov):
            for j in range(N_GOV):
                governor_params[(g * N_GOV + j) * L + b] = gov[i, g, j]
        for d in range(nd):
            for j in range(N_PARAMS):
                dc_params[(d * N_PARAMS + j) * L + b] = dcp[i, d, j]
            for j in range(N_TRIP):
                tr[(d * N_TRIP + j) * L + b] = trip[i, d, j]
            max_delay = max(max_delay, int(dcp[i, d, P_DELAY_STEPS]))
        for j in range(n_stp):
            step_times_s[j * L + b] = step_t[i, j]
            step_sizes_mw[j * L + b] = step_mw[i, j]
        any_prof = any_prof or n_prof[i] > 0
    x = np.zeros(ns * L)
    xs = np.zeros(ns * L)
    x_new = np.zeros(ns * L)
    # stage derivatives, one block of ns rows per stage (0: step start; trapezoidal: 1 is the
    # end-of-step derivative of the present iterate)
    kst = np.zeros(4 * ns * L)
    k1o = _row(ns * L)
    k2o = _row(2 * ns * L)
    k3o = _row(3 * ns * L)
    out = np.zeros(nd * N_OUT * L)
    out_tmp = np.zeros(nd * N_OUT * L)
    sig = np.zeros(N_GRID_SIG * L)
    sig_tmp = np.zeros(N_GRID_SIG * L)
    acc = np.zeros(4 * L)
    total = np.zeros(L)
    held = np.zeros(nd * L)
    ring = np.zeros((nd * L, max_delay + 1))
    meas_on, meas_cols = meas_width(dc_params, nd, N_PARAMS, P_MEAS0, L)
    mst = np.zeros((nd * L if meas_on else 0, N_MEAS_STATES))
    mring = np.zeros((nd * L if meas_on else 0, 2, meas_cols))
    mdf = np.zeros(nd * L)
    gm = np.zeros(gsz * L)                     # metric accumulators, lanes innermost
    dm = np.zeros(nd * D_SIZE * L)
    alive = np.ones(L, dtype=np.bool_)
    ftime = np.full(L, np.nan)
    off = 2 + 2 * n_gov
    # without a product lane the service states of the last data center (the end of the
    # state vector) stay 0: the state loops stop before them
    ns_run = ns - (N_STATES - S_SLOT0) if (nd > 0 and not with_products) else ns
    for b in range(L):
        for g in range(int(grid_params[GR_N_GOV * L + b])):
            x[(2 + 2 * g) * L + b] = governor_params[(g * N_GOV + GV_PREF) * L + b]
            x[(3 + 2 * g) * L + b] = governor_params[(g * N_GOV + GV_PREF) * L + b]
        for d in range(nd):
            dc_initial_state(x, off + d * N_STATES, dc_params, d * N_PARAMS, L, b)
            dc_metrics_reset(dm, d * D_SIZE * L + b, L, grid_params[GR_T_EVENT * L + b])
        grid_metrics_reset(gm, b, L, grid_params[GR_T_EVENT * L + b])
    h = step_s
    n_eval = 3 if method == 0 else TRAPEZOID_MAX_ITER
    for k in range(n_steps + 1):
        t = k * h
        if meas_on:                              # the sites' meters sample the step start
            for b in range(L):
                for d in range(nd):
                    meas_sample(mst, mring, d * L + b, dc_params, d * N_PARAMS + P_MEAS0, L, b, k,
                                x[b] * grid_params[GR_F0 * L + b], h, False)
        if max_delay > 0:                        # delayed controller inputs, held over the step
            for b in range(L):
                for d in range(n_dc[scen[b]]):
                    dd = int(dc_params[(d * N_PARAMS + P_DELAY_STEPS) * L + b])
                    if dd > 0:
                        r = d * L + b
                        raw = x[b] * grid_params[GR_F0 * L + b]
                        raw = meas_value(mst, r, dc_params, d * N_PARAMS + P_MEAS0, L, b, raw) \
                            if meas_on else raw
                        ring[r, k % (dd + 1)] = measured_hz(
                            x, off + d * N_STATES, dc_params, d * N_PARAMS, raw, L, b)
                        held[r] = ring[r, (k + 1) % (dd + 1)] if k >= dd else 0.0
        # all stage evaluations share one call site (each call site inlines the whole
        # model, and compilation time grows with it): it = -1 is the step start
        for it in range(-1, n_eval):
            x_eval = x                           # the state the stage is evaluated at
            t_s = t
            if it >= 0 and method == 0:          # classical RK4 stages 2..4
                a_s = 1.0 if it == 2 else 0.5
                for j in range(ns_run * L):
                    xs[j] = x[j] + a_s * h * kst[_row(it * ns * L) + j]
                x_eval = xs
                t_s = t + a_s * h
            elif it >= 0:                        # implicit trapezoidal, fixed point
                x_eval = x_new
                t_s = t + h
            # its derivatives go to stage block it + 1 (trapezoidal: block 1 for every iterate)
            stage = it + 1 if method == 0 else min(it + 1, 1)
            _rhs(t_s, t, x_eval, grid_params, governor_params, n_gov, dc_params, nd, held,
                 step_times_s, step_sizes_mw, n_stp, scen, prof_t, prof_mw, n_prof, any_prof, kst,
                 _row(stage * ns), out_tmp, sig_tmp, acc, L, with_products, tr, meas_on, mst, mdf)
            if it < 0:
                if method != 0:
                    for j in range(ns_run * L):
                        x_new[j] = x[j] + h * kst[j]  # trapezoidal predictor (explicit Euler)
                for j in range(nd * N_OUT * L):
                    out[j] = out_tmp[j]
                for j in range(N_GRID_SIG * L):
                    sig[j] = sig_tmp[j]
                # sample k: metrics of all lanes (branch-free lane loops; a failed lane's,
                # a spare lane's and an unused data center's accumulators are never read)
                for b in range(L):
                    grid_metrics_sample(gm, b, L, k, t, sig[b], grid_params[GR_F0 * L + b],
                                        rocof_lag, h)
                for d in range(nd):
                    for b in range(L):
                        dc_metrics_sample(dm, d * D_SIZE * L + b, L, t, h, out, d * N_OUT,
                                          dc_params, d * N_PARAMS, L, b)
                if record and k % record_every == 0:     # recording: the live lanes
                    r = k // record_every
                    for b in range(nl):
                        if not alive[b]:
                            continue
                        for j in range(N_GRID_SIG):
                            rec[i0 + b, r, j] = sig[j * L + b]
                        for d in range(n_dc[scen[b]]):
                            for j in range(N_OUT):
                                rec[i0 + b, r, N_GRID_SIG + d * N_OUT + j] = \
                                    out[(d * N_OUT + j) * L + b]
                if k == n_steps:
                    break
            elif method != 0:
                change = 0.0
                for j in range(ns_run * L):
                    v = x[j] + 0.5 * h * (kst[j] + kst[k1o + j])
                    change = max(change, abs(v - x_new[j]) / (1.0 + abs(v)))
                    x_new[j] = v
                if change < TRAPEZOID_TOL:
                    break
        if k == n_steps:
            break
        if method == 0:
            for j in range(ns_run * L):
                x[j] += h / 6.0 * (kst[j] + 2.0 * kst[k1o + j] + 2.0 * kst[k2o + j] + kst[k3o + j])
        else:
            for j in range(ns_run * L):
                x[j] = x_new[j]
        _clamp(x, grid_params, governor_params, n_gov, dc_params, nd, lanes)
        for b in range(L):
            total[b] = 0.0
        for j in range(ns_run):
            for b in range(L):
                total[b] += x[j * L + b]
        n_alive = 0
        for b in range(L):                       # spare lanes too: keep every lane finite
            if alive[b] and not (abs(x[b]) < MAX_DEVIATION_PU and total[b] - total[b] == 0.0):
                alive[b] = False                 # NaN/inf anywhere, or a runaway frequency
                ftime[b] = t + h
                for j in range(ns):
                    x[j * L + b] = 0.0
            n_alive += 1 if (alive[b] and b < nl) else 0
        if n_alive == 0:
            break
    for b in range(nl):
        i = i0 + b
        status[i] = STATUS_OK if alive[b] else STATUS_DIVERGED
        fail_time[i] = ftime[b]
        write_lane_metrics(gm, dm, L, b, nd, n_dc[i], dcp[i], h, alive[b], i, metrics_grid,
                           metrics_dc)


@njit(parallel=True, cache=True, error_model="numpy", fastmath=FASTMATH)
def simulate_batch(products, inputs, run, outputs):
    """Simulate all scenarios of ``inputs`` (:class:`Inputs`, :class:`Run`), the blocks on
    numba's threads; fill ``outputs`` (:class:`Outputs`: recording if ``run.record``,
    metrics, status and failure time). ``products``: :func:`products_token` of the batch."""
    grid, gov, dcp, n_dc, step_t, step_mw, prof_t, prof_mw, n_prof, trip = inputs
    step_s, n_steps, method, record_every, record, rocof_lag = run
    rec, metrics_grid, metrics_dc, status, fail_time = outputs
    n_blocks = (grid.shape[0] + LANES - 1) // LANES
    for blk in prange(n_blocks):
        simulate_block(blk * LANES, BLOCK_LANES, products, grid, gov, dcp, n_dc, step_t, step_mw, prof_t, prof_mw,
                       n_prof, trip, step_s, n_steps, method, record_every, record, rocof_lag,
                       rec, metrics_grid, metrics_dc, status, fail_time)

