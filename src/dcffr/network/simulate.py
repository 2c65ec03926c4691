"""The multi-machine network simulator (IEEE 39 or any PSS/E v33 case) on network records.

    >>> from dcffr.network import LoadStep, NetworkScenario, load_ieee39, simulate_network
    >>> res = simulate_network(load_ieee39(), [NetworkScenario(events=(LoadStep(5.0, 18, 150.0),))])
    >>> res.frequency_hz.shape          # (n_scenarios, n_samples), COI frequency [Hz]

All scenarios of one call share the case, the load model, the step and the metered buses;
they may differ in events, data centers and inertia. The batch runs in one compiled call
(``prange`` over scenarios). Equations and conventions: ``docs/network.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..kernels import network as network_kernel
from ..kernels.common import METHOD_RK4, METHOD_TRAPEZOIDAL, STATUS_OK
from ..kernels.datacenter import N_OUT, N_PARAMS, OUTPUT_NAMES, P_P0
from ..kernels.metrics import DC_METRICS, GRID_METRICS, rocof_lag_steps
from .case import LOAD_MODELS, STATIC_GEN_MODES, CaseDataError, NetworkCase, bus_load_zip, scale_inertia
from .events import GeneratorTrip, LineTrip, LoadStep, MechanicalPowerStep
from .initialise import governor_arrays, init_machines
from .kron import kron_reduce, machine_norton_ybus
from .powerflow import solve_power_flow

@dataclass(frozen=True)
class NetworkDataCenter:
    """A data center at ``bus``: ``model`` is a :class:`dcffr.models.datacenter.DataCenter`
    or an already packed parameter row (``dcffr.kernels.datacenter.pack_datacenter``).

    ``signal``: "bus" (its own bus meter, default) or "coi". Its nominal draw replaces that
    much of the bus's existing load, so the pre-event operating point is unchanged.
    """

    bus: int = 18
    model: object = None
    signal: str = "bus"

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
        return pack_datacenter(self.model, step_s)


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

    def to_frame(self, scenario: int = 0):
        """One scenario as a ``pandas.DataFrame``: ``time_s``, ``frequency_hz`` (COI) and
        ``bus_<n>_frequency_hz`` per metered bus."""
        import pandas as pd
        cols = {"time_s": self.time_s, "frequency_hz": self.frequency_hz[scenario]}
        for b, arr in self.bus_frequency_hz.items():
            cols[f"bus_{b}_frequency_hz"] = arr[scenario]
        return pd.DataFrame(cols)


# ---------------------------------------------------------------------------------------
# assembly
# ---------------------------------------------------------------------------------------

def _as_int_bus(name, b):
    if isinstance(b, bool) or not isinstance(b, (int, np.integer)):
        raise ValueError(f"{name} = {b!r}: must be an integer bus number")
    return int(b)


def simulate_network(case: NetworkCase, scenarios: Sequence[NetworkScenario] | NetworkScenario,
                     *, duration_s: float = 60.0, step_s: float = 0.01,
                     load_model: str = "constant_power", static_gen_mode: str = "pv",
                     buses: Sequence[int] = (), meter_tf_s: float = 0.02,
                     meter_tw_s: float = 0.02, record_every: int = 1,
                     record_machines: bool = False, record_datacenters: bool = True,
                     record: bool = True, metrics_bus: int | None = None,
                     method: str = "rk4", tol_pu: float = 1e-6, max_iter: int = 8,
                     refresh_every: int = 500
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
    ``refresh_every`` steps (``docs/network.md`` §3).
    """
    if isinstance(scenarios, NetworkScenario):
        scenarios = [scenarios]
    scenarios = list(scenarios)
    if not scenarios:
        raise ValueError("scenarios: need at least one NetworkScenario")
    for i, sc in enumerate(scenarios):
        if not isinstance(sc, NetworkScenario):
            raise ValueError(f"scenarios[{i}] = {type(sc).__name__}: must be a NetworkScenario")
    if load_model not in LOAD_MODELS:
        raise ValueError(f"load_model = {load_model!r}: must be one of {', '.join(LOAD_MODELS)}")
    if static_gen_mode not in STATIC_GEN_MODES:
        raise ValueError(f"static_gen_mode = {static_gen_mode!r}: must be one of "
                         f"{', '.join(STATIC_GEN_MODES)}")
    for name, val, lo, hi in (("step_s", step_s, 1e-4, 0.1), ("duration_s", duration_s, 0.0, 1e5),
                              ("meter_tf_s", meter_tf_s, 1e-4, 10.0),
                              ("meter_tw_s", meter_tw_s, 1e-4, 10.0),
                              ("tol_pu", tol_pu, 1e-14, 1e-3)):
        if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val) \
                or not (lo <= val <= hi) or (name == "duration_s" and val <= 0):
            raise ValueError(f"{name} = {val!r}: must be a number in [{lo}, {hi}]")
    if method not in ("rk4", "trapezoidal"):
        raise ValueError(f"method = {method!r}: must be 'rk4' or 'trapezoidal'")
    meth = METHOD_RK4 if method == "rk4" else METHOD_TRAPEZOIDAL
    for name, val, lo, hi in (("record_every", record_every, 1, None),
                              ("max_iter", max_iter, 1, 100),
                              ("refresh_every", refresh_every, 1, None)):
        if isinstance(val, bool) or not isinstance(val, int) or val < lo \
                or (hi is not None and val > hi):
            valid = f"an integer >= {lo}" if hi is None else f"an integer in [{lo}, {hi}]"
            raise ValueError(f"{name} = {val!r}: must be {valid}")
    n_steps = int(round(duration_s / step_s))
    if abs(n_steps * step_s - duration_s) > 1e-9 * max(1.0, duration_s):
        raise ValueError(f"duration_s = {duration_s}: must be a whole number of steps of "
                         f"step_s = {step_s}")

    sb = case.base_mva
    pf = solve_power_flow(case)
    mi = init_machines(case, pf)
    gov_kind, gov_par = governor_arrays(case, mi)
    nm = len(case.machines)
    if nm == 0:
        raise CaseDataError(f"case {case.name!r} has no dynamic machine records")
    gen_machine = {m.gen: k for k, m in enumerate(case.machines)}
    slack_gens = [g for g in range(len(case.gen_bus)) if case.gen_bus[g] == case.slack]
    if not any(g in gen_machine for g in slack_gens):
        raise CaseDataError(f"swing bus {case.bus_numbers[case.slack]}: its generator has no "
                            "dynamic record (ANDES would hold it as an infinite bus; this "
                            "simulator needs a machine there)")

    # ---- retained buses: loads, static units, data centers, meters, load steps
    zip_bus = bus_load_zip(case)
    static_gens = [g for g in range(len(case.gen_bus)) if g not in gen_machine]
    load_buses = set(int(b) for b in np.nonzero(np.abs(zip_bus).sum(axis=1) > 0)[0])
    # constant-impedance loads are linear: they go into the admittance matrix and their buses
    # are eliminated unless something else needs them (a much smaller network to solve)
    keep = set() if load_model == "constant_impedance" else set(load_buses)
    keep |= set(int(case.gen_bus[g]) for g in static_gens)
    metered = []
    for b in buses:
        bi = case.bus_index(_as_int_bus("buses[...]", b))
        if bi not in metered:
            metered.append(bi)
    if metrics_bus is not None:
        mb = case.bus_index(_as_int_bus("metrics_bus", metrics_bus))
        if mb not in metered:
            metered.append(mb)
    dc_rows = []
    for i, sc in enumerate(scenarios):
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
            rows.append((bi, dc.packed(step_s), dc.signal))
            if dc.signal == "bus" and bi not in metered:
                metered.append(bi)
        dc_rows.append(rows)
    keep |= set(metered)
    resolved = [_resolve_events(case, sc.events, i, gen_machine, n_steps, step_s)
                for i, sc in enumerate(scenarios)]
    for evs in resolved:
        for ev in evs:
            if ev[1] == network_kernel.EV_LOAD_STEP:
                keep.add(ev[2])
    n_list = sorted(keep)
    eliminated_loads = sorted(load_buses - keep)
    pos = {b: p for p, b in enumerate(n_list)}
    nn = len(n_list)

    # ---- network configurations (topology after trips)
    cfg_keys = {(frozenset(), frozenset()): 0}
    ev_arrays = []
    for evs in resolved:
        tm, tb = set(), set()
        rows = []
        for step, kind, target, value, extra in evs:
            cfg = -1
            if kind == network_kernel.EV_MACHINE_TRIP:
                tm.add(target)
            elif kind == network_kernel.EV_LINE_TRIP:
                tb.add(target)
            if kind in (network_kernel.EV_MACHINE_TRIP, network_kernel.EV_LINE_TRIP):
                key = (frozenset(tm), frozenset(tb))
                cfg = cfg_keys.setdefault(key, len(cfg_keys))
            tgt = pos[target] if kind in (network_kernel.EV_LOAD_STEP, network_kernel.EV_STATIC_TRIP) else target
            rows.append((step, kind, tgt, value, cfg))
        ev_arrays.append(rows)
    nk = nn + nm
    keep_nodes = np.array(n_list + [case.n_bus + k for k in range(nm)], dtype=np.int64)
    ycfg = np.zeros((len(cfg_keys), nk, nk), dtype=np.complex128)
    for (tm, tb), c in cfg_keys.items():
        y_full = machine_norton_ybus(case, mi, tm, tb)
        for b in eliminated_loads:
            y_full[b, b] += (pf.load_p_pu[b] - 1j * pf.load_q_pu[b]) / pf.vm_pu[b] ** 2
        ycfg[c] = kron_reduce(y_full, keep_nodes)

    # ---- retained-bus data
    n_arr = np.array(n_list, dtype=np.int64)
    v0 = pf.vm_pu[n_arr].copy()
    y0 = np.concatenate([pf.va_rad[n_arr], v0])
    pgen = np.zeros(nn); qgen = np.zeros(nn); pv = np.zeros(nn, dtype=np.int64)
    vset = v0.copy()
    for g in static_gens:
        p = pos[int(case.gen_bus[g])]
        pgen[p] += pf.gen_p_pu[g]
        if static_gen_mode == "pv":
            pv[p] += 1
        else:
            qgen[p] += pf.gen_q_pu[g]
    # load conversion at the power-flow voltage (as ANDES' PQ p2p/p2i/p2z)
    pl0 = pf.load_p_pu[n_arr]; ql0 = pf.load_q_pu[n_arr]
    zip_conv = np.zeros((nn, 6))
    col = {"constant_power": 0, "constant_current": 1, "constant_impedance": 2}[load_model]
    zip_conv[:, col] = pl0 / v0 ** col
    zip_conv[:, 3 + col] = ql0 / v0 ** col
    ns = len(scenarios)
    nd_max = max(1, max(len(r) for r in dc_rows))
    zip0 = np.repeat(zip_conv[None], ns, axis=0)
    dcp = np.zeros((ns, nd_max, N_PARAMS))
    dc_bus = np.zeros((ns, nd_max), dtype=np.int64)
    dc_mon = np.full((ns, nd_max), -1, dtype=np.int64)
    n_dc = np.zeros(ns, dtype=np.int64)
    mon_pos_list = [pos[b] for b in metered]
    for i, rows in enumerate(dc_rows):
        n_dc[i] = len(rows)
        replaced = np.zeros(nn)
        for d, (bi, row, signal) in enumerate(rows):
            p = pos[bi]
            dcp[i, d] = row
            dc_bus[i, d] = p
            dc_mon[i, d] = metered.index(bi) if signal == "bus" else -1
            replaced[p] += row[P_P0] / sb
        for p in np.nonzero(replaced)[0]:
            if replaced[p] > pl0[p] + 1e-12:
                raise CaseDataError(
                    f"scenarios[{i}]: data centers at bus {case.bus_numbers[n_list[p]]} draw "
                    f"{replaced[p] * sb:.6g} MW, more than the bus's load "
                    f"({pl0[p] * sb:.6g} MW) that they replace")
            # the replaced share becomes constant power (the data center), the rest keeps
            # the load model; same total draw at the pre-event voltage
            zip0[i, p, col] -= replaced[p] / v0[p] ** col
            zip0[i, p, 0] += replaced[p]
    # ---- machines
    sn_pu = np.array([case.gen_mbase_mva[m.gen] / sb for m in case.machines])
    damp = np.array([m.damping_pu for m in case.machines])
    h_mach = np.zeros((ns, nm))
    notes = list(case.notes)
    for i, sc in enumerate(scenarios):
        c = case if sc.inertia_h_s is None else scale_inertia(case, sc.inertia_h_s)
        h_mach[i] = [m.inertia_h_s for m in c.machines]
    # ---- events to arrays
    ne_max = max(1, max(len(r) for r in ev_arrays))
    ev_step = np.full((ns, ne_max), n_steps + 10, dtype=np.int64)
    ev_kind = np.zeros((ns, ne_max), dtype=np.int64)
    ev_target = np.zeros((ns, ne_max), dtype=np.int64)
    ev_value = np.zeros((ns, ne_max))
    ev_value2 = np.zeros((ns, ne_max))
    ev_cfg = np.zeros((ns, ne_max), dtype=np.int64)
    n_ev = np.zeros(ns, dtype=np.int64)
    for i, (rows, evs) in enumerate(zip(ev_arrays, resolved)):
        n_ev[i] = len(rows)
        for j, ((step, kind, tgt, value, cfg), ev) in enumerate(zip(rows, evs)):
            ev_step[i, j] = step; ev_kind[i, j] = kind; ev_target[i, j] = tgt
            ev_value[i, j] = value; ev_cfg[i, j] = cfg
            if kind == network_kernel.EV_STATIC_TRIP:       # the unit's power-flow P (and Q if not PV)
                g = ev[4]
                ev_value[i, j] = pf.gen_p_pu[g]
                ev_value2[i, j] = 0.0 if static_gen_mode == "pv" else pf.gen_q_pu[g]
    # ---- consistency of the initial point
    e0 = mi.emf_pu * np.exp(1j * mi.delta0_rad)
    f = np.zeros(2 * nn)
    err = network_kernel.network_mismatch(ycfg[0], y0.copy(), e0, zip0[0], pgen, qgen, pv, vset,
                              np.zeros(nn), np.zeros(nn, complex), np.zeros(nn, complex), f)
    if err > 1e-6:
        raise CaseDataError(f"initialisation is inconsistent: network mismatch {err:.3g} pu at t = 0")

    record_machines = bool(record_machines and record)
    record_datacenters = bool(record_datacenters and record)
    n_rec = n_steps // record_every + 1 if record else 1
    n_mon = len(mon_pos_list)
    rec_f = np.zeros((ns, n_rec, 1 + n_mon))
    rec_m = np.zeros((ns, n_rec, 2 * nm)) if record_machines else np.zeros((ns, 1, 2 * nm))
    rec_dc = (np.zeros((ns, n_rec, nd_max, N_OUT)) if record_datacenters
              else np.zeros((ns, 1, nd_max, N_OUT)))
    t_event = np.array([min((ev.time_s for ev in sc.events), default=0.0) for sc in scenarios])
    metrics_mon = -1 if metrics_bus is None else metered.index(case.bus_index(metrics_bus))
    rocof_lag = rocof_lag_steps(step_s)
    metrics_grid = np.zeros((ns, len(GRID_METRICS)))
    metrics_dc = np.full((ns, nd_max, len(DC_METRICS)), np.nan)
    status = np.zeros(ns, dtype=np.int64)
    fail = np.zeros(ns)
    stats = np.zeros((ns, 3))
    lm = {"constant_power": network_kernel.LM_POWER, "constant_current": network_kernel.LM_CURRENT,
          "constant_impedance": network_kernel.LM_IMPEDANCE}[load_model]
    network_kernel.simulate_network_batch(
        ycfg, np.ascontiguousarray(ycfg.real), np.ascontiguousarray(ycfg.imag), y0, zip0, pgen, qgen, pv, vset, v0, float(sb),
        mi.emf_pu.copy(), mi.delta0_rad.copy(), h_mach, sn_pu, damp, mi.pm0_pu_mach.copy(),
        gov_kind, gov_par, np.array(mon_pos_list, dtype=np.int64), float(meter_tf_s),
        float(meter_tw_s), float(case.f0_hz),
        dcp, dc_bus, dc_mon, n_dc,
        ev_step, ev_kind, ev_target, ev_value, ev_value2, ev_cfg, n_ev, lm,
        float(step_s), n_steps, meth, record_every, float(tol_pu), int(max_iter), int(refresh_every),
        rec_f, rec_m, record_machines, rec_dc, record_datacenters, bool(record),
        t_event, int(metrics_mon), int(rocof_lag), metrics_grid, metrics_dc,
        status, fail, stats)
    time_s = np.arange(n_rec) * step_s * record_every if record else np.zeros(0)
    for i in np.nonzero(status != STATUS_OK)[0]:      # no data after a failure
        if not record:
            break
        after = time_s > fail[i] - 1e-12
        rec_f[i, after] = np.nan
        if record_machines:
            rec_m[i, after] = np.nan
        if record_datacenters:
            rec_dc[i, after] = np.nan
    if record:
        bus_f = {int(case.bus_numbers[b]): rec_f[:, :, 1 + k] for k, b in enumerate(metered)}
        freq = rec_f[:, :, 0]
    else:
        bus_f, freq = {}, None
    nm_ = rec_m if record_machines else None
    for i in range(ns):
        metrics_dc[i, n_dc[i]:] = np.nan
    return NetworkResult(
        metrics={name: metrics_grid[:, j] for j, name in enumerate(GRID_METRICS)},
        datacenter_metrics=metrics_dc, datacenter_metric_names=DC_METRICS,
        time_s=time_s, frequency_hz=freq, bus_frequency_hz=bus_f,
        machine_buses=tuple(int(case.bus_numbers[case.gen_bus[m.gen]]) for m in case.machines),
        machine_pe_mw=None if nm_ is None else nm_[:, :, :nm],
        machine_pm_mw=None if nm_ is None else nm_[:, :, nm:],
        datacenter=rec_dc if record_datacenters else None,
        status=status, fail_time_s=fail, solver_stats=stats, notes=tuple(notes))


def _resolve_events(case, events, i, gen_machine, n_steps, step_s):
    """Events of scenario ``i`` as sorted (step, kind, target, value_pu, extra) tuples."""
    out = []
    tripped = set()
    for j, ev in enumerate(events):
        where = f"scenarios[{i}].events[{j}]"
        if not isinstance(ev, (GeneratorTrip, LoadStep, MechanicalPowerStep, LineTrip)):
            raise ValueError(f"{where} = {type(ev).__name__}: must be GeneratorTrip, LoadStep, "
                             "MechanicalPowerStep or LineTrip")
        step = int(math.ceil(ev.time_s / step_s - 1e-9))
        if step > n_steps:
            raise ValueError(f"{where}.time_s = {ev.time_s}: after the end of the run "
                             f"({n_steps * step_s} s)")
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
