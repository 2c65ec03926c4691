"""Reference model of one aggregate-grid scenario in plain numpy and scipy: read the physics here.

One scenario of the aggregated (single-bus) grid and its data centers, written as a
right-hand side ``rhs(t, x, u, params)`` (python-control's argument order) and integrated by
:func:`simulate_reference` with :func:`scipy.integrate.solve_ivp`. It implements
``docs/model.md`` §1–2 a second time, independently of the compiled kernels
(``dcffr.kernels``): it imports none of their code and derives its constants from the
scenario's fields itself. ``tests/test_reference_model.py`` checks every shipped aggregate
scenario against the kernel (``dcffr.simulate``) but those it lists as not compared, with the
reason (docs/model.md).

The product controller (``strategy = "product"``, docs/product-control.md: services, timing,
latching, allocation, state-of-energy management) is here too, from the product library's
curve (``dcffr.products.required_fraction``). Both drivers switch its mode at the events of
:func:`product_events`: closed loop in :func:`simulate_reference` (the curve's breakpoints and
a step product's trigger are state events of the measured frequency, its hold and re-arm
times events of its timer state, the end of an activation where the request falls to
``PRODUCT_IDLE_MW``), and open loop in :func:`simulate_prescribed_reference` (one data center
on a prescribed, held frequency), which ``tests/test_prescribed_products.py`` checks the
prescribed kernel against. A ``datacenter_trip`` (docs/datacenter-trip.md) is integrated: the
site's model runs on per unit of the site and the grid sees its MW outputs times the connected
fraction :func:`connected_fraction`.

Units. SI at the interface (MW, MWh, Hz, s). Inside the grid equations, per unit where the
field uses it: ``omega = Δf / f0`` [pu], AGC in pu of ``base_mw``, each governor group in pu
of its own rating ``share · base_mw``. Data-center states are in MW, MWh and Hz.

Signs (as everywhere in dcffr): ``size_mw > 0`` is worse for the grid, ``P_ups > 0``
discharges the battery, a "support" > 0 lowers the data center's grid draw.

State vector ``x`` (names from :func:`state_names`)::

    omega [pu], p_agc [pu of base_mw],
    per governor group g:   v_g (valve) [pu], z_g (lead-lag state) [pu]
    per data center d:      f_filt [Hz], r_fast [MW], r_sched [MW], p_ups [MW], p_cool [MW],
                            e_batt [MWh], backlog [MWh],
                            per contracted service k: request y_k [MW], timer z_k [s]

Fleets. Consecutive data centers of one structure (the same strategy, not ``"product"``, the
same deadband, meter, filter and delay, cooling and scheduler settings, no trip:
:data:`STRUCTURE_FIELDS`) form a :class:`DataCenterGroup`: :func:`datacenter_rhs` evaluates
them in one call on numpy arrays (one per state, over the members; a constant that differs is
an array too) and one deadband crossing event serves them all, since their controller input
is the same function of the frequency's past. The block helpers (:func:`clip`,
:func:`non_windup_rate`, :func:`soc_room`, ...) take floats or arrays: one implementation,
used on floats for a group of one (a product site, a tripped site, anything unusual) and on
arrays for a larger group. The 1,000-site fleet is one group of 7,000 states. The outputs are
sampled on the step grid as each piece of the integration is done; a piece's dense output is
kept only while a measurement delay can still read it.

Where this path differs from the kernel's, by design (both approximate the same
continuous-time model; the tests bound the difference):

* time integration: adaptive DOP853 instead of fixed-step RK4; the trajectory is sampled on
  the scenario's step grid ``k · step_s`` and the metrics use the same definitions as the
  kernel's (README "Metrics") on those samples;
* a step event acts at its exact time (the kernel: from the first step starting at or after
  it); the integration is split there, so no step straddles it;
* the deadband is a discrete mode per data center (per group), switched where ``|Δf_m|`` crosses
  ``deadband_hz`` (located by ``solve_ivp``'s event finder, then the integration restarts);
  the kernel evaluates ``|Δf_m| > Δf_th`` at every RK stage. A product controller's mode
  (a target or ``|R| > PRODUCT_IDLE_MW``) is switched in the same way at its events
  (:func:`product_events`), and a step product's timer is re-armed there (the kernel: its
  stages see the curve, the trigger and the hold time, the re-arm is after a step);
* the measurement delay is exact, ``Δf_m(t) = Δf_meas(t − delay_s)``, read from the dense
  output of the integration so far (a history buffer). The integration is broken into pieces
  no longer than the delay (method of steps), so the delayed value is always history, and
  at the delay-shifted times of every discontinuity. The kernel rounds the delay to whole steps
  and holds the delayed sample over a step;
* a sampled meter (``measurement.method = "window"`` or ``"pll"``, docs/measurement.md) is
  :class:`SampledMeter`, written here a second time: the window from its own list of phase
  samples, the PLL as the phase-input loop ``(φ̂, ξ)`` discretised by scipy's first-order
  hold (``cont2discrete(..., method="foh")``; the kernel steps its error states instead). The
  integration breaks at every step, where the meters sample ``Δf`` and hold their report.
  Without noise, quantisation or delay (refused here);
* a governor valve reaching or leaving its limit is located as a state event (the kink of
  ``P_m``; the valve is put on the limit there), and the jump of ``dP_m/dt`` is reported
  (``ReferenceResult.valve_kinks``); the kernel's stages run past it within a step;
* a trip, its return and the end of its ramp are time breaks of the integration, as the step
  events; the kernel's are on its step grid in the shipped cases;
* limits are non-windup (the rate is zeroed where the state sits at a limit and is pushed
  outward) and outputs are clipped to the limits; the kernel also projects the states onto
  the limits after every step. For the fixed limits (valves, AGC, the IT reduction window,
  the empty queue) the two are the same continuous-time rule. For the UPS limits that move
  with the SOC and the facility load, the kernel's lag state follows a limit moving inward at
  once, this path's state relaxes to it with the UPS lag ``tau_s`` (the output is clipped in
  both, so they differ only while the limit moves inward and briefly after it).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from scipy.integrate import solve_ivp, trapezoid
from scipy.signal import cont2discrete

from ..models.grid import AggregateGrid
from ..params import ScenarioError
from ..products import required_energy_mwh, required_fraction
from ..products.response import (CURVE_DEADBAND, CURVE_FULL, CURVE_KNEE, CURVE_SIDE,
                                 CURVE_TRIGGER, curve_array)
from ..scenario import Scenario

SECONDS_PER_HOUR = 3600.0
RECOVERY_BAND_HZ = 0.02        # README "Metrics": |Δf| <= 0.02 Hz counts as recovered
ROCOF_WINDOW_S = 0.1           # README "Metrics": RoCoF over 0.1 s
LOOK_AHEAD_S = 1e-9            # after a deadband crossing, the new mode is read this much later
DWELL_S = 1e-3                 # a mode switched twice within this long is held this long
DENSE_OUTPUT_BYTES = 64 * 2**20   # a piece's dense output at most this large (8 vectors a step)
DC_STATE_NAMES = ("f_filt_hz", "r_fast_mw", "r_sched_mw", "p_ups_mw", "p_cool_mw",
                  "e_batt_mwh", "backlog_mwh")
PRODUCT_IDLE_MW = 1e-6         # docs/product-control.md: |R| below this (no target) is idle
CURVE_ROUNDING_HZ = 1e-9       # dcffr.products rounds the deviation to 1 nHz before its curve
#: the event kinds the reference integrates; any other is refused by name
REFERENCE_EVENTS = ("generation_loss", "load_step", "power_profile", "datacenter_trip")


# --- constants, in the form the equations use --------------------------------------------

@dataclass(frozen=True)
class GovernorConstants:
    """One governor group, per unit of its rating ``share · base_mw`` (docs/model.md §1)."""

    share: float          # group rating / base_mw [1]
    p_ref_pu: float       # reference = initial mechanical output [pu]
    gain_pu: float        # Km / R [pu power per pu frequency]
    t1_s: float           # governor/valve lag T1 [s] (0: none)
    t2_s: float           # lead T2 of (1 + s T2)/(1 + s T3) [s]
    t3_s: float           # lag T3 [s]
    v_max_pu: float       # absolute valve limits [pu]
    v_min_pu: float
    dt_pu: float          # turbine damping Dt [pu/pu]


@dataclass(frozen=True)
class AgcConstants:
    """Single-area AGC: ``dP_agc/dt = −ki · β · ω``, limited to [p_min, p_max] [pu of base]."""

    ki_per_s: float
    bias_pu: float
    p_min_pu: float
    p_max_pu: float


@dataclass(frozen=True)
class DataCenterConstants:
    """One data center, SI units (docs/model.md §2; the names follow the TOML's)."""

    name: str
    power_mw: float             # pre-event grid draw P_dc0 [MW]
    it_power_mw: float          # P_it0 = power_mw / PUE [MW]
    cooling_power_mw: float     # P_cool0 = power_mw − P_it0 [MW]
    pue: float
    it_peak_mw: float           # P_peak from P_it0 = P_idle + (P_peak − P_idle) u [MW]
    it_curtailable_mw: float    # noncritical_fraction · (P_it0 − P_idle) [MW]
    it_k_mw_per_hz: float       # K_srv [MW/Hz]
    it_tau_s: float
    it_restore_tau_s: float
    scheduler: bool
    scheduler_tau_s: float
    catchup_mw: float
    backlog_taper_mwh: float
    ups_k_mw_per_hz: float      # K_UPS [MW/Hz]
    ups_tau_s: float
    energy_mwh: float
    ups_power_max_mw: float     # discharge rating (default P_it0) [MW]
    ups_charge_max_mw: float    # charge rating (default: the discharge rating) [MW]
    soc_floor: float            # max(soc_min, backup_reserve_mwh / energy_mwh)
    soc_max: float
    soc_initial: float
    eta_discharge: float
    eta_charge: float
    allow_export: bool
    recharge_target_soc: float
    recharge_power_mw: float
    soc_taper: float
    cooling_tau_s: float        # 0: cooling follows IT at once
    filter_tau_s: float         # 0: no measurement filter
    delay_s: float              # 0: no measurement delay
    deadband_hz: float
    continuous_deadband: bool   # deadband_kind == "continuous"
    strategy: str               # "none" | "ups_only" | "coordinated" | "product"
    allocation: str = "ups_first"                   # product: ups_first | it_first | proportional
    services: tuple["ServiceConstants", ...] = ()   # product: the contracted services
    soe_target_soc: float = 0.0                     # product: state-of-energy target [1]
    sampled_meter: bool = False                     # measurement.method "window" or "pll"


@dataclass(frozen=True)
class ServiceConstants:
    """One contracted service of a product controller (docs/product-control.md), SI units.

    Timing: ramp time ``T_r = full_activation_s − initiation_s`` (``full_activation_s / 2``
    without an initiation time; at most ``partial_activation_s / 2 / partial_fraction`` where
    the product has a partial point), rise rate ``C / T_r``, tracking lag ``T_r / 5``, fall rate
    ``C · ramp_down_max_fraction_per_s`` where the product sets one (else the rise rate); a
    step product holds full delivery until ``full_activation_s + sustain_s`` and re-arms
    ``1 / ramp_down_max_fraction_per_s + reactivation_s`` later."""

    product: Any                # dcffr.products.Product (its curve: required_fraction)
    contracted_mw: float
    rate_up_mw_per_s: float
    rate_down_mw_per_s: float
    tau_s: float
    step: bool
    sign: float                 # +1: low-frequency service (support), −1: high
    hold_s: float
    rearm_s: float


@dataclass(frozen=True)
class ReferenceParams:
    """Everything :func:`rhs` needs for one scenario."""

    f0_hz: float
    base_mw: float
    inertia_h_s: float
    damping_pu: float
    agc: AgcConstants | None
    governors: tuple[GovernorConstants, ...]
    datacenters: tuple[DataCenterConstants, ...]
    step_events: tuple[tuple[float, float], ...]                # (time_s, size_mw)
    profiles: tuple[tuple[np.ndarray, np.ndarray], ...]        # (time_s, power_mw), absolute time
    first_event_s: float
    trips: tuple["TripConstants | None", ...] = ()               # per data center (None: no trip)
    #: the data centers in blocks of one structure (:func:`datacenter_groups`); () : one each
    groups: tuple["DataCenterGroup", ...] = ()


@dataclass(frozen=True)
class TripConstants:
    """A ``datacenter_trip`` of one site (docs/datacenter-trip.md): ``share`` of it leaves the
    grid at ``t_trip_s``, comes back from ``t_return_s`` (inf: never) as a linear ramp lasting
    ``ramp_s`` = lost MW of the event / ``return_ramp_mw_per_s``."""

    share: float
    t_trip_s: float
    t_return_s: float
    ramp_s: float


def connected_fraction(t: float, trip: "TripConstants | None") -> float:
    """Connected fraction ``c(t) = 1 − share · w(t)`` of a site [1]: ``w`` = 0 before the trip,
    1 while off, then falling linearly to 0 over the return ramp (docs/datacenter-trip.md).
    The site's model runs on per unit of the site; the grid sees its MW outputs times ``c``."""
    if trip is None or t < trip.t_trip_s:
        return 1.0
    if t < trip.t_return_s:
        return 1.0 - trip.share
    w = clip(1.0 - (t - trip.t_return_s) / trip.ramp_s, 0.0, 1.0) if trip.ramp_s > 0.0 else 0.0
    return 1.0 - trip.share * w


def _trip_constants(scenario: Scenario) -> tuple["TripConstants | None", ...]:
    """Per data center its trip (at most one per site, validated by the scenario)."""
    trips: list[TripConstants | None] = [None] * len(scenario.datacenters)
    for e in scenario.events:
        if e.kind != "datacenter_trip":
            continue
        lost_mw = e.share * sum(scenario.datacenters[d].power_mw for d in e.sites)
        back = math.inf if e.duration_s is None else e.time_s + e.duration_s
        ramp = 0.0 if e.return_ramp_mw_per_s is None else lost_mw / e.return_ramp_mw_per_s
        for d in e.sites:
            trips[d] = TripConstants(share=e.share, t_trip_s=e.time_s, t_return_s=back,
                                     ramp_s=ramp)
    return tuple(trips)


def _governor_constants(g) -> GovernorConstants:
    # A reheat unit Km (1 + FH TR s) / (R (1 + TR s)) is the TGOV1 structure with T2 = FH TR,
    # T3 = TR (Anderson & Mirheydar 1990); its governor lag is t1_s, as the kernel uses it.
    t2, t3 = (g.fh * g.tr_s, g.tr_s) if g.kind == "reheat" else (g.t2_s, g.t3_s)
    return GovernorConstants(share=g.share, p_ref_pu=g.loading_pu, gain_pu=g.km / g.droop_pu,
                             t1_s=g.t1_s, t2_s=t2, t3_s=t3, v_max_pu=g.vmax_pu,
                             v_min_pu=g.vmin_pu, dt_pu=g.dt_pu)


def _service_constants(svc) -> ServiceConstants:
    prod, c = svc.spec, svc.contracted_mw
    tim = prod.timing
    t_r = (tim.full_activation_s - tim.initiation_s
           if tim.initiation_s is not None and tim.initiation_s < tim.full_activation_s
           else 0.5 * tim.full_activation_s)
    if tim.partial_activation_s is not None:    # reach the partial point in half its time
        t_r = min(t_r, 0.5 * tim.partial_activation_s / tim.partial_activation_fraction)
    down = tim.ramp_down_max_fraction_per_s
    hold = tim.full_activation_s + prod.energy.sustain_s
    rearm = hold + (0.0 if down is None else 1.0 / down) + (tim.reactivation_s or 0.0)
    return ServiceConstants(product=prod, contracted_mw=c, rate_up_mw_per_s=c / t_r,
                            rate_down_mw_per_s=c / t_r if down is None else c * down,
                            tau_s=t_r / 5.0, step=prod.response.shape == "step",
                            sign=1.0 if prod.direction == "low" else -1.0,
                            hold_s=hold, rearm_s=rearm)


def _soe_target_soc(dc, floor: float) -> float:
    """State-of-energy target (docs/product-control.md): inside [floor + E_low/(η_dis E),
    soc_max − η_ch E_high / E], its top (low services only), bottom (high only) or middle."""
    ups = dc.ups
    low = [s for s in dc.control.service if s.spec.direction in ("low", "both")]
    high = [s for s in dc.control.service if s.spec.direction in ("high", "both")]
    lo = floor + sum(required_energy_mwh(s.spec, s.contracted_mw) for s in low) / (
        ups.eta_discharge * ups.energy_mwh)
    hi = ups.soc_max - ups.eta_charge * sum(
        required_energy_mwh(s.spec, s.contracted_mw) for s in high) / ups.energy_mwh
    target = 0.5 * (lo + hi) if (low and high) else (hi if low else lo)
    return clip(target, floor, ups.soc_max)


def _datacenter_constants(dc) -> DataCenterConstants:
    it, ups = dc.it, dc.ups
    it0 = dc.power_mw / dc.pue
    peak = it0 / (it.idle_fraction + (1.0 - it.idle_fraction) * it.utilization)
    idle = it.idle_fraction * peak
    ups_max = it0 if ups.power_max_mw is None else ups.power_max_mw
    charge_max = ups_max if ups.charge_power_max_mw is None else ups.charge_power_max_mw
    return DataCenterConstants(
        name=dc.name, power_mw=dc.power_mw, it_power_mw=it0, cooling_power_mw=dc.power_mw - it0,
        pue=dc.pue, it_peak_mw=peak, it_curtailable_mw=it.noncritical_fraction * (it0 - idle),
        it_k_mw_per_hz=it.k_mw_per_hz, it_tau_s=it.tau_s, it_restore_tau_s=it.restore_tau_s,
        scheduler=it.scheduler, scheduler_tau_s=it.scheduler_tau_s, catchup_mw=it.catchup_mw,
        backlog_taper_mwh=it.backlog_taper_mwh, ups_k_mw_per_hz=ups.k_mw_per_hz,
        ups_tau_s=ups.tau_s, energy_mwh=ups.energy_mwh, ups_power_max_mw=ups_max,
        ups_charge_max_mw=charge_max,
        soc_floor=max(ups.soc_min, ups.backup_reserve_mwh / ups.energy_mwh),
        soc_max=ups.soc_max, soc_initial=ups.soc_initial, eta_discharge=ups.eta_discharge,
        eta_charge=ups.eta_charge, allow_export=ups.allow_export,
        recharge_target_soc=ups.recharge_target_soc, recharge_power_mw=ups.recharge_power_mw,
        soc_taper=ups.soc_taper, cooling_tau_s=dc.cooling.tau_s,
        filter_tau_s=dc.measurement.filter_tau_s, delay_s=dc.measurement.delay_s,
        deadband_hz=dc.control.deadband_hz,
        continuous_deadband=dc.control.deadband_kind == "continuous",
        strategy=dc.control.strategy, allocation=dc.control.allocation,
        services=tuple(_service_constants(s) for s in dc.control.service),
        soe_target_soc=(_soe_target_soc(dc, max(ups.soc_min, ups.backup_reserve_mwh
                                                 / ups.energy_mwh))
                        if dc.control.strategy == "product" else 0.0),
        sampled_meter=dc.measurement.method != "ideal")


def reference_params(scenario: Scenario, group: bool = True) -> ReferenceParams:
    """Constants of one aggregate-grid scenario, from its validated fields; ``group``: the
    data centers of one structure in blocks (:func:`datacenter_groups`; False: one each)."""
    grid = scenario.grid
    if not isinstance(grid, AggregateGrid):
        raise ScenarioError(f"grid.model = {grid.model!r}: the reference model needs 'aggregate'")
    for e in scenario.events:
        if e.kind not in REFERENCE_EVENTS:
            raise ScenarioError(f"event kind = {e.kind!r}: not in the reference model (it "
                                f"integrates {', '.join(REFERENCE_EVENTS)})")
    agc = None
    if grid.agc is not None:
        natural = sum(g.share * g.km / g.droop_pu for g in grid.governor) + grid.damping_pu
        bias = natural if grid.agc.bias_pu is None else grid.agc.bias_pu
        agc = AgcConstants(ki_per_s=grid.agc.ki_per_s, bias_pu=bias,
                           p_min_pu=grid.agc.p_min_mw / grid.base_mw,
                           p_max_pu=grid.agc.p_max_mw / grid.base_mw)
    steps = tuple((e.time_s, e.size_mw) for e in scenario.events
                  if e.kind in ("generation_loss", "load_step"))
    profiles = tuple((np.asarray(e.profile_time_s, float), np.asarray(e.profile_mw, float))
                     for e in scenario.events if e.kind == "power_profile")
    datacenters = tuple(_datacenter_constants(d) for d in scenario.datacenters)
    trips = _trip_constants(scenario)
    governors = tuple(_governor_constants(g) for g in grid.governor)
    return ReferenceParams(
        f0_hz=grid.f_nominal_hz, base_mw=grid.base_mw, inertia_h_s=grid.inertia_h_s,
        damping_pu=grid.damping_pu, agc=agc, governors=governors, datacenters=datacenters,
        step_events=steps, profiles=profiles,
        first_event_s=min((e.time_s for e in scenario.events), default=0.0),
        trips=trips,
        groups=datacenter_groups(datacenters, trips, 2 + 2 * len(governors), group))


# --- data centers of one structure, integrated as a block ----------------------------------

#: the fields of :class:`DataCenterConstants` that choose a branch of :func:`datacenter_rhs`
#: or define the deadband crossing ``|Δf_m| − deadband_hz`` (the meter, its filter and delay,
#: the band): the members of a group have them equal
STRUCTURE_FIELDS = ("strategy", "scheduler", "allow_export", "continuous_deadband",
                    "cooling_tau_s", "filter_tau_s", "delay_s", "deadband_hz", "sampled_meter")


@dataclass(frozen=True)
class DataCenterGroup:
    """Consecutive data centers of one structure (equal :data:`STRUCTURE_FIELDS`, no product
    controller, no trip, an ideal meter), integrated as one block: their states are contiguous
    in ``x`` (each member's 7 in turn), :func:`datacenter_rhs` evaluates them in one call on
    arrays, and one deadband crossing event serves them all. Their controller input
    ``Δf_m`` is the same function of the grid frequency's past (the same meter, filter time
    constant and delay), so it crosses the same band at the same instant for every member:
    they switch together. Anything else is a group of one, with float constants."""

    first: int                        # index of its first data center
    size: int                         # number of members m
    offset: int                       # index of its first state in x
    constants: DataCenterConstants    # the members' constants: a field that differs is an
    #                                   array of m values [units of the field]

    @property
    def members(self) -> range:
        return range(self.first, self.first + self.size)


def _groupable(dc: DataCenterConstants, trip: "TripConstants | None") -> bool:
    return dc.strategy != "product" and trip is None and not dc.sampled_meter


def _stacked_constants(members: list[DataCenterConstants]) -> DataCenterConstants:
    """One :class:`DataCenterConstants` for a group: a numeric field equal in every member
    stays a float, one that differs becomes an array; the name is the first member's."""
    first = members[0]
    for name in STRUCTURE_FIELDS:
        assert all(getattr(c, name) == getattr(first, name) for c in members), name
    fields = {}
    for name in first.__dataclass_fields__:
        values = [getattr(c, name) for c in members]
        numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
        fields[name] = (np.array(values) if numeric and any(v != values[0] for v in values)
                        else values[0])
    return DataCenterConstants(**fields)


def datacenter_groups(datacenters: tuple[DataCenterConstants, ...], trips, offset: int,
                      group: bool = True) -> tuple[DataCenterGroup, ...]:
    """The data centers as :class:`DataCenterGroup` blocks, in order: consecutive groupable
    ones of equal :data:`STRUCTURE_FIELDS` together (``group`` False: one each); ``offset``:
    index of the first data-center state in ``x``."""
    runs: list[list[int]] = []
    for d, dc in enumerate(datacenters):
        trip = trips[d] if trips else None
        prev = runs[-1][-1] if runs else None
        if (group and prev is not None and _groupable(dc, trip)
                and _groupable(datacenters[prev], trips[prev] if trips else None)
                and all(getattr(dc, f) == getattr(datacenters[prev], f)
                        for f in STRUCTURE_FIELDS)):
            runs[-1].append(d)
        else:
            runs.append([d])
    groups = []
    for run in runs:
        members = [datacenters[d] for d in run]
        groups.append(DataCenterGroup(
            first=run[0], size=len(run), offset=offset,
            constants=members[0] if len(run) == 1 else _stacked_constants(members)))
        offset += sum(datacenter_size(dc) for dc in members)
    return tuple(groups)


def _groups(params: ReferenceParams) -> tuple[DataCenterGroup, ...]:
    """The groups of ``params`` (one data center each where it has none)."""
    return params.groups or datacenter_groups(params.datacenters, params.trips,
                                              2 + 2 * len(params.governors), group=False)


def state_names(params: ReferenceParams) -> tuple[str, ...]:
    """Names of the entries of the state vector ``x``."""
    names = ["omega_pu", "p_agc_pu"]
    for g in range(len(params.governors)):
        names += [f"gov{g}_valve_pu", f"gov{g}_leadlag_pu"]
    for dc in params.datacenters:
        names += [f"{dc.name}_{n}" for n in DC_STATE_NAMES]
        names += [f"{dc.name}_service{k}_{n}" for k in range(len(dc.services))
                  for n in ("request_mw", "timer_s")]
    return tuple(names)


def initial_state(params: ReferenceParams) -> np.ndarray:
    """Pre-event steady state: ω = 0, governors at their reference, no reduction, UPS idle,
    cooling at P_cool0, battery at soc_initial, empty work queue, no service requested."""
    x = [0.0, 0.0]
    for g in params.governors:
        x += [g.p_ref_pu, g.p_ref_pu]
    for dc in params.datacenters:
        x += datacenter_initial_state(dc)
    return np.array(x)


def datacenter_initial_state(dc: DataCenterConstants) -> list[float]:
    """One data center's pre-event states (:data:`DC_STATE_NAMES`, then request [MW] and timer
    [s] of each service, all 0)."""
    return ([0.0, 0.0, 0.0, 0.0, dc.cooling_power_mw, dc.soc_initial * dc.energy_mwh, 0.0]
            + [0.0, 0.0] * len(dc.services))


def datacenter_size(dc: DataCenterConstants) -> int:
    """Number of states of one data center: 7, and 2 per contracted service."""
    return len(DC_STATE_NAMES) + 2 * len(dc.services)


# --- blocks -------------------------------------------------------------------------------

def clip(value, lower, upper):
    """``min(max(value, lower), upper)`` [unit of value]; floats or numpy arrays (elementwise,
    broadcasting: a group of data centers, :class:`DataCenterGroup`)."""
    return np.minimum(np.maximum(value, lower), upper)


def non_windup_rate(state, rate, lower, upper):
    """Rate of a non-windup limited state [unit/s]: zero where the state sits at a limit and is
    pushed outward, else ``rate`` (a non-windup limiter in the sense of IEEE Std 421.5);
    floats or numpy arrays (elementwise)."""
    pushed_out = ((state >= upper) & (rate > 0.0)) | ((state <= lower) & (rate < 0.0))
    return rate * (1.0 - pushed_out)        # (bools as 0/1: as fast on floats as on arrays)


def deadband_error_hz(df_hz, deadband_hz, continuous: bool):
    """Deviation the droop acts on once outside the band [Hz] (docs/model.md §2, paper Fig. 4):
    the whole deviation (step kind) or its excess over the band (continuous kind); floats or
    numpy arrays."""
    return df_hz - np.copysign(deadband_hz, df_hz) if continuous else df_hz


def soc_room(distance, taper):
    """BMS power factor in [0, 1] at a SOC ``distance`` from a limit: linear over ``taper``;
    floats or numpy arrays."""
    return clip(distance / taper, 0.0, 1.0)


def ups_limits_mw(soc, facility_load_mw, dc: "DataCenterConstants"):
    """(lower, upper) UPS terminal power [MW]: ``[−P_ch,max φ_ch, P_max φ_dis]`` with the BMS
    taper ``φ_dis = room(SOC − SOC_floor)``, ``φ_ch = room(SOC_max − SOC)``; without export
    also ``P_ups ≤ P_it + P_cool`` (docs/model.md §2, UPS). Floats, or a group's arrays."""
    upper = dc.ups_power_max_mw * soc_room(soc - dc.soc_floor, dc.soc_taper)
    lower = -dc.ups_charge_max_mw * soc_room(dc.soc_max - soc, dc.soc_taper)
    if not dc.allow_export:
        upper = np.minimum(upper, np.maximum(facility_load_mw, 0.0))
    return lower, upper


def allocate_mw(request_mw: float, ups_lo_mw: float, ups_hi_mw: float, it_lo_mw: float,
                it_hi_mw: float, rule: str) -> tuple[float, float]:
    """(UPS, IT) commands [MW] of a product controller's request inside their ranges
    (docs/product-control.md, "Allocation"): UPS first, IT first, or in proportion to the power
    each has available in the request's direction."""
    if rule == "ups_first":
        c_ups = clip(request_mw, ups_lo_mw, ups_hi_mw)
        return c_ups, clip(request_mw - c_ups, it_lo_mw, it_hi_mw)
    if rule == "it_first":
        c_it = clip(request_mw, it_lo_mw, it_hi_mw)
        return clip(request_mw - c_it, ups_lo_mw, ups_hi_mw), c_it
    avail_ups = max(ups_hi_mw if request_mw >= 0.0 else -ups_lo_mw, 0.0)
    avail_it = max(it_hi_mw if request_mw >= 0.0 else -it_lo_mw, 0.0)
    share = avail_ups / (avail_ups + avail_it) if avail_ups + avail_it > 0.0 else 0.0
    return (clip(request_mw * share, ups_lo_mw, ups_hi_mw),
            clip(request_mw * (1.0 - share), it_lo_mw, it_hi_mw))


def service_target_mw(svc: ServiceConstants, df_hz: float, timer_s: float
                      ) -> tuple[float, bool]:
    """(target [MW], timer running) of one service at the controller input ``df_hz``: the
    product's curve times the contracted MW, or for a step product its full MW while its
    timer (started at the trigger) is below the hold time."""
    frac = float(required_fraction(svc.product, df_hz))
    if not svc.step:
        return svc.contracted_mw * frac, False
    running = frac != 0.0 or timer_s > 0.0
    return (svc.sign * svc.contracted_mw if running and timer_s < svc.hold_s else 0.0), running


def service_rates(slots, df_hz: float, dc: DataCenterConstants
                  ) -> tuple[list[float], float, bool]:
    """Rates of the service states ``slots`` = (request y_k [MW], timer z_k [s], ...), the
    requested response R = Σ y_k [MW] and whether any target is non-zero:
    ``dy/dt = clip((target − y)/τ, −ρ, ρ)``, ρ the rise rate while |target| > |y|, else the
    fall rate; ``dz/dt = 1`` while a step product's timer runs."""
    rates, request, required = [], 0.0, False
    for k, svc in enumerate(dc.services):
        y, z = slots[2 * k], slots[2 * k + 1]
        target, running = service_target_mw(svc, df_hz, z)
        rate = svc.rate_up_mw_per_s if abs(target) > abs(y) else svc.rate_down_mw_per_s
        rates += [clip((target - y) / svc.tau_s, -rate, rate), 1.0 if running else 0.0]
        request += y
        required = required or target != 0.0
    return rates, request, required


def product_active(x_dc, df_hz: float, dc: DataCenterConstants) -> bool:
    """Mode of a product controller (docs/product-control.md): active while a service's target
    is non-zero or the request ``|R| > PRODUCT_IDLE_MW``; ``x_dc`` its states, ``df_hz`` its
    input [Hz]."""
    _, request, required = service_rates(x_dc[7:], df_hz, dc)
    return required or abs(request) > PRODUCT_IDLE_MW


def curve_breakpoints_hz(svc: ServiceConstants) -> tuple[float, ...]:
    """Deviations [Hz] where a service's target is not smooth in its input: a step product's
    trigger (the target jumps there), a curve's deadband, knee and full points on its side(s)
    (kinks).

    The curve (:func:`dcffr.products.required_fraction`) sees the deviation rounded to
    ``CURVE_ROUNDING_HZ``, so the target leaves 0 half a rounding unit beyond the deadband and
    a step product's trigger (inclusive) is reached half a unit before it: the two are placed
    there, so that the state just past the event is on its new side."""
    curve = curve_array(svc.product)
    half = 0.5 * CURVE_ROUNDING_HZ
    side = curve[CURVE_SIDE]
    if svc.step:            # low side: df <= trigger (rounded), high side: df >= trigger
        return (float(curve[CURVE_TRIGGER]) + (half if side > 0 else -half),)
    points = [float(curve[CURVE_DEADBAND]) + half] + [float(curve[i])
                                                      for i in (CURVE_KNEE, CURVE_FULL)]
    signed = ([-b for b in points] if side > 0 else points if side < 0
              else points + [-b for b in points])
    return tuple(signed)


def product_events(dc: DataCenterConstants, o: int, x, df_hz: float, active: bool,
                   df_fun=None) -> list:
    """Terminal ``solve_ivp`` events of one product controller for the next piece; its states
    are ``x[o:]``, ``df_hz`` its input there [Hz], ``active`` its mode.

    * its input ``df_fun(t, x)`` [Hz] crossing a breakpoint of a service's curve
      (:func:`curve_breakpoints_hz`), towards the side other than the one ``df_hz`` is on
      (none when the input is held over the piece: ``df_fun`` None);
    * a step product's timer reaching its hold time (its target drops) or its re-arm time
      (:func:`rearm_timers` resets it);
    * active without a target (it changes only at the events above): the request ``|R|``
      falling to ``PRODUCT_IDLE_MW``, where the mode ends (the event has ``idle = True``).
    """
    events = []
    for j, svc in enumerate(dc.services):
        iz = o + 8 + 2 * j
        if df_fun is not None:
            for b in curve_breakpoints_hz(svc):
                events.append(_event(lambda tt, xx, b=b: df_fun(tt, xx) - b,
                                     direction=-1.0 if df_hz > b else 1.0))
        if svc.step and x[iz] < svc.hold_s - 1e-9:
            events.append(_event(lambda tt, xx, iz=iz, h=svc.hold_s: xx[iz] - h))
        if svc.step:
            events.append(_event(lambda tt, xx, iz=iz, r=svc.rearm_s: xx[iz] - r))
    if active and not service_rates(x[o + 7:], df_hz, dc)[2]:
        idle = _event(lambda tt, xx: abs(sum(xx[o + 7::2][:len(dc.services)]))
                      - PRODUCT_IDLE_MW, direction=-1.0)
        idle.idle = True
        events.append(idle)
    return events


def rearm_timers(dc: DataCenterConstants, o: int, x) -> None:
    """Reset (re-arm) in place every step product's timer ``x[o + 8 + 2k]`` that has reached
    its re-arm time (to the event's rounding)."""
    for j, svc in enumerate(dc.services):
        if svc.step and x[o + 8 + 2 * j] >= svc.rearm_s - 1e-9:
            x[o + 8 + 2 * j] = 0.0


# --- one data center ------------------------------------------------------------------------

class DataCenterSignals(NamedTuple):
    """Outputs of one data center (the kernel's ``OUTPUT_NAMES``), SI units."""

    p_dc_mw: float            # grid draw P_it + P_cool − P_ups
    p_it_mw: float
    p_cool_mw: float
    p_ups_mw: float           # > 0 discharge, at the terminals
    soc: float
    backlog_mwh: float
    command_mw: float         # support commanded while active (0 in band)
    active: float             # 1 outside the deadband
    f_meas_dev_hz: float      # controller input Δf_m
    it_reduction_mw: float    # r_it = P_it0 − P_it (< 0: catch-up above nominal)


#: outputs in MW or MWh: of a tripped site, the connected part's (times ``c``); the SOC, the
#: mode and the measured deviation are per unit of the site (docs/datacenter-trip.md)
EXTENSIVE_SIGNALS = ("p_dc_mw", "p_it_mw", "p_cool_mw", "p_ups_mw", "backlog_mwh", "command_mw",
                     "it_reduction_mw")


def measured_hz(x_dc, df_raw_hz: float, dc: DataCenterConstants) -> float:
    """Deviation after the optional first-order measurement filter, before the delay [Hz]."""
    return x_dc[0] if dc.filter_tau_s > 0.0 else df_raw_hz


def datacenter_rhs(x_dc, df_raw_hz: float, df_delayed_hz: float, active: bool,
                   dc: DataCenterConstants) -> tuple[list[float], DataCenterSignals]:
    """Rates of one data center's 7 states (then, with products, 2 per service: request
    [MW], timer [s]) and its outputs (docs/model.md §2, docs/product-control.md).

    ``df_raw_hz``: deviation seen at the meter now [Hz]; ``df_delayed_hz``: the measured
    deviation at ``t − delay_s`` (used when a delay is set); ``active``: deadband mode,
    ``|Δf_m| > deadband_hz`` (product: a non-zero target or ``|R| > PRODUCT_IDLE_MW``).
    """
    f_filt, r_fast, r_sched, x_ups, x_cool, e_batt, backlog = x_dc[:7]
    d_filt = (df_raw_hz - f_filt) / dc.filter_tau_s if dc.filter_tau_s > 0.0 else 0.0
    df = df_delayed_hz if dc.delay_s > 0.0 else measured_hz(x_dc, df_raw_hz, dc)

    # coordinated controller, paper eq. 11 with corrected signs: demands in MW, > 0 = support
    on = active and dc.strategy != "none"
    coordinated = dc.strategy == "coordinated"
    error = deadband_error_hz(df, dc.deadband_hz, dc.continuous_deadband) if on else 0.0
    s_ups = -dc.ups_k_mw_per_hz * error
    s_it = -dc.it_k_mw_per_hz * error if coordinated else 0.0

    # catch-up above nominal IT power only while the queue holds deferred work [MW]
    resume = (np.minimum(dc.it_peak_mw - dc.it_power_mw, dc.catchup_mw)
              * soc_room(backlog, dc.backlog_taper_mwh))
    curtail = dc.it_curtailable_mw

    # product controller: the services' request R, split between UPS and IT at the present
    # load and SOC (docs/product-control.md); ``active`` is its mode (a target or |R| > idle)
    product = dc.strategy == "product"
    slot_rates, request, c_ups_product, c_it_product = [], 0.0, 0.0, 0.0
    if product:
        slot_rates, request, _ = service_rates(x_dc[7:], df, dc)
        p_it_now = dc.it_power_mw - np.maximum(r_fast + r_sched, -resume)
        p_cool_now = x_cool if dc.cooling_tau_s > 0.0 else (dc.pue - 1.0) * p_it_now
        lo_now, hi_now = ups_limits_mw(e_batt / dc.energy_mwh, p_it_now + p_cool_now, dc)
        c_ups_product, c_it_product = allocate_mw(request, lo_now, hi_now, -resume, curtail,
                                                  dc.allocation)

    # fast IT loop (DVFS, eq. 8 corrected): tau_it while active, restore_tau in band
    if product and on:
        c_fast, tau_fast = c_it_product, dc.it_tau_s
    elif coordinated and on:
        c_fast, tau_fast = clip(s_it, -resume, curtail), dc.it_tau_s
    else:
        c_fast, tau_fast = 0.0, dc.it_restore_tau_s
    d_fast = (c_fast - r_fast) / tau_fast

    # scheduler: defers work to take over the UPS share; in band it catches up the queue
    # (product: it only catches up, once the controller is idle)
    if product and dc.scheduler:
        c_sched = 0.0 if on else -resume
    elif coordinated and dc.scheduler:
        c_sched = (clip(s_ups, np.minimum(-resume - r_fast, 0.0),
                        np.maximum(curtail - r_fast, 0.0)) if on else -resume)
    else:
        c_sched = 0.0
    d_sched = (c_sched - r_sched) / dc.scheduler_tau_s

    # the total reduction stays in [-(P_peak - P_it0), curtail]: at a bound the scheduler
    # gives way (IT power never exceeds P_peak, never drops below the critical load)
    r_low, r_high = -(dc.it_peak_mw - dc.it_power_mw), curtail
    r_total = r_fast + r_sched
    d_total = d_fast + d_sched
    d_sched = d_sched - (d_total - non_windup_rate(r_total, d_total, r_low, r_high))
    r_it = np.maximum(clip(r_total, r_low, r_high), -resume)  # catch-up never exceeds the queue
    p_it = dc.it_power_mw - r_it

    # cooling follows the IT heat through the PUE
    cool_target = (dc.pue - 1.0) * p_it
    if dc.cooling_tau_s > 0.0:
        p_cool, d_cool = x_cool, (cool_target - x_cool) / dc.cooling_tau_s
    else:
        p_cool, d_cool = cool_target, 0.0

    # UPS (eq. 9 corrected): droop less what the scheduler took over; recharge in band
    soc = e_batt / dc.energy_mwh
    if dc.strategy == "none":
        c_ups = 0.0
    elif product:      # the request's UPS share; idle: state-of-energy management, both ways
        c_ups = c_ups_product if on else -dc.recharge_power_mw * clip(
            (dc.soe_target_soc - soc) / dc.soc_taper, -1.0, 1.0)
    elif on:
        c_ups = s_ups - r_sched if coordinated else s_ups
    else:
        c_ups = -dc.recharge_power_mw * soc_room(dc.recharge_target_soc - soc, dc.soc_taper)
    lower, upper = ups_limits_mw(soc, p_it + p_cool, dc)
    c_ups = clip(c_ups, lower, upper)
    p_ups = clip(x_ups, lower, upper)
    d_ups = non_windup_rate(x_ups, (c_ups - x_ups) / dc.ups_tau_s, lower, upper)

    # battery (eq. 10 corrected) [MWh/s]: the cells give P/eta_dis, store eta_ch of the charge
    d_energy = np.where(p_ups > 0.0, -p_ups / dc.eta_discharge,
                        -p_ups * dc.eta_charge)[()] / SECONDS_PER_HOUR

    # work queue [MWh of IT energy]: deferred work enters, catch-up drains, never below empty
    d_backlog = non_windup_rate(backlog, r_it / SECONDS_PER_HOUR, 0.0, math.inf)

    rates = [d_filt, d_fast, d_sched, d_ups, d_cool, d_energy, d_backlog] + slot_rates
    command = request if product else (c_fast + r_sched + c_ups if on else 0.0)
    signals = DataCenterSignals(
        p_dc_mw=p_it + p_cool - p_ups, p_it_mw=p_it, p_cool_mw=p_cool, p_ups_mw=p_ups, soc=soc,
        backlog_mwh=backlog, command_mw=command,
        active=1.0 if on else 0.0, f_meas_dev_hz=df, it_reduction_mw=r_it)
    return rates, signals


# --- the whole scenario ---------------------------------------------------------------------

class Inputs(NamedTuple):
    """Inputs ``u`` of :func:`rhs` at time t."""

    p_disturbance_mw: float            # sum of the events [MW] (> 0: worse for the grid)
    df_delayed_hz: tuple[float, ...]   # per data center: measured Δf at t − delay_s [Hz]
    active: tuple[bool, ...]           # per data center: deadband mode (|Δf_m| > deadband_hz)
    df_meter_hz: tuple[float, ...] = ()   # per data center: its sampled meter's report (NaN: ideal)


class SampledMeter:
    """A window or PLL meter of one site (docs/measurement.md), sampled every ``step_s``:
    :meth:`sample` takes the deviation at the sample [Hz] and returns the report, held until
    the next sample. The phase ``φ = 2π ∫ Δf dt`` is advanced by the trapezoid rule (linear
    between samples); the system is at rest before t = 0."""

    def __init__(self, measurement, step_s: float):
        self.method = measurement.method
        self.h = step_s
        self.window = max(1, int(round(measurement.window_s / step_s)))
        self.interval = max(1, int(round(measurement.interval_s / step_s)))
        self.k = 0
        self.phase = [0.0]                   # φ at samples 0, 1, ... [rad]
        self.df_prev = 0.0
        self.report = 0.0
        wn = 2.0 * math.pi * measurement.bandwidth_hz
        kp, ki = 2.0 * measurement.damping * wn, wn * wn
        # phase-input loop: dφ̂/dt = Kp (φ − φ̂) + ξ, dξ/dt = Ki (φ − φ̂), ω̂ = Kp (φ − φ̂) + ξ
        a = np.array([[-kp, 1.0], [-ki, 0.0]])
        b = np.array([[kp], [ki]])
        c = np.array([[-kp, 1.0]])
        d = np.array([[kp]])
        self.ad, self.bd, self.cd, self.dd, _ = cont2discrete((a, b, c, d), step_s, method="foh")
        self.z = np.zeros(2)                 # the discretised loop's state (at rest)

    def sample(self, df_hz: float) -> float:
        if self.k > 0:
            self.phase.append(self.phase[-1] + math.pi * (self.df_prev + df_hz) * self.h)
        phi = self.phase[-1]
        if self.method == "window":
            j = self.k - self.window
            old = self.phase[j] if j >= 0 else 0.0
            if self.k % self.interval == 0:
                self.report = (phi - old) / (2.0 * math.pi * self.window * self.h)
        else:
            omega = float(self.cd[0] @ self.z + self.dd[0, 0] * phi)
            self.z = self.ad @ self.z + self.bd[:, 0] * phi
            self.report = omega / (2.0 * math.pi)
        self.df_prev = df_hz
        self.k += 1
        return self.report


def disturbance_mw(t: float, params: ReferenceParams) -> float:
    """Extra load at t [MW]: the step events from their time on, plus the piecewise-linear
    profiles (held beyond their ends)."""
    total = sum(size for time, size in params.step_events if t >= time)
    for times, power in params.profiles:
        total += float(np.interp(t, times, power))
    return total


def _evaluate(t: float, x, u: Inputs, params: ReferenceParams):
    """Rates and outputs of the whole scenario (used by :func:`rhs` and :func:`outputs`):
    the rates ``dx/dt``, the grid's signals and, per :class:`DataCenterGroup`, its
    :class:`DataCenterSignals` (floats, or arrays over its members) and connected fraction."""
    x = np.asarray(x, dtype=float)
    xs = x.tolist()                     # Python floats: fast scalars (the grid, groups of one)
    omega, p_agc = xs[0], xs[1]
    rates = np.zeros(len(xs))
    # AGC (single area): integral of the area control error β ω, non-windup limited
    if params.agc is not None:
        a = params.agc
        rates[1] = non_windup_rate(p_agc, -a.ki_per_s * a.bias_pu * omega, a.p_min_pu, a.p_max_pu)
    # governor groups, TGOV1 structure (docs/model.md §1), pu of each group's rating
    sum_share = sum(g.share for g in params.governors)
    p_mech_pu = 0.0
    i = 2
    for g in params.governors:
        v_state, z = xs[i], xs[i + 1]
        u_gov = g.p_ref_pu + p_agc / sum_share - g.gain_pu * omega
        if g.t1_s > 0.0:
            v = v_state
            d_v = non_windup_rate(v_state, (u_gov - v_state) / g.t1_s, g.v_min_pu, g.v_max_pu)
        else:
            v, d_v = clip(u_gov, g.v_min_pu, g.v_max_pu), 0.0
        d_z = (v - z) / g.t3_s
        p_mech = z + g.t2_s / g.t3_s * (v - z) - g.dt_pu * omega
        p_mech_pu += g.share * (p_mech - g.p_ref_pu)
        rates[i:i + 2] = d_v, d_z
        i += 2
    # data centers, all seeing the system frequency; a group's members in one call
    df_hz = omega * params.f0_hz
    dc_change_mw = 0.0
    blocks = []
    for grp in _groups(params):
        d, dc, o = grp.first, grp.constants, grp.offset
        n = datacenter_size(dc)
        meter = u.df_meter_hz[d] if u.df_meter_hz else math.nan
        # a group of one on floats, a larger one on arrays (state, member): row k of x_dc
        # holds every member's state k
        x_dc = xs[o:o + n] if grp.size == 1 else x[o:o + n * grp.size].reshape(grp.size, n).T
        dc_rates, sig = datacenter_rhs(x_dc, df_hz if math.isnan(meter) else meter,
                                       u.df_delayed_hz[d], u.active[d], dc)
        c = connected_fraction(t, params.trips[d]) if params.trips else 1.0
        if c != 1.0:     # a trip: the grid sees the connected part's MW and MWh
            sig = sig._replace(**{name: c * getattr(sig, name) for name in EXTENSIVE_SIGNALS})
        blocks.append((grp, sig, c))
        if grp.size == 1:
            rates[o:o + n] = dc_rates
            dc_change_mw += float(sig.p_dc_mw - dc.power_mw)
        else:
            block = np.empty((n, grp.size))
            for k, r in enumerate(dc_rates):
                block[k] = r                    # (a rate the same for all: a float)
            rates[o:o + n * grp.size] = block.T.ravel()
            dc_change_mw += float(np.sum(sig.p_dc_mw - dc.power_mw))
    # swing equation on base_mw: 2H dω/dt = ΔPm − (P_dist + ΔP_dc)/base − D ω
    rates[0] = (p_mech_pu - (u.p_disturbance_mw + dc_change_mw) / params.base_mw
                - params.damping_pu * omega) / (2.0 * params.inertia_h_s)
    grid = {"frequency_hz": params.f0_hz * (1.0 + omega), "p_mech_mw": p_mech_pu * params.base_mw,
            "p_disturbance_mw": u.p_disturbance_mw, "p_agc_mw": p_agc * params.base_mw}
    return rates, grid, blocks


def rhs(t: float, x: np.ndarray, u: Inputs, params: ReferenceParams) -> np.ndarray:
    """State derivatives dx/dt of one scenario at time t [state units / s]."""
    return _evaluate(t, x, u, params)[0]


def _member_signals(blocks):
    """Per data center (in order): (its signals' values as floats, connected fraction)."""
    for grp, sig, c in blocks:
        columns = [np.broadcast_to(np.asarray(v, dtype=float), (grp.size,)) for v in sig]
        for j in range(grp.size):
            yield [float(col[j]) for col in columns], c


def outputs(t: float, x: np.ndarray, u: Inputs, params: ReferenceParams) -> dict[str, float]:
    """Named outputs at time t: the grid signals, then each data center's (prefixed
    ``<name>_`` when there are several, as ``dcffr.simulate`` names them)."""
    _, grid, blocks = _evaluate(t, x, u, params)
    out = dict(grid)
    prefix = len(params.datacenters) > 1
    for dc, (values, c) in zip(params.datacenters, _member_signals(blocks)):
        for name, value in (*zip(DataCenterSignals._fields, values), ("connected_fraction", c)):
            out[f"{dc.name}_{name}" if prefix else name] = value
    return out


class _Recorder:
    """The outputs on the sample grid, filled piece by piece as the integration goes: the grid
    signals, and per data-center signal a (sample, data center) array [SI units]."""

    DC_NAMES = DataCenterSignals._fields + ("connected_fraction",)

    def __init__(self, time_s: np.ndarray, params: ReferenceParams):
        self.params = params
        n, m = len(time_s), len(params.datacenters)
        self.grid = {name: np.zeros(n) for name in ("frequency_hz", "p_mech_mw",
                                                   "p_disturbance_mw", "p_agc_mw")}
        self.dc = {name: np.zeros((n, m), order="F") for name in self.DC_NAMES}

    def record(self, k: int, t: float, x, u: Inputs) -> None:
        """The outputs at sample k (time t, state x, inputs u)."""
        _, grid, blocks = _evaluate(t, x, u, self.params)
        for name, value in grid.items():
            self.grid[name][k] = value
        for grp, sig, c in blocks:
            cols = slice(grp.first, grp.first + grp.size)
            for name, value in zip(DataCenterSignals._fields, sig):
                self.dc[name][k, cols] = value
            self.dc["connected_fraction"][k, cols] = c

    def signals(self) -> dict[str, np.ndarray]:
        """Named trajectories, as :func:`outputs` names them."""
        out = dict(self.grid)
        prefix = len(self.params.datacenters) > 1
        for d, dc in enumerate(self.params.datacenters):
            for name in self.DC_NAMES:
                out[f"{dc.name}_{name}" if prefix else name] = self.dc[name][:, d]
        return out


# --- integration ------------------------------------------------------------------------------

@dataclass(frozen=True)
class ReferenceResult:
    """Trajectories sampled at ``time_s`` (the scenario's step grid) and the metrics."""

    time_s: np.ndarray
    signals: dict[str, np.ndarray]
    metrics: dict[str, float | None]
    n_segments: int               # pieces of integration (events, switches, delay, memory)
    #: (time [s], jump of dP_m/dt [MW/s]) where a governor valve reached or left its limit
    valve_kinks: tuple[tuple[float, float], ...] = ()
    #: a deadband mode was held ``DWELL_S`` somewhere (a Zeno point: switches piled up)
    dwell_hold: bool = False


class _History:
    """The state at past times, for the measurement delay: the dense output of the pieces
    integrated so far, kept only for the last ``keep_s`` seconds (the longest delay; 0: none
    kept, nothing is read from the past). ``n_pieces`` counts every piece."""

    def __init__(self, x0: np.ndarray, keep_s: float = 0.0):
        self.x0 = x0
        self.keep_s = keep_s
        self.n_pieces = 0
        self.starts: list[float] = []
        self.pieces: list[tuple[float, float, object]] = []

    def add(self, t0: float, t1: float, solution) -> None:
        """A piece [t0, t1] and its dense output."""
        self.n_pieces += 1
        if self.keep_s > 0.0:
            self.starts.append(t0)
            self.pieces.append((t0, t1, solution))

    def forget_before(self, t: float) -> None:
        """Drop the pieces that end before ``t − keep_s`` (the delayed times only move on)."""
        old = 0
        while old + 1 < len(self.pieces) and self.pieces[old][1] < t - self.keep_s - 1e-9:
            old += 1
        del self.starts[:old], self.pieces[:old]

    def state(self, t: float) -> np.ndarray:
        if t <= 0.0 or not self.pieces:
            return self.x0                      # before the start: the steady state
        j = bisect.bisect_right(self.starts, t) - 1
        if j < 0:
            raise RuntimeError(f"reference history: t = {t:.6f} s is no longer kept")
        t0, t1, solution = self.pieces[j]
        return solution(min(t, t1))


def _dc_offset(params: ReferenceParams, d: int) -> int:
    return 2 + 2 * len(params.governors) + sum(datacenter_size(dc)
                                               for dc in params.datacenters[:d])


def _delayed_inputs(t: float, history: _History, params: ReferenceParams) -> tuple[float, ...]:
    """Per data center: the measured deviation at t − delay_s [Hz] (0 without a delay); a
    group's members share their first member's (the same meter, filter and delay)."""
    out = []
    for grp in _groups(params):
        dc = grp.constants
        if dc.delay_s > 0.0:
            x = history.state(t - dc.delay_s)
            value = float(measured_hz(x[grp.offset:], x[0] * params.f0_hz,
                                      params.datacenters[grp.first]))
        else:
            value = 0.0
        out += [value] * grp.size
    return tuple(out)


def _controller_input_hz(t, x, d, history, params, meters=()) -> float:
    """Δf_m of data center d at (t, x): the deadband compares this with deadband_hz;
    ``meters``: the sampled meters' reports held now (NaN: ideal)."""
    dc = params.datacenters[d]
    if dc.delay_s > 0.0:
        return _delayed_inputs(t, history, params)[d]
    o = _dc_offset(params, d)
    raw = meters[d] if meters and not math.isnan(meters[d]) else x[0] * params.f0_hz
    return measured_hz(x[o:], raw, dc)


def _sampled_meters(scenario: Scenario) -> list:
    """Per data center its :class:`SampledMeter`, or None (ideal); refuses what the reference
    does not model (noise, quantisation, a delay after a sampled meter, central dispatch)."""
    if scenario.dispatch.mode != "local":
        raise ScenarioError("dispatch.mode = 'central': not in the reference model")
    meters = []
    for d, dc in enumerate(scenario.datacenters):
        m = dc.measurement
        for name in ("noise_hz", "resolution_hz"):
            if getattr(m, name) > 0.0:
                raise ScenarioError(f"{scenario.datacenter_where(d)}.measurement.{name} = "
                                    f"{getattr(m, name)}: not in the reference model")
        if m.method != "ideal" and m.delay_s > 0.0:
            raise ScenarioError(f"{scenario.datacenter_where(d)}.measurement.delay_s = "
                                f"{m.delay_s}: the reference model has no delay after a "
                                f"sampled meter ({m.method!r})")
        meters.append(None if m.method == "ideal" else SampledMeter(m, scenario.simulation.step_s))
    return meters


def _atol(params: ReferenceParams) -> np.ndarray:
    """Absolute tolerances per state: 1e-13 pu (6e-12 Hz at 60 Hz), 1e-10 MW, 1e-12 MWh,
    1e-10 s (a service's timer)."""
    atol = [1e-13, 1e-13] + [1e-13, 1e-13] * len(params.governors)
    for dc in params.datacenters:
        atol += [1e-12, 1e-10, 1e-10, 1e-10, 1e-10, 1e-12, 1e-12] + [1e-10, 1e-10] * len(
            dc.services)
    return np.array(atol)


def simulate_reference(scenario: Scenario, rtol: float = 1e-9, max_step_s: float = 0.05,
                       sample_s: float | None = None, group: bool = True) -> ReferenceResult:
    """Integrate one aggregate-grid scenario with ``solve_ivp`` (DOP853) and sample it.

    The integration is split at the step events and the profile breakpoints (time
    discontinuities), at every deadband crossing (state events: the mode of that data center
    switches and the integration restarts), and, with a measurement delay, into pieces no
    longer than the delay and at every break shifted by the delay. ``max_step_s`` bounds the
    solver's step inside a piece: the deadband event function is checked once per step, so a
    shorter excursion across the band could go unseen. ``sample_s`` defaults to the scenario's
    ``step_s``; the metrics are computed on those samples (README "Metrics").

    Where the frequency touches the band edge or comes to rest on it (both modes push it back
    to the edge, and exact switching would switch infinitely often: a Zeno point), a mode
    switched twice within ``DWELL_S`` = 1 ms is held for 1 ms before the next crossing is
    looked for (``ReferenceResult.dwell_hold``); the kernel switches at most once per step
    there.

    The data centers of one structure are integrated as blocks (``group``, :class:`DataCenterGroup`:
    one crossing event per block; False: one each, the same equations). Memory: the outputs
    are sampled as each piece is done, and a piece's dense output is kept only while a
    measurement delay can still read it.
    """
    params = reference_params(scenario, group=group)
    sim = scenario.simulation
    sample_s = sim.step_s if sample_s is None else sample_s
    t_end = sim.n_steps() * sim.step_s
    n_dc = len(params.datacenters)
    delays = [dc.delay_s for dc in params.datacenters if dc.delay_s > 0.0]
    breaks = {t for t, _ in params.step_events}
    for times, _ in params.profiles:
        breaks.update(float(t) for t in times)
    for trip in params.trips:
        if trip is not None:
            breaks.update((trip.t_trip_s, trip.t_return_s, trip.t_return_s + trip.ramp_s))
    breaks = {b for b in breaks if 0.0 < b < t_end}
    breaks |= {b + tau for b in list(breaks) for tau in delays if b + tau < t_end}
    meters = _sampled_meters(scenario)
    sampled = any(m is not None for m in meters)
    if sampled:                                  # the meters sample at every step
        breaks |= {k * sim.step_s for k in range(1, sim.n_steps())}
    pending = sorted(breaks)

    x = initial_state(params)
    history = _History(x.copy(), keep_s=max(delays, default=0.0))
    # memory: a piece's dense output holds 8 vectors of len(x) per step, at most max_step_s
    # long; a long piece of a large state vector (a fleet) is broken where it would exceed
    # DENSE_OUTPUT_BYTES (never in a scenario with a few data centers: 1,000s of seconds)
    max_piece_s = max_step_s * max(16, DENSE_OUTPUT_BYTES // (8 * 8 * len(x)))
    time_s = np.arange(int(round(t_end / sample_s)) + 1) * sample_s
    recorder = _Recorder(time_s, params)
    next_k = 0                              # the next sample to record
    next_sample = 0                         # index of the meters' next sample
    meter_log: list[tuple[float, tuple[float, ...]]] = []   # (time, reports held from then)
    log_times: list[float] = []
    reports = tuple(math.nan for _ in meters)

    def sample_meters(t_now, x_now):
        nonlocal next_sample, reports
        while sampled and next_sample * sim.step_s <= t_now + 1e-9:
            reports = tuple(math.nan if m is None else m.sample(x_now[0] * params.f0_hz)
                            for m in meters)
            meter_log.append((next_sample * sim.step_s, reports))
            log_times.append(next_sample * sim.step_s)
            next_sample += 1

    sample_meters(0.0, x)
    atol = _atol(params)
    # deadband modes, one per group (indexed by its first data center; its members follow)
    groups = {grp.first: grp for grp in _groups(params)}
    controlled = [d for d, grp in groups.items()
                  if grp.constants.strategy not in ("none", "product")]
    products = [d for d, dc in enumerate(params.datacenters) if dc.strategy == "product"]
    # valve limits: the side of each governor group (0 free, +1 at v_max, −1 at v_min); its
    # kink (reaching or leaving the limit) ends a piece, as a deadband crossing does
    valve_side = [_valve_side(x, g, j, params) for j, g in enumerate(params.governors)]
    kinks: list[tuple[float, float]] = []   # (time [s], jump of dP_m/dt [MW/s])
    modes = [False] * n_dc                  # deadband mode per data center (active or not)
    last_switch = [-math.inf] * n_dc        # time of its last mode switch [s]
    dwell_hold = False                      # a mode held DWELL_S (ReferenceResult)
    armed_from = [0.0] * n_dc               # its crossing is looked for from this time on [s]

    def crossing_function(d):
        """|Δf_m| − deadband_hz of data center d: > 0 outside the band [Hz]."""
        held = reports
        def crossing(tt, xx):
            return (abs(_controller_input_hz(tt, xx, d, history, params, held))
                    - params.datacenters[d].deadband_hz)
        return crossing

    def input_function(d):
        """Δf_m of data center d at (t, x) [Hz], with the meters' reports held now."""
        held = reports
        return lambda tt, xx: _controller_input_hz(tt, xx, d, history, params, held)

    x_ahead = x                             # the state just after t (its side of the events)

    t = 0.0
    stalled = 0
    while t < t_end:
        while pending and pending[0] <= t:
            pending.pop(0)
        t_next = min([pending[0] if pending else t_end]
                     + [armed_from[d] for d in controlled if armed_from[d] > t])
        if delays:
            t_next = min(t_next, t + min(delays))
        t_next = min(t_next, t + max_piece_s)
        frozen = tuple(modes)

        def fun(tt, xx, frozen=frozen, held=reports):
            u = Inputs(disturbance_mw(tt, params), _delayed_inputs(tt, history, params), frozen,
                       held)
            return rhs(tt, xx, u, params)

        events = []
        for d in controlled:
            if armed_from[d] <= t:
                crossing = crossing_function(d)
                crossing.terminal = True
                crossing.direction = -1.0 if frozen[d] else 1.0   # leave / enter the band
                crossing.dc = d
                events.append(crossing)
        for d in products:                  # curve breakpoints, timers, the end of the mode
            o = _dc_offset(params, d)
            ahead_fun = input_function(d)
            for ev in product_events(params.datacenters[d], o, x_ahead,
                                     ahead_fun(t + LOOK_AHEAD_S, x_ahead), modes[d], ahead_fun):
                ev.dc = d
                events.append(ev)
        for j, g in enumerate(params.governors):
            events.extend(_valve_events(j, g, valve_side[j], params))
        sol = solve_ivp(fun, (t, t_next), x, method="DOP853", rtol=rtol, atol=atol,
                        max_step=max_step_s, events=events or None, dense_output=True)
        if sol.status < 0:
            raise RuntimeError(f"reference integration failed at t = {t:.6f} s: {sol.message}")
        t_stop = float(sol.t[-1])
        history.add(t, t_stop, sol.sol)
        x = sol.y[:, -1].copy()
        sample_meters(t_stop, x)                # the next piece starts with the new reports
        # the samples in [t, t_stop) (the last piece: up to t_end) belong to this piece
        last = t_stop >= t_end
        k_stop = next_k
        while k_stop < len(time_s) and (time_s[k_stop] < t_stop or last):
            k_stop += 1
        if k_stop > next_k:
            states = sol.sol(np.minimum(time_s[next_k:k_stop], t_stop)).T
            for k, xk in zip(range(next_k, k_stop), states):
                tk = float(time_s[k])
                held = (meter_log[bisect.bisect_right(log_times, tk + 1e-9) - 1][1]
                        if meter_log else ())
                recorder.record(k, tk, xk, Inputs(disturbance_mw(tk, params),
                                                  _delayed_inputs(tk, history, params),
                                                  frozen, held))
            next_k = k_stop
        sol.sol = None                          # its dense output: in history if needed
        history.forget_before(t_stop)

        # New modes. The data center whose crossing ended the piece switches. Any other takes
        # the side of the band it is on just after t_stop: several may cross at one instant,
        # and solve_ivp reports only the first (at t_stop itself the side is rounding).
        fired = {getattr(ev, "dc", None) for ev, times in zip(events, sol.t_events or [])
                 if len(times)}
        for ev, times in zip(events, sol.t_events or []):
            if len(times) and hasattr(ev, "valve"):
                j, side = ev.valve
                valve_side[j] = side
                g, iv = params.governors[j], 2 + 2 * j
                # the jump of dP_m/dt there [MW/s]: the valve's rate stops (T1 > 0: it is
                # continuous when the valve leaves, where u = v), or follows u again (T1 = 0)
                if g.t1_s > 0.0:
                    rate = (_governor_input_pu(x, g, params) - x[iv]) / g.t1_s if side else 0.0
                else:
                    r = fun(t_stop, x)
                    rate = r[1] / sum(gg.share for gg in params.governors) - g.gain_pu * r[0]
                kinks.append((t_stop, abs(g.share * params.base_mw * g.t2_s / g.t3_s * rate)))
                if g.t1_s > 0.0 and side != 0:      # on the limit (to the root's rounding)
                    x[iv] = g.v_max_pu if side > 0 else g.v_min_pu
        for d in products:                  # a step product's timer at its re-arm time
            rearm_timers(params.datacenters[d], _dc_offset(params, d), x)
        x_ahead = x + LOOK_AHEAD_S * fun(t_stop, x, held=reports)
        idled = {ev.dc for ev, times in zip(events, sol.t_events or [])
                 if len(times) and getattr(ev, "idle", False)}
        for d in products:                  # the mode just after t_stop (the idle event: off)
            o = _dc_offset(params, d)
            modes[d] = d not in idled and product_active(
                x_ahead[o:], input_function(d)(t_stop + LOOK_AHEAD_S, x_ahead),
                params.datacenters[d])
        for d in controlled:
            if d in fired:
                mode = not modes[d]
            elif armed_from[d] <= t_stop:
                mode = crossing_function(d)(t_stop + LOOK_AHEAD_S, x_ahead) > 0.0
            else:
                mode = modes[d]
            if mode != modes[d]:
                if t_stop - last_switch[d] < DWELL_S:
                    # switches pile up: the band edge is touched, or the frequency comes to
                    # rest on it (both modes push it back: a Zeno point); hold the mode
                    armed_from[d] = t_stop + DWELL_S
                    dwell_hold = True
                last_switch[d] = t_stop
                for member in groups[d].members:
                    modes[member] = mode
        if sol.status == 1:                         # a deadband crossing ended the piece
            for tau in delays:
                if t_stop + tau < t_end:
                    bisect.insort(pending, t_stop + tau)
        stalled = stalled + 1 if t_stop - t < 1e-12 else 0
        if (stalled > 2 * (n_dc + len(params.governors) + len(events)) + 2
                or history.n_pieces > 200_000):
            raise RuntimeError(f"reference integration stalled at t = {t:.6f} s")
        t = t_stop

    assert next_k == len(time_s), (next_k, len(time_s))
    signals = recorder.signals()
    metrics = reference_metrics(time_s, signals, params)
    return ReferenceResult(time_s=time_s, signals=signals, metrics=metrics,
                           n_segments=history.n_pieces, valve_kinks=tuple(kinks),
                           dwell_hold=dwell_hold)


def _governor_input_pu(x, g: GovernorConstants, params: ReferenceParams) -> float:
    """Valve demand ``u = P_ref + P_agc / Σ share − (Km/R) ω`` of one group [pu]."""
    return g.p_ref_pu + x[1] / sum(gg.share for gg in params.governors) - g.gain_pu * x[0]


def _valve_side(x, g: GovernorConstants, j: int, params: ReferenceParams) -> int:
    """+1 where group j's valve sits at v_max (pushed outward), −1 at v_min, else 0."""
    v = x[2 + 2 * j] if g.t1_s > 0.0 else _governor_input_pu(x, g, params)
    u = _governor_input_pu(x, g, params)
    if v >= g.v_max_pu and u >= g.v_max_pu:
        return 1
    if v <= g.v_min_pu and u <= g.v_min_pu:
        return -1
    return 0


def _valve_events(j: int, g: GovernorConstants, side: int, params: ReferenceParams) -> list:
    """Terminal events of group j's valve-limit kinks from ``side``: free, the valve (T1 = 0:
    the demand) reaching v_max or v_min; at a limit, the demand falling back inside."""
    iv = 2 + 2 * j

    def valve(tt, xx):
        return xx[iv] if g.t1_s > 0.0 else _governor_input_pu(xx, g, params)

    def demand(tt, xx):
        return _governor_input_pu(xx, g, params)

    if side == 0:
        out = [(_event(lambda tt, xx: valve(tt, xx) - g.v_max_pu, 1.0), 1),
               (_event(lambda tt, xx: valve(tt, xx) - g.v_min_pu, -1.0), -1)]
    elif side > 0:
        out = [(_event(lambda tt, xx: demand(tt, xx) - g.v_max_pu, -1.0), 0)]
    else:
        out = [(_event(lambda tt, xx: demand(tt, xx) - g.v_min_pu, 1.0), 0)]
    for ev, new_side in out:
        ev.valve = (j, new_side)
    return [ev for ev, _ in out]


# --- metrics ---------------------------------------------------------------------------------

def reference_metrics(time_s: np.ndarray, signals: dict[str, np.ndarray],
                      params: ReferenceParams) -> dict[str, float | None]:
    """The README's metrics from sampled trajectories (numpy; None where undefined)."""
    t = time_s
    h = t[1] - t[0]
    f = signals["frequency_hz"]
    window = t >= params.first_event_s - 1e-9
    tw, fw = t[window], f[window]
    k = int(np.argmin(fw))
    lag = max(1, int(round(ROCOF_WINDOW_S / h)))
    out_of_band = np.nonzero(np.abs(fw - params.f0_hz) > RECOVERY_BAND_HZ)[0]
    if len(out_of_band) == 0:
        recovery = 0.0
    elif out_of_band[-1] == len(fw) - 1:
        recovery = None
    else:
        recovery = float(tw[out_of_band[-1]] + h - params.first_event_s)
    metrics: dict[str, float | None] = {
        "nadir_hz": float(fw[k]), "nadir_time_s": float(tw[k] - params.first_event_s),
        "zenith_hz": float(fw.max()),
        "rocof_max_hz_per_s": float(np.max(np.abs(f[lag:] - f[:-lag])) / (lag * h)),
        "recovery_time_s": recovery, "frequency_final_hz": float(f[-1])}
    prefix = len(params.datacenters) > 1
    for dc in params.datacenters:
        def sig(name, dc=dc):
            return signals[f"{dc.name}_{name}" if prefix else name]
        p_ups = sig("p_ups_mw")
        active = sig("active") > 0.5
        net = dc.power_mw - sig("p_dc_mw")
        window_s = tw[-1] - tw[0]
        mean_active = p_ups[window & active]
        key = (lambda name, dc=dc: f"{dc.name}_{name}" if prefix else name)
        metrics[key("dc_energy_mwh")] = float(trapezoid(net[window], tw)) / SECONDS_PER_HOUR
        metrics[key("ups_energy_mwh")] = float(
            trapezoid(np.maximum(p_ups[window], 0.0), tw)) / SECONDS_PER_HOUR
        metrics[key("ups_power_peak_mw")] = float(max(0.0, p_ups[window].max()))
        metrics[key("ups_power_mean_mw")] = float(mean_active.mean()) if len(mean_active) else None
        metrics[key("it_reduction_peak_mw")] = float(
            max(0.0, (dc.it_power_mw - sig("p_it_mw")[window]).max()))
        deferred = trapezoid(np.maximum(sig("it_reduction_mw")[window], 0.0), tw)
        metrics[key("task_delay_ratio")] = (float(deferred / (dc.it_power_mw * window_s))
                                            if window_s > 0 else 0.0)
        metrics[key("soc_min")] = float(sig("soc").min())
        metrics[key("response_latency_s")] = _latency_s(t, active, sig("command_mw"), net)
    return metrics


def _latency_s(t, active, command_mw, net_mw) -> float | None:
    """First deadband crossing → first active sample whose net reduction reaches 90 % of the
    command [s] (None if never)."""
    crossed = np.nonzero(active)[0]
    if len(crossed) == 0:
        return None
    reached = (active & (command_mw != 0.0)
               & (net_mw * np.sign(command_mw) >= 0.9 * np.abs(command_mw)))
    reached[:crossed[0]] = False
    hits = np.nonzero(reached)[0]
    return float(t[hits[0]] - t[crossed[0]]) if len(hits) else None


# --- one data center on a prescribed frequency ----------------------------------------------

def simulate_prescribed_reference(dc, time_s, df_hz, rtol: float = 1e-10
                                  ) -> dict[str, np.ndarray]:
    """One data center (a validated :class:`~dcffr.models.datacenter.DataCenter`, any
    strategy but no measurement filter or delay) driven open loop by the deviation ``df_hz[k]``
    [Hz] held over ``[time_s[k], time_s[k+1])``, integrated by ``solve_ivp`` (DOP853).

    The integration restarts at every sample and at every mode event: the deadband or, for a
    product controller, the request falling to ``PRODUCT_IDLE_MW`` with no target left, a step
    product's timer reaching its hold time (its target drops) or its re-arm time (the timer is
    reset). Returns the outputs (``DataCenterSignals`` names) at the sample times, with the
    mode of the piece that starts there, and ``state_end`` (the state at ``time_s[-1]``).
    """
    c = _datacenter_constants(dc)
    if c.filter_tau_s > 0.0 or c.delay_s > 0.0:
        raise ValueError("simulate_prescribed_reference: the held deviation is the controller "
                         "input (no measurement filter or delay)")
    t = np.asarray(time_s, dtype=float)
    df = np.asarray(df_hz, dtype=float)
    n_svc = len(c.services)
    x = np.array([0.0, 0.0, 0.0, 0.0, c.cooling_power_mw, c.soc_initial * c.energy_mwh, 0.0]
                 + [0.0] * (2 * n_svc))
    atol = np.array([1e-12, 1e-10, 1e-10, 1e-10, 1e-10, 1e-13, 1e-13] + [1e-10, 1e-10] * n_svc)
    product = c.strategy == "product"

    def mode(xx, d):
        if c.strategy == "none":
            return False
        if product:
            return product_active(xx, d, c)
        return abs(d) > c.deadband_hz

    rows = []
    for k in range(t.size):
        d = float(df[k])
        active = mode(x, d)
        rows.append(datacenter_rhs(x, d, d, active, c)[1])
        if k + 1 == t.size:
            break
        t0, t1 = float(t[k]), float(t[k + 1])
        while t0 < t1:
            # the input is held over the sample: no curve breakpoint is crossed inside it
            events = product_events(c, 0, x, d, active) if product else []
            sol = solve_ivp(lambda tt, xx, a=active: datacenter_rhs(xx, d, d, a, c)[0],
                            (t0, t1), x, method="DOP853", rtol=rtol, atol=atol,
                            events=events or None)
            if sol.status < 0:
                raise RuntimeError(f"reference integration failed at t = {t0:.6f} s: "
                                   f"{sol.message}")
            x = sol.y[:, -1].copy()
            t_stop = float(sol.t[-1])
            if sol.status == 1:
                rearm_timers(c, 0, x)
                if any(getattr(ev, "idle", False) and len(times)
                       for ev, times in zip(events, sol.t_events)):
                    active = False
                else:
                    active = mode(x, d)
                if t_stop <= t0:
                    raise RuntimeError(f"reference integration stalled at t = {t0:.6f} s")
            t0 = t_stop
    out = {name: np.array([getattr(r, name) for r in rows]) for name in DataCenterSignals._fields}
    out["state_end"] = x
    return out


def _event(fun, direction: float = 1.0):
    """A terminal solve_ivp event crossing zero in ``direction``."""
    fun.terminal = True
    fun.direction = direction
    return fun
