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

from ..models.datacenter import MAX_SERVICES, DataCenter
from .blocks import (clip, deadband_continuous, deadband_step, flush_tiny, lane, nonwindup_lag,
                     set_lane, soc_taper, ups_limits)
from .common import FASTMATH
from .measurement import N_MEAS_PARAMS, pack_measurement

# --- packed parameter row -------------------------------------------------------------
(P_P0, P_IT0, P_COOL0, P_PUE, P_IT_PEAK, P_IT_IDLE, P_CURTAIL, P_K_IT, P_TAU_IT,
 P_TAU_RESTORE, P_TAU_SCHED, P_CATCHUP, P_SCHED_ON, P_BACKLOG_TAPER, P_K_UPS, P_TAU_UPS,
 P_E_UPS, P_UPS_MAX, P_UPS_CH_MAX, P_SOC_FLOOR, P_SOC_MAX, P_ETA_DIS, P_ETA_CH,
 P_EXPORT, P_RECHARGE_TARGET, P_RECHARGE_MW, P_SOC_TAPER, P_TAU_COOL, P_TAU_MEAS,
 P_DELAY_STEPS, P_DEADBAND, P_DB_CONT, P_STRATEGY, P_SOC0,
 # reciprocals, precomputed so that the hot loop multiplies instead of dividing
 P_INV_TAU_IT, P_INV_TAU_RESTORE, P_INV_TAU_SCHED, P_INV_TAU_UPS, P_INV_TAU_COOL,
 P_INV_TAU_MEAS, P_INV_TAPER, P_INV_E, P_INV_BACKLOG_TAPER, P_INV_ETA_DIS,
 # product control (strategy "product", docs/product-control.md)
 P_ALLOC) = range(45)
ALLOCATIONS = {"ups_first": 0, "it_first": 1, "proportional": 2}
# one slot of SLOT_SIZE rows per contracted service, from P_SLOT0 + k * SLOT_SIZE; the curve
# rows SL_STEP..SL_TRIGGER are dcffr.products.curve_array() in its order
(SL_ON, SL_MW, SL_STEP, SL_SIDE, SL_DEADBAND, SL_KNEE, SL_KNEE_FRACTION, SL_FULL, SL_TRIGGER,
 SL_RATE_UP, SL_RATE_DOWN, SL_INV_TAU, SL_HOLD_S, SL_REARM_S) = range(14)
SLOT_SIZE = 14
N_SLOTS = MAX_SERVICES
P_SLOT0 = 45
#: the measurement rows (kernels.measurement M_*) after the service slots
P_MEAS0 = P_SLOT0 + N_SLOTS * SLOT_SIZE
N_PARAMS = P_MEAS0 + N_MEAS_PARAMS
STRATEGIES = {"none": 0, "ups_only": 1, "coordinated": 2, "product": 3}
#: response below which a product controller counts as idle [MW] (ends the ramp-down tail)
PRODUCT_IDLE_MW = 1e-6

# --- state row -------------------------------------------------------------------------
S_FMEAS, S_R_FAST, S_R_SCHED, S_P_UPS, S_P_COOL, S_E_BATT, S_BACKLOG = range(7)
# per service slot k: its requested response [MW] (rows S_SLOT0 + 2k) and, for a step
# product, the time since its activation began [s] (rows S_SLOT0 + 2k + 1)
S_SLOT0 = 7
N_STATES = S_SLOT0 + 2 * N_SLOTS
STATE_NAMES = ("f_meas_dev_hz", "it_fast_reduction_mw", "it_sched_reduction_mw", "p_ups_mw",
               "p_cool_mw", "battery_energy_mwh", "backlog_mwh") + tuple(
    f"service{k}_{n}" for k in range(N_SLOTS) for n in ("request_mw", "timer_s"))

# --- outputs -----------------------------------------------------------------------------
(O_P_DC, O_P_IT, O_P_COOL, O_P_UPS, O_SOC, O_BACKLOG, O_CMD, O_ACTIVE, O_F_MEAS,
 O_DEFER) = range(10)
N_OUT = 10
OUTPUT_NAMES = ("p_dc_mw", "p_it_mw", "p_cool_mw", "p_ups_mw", "soc", "backlog_mwh",
                "command_mw", "active", "f_meas_dev_hz", "it_reduction_mw")


def pack_datacenter(dc: DataCenter, step_s: float, site: int = 0,
                    dispatch=None) -> np.ndarray:
    """Packed parameter row of one data center (SI units: MW, MWh, s, Hz); ``site``: its
    index in the scenario (noise seed), ``dispatch``: the scenario's [dispatch] (central: the
    aggregator's signal replaces the site's meter, kernels.measurement)."""
    p = np.zeros(N_PARAMS)
    pack_measurement(p, P_MEAS0, dc.measurement, site, step_s, dispatch)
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
    if dc.control.strategy == "product":
        _pack_services(p, dc)
    return p


def service_timing(product) -> tuple[float, float, float]:
    """Controller timing of one product: (ramp time T_r [s], tracking lag tau [s],
    ramp-down rate [fraction of contracted MW per s]) -- docs/product-control.md.

    T_r = full_activation_s - initiation_s (full_activation_s / 2 without an initiation
    time): the request reaches full activation T_r after the deviation, which leaves the rest
    of full_activation_s to the site's own lags; tau = T_r / 5 ends the approach smoothly.
    A partial-activation point (e.g. FCR-D: 50 % by 5 s) is met the same way: the ramp reaches
    that fraction in half its time, T_r <= partial_activation_s / 2 / partial_fraction.
    """
    tim = product.timing
    t_r = (tim.full_activation_s - tim.initiation_s if tim.initiation_s is not None
           and tim.initiation_s < tim.full_activation_s else 0.5 * tim.full_activation_s)
    if tim.partial_activation_s is not None:
        t_r = min(t_r, 0.5 * tim.partial_activation_s / tim.partial_activation_fraction)
    down = tim.ramp_down_max_fraction_per_s
    return t_r, t_r / 5.0, (1.0 / t_r if down is None else down)


def soe_target_soc(dc: DataCenter) -> float:
    """State-of-energy target of a product controller (project choice, docs/product-control.md).

    Keeps, for every contracted direction, the cell energy of one full activation of each
    service (dcffr.products.required_energy_mwh) inside the SOC window: at least
    floor + E_low / (eta_dis E) and at most soc_max - eta_ch E_high / E; the midpoint of that
    band when both directions are contracted, its top (low only) or bottom (high only).
    """
    from ..products import required_energy_mwh

    u = dc.ups
    e_low = sum(required_energy_mwh(s.spec, s.contracted_mw) for s in dc.control.service
                if s.spec.sign() >= 0.0)
    e_high = sum(required_energy_mwh(s.spec, s.contracted_mw) for s in dc.control.service
                 if s.spec.sign() <= 0.0)
    lo = u.soc_floor() + e_low / (u.eta_discharge * u.energy_mwh)
    hi = u.soc_max - u.eta_charge * e_high / u.energy_mwh
    has_low = any(s.spec.sign() >= 0.0 for s in dc.control.service)
    has_high = any(s.spec.sign() <= 0.0 for s in dc.control.service)
    target = 0.5 * (lo + hi) if (has_low and has_high) else (hi if has_low else lo)
    return min(max(target, u.soc_floor()), u.soc_max)


def _pack_services(p: np.ndarray, dc: DataCenter) -> None:
    """Slots of the contracted services and the SOE target (strategy "product")."""
    from ..products import curve_array

    p[P_ALLOC] = float(ALLOCATIONS[dc.control.allocation])
    p[P_RECHARGE_TARGET] = soe_target_soc(dc)
    for k, svc in enumerate(dc.control.service):
        o = P_SLOT0 + k * SLOT_SIZE
        prod = svc.spec
        t_r, tau, down = service_timing(prod)
        p[o + SL_ON] = 1.0
        p[o + SL_MW] = svc.contracted_mw
        p[o + SL_STEP:o + SL_TRIGGER + 1] = curve_array(prod)
        p[o + SL_RATE_UP] = svc.contracted_mw / t_r
        p[o + SL_RATE_DOWN] = svc.contracted_mw * down
        p[o + SL_INV_TAU] = 1.0 / tau
        if prod.response.shape == "step":
            hold = prod.timing.full_activation_s + prod.energy.sustain_s
            ramp = 0.0 if prod.timing.ramp_down_max_fraction_per_s is None else \
                1.0 / prod.timing.ramp_down_max_fraction_per_s
            p[o + SL_HOLD_S] = hold
            p[o + SL_REARM_S] = hold + ramp + (prod.timing.reactivation_s or 0.0)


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


@njit(**_JIT_LLVM_INLINED)
def curve_fraction(df_hz, step, side, deadband, knee, knee_fraction, full, trigger):
    """Signed required fraction of a static curve (dcffr.products.fraction_from_curve for one
    deviation ``df_hz`` [Hz], without its 1 nHz rounding)."""
    if step == 1.0:
        hit = (df_hz <= trigger) if side > 0.0 else (df_hz >= trigger)
        return (1.0 if side > 0.0 else -1.0) if hit else 0.0
    a = -df_hz if side > 0.0 else (df_hz if side < 0.0 else abs(df_hz))
    if a <= deadband:
        frac = 0.0
    elif a < knee:
        frac = knee_fraction * (a - deadband) / (knee - deadband)
    elif a < full:
        frac = knee_fraction + (1.0 - knee_fraction) * (a - knee) / (full - knee)
    else:
        frac = 1.0
    sgn = 1.0 if side > 0.0 else (-1.0 if side < 0.0 else (-1.0 if df_hz > 0.0 else 1.0))
    return sgn * frac


@njit(**_JIT_LLVM_INLINED)
def service_step(x, xo, p, so, df_hz, dx, do, k, L, b):
    """Service slot ``k`` (parameters from row ``so``) of lane b: writes the derivatives of its
    request and timer, returns (request [MW], requirement is non-zero)."""
    y = lane(x, xo + S_SLOT0 + 2 * k, L, b)
    timer = lane(x, xo + S_SLOT0 + 2 * k + 1, L, b)
    mw = lane(p, so + SL_MW, L, b)
    step = lane(p, so + SL_STEP, L, b)
    frac = curve_fraction(df_hz, step, lane(p, so + SL_SIDE, L, b),
                          lane(p, so + SL_DEADBAND, L, b), lane(p, so + SL_KNEE, L, b),
                          lane(p, so + SL_KNEE_FRACTION, L, b), lane(p, so + SL_FULL, L, b),
                          lane(p, so + SL_TRIGGER, L, b))
    is_step = step == 1.0
    # a step product latches: full delivery from the trigger until hold_s, the timer runs on
    # to rearm_s (ramp-down and reactivation time) and is reset there by dc_limit
    running = is_step & ((frac != 0.0) | (timer > 0.0))
    holding = running & (timer < lane(p, so + SL_HOLD_S, L, b))
    side = lane(p, so + SL_SIDE, L, b)
    target = ((1.0 if side > 0.0 else -1.0) * mw if holding else 0.0) if is_step else mw * frac
    rate = lane(p, so + SL_RATE_UP, L, b) if abs(target) > abs(y) else \
        lane(p, so + SL_RATE_DOWN, L, b)
    set_lane(dx, do + S_SLOT0 + 2 * k, L, b,
             clip((target - y) * lane(p, so + SL_INV_TAU, L, b), -rate, rate))
    set_lane(dx, do + S_SLOT0 + 2 * k + 1, L, b, 1.0 if running else 0.0)
    return y, target != 0.0


@njit(**_JIT_LLVM_INLINED)
def allocate(request_mw, ups_lo_mw, ups_hi_mw, it_lo_mw, it_hi_mw, rule):
    """Split a requested response [MW, + = support] into (UPS, IT) commands inside their
    ranges. rule 0 ups_first: the UPS up to its limit, IT the rest; 1 it_first: the other way;
    2 proportional: in proportion to the power each has available in the request's direction."""
    if rule == 0.0:
        c_ups = clip(request_mw, ups_lo_mw, ups_hi_mw)
        return c_ups, clip(request_mw - c_ups, it_lo_mw, it_hi_mw)
    if rule == 1.0:
        c_it = clip(request_mw, it_lo_mw, it_hi_mw)
        return clip(request_mw - c_it, ups_lo_mw, ups_hi_mw), c_it
    a_ups = ups_hi_mw if request_mw >= 0.0 else -ups_lo_mw
    a_it = it_hi_mw if request_mw >= 0.0 else -it_lo_mw
    total = max(a_ups, 0.0) + max(a_it, 0.0)
    share = max(a_ups, 0.0) / total if total > 0.0 else 0.0
    return (clip(request_mw * share, ups_lo_mw, ups_hi_mw),
            clip(request_mw * (1.0 - share), it_lo_mw, it_hi_mw))


@njit(**_JIT_LLVM_INLINED)
def dc_measured(f_meas, raw_hz, held_hz, p, po, L, b):
    """Measurement of lane b: (d f_meas/dt [Hz/s], the deviation the controller acts on [Hz]).

    raw_hz: deviation at the measurement point at this stage; held_hz: the delayed input held
    over the step (used if the delay parameter is > 0); f_meas: the filter state."""
    delayed = lane(p, po + P_DELAY_STEPS, L, b) > 0.0
    filtered = lane(p, po + P_TAU_MEAS, L, b) > 0.0
    d_meas = (raw_hz - f_meas) * lane(p, po + P_INV_TAU_MEAS, L, b)
    measured = f_meas if filtered else raw_hz
    return (d_meas if filtered else 0.0), (held_hz if delayed else measured)


@njit(**_JIT)
def _dc_lane(x, xo, p, po, df_raw_hz, ro, df_held_hz, ho, dx, do, out, oo, L, b, with_products):
    """Derivatives and outputs of lane b (the body of :func:`dc_rhs`); ``with_products``
    False skips the service slots (their derivatives are set to 0)."""
    strategy = lane(p, po + P_STRATEGY, L, b)
    f_meas = lane(x, xo + S_FMEAS, L, b)
    r_fast = lane(x, xo + S_R_FAST, L, b)
    r_sched = lane(x, xo + S_R_SCHED, L, b)
    x_ups = lane(x, xo + S_P_UPS, L, b)
    x_cool = lane(x, xo + S_P_COOL, L, b)
    e_batt = lane(x, xo + S_E_BATT, L, b)
    backlog = lane(x, xo + S_BACKLOG, L, b)
    raw = df_raw_hz[np.uint64(ro + b)]

    # measurement
    d_meas, df = dc_measured(f_meas, raw, df_held_hz[np.uint64(ho + b)], p, po, L, b)
    set_lane(dx, do + S_FMEAS, L, b, d_meas)

    # product control: the contracted services' requested response [MW, + = support]
    product = strategy == 3.0
    request = 0.0
    required = False
    for k in range(N_SLOTS):
        so = po + P_SLOT0 + k * SLOT_SIZE
        if with_products and product and lane(p, so + SL_ON, L, b) > 0.0:
            y_k, required_k = service_step(x, xo, p, so, df, dx, do, k, L, b)
            request += y_k
            required = required | required_k
        else:
            set_lane(dx, do + S_SLOT0 + 2 * k, L, b, 0.0)
            set_lane(dx, do + S_SLOT0 + 2 * k + 1, L, b, 0.0)
    (d_fast, d_sched, d_cool, d_ups, d_e, d_backlog, p_dc, p_it, p_cool, p_ups, soc, command,
     active, r_it) = dc_response(df, r_fast, r_sched, x_ups, x_cool, e_batt, backlog, request,
                                 required, p, po, L, b, with_products)
    set_lane(dx, do + S_R_FAST, L, b, d_fast)
    set_lane(dx, do + S_R_SCHED, L, b, d_sched)
    set_lane(dx, do + S_P_COOL, L, b, d_cool)
    set_lane(dx, do + S_P_UPS, L, b, d_ups)
    set_lane(dx, do + S_E_BATT, L, b, d_e)
    set_lane(dx, do + S_BACKLOG, L, b, d_backlog)
    set_lane(out, oo + O_P_DC, L, b, p_dc)
    set_lane(out, oo + O_P_IT, L, b, p_it)
    set_lane(out, oo + O_P_COOL, L, b, p_cool)
    set_lane(out, oo + O_P_UPS, L, b, p_ups)
    set_lane(out, oo + O_SOC, L, b, soc)
    set_lane(out, oo + O_BACKLOG, L, b, backlog)
    set_lane(out, oo + O_CMD, L, b, command)
    set_lane(out, oo + O_ACTIVE, L, b, active)
    set_lane(out, oo + O_F_MEAS, L, b, df)
    set_lane(out, oo + O_DEFER, L, b, r_it)


@njit(**_JIT)
def dc_response(df, r_fast, r_sched, x_ups, x_cool, e_batt, backlog, request, required, p, po,
                L, b, with_products):
    """Response of lane b to the deviation ``df`` [Hz] the controller acts on, from its states
    (IT fast and scheduled reductions, UPS and cooling power [MW], battery energy, backlog
    [MWh]) and, for a product controller, the services' summed request [MW] and whether any
    is required (:func:`service_step`).

    Returns the derivatives (fast and scheduled reduction, cooling, UPS [MW/s], battery
    energy, backlog [MWh/s]) and the outputs (grid draw, IT, cooling, UPS power [MW], SOC,
    command [MW], active (1/0), deferred IT power [MW]). Branch-free (selects), so that a lane
    loop around it vectorises. ``with_products`` False: no lane has the product strategy.
    """
    strategy = lane(p, po + P_STRATEGY, L, b)
    db = lane(p, po + P_DEADBAND, L, b)
    db_cont = lane(p, po + P_DB_CONT, L, b) > 0.0
    it0 = lane(p, po + P_IT0, L, b)
    curtail = lane(p, po + P_CURTAIL, L, b)
    inv_taper = lane(p, po + P_INV_TAPER, L, b)
    # a caller without products (with_products a literal False) has no lane of the product
    # strategy: the product code below is compiled out (one select fewer per use)
    product = with_products & (strategy == 3.0)
    product_active = required | (abs(request) > PRODUCT_IDLE_MW)

    # deadband (Fig. 4): e is the deviation the droop acts on
    active = (abs(df) > db) & (strategy > 0.0)
    active = product_active if product else active
    e_band = deadband_continuous(df, db) if db_cont else deadband_step(df, db)
    e = e_band if strategy > 0.0 else 0.0
    coordinated = strategy == 2.0
    s_ups = -lane(p, po + P_K_UPS, L, b) * e          # UPS support demand [MW], + = discharge
    s_it = -lane(p, po + P_K_IT, L, b) * e if coordinated else 0.0

    # power above nominal IT load available to catch up deferred work [MW]
    headroom = min(lane(p, po + P_IT_PEAK, L, b) - it0, lane(p, po + P_CATCHUP, L, b))
    resume = headroom * clip(backlog * lane(p, po + P_INV_BACKLOG_TAPER, L, b), 0.0, 1.0)

    # product: split the request by the allocation rule within the UPS limits at the
    # present load and SOC and the IT range (curtailable share down, deferred work up)
    c_ups_product = 0.0
    c_it_product = 0.0
    if with_products and product:
        p_it_now = it0 - max(r_fast + r_sched, -resume)
        p_cool_now = x_cool if lane(p, po + P_TAU_COOL, L, b) > 0.0 else \
            (lane(p, po + P_PUE, L, b) - 1.0) * p_it_now
        soc_now = e_batt * lane(p, po + P_INV_E, L, b)
        lo_now, hi_now = _ups_limits(soc_now, p_it_now + p_cool_now, p, po, L, b)
        c_ups_product, c_it_product = allocate(request, lo_now, hi_now, -resume, curtail,
                                               lane(p, po + P_ALLOC, L, b))

    # fast IT loop (DVFS): curtail up to the non-critical share; resume only deferred work
    fast_on = (coordinated | product) & active
    c_fast = clip(s_it, -resume, curtail) if fast_on else 0.0
    c_fast = c_it_product if (product & active) else c_fast
    inv_tau_it = lane(p, po + P_INV_TAU_IT, L, b)      # both loaded, then a select of values:
    inv_tau_restore = lane(p, po + P_INV_TAU_RESTORE, L, b)   # no gather in a lane loop
    inv_tau_fast = inv_tau_it if fast_on else inv_tau_restore
    d_fast = (c_fast - r_fast) * inv_tau_fast

    # slow scheduler: takes over the UPS share by deferring work; catches up when in band
    lo_s = -resume - r_fast
    hi_s = curtail - r_fast
    c_sched_band = clip(s_ups, min(lo_s, 0.0), max(hi_s, 0.0)) if active else -resume
    sched_on = lane(p, po + P_SCHED_ON, L, b) > 0.0
    c_sched = c_sched_band if (coordinated & sched_on) else 0.0
    c_sched = (0.0 if active else -resume) if (product & sched_on) else c_sched
    d_sched = (c_sched - r_sched) * lane(p, po + P_INV_TAU_SCHED, L, b)

    # IT and cooling power; catch-up (r < 0) never exceeds what the queue holds, so the
    # work done later equals the work deferred (the lag states may still be restoring)
    r_it = max(r_fast + r_sched, -resume)
    p_it = it0 - r_it
    cool_target = (lane(p, po + P_PUE, L, b) - 1.0) * p_it
    cool_lag = lane(p, po + P_TAU_COOL, L, b) > 0.0
    p_cool = x_cool if cool_lag else cool_target
    d_cool = (cool_target - x_cool) * lane(p, po + P_INV_TAU_COOL, L, b)
    d_cool = d_cool if cool_lag else 0.0

    # UPS: droop minus what the scheduler has taken over; recharge only inside the band
    soc = e_batt * lane(p, po + P_INV_E, L, b)
    c_droop = s_ups - r_sched if coordinated else s_ups
    c_recharge = -lane(p, po + P_RECHARGE_MW, L, b) * soc_taper(
        lane(p, po + P_RECHARGE_TARGET, L, b) - soc, inv_taper)
    c_ups = c_droop if active else c_recharge
    # product: state-of-energy management towards the packed target, both ways
    c_soe = -lane(p, po + P_RECHARGE_MW, L, b) * clip(
        (lane(p, po + P_RECHARGE_TARGET, L, b) - soc) * inv_taper, -1.0, 1.0)
    c_ups = (c_ups_product if active else c_soe) if product else c_ups
    c_ups = c_ups if strategy != 0.0 else 0.0
    lo_u, hi_u = _ups_limits(soc, p_it + p_cool, p, po, L, b)
    c_ups = clip(c_ups, lo_u, hi_u)
    p_ups = clip(x_ups, lo_u, hi_u)
    d_ups = nonwindup_lag(x_ups, c_ups, lane(p, po + P_INV_TAU_UPS, L, b), lo_u, hi_u)

    # battery energy [MWh/s]: discharge draws P/eta_dis from the cells, charge stores eta_ch*P
    inv_eta_dis = lane(p, po + P_INV_ETA_DIS, L, b)
    eta_ch = lane(p, po + P_ETA_CH, L, b)
    eff = inv_eta_dis if p_ups > 0.0 else eta_ch
    d_e = -p_ups * eff * (1.0 / 3600.0)

    # work queue [MWh of IT energy]: grows by deferred work, drains by catch-up
    d_backlog = r_it * (1.0 / 3600.0)
    empty = (backlog <= 0.0) & (d_backlog < 0.0)
    d_backlog = 0.0 if empty else d_backlog

    command = c_fast + r_sched + c_ups if active else 0.0
    return (d_fast, d_sched, d_cool, d_ups, d_e, d_backlog, p_it + p_cool - p_ups, p_it, p_cool,
            p_ups, soc, request if product else command, 1.0 if active else 0.0, r_it)


@njit(**_JIT)
def dc_rhs(x, xo, p, po, df_raw_hz, ro, df_held_hz, ho, dx, do, out, oo, stride, n_lanes):
    """Derivatives and outputs of one data center for lanes ``b < n_lanes`` of rows ``stride``
    wide; state rows from ``xo`` of ``x``, derivative rows from ``do`` of ``dx`` (see
    :func:`dc_eval`, which is this with ``do = xo`` and ``n_lanes = stride = lanes``)."""
    L = stride
    any_product = False
    for b in range(n_lanes):
        any_product = any_product | (lane(p, po + P_STRATEGY, L, b) == 3.0)
    # two loops over one inlined body: with the literal False the service code is compiled
    # out, so a batch without products runs the droop loop as before (vectorised)
    if any_product:
        for b in range(n_lanes):
            _dc_lane(x, xo, p, po, df_raw_hz, ro, df_held_hz, ho, dx, do, out, oo, L, b, True)
    else:
        for b in range(n_lanes):
            _dc_lane(x, xo, p, po, df_raw_hz, ro, df_held_hz, ho, dx, do, out, oo, L, b, False)


@njit(**_JIT)
def dc_rhs_lanes(x, xo, p, po, df_raw_hz, ro, df_held_hz, ho, dx, do, out, oo, lanes,
                 with_products):
    """:func:`dc_rhs` of all ``lanes`` lanes for a caller that knows whether any lane has a
    product controller (``with_products``, a compile-time constant there): one inlined body
    instead of two, and without products no service code at all."""
    for b in range(lanes):
        _dc_lane(x, xo, p, po, df_raw_hz, ro, df_held_hz, ho, dx, do, out, oo, lanes, b,
                 with_products)


@njit(**_JIT)
def dc_eval(x, xo, p, po, df_raw_hz, ro, df_held_hz, ho, dx, out, oo, lanes):
    """Derivatives ``dx`` [state units/s] and outputs ``out`` of one data center, all lanes.

    df_raw_hz[ro + b]: deviation at the measurement point at this stage [Hz];
    df_held_hz[ho + b]: delayed controller input held over the step [Hz] (used if a delay is set).
    The lane loop is branch-free (selects of values already loaded), so that LLVM vectorises it.
    """
    dc_rhs(x, xo, p, po, df_raw_hz, ro, df_held_hz, ho, dx, xo, out, oo, lanes, lanes)


@njit(**_JIT)
def battery_window(p, po, L, b):
    """Lane b's battery energy window [MWh]: (min(soc_floor, soc_initial) E, soc_max E)."""
    e_ups = lane(p, po + P_E_UPS, L, b)
    return (min(lane(p, po + P_SOC_FLOOR, L, b) * e_ups, lane(p, po + P_SOC0, L, b) * e_ups),
            lane(p, po + P_SOC_MAX, L, b) * e_ups)


@njit(**_JIT)
def dc_limit_lane(f_meas, r_fast, r_sched, x_ups, x_cool, e_batt, backlog, p, po, L, b):
    """After a step, lane b: the states (measurement filter [Hz], fast and scheduled IT
    reduction, UPS and cooling power [MW], battery energy, backlog [MWh]) with the limits
    enforced exactly (battery window, IT reduction range, UPS limits at the new SOC, empty
    queue) and tiny values flushed to 0 (no subnormals)."""
    e_lo, e_hi = battery_window(p, po, L, b)
    return dc_limit_window(f_meas, r_fast, r_sched, x_ups, x_cool, e_batt, backlog, e_lo, e_hi,
                           True, p, po, L, b)


@njit(**_JIT)
def dc_limit_window(f_meas, r_fast, r_sched, x_ups, x_cool, e_batt, backlog, e_lo, e_hi,
                    flush_e, p, po, L, b):
    """:func:`dc_limit_lane` with the battery window ``e_lo..e_hi`` [MWh] given
    (:func:`battery_window`, e.g. once before a time loop); ``flush_e`` False leaves out the
    battery energy's flush, for a caller that knows both ends >= FLUSH_BELOW (the clipped
    energy is then never tiny: the flush would not change it)."""
    e_batt = clip(e_batt, e_lo, e_hi)
    backlog = 0.0 if backlog < 0.0 else backlog
    it0 = lane(p, po + P_IT0, L, b)
    hi_r = lane(p, po + P_CURTAIL, L, b)
    lo_r = -(lane(p, po + P_IT_PEAK, L, b) - it0)
    r_total = r_fast + r_sched
    r_low = r_sched + (lo_r - r_total) if r_total < lo_r else r_sched
    r_sched = r_sched - (r_total - hi_r) if r_total > hi_r else r_low
    p_it = it0 - (r_fast + r_sched)
    p_cool = x_cool if lane(p, po + P_TAU_COOL, L, b) > 0.0 else \
        (lane(p, po + P_PUE, L, b) - 1.0) * p_it
    soc = e_batt * lane(p, po + P_INV_E, L, b)
    lo_u, hi_u = _ups_limits(soc, p_it + p_cool, p, po, L, b)
    x_ups = clip(x_ups, lo_u, hi_u)
    return (flush_tiny(f_meas), flush_tiny(r_fast), flush_tiny(r_sched), flush_tiny(x_ups),
            flush_tiny(x_cool), flush_tiny(e_batt) if flush_e else e_batt, flush_tiny(backlog))


@njit(**_JIT)
def dc_limit(x, xo, p, po, stride, n_lanes):
    """After a step: enforce the limits exactly and flush tiny values (avoid subnormals);
    lanes ``b < n_lanes`` of rows ``stride`` wide (:func:`dc_clamp`: all ``lanes``)."""
    L = stride
    any_product = False
    for b in range(n_lanes):
        any_product = any_product | (lane(p, po + P_STRATEGY, L, b) == 3.0)
    for b in range(n_lanes):
        f_meas, r_fast, r_sched, x_ups, x_cool, e_batt, backlog = dc_limit_lane(
            lane(x, xo + S_FMEAS, L, b), lane(x, xo + S_R_FAST, L, b),
            lane(x, xo + S_R_SCHED, L, b), lane(x, xo + S_P_UPS, L, b),
            lane(x, xo + S_P_COOL, L, b), lane(x, xo + S_E_BATT, L, b),
            lane(x, xo + S_BACKLOG, L, b), p, po, L, b)
        set_lane(x, xo + S_FMEAS, L, b, f_meas)
        set_lane(x, xo + S_R_FAST, L, b, r_fast)
        set_lane(x, xo + S_R_SCHED, L, b, r_sched)
        set_lane(x, xo + S_P_UPS, L, b, x_ups)
        set_lane(x, xo + S_P_COOL, L, b, x_cool)
        set_lane(x, xo + S_E_BATT, L, b, e_batt)
        set_lane(x, xo + S_BACKLOG, L, b, backlog)
        for k in range(N_SLOTS if any_product else 0):   # slot states stay 0 otherwise
            so = po + P_SLOT0 + k * SLOT_SIZE
            timer = lane(x, xo + S_SLOT0 + 2 * k + 1, L, b)
            rearm = lane(p, so + SL_REARM_S, L, b)
            set_lane(x, xo + S_SLOT0 + 2 * k + 1, L, b, 0.0 if timer >= rearm else timer)
            set_lane(x, xo + S_SLOT0 + 2 * k, L, b, flush_tiny(lane(x, xo + S_SLOT0 + 2 * k, L, b)))


@njit(**_JIT)
def dc_clamp(x, xo, p, po, lanes):
    """After a step: enforce the limits exactly and flush tiny values (avoid subnormals)."""
    dc_limit(x, xo, p, po, lanes, lanes)
