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
def dc_initial_state(x, xo, p, po, lanes, b):
    """Steady pre-event state of lane b: no reduction, UPS idle, SOC at soc_initial, empty queue."""
    for j in range(N_STATES):
        x[(xo + j) * lanes + b] = 0.0
    x[(xo + S_P_COOL) * lanes + b] = p[(po + P_COOL0) * lanes + b]
    x[(xo + S_E_BATT) * lanes + b] = p[(po + P_SOC0) * lanes + b] * p[(po + P_E_UPS) * lanes + b]


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def measured_hz(x, xo, p, po, df_raw_hz, lanes, b):
    """Frequency deviation of lane b after the measurement filter (before any delay) [Hz]."""
    if p[(po + P_TAU_MEAS) * lanes + b] > 0.0:
        return x[(xo + S_FMEAS) * lanes + b]
    return df_raw_hz


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def _ups_limits(soc, facility_load_mw, p, po, lanes, b):
    """(lower, upper) UPS power limits of lane b [MW]: inverter rating, BMS taper at the SOC
    limits, no-export (the facility's own load caps the discharge)."""
    inv_taper = p[(po + P_INV_TAPER) * lanes + b]
    room_down = _clip((soc - p[(po + P_SOC_FLOOR) * lanes + b]) * inv_taper, 0.0, 1.0)
    room_up = _clip((p[(po + P_SOC_MAX) * lanes + b] - soc) * inv_taper, 0.0, 1.0)
    hi = p[(po + P_UPS_MAX) * lanes + b] * room_down
    lo = -p[(po + P_UPS_CH_MAX) * lanes + b] * room_up
    hi_no_export = min(hi, max(facility_load_mw, 0.0))
    return lo, (hi if p[(po + P_EXPORT) * lanes + b] > 0.0 else hi_no_export)


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def dc_eval(x, xo, p, po, df_raw_hz, ro, df_held_hz, ho, dx, out, oo, lanes):
    """Derivatives ``dx`` [state units/s] and outputs ``out`` of one data center, all lanes.

    df_raw_hz[ro + b]: deviation at the measurement point at this stage [Hz];
    df_held_hz[ho + b]: delayed controller input held over the step [Hz] (used if a delay is set).
    The lane loop is branch-free (selects of values already loaded), so that LLVM vectorises it.
    """
    for b in range(lanes):
        strategy = p[(po + P_STRATEGY) * lanes + b]
        tau_meas = p[(po + P_TAU_MEAS) * lanes + b]
        delayed = p[(po + P_DELAY_STEPS) * lanes + b] > 0.0
        db = p[(po + P_DEADBAND) * lanes + b]
        db_cont = p[(po + P_DB_CONT) * lanes + b] > 0.0
        k_ups = p[(po + P_K_UPS) * lanes + b]
        k_it = p[(po + P_K_IT) * lanes + b]
        it0 = p[(po + P_IT0) * lanes + b]
        curtail = p[(po + P_CURTAIL) * lanes + b]
        inv_tau_it = p[(po + P_INV_TAU_IT) * lanes + b]
        inv_tau_restore = p[(po + P_INV_TAU_RESTORE) * lanes + b]
        inv_tau_sched = p[(po + P_INV_TAU_SCHED) * lanes + b]
        sched_on = p[(po + P_SCHED_ON) * lanes + b] > 0.0
        tau_cool = p[(po + P_TAU_COOL) * lanes + b]
        pue = p[(po + P_PUE) * lanes + b]
        inv_taper = p[(po + P_INV_TAPER) * lanes + b]
        inv_eta_dis = p[(po + P_INV_ETA_DIS) * lanes + b]
        eta_ch = p[(po + P_ETA_CH) * lanes + b]
        recharge_mw = p[(po + P_RECHARGE_MW) * lanes + b]
        recharge_target = p[(po + P_RECHARGE_TARGET) * lanes + b]
        f_meas = x[(xo + S_FMEAS) * lanes + b]
        r_fast = x[(xo + S_R_FAST) * lanes + b]
        r_sched = x[(xo + S_R_SCHED) * lanes + b]
        x_ups = x[(xo + S_P_UPS) * lanes + b]
        x_cool = x[(xo + S_P_COOL) * lanes + b]
        backlog = x[(xo + S_BACKLOG) * lanes + b]
        raw = df_raw_hz[ro + b]
        held = df_held_hz[ho + b]

        # measurement
        filtered = tau_meas > 0.0
        d_meas = (raw - f_meas) * p[(po + P_INV_TAU_MEAS) * lanes + b]
        dx[(xo + S_FMEAS) * lanes + b] = d_meas if filtered else 0.0
        measured = f_meas if filtered else raw
        df = held if delayed else measured

        # deadband (Fig. 4): e is the deviation the droop acts on
        active = (abs(df) > db) & (strategy > 0.0)
        e_band = df - np.sign(df) * db if db_cont else df
        e = e_band if active else 0.0
        coordinated = strategy == 2.0
        s_ups = -k_ups * e                         # UPS support demand [MW], + = discharge
        s_it = -k_it * e if coordinated else 0.0

        # power above nominal IT load available to catch up deferred work [MW]
        headroom = min(p[(po + P_IT_PEAK) * lanes + b] - it0, p[(po + P_CATCHUP) * lanes + b])
        resume = headroom * _clip(backlog * p[(po + P_INV_BACKLOG_TAPER) * lanes + b], 0.0, 1.0)

        # fast IT loop (DVFS): curtail up to the non-critical share; resume only deferred work
        fast_on = coordinated & active
        c_fast = _clip(s_it, -resume, curtail) if fast_on else 0.0
        inv_tau_fast = inv_tau_it if fast_on else inv_tau_restore
        dx[(xo + S_R_FAST) * lanes + b] = (c_fast - r_fast) * inv_tau_fast

        # slow scheduler: takes over the UPS share by deferring work; catches up when in band
        lo_s = -resume - r_fast
        hi_s = curtail - r_fast
        c_sched_band = _clip(s_ups, min(lo_s, 0.0), max(hi_s, 0.0)) if active else -resume
        c_sched = c_sched_band if (coordinated & sched_on) else 0.0
        dx[(xo + S_R_SCHED) * lanes + b] = (c_sched - r_sched) * inv_tau_sched

        # IT and cooling power; catch-up (r < 0) never exceeds what the queue holds, so the
        # work done later equals the work deferred (the lag states may still be restoring)
        r_it = max(r_fast + r_sched, -resume)
        p_it = it0 - r_it
        cool_target = (pue - 1.0) * p_it
        cool_lag = tau_cool > 0.0
        p_cool = x_cool if cool_lag else cool_target
        d_cool = (cool_target - x_cool) * p[(po + P_INV_TAU_COOL) * lanes + b]
        dx[(xo + S_P_COOL) * lanes + b] = d_cool if cool_lag else 0.0

        # UPS: droop minus what the scheduler has taken over; recharge only inside the band
        soc = x[(xo + S_E_BATT) * lanes + b] * p[(po + P_INV_E) * lanes + b]
        c_droop = s_ups - r_sched if coordinated else s_ups
        c_recharge = -recharge_mw * _clip((recharge_target - soc) * inv_taper, 0.0, 1.0)
        c_ups = c_droop if active else c_recharge
        c_ups = c_ups if strategy != 0.0 else 0.0
        lo_u, hi_u = _ups_limits(soc, p_it + p_cool, p, po, lanes, b)
        c_ups = _clip(c_ups, lo_u, hi_u)
        p_ups = _clip(x_ups, lo_u, hi_u)
        d_ups = (c_ups - x_ups) * p[(po + P_INV_TAU_UPS) * lanes + b]
        windup = ((x_ups >= hi_u) & (d_ups > 0.0)) | ((x_ups <= lo_u) & (d_ups < 0.0))
        dx[(xo + S_P_UPS) * lanes + b] = 0.0 if windup else d_ups     # non-windup limiter

        # battery energy [MWh/s]: discharge draws P/eta_dis from the cells, charge stores eta_ch*P
        eff = inv_eta_dis if p_ups > 0.0 else eta_ch
        dx[(xo + S_E_BATT) * lanes + b] = -p_ups * eff * (1.0 / 3600.0)

        # work queue [MWh of IT energy]: grows by deferred work, drains by catch-up
        d_backlog = r_it * (1.0 / 3600.0)
        empty = (backlog <= 0.0) & (d_backlog < 0.0)
        dx[(xo + S_BACKLOG) * lanes + b] = 0.0 if empty else d_backlog

        out[(oo + O_P_DC) * lanes + b] = p_it + p_cool - p_ups
        out[(oo + O_P_IT) * lanes + b] = p_it
        out[(oo + O_P_COOL) * lanes + b] = p_cool
        out[(oo + O_P_UPS) * lanes + b] = p_ups
        out[(oo + O_SOC) * lanes + b] = soc
        out[(oo + O_BACKLOG) * lanes + b] = backlog
        out[(oo + O_CMD) * lanes + b] = c_fast + r_sched + c_ups if active else 0.0
        out[(oo + O_ACTIVE) * lanes + b] = 1.0 if active else 0.0
        out[(oo + O_F_MEAS) * lanes + b] = df
        out[(oo + O_DEFER) * lanes + b] = r_it


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def dc_clamp(x, xo, p, po, lanes):
    """After a step: enforce the limits exactly and flush tiny values (avoid subnormals)."""
    for b in range(lanes):
        e_ups = p[(po + P_E_UPS) * lanes + b]
        e_lo = min(p[(po + P_SOC_FLOOR) * lanes + b] * e_ups, p[(po + P_SOC0) * lanes + b] * e_ups)
        e_hi = p[(po + P_SOC_MAX) * lanes + b] * e_ups
        e_batt = _clip(x[(xo + S_E_BATT) * lanes + b], e_lo, e_hi)
        backlog = x[(xo + S_BACKLOG) * lanes + b]
        backlog = 0.0 if backlog < 0.0 else backlog
        r_fast = x[(xo + S_R_FAST) * lanes + b]
        r_sched = x[(xo + S_R_SCHED) * lanes + b]
        it0 = p[(po + P_IT0) * lanes + b]
        hi_r = p[(po + P_CURTAIL) * lanes + b]
        lo_r = -(p[(po + P_IT_PEAK) * lanes + b] - it0)
        r_total = r_fast + r_sched
        r_low = r_sched + (lo_r - r_total) if r_total < lo_r else r_sched
        r_sched = r_sched - (r_total - hi_r) if r_total > hi_r else r_low
        p_it = it0 - (r_fast + r_sched)
        x_cool = x[(xo + S_P_COOL) * lanes + b]
        p_cool = x_cool if p[(po + P_TAU_COOL) * lanes + b] > 0.0 else \
            (p[(po + P_PUE) * lanes + b] - 1.0) * p_it
        soc = e_batt * p[(po + P_INV_E) * lanes + b]
        lo_u, hi_u = _ups_limits(soc, p_it + p_cool, p, po, lanes, b)
        x_ups = _clip(x[(xo + S_P_UPS) * lanes + b], lo_u, hi_u)
        f_meas = x[(xo + S_FMEAS) * lanes + b]
        x[(xo + S_FMEAS) * lanes + b] = 0.0 if abs(f_meas) < 1e-150 else f_meas
        x[(xo + S_R_FAST) * lanes + b] = 0.0 if abs(r_fast) < 1e-150 else r_fast
        x[(xo + S_R_SCHED) * lanes + b] = 0.0 if abs(r_sched) < 1e-150 else r_sched
        x[(xo + S_P_UPS) * lanes + b] = 0.0 if abs(x_ups) < 1e-150 else x_ups
        x[(xo + S_P_COOL) * lanes + b] = 0.0 if abs(x_cool) < 1e-150 else x_cool
        x[(xo + S_E_BATT) * lanes + b] = 0.0 if abs(e_batt) < 1e-150 else e_batt
        x[(xo + S_BACKLOG) * lanes + b] = 0.0 if abs(backlog) < 1e-150 else backlog
