"""The multi-machine network simulator (IEEE 39 or any PSS/E v33 case) on network records.

    >>> from dcffr.network import LoadStep, NetworkScenario, load_ieee39, simulate_network
    >>> res = simulate_network(load_ieee39(), [NetworkScenario(events=(LoadStep(5.0, 18, 150.0),))])
    >>> res.frequency_hz.shape          # (n_scenarios, n_samples), COI frequency [Hz]

All scenarios of one call share the case, the load model, the step and the metered buses;
they may differ in events, data centers and inertia. The scenarios run on the cores' threads,
one compiled call each (``kernels.network.simulate_scenario``). Equations and conventions:
``docs/network.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..kernels.threads import run_blocks
from ..kernels import network as network_kernel
from ..kernels import network_detailed as detailed_kernel
from ..kernels.common import METHOD_RK4, METHOD_TRAPEZOIDAL, STATUS_OK
from ..kernels.datacenter import N_OUT, N_PARAMS, OUTPUT_NAMES, P_P0
from ..kernels.metrics import DC_METRICS, GRID_METRICS, rocof_lag_steps
from .case import (LOAD_MODELS, STATIC_GEN_MODES, CaseDataError, NetworkCase, bus_load_zip,
                   scale_inertia)
from ..kernels.trip import trip_rows
from .events import BusFault, DatacenterTrip, GeneratorTrip, LineTrip, LoadStep, MechanicalPowerStep
from .initialise import governor_arrays, init_detailed, init_machines
from .kron import kron_reduce, machine_norton_ybus
from .powerflow import solve_power_flow


@dataclass(frozen=True)
class NetworkDataCenter:
    """A data center at ``bus``: ``model`` is a :class:`dcffr.models.datacenter.DataCenter`
    or an already packed parameter row (``dcffr.kernels.datacenter.pack_datacenter``).

    ``signal``: "bus" (its own bus meter, default) or "coi"; ``meter_bus``: the PSS/E bus
    whose meter drives it (default: ``bus``; central dispatch: the aggregator's point).
    ``site``: its index in the scenario (noise seed), ``dispatch``: the scenario's [dispatch]
    (kernels.measurement). Its nominal draw replaces that much of the bus's existing load, so
    the pre-event operating point is unchanged.
    """

    bus: int = 18
    model: object = None
    signal: str = "bus"
    meter_bus: int | None = None
    site: int = 0
    dispatch: object = None

    def __post_init__(self):
        if self.signal not in ("bus", "coi"):
            raise ValueError(f"datacenter.signal = {self.signal!r}: must be 'bus' or 'coi'")

    def packed(self, step_s: float) -> np.ndarray:
        if isinstance(self.model, np.ndarray):
            row = np.asarray(self.model, dtype=float)
            if row.shape != (N_PARAMS,):
                raise ValueError(f"datacenter.model: a packed row must have shape ({N_PARAMS},), "
                                 f"got {row.shape}")
            return row
        from ..kernels.datacenter import pack_datacenter
        if self.model is None:
            from ..models.datacenter import DataCenter
            return pack_datacenter(DataCenter(), step_s)
        return pack_datacenter(self.model, step_s, self.site, self.dispatch)


@dataclass(frozen=True)
class NetworkScenario:
    events: tuple = ()
    datacenters: tuple = ()
    inertia_h_s: float | None = None     #: target sum(H S)/sum(S) [s]; None: case as read
    name: str = ""


# ---------------------------------------------------------------------------------------
# result
# ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class NetworkResult:
    time_s: np.ndarray                    #: (n_t,)
    frequency_hz: np.ndarray              #: COI frequency (n_scen, n_t)
    bus_frequency_hz: dict                #: PSS/E bus -> (n_scen, n_t) metered frequency
    machine_buses: tuple                  #: PSS/E bus of each machine
    machine_pe_mw: np.ndarray | None      #: (n_scen, n_t, n_machine) air-gap power
    machine_pm_mw: np.ndarray | None      #: (n_scen, n_t, n_machine) mechanical power
    datacenter: np.ndarray | None         #: (n_scen, n_t, n_dc_max, N_OUT), names below
    datacenter_outputs: tuple = OUTPUT_NAMES
    status: np.ndarray = field(default=None)        #: 0 ok, 1 diverged, 2 network failure
    #: time of a failure [s] (NaN if none); samples from then on are NaN
    fail_time_s: np.ndarray = field(default=None)
    solver_stats: np.ndarray = field(default=None)  #: (n_scen, 3) Newton its, refreshes, max its
    notes: tuple = ()
    #: event metrics per scenario (name -> (n_scen,)), on the COI or the ``metrics_bus`` meter
    metrics: dict = field(default_factory=dict)
    datacenter_metrics: np.ndarray | None = None    #: (n_scen, n_dc_max, len(DC_METRICS))
    datacenter_metric_names: tuple = ()
    #: PSS/E bus -> (n_scen, n_t) voltage magnitude [pu] at each metered bus
    bus_voltage_pu: dict = field(default_factory=dict)

    def to_frame(self, scenario: int = 0):
        """One scenario as a ``pandas.DataFrame``: ``time_s``, ``frequency_hz`` (COI) and
        ``bus_<n>_frequency_hz`` and ``bus_<n>_voltage_pu`` per metered bus."""
        import pandas as pd
        cols = {"time_s": self.time_s, "frequency_hz": self.frequency_hz[scenario]}
        for b, arr in self.bus_frequency_hz.items():
            cols[f"bus_{b}_frequency_hz"] = arr[scenario]
        for b, arr in self.bus_voltage_pu.items():
            cols[f"bus_{b}_voltage_pu"] = arr[scenario]
        return pd.DataFrame(cols)


# ---------------------------------------------------------------------------------------
# simulate_network = validate -> assemble -> pack -> run -> unpack
# ---------------------------------------------------------------------------------------

def simulate_network(case: NetworkCase, scenarios: Sequence[NetworkScenario] | NetworkScenario,
                     *, duration_s: float = 60.0, step_s: float = 0.01,
                     load_model: str = "constant_power", static_gen_mode: str = "pv",
                     buses: Sequence[int] = (), meter_tf_s: float = 0.02,
                     meter_tw_s: float = 0.02, record_every: int = 1,
                     record_machines: bool = False, record_datacenters: bool = True,
                     record: bool = True, metrics_bus: int | None = None,
                     method: str = "rk4", tol_pu: float = 1e-6, max_iter: int = 8,
                     refresh_every: int = 500, pq2z: bool = False
                     ) -> NetworkResult:
    """Simulate a batch of scenarios on ``case`` with fixed step ``step_s`` [s].

    ``buses``: extra PSS/E buses whose metered frequency is returned (data-center buses
    are always metered). ``load_model``: one of :data:`LOAD_MODELS`. ``static_gen_mode``:
    generators without a dynamic record keep P and |V| ("pv", as ANDES) or inject their
    power-flow P and Q ("constant_pq"). Meter constants ``meter_tf_s``, ``meter_tw_s`` as
    ANDES BusFreq ``Tf``, ``Tw``. ``method``: "rk4" (classical Runge–Kutta, default) or
    "trapezoidal" (implicit trapezoidal rule, ANDES' integrator, for like-for-like checks).
    ``record=False`` returns metrics only (no trajectories; for large sweeps). Event metrics
    (:data:`dcffr.kernels.metrics.GRID_METRICS`, from the first event on) are computed on the
    COI frequency, or on the meter of ``metrics_bus``. Network solve: Newton to ``tol_pu``
    [pu]; the Jacobian and the stage linearisation are refreshed at events, after
    ``max_iter`` iterations without convergence or a solve needing more than 3, and every
    ``refresh_every`` steps (``docs/network.md`` §3). ``pq2z`` (detailed-machine cases only):
    constant-power loads become constant impedance while their voltage is outside
    [0.8, 1.2] pu (ANDES PQ's power-flow switch; ANDES 2.0's time-domain run does not apply
    it, ``docs/machines.md``). A case with GENROU records (``load_case(...,
    detailed_machines=True)``) runs on the detailed kernel (:mod:`dcffr.kernels.network_detailed`).
    """
    scenarios, opts = _validate(
        scenarios, duration_s=duration_s, step_s=step_s, load_model=load_model,
        static_gen_mode=static_gen_mode, buses=tuple(buses), meter_tf_s=meter_tf_s,
        meter_tw_s=meter_tw_s, record_every=record_every, record_machines=record_machines,
        record_datacenters=record_datacenters, record=record, metrics_bus=metrics_bus,
        method=method, tol_pu=tol_pu, max_iter=max_iter, refresh_every=refresh_every,
        pq2z=pq2z)
    assembly = _assemble(case, scenarios, opts)
    kernel_args = _pack(assembly, scenarios, opts)
    _run(kernel_args, _pack_detailed(assembly, opts))
    return _unpack(assembly, kernel_args, opts)


@dataclass(frozen=True)
class _Options:
    """The checked keyword arguments of :func:`simulate_network` (units there), plus the
    step count and the kernel's method code they imply."""

    duration_s: float
    step_s: float
    load_model: str
    static_gen_mode: str
    buses: tuple
    meter_tf_s: float
    meter_tw_s: float
    record_every: int
    record_machines: bool           #: already False when ``record`` is False
    record_datacenters: bool        #: already False when ``record`` is False
    record: bool
    metrics_bus: int | None
    method: str
    tol_pu: float
    max_iter: int
    refresh_every: int
    pq2z: bool = False
    n_steps: int = 0                #: duration_s / step_s
    method_code: int = METHOD_RK4   #: kernels.common.METHOD_*


def _validate(scenarios, **kw) -> tuple[list[NetworkScenario], _Options]:
    """Check the scenario list and the options (``ValueError`` naming the argument, its value
    and the valid range); return the scenarios as a list and the options."""
    if isinstance(scenarios, NetworkScenario):
        scenarios = [scenarios]
    scenarios = list(scenarios)
    if not scenarios:
        raise ValueError("scenarios: need at least one NetworkScenario")
    for i, sc in enumerate(scenarios):
        if not isinstance(sc, NetworkScenario):
            raise ValueError(f"scenarios[{i}] = {type(sc).__name__}: must be a NetworkScenario")
    if kw["load_model"] not in LOAD_MODELS:
        raise ValueError(f"load_model = {kw['load_model']!r}: must be one of "
                         f"{', '.join(LOAD_MODELS)}")
    if kw["static_gen_mode"] not in STATIC_GEN_MODES:
        raise ValueError(f"static_gen_mode = {kw['static_gen_mode']!r}: must be one of "
                         f"{', '.join(STATIC_GEN_MODES)}")
    for name, lo, hi in (("step_s", 1e-4, 0.1), ("duration_s", 0.0, 1e5),
                         ("meter_tf_s", 1e-4, 10.0), ("meter_tw_s", 1e-4, 10.0),
                         ("tol_pu", 1e-14, 1e-3)):
        val = kw[name]
        if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val) \
                or not (lo <= val <= hi) or (name == "duration_s" and val <= 0):
            raise ValueError(f"{name} = {val!r}: must be a number in [{lo}, {hi}]")
    if not isinstance(kw["pq2z"], bool):
        raise ValueError(f"pq2z = {kw['pq2z']!r}: must be True or False")
    if kw["method"] not in ("rk4", "trapezoidal"):
        raise ValueError(f"method = {kw['method']!r}: must be 'rk4' or 'trapezoidal'")
    for name, lo, hi in (("record_every", 1, None), ("max_iter", 1, 100),
                         ("refresh_every", 1, None)):
        val = kw[name]
        if isinstance(val, bool) or not isinstance(val, int) or val < lo \
                or (hi is not None and val > hi):
            valid = f"an integer >= {lo}" if hi is None else f"an integer in [{lo}, {hi}]"
            raise ValueError(f"{name} = {val!r}: must be {valid}")
    duration_s, step_s = kw["duration_s"], kw["step_s"]
    n_steps = int(round(duration_s / step_s))
    if abs(n_steps * step_s - duration_s) > 1e-9 * max(1.0, duration_s):
        raise ValueError(f"duration_s = {duration_s}: must be a whole number of steps of "
                         f"step_s = {step_s}")
    record = bool(kw.pop("record"))
    return scenarios, _Options(
        **{**kw, "record_machines": bool(kw["record_machines"] and record),
           "record_datacenters": bool(kw["record_datacenters"] and record)},
        record=record, n_steps=n_steps,
        method_code=METHOD_RK4 if kw["method"] == "rk4" else METHOD_TRAPEZOIDAL)


@dataclass
class _Assembly:
    """What the scenarios of one call need of the case: its power flow and machines, the
    retained buses, the data centers and events resolved to indices, the topologies and their
    Kron-reduced admittance matrices. Bus indices are the case's (0-based), retained positions
    index :attr:`retained`."""

    case: NetworkCase
    pf: object                      #: powerflow.PowerFlowResult
    machines: object                #: initialise.MachineInit
    gov_kind: np.ndarray            #: (n_mach) GOV_*
    gov_par: np.ndarray             #: (n_mach, N_GOV_PAR)
    static_gens: list               #: generators without a machine
    retained: list                  #: bus indices kept in the reduced network, sorted
    position: dict                  #: bus index -> retained position
    metered: list                   #: bus indices of the meters, in meter order
    datacenters: list               #: per scenario: [(bus index, packed row, signal, meter bus index)]
    events: list                    #: per scenario: [(step, kind, target, value_pu, extra)]
    event_topology: list            #: per scenario and event: topology index, -1 if none
    y_reduced: np.ndarray           #: (n_topology, n_node, n_node) Kron-reduced matrices [pu]
    detailed: object = None         #: initialise.DetailedInit, None for classical machines


def _assemble(case: NetworkCase, scenarios: list[NetworkScenario], opts: _Options) -> _Assembly:
    """Solve the power flow, initialise the machines, resolve the data centers and events,
    choose the retained buses and Kron-reduce every topology the events reach."""
    pf = solve_power_flow(case)
    mi = init_machines(case, pf)
    gov_kind, gov_par = governor_arrays(case, mi)
    if len(case.machines) == 0:
        raise CaseDataError(f"case {case.name!r} has no dynamic machine records")
    gen_machine = {m.gen: k for k, m in enumerate(case.machines)}
    slack_gens = [g for g in range(len(case.gen_bus)) if case.gen_bus[g] == case.slack]
    if not any(g in gen_machine for g in slack_gens):
        raise CaseDataError(f"swing bus {case.bus_numbers[case.slack]}: its generator has no "
                            "dynamic record (ANDES would hold it as an infinite bus; this "
                            "simulator needs a machine there)")
    static_gens = [g for g in range(len(case.gen_bus)) if g not in gen_machine]
    metered = _metered_buses(case, opts)
    datacenters = [_resolve_datacenters(case, sc, i, opts.step_s, metered)
                   for i, sc in enumerate(scenarios)]
    events = [_resolve_events(case, sc.events, i, gen_machine, opts.n_steps, opts.step_s)
              for i, sc in enumerate(scenarios)]
    # the detailed kernel: GENROU units, or a bus fault (the classical kernel's predictor
    # would carry the fault's voltage jump into the next step; docs/machines.md §7)
    faulted = any(ev[1] == network_kernel.EV_FAULT_ON for evs in events for ev in evs)
    detailed = init_detailed(case, pf, mi) if (case.genrou or faulted) else None

    # retained buses: loads, static units, data centers, meters, load steps
    load_buses = set(int(b) for b in np.nonzero(np.abs(bus_load_zip(case)).sum(axis=1) > 0)[0])
    # constant-impedance loads are linear: they go into the admittance matrix and their buses
    # are eliminated unless something else needs them (a much smaller network to solve)
    keep = set() if opts.load_model == "constant_impedance" else set(load_buses)
    keep |= set(int(case.gen_bus[g]) for g in static_gens)
    keep |= set(metered)
    if _load_steps_in_network(opts, detailed):
        events = [[(s, network_kernel.EV_LOAD_ADMITTANCE, b, p_pu, 0)
                   if kind == network_kernel.EV_LOAD_STEP else (s, kind, b, p_pu, extra)
                   for s, kind, b, p_pu, extra in evs] for evs in events]
    keep |= {ev[2] for evs in events for ev in evs if ev[1] == network_kernel.EV_LOAD_STEP}
    retained = sorted(keep)

    topologies, event_topology = _topologies(events, pf.vm_pu)
    keep_nodes = np.array(retained + [case.n_bus + k for k in range(len(case.machines))],
                          dtype=np.int64)
    y_reduced = np.zeros((len(topologies), len(keep_nodes), len(keep_nodes)),
                         dtype=np.complex128)
    y_trips = {}      # full admittance matrix per (machines, branches) tripped, built once
    for (tripped_machines, tripped_branches, faults, load_steps), c in topologies.items():
        trips = (tripped_machines, tripped_branches)
        if trips not in y_trips:
            y_trips[trips] = machine_norton_ybus(case, mi, tripped_machines, tripped_branches)
        y_full = y_trips[trips].copy()
        for b, y_fault in faults:
            y_full[b, b] += y_fault
        for b, g_step in load_steps:            # constant-impedance load steps
            y_full[b, b] += g_step
        for b in sorted(load_buses - keep):     # eliminated loads as admittances
            y_full[b, b] += (pf.load_p_pu[b] - 1j * pf.load_q_pu[b]) / pf.vm_pu[b] ** 2
        y_reduced[c] = kron_reduce(y_full, keep_nodes)
    return _Assembly(case=case, pf=pf, machines=mi, gov_kind=gov_kind, gov_par=gov_par,
                     static_gens=static_gens, retained=retained,
                     position={b: p for p, b in enumerate(retained)}, metered=metered,
                     datacenters=datacenters, events=events, event_topology=event_topology,
                     y_reduced=y_reduced, detailed=detailed)


def _load_steps_in_network(opts: _Options, detailed) -> bool:
    """True if the load steps become admittance steps of the network (classical machines,
    constant-impedance loads): a step is then linear in the bus voltages, so it goes into the
    reduced matrix of the topology after it and its bus need not be retained, so that the
    network solved is the same whatever load steps a batch holds (docs/network.md §8)."""
    return opts.load_model == "constant_impedance" and detailed is None


def _metered_buses(case: NetworkCase, opts: _Options) -> list[int]:
    """Bus indices of the meters asked for (``buses``, then ``metrics_bus``), without repeats;
    :func:`_resolve_datacenters` appends the data-center buses."""
    metered = []
    for b in opts.buses:
        bi = case.bus_index(_as_int_bus("buses[...]", b))
        if bi not in metered:
            metered.append(bi)
    if opts.metrics_bus is not None:
        mb = case.bus_index(_as_int_bus("metrics_bus", opts.metrics_bus))
        if mb not in metered:
            metered.append(mb)
    return metered


def _resolve_datacenters(case: NetworkCase, sc: NetworkScenario, i: int, step_s: float,
                         metered: list[int]) -> list[tuple]:
    """Data centers of scenario ``i`` as (bus index, packed row, signal, meter bus index); the
    bus of a meter that drives one is appended to ``metered``."""
    rows = []
    for j, dc in enumerate(sc.datacenters):
        if not isinstance(dc, NetworkDataCenter) and hasattr(dc, "measurement") \
                and hasattr(dc, "bus"):
            # a dcffr.models.datacenter.DataCenter carries its bus and signal source
            dc = NetworkDataCenter(bus=dc.bus, model=dc, signal=dc.measurement.source)
        if not isinstance(dc, NetworkDataCenter):
            raise ValueError(f"scenarios[{i}].datacenters[{j}]: must be a NetworkDataCenter "
                             "or a dcffr.models.datacenter.DataCenter")
        bi = case.bus_index(_as_int_bus(f"scenarios[{i}].datacenters[{j}].bus", dc.bus))
        mi = bi if dc.meter_bus is None else case.bus_index(
            _as_int_bus(f"scenarios[{i}].datacenters[{j}].meter_bus", dc.meter_bus))
        rows.append((bi, dc.packed(step_s), dc.signal, mi))
        if dc.signal == "bus" and mi not in metered:
            metered.append(mi)
    return rows


def _topologies(events: list[list[tuple]], vm_pu: np.ndarray) -> tuple[dict, list[list[int]]]:
    """The network topologies the events reach: {(tripped machines, tripped branches,
    applied faults (bus, admittance), constant-impedance load steps (bus, conductance [pu],
    the steps at the bus summed)): index}, 0 the intact network; and per scenario and event
    the topology after it (-1 for events that do not change the topology). ``vm_pu``: the
    power-flow |V| per bus, at which a load step's MW become a conductance P / |V|^2."""
    topologies = {(frozenset(), frozenset(), frozenset(), frozenset()): 0}
    changes_topology = (network_kernel.EV_MACHINE_TRIP, network_kernel.EV_LINE_TRIP,
                        network_kernel.EV_FAULT_ON, network_kernel.EV_FAULT_OFF,
                        network_kernel.EV_LOAD_ADMITTANCE)
    after = []
    for evs in events:
        tripped_machines, tripped_branches, faults, load_steps = set(), set(), set(), {}
        row = []
        for _step, kind, target, value, extra in evs:
            if kind == network_kernel.EV_MACHINE_TRIP:
                tripped_machines.add(target)
            elif kind == network_kernel.EV_LINE_TRIP:
                tripped_branches.add(target)
            elif kind == network_kernel.EV_FAULT_ON:
                faults.add((target, extra))
            elif kind == network_kernel.EV_FAULT_OFF:
                faults.discard((target, extra))
            elif kind == network_kernel.EV_LOAD_ADMITTANCE:
                load_steps[target] = load_steps.get(target, 0.0) + value / vm_pu[target] ** 2
            if kind in changes_topology:
                key = (frozenset(tripped_machines), frozenset(tripped_branches),
                       frozenset(faults), frozenset(load_steps.items()))
                row.append(topologies.setdefault(key, len(topologies)))
            else:
                row.append(-1)
        after.append(row)
    return topologies, after


def _pack(net: _Assembly, scenarios: list[NetworkScenario], opts: _Options) -> tuple:
    """The kernel's argument groups (:mod:`dcffr.kernels.network`), outputs allocated; per
    unit on the system base (machine quantities on the machine base)."""
    network, zip_converted_col = _pack_network(net, len(scenarios), opts.load_model,
                                               opts.static_gen_mode)
    datacenters = _pack_datacenters(net, network, zip_converted_col, scenarios)
    machines = _pack_machines(net, scenarios)
    meters = network_kernel.MeterArrays(
        np.array([net.position[b] for b in net.metered], dtype=np.int64),
        float(opts.meter_tf_s), float(opts.meter_tw_s))
    events = _pack_events(net, scenarios, opts)
    metrics_meter = (-1 if opts.metrics_bus is None
                     else net.metered.index(net.case.bus_index(opts.metrics_bus)))
    settings = network_kernel.RunSettings(
        float(opts.step_s), opts.n_steps, opts.method_code, float(opts.tol_pu),
        int(opts.max_iter), int(opts.refresh_every), opts.record, opts.record_every,
        opts.record_machines, opts.record_datacenters, int(metrics_meter),
        int(rocof_lag_steps(opts.step_s)))
    n_scen, n_dc_max = datacenters.params.shape[:2]
    n_mach = len(net.case.machines)
    n_rec = opts.n_steps // opts.record_every + 1 if opts.record else 1
    outputs = network_kernel.OutputArrays(
        frequency_hz=np.zeros((n_scen, n_rec, 1 + len(net.metered))),
        voltage_pu=np.zeros((n_scen, n_rec, len(net.metered))),
        machines_mw=np.zeros((n_scen, n_rec if opts.record_machines else 1, 2 * n_mach)),
        datacenter=np.zeros((n_scen, n_rec if opts.record_datacenters else 1, n_dc_max, N_OUT)),
        metrics_grid=np.zeros((n_scen, len(GRID_METRICS))),
        metrics_dc=np.full((n_scen, n_dc_max, len(DC_METRICS)), np.nan),
        status=np.zeros(n_scen, dtype=np.int64), fail_time_s=np.zeros(n_scen),
        solver_stats=np.zeros((n_scen, 3)))
    return network, machines, meters, datacenters, events, settings, outputs


def _pack_network(net: _Assembly, n_scen: int, load_model: str, static_gen_mode: str):
    """:class:`~dcffr.kernels.network.NetworkArrays` and the load-polynomial column of the
    load model (0 P, 1 I, 2 Z); the loads are converted at the power-flow voltage (as ANDES'
    PQ p2p/p2i/p2z)."""
    case, pf = net.case, net.pf
    retained = np.array(net.retained, dtype=np.int64)
    n_bus = len(retained)
    v0 = pf.vm_pu[retained].copy()
    p_gen = np.zeros(n_bus)
    q_gen = np.zeros(n_bus)
    pv_units = np.zeros(n_bus, dtype=np.int64)
    for g in net.static_gens:
        p = net.position[int(case.gen_bus[g])]
        p_gen[p] += pf.gen_p_pu[g]
        if static_gen_mode == "pv":
            pv_units[p] += 1
        else:
            q_gen[p] += pf.gen_q_pu[g]
    col = LOAD_MODELS.index(load_model)
    zip_converted = np.zeros((n_bus, 6))
    zip_converted[:, col] = pf.load_p_pu[retained] / v0 ** col
    zip_converted[:, 3 + col] = pf.load_q_pu[retained] / v0 ** col
    y = net.y_reduced
    network = network_kernel.NetworkArrays(
        y_cfg=y, g_cfg=np.ascontiguousarray(y.real), b_cfg=np.ascontiguousarray(y.imag),
        y0=np.concatenate([pf.va_rad[retained], v0]),
        load_zip=np.repeat(zip_converted[None], n_scen, axis=0),
        p_gen=p_gen, q_gen=q_gen, pv_units=pv_units, v_set=v0.copy(), v0=v0,
        load_model=_LOAD_MODEL_CODES[load_model], base_mva=float(case.base_mva),
        f0_hz=float(case.f0_hz))
    return network, col


def _pack_datacenters(net: _Assembly, network, col: int, scenarios: list[NetworkScenario]):
    """:class:`~dcffr.kernels.network.DataCenterArrays`. Each data center's nominal draw
    replaces that much of its bus's load (``network.load_zip`` is changed in place): the
    replaced share becomes constant power, the rest keeps the load model, so the draw at the
    pre-event voltage is unchanged. Trips (:class:`DatacenterTrip`) become kernels.trip rows."""
    case, sb = net.case, net.case.base_mva
    n_scen = len(net.datacenters)
    n_bus = len(net.retained)
    n_dc_max = max(1, max(len(rows) for rows in net.datacenters))
    params = np.zeros((n_scen, n_dc_max, N_PARAMS))
    bus_pos = np.zeros((n_scen, n_dc_max), dtype=np.int64)
    meter = np.full((n_scen, n_dc_max), -1, dtype=np.int64)
    count = np.zeros(n_scen, dtype=np.int64)
    load_p = net.pf.load_p_pu[np.array(net.retained, dtype=np.int64)]
    v0 = network.v0
    for i, rows in enumerate(net.datacenters):
        count[i] = len(rows)
        replaced = np.zeros(n_bus)
        for d, (bi, row, signal, mi) in enumerate(rows):
            p = net.position[bi]
            params[i, d] = row
            bus_pos[i, d] = p
            meter[i, d] = net.metered.index(mi) if signal == "bus" else -1
            replaced[p] += row[P_P0] / sb
        for p in np.nonzero(replaced)[0]:
            if replaced[p] > load_p[p] + 1e-12:
                raise CaseDataError(
                    f"scenarios[{i}]: data centers at bus {case.bus_numbers[net.retained[p]]} "
                    f"draw {replaced[p] * sb:.6g} MW, more than the bus's load "
                    f"({load_p[p] * sb:.6g} MW) that they replace")
            network.load_zip[i, p, col] -= replaced[p] / v0[p] ** col
            network.load_zip[i, p, 0] += replaced[p]
    trip = np.stack([_trip_rows(sc, rows, i, n_dc_max)
                     for i, (sc, rows) in enumerate(zip(scenarios, net.datacenters))])
    return network_kernel.DataCenterArrays(params, bus_pos, meter, count, trip)


def _trip_rows(sc: NetworkScenario, rows: list[tuple], i: int, n_dc_max: int) -> np.ndarray:
    """kernels.trip rows of scenario ``i``: per tripped data center (share, trip time, return
    time, return-ramp duration = lost MW / return_ramp_mw_per_s)."""
    trips = {}
    for j, ev in enumerate(sc.events):
        if not isinstance(ev, DatacenterTrip):
            continue
        where = f"scenarios[{i}].events[{j}]"
        for d in ev.datacenters:
            if isinstance(d, bool) or not isinstance(d, (int, np.integer)) \
                    or not 0 <= d < len(rows):
                raise ValueError(f"{where}.datacenters: {d!r} is not a data center of the "
                                 f"scenario (0 .. {len(rows) - 1})")
            if d in trips:
                raise ValueError(f"{where}.datacenters: data center {d} is tripped twice")
        lost_mw = ev.share * sum(rows[d][1][P_P0] for d in ev.datacenters)
        back = math.inf if ev.duration_s is None else ev.time_s + ev.duration_s
        ramp_s = 0.0 if ev.duration_s is None else lost_mw / ev.return_ramp_mw_per_s
        trips.update({int(d): (ev.share, ev.time_s, back, ramp_s) for d in ev.datacenters})
    return trip_rows(n_dc_max, trips)


def _pack_machines(net: _Assembly, scenarios: list[NetworkScenario]):
    """:class:`~dcffr.kernels.network.MachineArrays`; each scenario's inertia scaled to its
    ``inertia_h_s`` [s] (or the case's), once per distinct value in the batch."""
    case, mi = net.case, net.machines
    inertia = np.zeros((len(scenarios), len(case.machines)))
    scaled = {}                          # inertia_h_s -> the machines' H [s]
    for i, sc in enumerate(scenarios):
        h = sc.inertia_h_s
        row = scaled.get(h) if isinstance(h, (int, float)) else None
        if row is None:
            c = case if h is None else scale_inertia(case, h)     # checks h
            row = [m.inertia_h_s for m in c.machines]
            if isinstance(h, (int, float)):
                scaled[h] = row
        inertia[i] = row
    return network_kernel.MachineArrays(
        emf=mi.emf_pu.copy(), delta0=mi.delta0_rad.copy(), inertia_h_s=inertia,
        mbase=np.array([case.gen_mbase_mva[m.gen] / case.base_mva for m in case.machines]),
        damping=np.array([m.damping_pu for m in case.machines]),
        pm0=mi.pm0_pu_mach.copy(), gov_kind=net.gov_kind, gov_par=net.gov_par)


def _pack_events(net: _Assembly, scenarios: list[NetworkScenario], opts: _Options):
    """:class:`~dcffr.kernels.network.EventArrays`: bus targets as retained positions, a
    static unit's trip carries its power-flow P (and Q unless it is a PV unit) [pu]."""
    n_scen = len(net.events)
    n_ev_max = max(1, max(len(evs) for evs in net.events))
    shape = (n_scen, n_ev_max)
    step = np.full(shape, opts.n_steps + 10, dtype=np.int64)     # beyond the end: never due
    kind = np.zeros(shape, dtype=np.int64)
    target = np.zeros(shape, dtype=np.int64)
    value = np.zeros(shape)
    value2 = np.zeros(shape)
    topology = np.zeros(shape, dtype=np.int64)
    count = np.zeros(n_scen, dtype=np.int64)
    bus_targets = (network_kernel.EV_LOAD_STEP, network_kernel.EV_STATIC_TRIP)
    for i, (evs, after) in enumerate(zip(net.events, net.event_topology)):
        count[i] = len(evs)
        for j, ((ev_step, ev_kind, ev_target, ev_value, extra), cfg) in enumerate(zip(evs, after)):
            step[i, j] = ev_step
            kind[i, j] = ev_kind
            target[i, j] = net.position[ev_target] if ev_kind in bus_targets else ev_target
            value[i, j] = ev_value
            topology[i, j] = cfg
            if ev_kind == network_kernel.EV_STATIC_TRIP:
                value[i, j] = net.pf.gen_p_pu[extra]
                value2[i, j] = 0.0 if opts.static_gen_mode == "pv" else net.pf.gen_q_pu[extra]
    first_s = np.array([min((ev.time_s for ev in sc.events), default=0.0) for sc in scenarios])
    return network_kernel.EventArrays(step, kind, target, value, value2, topology, count,
                                      first_s)


def _pack_detailed(net: _Assembly, opts: _Options):
    """:class:`~dcffr.kernels.network_detailed.DetailedArrays`, or None for a case with
    classical machines only."""
    if net.case.genrou and opts.method != "rk4":
        raise ValueError(f"method = {opts.method!r}: the detailed machines are integrated with "
                         "'rk4' only (their sub-transient loops are too stiff for the "
                         "fixed-point trapezoidal rule; docs/machines.md §7)")
    if net.detailed is None:
        if opts.pq2z:
            raise ValueError("pq2z = True: only the detailed-machine kernel has the load "
                             "switch; this case has classical machines only")
        return None
    d = net.detailed
    return detailed_kernel.DetailedArrays(
        kind=d.kind, gr_par=d.gr_par, exc_kind=d.exc_kind, exc_par=d.exc_par,
        pss_kind=d.pss_kind, pss_par=d.pss_par, x0=d.x0, vref=d.vref, vf0=d.vf0,
        psi_d0=d.psi_d0, psi_q0=d.psi_q0, pq2z=bool(opts.pq2z),
        pq2z_vmin=PQ2Z_VMIN_PU, pq2z_vmax=PQ2Z_VMAX_PU)


#: voltage bounds of the pq2z load switch [pu] (ANDES PQ defaults ``vmin``, ``vmax``)
PQ2Z_VMIN_PU, PQ2Z_VMAX_PU = 0.8, 1.2


def _run(kernel_args: tuple, detailed=None) -> None:
    """Check that the packed initial point solves the network equations, then run the
    batch's scenarios (they fill the output group in place); ``detailed``: the
    :class:`~dcffr.kernels.network_detailed.DetailedArrays` of a detailed-machine case."""
    network, machines = kernel_args[0], kernel_args[1]
    n_bus = network.p_gen.shape[0]
    if detailed is None:
        emf = machines.emf * np.exp(1j * machines.delta0)
    else:
        emf = (detailed.psi_q0 + 1j * detailed.psi_d0) * np.exp(1j * (machines.delta0
                                                                     - np.pi / 2))
    err = network_kernel.network_mismatch(
        network.y_cfg[0], network.y0.copy(), emf, network.load_zip[0], network.p_gen,
        network.q_gen, network.pv_units, network.v_set, np.zeros(n_bus),
        np.zeros(n_bus, complex), np.zeros(n_bus, complex), np.zeros(2 * n_bus))
    if err > 1e-6:
        raise CaseDataError(f"initialisation is inconsistent: network mismatch {err:.3g} pu "
                            "at t = 0")
    n = network.load_zip.shape[0]
    if detailed is None:
        run_blocks(network_kernel.simulate_scenario, n, 1, *kernel_args)
    else:
        run_blocks(detailed_kernel.simulate_scenario_detailed, n, 1, kernel_args[0],
                   kernel_args[1], detailed, *kernel_args[2:])


def _unpack(net: _Assembly, kernel_args: tuple, opts: _Options) -> NetworkResult:
    """:class:`NetworkResult` from the filled output group: time axis, NaN from a failure
    on, the meters by PSS/E bus number, MW machine powers, metrics by name."""
    case = net.case
    datacenters, out = kernel_args[3], kernel_args[-1]
    n_mach = len(case.machines)
    n_rec = out.frequency_hz.shape[1]
    time_s = (np.arange(n_rec) * opts.step_s * opts.record_every if opts.record
              else np.zeros(0))
    if opts.record:
        for i in np.nonzero(out.status != STATUS_OK)[0]:      # no data after a failure
            after = time_s > out.fail_time_s[i] - 1e-12
            out.frequency_hz[i, after] = np.nan
            out.voltage_pu[i, after] = np.nan
            if opts.record_machines:
                out.machines_mw[i, after] = np.nan
            if opts.record_datacenters:
                out.datacenter[i, after] = np.nan
        bus_f = {int(case.bus_numbers[b]): out.frequency_hz[:, :, 1 + k]
                 for k, b in enumerate(net.metered)}
        bus_v = {int(case.bus_numbers[b]): out.voltage_pu[:, :, k]
                 for k, b in enumerate(net.metered)}
        freq = out.frequency_hz[:, :, 0]
    else:
        bus_f, bus_v, freq = {}, {}, None
    machines_mw = out.machines_mw if opts.record_machines else None
    for i, n_dc in enumerate(datacenters.count):
        out.metrics_dc[i, n_dc:] = np.nan
    return NetworkResult(
        metrics={name: out.metrics_grid[:, j] for j, name in enumerate(GRID_METRICS)},
        datacenter_metrics=out.metrics_dc, datacenter_metric_names=DC_METRICS,
        time_s=time_s, frequency_hz=freq, bus_frequency_hz=bus_f, bus_voltage_pu=bus_v,
        machine_buses=tuple(int(case.bus_numbers[case.gen_bus[m.gen]]) for m in case.machines),
        machine_pe_mw=None if machines_mw is None else machines_mw[:, :, :n_mach],
        machine_pm_mw=None if machines_mw is None else machines_mw[:, :, n_mach:],
        datacenter=out.datacenter if opts.record_datacenters else None,
        status=out.status, fail_time_s=out.fail_time_s, solver_stats=out.solver_stats,
        notes=tuple(case.notes))


_LOAD_MODEL_CODES = {"constant_power": network_kernel.LM_POWER,
                     "constant_current": network_kernel.LM_CURRENT,
                     "constant_impedance": network_kernel.LM_IMPEDANCE}


def _resolve_events(case, events, i, gen_machine, n_steps, step_s):
    """Events of scenario ``i`` as sorted (step, kind, target, value_pu, extra) tuples."""
    out = []
    tripped = set()
    for j, ev in enumerate(events):
        where = f"scenarios[{i}].events[{j}]"
        if not isinstance(ev, (GeneratorTrip, LoadStep, MechanicalPowerStep, LineTrip, BusFault,
                               DatacenterTrip)):
            raise ValueError(f"{where} = {type(ev).__name__}: must be GeneratorTrip, LoadStep, "
                             "MechanicalPowerStep, LineTrip, BusFault or DatacenterTrip")
        step = int(math.ceil(ev.time_s / step_s - 1e-9))
        if step > n_steps:
            raise ValueError(f"{where}.time_s = {ev.time_s}: after the end of the run "
                             f"({n_steps * step_s} s)")
        if isinstance(ev, DatacenterTrip):
            continue          # not a network event: the data centers' trip rows (_trip_rows)
        try:
            if isinstance(ev, GeneratorTrip):
                g = case.generator_index(_as_int_bus(f"{where}.bus", ev.bus), ev.id)
                if g in tripped:
                    raise ValueError(f"generator at bus {ev.bus} is tripped twice")
                tripped.add(g)
                if g in gen_machine:
                    out.append((step, network_kernel.EV_MACHINE_TRIP, gen_machine[g], 0.0, g))
                else:
                    out.append((step, network_kernel.EV_STATIC_TRIP, int(case.gen_bus[g]), 0.0, g))
            elif isinstance(ev, LoadStep):
                b = case.bus_index(_as_int_bus(f"{where}.bus", ev.bus))
                out.append((step, network_kernel.EV_LOAD_STEP, b, ev.size_mw / case.base_mva, 0))
            elif isinstance(ev, BusFault):
                b = case.bus_index(_as_int_bus(f"{where}.bus", ev.bus))
                clear = int(math.ceil((ev.time_s + ev.duration_s) / step_s - 1e-9))
                y_fault = 1.0 / complex(ev.r_pu, ev.x_pu)
                out.append((step, network_kernel.EV_FAULT_ON, b, 0.0, y_fault))
                if clear <= n_steps:
                    out.append((clear, network_kernel.EV_FAULT_OFF, b, 0.0, y_fault))
            elif isinstance(ev, MechanicalPowerStep):
                g = case.generator_index(_as_int_bus(f"{where}.bus", ev.bus), ev.id)
                if g not in gen_machine:
                    raise ValueError(f"the generator at bus {ev.bus} has no dynamic (machine) "
                                     "record, so it has no mechanical power to step")
                out.append((step, network_kernel.EV_MECH_STEP, gen_machine[g],
                            ev.size_mw / case.gen_mbase_mva[g], 0))
            else:
                k = case.branch_index(_as_int_bus(f"{where}.from_bus", ev.from_bus),
                                      _as_int_bus(f"{where}.to_bus", ev.to_bus), ev.id)
                out.append((step, network_kernel.EV_LINE_TRIP, k, 0.0, 0))
        except ValueError as exc:
            if str(exc).startswith(where):
                raise
            raise ValueError(f"{where}: {exc}") from None
    out.sort(key=lambda r: r[0])
    return out


def _as_int_bus(name, b):
    if isinstance(b, bool) or not isinstance(b, (int, np.integer)):
        raise ValueError(f"{name} = {b!r}: must be an integer bus number")
    return int(b)
