"""Compiled batch kernel of the multi-machine network (classical machines, governors,
constant-power/current/impedance loads, PV units, bus-frequency meters, data centers).

Formulation (``docs/network.md`` has the full equations)
    The network is Kron-reduced onto the retained buses ``N`` (loads, PV units, data
    centers, metered buses) plus the machines' internal EMF nodes ``G``; ``Y`` is that
    reduced matrix, ordered ``[N, G]``. Unknowns ``y = [theta_N, |V|_N]``; equations per
    retained bus ``i``::

        F_P,i = Re(V_i conj(I_i)) - (P_gen,i - P_load,i(|V_i|) - P_dc,i)
        F_Q,i = Im(V_i conj(I_i)) - (Q_gen,i - Q_load,i(|V_i|))     (PQ bus)
        F_Q,i = |V_i| - V_set,i                                      (PV bus)

    with ``I = Y_NN V_N + Y_NG E`` and ``E_g = |E_g| exp(j delta_g)``. Machine air-gap power
    ``P_e,g = Re(E_g conj(I_g))``, ``I_g = Y_GN V_N + Y_GG E``.

Time stepping (fixed step ``h``)
    At every step start the network equations are solved to ``tol`` by Newton's method with
    a Jacobian that is kept while it converges fast (refreshed after events, when an
    iteration count exceeds 3, and every ``refresh_every`` steps). The polar Jacobian only
    depends on angle *differences*, so it stays valid while all angles drift with the
    frequency. The same factorisation gives the sensitivities ``dy/d[delta, P_dc]`` and
    ``dP_e/d[delta, P_dc]``; the stages of the integrator (classical RK4, or the implicit
    trapezoidal rule as ANDES) use this linearisation about the step's converged solution
    (exact for a uniform angle shift), so one full network solve per step suffices.

Data centers (:mod:`dcffr.kernels.datacenter`)
    At every stage ``dc_eval`` gets the deviation of the data center's own bus meter (or the
    COI) in Hz and returns its draw ``out[d, O_P_DC]`` [MW], which enters the network as a
    constant-power load at its bus; ``dc_clamp`` after each step; delays by a ring buffer.

Layout: :func:`simulate_scenario` runs scenario ``si`` of a batch; it takes seven named groups
(:class:`NetworkArrays`, :class:`MachineArrays`, :class:`MeterArrays`,
:class:`DataCenterArrays`, :class:`EventArrays`, :class:`RunSettings`, :class:`OutputArrays`),
and ``dcffr.network.simulate`` calls it once per scenario on the cores' threads
(:func:`~dcffr.kernels.threads.run_blocks`; until 2026-12-17 a ``prange`` kernel did, whose
parallel wrapper took ~31 s to compile). Its steps are small functions: ``_apply_event`` and
``_initial_state`` are calls (rare); ``_stage_derivatives`` is inlined (``inline='always'``: a
call with many array arguments costs more than the work). The Newton solve, the limits and the
data-center draws stay written out in the body: as inlined helpers they cost reference-count
updates at every step, or change the last bit of the results. Event metrics
(:mod:`dcffr.kernels.metrics`) are streamed on the COI or one meter.

Machines (ANDES GENCLS/GENBase form, machine base)::

    d(delta)/dt = 2 pi f0 (omega - 1)
    2H d(omega)/dt = P_m - P_e - D (omega - 1)     (power, not torque, as ANDES' tm/te with Flux0)

State of one scenario (``omega`` stored as ``dw = omega - 1``)::

    [delta (n_mach), dw (n_mach), governor (n_mach x 6), meter (n_meter x 2),
     data center (n_dc_max x N_STATES)]
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from .common import (FASTMATH, GOV_IEEEG1, GOV_TGOV1, IG_K, IG_KN, IG_PMAX, IG_PMIN, IG_T1,
                     IG_T2, IG_T3, IG_T4, IG_UC, IG_UO, MAX_DEVIATION_PU,
                     METHOD_RK4, NETWORK_TRAPEZOID_MAX_STAGES, STATUS_DIVERGED, STATUS_NETWORK,
                     STATUS_OK, TRAPEZOID_TOL, TG_DT, TG_R, TG_T1, TG_T2, TG_T3, TG_VMAX, TG_VMIN)
from .measurement import N_MEAS_STATES, meas_sample, meas_value, meas_width
from .datacenter import (N_OUT, N_PARAMS, N_STATES, P_DELAY_STEPS, P_MEAS0, P_P0, dc_clamp,
                         dc_eval, dc_initial_state, measured_hz)
from .metrics import (D_SIZE, G_HEADER, dc_metrics_init, dc_metrics_update, grid_metrics_init,
                      grid_metrics_update, write_scenario_metrics)
from .trip import row_connected_fraction, scale_to_connected, stage_time_s
from .borrowed import borrowed, keep_alive

# event kinds
EV_MACHINE_TRIP, EV_STATIC_TRIP, EV_LOAD_STEP, EV_MECH_STEP, EV_LINE_TRIP = 1, 2, 3, 4, 5
EV_FAULT_ON, EV_FAULT_OFF = 6, 7           # bus fault applied / cleared (topology changes)
# a load step with constant-impedance loads: an admittance added at the bus, carried by the
# reduced matrix of the topology after it (the bus is eliminated; nothing else changes)
EV_LOAD_ADMITTANCE = 8
# load models
LM_POWER, LM_CURRENT, LM_IMPEDANCE = 0, 1, 2
N_GOV_STATES = 6
INCREMENT_FACTOR = 100.0
# solver statistics columns
ST_NEWTON, ST_REFRESH, ST_MAXIT = 0, 1, 2


# ---------------------------------------------------------------------------------------
# the kernel's arguments: a few named groups of arrays and numbers (numba typed tuples)
# ---------------------------------------------------------------------------------------

class NetworkArrays(NamedTuple):
    """The Kron-reduced network, shared by the batch; per unit on ``base_mva``.

    Nodes of the reduced matrices: the ``n_bus`` retained buses, then the ``n_mach`` machine
    EMF nodes; one matrix per topology the batch's events reach (0: the intact network).
    """

    y_cfg: np.ndarray       #: (n_topology, n_node, n_node) complex reduced admittance [pu]
    g_cfg: np.ndarray       #: (n_topology, n_node, n_node) its real part, C-contiguous [pu]
    b_cfg: np.ndarray       #: (n_topology, n_node, n_node) its imaginary part [pu]
    y0: np.ndarray          #: (2 n_bus) initial network unknowns [angle (rad), |V| (pu)]
    load_zip: np.ndarray    #: (n_scen, n_bus, 6) load polynomial P0, P1, P2, Q0, Q1, Q2 [pu]
    p_gen: np.ndarray       #: (n_bus) injection of the units without a machine [pu]
    q_gen: np.ndarray       #: (n_bus) their reactive injection (0 at PV buses) [pu]
    pv_units: np.ndarray    #: (n_bus) int, number of voltage-controlling units at the bus
    v_set: np.ndarray       #: (n_bus) voltage set point of PV buses [pu]
    v0: np.ndarray          #: (n_bus) power-flow |V| (load-step conversion) [pu]
    load_model: int         #: LM_POWER | LM_CURRENT | LM_IMPEDANCE
    base_mva: float         #: system base [MVA]
    f0_hz: float            #: nominal frequency [Hz]


class MachineArrays(NamedTuple):
    """Classical machines and their governors (machine base unless stated)."""

    emf: np.ndarray         #: (n_mach) internal EMF magnitude [pu]
    delta0: np.ndarray      #: (n_mach) initial rotor angle [rad]
    inertia_h_s: np.ndarray  #: (n_scen, n_mach) inertia constant H [s]
    mbase: np.ndarray       #: (n_mach) machine base / system base [1]
    damping: np.ndarray     #: (n_mach) damping D [pu power / pu speed]
    pm0: np.ndarray         #: (n_mach) initial mechanical power [pu machine base]
    gov_kind: np.ndarray    #: (n_mach) int, GOV_NONE | GOV_TGOV1 | GOV_IEEEG1
    gov_par: np.ndarray     #: (n_mach, N_GOV_PAR) governor parameters (kernels.common slots)


class MeterArrays(NamedTuple):
    """Bus-frequency meters (ANDES BusFreq)."""

    bus_pos: np.ndarray     #: (n_meter) int, position of the metered bus among retained buses
    tf_s: float             #: angle filter time constant Tf [s]
    tw_s: float             #: washout time constant Tw [s]


class DataCenterArrays(NamedTuple):
    """Data centers of each scenario (rows past ``count`` are unused)."""

    params: np.ndarray      #: (n_scen, n_dc_max, N_PARAMS) packed rows (kernels.datacenter)
    bus_pos: np.ndarray     #: (n_scen, n_dc_max) int, position of the bus among retained buses
    meter: np.ndarray       #: (n_scen, n_dc_max) int, meter driving it, -1: the COI
    count: np.ndarray       #: (n_scen) int, data centers in the scenario
    trip: np.ndarray        #: (n_scen, n_dc_max, N_TRIP) trips (kernels.trip rows)


class EventArrays(NamedTuple):
    """Events of each scenario, sorted by step (rows past ``count`` are unused)."""

    step: np.ndarray        #: (n_scen, n_ev_max) int, step at whose start the event acts
    kind: np.ndarray        #: (n_scen, n_ev_max) int, EV_* kind
    target: np.ndarray      #: (n_scen, n_ev_max) int, machine, or retained-bus position
    value: np.ndarray       #: (n_scen, n_ev_max) size [pu]: load step (system base),
    #: mechanical step (machine base), static unit's P (system base)
    value2: np.ndarray      #: (n_scen, n_ev_max) static unit's Q [pu system base]
    topology: np.ndarray    #: (n_scen, n_ev_max) int, topology after a trip, a fault or a
    #: constant-impedance load step (EV_LOAD_ADMITTANCE), -1 if the event does not change it
    count: np.ndarray       #: (n_scen) int, events in the scenario
    first_s: np.ndarray     #: (n_scen) time of the first event, start of the metrics [s]


class RunSettings(NamedTuple):
    """Integration, network solve, recording and metric settings of the batch."""

    step_s: float           #: fixed step h [s]
    n_steps: int            #: steps to run
    method: int             #: METHOD_RK4 | METHOD_TRAPEZOIDAL
    tol_pu: float           #: Newton tolerance on the mismatch [pu]
    max_iter: int           #: Newton iterations before the Jacobian is refreshed
    refresh_every: int      #: steps between periodic Jacobian refreshes
    record: bool            #: record trajectories at all
    record_every: int       #: record every this many steps
    record_machines: bool   #: record P_e and P_m per machine
    record_datacenters: bool  #: record the data-center outputs
    metrics_meter: int      #: meter the event metrics are taken on, -1: the COI
    rocof_lag: int          #: samples of the RoCoF window


class OutputArrays(NamedTuple):
    """Arrays the kernel writes (allocated by the caller)."""

    frequency_hz: np.ndarray  #: (n_scen, n_rec, 1 + n_meter) COI, then each meter [Hz]
    voltage_pu: np.ndarray    #: (n_scen, n_rec, n_meter) |V| at each metered bus [pu]
    machines_mw: np.ndarray   #: (n_scen, n_rec, 2 n_mach) P_e, then P_m, per machine [MW]
    datacenter: np.ndarray    #: (n_scen, n_rec, n_dc_max, N_OUT) kernels.datacenter outputs
    metrics_grid: np.ndarray  #: (n_scen, len(GRID_METRICS))
    metrics_dc: np.ndarray    #: (n_scen, n_dc_max, len(DC_METRICS))
    status: np.ndarray        #: (n_scen) int, STATUS_*
    fail_time_s: np.ndarray   #: (n_scen) time of a failure [s], NaN if none
    solver_stats: np.ndarray  #: (n_scen, 3) Newton iterations, refreshes, max iterations


# ---------------------------------------------------------------------------------------
# dense LU with partial pivoting (small systems; avoids LAPACK call overhead per step)
# ---------------------------------------------------------------------------------------

@njit(cache=True, error_model='numpy')
def lu_factor(a, piv):
    """In-place LU factorisation with partial pivoting; returns False if singular."""
    n = a.shape[0]
    for k in range(n):
        p = k
        amax = abs(a[k, k])
        for i in range(k + 1, n):
            if abs(a[i, k]) > amax:
                amax = abs(a[i, k])
                p = i
        piv[k] = p
        if amax == 0.0:
            return False
        if p != k:
            for j in range(n):
                tmp = a[k, j]
                a[k, j] = a[p, j]
                a[p, j] = tmp
        inv = 1.0 / a[k, k]
        for i in range(k + 1, n):
            a[i, k] *= inv
            f = a[i, k]
            if f != 0.0:
                for j in range(k + 1, n):
                    a[i, j] -= f * a[k, j]
    return True


@njit(cache=True, error_model='numpy', fastmath=FASTMATH)
def lu_inverse(lu, piv, inv):
    """``inv = A^-1`` from :func:`lu_factor` output (row operations, vectorised over columns).

    The Newton corrections then cost one dense mat-vec, which vectorises far better than
    two triangular solves.
    """
    n = lu.shape[0]
    for i in range(n):
        for j in range(n):
            inv[i, j] = 1.0 if i == j else 0.0
    for k in range(n):                    # apply the row interchanges to the identity
        p = piv[k]
        if p != k:
            for j in range(n):
                tmp = inv[k, j]
                inv[k, j] = inv[p, j]
                inv[p, j] = tmp
    for i in range(n):                    # L y = P I  (unit lower)
        for k in range(i):
            f = lu[i, k]
            if f != 0.0:
                for j in range(n):
                    inv[i, j] -= f * inv[k, j]
    for i in range(n - 1, -1, -1):        # U x = y
        for k in range(i + 1, n):
            f = lu[i, k]
            if f != 0.0:
                for j in range(n):
                    inv[i, j] -= f * inv[k, j]
        d = 1.0 / lu[i, i]
        for j in range(n):
            inv[i, j] *= d


@njit(cache=True, error_model='numpy', fastmath=FASTMATH)
def matvec(a, x, out):
    """``out = a @ x`` (dense)."""
    n = a.shape[0]
    m = a.shape[1]
    for i in range(n):
        acc = 0.0
        for j in range(m):
            acc += a[i, j] * x[j]
        out[i] = acc


# ---------------------------------------------------------------------------------------
# network equations
# ---------------------------------------------------------------------------------------

@njit(cache=True, error_model='numpy')
def _voltages(y, n_bus, v):
    for i in range(n_bus):
        v[i] = y[n_bus + i] * complex(math.cos(y[i]), math.sin(y[i]))


@njit(cache=True, error_model='numpy', fastmath=FASTMATH)
def network_mismatch(Y, y, e, load_zip, p_gen, q_gen, pv_units, v_set, p_draw, v, i_bus, f):
    """Mismatch ``f`` (2 n_bus) at ``y``; also fills bus voltages ``v`` and injections ``i_bus``.

    Returns max |f|.
    """
    n_bus = pv_units.shape[0]
    n_mach = e.shape[0]
    _voltages(y, n_bus, v)
    err = 0.0
    for i in range(n_bus):
        acc = 0j
        for j in range(n_bus):
            acc += Y[i, j] * v[j]
        for g in range(n_mach):
            acc += Y[i, n_bus + g] * e[g]
        i_bus[i] = acc
        s = v[i] * acc.conjugate()
        vm = y[n_bus + i]
        pl = load_zip[i, 0] + load_zip[i, 1] * vm + load_zip[i, 2] * vm * vm
        fp = s.real - (p_gen[i] - pl - p_draw[i])
        if pv_units[i] > 0:
            fq = vm - v_set[i]
        else:
            ql = load_zip[i, 3] + load_zip[i, 4] * vm + load_zip[i, 5] * vm * vm
            fq = s.imag - (q_gen[i] - ql)
        f[i] = fp
        f[n_bus + i] = fq
        err = max(err, abs(fp), abs(fq))
    return err


@njit(cache=True, error_model='numpy')
def _rotate(c, s, d):
    """(cos, sin) of (a + d) from (cos a, sin a): a Taylor rotation for |d| < 0.02 rad (exact
    to round-off, no transcendental call), else the library functions.

    Not inlined on purpose: inlined into the fastmath body of :func:`simulate_scenario`, LLVM
    if-converts the branch and calls cos/sin at every rotation (measured with callgrind)."""
    if abs(d) < 0.02:
        d2 = d * d
        cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 * (1.0 / 720.0)))
        sd = d * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 * (1.0 / 5040.0))))
    else:
        cd = math.cos(d)
        sd = math.sin(d)
    return c * cd - s * sd, s * cd + c * sd


@njit(cache=True, error_model='numpy', fastmath=FASTMATH)
def _rotate_all(c, s, d, sign, n):
    """``(c[i], s[i])`` rotated by ``sign * d[i]`` for ``i < n``, as :func:`_rotate`.

    When every angle is small (the normal case) one branch-free Taylor loop does all of them
    (it vectorises and calls no library function); a loop calling :func:`_rotate` per
    element gets if-converted by LLVM into cos/sin calls for every element. A plain call, not
    ``inline='always'``: inlined at numba's IR level, its three array arguments cost six
    reference-count updates per call (callgrind, docs/machines.md §9); the fastmath flags are
    those of the kernels that inlined it before."""
    small = True
    for i in range(n):
        if abs(d[i]) >= 0.02:
            small = False
    if small:
        for i in range(n):
            di = sign * d[i]
            d2 = di * di
            cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 * (1.0 / 720.0)))
            sd = di * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 * (1.0 / 5040.0))))
            ci = c[i]
            si = s[i]
            c[i] = ci * cd - si * sd
            s[i] = si * cd + ci * sd
    else:
        for i in range(n):
            c[i], s[i] = _rotate(c[i], s[i], sign * d[i])


@njit(cache=True, error_model='numpy', inline='always')
def _bus_voltages(y, n_bus, bc, bs, vr, vi):
    """Rectangular bus voltages from |V| = y[n_bus:] and the kept (cos, sin) of the angles."""
    for i in range(n_bus):
        vr[i] = y[n_bus + i] * bc[i]
        vi[i] = y[n_bus + i] * bs[i]


@njit(cache=True, error_model='numpy', fastmath=FASTMATH)
def network_mismatch_re(G, B, y, load_zip, p_gen, q_gen, pv_units, v_set, p_draw, vr, vi, f):
    """:func:`network_mismatch` in real arithmetic (the hot path; vectorises).

    ``vr, vi`` (n_bus + n_mach): node voltages (buses, then the machine EMFs) consistent with ``y``,
    set by the caller. ``G, B``: real and imaginary parts of ``Y``.
    """
    n_bus = pv_units.shape[0]
    n_node = vr.shape[0]
    err = 0.0
    for i in range(n_bus):
        ir = 0.0
        ii = 0.0
        for j in range(n_node):
            g = G[i, j]
            b = B[i, j]
            ir += g * vr[j] - b * vi[j]
            ii += g * vi[j] + b * vr[j]
        p = vr[i] * ir + vi[i] * ii
        q = vi[i] * ir - vr[i] * ii
        vm = y[n_bus + i]
        pl = load_zip[i, 0] + load_zip[i, 1] * vm + load_zip[i, 2] * vm * vm
        fp = p - (p_gen[i] - pl - p_draw[i])
        if pv_units[i] > 0:
            fq = vm - v_set[i]
        else:
            ql = load_zip[i, 3] + load_zip[i, 4] * vm + load_zip[i, 5] * vm * vm
            fq = q - (q_gen[i] - ql)
        f[i] = fp
        f[n_bus + i] = fq
        err = max(err, abs(fp), abs(fq))
    return err


@njit(cache=True, error_model='numpy', fastmath=FASTMATH)
def machine_power_re(G, B, vr, vi, in_service, n_bus, pe):
    """Air-gap power of each machine [pu system base], real arithmetic."""
    n_node = vr.shape[0]
    n_mach = in_service.shape[0]
    for g in range(n_mach):
        if in_service[g] == 0:
            pe[g] = 0.0
            continue
        r = n_bus + g
        ir = 0.0
        ii = 0.0
        for j in range(n_node):
            ir += G[r, j] * vr[j] - B[r, j] * vi[j]
            ii += G[r, j] * vi[j] + B[r, j] * vr[j]
        pe[g] = vr[r] * ir + vi[r] * ii


@njit(cache=True, error_model='numpy')
def network_jacobian(Y, y, e, load_zip, pv_units, v, i_bus, jac, jac_u):
    """Jacobian ``jac = dF/dy`` (n_y x n_y, n_y = 2 n_bus) and ``jac_u = dF/d[delta, P_bus]``
    (n_y x (n_mach + n_bus)).

    Needs ``v``, ``i_bus`` from :func:`network_mismatch` at the same ``y``.
    """
    n_bus = pv_units.shape[0]
    n_mach = e.shape[0]
    jac[:, :] = 0.0
    jac_u[:, :] = 0.0
    for i in range(n_bus):
        vi = v[i]
        vm_i = y[n_bus + i]
        si = vi * i_bus[i].conjugate()
        for k in range(n_bus):
            vk = v[k]
            if k == i:
                dsa = 1j * si - 1j * vm_i * vm_i * Y[i, i].conjugate()
                dsm = si / vm_i + vm_i * Y[i, i].conjugate()
            else:
                dsa = -1j * vi * (Y[i, k] * vk).conjugate()
                dsm = vi * (Y[i, k] * vk / y[n_bus + k]).conjugate()
            jac[i, k] = dsa.real
            jac[i, n_bus + k] = dsm.real
            if pv_units[i] == 0:
                jac[n_bus + i, k] = dsa.imag
                jac[n_bus + i, n_bus + k] = dsm.imag
        jac[i, n_bus + i] += load_zip[i, 1] + 2.0 * load_zip[i, 2] * vm_i
        if pv_units[i] > 0:
            jac[n_bus + i, n_bus + i] = 1.0
        else:
            jac[n_bus + i, n_bus + i] += load_zip[i, 4] + 2.0 * load_zip[i, 5] * vm_i
        for g in range(n_mach):
            dsd = -1j * vi * (Y[i, n_bus + g] * e[g]).conjugate()
            jac_u[i, g] = dsd.real
            if pv_units[i] == 0:
                jac_u[n_bus + i, g] = dsd.imag
        jac_u[i, n_mach + i] = 1.0     # dF_P,i / dP_draw,i  (extra load at bus i, pu)


@njit(cache=True, error_model='numpy')
def machine_power_partials(Y, v, y, e, in_service, dpe_dy, dpe_ddelta):
    """dPe/dy (n_mach x 2 n_bus) and explicit dPe/ddelta (n_mach x n_mach)."""
    n_bus = v.shape[0]
    n_mach = e.shape[0]
    dpe_dy[:, :] = 0.0
    dpe_ddelta[:, :] = 0.0
    for g in range(n_mach):
        if in_service[g] == 0:
            continue
        eg = e[g]
        acc = 0j
        for j in range(n_bus):
            acc += Y[n_bus + g, j] * v[j]
            dpe_dy[g, j] = (eg * (Y[n_bus + g, j] * 1j * v[j]).conjugate()).real
            dpe_dy[g, n_bus + j] = (eg * (Y[n_bus + g, j] * v[j] / y[n_bus + j]).conjugate()).real
        for h in range(n_mach):
            acc += Y[n_bus + g, n_bus + h] * e[h]
            dpe_ddelta[g, h] = (eg * (Y[n_bus + g, n_bus + h] * 1j * e[h]).conjugate()).real
        dpe_ddelta[g, g] += (1j * eg * acc.conjugate()).real


@njit(cache=True, error_model='numpy')
def refresh_linearisation(Y, y, e, load_zip, pv_units, in_service, v, i_bus, jac, pivots,
                          jac_inv, jac_u, dpe_dy, dpe_ddelta, dy_du, dpe_du, u_cols):
    """Factor the Jacobian at ``y`` (fills ``v``, ``i_bus`` there) and fill columns ``u_cols``
    of ``dy_du = dy/du`` and ``dpe_du = dPe/du`` for
    ``u = [delta (n_mach), P_draw at each retained bus (n_bus)]``.

    Returns False if the Jacobian is singular.
    """
    n_bus = pv_units.shape[0]
    n_mach = e.shape[0]
    n_y = 2 * n_bus
    _voltages(y, n_bus, v)
    for i in range(n_bus):
        acc = 0j
        for j in range(n_bus):
            acc += Y[i, j] * v[j]
        for g in range(n_mach):
            acc += Y[i, n_bus + g] * e[g]
        i_bus[i] = acc
    network_jacobian(Y, y, e, load_zip, pv_units, v, i_bus, jac, jac_u)
    if not lu_factor(jac, pivots):
        return False
    lu_inverse(jac, pivots, jac_inv)
    for ci in range(u_cols.shape[0]):
        c = u_cols[ci]
        for r in range(n_y):
            acc = 0.0
            for q in range(n_y):
                acc -= jac_inv[r, q] * jac_u[q, c]
            dy_du[r, c] = acc
    machine_power_partials(Y, v, y, e, in_service, dpe_dy, dpe_ddelta)
    for g in range(n_mach):
        for ci in range(u_cols.shape[0]):
            c = u_cols[ci]
            acc = dpe_ddelta[g, c] if c < n_mach else 0.0
            for r in range(n_y):
                acc += dpe_dy[g, r] * dy_du[r, c]
            dpe_du[g, c] = acc
    return True


# ---------------------------------------------------------------------------------------
# machine, governor, meter and data-center derivatives
# ---------------------------------------------------------------------------------------

# reciprocal / ratio slots of the governor parameters (``_governor_recip``)
GR_INV_R, GR_INV_T1, GR_INV_T3, GR_T2_T3 = 0, 1, 2, 3          # TGOV1
GR_INV_IT1, GR_IT2_IT1, GR_INV_IT3 = 0, 1, 2                  # IEEEG1
GR_INV_T4, GR_KSUM = 4, 8                                     # IEEEG1, 4 slots each
N_GR = 12


@njit(cache=True, error_model='numpy')
def _governor_recip(gov_kind, par):
    """Reciprocals and ratios of the governor time constants, once per run, so that the
    derivatives in the hot loop multiply instead of divide (``(n_mach, N_GR)``)."""
    n_mach = gov_kind.shape[0]
    recip = np.zeros((n_mach, N_GR))
    for g in range(n_mach):
        if gov_kind[g] == GOV_TGOV1:
            recip[g, GR_INV_R] = 1.0 / par[g, TG_R]
            if par[g, TG_T1] > 0.0:
                recip[g, GR_INV_T1] = 1.0 / par[g, TG_T1]
            recip[g, GR_INV_T3] = 1.0 / par[g, TG_T3]
            recip[g, GR_T2_T3] = par[g, TG_T2] / par[g, TG_T3]
        elif gov_kind[g] == GOV_IEEEG1:
            if par[g, IG_T1] > 0.0:
                recip[g, GR_INV_IT1] = 1.0 / par[g, IG_T1]
                recip[g, GR_IT2_IT1] = par[g, IG_T2] / par[g, IG_T1]
            recip[g, GR_INV_IT3] = 1.0 / par[g, IG_T3]
            for s in range(4):
                t = par[g, IG_T4 + s]
                if t > 0.0:
                    recip[g, GR_INV_T4 + s] = 1.0 / t
                recip[g, GR_KSUM + s] = par[g, IG_KN + 2 * s] + par[g, IG_KN + 2 * s + 1]
    return recip


@njit(cache=True, error_model='numpy', inline='always')
def _governor(kind, par, recip, g, x, dx, s0, dw, pm0):
    """Mechanical power [pu machine base] of machine ``g`` at speed deviation ``dw`` [pu];
    governor states at ``x[s0:s0+6]``, derivatives written to the used slots of
    ``dx[s0:s0+6]`` (the caller keeps the unused slots at 0). ``par`` is the
    (n_mach, N_GOV_PAR) parameter array, ``recip`` its :func:`_governor_recip`."""
    if kind == GOV_TGOV1:
        valve_demand = pm0 - dw * recip[g, GR_INV_R]
        if par[g, TG_T1] > 0.0:
            valve = x[s0]
            d_valve = (valve_demand - valve) * recip[g, GR_INV_T1]
            if (valve >= par[g, TG_VMAX] and d_valve > 0.0) \
                    or (valve <= par[g, TG_VMIN] and d_valve < 0.0):
                d_valve = 0.0
            dx[s0] = d_valve
        else:
            valve = min(max(valve_demand, par[g, TG_VMIN]), par[g, TG_VMAX])
        turbine = x[s0 + 1]
        dx[s0 + 1] = (valve - turbine) * recip[g, GR_INV_T3]
        return recip[g, GR_T2_T3] * (valve - turbine) + turbine - par[g, TG_DT] * dw
    if kind == GOV_IEEEG1:
        speed_error = -dw
        if par[g, IG_T1] > 0.0:
            lag = x[s0]
            dx[s0] = (speed_error - lag) * recip[g, GR_INV_IT1]
            lead_lag = par[g, IG_K] * (recip[g, GR_IT2_IT1] * (speed_error - lag) + lag)
        else:
            lead_lag = par[g, IG_K] * speed_error
        valve = x[s0 + 1]
        valve_speed = (lead_lag + pm0 - valve) * recip[g, GR_INV_IT3]
        valve_speed = min(max(valve_speed, par[g, IG_UC]), par[g, IG_UO])
        if (valve >= par[g, IG_PMAX] and valve_speed > 0.0) \
                or (valve <= par[g, IG_PMIN] and valve_speed < 0.0):
            valve_speed = 0.0
        dx[s0 + 1] = valve_speed
        upstream = valve
        power = 0.0
        for s in range(4):                 # the four turbine sections T4..T7
            if par[g, IG_T4 + s] > 0.0:
                section = x[s0 + 2 + s]
                dx[s0 + 2 + s] = (upstream - section) * recip[g, GR_INV_T4 + s]
            else:
                section = upstream
            power += recip[g, GR_KSUM + s] * section
            upstream = section
        return power
    return pm0


@njit(cache=True, error_model='numpy', inline='always')
def _governor_limit(kind, par, g):
    """(slot, lower, upper): the governor state of machine ``g`` (offset from its first
    governor state) held in [lower, upper] after a step (the non-windup valve limit);
    slot -1: none."""
    if kind == GOV_TGOV1 and par[g, TG_T1] > 0.0:
        return 0, par[g, TG_VMIN], par[g, TG_VMAX]
    if kind == GOV_IEEEG1:
        return 1, par[g, IG_PMIN], par[g, IG_PMAX]
    return -1, 0.0, 0.0


@njit(cache=True, error_model='numpy', inline='always')
def _clamp_governor(kind, par, g, x, s0):
    """Non-windup limits of the governor states of machine ``g`` after a step
    (:func:`_governor_limit`). Inlined with its array arguments it costs four reference-count
    updates per call (callgrind); the detailed kernel takes :func:`_governor_limit` once per
    run and clamps with scalars instead (docs/machines.md §9)."""
    slot, lower, upper = _governor_limit(kind, par, g)
    if slot >= 0:
        x[s0 + slot] = min(max(x[s0 + slot], lower), upper)


@njit(cache=True, error_model='numpy', inline='always')
def _meter_dev_pu(x, s0, tw_s, f0_hz):
    """BusFreq output at state offset ``s0``: deviation [pu] = (x_L - x_W) / (Tw 2 pi f0)."""
    return (x[s0] - x[s0 + 1]) / (tw_s * 2.0 * math.pi * f0_hz)


@njit(cache=True, error_model='numpy', inline='always')
def _coi_dev_pu(x, n_mach, in_service, inertia_weight):
    """Centre-of-inertia speed deviation [pu], weights H*S of the machines in service."""
    hs = 0.0
    acc = 0.0
    for g in range(n_mach):
        if in_service[g] > 0:
            hs += inertia_weight[g]
            acc += inertia_weight[g] * x[n_mach + g]
    return acc / hs if hs > 0.0 else 0.0


@njit(cache=True, error_model='numpy', inline='always')
def _dc_signal_hz(x, d, dc_meter, n_mach, meter_off, in_service, inertia_weight, tw_s, f0_hz):
    """Frequency deviation seen by data center ``d`` [Hz]: its meter, or the COI if -1."""
    m = dc_meter[d]
    if m >= 0:
        return _meter_dev_pu(x, meter_off + 2 * m, tw_s, f0_hz) * f0_hz
    return _coi_dev_pu(x, n_mach, in_service, inertia_weight) * f0_hz


# ---------------------------------------------------------------------------------------
# the steps of one scenario (inlined into simulate_scenario, or rare enough to be calls)
# ---------------------------------------------------------------------------------------

@njit(cache=True, error_model='numpy', fastmath=FASTMATH)
def _apply_event(kind, target, value, value2, load_model, v0, in_service, p_gen, q_gen,
                 pv_units, load_zip, pm_step):
    """Apply one event to the scenario's copies of the network and machine data (values in
    pu as :class:`EventArrays`); True if the network Jacobian must be refreshed."""
    if kind == EV_MACHINE_TRIP:
        in_service[target] = 0
        return True
    if kind == EV_LINE_TRIP or kind == EV_FAULT_ON or kind == EV_FAULT_OFF:
        return True
    if kind == EV_STATIC_TRIP:
        p_gen[target] -= value
        q_gen[target] -= value2
        if pv_units[target] > 0:
            pv_units[target] -= 1
        return True
    if kind == EV_LOAD_STEP:
        if load_model == LM_POWER:
            load_zip[target, 0] += value
        elif load_model == LM_CURRENT:
            load_zip[target, 1] += value / v0[target]
        else:
            load_zip[target, 2] += value / (v0[target] * v0[target])
        return load_model != LM_POWER
    if kind == EV_MECH_STEP:
        pm_step[target] += value
    return False


@njit(cache=True, error_model='numpy', fastmath=FASTMATH)
def _initial_state(x, machines, gov_off, meters, y0, theta0_meter, dc_params_flat, n_dc,
                   dc_off):
    """The pre-event steady state: rotor angles, zero speed deviation, governors at P_m0,
    meters at rest, data centers idle (:func:`dc_initial_state`)."""
    n_mach = machines.emf.shape[0]
    for g in range(n_mach):
        x[g] = machines.delta0[g]
        x[n_mach + g] = 0.0
        s0 = gov_off + g * N_GOV_STATES
        pm0 = machines.pm0[g]
        if machines.gov_kind[g] == GOV_TGOV1:
            x[s0] = pm0
            x[s0 + 1] = pm0
        elif machines.gov_kind[g] == GOV_IEEEG1:
            x[s0] = 0.0
            for j in range(1, N_GOV_STATES):
                x[s0 + j] = pm0
    for m in range(meters.bus_pos.shape[0]):
        theta0_meter[m] = y0[meters.bus_pos[m]]
    for d in range(n_dc):
        dc_initial_state(x, dc_off + d * N_STATES, dc_params_flat, d * N_PARAMS, 1, 0)


class _Linearisation(NamedTuple):
    """Work arrays of :func:`refresh_linearisation` for one scenario (built in the kernel)."""

    v_bus: np.ndarray        #: (n_bus) complex bus voltages at the last refresh [pu]
    i_bus: np.ndarray        #: (n_bus) complex injections there [pu]
    jac: np.ndarray          #: (n_y, n_y) Jacobian, then its LU factors
    pivots: np.ndarray       #: (n_y) int, LU row interchanges
    jac_inv: np.ndarray      #: (n_y, n_y) inverse Jacobian (the Newton corrections)
    jac_u: np.ndarray        #: (n_y, n_u) dF/du
    dpe_dy: np.ndarray       #: (n_mach, n_y) dP_e/dy
    dpe_ddelta: np.ndarray   #: (n_mach, n_mach) explicit dP_e/d delta
    dy_du: np.ndarray        #: (n_y, n_u) sensitivities of the network unknowns
    dpe_du: np.ndarray       #: (n_mach, n_u) sensitivities of the machine powers
    u_cols: np.ndarray       #: columns of u that can change (rotor angles, data-center buses)


@njit(cache=True, error_model='numpy', inline='always')
def _refresh(y_red, y, e_mach, load_zip, pv_units, in_service, lin):
    """:func:`refresh_linearisation` on the arrays of ``lin``; False if the Jacobian is
    singular."""
    return refresh_linearisation(y_red, y, e_mach, load_zip, pv_units, in_service, lin.v_bus,
                                 lin.i_bus, lin.jac, lin.pivots, lin.jac_inv, lin.jac_u,
                                 lin.dpe_dy, lin.dpe_ddelta, lin.dy_du, lin.dpe_du, lin.u_cols)


@njit(cache=True, error_model='numpy', inline='always')
def _stage_derivatives(x_stage, dx_stage, du, n_mach, n_dc, gov_off, meter_off, in_service,
                       pe_step, dpe_du, dy_du, dc_bus, gov_kind, gov_par, gov_recip, pm0,
                       pm_step, damping, inv_2h, inv_mbase, omega0, meter_bus_pos,
                       theta_meter_step, theta0_meter, inv_tf, inv_tw):
    """Derivatives of the machines, governors and meters at one integrator stage, on the
    network linearised about the step start: ``du`` = change of [delta, P_dc (pu)] since
    then, ``pe_step``/``theta_meter_step`` the step-start machine powers and meter angles."""
    for g in range(n_mach):
        s0 = gov_off + g * N_GOV_STATES
        if in_service[g] == 0:
            dx_stage[g] = 0.0
            dx_stage[n_mach + g] = 0.0
            for j in range(N_GOV_STATES):
                dx_stage[s0 + j] = 0.0
            continue
        # electrical power from u = [delta, P_draw at retained buses]
        pe = pe_step[g]
        for h in range(n_mach):
            pe += dpe_du[g, h] * du[h]
        for d in range(n_dc):
            pe += dpe_du[g, n_mach + dc_bus[d]] * du[n_mach + d]
        dw = x_stage[n_mach + g]
        pm = (_governor(gov_kind[g], gov_par, gov_recip, g, x_stage, dx_stage, s0, dw, pm0[g])
              - pm_step[g])
        dx_stage[g] = omega0 * dw
        dx_stage[n_mach + g] = (pm - pe * inv_mbase[g] - damping[g] * dw) * inv_2h[g]
    # bus-frequency meters (ANDES BusFreq: lag Tf on the angle, washout Tw)
    for m in range(meter_bus_pos.shape[0]):
        row = meter_bus_pos[m]
        theta = theta_meter_step[m]
        for h in range(n_mach):
            theta += dy_du[row, h] * du[h]
        for d in range(n_dc):
            theta += dy_du[row, n_mach + dc_bus[d]] * du[n_mach + d]
        s0 = meter_off + 2 * m
        dx_stage[s0] = ((theta - theta0_meter[m]) - x_stage[s0]) * inv_tf
        dx_stage[s0 + 1] = (x_stage[s0] - x_stage[s0 + 1]) * inv_tw


# ---------------------------------------------------------------------------------------
# batch driver
# ---------------------------------------------------------------------------------------

@njit(cache=True, nogil=True, error_model='numpy', fastmath=FASTMATH)
def simulate_scenario(si, network, machines, meters, datacenters, events, settings, out):
    """Scenario ``si`` of a batch (serial; compiled once; ``nogil``: the scenarios of a batch
    run on the cores' threads, ``dcffr.kernels.threads.run_blocks``).

    Sizes: ``n_bus`` retained buses, ``n_mach`` machines, ``n_meter`` meters, ``n_dc`` data
    centers; network unknowns ``y = [angle (n_bus), |V| (n_bus)]`` (``n_y``); linearisation
    inputs ``u = [delta (n_mach), P_draw at each retained bus (n_bus)]`` (``n_u``).
    """
    n_bus = network.pv_units.shape[0]
    n_mach = machines.emf.shape[0]
    n_meter = meters.bus_pos.shape[0]
    n_dc_max = datacenters.params.shape[1]
    n_dc = datacenters.count[si]
    n_y = 2 * n_bus
    n_u = n_mach + n_bus
    n_states = 2 * n_mach + n_mach * N_GOV_STATES + 2 * n_meter + n_dc_max * N_STATES
    # the integrator's loops stop after the scenario's own data centers (the slots of the
    # batch's other rows stay 0)
    n_active = 2 * n_mach + n_mach * N_GOV_STATES + 2 * n_meter + n_dc * N_STATES
    gov_off = 2 * n_mach                        # state offsets: governors, meters, data centers
    meter_off = gov_off + n_mach * N_GOV_STATES
    dc_off = meter_off + 2 * n_meter
    f0_hz = network.f0_hz
    h = settings.step_s
    n_steps = settings.n_steps
    tol_pu = settings.tol_pu
    max_iter = settings.max_iter
    tw_s = meters.tw_s
    delta0 = machines.delta0
    gov_kind = machines.gov_kind
    gov_par = machines.gov_par
    pm0 = machines.pm0
    damping = machines.damping
    meter_bus_pos = meters.bus_pos
    n_rec = out.frequency_hz.shape[1]
    # ---- states: x, an integrator stage, derivatives (the *_unused ones are written by
    # evaluations that only need the outputs: data centers at the step start, governors
    # when recording)
    x = np.zeros(n_states)
    x_stage = np.zeros(n_states)
    dx_stage = np.zeros(n_states)
    dx_sum = np.zeros(n_states)
    dx_dc_unused = np.zeros(n_states)
    dx_gov_unused = np.zeros(n_states)
    omega0 = 2.0 * math.pi * f0_hz
    # ---- the scenario's copies of what events change
    load_zip = network.load_zip[si].copy()
    p_gen = network.p_gen.copy()
    q_gen = network.q_gen.copy()
    pv_units = network.pv_units.copy()
    in_service = np.ones(n_mach, dtype=np.int64)
    pm_step = np.zeros(n_mach)                  # mechanical-power steps [pu machine base]
    # ---- the network: unknowns, complex bus voltages and injections, machine EMFs
    y = network.y0.copy()
    v_bus = np.zeros(n_bus, dtype=np.complex128)
    i_bus = np.zeros(n_bus, dtype=np.complex128)
    e_mach = np.zeros(n_mach, dtype=np.complex128)
    # node voltages and the real/imaginary reduced matrices of the current topology with the
    # node index padded with zeros to a multiple of 16: the vectorised row loops of the
    # mismatch and the machine powers then have no scalar remainder (31 nodes left 7 scalar
    # iterations per row). Copied at the start and when an event changes the topology (a
    # batch may hold one topology per load step: copying all of them per scenario would not
    # scale)
    n_node = n_bus + n_mach
    n_node_pad = (n_node + 15) // 16 * 16
    v_re = np.zeros(n_node_pad)
    v_im = np.zeros(n_node_pad)
    g_red = np.zeros((n_node, n_node_pad))
    b_red = np.zeros((n_node, n_node_pad))
    bus_cos = np.zeros(n_bus)          # cos / sin of the bus angles, kept by small rotations
    bus_sin = np.zeros(n_bus)
    rotor_cos = np.zeros(n_mach)       # cos / sin of the rotor angles
    rotor_sin = np.zeros(n_mach)
    rotor_trig_angle = np.zeros(n_mach)  # rotor angles at which rotor_cos, rotor_sin hold
    # ---- Newton and the linearisation (refresh_linearisation)
    mismatch = np.zeros(n_y)
    jac = np.zeros((n_y, n_y))
    pivots = np.zeros(n_y, dtype=np.int64)
    jac_inv = np.zeros((n_y, n_y))
    jac_u = np.zeros((n_y, n_u))
    dpe_dy = np.zeros((n_mach, n_y))
    dpe_ddelta = np.zeros((n_mach, n_mach))
    dy_du = np.zeros((n_y, n_u))
    dpe_du = np.zeros((n_mach, n_u))
    y_step = np.zeros(n_y)             # Newton correction, or the predictor's increment
    p_dc_bus = np.zeros(n_bus)         # data-center draw change per retained bus [pu]
    pe_step = np.zeros(n_mach)         # at the step start: P_e [pu], rotor angles,
    delta_step = np.zeros(n_mach)      # data-center draws [MW], meter bus angles [rad]
    delta_prev = delta0.copy()         # at the last network solve
    p_dc_mw = np.zeros(n_dc_max)
    p_dc_stage_mw = np.zeros(n_dc_max)
    p_dc_step_mw = np.zeros(n_dc_max)
    p_dc_prev_mw = np.zeros(n_dc_max)
    theta_meter_step = np.zeros(n_meter)
    theta0_meter = np.zeros(n_meter)
    # ---- data centers (kernels.datacenter layout, one lane)
    dc_out = np.zeros(n_dc_max * N_OUT)
    dc_out_stage = np.zeros(n_dc_max * N_OUT)
    df_held_hz = np.zeros(n_dc_max)    # delayed controller input, held over the step
    df_dc_hz = np.zeros(1)
    dc_params = datacenters.params[si]
    dc_params_flat = dc_params.reshape(-1)
    dc_bus = datacenters.bus_pos[si]
    dc_meter = datacenters.meter[si]
    dc_trip = datacenters.trip[si]
    max_delay = 0
    for d in range(n_dc):
        max_delay = max(max_delay, int(dc_params[d, P_DELAY_STEPS]))
    df_delay_ring = np.zeros((n_dc_max, max_delay + 1))
    # the sites' meters or the aggregator's signal (kernels.measurement), if any is not ideal
    meas_on, meas_cols = meas_width(dc_params_flat, n_dc, N_PARAMS, P_MEAS0, 1)
    meas_state = np.zeros((n_dc_max, N_MEAS_STATES))
    meas_ring = np.zeros((n_dc_max, 2, meas_cols))
    # ---- reciprocals, once per run: the hot loop multiplies instead of dividing
    inertia_h_s = machines.inertia_h_s[si]
    inertia_weight = np.zeros(n_mach)  # H S, the COI weights
    for g in range(n_mach):
        inertia_weight[g] = inertia_h_s[g] * machines.mbase[g]
    gov_recip = _governor_recip(gov_kind, gov_par)
    inv_2h = np.zeros(n_mach)
    inv_mbase = np.zeros(n_mach)
    for g in range(n_mach):
        inv_2h[g] = 1.0 / (2.0 * inertia_h_s[g])
        inv_mbase[g] = 1.0 / machines.mbase[g]
    inv_base = 1.0 / network.base_mva
    inv_tf = 1.0 / meters.tf_s
    inv_tw = 1.0 / tw_s
    u_cols = np.zeros(n_mach + n_dc, dtype=np.int64)   # columns of u that can change
    for g in range(n_mach):
        u_cols[g] = g
    for d in range(n_dc):
        u_cols[n_mach + d] = n_mach + dc_bus[d]
    lin = _Linearisation(v_bus, i_bus, jac, pivots, jac_inv, jac_u, dpe_dy, dpe_ddelta, dy_du,
                         dpe_du, u_cols)
    y_pred_err = np.zeros(n_y)         # last step's prediction error, carried
    y_pred = np.zeros(n_y)
    du = np.zeros(n_mach + n_dc_max)   # change of the linearisation inputs [delta, P_dc (pu)]
    # ---- initial state and metric accumulators
    _initial_state(x, machines, gov_off, meters, network.y0, theta0_meter, dc_params_flat,
                   n_dc, dc_off)
    for i in range(n_bus):
        bus_cos[i] = math.cos(y[i])
        bus_sin[i] = math.sin(y[i])
    for g in range(n_mach):
        rotor_cos[g] = math.cos(x[g])
        rotor_sin[g] = math.sin(x[g])
        rotor_trig_angle[g] = x[g]
    grid_acc = np.zeros(G_HEADER + settings.rocof_lag)
    dc_acc = np.zeros(n_dc_max * D_SIZE)
    grid_metrics_init(grid_acc, 0, events.first_s[si])
    for d in range(n_dc):
        dc_metrics_init(dc_acc, d * D_SIZE, events.first_s[si])
    topology = 0
    need_refresh = True
    since_refresh = 0
    out.status[si] = STATUS_OK
    out.fail_time_s[si] = np.nan
    stats = out.solver_stats[si]
    stats[ST_NEWTON] = 0.0
    stats[ST_REFRESH] = 0.0
    stats[ST_MAXIT] = 0.0
    next_event = 0
    y_red = network.y_cfg[0]    # the current topology's matrix, re-taken at events
    topology_now = -1           # topology held in g_red, b_red
    # ---- the step loop works on borrowed views (kernels.borrowed): the helpers inlined into
    # it then cost no atomic reference-count updates (27 % of a batch, and the shared
    # arrays' counts moved between the cores of a parallel batch); the owners live to the end
    owners = (x, x_stage, dx_stage, dx_sum, dx_dc_unused, dx_gov_unused, in_service, pm_step,
              y, e_mach, v_re, v_im, g_red, b_red, bus_cos, bus_sin, rotor_cos, rotor_sin,
              rotor_trig_angle, mismatch, y_step, p_dc_bus, pe_step, delta_step, delta_prev,
              theta_meter_step, theta0_meter, inertia_weight, gov_recip, inv_2h, inv_mbase,
              y_pred_err, y_pred, du, dy_du, dpe_du, jac_inv, load_zip, p_gen, q_gen, pv_units)
    x = borrowed(x)
    x_stage = borrowed(x_stage)
    dx_stage = borrowed(dx_stage)
    dx_sum = borrowed(dx_sum)
    dx_dc_unused = borrowed(dx_dc_unused)
    dx_gov_unused = borrowed(dx_gov_unused)
    in_service = borrowed(in_service)
    pm_step = borrowed(pm_step)
    y = borrowed(y)
    e_mach = borrowed(e_mach)
    v_re = borrowed(v_re)
    v_im = borrowed(v_im)
    g_red = borrowed(g_red)
    b_red = borrowed(b_red)
    bus_cos = borrowed(bus_cos)
    bus_sin = borrowed(bus_sin)
    rotor_cos = borrowed(rotor_cos)
    rotor_sin = borrowed(rotor_sin)
    rotor_trig_angle = borrowed(rotor_trig_angle)
    mismatch = borrowed(mismatch)
    y_step = borrowed(y_step)
    p_dc_bus = borrowed(p_dc_bus)
    pe_step = borrowed(pe_step)
    delta_step = borrowed(delta_step)
    delta_prev = borrowed(delta_prev)
    theta_meter_step = borrowed(theta_meter_step)
    theta0_meter = borrowed(theta0_meter)
    inertia_weight = borrowed(inertia_weight)
    gov_recip = borrowed(gov_recip)
    inv_2h = borrowed(inv_2h)
    inv_mbase = borrowed(inv_mbase)
    y_pred_err = borrowed(y_pred_err)
    y_pred = borrowed(y_pred)
    du = borrowed(du)
    dy_du = borrowed(dy_du)
    dpe_du = borrowed(dpe_du)
    jac_inv = borrowed(jac_inv)
    load_zip = borrowed(load_zip)
    p_gen = borrowed(p_gen)
    q_gen = borrowed(q_gen)
    pv_units = borrowed(pv_units)
    gov_kind = borrowed(gov_kind)           # the batch's arrays (the kernel's caller owns them)
    gov_par = borrowed(gov_par)
    pm0 = borrowed(pm0)
    damping = borrowed(damping)
    meter_bus_pos = borrowed(meter_bus_pos)
    emf = borrowed(machines.emf)
    v_set = borrowed(network.v_set)
    dc_bus = borrowed(dc_bus)
    dc_meter = borrowed(dc_meter)
    stats = borrowed(stats)
    for k in range(n_steps + 1):
        t = k * h
        # ---- events due at this step
        event_now = False
        while next_event < events.count[si] and events.step[si, next_event] <= k:
            event_now = True
            kind = events.kind[si, next_event]
            if _apply_event(kind, events.target[si, next_event], events.value[si, next_event],
                            events.value2[si, next_event], network.load_model, network.v0,
                            in_service, p_gen, q_gen, pv_units, load_zip, pm_step):
                need_refresh = True
            if events.topology[si, next_event] >= 0:     # trips, faults, Z-load steps
                topology = events.topology[si, next_event]
                need_refresh = True
            next_event += 1
        if topology != topology_now:
            y_red = network.y_cfg[topology]
            for i in range(n_node):
                for j in range(n_node):
                    g_red[i, j] = network.g_cfg[topology, i, j]
                    b_red[i, j] = network.b_cfg[topology, i, j]
            topology_now = topology
        # ---- delayed data-center inputs, held over the step
        if meas_on:                       # the meters sample the step start
            for d in range(n_dc):
                meas_sample(meas_state, meas_ring, d, dc_params_flat, d * N_PARAMS + P_MEAS0, 1,
                            0, k, _dc_signal_hz(x, d, dc_meter, n_mach, meter_off, in_service,
                                                inertia_weight, tw_s, f0_hz), h, False)
        for d in range(n_dc):
            delay = int(dc_params[d, P_DELAY_STEPS])
            if delay > 0:
                s0 = dc_off + d * N_STATES
                raw = _dc_signal_hz(x, d, dc_meter, n_mach, meter_off, in_service,
                                    inertia_weight, tw_s, f0_hz)
                if meas_on:
                    raw = meas_value(meas_state, d, dc_params_flat, d * N_PARAMS + P_MEAS0, 1, 0,
                                     raw)
                df_delay_ring[d, k % (delay + 1)] = measured_hz(x, s0, dc_params_flat,
                                                                d * N_PARAMS, raw, 1, 0)
                df_held_hz[d] = df_delay_ring[d, (k + 1) % (delay + 1)] if k >= delay else 0.0
        # ---- the network at x_k needs P_dc(x_k): evaluate the data centers first
        for d in range(n_dc):
            df_dc_hz[0] = _dc_signal_hz(x, d, dc_meter, n_mach, meter_off, in_service,
                                        inertia_weight, tw_s, f0_hz)
            if meas_on:
                df_dc_hz[0] = meas_value(meas_state, d, dc_params_flat, d * N_PARAMS + P_MEAS0,
                                         1, 0, df_dc_hz[0])
            dc_eval(x, dc_off + d * N_STATES, dc_params_flat, d * N_PARAMS, df_dc_hz, 0,
                    df_held_hz, d, dx_dc_unused, dc_out, d * N_OUT, 1)
            p_dc_mw[d] = scale_to_connected(dc_out, d * N_OUT, 1, 0,
                                            row_connected_fraction(dc_trip, d, t, t))
        for i in range(n_bus):
            p_dc_bus[i] = 0.0
        for d in range(n_dc):
            p_dc_bus[dc_bus[d]] += (p_dc_mw[d] - dc_params[d, P_P0]) * inv_base
        # ---- network solve at the step start (predictor from the linearisation)
        for g in range(n_mach):
            du[g] = x[g] - rotor_trig_angle[g]
            rotor_trig_angle[g] = x[g]
        _rotate_all(rotor_cos, rotor_sin, du, 1.0, n_mach)
        for g in range(n_mach):
            e_re = emf[g] * rotor_cos[g]
            e_im = emf[g] * rotor_sin[g]
            e_mach[g] = complex(e_re, e_im)
            v_re[n_bus + g] = e_re
            v_im[n_bus + g] = e_im
        # predictor: linearisation about the last solution plus the last step's
        # prediction error (the second-order remainder changes slowly)
        carry = k > 1 and not need_refresh and not event_now
        if k > 0 and not need_refresh:
            for g in range(n_mach):
                du[g] = x[g] - delta_prev[g]
            for d in range(n_dc):
                du[n_mach + d] = (p_dc_mw[d] - p_dc_prev_mw[d]) * inv_base
            for r in range(n_y):
                acc = 0.0
                for g in range(n_mach):
                    acc += dy_du[r, g] * du[g]
                for d in range(n_dc):
                    acc += dy_du[r, n_mach + dc_bus[d]] * du[n_mach + d]
                if carry:
                    acc += y_pred_err[r]
                y_step[r] = acc
            _rotate_all(bus_cos, bus_sin, y_step, 1.0, n_bus)
            for r in range(n_y):
                y[r] += y_step[r]
        for r in range(n_y):
            y_pred[r] = y[r]
        _bus_voltages(y, n_bus, bus_cos, bus_sin, v_re, v_im)
        if need_refresh:
            if not _refresh(y_red, y, e_mach, load_zip, pv_units, in_service, lin):
                out.status[si] = STATUS_NETWORK
                out.fail_time_s[si] = t
                break
            stats[ST_REFRESH] += 1.0
            need_refresh = False
            since_refresh = 0
        # Newton's method with the kept Jacobian inverse (refreshed once if max_iter
        # iterations do not converge). Written out here: as an inlined helper its many
        # array arguments cost reference-count updates at every step (callgrind).
        iterations = 0
        refreshed = False
        ok = True
        while True:
            err = network_mismatch_re(g_red, b_red, y, load_zip, p_gen, q_gen, pv_units,
                                      v_set, p_dc_bus, v_re, v_im, mismatch)
            if err < tol_pu:
                break
            if not math.isfinite(err):
                ok = False
                break
            if iterations >= max_iter:
                if refreshed:
                    ok = False
                    break
                if not _refresh(y_red, y, e_mach, load_zip, pv_units, in_service, lin):
                    ok = False
                    break
                stats[ST_REFRESH] += 1.0
                refreshed = True
                since_refresh = 0
                iterations = 0
            matvec(jac_inv, mismatch, y_step)
            step_max = 0.0
            for r in range(n_y):
                y[r] -= y_step[r]
                step_max = max(step_max, abs(y_step[r]))
            _rotate_all(bus_cos, bus_sin, y_step, -1.0, n_bus)
            _bus_voltages(y, n_bus, bus_cos, bus_sin, v_re, v_im)
            iterations += 1
            stats[ST_NEWTON] += 1.0
            if step_max < INCREMENT_FACTOR * tol_pu:
                # converged on the increment: with a Jacobian this close the residual
                # after the update is ~ (contraction < 1e-2) * increment < tol
                break
        if not ok:
            out.status[si] = STATUS_NETWORK
            out.fail_time_s[si] = t
            break
        stats[ST_MAXIT] = max(stats[ST_MAXIT], float(iterations))
        for r in range(n_y):
            y_pred_err[r] = y[r] - y_pred[r] + (y_pred_err[r] if carry else 0.0)
        since_refresh += 1
        if iterations > 3 or since_refresh >= settings.refresh_every:
            # re-synchronise the kept cos/sin exactly (bounds round-off drift)
            for i in range(n_bus):
                bus_cos[i] = math.cos(y[i])
                bus_sin[i] = math.sin(y[i])
            _bus_voltages(y, n_bus, bus_cos, bus_sin, v_re, v_im)
            if not _refresh(y_red, y, e_mach, load_zip, pv_units, in_service, lin):
                out.status[si] = STATUS_NETWORK
                out.fail_time_s[si] = t
                break
            stats[ST_REFRESH] += 1.0
            since_refresh = 0
        machine_power_re(g_red, b_red, v_re, v_im, in_service, n_bus, pe_step)
        for g in range(n_mach):
            delta_step[g] = x[g]
            delta_prev[g] = x[g]
        for d in range(n_dc):
            p_dc_step_mw[d] = p_dc_mw[d]
            p_dc_prev_mw[d] = p_dc_mw[d]
        for m in range(n_meter):
            theta_meter_step[m] = y[meter_bus_pos[m]]
        # ---- sample k: metrics (on the COI or one meter) and recording
        f_coi = f0_hz * (1.0 + _coi_dev_pu(x, n_mach, in_service, inertia_weight))
        if settings.metrics_meter >= 0:
            f_metric = f0_hz * (1.0 + _meter_dev_pu(x, meter_off + 2 * settings.metrics_meter,
                                                    tw_s, f0_hz))
        else:
            f_metric = f_coi
        grid_metrics_update(grid_acc, 0, k, t, f_metric, f0_hz, settings.rocof_lag, h)
        for d in range(n_dc):
            dc_metrics_update(dc_acc, d * D_SIZE, t, h, dc_out, d * N_OUT, dc_params_flat,
                              d * N_PARAMS, 1, 0)
        if settings.record and k % settings.record_every == 0:
            r = k // settings.record_every
            if r < n_rec:
                out.frequency_hz[si, r, 0] = f_coi
                for m in range(n_meter):
                    out.frequency_hz[si, r, 1 + m] = f0_hz * (
                        1.0 + _meter_dev_pu(x, meter_off + 2 * m, tw_s, f0_hz))
                    out.voltage_pu[si, r, m] = y[n_bus + meter_bus_pos[m]]
                if settings.record_machines:
                    for g in range(n_mach):
                        out.machines_mw[si, r, g] = pe_step[g] * network.base_mva
                        if in_service[g] > 0:
                            pm = _governor(gov_kind[g], gov_par, gov_recip, g, x, dx_gov_unused,
                                           gov_off + g * N_GOV_STATES, x[n_mach + g], pm0[g])
                            out.machines_mw[si, r, n_mach + g] = ((pm - pm_step[g])
                                                                  * machines.mbase[g]
                                                                  * network.base_mva)
                        else:
                            out.machines_mw[si, r, n_mach + g] = 0.0
                if settings.record_datacenters:
                    for d in range(n_dc):
                        for j in range(N_OUT):
                            out.datacenter[si, r, d, j] = dc_out[d * N_OUT + j]
        if k == n_steps:
            break
        # ---- one step on the network linearised about the step start: classical RK4, or
        # the implicit trapezoidal rule (as ANDES) by fixed-point iteration
        for j in range(n_active):
            x_stage[j] = x[j]
            dx_sum[j] = 0.0
        stage = 0
        while True:
            # data centers (written out here, not a helper: measured faster to compile and
            # bit-identical to the earlier kernel)
            for d in range(n_dc):
                df_dc_hz[0] = _dc_signal_hz(x_stage, d, dc_meter, n_mach, meter_off,
                                            in_service, inertia_weight, tw_s, f0_hz)
                if meas_on:
                    df_dc_hz[0] = meas_value(meas_state, d, dc_params_flat,
                                             d * N_PARAMS + P_MEAS0, 1, 0, df_dc_hz[0])
                dc_eval(x_stage, dc_off + d * N_STATES, dc_params_flat, d * N_PARAMS, df_dc_hz,
                        0, df_held_hz, d, dx_stage, dc_out_stage, d * N_OUT, 1)
                p_dc_stage_mw[d] = scale_to_connected(
                    dc_out_stage, d * N_OUT, 1, 0, row_connected_fraction(
                        dc_trip, d, stage_time_s(t, h, stage, settings.method == METHOD_RK4), t))
            # inputs of the linearised network at this stage: u - u_step
            for g in range(n_mach):
                du[g] = x_stage[g] - delta_step[g]
            for d in range(n_dc):
                du[n_mach + d] = (p_dc_stage_mw[d] - p_dc_step_mw[d]) * inv_base
            _stage_derivatives(x_stage, dx_stage, du, n_mach, n_dc, gov_off, meter_off,
                               in_service, pe_step, dpe_du, dy_du, dc_bus, gov_kind, gov_par,
                               gov_recip, pm0, pm_step, damping, inv_2h, inv_mbase, omega0,
                               meter_bus_pos, theta_meter_step, theta0_meter, inv_tf, inv_tw)
            if settings.method == METHOD_RK4:
                weight = 1.0 if (stage == 0 or stage == 3) else 2.0
                c_next = 0.5 * h if stage < 2 else h
                for j in range(n_active):
                    dx_sum[j] += weight * dx_stage[j]
                    x_stage[j] = x[j] + c_next * dx_stage[j]
                stage += 1
                if stage == 4:
                    for j in range(n_active):
                        x[j] += h / 6.0 * dx_sum[j]
                    break
            else:
                if stage == 0:
                    for j in range(n_active):
                        dx_sum[j] = dx_stage[j]
                        x_stage[j] = x[j] + h * dx_stage[j]
                else:
                    change = 0.0
                    for j in range(n_active):
                        x_new = x[j] + 0.5 * h * (dx_sum[j] + dx_stage[j])
                        change = max(change, abs(x_new - x_stage[j]) / (1.0 + abs(x_new)))
                        x_stage[j] = x_new
                    if change < TRAPEZOID_TOL or stage >= NETWORK_TRAPEZOID_MAX_STAGES:
                        for j in range(n_active):
                            x[j] = x_stage[j]
                        break
                stage += 1
        # ---- limits; tiny values flushed (decaying filter states otherwise become subnormal
        # numbers, which slow the floating-point unit down by two orders of magnitude);
        # written out here: as an inlined helper its array arguments cost reference-count
        # updates at every step (callgrind)
        for g in range(n_mach):
            _clamp_governor(gov_kind[g], gov_par, g, x, gov_off + g * N_GOV_STATES)
        for d in range(n_dc):
            dc_clamp(x, dc_off + d * N_STATES, dc_params_flat, d * N_PARAMS, 1)
        bad = False
        for j in range(n_active):
            if abs(x[j]) < 1e-150:
                x[j] = 0.0
            if not math.isfinite(x[j]):
                bad = True
        for g in range(n_mach):
            if in_service[g] > 0 and abs(x[n_mach + g]) > MAX_DEVIATION_PU:
                bad = True
        if bad:
            out.status[si] = STATUS_DIVERGED
            out.fail_time_s[si] = t + h
            break

    write_scenario_metrics(grid_acc, dc_acc.reshape((n_dc_max, D_SIZE)), n_dc, dc_params, h,
                           out.status[si] == STATUS_OK, si, out.metrics_grid, out.metrics_dc)
    keep_alive(owners)
