"""Batch-only copy of the common-shape model for the fused batch block
(:func:`~.aggregate_fused.simulate_block_batch`): the right-hand side of one lane's stage,
every piece inlined into numba's IR (``inline="always"``).

The block has two inlined copies of the model (its stage 1 and its stages 2-4). The shared
pieces (:func:`~.aggregate.governor_rates`, :func:`~.datacenter._ups_limits`) are left to
LLVM's inliner, which inlines a function with one call site but not, in one of two lane
loops, one with two: the call stops that loop's vectorisation. The copies here are the
shared model's equations (:func:`~.aggregate.agc_rate`, :func:`~.aggregate.governor_rates`,
:func:`~.aggregate.swing_rate`, :func:`~.datacenter.dc_measured` without filter or delay,
:func:`~.datacenter.dc_response` without product controller); the one-lane single run and
the other kernels keep the shared functions. What depends on the parameters alone (products
and differences of parameters, the strategy's and the deadband kind's selects, the
negated gains) is computed once per block into derived rows (:func:`derive_rows`, rows D_*
from ``do``), so that a stage does not redo it; a select that only picks 0 where a factor is
0 (no AGC, no cooling lag, no filter, no governor lag: the packed reciprocal is 0) is left
out. Results agree with the shared model to rounding (docs/kernels.md, aggbatch4).
"""

from __future__ import annotations

import math

from numba import njit

from .aggregate import (GR_AGC_BETA, GR_AGC_KI, GR_AGC_MAX, GR_AGC_MIN, GR_AGC_ON, GR_D,
                        GR_F0, GR_INV_2H, GR_INV_BASE, GR_INV_SUM_SHARE, GV_DT, GV_INV_T1,
                        GV_INV_T3, GV_KM_OVER_R, GV_PREF, GV_SHARE, GV_T1, GV_T2_OVER_T3,
                        GV_VMAX, GV_VMIN)
from .blocks import clip, flush_tiny, lane, nonwindup_lag, nonwindup_rate, set_lane, soc_taper
from .common import FASTMATH, MAX_DEVIATION_PU
from .datacenter import (P_CATCHUP, P_CURTAIL, P_DB_CONT, P_DEADBAND, P_E_UPS, P_ETA_CH,
                         P_EXPORT, P_INV_BACKLOG_TAPER, P_INV_E, P_INV_ETA_DIS, P_INV_TAPER,
                         P_INV_TAU_COOL, P_INV_TAU_IT, P_INV_TAU_MEAS, P_INV_TAU_RESTORE, P_INV_TAU_SCHED,
                         P_INV_TAU_UPS, P_IT0, P_IT_PEAK, P_K_IT, P_K_UPS, P_P0, P_PUE,
                         P_RECHARGE_MW, P_RECHARGE_TARGET, P_SCHED_ON, P_SOC0, P_SOC_FLOOR, P_SOC_MAX,
                         P_STRATEGY, P_TAU_COOL, P_TAU_MEAS, P_UPS_CH_MAX, P_UPS_MAX)

_INLINE = dict(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)

#: derived rows (per block, from the packed rows): the AGC's gain -ki beta (0 without AGC)
#: [pu/s per pu], the deadband the response starts beyond (+inf without strategy) and the
#: shift of a continuous deadband (0 for a step deadband) [Hz], -k_ups and -k_it (0 unless
#: coordinated) [MW/Hz], 1 where coordinated, 1 where coordinated with the scheduler on,
#: the catch-up headroom min(IT peak - IT0, catch-up) [MW], PUE - 1, -recharge power (0
#: without strategy) and -charge limit [MW], the no-export cap on the discharge limit (+inf
#: with export allowed, else 0) [MW], -1/(3600 eta_dis) and -eta_ch/3600 [MWh/s per MW], the
#: battery window's ends [MWh] and the IT reduction's lower limit -(IT peak - IT0) [MW]
(D_AGC_GAIN, D_DB_ON, D_DB_SHIFT, D_NEG_K_UPS, D_NEG_K_IT, D_COORD, D_SCHED_COORD,
 D_HEADROOM, D_PUE_M1, D_NEG_RECHARGE, D_NEG_CH_MAX, D_EXPORT_CAP, D_DIS_PER_H, D_CH_PER_H,
 D_E_LO, D_E_HI, D_LO_R) = range(17)
N_DERIVED = 17


@njit(**_INLINE)
def derive_rows(P, po, do, L, b):
    """Lane b's derived rows (D_* from row ``do`` of ``P``) from its grid rows (row 0) and its
    data center's packed rows (from ``po``)."""
    strategy = lane(P, po + P_STRATEGY, L, b)
    coordinated = strategy == 2.0
    it0 = lane(P, po + P_IT0, L, b)
    e_ups = lane(P, po + P_E_UPS, L, b)
    agc = -lane(P, GR_AGC_KI, L, b) * lane(P, GR_AGC_BETA, L, b)
    set_lane(P, do + D_AGC_GAIN, L, b, agc if lane(P, GR_AGC_ON, L, b) > 0.0 else 0.0)
    db = lane(P, po + P_DEADBAND, L, b)
    set_lane(P, do + D_DB_ON, L, b, db if strategy > 0.0 else math.inf)
    set_lane(P, do + D_DB_SHIFT, L, b, db if lane(P, po + P_DB_CONT, L, b) > 0.0 else 0.0)
    set_lane(P, do + D_NEG_K_UPS, L, b, -lane(P, po + P_K_UPS, L, b))
    set_lane(P, do + D_NEG_K_IT, L, b, -lane(P, po + P_K_IT, L, b) if coordinated else 0.0)
    set_lane(P, do + D_COORD, L, b, 1.0 if coordinated else 0.0)
    sched = coordinated & (lane(P, po + P_SCHED_ON, L, b) > 0.0)
    set_lane(P, do + D_SCHED_COORD, L, b, 1.0 if sched else 0.0)
    set_lane(P, do + D_HEADROOM, L, b, min(lane(P, po + P_IT_PEAK, L, b) - it0,
                                           lane(P, po + P_CATCHUP, L, b)))
    set_lane(P, do + D_PUE_M1, L, b, lane(P, po + P_PUE, L, b) - 1.0)
    set_lane(P, do + D_NEG_RECHARGE, L, b,
             -lane(P, po + P_RECHARGE_MW, L, b) if strategy != 0.0 else 0.0)
    set_lane(P, do + D_NEG_CH_MAX, L, b, -lane(P, po + P_UPS_CH_MAX, L, b))
    set_lane(P, do + D_EXPORT_CAP, L, b, math.inf if lane(P, po + P_EXPORT, L, b) > 0.0 else 0.0)
    set_lane(P, do + D_DIS_PER_H, L, b, -lane(P, po + P_INV_ETA_DIS, L, b) * (1.0 / 3600.0))
    set_lane(P, do + D_CH_PER_H, L, b, -lane(P, po + P_ETA_CH, L, b) * (1.0 / 3600.0))
    set_lane(P, do + D_E_LO, L, b, min(lane(P, po + P_SOC_FLOOR, L, b) * e_ups,
                                       lane(P, po + P_SOC0, L, b) * e_ups))
    set_lane(P, do + D_E_HI, L, b, lane(P, po + P_SOC_MAX, L, b) * e_ups)
    set_lane(P, do + D_LO_R, L, b, -(lane(P, po + P_IT_PEAK, L, b) - it0))


@njit(**_INLINE)
def ups_limits_lane(soc, facility_load_mw, p, po, do, L, b):
    """:func:`~.datacenter._ups_limits` of lane b: (lower, upper) UPS power limits [MW]."""
    inv_taper = lane(p, po + P_INV_TAPER, L, b)
    hi = lane(p, po + P_UPS_MAX, L, b) * soc_taper(soc - lane(p, po + P_SOC_FLOOR, L, b),
                                                    inv_taper)
    lo = lane(p, do + D_NEG_CH_MAX, L, b) * soc_taper(lane(p, po + P_SOC_MAX, L, b) - soc,
                                                      inv_taper)
    return lo, min(hi, max(facility_load_mw, lane(p, do + D_EXPORT_CAP, L, b)))


@njit(**_INLINE)
def grid_rates(omega, p_agc, v_state, z, grid_params, governor_params, o, do, L, b):
    """:func:`~.aggregate.agc_rate` and :func:`~.aggregate.governor_rates` of lane b:
    (d p_agc/dt, d valve/dt, d lead-lag/dt [pu/s], mechanical power change [pu])."""
    d_agc = nonwindup_rate(lane(grid_params, do + D_AGC_GAIN, L, b) * omega, p_agc,
                           lane(grid_params, GR_AGC_MIN, L, b), lane(grid_params, GR_AGC_MAX, L, b))
    pref = lane(governor_params, o + GV_PREF, L, b)
    agc_group = p_agc * lane(grid_params, GR_INV_SUM_SHARE, L, b)
    u = pref + agc_group - lane(governor_params, o + GV_KM_OVER_R, L, b) * omega
    v_max = lane(governor_params, o + GV_VMAX, L, b)
    v_min = lane(governor_params, o + GV_VMIN, L, b)
    # 0 if T1 = 0
    dv = nonwindup_lag(v_state, u, lane(governor_params, o + GV_INV_T1, L, b), v_min, v_max)
    v = v_state if lane(governor_params, o + GV_T1, L, b) > 0.0 else clip(u, v_min, v_max)
    dz = (v - z) * lane(governor_params, o + GV_INV_T3, L, b)
    pm = (z + lane(governor_params, o + GV_T2_OVER_T3, L, b) * (v - z)
          - lane(governor_params, o + GV_DT, L, b) * omega)
    return d_agc, dv, dz, lane(governor_params, o + GV_SHARE, L, b) * (pm - pref)


@njit(**_INLINE)
def dc_response_lane(df, r_fast, r_sched, x_ups, x_cool, e_batt, backlog, p, po, do, L, b):
    """:func:`~.datacenter.dc_response` of lane b without a product controller: the
    derivatives (fast and scheduled reduction, cooling, UPS [MW/s], battery energy, backlog
    [MWh/s]) and the outputs (grid draw, IT, cooling, UPS power [MW], SOC, command [MW],
    active (1/0), deferred IT power [MW])."""
    it0 = lane(p, po + P_IT0, L, b)
    curtail = lane(p, po + P_CURTAIL, L, b)
    inv_taper = lane(p, po + P_INV_TAPER, L, b)
    # deadband: no response without strategy (its band is infinite), e the deviation the
    # droop acts on (a step deadband shifts by 0)
    active = abs(df) > lane(p, do + D_DB_ON, L, b)
    shift = lane(p, do + D_DB_SHIFT, L, b)
    e = df - (shift if df > 0.0 else -shift) if active else 0.0
    coordinated = lane(p, do + D_COORD, L, b) > 0.0
    s_ups = lane(p, do + D_NEG_K_UPS, L, b) * e
    s_it = lane(p, do + D_NEG_K_IT, L, b) * e
    resume = lane(p, do + D_HEADROOM, L, b) * clip(
        backlog * lane(p, po + P_INV_BACKLOG_TAPER, L, b), 0.0, 1.0)
    fast_on = coordinated & active
    c_fast = clip(s_it, -resume, curtail) if fast_on else 0.0
    inv_tau_it = lane(p, po + P_INV_TAU_IT, L, b)
    inv_tau_restore = lane(p, po + P_INV_TAU_RESTORE, L, b)
    d_fast = (c_fast - r_fast) * (inv_tau_it if fast_on else inv_tau_restore)
    lo_s = -resume - r_fast
    hi_s = curtail - r_fast
    c_sched_band = clip(s_ups, min(lo_s, 0.0), max(hi_s, 0.0)) if active else -resume
    c_sched = c_sched_band * lane(p, do + D_SCHED_COORD, L, b)
    d_sched = (c_sched - r_sched) * lane(p, po + P_INV_TAU_SCHED, L, b)
    r_it = max(r_fast + r_sched, -resume)
    p_it = it0 - r_it
    cool_target = lane(p, do + D_PUE_M1, L, b) * p_it
    p_cool = x_cool if lane(p, po + P_TAU_COOL, L, b) > 0.0 else cool_target
    d_cool = (cool_target - x_cool) * lane(p, po + P_INV_TAU_COOL, L, b)   # 0 without lag
    soc = e_batt * lane(p, po + P_INV_E, L, b)
    c_droop = s_ups - r_sched * lane(p, do + D_COORD, L, b)
    c_recharge = lane(p, do + D_NEG_RECHARGE, L, b) * soc_taper(
        lane(p, po + P_RECHARGE_TARGET, L, b) - soc, inv_taper)       # 0 without strategy
    c_ups = c_droop if active else c_recharge
    lo_u, hi_u = ups_limits_lane(soc, p_it + p_cool, p, po, do, L, b)
    c_ups = clip(c_ups, lo_u, hi_u)
    p_ups = clip(x_ups, lo_u, hi_u)
    d_ups = nonwindup_lag(x_ups, c_ups, lane(p, po + P_INV_TAU_UPS, L, b), lo_u, hi_u)
    dis_per_h = lane(p, do + D_DIS_PER_H, L, b)
    ch_per_h = lane(p, do + D_CH_PER_H, L, b)
    d_e = p_ups * (dis_per_h if p_ups > 0.0 else ch_per_h)
    d_backlog = r_it * (1.0 / 3600.0)
    empty = (backlog <= 0.0) & (d_backlog < 0.0)
    d_backlog = 0.0 if empty else d_backlog
    command = c_fast + r_sched + c_ups if active else 0.0
    return (d_fast, d_sched, d_cool, d_ups, d_e, d_backlog, p_it + p_cool - p_ups, p_it, p_cool,
            p_ups, soc, command, 1.0 if active else 0.0, r_it)


@njit(**_INLINE)
def stage_lane(s, p_dist_mw, P, go, po, do, L, b):
    """:func:`~.aggregate_fused._stage` of lane b (no measurement delay): the derivatives of
    the state tuple ``s`` and the stage's outputs, one flat tuple in the order of ``_stage``.
    The grid rows at row 0 of ``P``, the governor group's from ``go``, the data center's from
    ``po``, the derived rows from ``do``."""
    omega = s[0]
    d_agc, dv, dz, p_mech = grid_rates(omega, s[1], s[2], s[3], P, P, go, do, L, b)
    raw = omega * lane(P, GR_F0, L, b)
    d_meas = (raw - s[4]) * lane(P, po + P_INV_TAU_MEAS, L, b)    # 0 without filter
    df = s[4] if lane(P, po + P_TAU_MEAS, L, b) > 0.0 else raw
    (d_fast, d_sched, d_cool, d_ups, d_e, d_backlog, p_dc, p_it, p_cool, p_ups, soc, command,
     active, r_it) = dc_response_lane(df, s[5], s[6], s[7], s[8], s[9], s[10], P, po, do, L, b)
    d_omega = (p_mech - (p_dist_mw + (p_dc - lane(P, po + P_P0, L, b))) * lane(P, GR_INV_BASE, L, b)
               - lane(P, GR_D, L, b) * omega) * lane(P, GR_INV_2H, L, b)
    return (d_omega, d_agc, dv, dz, d_meas, d_fast, d_sched, d_ups, d_cool, d_e, d_backlog, p_dc,
            p_it, p_cool, p_ups, soc, command, active, df, r_it, p_mech)


@njit(**_INLINE)
def dc_limit_lane(f_meas, r_fast, r_sched, x_ups, x_cool, e_batt, backlog, p, po, do, L, b):
    """:func:`~.datacenter.dc_limit_lane` of lane b after a step: the data center's states
    with their limits enforced (battery window, IT reduction range, UPS limits at the new
    SOC, empty queue) and tiny values flushed to 0."""
    e_batt = clip(e_batt, lane(p, do + D_E_LO, L, b), lane(p, do + D_E_HI, L, b))
    backlog = 0.0 if backlog < 0.0 else backlog
    hi_r = lane(p, po + P_CURTAIL, L, b)
    lo_r = lane(p, do + D_LO_R, L, b)
    r_total = r_fast + r_sched
    r_low = r_sched + (lo_r - r_total) if r_total < lo_r else r_sched
    r_sched = r_sched - (r_total - hi_r) if r_total > hi_r else r_low
    p_it = lane(p, po + P_IT0, L, b) - (r_fast + r_sched)
    cool_target = lane(p, do + D_PUE_M1, L, b) * p_it
    p_cool = x_cool if lane(p, po + P_TAU_COOL, L, b) > 0.0 else cool_target
    soc = e_batt * lane(p, po + P_INV_E, L, b)
    lo_u, hi_u = ups_limits_lane(soc, p_it + p_cool, p, po, do, L, b)
    x_ups = clip(x_ups, lo_u, hi_u)
    return (flush_tiny(f_meas), flush_tiny(r_fast), flush_tiny(r_sched), flush_tiny(x_ups),
            flush_tiny(x_cool), flush_tiny(e_batt), flush_tiny(backlog))


@njit(**_INLINE)
def limited_lane(n, P, go, po, do, L, b):
    """:func:`~.aggregate_fused._limited_lane` of lane b: the RK4 result ``n`` with the limits
    after a step and the subnormal flush, then whether it is finite and not running away (one
    flat tuple of the 11 states and a bool)."""
    p_agc = clip(n[1], lane(P, GR_AGC_MIN, L, b), lane(P, GR_AGC_MAX, L, b))
    valve = clip(n[2], lane(P, go + GV_VMIN, L, b), lane(P, go + GV_VMAX, L, b)) \
        if lane(P, go + GV_T1, L, b) > 0.0 else n[2]
    f_meas, r_fast, r_sched, x_ups, x_cool, e_batt, backlog = dc_limit_lane(
        n[4], n[5], n[6], n[7], n[8], n[9], n[10], P, po, do, L, b)
    omega = flush_tiny(n[0])
    total = (omega + p_agc + valve + n[3] + f_meas + r_fast + r_sched + x_ups + x_cool
             + e_batt + backlog)
    finite = (abs(omega) < MAX_DEVIATION_PU) & (total - total == 0.0)
    return (omega, p_agc, valve, n[3], f_meas, r_fast, r_sched, x_ups, x_cool, e_batt, backlog,
            finite)
