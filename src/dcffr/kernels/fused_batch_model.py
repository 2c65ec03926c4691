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
the other kernels keep the shared functions. Results agree with them to rounding
(docs/kernels.md, aggbatch4).
"""

from __future__ import annotations

from numba import njit

from .aggregate import (GR_AGC_BETA, GR_AGC_KI, GR_AGC_MAX, GR_AGC_MIN, GR_AGC_ON, GR_D,
                        GR_F0, GR_INV_2H, GR_INV_BASE, GR_INV_SUM_SHARE, GV_DT, GV_INV_T1,
                        GV_INV_T3, GV_KM_OVER_R, GV_PREF, GV_SHARE, GV_T1, GV_T2_OVER_T3,
                        GV_VMAX, GV_VMIN)
from .blocks import (clip, deadband_continuous, deadband_step, lane, nonwindup_lag,
                     nonwindup_rate, soc_taper)
from .common import FASTMATH
from .datacenter import (P_CATCHUP, P_CURTAIL, P_DB_CONT, P_DEADBAND, P_ETA_CH,
                         P_EXPORT, P_INV_BACKLOG_TAPER, P_INV_E, P_INV_ETA_DIS, P_INV_TAPER,
                         P_INV_TAU_COOL, P_INV_TAU_IT, P_INV_TAU_MEAS, P_INV_TAU_RESTORE, P_INV_TAU_SCHED,
                         P_INV_TAU_UPS, P_IT0, P_IT_PEAK, P_K_IT, P_K_UPS, P_P0, P_PUE,
                         P_RECHARGE_MW, P_RECHARGE_TARGET, P_SCHED_ON, P_SOC_FLOOR, P_SOC_MAX,
                         P_STRATEGY, P_TAU_COOL, P_TAU_MEAS, P_UPS_CH_MAX, P_UPS_MAX)

_INLINE = dict(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)


@njit(**_INLINE)
def ups_limits_lane(soc, facility_load_mw, p, po, L, b):
    """:func:`~.datacenter._ups_limits` of lane b: (lower, upper) UPS power limits [MW]."""
    inv_taper = lane(p, po + P_INV_TAPER, L, b)
    hi = lane(p, po + P_UPS_MAX, L, b) * soc_taper(soc - lane(p, po + P_SOC_FLOOR, L, b),
                                                    inv_taper)
    lo = -lane(p, po + P_UPS_CH_MAX, L, b) * soc_taper(lane(p, po + P_SOC_MAX, L, b) - soc,
                                                       inv_taper)
    hi_no_export = min(hi, max(facility_load_mw, 0.0))
    return lo, (hi if lane(p, po + P_EXPORT, L, b) > 0.0 else hi_no_export)


@njit(**_INLINE)
def grid_rates(omega, p_agc, v_state, z, gr, gv, o, L, b):
    """:func:`~.aggregate.agc_rate` and :func:`~.aggregate.governor_rates` of lane b:
    (d p_agc/dt, d valve/dt, d lead-lag/dt [pu/s], mechanical power change [pu])."""
    d_agc = -lane(gr, GR_AGC_KI, L, b) * lane(gr, GR_AGC_BETA, L, b) * omega
    d_agc = d_agc if lane(gr, GR_AGC_ON, L, b) > 0.0 else 0.0
    d_agc = nonwindup_rate(d_agc, p_agc, lane(gr, GR_AGC_MIN, L, b), lane(gr, GR_AGC_MAX, L, b))
    pref = lane(gv, o + GV_PREF, L, b)
    agc_group = p_agc * lane(gr, GR_INV_SUM_SHARE, L, b)
    u = pref + agc_group - lane(gv, o + GV_KM_OVER_R, L, b) * omega
    v_max = lane(gv, o + GV_VMAX, L, b)
    v_min = lane(gv, o + GV_VMIN, L, b)
    dv = nonwindup_lag(v_state, u, lane(gv, o + GV_INV_T1, L, b), v_min, v_max)
    has_lag = lane(gv, o + GV_T1, L, b) > 0.0
    v = v_state if has_lag else clip(u, v_min, v_max)
    dz = (v - z) * lane(gv, o + GV_INV_T3, L, b)
    pm = z + lane(gv, o + GV_T2_OVER_T3, L, b) * (v - z) - lane(gv, o + GV_DT, L, b) * omega
    return d_agc, (dv if has_lag else 0.0), dz, lane(gv, o + GV_SHARE, L, b) * (pm - pref)


@njit(**_INLINE)
def dc_response_lane(df, r_fast, r_sched, x_ups, x_cool, e_batt, backlog, p, po, L, b):
    """:func:`~.datacenter.dc_response` of lane b without a product controller: the
    derivatives (fast and scheduled reduction, cooling, UPS [MW/s], battery energy, backlog
    [MWh/s]) and the outputs (grid draw, IT, cooling, UPS power [MW], SOC, command [MW],
    active (1/0), deferred IT power [MW])."""
    strategy = lane(p, po + P_STRATEGY, L, b)
    db = lane(p, po + P_DEADBAND, L, b)
    db_cont = lane(p, po + P_DB_CONT, L, b) > 0.0
    it0 = lane(p, po + P_IT0, L, b)
    curtail = lane(p, po + P_CURTAIL, L, b)
    inv_taper = lane(p, po + P_INV_TAPER, L, b)
    active = (abs(df) > db) & (strategy > 0.0)
    e_band = deadband_continuous(df, db) if db_cont else deadband_step(df, db)
    e = e_band if strategy > 0.0 else 0.0
    coordinated = strategy == 2.0
    s_ups = -lane(p, po + P_K_UPS, L, b) * e
    s_it = -lane(p, po + P_K_IT, L, b) * e if coordinated else 0.0
    headroom = min(lane(p, po + P_IT_PEAK, L, b) - it0, lane(p, po + P_CATCHUP, L, b))
    resume = headroom * clip(backlog * lane(p, po + P_INV_BACKLOG_TAPER, L, b), 0.0, 1.0)
    fast_on = coordinated & active
    c_fast = clip(s_it, -resume, curtail) if fast_on else 0.0
    inv_tau_it = lane(p, po + P_INV_TAU_IT, L, b)
    inv_tau_restore = lane(p, po + P_INV_TAU_RESTORE, L, b)
    inv_tau_fast = inv_tau_it if fast_on else inv_tau_restore
    d_fast = (c_fast - r_fast) * inv_tau_fast
    lo_s = -resume - r_fast
    hi_s = curtail - r_fast
    c_sched_band = clip(s_ups, min(lo_s, 0.0), max(hi_s, 0.0)) if active else -resume
    sched_on = lane(p, po + P_SCHED_ON, L, b) > 0.0
    c_sched = c_sched_band if (coordinated & sched_on) else 0.0
    d_sched = (c_sched - r_sched) * lane(p, po + P_INV_TAU_SCHED, L, b)
    r_it = max(r_fast + r_sched, -resume)
    p_it = it0 - r_it
    cool_target = (lane(p, po + P_PUE, L, b) - 1.0) * p_it
    cool_lag = lane(p, po + P_TAU_COOL, L, b) > 0.0
    p_cool = x_cool if cool_lag else cool_target
    d_cool = (cool_target - x_cool) * lane(p, po + P_INV_TAU_COOL, L, b)
    d_cool = d_cool if cool_lag else 0.0
    soc = e_batt * lane(p, po + P_INV_E, L, b)
    c_droop = s_ups - r_sched if coordinated else s_ups
    c_recharge = -lane(p, po + P_RECHARGE_MW, L, b) * soc_taper(
        lane(p, po + P_RECHARGE_TARGET, L, b) - soc, inv_taper)
    c_ups = c_droop if active else c_recharge
    c_ups = c_ups if strategy != 0.0 else 0.0
    lo_u, hi_u = ups_limits_lane(soc, p_it + p_cool, p, po, L, b)
    c_ups = clip(c_ups, lo_u, hi_u)
    p_ups = clip(x_ups, lo_u, hi_u)
    d_ups = nonwindup_lag(x_ups, c_ups, lane(p, po + P_INV_TAU_UPS, L, b), lo_u, hi_u)
    inv_eta_dis = lane(p, po + P_INV_ETA_DIS, L, b)
    eta_ch = lane(p, po + P_ETA_CH, L, b)
    eff = inv_eta_dis if p_ups > 0.0 else eta_ch
    d_e = -p_ups * eff * (1.0 / 3600.0)
    d_backlog = r_it * (1.0 / 3600.0)
    empty = (backlog <= 0.0) & (d_backlog < 0.0)
    d_backlog = 0.0 if empty else d_backlog
    command = c_fast + r_sched + c_ups if active else 0.0
    return (d_fast, d_sched, d_cool, d_ups, d_e, d_backlog, p_it + p_cool - p_ups, p_it, p_cool,
            p_ups, soc, command, 1.0 if active else 0.0, r_it)


@njit(**_INLINE)
def stage_lane(s, p_dist_mw, P, go, po, L, b):
    """:func:`~.aggregate_fused._stage` of lane b (an ideal meter: the controller acts on the
    deviation itself, the filter state has no derivative): the derivatives of the state tuple
    ``s`` and the stage's outputs, one flat tuple in the order of ``_stage``. The grid rows
    at row 0 of ``P``, the governor group's from ``go``, the data center's from ``po``."""
    omega = s[0]
    d_agc, dv, dz, p_mech = grid_rates(omega, s[1], s[2], s[3], P, P, go, L, b)
    raw = omega * lane(P, GR_F0, L, b)
    filtered = lane(P, po + P_TAU_MEAS, L, b) > 0.0
    d_meas = (raw - s[4]) * lane(P, po + P_INV_TAU_MEAS, L, b)
    df = s[4] if filtered else raw
    (d_fast, d_sched, d_cool, d_ups, d_e, d_backlog, p_dc, p_it, p_cool, p_ups, soc, command,
     active, r_it) = dc_response_lane(df, s[5], s[6], s[7], s[8], s[9], s[10], P, po, L, b)
    d_omega = (p_mech - (p_dist_mw + (p_dc - lane(P, po + P_P0, L, b))) * lane(P, GR_INV_BASE, L, b)
               - lane(P, GR_D, L, b) * omega) * lane(P, GR_INV_2H, L, b)
    return (d_omega, d_agc, dv, dz, (d_meas if filtered else 0.0), d_fast, d_sched, d_ups,
            d_cool, d_e, d_backlog, p_dc, p_it, p_cool, p_ups, soc, command, active, df, r_it,
            p_mech)
