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

Layout: :func:`simulate_network_batch` is a small ``prange`` over scenarios calling the
serial :func:`_simulate_one` (one compiled body; parfors over the whole body compile slowly).
Event metrics (:mod:`dcffr.kernels.metrics`) are streamed on the COI or one meter.

Machines (ANDES GENCLS/GENBase form, machine base)::

    d(delta)/dt = 2 pi f0 (omega - 1)
    2H d(omega)/dt = P_m - P_e - D (omega - 1)     (power, not torque, as ANDES' tm/te with Flux0)

State of one scenario (``omega`` stored as ``dw = omega - 1``)::

    [delta (nm), dw (nm), governor (nm x 6), meter (n_mon x 2), data center (nd x N_STATES)]
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from .common import (FASTMATH, GOV_IEEEG1, GOV_TGOV1, IG_K, IG_KN, IG_PMAX, IG_PMIN, IG_T1,
                     IG_T2, IG_T3, IG_T4, IG_UC, IG_UO, MAX_DEVIATION_PU,
                     METHOD_RK4, STATUS_DIVERGED, STATUS_NETWORK, STATUS_OK,
                     TG_DT, TG_R, TG_T1, TG_T2, TG_T3, TG_VMAX, TG_VMIN)
from .datacenter import (N_OUT, N_PARAMS, N_STATES, O_P_DC, P_DELAY_STEPS, P_P0, dc_clamp,
                         dc_eval, dc_initial_state, measured_hz)
from .metrics import (D_SIZE, G_HEADER, dc_metrics_init, dc_metrics_update, grid_metrics_init,
                      grid_metrics_update, write_scenario_metrics)

# event kinds
EV_MACHINE_TRIP, EV_STATIC_TRIP, EV_LOAD_STEP, EV_MECH_STEP, EV_LINE_TRIP = 1, 2, 3, 4, 5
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


class EventArrays(NamedTuple):
    """Events of each scenario, sorted by step (rows past ``count`` are unused)."""

    step: np.ndarray        #: (n_scen, n_ev_max) int, step at whose start the event acts
    kind: np.ndarray        #: (n_scen, n_ev_max) int, EV_* kind
    target: np.ndarray      #: (n_scen, n_ev_max) int, machine, or retained-bus position
    value: np.ndarray       #: (n_scen, n_ev_max) size [pu]: load step (system base),
    #: mechanical step (machine base), static unit's P (system base)
    value2: np.ndarray      #: (n_scen, n_ev_max) static unit's Q [pu system base]
    topology: np.ndarray    #: (n_scen, n_ev_max) int, network topology after a trip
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
def _voltages(y, nn, v):
    for i in range(nn):
        v[i] = y[nn + i] * complex(math.cos(y[i]), math.sin(y[i]))


@njit(cache=True, error_model='numpy', fastmath=FASTMATH)
def network_mismatch(Y, y, e, zip_, pgen, qgen, pv, vset, pdc, v, cur, f):
    """Mismatch ``f`` (2 nn) at ``y``; also fills bus voltages ``v`` and injections ``cur``.

    Returns max |f|.
    """
    nn = pv.shape[0]
    nm = e.shape[0]
    _voltages(y, nn, v)
    err = 0.0
    for i in range(nn):
        acc = 0j
        for j in range(nn):
            acc += Y[i, j] * v[j]
        for g in range(nm):
            acc += Y[i, nn + g] * e[g]
        cur[i] = acc
        s = v[i] * acc.conjugate()
        vm = y[nn + i]
        pl = zip_[i, 0] + zip_[i, 1] * vm + zip_[i, 2] * vm * vm
        fp = s.real - (pgen[i] - pl - pdc[i])
        if pv[i] > 0:
            fq = vm - vset[i]
        else:
            ql = zip_[i, 3] + zip_[i, 4] * vm + zip_[i, 5] * vm * vm
            fq = s.imag - (qgen[i] - ql)
        f[i] = fp
        f[nn + i] = fq
        err = max(err, abs(fp), abs(fq))
    return err


@njit(cache=True, error_model='numpy')
def _rotate(c, s, d):
    """(cos, sin) of (a + d) from (cos a, sin a): a Taylor rotation for |d| < 0.02 rad (exact
    to round-off, no transcendental call), else the library functions.

    Not inlined on purpose: inlined into the fastmath body of :func:`_simulate_one`, LLVM
    if-converts the branch and calls cos/sin at every rotation (measured with callgrind)."""
    if abs(d) < 0.02:
        d2 = d * d
        cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 * (1.0 / 720.0)))
        sd = d * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 * (1.0 / 5040.0))))
    else:
        cd = math.cos(d)
        sd = math.sin(d)
    return c * cd - s * sd, s * cd + c * sd


@njit(cache=True, error_model='numpy', inline='always')
def _rotate_all(c, s, d, sign, n):
    """``(c[i], s[i])`` rotated by ``sign * d[i]`` for ``i < n``, as :func:`_rotate`.

    When every angle is small (the normal case) one branch-free Taylor loop does all of them
    (it vectorises and calls no library function); a loop calling :func:`_rotate` per
    element gets if-converted by LLVM into cos/sin calls for every element."""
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
def _bus_voltages(y, nn, bc, bs, vr, vi):
    """Rectangular bus voltages from |V| = y[nn:] and the kept (cos, sin) of the angles."""
    for i in range(nn):
        vr[i] = y[nn + i] * bc[i]
        vi[i] = y[nn + i] * bs[i]


@njit(cache=True, error_model='numpy', fastmath=FASTMATH)
def network_mismatch_re(G, B, y, zip_, pgen, qgen, pv, vset, pdc, vr, vi, f):
    """:func:`network_mismatch` in real arithmetic (the hot path; vectorises).

    ``vr, vi`` (nn + nm): node voltages (buses, then the machine EMFs) consistent with ``y``,
    set by the caller. ``G, B``: real and imaginary parts of ``Y``.
    """
    nn = pv.shape[0]
    nk = vr.shape[0]
    err = 0.0
    for i in range(nn):
        ir = 0.0
        ii = 0.0
        for j in range(nk):
            g = G[i, j]
            b = B[i, j]
            ir += g * vr[j] - b * vi[j]
            ii += g * vi[j] + b * vr[j]
        p = vr[i] * ir + vi[i] * ii
        q = vi[i] * ir - vr[i] * ii
        vm = y[nn + i]
        pl = zip_[i, 0] + zip_[i, 1] * vm + zip_[i, 2] * vm * vm
        fp = p - (pgen[i] - pl - pdc[i])
        if pv[i] > 0:
            fq = vm - vset[i]
        else:
            ql = zip_[i, 3] + zip_[i, 4] * vm + zip_[i, 5] * vm * vm
            fq = q - (qgen[i] - ql)
        f[i] = fp
        f[nn + i] = fq
        err = max(err, abs(fp), abs(fq))
    return err


@njit(cache=True, error_model='numpy', fastmath=FASTMATH)
def machine_power_re(G, B, vr, vi, alive, nn, pe):
    """Air-gap power of each machine [pu system base], real arithmetic."""
    nk = vr.shape[0]
    nm = alive.shape[0]
    for g in range(nm):
        if alive[g] == 0:
            pe[g] = 0.0
            continue
        r = nn + g
        ir = 0.0
        ii = 0.0
        for j in range(nk):
            ir += G[r, j] * vr[j] - B[r, j] * vi[j]
            ii += G[r, j] * vi[j] + B[r, j] * vr[j]
        pe[g] = vr[r] * ir + vi[r] * ii


@njit(cache=True, error_model='numpy')
def network_jacobian(Y, y, e, zip_, pv, v, cur, jac, fu):
    """Jacobian ``jac = dF/dy`` (2nn x 2nn) and ``fu = dF/d[delta, P_bus]`` (2nn x (nm+nn)).

    Needs ``v``, ``cur`` from :func:`network_mismatch` at the same ``y``.
    """
    nn = pv.shape[0]
    nm = e.shape[0]
    jac[:, :] = 0.0
    fu[:, :] = 0.0
    for i in range(nn):
        vi = v[i]
        vm_i = y[nn + i]
        si = vi * cur[i].conjugate()
        for k in range(nn):
            vk = v[k]
            if k == i:
                dsa = 1j * si - 1j * vm_i * vm_i * Y[i, i].conjugate()
                dsm = si / vm_i + vm_i * Y[i, i].conjugate()
            else:
                dsa = -1j * vi * (Y[i, k] * vk).conjugate()
                dsm = vi * (Y[i, k] * vk / y[nn + k]).conjugate()
            jac[i, k] = dsa.real
            jac[i, nn + k] = dsm.real
            if pv[i] == 0:
                jac[nn + i, k] = dsa.imag
                jac[nn + i, nn + k] = dsm.imag
        jac[i, nn + i] += zip_[i, 1] + 2.0 * zip_[i, 2] * vm_i
        if pv[i] > 0:
            jac[nn + i, nn + i] = 1.0
        else:
            jac[nn + i, nn + i] += zip_[i, 4] + 2.0 * zip_[i, 5] * vm_i
        for g in range(nm):
            dsd = -1j * vi * (Y[i, nn + g] * e[g]).conjugate()
            fu[i, g] = dsd.real
            if pv[i] == 0:
                fu[nn + i, g] = dsd.imag
        fu[i, nm + i] = 1.0     # dF_P,i / dP_draw,i  (extra load at bus i, pu)


@njit(cache=True, error_model='numpy')
def machine_power_partials(Y, v, y, e, alive, pey, ped):
    """dPe/dy (nm x 2nn) and explicit dPe/ddelta (nm x nm)."""
    nn = v.shape[0]
    nm = e.shape[0]
    pey[:, :] = 0.0
    ped[:, :] = 0.0
    for g in range(nm):
        if alive[g] == 0:
            continue
        eg = e[g]
        acc = 0j
        for j in range(nn):
            acc += Y[nn + g, j] * v[j]
            pey[g, j] = (eg * (Y[nn + g, j] * 1j * v[j]).conjugate()).real
            pey[g, nn + j] = (eg * (Y[nn + g, j] * v[j] / y[nn + j]).conjugate()).real
        for h in range(nm):
            acc += Y[nn + g, nn + h] * e[h]
            ped[g, h] = (eg * (Y[nn + g, nn + h] * 1j * e[h]).conjugate()).real
        ped[g, g] += (1j * eg * acc.conjugate()).real


@njit(cache=True, error_model='numpy')
def refresh_linearisation(Y, y, e, zip_, pv, alive, v, cur, jac, piv, jinv, fu, pey, ped,
                          sens, kpe, ucols):
    """Factor the Jacobian at ``y`` (fills ``v``, ``cur`` there) and fill columns ``ucols``
    of ``sens = dy/du`` and ``kpe = dPe/du`` for
    ``u = [delta (nm), P_draw at each retained bus (nn)]``.

    Returns False if the Jacobian is singular.
    """
    nn = pv.shape[0]
    nm = e.shape[0]
    nx = 2 * nn
    _voltages(y, nn, v)
    for i in range(nn):
        acc = 0j
        for j in range(nn):
            acc += Y[i, j] * v[j]
        for g in range(nm):
            acc += Y[i, nn + g] * e[g]
        cur[i] = acc
    network_jacobian(Y, y, e, zip_, pv, v, cur, jac, fu)
    if not lu_factor(jac, piv):
        return False
    lu_inverse(jac, piv, jinv)
    for ci in range(ucols.shape[0]):
        c = ucols[ci]
        for r in range(nx):
            acc = 0.0
            for q in range(nx):
                acc -= jinv[r, q] * fu[q, c]
            sens[r, c] = acc
    machine_power_partials(Y, v, y, e, alive, pey, ped)
    for g in range(nm):
        for ci in range(ucols.shape[0]):
            c = ucols[ci]
            acc = ped[g, c] if c < nm else 0.0
            for r in range(nx):
                acc += pey[g, r] * sens[r, c]
            kpe[g, c] = acc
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
def _governor_recip(gov_kind, gp):
    """Reciprocals and ratios of the governor time constants, once per run, so that the
    derivatives in the hot loop multiply instead of divide (``(nm, N_GR)``)."""
    nm = gov_kind.shape[0]
    gr = np.zeros((nm, N_GR))
    for g in range(nm):
        if gov_kind[g] == GOV_TGOV1:
            gr[g, GR_INV_R] = 1.0 / gp[g, TG_R]
            if gp[g, TG_T1] > 0.0:
                gr[g, GR_INV_T1] = 1.0 / gp[g, TG_T1]
            gr[g, GR_INV_T3] = 1.0 / gp[g, TG_T3]
            gr[g, GR_T2_T3] = gp[g, TG_T2] / gp[g, TG_T3]
        elif gov_kind[g] == GOV_IEEEG1:
            if gp[g, IG_T1] > 0.0:
                gr[g, GR_INV_IT1] = 1.0 / gp[g, IG_T1]
                gr[g, GR_IT2_IT1] = gp[g, IG_T2] / gp[g, IG_T1]
            gr[g, GR_INV_IT3] = 1.0 / gp[g, IG_T3]
            for s in range(4):
                t = gp[g, IG_T4 + s]
                if t > 0.0:
                    gr[g, GR_INV_T4 + s] = 1.0 / t
                gr[g, GR_KSUM + s] = gp[g, IG_KN + 2 * s] + gp[g, IG_KN + 2 * s + 1]
    return gr


@njit(cache=True, error_model='numpy', inline='always')
def _governor(kind, gp, gr, g, x, dx, o, dw, pm0):
    """Mechanical power [pu machine base] of machine ``g``; governor states at ``x[o:o+6]``,
    derivatives written to the used slots of ``dx[o:o+6]`` (the caller keeps the unused
    slots at 0). ``gp`` is the (nm, 24) parameter array, ``gr`` its
    :func:`_governor_recip`."""
    if kind == GOV_TGOV1:
        pd = pm0 - dw * gr[g, GR_INV_R]
        if gp[g, TG_T1] > 0.0:
            x1 = x[o]
            d1 = (pd - x1) * gr[g, GR_INV_T1]
            if (x1 >= gp[g, TG_VMAX] and d1 > 0.0) or (x1 <= gp[g, TG_VMIN] and d1 < 0.0):
                d1 = 0.0
            dx[o] = d1
        else:
            x1 = min(max(pd, gp[g, TG_VMIN]), gp[g, TG_VMAX])
        x2 = x[o + 1]
        dx[o + 1] = (x1 - x2) * gr[g, GR_INV_T3]
        return gr[g, GR_T2_T3] * (x1 - x2) + x2 - gp[g, TG_DT] * dw
    if kind == GOV_IEEEG1:
        wd = -dw
        if gp[g, IG_T1] > 0.0:
            xl = x[o]
            dx[o] = (wd - xl) * gr[g, GR_INV_IT1]
            ll = gp[g, IG_K] * (gr[g, GR_IT2_IT1] * (wd - xl) + xl)
        else:
            ll = gp[g, IG_K] * wd
        pv_ = x[o + 1]
        vs = (ll + pm0 - pv_) * gr[g, GR_INV_IT3]
        vs = min(max(vs, gp[g, IG_UC]), gp[g, IG_UO])
        if (pv_ >= gp[g, IG_PMAX] and vs > 0.0) or (pv_ <= gp[g, IG_PMIN] and vs < 0.0):
            vs = 0.0
        dx[o + 1] = vs
        u = pv_
        out = 0.0
        for s in range(4):
            if gp[g, IG_T4 + s] > 0.0:
                ys = x[o + 2 + s]
                dx[o + 2 + s] = (u - ys) * gr[g, GR_INV_T4 + s]
            else:
                ys = u
            out += gr[g, GR_KSUM + s] * ys
            u = ys
        return out
    return pm0


@njit(cache=True, error_model='numpy', inline='always')
def _clamp_governor(kind, gp, g, x, o):
    if kind == GOV_TGOV1 and gp[g, TG_T1] > 0.0:
        x[o] = min(max(x[o], gp[g, TG_VMIN]), gp[g, TG_VMAX])
    elif kind == GOV_IEEEG1:
        x[o + 1] = min(max(x[o + 1], gp[g, IG_PMIN]), gp[g, IG_PMAX])


@njit(cache=True, error_model='numpy', inline='always')
def _meter_dev_pu(x, o, tw, f0):
    """BusFreq output at state offset ``o``: deviation [pu] = (x_L - x_W) / (Tw 2 pi f0)."""
    return (x[o] - x[o + 1]) / (tw * 2.0 * math.pi * f0)


@njit(cache=True, error_model='numpy', inline='always')
def _coi_dev_pu(x, nm, alive, hsn):
    """Centre-of-inertia speed deviation [pu], weights H*S of the machines in service."""
    hs = 0.0
    acc = 0.0
    for g in range(nm):
        if alive[g] > 0:
            hs += hsn[g]
            acc += hsn[g] * x[nm + g]
    return acc / hs if hs > 0.0 else 0.0


@njit(cache=True, error_model='numpy', inline='always')
def _dc_signal_hz(x, d, dc_mon, nm, om, alive, hsn, tw, f0):
    """Frequency deviation seen by data center ``d`` [Hz]: its meter, or the COI if -1."""
    m = dc_mon[d]
    if m >= 0:
        return _meter_dev_pu(x, om + 2 * m, tw, f0) * f0
    return _coi_dev_pu(x, nm, alive, hsn) * f0


# ---------------------------------------------------------------------------------------
# batch driver
# ---------------------------------------------------------------------------------------

@njit(cache=True, error_model='numpy', fastmath=FASTMATH)
def _simulate_one(si, network, machines, meters, datacenters, events, settings, out):
    """One scenario of :func:`simulate_network_batch` (serial; compiled once)."""
    Ycfg, Gcfg, Bcfg = network.y_cfg, network.g_cfg, network.b_cfg
    y0, zip0, pgen0, qgen0 = network.y0, network.load_zip, network.p_gen, network.q_gen
    pv0, vset, v0, load_model = network.pv_units, network.v_set, network.v0, network.load_model
    base_mva, f0 = network.base_mva, network.f0_hz
    emf, delta0, h_mach, sn_pu = machines.emf, machines.delta0, machines.inertia_h_s, machines.mbase
    damp, pm0, gov_kind, gov_par = machines.damping, machines.pm0, machines.gov_kind, machines.gov_par
    mon_pos, tf, tw = meters.bus_pos, meters.tf_s, meters.tw_s
    dcp, dc_bus, dc_mon, n_dc = (datacenters.params, datacenters.bus_pos, datacenters.meter,
                                 datacenters.count)
    ev_step, ev_kind, ev_target, ev_value = events.step, events.kind, events.target, events.value
    ev_value2, ev_cfg, n_ev, t_event = events.value2, events.topology, events.count, events.first_s
    step_s, n_steps, method = settings.step_s, settings.n_steps, settings.method
    tol, max_iter, refresh_every = settings.tol_pu, settings.max_iter, settings.refresh_every
    record, record_every = settings.record, settings.record_every
    record_machines, record_dc = settings.record_machines, settings.record_datacenters
    metrics_mon, rocof_lag = settings.metrics_meter, settings.rocof_lag
    rec_f, rec_m, rec_dc = out.frequency_hz, out.machines_mw, out.datacenter
    metrics_grid, metrics_dc = out.metrics_grid, out.metrics_dc
    status, fail_time, stats = out.status, out.fail_time_s, out.solver_stats
    nn = pv0.shape[0]
    nm = emf.shape[0]
    n_mon = mon_pos.shape[0]
    nd_max = dcp.shape[1]
    nx = 2 * nn
    nu = nm + nn
    n_states = 2 * nm + nm * N_GOV_STATES + 2 * n_mon + nd_max * N_STATES
    n_rec = rec_f.shape[1]
    nd = n_dc[si]
    # ---- per-scenario work arrays
    x = np.zeros(n_states)
    xs = np.zeros(n_states)
    k1 = np.zeros(n_states)
    k2 = np.zeros(n_states)
    kc = np.zeros(n_states)
    ksum = np.zeros(n_states)
    wn = 2.0 * math.pi * f0
    zip_ = zip0[si].copy()
    pgen = pgen0.copy()
    qgen = qgen0.copy()
    pv = pv0.copy()
    alive = np.ones(nm, dtype=np.int64)
    pm_step = np.zeros(nm)
    y = y0.copy()
    v = np.zeros(nn, dtype=np.complex128)
    cur = np.zeros(nn, dtype=np.complex128)
    e = np.zeros(nm, dtype=np.complex128)
    # node voltages and the real/imaginary reduced matrices with the node index padded with
    # zeros to a multiple of 16: the vectorised row loops of the mismatch and the machine
    # powers then have no scalar remainder (31 nodes left 7 scalar iterations per row)
    nk = nn + nm
    nkp = (nk + 15) // 16 * 16
    vr = np.zeros(nkp)
    vi = np.zeros(nkp)
    n_cfg = Gcfg.shape[0]
    Gp = np.zeros((n_cfg, nk, nkp))
    Bp = np.zeros((n_cfg, nk, nkp))
    for c in range(n_cfg):
        for i in range(nk):
            for j in range(nk):
                Gp[c, i, j] = Gcfg[c, i, j]
                Bp[c, i, j] = Bcfg[c, i, j]
    bc = np.zeros(nn)          # cos / sin of the bus angles, kept by small rotations
    bs = np.zeros(nn)
    mc = np.zeros(nm)          # cos / sin of the rotor angles
    ms = np.zeros(nm)
    d_trig = np.zeros(nm)      # rotor angles at which mc, ms are valid
    f = np.zeros(nx)
    jac = np.zeros((nx, nx))
    piv = np.zeros(nx, dtype=np.int64)
    jinv = np.zeros((nx, nx))
    fu = np.zeros((nx, nu))
    pey = np.zeros((nm, nx))
    ped = np.zeros((nm, nm))
    sens = np.zeros((nx, nu))
    kpe = np.zeros((nm, nu))
    col = np.zeros(nx)
    pdc_bus = np.zeros(nn)
    pe_n = np.zeros(nm)
    delta_n = np.zeros(nm)
    delta_prev = delta0.copy()
    pdc = np.zeros(nd_max)
    pdc_s = np.zeros(nd_max)
    pdc_n = np.zeros(nd_max)
    pdc_prev = np.zeros(nd_max)
    th_n = np.zeros(n_mon)
    theta0_mon = np.zeros(n_mon)
    dc_out = np.zeros(nd_max * N_OUT)      # data-center layout of kernels.datacenter, one lane
    dc_tmp = np.zeros(nd_max * N_OUT)
    held = np.zeros(nd_max)
    df_dc = np.zeros(1)
    max_delay = 0
    for d in range(nd):
        max_delay = max(max_delay, int(dcp[si, d, P_DELAY_STEPS]))
    ring = np.zeros((nd_max, max_delay + 1))
    hsn = np.zeros(nm)
    for g in range(nm):
        hsn[g] = h_mach[si, g] * sn_pu[g]
    h_i = h_mach[si]
    # reciprocals, once per run: the hot loop multiplies instead of dividing
    gr = _governor_recip(gov_kind, gov_par)
    inv_2h = np.zeros(nm)
    inv_sn = np.zeros(nm)
    for g in range(nm):
        inv_2h[g] = 1.0 / (2.0 * h_i[g])
        inv_sn[g] = 1.0 / sn_pu[g]
    inv_base = 1.0 / base_mva
    inv_tf = 1.0 / tf
    inv_tw = 1.0 / tw
    dcp_i = dcp[si]
    dcp_f = dcp_i.reshape(-1)
    dcb = dc_bus[si]
    dcm = dc_mon[si]
    ucols = np.zeros(nm + nd, dtype=np.int64)
    for g in range(nm):
        ucols[g] = g
    for d in range(nd):
        ucols[nm + d] = nm + dcb[d]
    y_err = np.zeros(nx)
    y_pred = np.zeros(nx)
    du = np.zeros(nm + nd_max)   # change of the linearisation inputs [delta, P_dc (pu)]
    # ---- initial state
    og = 2 * nm
    om = og + nm * N_GOV_STATES
    od = om + 2 * n_mon
    for g in range(nm):
        x[g] = delta0[g]
        x[nm + g] = 0.0
        sg = og + g * N_GOV_STATES
        if gov_kind[g] == GOV_TGOV1:
            x[sg] = pm0[g]
            x[sg + 1] = pm0[g]
        elif gov_kind[g] == GOV_IEEEG1:
            x[sg] = 0.0
            for j in range(1, N_GOV_STATES):
                x[sg + j] = pm0[g]
    for m in range(n_mon):
        theta0_mon[m] = y0[mon_pos[m]]
    for d in range(nd):
        dc_initial_state(x, od + d * N_STATES, dcp_f, d * N_PARAMS, 1, 0)
    for i in range(nn):
        bc[i] = math.cos(y[i])
        bs[i] = math.sin(y[i])
    for g in range(nm):
        mc[g] = math.cos(x[g])
        ms[g] = math.sin(x[g])
        d_trig[g] = x[g]
    gm = np.zeros(G_HEADER + rocof_lag)
    dm = np.zeros(nd_max * D_SIZE)
    grid_metrics_init(gm, 0, t_event[si])
    for d in range(nd):
        dc_metrics_init(dm, d * D_SIZE, t_event[si])
    cfg = 0
    need_refresh = True
    since_refresh = 0
    status[si] = STATUS_OK
    fail_time[si] = np.nan
    stats[si, 0] = 0.0
    stats[si, 1] = 0.0
    stats[si, 2] = 0.0
    h = step_s
    evp = 0
    Y = Ycfg[0]        # views of the current topology's matrices, re-taken at events only
    Gm = Gp[0]
    Bm = Bp[0]
    for k in range(n_steps + 1):
        t = k * h
        # ---- events due at this step
        event_now = False
        while evp < n_ev[si] and ev_step[si, evp] <= k:
            event_now = True
            kind = ev_kind[si, evp]
            tg = ev_target[si, evp]
            val = ev_value[si, evp]
            if kind == EV_MACHINE_TRIP:
                alive[tg] = 0
                cfg = ev_cfg[si, evp]
                need_refresh = True
            elif kind == EV_LINE_TRIP:
                cfg = ev_cfg[si, evp]
                need_refresh = True
            elif kind == EV_STATIC_TRIP:
                pgen[tg] -= val
                qgen[tg] -= ev_value2[si, evp]
                if pv[tg] > 0:
                    pv[tg] -= 1
                need_refresh = True
            elif kind == EV_LOAD_STEP:
                if load_model == LM_POWER:
                    zip_[tg, 0] += val
                elif load_model == LM_CURRENT:
                    zip_[tg, 1] += val / v0[tg]
                else:
                    zip_[tg, 2] += val / (v0[tg] * v0[tg])
                if load_model != LM_POWER:
                    need_refresh = True
            elif kind == EV_MECH_STEP:
                pm_step[tg] += val
            evp += 1
        if event_now:
            Y = Ycfg[cfg]
            Gm = Gp[cfg]
            Bm = Bp[cfg]
        # ---- delayed data-center inputs, held over the step
        for d in range(nd):
            dd = int(dcp_i[d, P_DELAY_STEPS])
            if dd > 0:
                s0 = od + d * N_STATES
                raw = _dc_signal_hz(x, d, dcm, nm, om, alive, hsn, tw, f0)
                ring[d, k % (dd + 1)] = measured_hz(x, s0, dcp_f, d * N_PARAMS, raw, 1, 0)
                held[d] = ring[d, (k + 1) % (dd + 1)] if k >= dd else 0.0
        # ---- the network at x_k needs P_dc(x_k): evaluate the data centers first
        for d in range(nd):
            s0 = od + d * N_STATES
            df_dc[0] = _dc_signal_hz(x, d, dcm, nm, om, alive, hsn, tw, f0)
            dc_eval(x, s0, dcp_f, d * N_PARAMS, df_dc, 0, held, d, k1, dc_out, d * N_OUT, 1)
            pdc[d] = dc_out[d * N_OUT + O_P_DC]
        for i in range(nn):
            pdc_bus[i] = 0.0
        for d in range(nd):
            pdc_bus[dcb[d]] += (pdc[d] - dcp_i[d, P_P0]) * inv_base
        # ---- network solve at the step start (predictor from the linearisation)
        for g in range(nm):
            du[g] = x[g] - d_trig[g]
            d_trig[g] = x[g]
        _rotate_all(mc, ms, du, 1.0, nm)
        for g in range(nm):
            cg = emf[g] * mc[g]
            sg_ = emf[g] * ms[g]
            e[g] = complex(cg, sg_)
            vr[nn + g] = cg
            vi[nn + g] = sg_
        # predictor: linearisation about the last solution plus the last step's
        # prediction error (the second-order remainder changes slowly)
        carry = k > 1 and not need_refresh and not event_now
        if k > 0 and not need_refresh:
            for g in range(nm):
                du[g] = x[g] - delta_prev[g]
            for d in range(nd):
                du[nm + d] = (pdc[d] - pdc_prev[d]) * inv_base
            for r in range(nx):
                acc = 0.0
                for g in range(nm):
                    acc += sens[r, g] * du[g]
                for d in range(nd):
                    acc += sens[r, nm + dcb[d]] * du[nm + d]
                if carry:
                    acc += y_err[r]
                col[r] = acc
            _rotate_all(bc, bs, col, 1.0, nn)
            for r in range(nx):
                y[r] += col[r]
        for r in range(nx):
            y_pred[r] = y[r]
        _bus_voltages(y, nn, bc, bs, vr, vi)
        if need_refresh:
            if not refresh_linearisation(Y, y, e, zip_, pv, alive, v, cur, jac, piv, jinv, fu,
                                         pey, ped, sens, kpe, ucols):
                status[si] = STATUS_NETWORK
                fail_time[si] = t
                break
            stats[si, ST_REFRESH] += 1.0
            need_refresh = False
            since_refresh = 0
        it = 0
        refreshed = False
        ok = True
        while True:
            err = network_mismatch_re(Gm, Bm, y, zip_, pgen, qgen, pv, vset, pdc_bus, vr, vi, f)
            if err < tol:
                break
            if not math.isfinite(err):
                ok = False
                break
            if it >= max_iter:
                if refreshed:
                    ok = False
                    break
                if not refresh_linearisation(Y, y, e, zip_, pv, alive, v, cur, jac, piv, jinv,
                                             fu, pey, ped, sens, kpe, ucols):
                    ok = False
                    break
                stats[si, ST_REFRESH] += 1.0
                refreshed = True
                since_refresh = 0
                it = 0
            matvec(jinv, f, col)
            dmax = 0.0
            for r in range(nx):
                y[r] -= col[r]
                dmax = max(dmax, abs(col[r]))
            _rotate_all(bc, bs, col, -1.0, nn)
            _bus_voltages(y, nn, bc, bs, vr, vi)
            it += 1
            stats[si, ST_NEWTON] += 1.0
            if dmax < INCREMENT_FACTOR * tol:
                # converged on the increment: with a Jacobian this close the residual
                # after the update is ~ (contraction < 1e-2) * increment < tol
                break
        if not ok:
            status[si] = STATUS_NETWORK
            fail_time[si] = t
            break
        stats[si, ST_MAXIT] = max(stats[si, ST_MAXIT], float(it))
        for r in range(nx):
            y_err[r] = y[r] - y_pred[r] + (y_err[r] if carry else 0.0)
        since_refresh += 1
        if it > 3 or since_refresh >= refresh_every:
            # re-synchronise the kept cos/sin exactly (bounds round-off drift)
            for i in range(nn):
                bc[i] = math.cos(y[i])
                bs[i] = math.sin(y[i])
            _bus_voltages(y, nn, bc, bs, vr, vi)
            if not refresh_linearisation(Y, y, e, zip_, pv, alive, v, cur, jac, piv, jinv, fu,
                                         pey, ped, sens, kpe, ucols):
                status[si] = STATUS_NETWORK
                fail_time[si] = t
                break
            stats[si, ST_REFRESH] += 1.0
            since_refresh = 0
        machine_power_re(Gm, Bm, vr, vi, alive, nn, pe_n)
        for g in range(nm):
            delta_n[g] = x[g]
            delta_prev[g] = x[g]
        for d in range(nd):
            pdc_n[d] = pdc[d]
            pdc_prev[d] = pdc[d]
        for m in range(n_mon):
            th_n[m] = y[mon_pos[m]]
        # ---- sample k: metrics (on the COI or one meter) and recording
        f_coi = f0 * (1.0 + _coi_dev_pu(x, nm, alive, hsn))
        if metrics_mon >= 0:
            f_met = f0 * (1.0 + _meter_dev_pu(x, om + 2 * metrics_mon, tw, f0))
        else:
            f_met = f_coi
        grid_metrics_update(gm, 0, k, t, f_met, f0, rocof_lag, h)
        for d in range(nd):
            dc_metrics_update(dm, d * D_SIZE, t, h, dc_out, d * N_OUT, dcp_f, d * N_PARAMS, 1, 0)
        # ---- record sample k
        if record and k % record_every == 0:
            r = k // record_every
            if r < n_rec:
                rec_f[si, r, 0] = f_coi
                for m in range(n_mon):
                    rec_f[si, r, 1 + m] = f0 * (1.0 + _meter_dev_pu(x, om + 2 * m, tw, f0))
                if record_machines:
                    for g in range(nm):
                        sg = og + g * N_GOV_STATES
                        rec_m[si, r, g] = pe_n[g] * base_mva
                        if alive[g] > 0:
                            pmg = _governor(gov_kind[g], gov_par, gr, g, x, k2, sg, x[nm + g],
                                            pm0[g])
                            rec_m[si, r, nm + g] = (pmg - pm_step[g]) * sn_pu[g] * base_mva
                        else:
                            rec_m[si, r, nm + g] = 0.0
                if record_dc:
                    for d in range(nd):
                        for j in range(N_OUT):
                            rec_dc[si, r, d, j] = dc_out[d * N_OUT + j]
        if k == n_steps:
            break
        # ---- RK4 on the linearised network about the step start (stage code inline:
        # a call with this many array arguments costs more than the stage itself)
        for j in range(n_states):
            xs[j] = x[j]
            ksum[j] = 0.0
        stage = 0
        while True:
            # data centers
            for d in range(nd):
                s0 = od + d * N_STATES
                df_dc[0] = _dc_signal_hz(xs, d, dcm, nm, om, alive, hsn, tw, f0)
                dc_eval(xs, s0, dcp_f, d * N_PARAMS, df_dc, 0, held, d, kc, dc_tmp, d * N_OUT, 1)
                pdc_s[d] = dc_tmp[d * N_OUT + O_P_DC]
            # inputs of the linearised network at this stage: u - u_n
            for g in range(nm):
                du[g] = xs[g] - delta_n[g]
            for d in range(nd):
                du[nm + d] = (pdc_s[d] - pdc_n[d]) * inv_base
            for g in range(nm):
                sg = og + g * N_GOV_STATES
                if alive[g] == 0:
                    kc[g] = 0.0
                    kc[nm + g] = 0.0
                    for j in range(N_GOV_STATES):
                        kc[sg + j] = 0.0
                    continue
                # electrical power from u = [delta, P_draw at retained buses]
                pe_g = pe_n[g]
                for hh in range(nm):
                    pe_g += kpe[g, hh] * du[hh]
                for d in range(nd):
                    pe_g += kpe[g, nm + dcb[d]] * du[nm + d]
                dw = xs[nm + g]
                pm_g = (_governor(gov_kind[g], gov_par, gr, g, xs, kc, sg, dw, pm0[g])
                        - pm_step[g])
                kc[g] = wn * dw
                kc[nm + g] = (pm_g - pe_g * inv_sn[g] - damp[g] * dw) * inv_2h[g]
            # bus-frequency meters (ANDES BusFreq: lag Tf on the angle, washout Tw)
            for m in range(n_mon):
                rr = mon_pos[m]
                th = th_n[m]
                for hh in range(nm):
                    th += sens[rr, hh] * du[hh]
                for d in range(nd):
                    th += sens[rr, nm + dcb[d]] * du[nm + d]
                o = om + 2 * m
                kc[o] = ((th - theta0_mon[m]) - xs[o]) * inv_tf
                kc[o + 1] = (xs[o] - xs[o + 1]) * inv_tw
            if method == METHOD_RK4:
                wgt = 1.0 if (stage == 0 or stage == 3) else 2.0
                cnext = 0.5 * h if stage < 2 else h
                for j in range(n_states):
                    ksum[j] += wgt * kc[j]
                    xs[j] = x[j] + cnext * kc[j]
                stage += 1
                if stage == 4:
                    for j in range(n_states):
                        x[j] += h / 6.0 * ksum[j]
                    break
            else:
                # implicit trapezoidal rule (as ANDES), fixed-point iteration
                if stage == 0:
                    for j in range(n_states):
                        ksum[j] = kc[j]
                        xs[j] = x[j] + h * kc[j]
                else:
                    change = 0.0
                    for j in range(n_states):
                        vj = x[j] + 0.5 * h * (ksum[j] + kc[j])
                        change = max(change, abs(vj - xs[j]) / (1.0 + abs(vj)))
                        xs[j] = vj
                    if change < 1e-13 or stage >= 60:
                        for j in range(n_states):
                            x[j] = xs[j]
                        break
                stage += 1
        # ---- limits
        for g in range(nm):
            sg = og + g * N_GOV_STATES
            _clamp_governor(gov_kind[g], gov_par, g, x, sg)
        for d in range(nd):
            dc_clamp(x, od + d * N_STATES, dcp_f, d * N_PARAMS, 1)
        # flush tiny values: decaying filter states otherwise become subnormal numbers,
        # which slow the floating-point unit down by two orders of magnitude
        bad = False
        for j in range(n_states):
            if abs(x[j]) < 1e-150:
                x[j] = 0.0
            if not math.isfinite(x[j]):
                bad = True
        for g in range(nm):
            if alive[g] > 0 and abs(x[nm + g]) > MAX_DEVIATION_PU:
                bad = True
        if bad:
            status[si] = STATUS_DIVERGED
            fail_time[si] = t + h
            break

    write_scenario_metrics(gm, dm.reshape((nd_max, D_SIZE)), nd, dcp_i, h,
                           status[si] == STATUS_OK, si, metrics_grid, metrics_dc)


@njit(parallel=True, cache=True, error_model='numpy')
def simulate_network_batch(network, machines, meters, datacenters, events, settings, out):
    """Simulate every scenario of a batch (``prange`` over scenarios) into ``out``.

    The arguments are the named groups above (:class:`NetworkArrays`, :class:`MachineArrays`,
    :class:`MeterArrays`, :class:`DataCenterArrays`, :class:`EventArrays`,
    :class:`RunSettings`, :class:`OutputArrays`); their docstrings give shapes and units.
    """
    for si in prange(network.load_zip.shape[0]):
        _simulate_one(si, network, machines, meters, datacenters, events, settings, out)
