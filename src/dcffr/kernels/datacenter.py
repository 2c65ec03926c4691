"""Compiled data-center dynamics shared by the aggregate and the network kernels.

A data center ``d`` is row ``d`` of a packed parameter array ``p[n_dc, N_PARAMS]`` (float64,
indices ``P_*``, rows built by :func:`pack_datacenter`) and ``N_STATES`` consecutive entries of
the scenario's state vector ``x`` starting at offset ``xo`` (indices ``S_*``). Outputs go to row
``d`` of ``out[n_dc, N_OUT]``. All functions are ``numba.njit`` and work on one data center of
one scenario; the calling kernel loops over scenarios (``prange``) and data centers. Arrays are
passed whole with indices (no slicing in the hot loop: views cost reference counting).

Per step the caller must:

1. compute ``df_raw_hz`` (frequency deviation at the measurement point, Hz) at each solver
   stage, and ``df_held_hz`` = the *delayed* controller input held over the step (only used when
   ``p[P_DELAY_STEPS] > 0``; maintain it with :func:`measured_hz` and a ring buffer of
   ``int(p[P_DELAY_STEPS]) + 1`` samples, initialised to 0);
2. call :func:`dc_eval` (derivatives ``dx`` and outputs ``out``, indices ``O_*``) at each stage;
3. after the step call :func:`dc_clamp` (non-windup limits, SOC window, subnormal flush).

Sign conventions: support > 0 reduces the grid draw; ``P_ups > 0`` discharges; the grid
sees ``out[O_P_DC]`` [MW] as load. Equations and corrections: ``docs/model.md``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

FASTMATH = {"contract", "arcp", "nsz", "reassoc", "afn"}   # not nnan/ninf: NaN checks stay valid

from ..models.datacenter import DataCenter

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


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def _clip(v, lo, hi):
    return min(max(v, lo), hi)


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def dc_initial_state(x, xo, p, d):
    """Steady pre-event state: no reduction, UPS idle, SOC at soc_initial, empty queue."""
    for j in range(N_STATES):
        x[xo + j] = 0.0
    x[xo + S_P_COOL] = p[d, P_COOL0]
    x[xo + S_E_BATT] = p[d, P_SOC0] * p[d, P_E_UPS]


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def measured_hz(x, xo, p, d, df_raw_hz):
    """Frequency deviation after the measurement filter (before any pure delay) [Hz]."""
    if p[d, P_TAU_MEAS] > 0.0:
        return x[xo + S_FMEAS]
    return df_raw_hz


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def _ups_limits(soc, p, d, facility_load_mw):
    """(lower, upper) UPS power limits [MW]: inverter rating, BMS taper at the SOC limits, no-export."""
    inv_taper = p[d, P_INV_TAPER]
    hi = p[d, P_UPS_MAX] * _clip((soc - p[d, P_SOC_FLOOR]) * inv_taper, 0.0, 1.0)
    lo = -p[d, P_UPS_CH_MAX] * _clip((p[d, P_SOC_MAX] - soc) * inv_taper, 0.0, 1.0)
    if p[d, P_EXPORT] == 0.0:
        hi = min(hi, max(facility_load_mw, 0.0))
    return lo, hi


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def _resume_available_mw(backlog_mwh, p, d):
    """Power above nominal IT load available to catch up deferred work [MW]."""
    headroom = min(p[d, P_IT_PEAK] - p[d, P_IT0], p[d, P_CATCHUP])
    return headroom * _clip(backlog_mwh * p[d, P_INV_BACKLOG_TAPER], 0.0, 1.0)


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def dc_eval(x, xo, p, d, df_raw_hz, df_held_hz, dx, out):
    """Derivatives ``dx`` [state units/s] and outputs ``out`` of one data center.

    df_raw_hz: deviation at the measurement point at this stage [Hz];
    df_held_hz: delayed controller input held over the step [Hz] (used if a delay is set).
    """
    strategy = p[d, P_STRATEGY]
    # measurement
    if p[d, P_TAU_MEAS] > 0.0:
        dx[xo + S_FMEAS] = (df_raw_hz - x[xo + S_FMEAS]) * p[d, P_INV_TAU_MEAS]
    else:
        dx[xo + S_FMEAS] = 0.0
    df = df_held_hz if p[d, P_DELAY_STEPS] > 0.0 else measured_hz(x, xo, p, d, df_raw_hz)

    # deadband (Fig. 4): e is the deviation the droop acts on
    db = p[d, P_DEADBAND]
    active = abs(df) > db and strategy > 0.0
    e = 0.0
    if active:
        e = df - np.sign(df) * db if p[d, P_DB_CONT] > 0.0 else df
    coordinated = strategy == 2.0
    s_ups = -p[d, P_K_UPS] * e                    # UPS support demand [MW], + = discharge
    s_it = -p[d, P_K_IT] * e if coordinated else 0.0

    r_fast = x[xo + S_R_FAST]
    r_sched = x[xo + S_R_SCHED]
    resume = _resume_available_mw(x[xo + S_BACKLOG], p, d)

    # fast IT loop (DVFS): curtail up to the non-critical share; resume only deferred work
    if coordinated and active:
        c_fast = _clip(s_it, -resume, p[d, P_CURTAIL])
        inv_tau_fast = p[d, P_INV_TAU_IT]
    else:
        c_fast = 0.0
        inv_tau_fast = p[d, P_INV_TAU_RESTORE]
    dx[xo + S_R_FAST] = (c_fast - r_fast) * inv_tau_fast

    # slow scheduler: takes over the UPS share by deferring work; catches up when in band
    c_sched = 0.0
    if coordinated and p[d, P_SCHED_ON] > 0.0:
        if active:
            lo = -resume - r_fast
            hi = p[d, P_CURTAIL] - r_fast
            c_sched = _clip(s_ups, min(lo, 0.0), max(hi, 0.0))
        else:
            c_sched = -resume
    dx[xo + S_R_SCHED] = (c_sched - r_sched) * p[d, P_INV_TAU_SCHED]

    # IT and cooling power; catch-up (r < 0) never exceeds what the queue holds, so the work
    # done later equals the work deferred (the lag states may still be restoring)
    r_it = max(r_fast + r_sched, -resume)
    p_it = p[d, P_IT0] - r_it
    if p[d, P_TAU_COOL] > 0.0:
        p_cool = x[xo + S_P_COOL]
        dx[xo + S_P_COOL] = ((p[d, P_PUE] - 1.0) * p_it - p_cool) * p[d, P_INV_TAU_COOL]
    else:
        p_cool = (p[d, P_PUE] - 1.0) * p_it
        dx[xo + S_P_COOL] = 0.0

    # UPS: droop minus what the scheduler has taken over; recharge only inside the band
    soc = x[xo + S_E_BATT] * p[d, P_INV_E]
    if strategy == 0.0:
        c_ups = 0.0
    elif active:
        c_ups = s_ups - r_sched if coordinated else s_ups
    else:
        c_ups = -p[d, P_RECHARGE_MW] * _clip((p[d, P_RECHARGE_TARGET] - soc) * p[d, P_INV_TAPER], 0.0, 1.0)
    lo_u, hi_u = _ups_limits(soc, p, d, p_it + p_cool)
    c_ups = _clip(c_ups, lo_u, hi_u)
    p_ups = _clip(x[xo + S_P_UPS], lo_u, hi_u)
    d_ups = (c_ups - x[xo + S_P_UPS]) * p[d, P_INV_TAU_UPS]
    if (x[xo + S_P_UPS] >= hi_u and d_ups > 0.0) or (x[xo + S_P_UPS] <= lo_u and d_ups < 0.0):
        d_ups = 0.0                           # non-windup limiter
    dx[xo + S_P_UPS] = d_ups

    # battery energy [MWh/s]: discharge draws P/eta_dis from the cells, charge stores eta_ch*P
    if p_ups > 0.0:
        dx[xo + S_E_BATT] = -p_ups * p[d, P_INV_ETA_DIS] * (1.0 / 3600.0)
    else:
        dx[xo + S_E_BATT] = -p_ups * p[d, P_ETA_CH] * (1.0 / 3600.0)

    # work queue [MWh of IT energy]: grows by deferred work, drains by catch-up
    d_backlog = r_it * (1.0 / 3600.0)
    if x[xo + S_BACKLOG] <= 0.0 and d_backlog < 0.0:
        d_backlog = 0.0
    dx[xo + S_BACKLOG] = d_backlog

    out[d, O_P_DC] = p_it + p_cool - p_ups
    out[d, O_P_IT] = p_it
    out[d, O_P_COOL] = p_cool
    out[d, O_P_UPS] = p_ups
    out[d, O_SOC] = soc
    out[d, O_BACKLOG] = x[xo + S_BACKLOG]
    out[d, O_CMD] = c_fast + r_sched + c_ups if active else 0.0
    out[d, O_ACTIVE] = 1.0 if active else 0.0
    out[d, O_F_MEAS] = df
    out[d, O_DEFER] = r_it


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def dc_clamp(x, xo, p, d):
    """After a step: enforce the limits exactly and flush tiny values (avoid subnormals)."""
    e_lo = p[d, P_SOC_FLOOR] * p[d, P_E_UPS]
    e_hi = p[d, P_SOC_MAX] * p[d, P_E_UPS]
    if p[d, P_SOC0] * p[d, P_E_UPS] < e_lo:
        e_lo = p[d, P_SOC0] * p[d, P_E_UPS]
    x[xo + S_E_BATT] = _clip(x[xo + S_E_BATT], e_lo, e_hi)
    if x[xo + S_BACKLOG] < 0.0:
        x[xo + S_BACKLOG] = 0.0
    r_total = x[xo + S_R_FAST] + x[xo + S_R_SCHED]
    hi_r = p[d, P_CURTAIL]
    lo_r = -(p[d, P_IT_PEAK] - p[d, P_IT0])
    if r_total > hi_r:
        x[xo + S_R_SCHED] -= r_total - hi_r
    elif r_total < lo_r:
        x[xo + S_R_SCHED] += lo_r - r_total
    p_it = p[d, P_IT0] - (x[xo + S_R_FAST] + x[xo + S_R_SCHED])
    p_cool = x[xo + S_P_COOL] if p[d, P_TAU_COOL] > 0.0 else (p[d, P_PUE] - 1.0) * p_it
    soc = x[xo + S_E_BATT] * p[d, P_INV_E]
    lo_u, hi_u = _ups_limits(soc, p, d, p_it + p_cool)
    x[xo + S_P_UPS] = _clip(x[xo + S_P_UPS], lo_u, hi_u)
    for i in range(N_STATES):
        if abs(x[xo + i]) < 1e-150:
            x[xo + i] = 0.0
