"""Compiled data-center dynamics shared by the aggregate and the network kernels.

Layout: structure of arrays over ``lanes`` scenarios stepped together, so that the lane
loops vectorise (SIMD). Every array is flat; entry ``j`` of lane ``b`` of a block that starts
at row offset ``o`` is ``a[(o + j) * lanes + b]``. Data center ``d``'s parameters are the
``N_PARAMS`` rows from ``po = d * N_PARAMS`` of ``p`` (float64, indices ``P_*``, rows built by
:func:`pack_datacenter`); its ``N_STATES`` states are rows ``xo + S_*`` of the state vector
``x``; its outputs rows ``oo + O_*`` (``oo = d * N_OUT``) of ``out``. With ``lanes = 1`` this is
the plain row-major layout of one scenario (``p`` = ``dcp[i].reshape(-1)``), as the network
kernel uses it. Arrays are passed whole with offsets (no slicing in the hot loop: views cost
reference counting).

Per step the caller must:

1. compute ``df_raw_hz[b]`` (frequency deviation at the measurement point, Hz) at each solver
   stage, and ``df_held_hz`` = the *delayed* controller input held over the step (only used
   when the delay parameter is > 0; maintain it with :func:`measured_hz` and a ring buffer of
   ``int(delay) + 1`` samples, initialised to 0);
2. call :func:`dc_eval` (derivatives ``dx`` and outputs ``out``, indices ``O_*``) at each stage;
3. after the step call :func:`dc_clamp` (non-windup limits, SOC window, subnormal flush).

Sign conventions: support > 0 reduces the grid draw; ``P_ups > 0`` discharges; the grid
sees ``out[O_P_DC]`` [MW] as load. Equations and corrections: ``docs/model.md``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..models.datacenter import DataCenter
from .blocks import (clip, deadband_continuous, deadband_step, flush_tiny, lane, nonwindup_lag,
                     set_lane, soc_taper, ups_limits)
from .common import FASTMATH

# --- packed parameter row -------------------------------------------------------------
(P_P0, P_IT0, P_COOL0, P_PUE, P_IT_PEAK, P_IT_IDLE, P_CURTAIL, P_K_IT, P_TAU_IT,
 P_TAU_RESTORE, P_TAU_SCHED, P_CATCHUP, P_SCHED_ON, P_BACKLOG_TAPER, P_K_UPS, P_TAU_UPS,
 P_E_UPS, P_UPS_MAX, P_UPS_CH_MAX, P_SOC_FLOOR, P_SOC_MAX, P_ETA_DIS, P_ETA_CH,
 P_EXPORT, P_RECHARGE_TARGET, P_RECHARGE_MW, P_SOC_TAPER, P_TAU_COOL, P_TAU_MEAS,
 P_DELAY_STEPS, P_DEADBAND, P_DB_CONT, P_STRATEGY, P_SOC0,
 # reciprocals, precomputed so that the hot loop multiplies instead of dividing
 P_INV_TAU_IT, P_INV_TAU_RESTORE, P_INV_TAU_SCHED, P_INV_TAU_UPS, P_INV_TAU_COOL,
 P_INV_TAU_MEAS, P_INV_TAPER, P_INV_E, P_INV_BACKLOG_TAPER, P_INV_ETA_DIS) = range(44)
N_PARAMS = 44
STRATEGIES = {"none": 0, "ups_only": 1, "coordinated": 2}

# --- state row -------------------------------------------------------------------------
S_FMEAS, S_R_FAST, S_R_SCHED, S_P_UPS, S_P_COOL, S_E_BATT, S_BACKLOG = range(7)
N_STATES = 7
STATE_NAMES = ("f_meas_dev_hz", "it_fast_reduction_mw", "it_sched_reduction_mw", "p_ups_mw",
               "p_cool_mw", "battery_energy_mwh", "backlog_mwh")

# --- outputs -----------------------------------------------------------------------------
(O_P_DC, O_P_IT, O_P_COOL, O_P_UPS, O_SOC, O_BACKLOG, O_CMD, O_ACTIVE, O_F_MEAS,
 O_DEFER) = range(10)
N_OUT = 10
OUTPUT_NAMES = ("p_dc_mw", "p_it_mw", "p_cool_mw", "p_ups_mw", "soc", "backlog_mwh",
                "command_mw", "active", "f_meas_dev_hz", "it_reduction_mw")


def pack_datacenter(dc: DataCenter, step_s: float) -> np.ndarray:
    """Packed parameter row of one data center (SI units: MW, MWh, s, Hz)."""
    p = np.zeros(N_PARAMS)
    u = dc.ups
    p[P_P0] = dc.power_mw
    p[P_IT0] = dc.it_power_mw()
    p[P_COOL0] = dc.power_mw - dc.it_power_mw()
    p[P_PUE] = dc.pue
    p[P_IT_PEAK] = dc.it_peak_mw()
    p[P_IT_IDLE] = dc.it_idle_mw()
    p[P_CURTAIL] = dc.it_curtailable_mw()
    p[P_K_IT] = dc.it.k_mw_per_hz
    p[P_TAU_IT] = dc.it.tau_s
    p[P_TAU_RESTORE] = dc.it.restore_tau_s
    p[P_TAU_SCHED] = dc.it.scheduler_tau_s
    p[P_CATCHUP] = dc.it.catchup_mw
    p[P_SCHED_ON] = 1.0 if dc.it.scheduler else 0.0
    p[P_BACKLOG_TAPER] = dc.it.backlog_taper_mwh
    p[P_K_UPS] = u.k_mw_per_hz
    p[P_TAU_UPS] = u.tau_s
    p[P_E_UPS] = u.energy_mwh
    p[P_UPS_MAX] = dc.ups_power_max_mw()
    p[P_UPS_CH_MAX] = dc.ups_charge_max_mw()
    p[P_SOC_FLOOR] = u.soc_floor()
    p[P_SOC_MAX] = u.soc_max
    p[P_ETA_DIS] = u.eta_discharge
    p[P_ETA_CH] = u.eta_charge
    p[P_EXPORT] = 1.0 if u.allow_export else 0.0
    p[P_RECHARGE_TARGET] = u.recharge_target_soc
    p[P_RECHARGE_MW] = u.recharge_power_mw
    p[P_SOC_TAPER] = u.soc_taper
    p[P_TAU_COOL] = dc.cooling.tau_s
    p[P_TAU_MEAS] = dc.measurement.filter_tau_s
    p[P_DELAY_STEPS] = float(int(round(dc.measurement.delay_s / step_s)))
    p[P_DEADBAND] = dc.control.deadband_hz
    p[P_DB_CONT] = 1.0 if dc.control.deadband_kind == "continuous" else 0.0
    p[P_STRATEGY] = float(STRATEGIES[dc.control.strategy])
    p[P_SOC0] = u.soc_initial
    p[P_INV_TAU_IT] = 1.0 / dc.it.tau_s
    p[P_INV_TAU_RESTORE] = 1.0 / dc.it.restore_tau_s
    p[P_INV_TAU_SCHED] = 1.0 / dc.it.scheduler_tau_s
    p[P_INV_TAU_UPS] = 1.0 / u.tau_s
    p[P_INV_TAU_COOL] = 1.0 / dc.cooling.tau_s if dc.cooling.tau_s > 0 else 0.0
    p[P_INV_TAU_MEAS] = 1.0 / dc.measurement.filter_tau_s if dc.measurement.filter_tau_s > 0 else 0.0
    p[P_INV_TAPER] = 1.0 / u.soc_taper
    p[P_INV_E] = 1.0 / u.energy_mwh
    p[P_INV_BACKLOG_TAPER] = 1.0 / dc.it.backlog_taper_mwh
    p[P_INV_ETA_DIS] = 1.0 / u.eta_discharge
    return p


_JIT = dict(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
_JIT_LLVM_INLINED = dict(cache=True, error_model="numpy", fastmath=FASTMATH)  # small: LLVM inlines


@njit(**_JIT_LLVM_INLINED)
def dc_initial_state(x, xo, p, po, lanes, b):
    """Steady pre-event state of lane b: no reduction, UPS idle, SOC at soc_initial, empty queue."""
    for j in range(N_STATES):
        set_lane(x, xo + j, lanes, b, 0.0)
    set_lane(x, xo + S_P_COOL, lanes, b, lane(p, po + P_COOL0, lanes, b))
    set_lane(x, xo + S_E_BATT, lanes, b,
             lane(p, po + P_SOC0, lanes, b) * lane(p, po + P_E_UPS, lanes, b))


@njit(**_JIT_LLVM_INLINED)
def measured_hz(x, xo, p, po, df_raw_hz, lanes, b):
    """Frequency deviation of lane b after the measurement filter (before any delay) [Hz]."""
    if lane(p, po + P_TAU_MEAS, lanes, b) > 0.0:
        return lane(x, xo + S_FMEAS, lanes, b)
    return df_raw_hz


@njit(**_JIT_LLVM_INLINED)
def _ups_limits(soc, facility_load_mw, p, po, lanes, b):
    """UPS power limits of lane b [MW] from its parameter rows (:func:`blocks.ups_limits`)."""
    return ups_limits(soc, facility_load_mw, lane(p, po + P_UPS_MAX, lanes, b),
                      lane(p, po + P_UPS_CH_MAX, lanes, b), lane(p, po + P_SOC_FLOOR, lanes, b),
                      lane(p, po + P_SOC_MAX, lanes, b), lane(p, po + P_INV_TAPER, lanes, b),
                      lane(p, po + P_EXPORT, lanes, b) > 0.0)


@njit(**_JIT)
def dc_rhs(x, xo, p, po, df_raw_hz, ro, df_held_hz, ho, dx, do, out, oo, stride, n_lanes):
    """Derivatives and outputs of one data center for lanes ``b < n_lanes`` of rows ``stride``
    wide; state rows from ``xo`` of ``x``, derivative rows from ``do`` of ``dx`` (see
    :func:`dc_eval`, which is this with ``do = xo`` and ``n_lanes = stride = lanes``)."""
    L = stride
    for b in range(n_lanes):
        strategy = lane(p, po + P_STRATEGY, L, b)
        delayed = lane(p, po + P_DELAY_STEPS, L, b) > 0.0
        db = lane(p, po + P_DEADBAND, L, b)
        db_cont = lane(p, po + P_DB_CONT, L, b) > 0.0
        it0 = lane(p, po + P_IT0, L, b)
        curtail = lane(p, po + P_CURTAIL, L, b)
        inv_taper = lane(p, po + P_INV_TAPER, L, b)
        f_meas = lane(x, xo + S_FMEAS, L, b)
        r_fast = lane(x, xo + S_R_FAST, L, b)
        r_sched = lane(x, xo + S_R_SCHED, L, b)
        x_ups = lane(x, xo + S_P_UPS, L, b)
        x_cool = lane(x, xo + S_P_COOL, L, b)
        backlog = lane(x, xo + S_BACKLOG, L, b)
        raw = df_raw_hz[np.uint64(ro + b)]

        # measurement
        filtered = lane(p, po + P_TAU_MEAS, L, b) > 0.0
        d_meas = (raw - f_meas) * lane(p, po + P_INV_TAU_MEAS, L, b)
        set_lane(dx, do + S_FMEAS, L, b, d_meas if filtered else 0.0)
        measured = f_meas if filtered else raw
        df = df_held_hz[np.uint64(ho + b)] if delayed else measured

        # deadband (Fig. 4): e is the deviation the droop acts on
        active = (abs(df) > db) & (strategy > 0.0)
        e_band = deadband_continuous(df, db) if db_cont else deadband_step(df, db)
        e = e_band if strategy > 0.0 else 0.0
        coordinated = strategy == 2.0
        s_ups = -lane(p, po + P_K_UPS, L, b) * e          # UPS support demand [MW], + = discharge
        s_it = -lane(p, po + P_K_IT, L, b) * e if coordinated else 0.0

        # power above nominal IT load available to catch up deferred work [MW]
        headroom = min(lane(p, po + P_IT_PEAK, L, b) - it0, lane(p, po + P_CATCHUP, L, b))
        resume = headroom * clip(backlog * lane(p, po + P_INV_BACKLOG_TAPER, L, b), 0.0, 1.0)

        # fast IT loop (DVFS): curtail up to the non-critical share; resume only deferred work
        fast_on = coordinated & active
        c_fast = clip(s_it, -resume, curtail) if fast_on else 0.0
        inv_tau_fast = lane(p, po + P_INV_TAU_IT, L, b) if fast_on else \
            lane(p, po + P_INV_TAU_RESTORE, L, b)
        set_lane(dx, do + S_R_FAST, L, b, (c_fast - r_fast) * inv_tau_fast)

        # slow scheduler: takes over the UPS share by deferring work; catches up when in band
        lo_s = -resume - r_fast
        hi_s = curtail - r_fast
        c_sched_band = clip(s_ups, min(lo_s, 0.0), max(hi_s, 0.0)) if active else -resume
        sched_on = lane(p, po + P_SCHED_ON, L, b) > 0.0
        c_sched = c_sched_band if (coordinated & sched_on) else 0.0
        set_lane(dx, do + S_R_SCHED, L, b,
                 (c_sched - r_sched) * lane(p, po + P_INV_TAU_SCHED, L, b))

        # IT and cooling power; catch-up (r < 0) never exceeds what the queue holds, so the
        # work done later equals the work deferred (the lag states may still be restoring)
        r_it = max(r_fast + r_sched, -resume)
        p_it = it0 - r_it
        cool_target = (lane(p, po + P_PUE, L, b) - 1.0) * p_it
        cool_lag = lane(p, po + P_TAU_COOL, L, b) > 0.0
        p_cool = x_cool if cool_lag else cool_target
        d_cool = (cool_target - x_cool) * lane(p, po + P_INV_TAU_COOL, L, b)
        set_lane(dx, do + S_P_COOL, L, b, d_cool if cool_lag else 0.0)

        # UPS: droop minus what the scheduler has taken over; recharge only inside the band
        soc = lane(x, xo + S_E_BATT, L, b) * lane(p, po + P_INV_E, L, b)
        c_droop = s_ups - r_sched if coordinated else s_ups
        c_recharge = -lane(p, po + P_RECHARGE_MW, L, b) * soc_taper(
            lane(p, po + P_RECHARGE_TARGET, L, b) - soc, inv_taper)
        c_ups = c_droop if active else c_recharge
        c_ups = c_ups if strategy != 0.0 else 0.0
        lo_u, hi_u = _ups_limits(soc, p_it + p_cool, p, po, L, b)
        c_ups = clip(c_ups, lo_u, hi_u)
        p_ups = clip(x_ups, lo_u, hi_u)
        set_lane(dx, do + S_P_UPS, L, b,
                 nonwindup_lag(x_ups, c_ups, lane(p, po + P_INV_TAU_UPS, L, b), lo_u, hi_u))

        # battery energy [MWh/s]: discharge draws P/eta_dis from the cells, charge stores eta_ch*P
        eff = lane(p, po + P_INV_ETA_DIS, L, b) if p_ups > 0.0 else lane(p, po + P_ETA_CH, L, b)
        set_lane(dx, do + S_E_BATT, L, b, -p_ups * eff * (1.0 / 3600.0))

        # work queue [MWh of IT energy]: grows by deferred work, drains by catch-up
        d_backlog = r_it * (1.0 / 3600.0)
        empty = (backlog <= 0.0) & (d_backlog < 0.0)
        set_lane(dx, do + S_BACKLOG, L, b, 0.0 if empty else d_backlog)

        set_lane(out, oo + O_P_DC, L, b, p_it + p_cool - p_ups)
        set_lane(out, oo + O_P_IT, L, b, p_it)
        set_lane(out, oo + O_P_COOL, L, b, p_cool)
        set_lane(out, oo + O_P_UPS, L, b, p_ups)
        set_lane(out, oo + O_SOC, L, b, soc)
        set_lane(out, oo + O_BACKLOG, L, b, backlog)
        set_lane(out, oo + O_CMD, L, b, c_fast + r_sched + c_ups if active else 0.0)
        set_lane(out, oo + O_ACTIVE, L, b, 1.0 if active else 0.0)
        set_lane(out, oo + O_F_MEAS, L, b, df)
        set_lane(out, oo + O_DEFER, L, b, r_it)


@njit(**_JIT)
def dc_eval(x, xo, p, po, df_raw_hz, ro, df_held_hz, ho, dx, out, oo, lanes):
    """Derivatives ``dx`` [state units/s] and outputs ``out`` of one data center, all lanes.

    df_raw_hz[ro + b]: deviation at the measurement point at this stage [Hz];
    df_held_hz[ho + b]: delayed controller input held over the step [Hz] (used if a delay is set).
    The lane loop is branch-free (selects of values already loaded), so that LLVM vectorises it.
    """
    dc_rhs(x, xo, p, po, df_raw_hz, ro, df_held_hz, ho, dx, xo, out, oo, lanes, lanes)


@njit(**_JIT)
def dc_limit(x, xo, p, po, stride, n_lanes):
    """After a step: enforce the limits exactly and flush tiny values (avoid subnormals);
    lanes ``b < n_lanes`` of rows ``stride`` wide (:func:`dc_clamp`: all ``lanes``)."""
    L = stride
    for b in range(n_lanes):
        e_ups = lane(p, po + P_E_UPS, L, b)
        e_lo = min(lane(p, po + P_SOC_FLOOR, L, b) * e_ups, lane(p, po + P_SOC0, L, b) * e_ups)
        e_hi = lane(p, po + P_SOC_MAX, L, b) * e_ups
        e_batt = clip(lane(x, xo + S_E_BATT, L, b), e_lo, e_hi)
        backlog = lane(x, xo + S_BACKLOG, L, b)
        backlog = 0.0 if backlog < 0.0 else backlog
        r_fast = lane(x, xo + S_R_FAST, L, b)
        r_sched = lane(x, xo + S_R_SCHED, L, b)
        it0 = lane(p, po + P_IT0, L, b)
        hi_r = lane(p, po + P_CURTAIL, L, b)
        lo_r = -(lane(p, po + P_IT_PEAK, L, b) - it0)
        r_total = r_fast + r_sched
        r_low = r_sched + (lo_r - r_total) if r_total < lo_r else r_sched
        r_sched = r_sched - (r_total - hi_r) if r_total > hi_r else r_low
        p_it = it0 - (r_fast + r_sched)
        x_cool = lane(x, xo + S_P_COOL, L, b)
        p_cool = x_cool if lane(p, po + P_TAU_COOL, L, b) > 0.0 else \
            (lane(p, po + P_PUE, L, b) - 1.0) * p_it
        soc = e_batt * lane(p, po + P_INV_E, L, b)
        lo_u, hi_u = _ups_limits(soc, p_it + p_cool, p, po, L, b)
        x_ups = clip(lane(x, xo + S_P_UPS, L, b), lo_u, hi_u)
        set_lane(x, xo + S_FMEAS, L, b, flush_tiny(lane(x, xo + S_FMEAS, L, b)))
        set_lane(x, xo + S_R_FAST, L, b, flush_tiny(r_fast))
        set_lane(x, xo + S_R_SCHED, L, b, flush_tiny(r_sched))
        set_lane(x, xo + S_P_UPS, L, b, flush_tiny(x_ups))
        set_lane(x, xo + S_P_COOL, L, b, flush_tiny(x_cool))
        set_lane(x, xo + S_E_BATT, L, b, flush_tiny(e_batt))
        set_lane(x, xo + S_BACKLOG, L, b, flush_tiny(backlog))


@njit(**_JIT)
def dc_clamp(x, xo, p, po, lanes):
    """After a step: enforce the limits exactly and flush tiny values (avoid subnormals)."""
    dc_limit(x, xo, p, po, lanes, lanes)
