"""Compiled batch kernel of the network with detailed machines (issue #15): GENROU round-rotor
machines (GENCLS allowed beside them), IEEEX1 / SEXS exciters, IEEEST stabilisers, TGOV1 /
IEEEG1 governors, bus faults. ``docs/machines.md`` has the equations and the conventions.

Kept apart from :mod:`dcffr.kernels.network` (the classical kernel) so that a case with only
classical machines never compiles this code and keeps its results bit for bit; the shared
pieces (dense LU, governors, meters, events, data centers) are imported from there.

Machines (ANDES GENROU with ``Flux0``, PSS/E GENROU, machine base)
    Every machine is a voltage source ``E'' = (psi''q + j psi''d) exp(j(delta - pi/2))``
    behind ``ra + j X''d`` (X''q = X''d), i.e. a Norton current injection at an internal node
    of the Kron-reduced network, as the classical E' behind ``ra + j X'd``. With
    ``I_dq = Id + j Iq = I exp(-j(delta - pi/2))``::

        psi''d = gd1 e'q + (1 - gd1) e''d            psi''q = gq1 e'd + (1 - gq1) e''q
        T'do  de'q/dt  = vf - XadIfd,   XadIfd = e'q + (Xd - X'd)(gd1 Id - gd2 e''d + gd2 e'q) + Se psi''d
        T'qo  de'd/dt  = -XaqI1q,       XaqI1q = e'd + (Xq - X'q)(gq2 e'd - gq2 e''q - gq1 Iq) + Se psi''q gqd
        T''do de''d/dt = -e''d + e'q - (X'd - Xl) Id
        T''qo de''q/dt = -e''q + e'd + (X'q - Xl) Iq
        2H dw/dt = P_m - (psi''d Iq + psi''q Id) - D w,   d delta/dt = 2 pi f0 w

    with ``gd1 = (X''d - Xl)/(X'd - Xl)``, ``gd2 = (X'd - X''d)/(X'd - Xl)^2`` (q likewise),
    ``gqd = (Xq - Xl)/(Xd - Xl)`` and ``Se = B (|psi''| - A)^2 / |psi''|`` (0 below A).
    A GENCLS machine in the same case keeps ``psi''d = |E'|``, ``psi''q = 0``.

Network and time stepping (as the classical kernel)
    At each step start the network is solved by Newton's method (constant-power loads, PV
    units, data centers), then linearised about that solution in the inputs
    ``u = [delta, psi''d, psi''q (each n_mach), P_dc at each retained bus]``: the stages of
    RK4 / the trapezoidal rule take the bus angles and the machine currents ``I_dq`` from that
    linearisation (exact for a uniform rotation of every angle, since ``I_dq`` is in the
    rotor's frame). Optional: constant-power loads become constant impedance outside
    ``[vmin, vmax]`` (``DetailedArrays.pq2z``).

State of one scenario::

    [delta (n_mach), dw (n_mach), governor (n_mach x 6), meter (n_meter x 2),
     data center (n_dc_max x N_STATES), machine detail (n_mach x N_DET)]
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from .common import (FASTMATH, GOV_IEEEG1, GOV_TGOV1, MAX_DEVIATION_PU, METHOD_RK4,
                     NETWORK_TRAPEZOID_MAX_STAGES, STATUS_DIVERGED, STATUS_NETWORK, STATUS_OK,
                     TRAPEZOID_TOL)
from .measurement import N_MEAS_STATES, meas_sample, meas_value, meas_width
from .datacenter import (N_OUT, N_PARAMS, N_STATES, P_DELAY_STEPS, P_MEAS0, P_P0, dc_clamp,
                         dc_eval, dc_initial_state, measured_hz)
from .metrics import (D_SIZE, G_HEADER, dc_metrics_init, dc_metrics_update, grid_metrics_init,
                      grid_metrics_update, write_scenario_metrics)
from .network import (EV_FAULT_OFF, EV_FAULT_ON, INCREMENT_FACTOR, N_GOV_STATES, ST_MAXIT, ST_NEWTON, ST_REFRESH,
                      _apply_event, _governor_limit, _rotate_all, _coi_dev_pu, _dc_signal_hz, _governor,
                      _governor_recip, _meter_dev_pu, lu_factor, lu_inverse, matvec)
from .trip import row_connected_fraction, scale_to_connected, stage_time_s

# machine kinds
MK_CLASSICAL, MK_GENROU = 0, 1
# exciter kinds
EXC_NONE, EXC_IEEEX1, EXC_SEXS = 0, 1, 2
# stabiliser kinds
PSS_NONE, PSS_IEEEST = 0, 1

# GENROU parameter slots (machine base; derived ratios included)
(GP_TD0P, GP_TD0PP, GP_TQ0P, GP_TQ0PP, GP_XD, GP_XQ, GP_XDP, GP_XQP, GP_XDPP, GP_XL, GP_SAT_A,
 GP_SAT_B, GP_RA, GP_GD1, GP_GQ1, GP_GD2, GP_GQ2, GP_GQD) = range(18)
N_GP = 18
# IEEEX1 parameter slots (PSS/E order without SWITCH, then the saturation A, B)
(XP_TR, XP_KA, XP_TA, XP_TB, XP_TC, XP_VRMAX, XP_VRMIN, XP_KE, XP_TE, XP_KF, XP_TF1,
 XP_SAT_A, XP_SAT_B) = range(13)
# SEXS parameter slots
SP_TA, SP_TB, SP_K, SP_TE, SP_EMIN, SP_EMAX = range(6)
N_XP = 16
# IEEEST parameter slots (the filter A1..A6 must be 0: checked in Python)
(PP_MODE, PP_T1, PP_T2, PP_T3, PP_T4, PP_T5, PP_T6, PP_KS, PP_LSMAX, PP_LSMIN, PP_VCU,
 PP_VCL) = range(12)
N_PP = 12
PSS_SPEED, PSS_POWER, PSS_VOLTAGE = 1, 3, 5     # supported IEEEST input codes
#: Jacobian refreshes one network solve may take (after max_iter iterations each) before the
#: step fails; a fault or its clearing moves the voltages far from the last linearisation
MAX_SOLVE_REFRESHES = 4

# detail states per machine (offsets inside the machine's block)
DS_E1Q, DS_E1D, DS_E2D, DS_E2Q = 0, 1, 2, 3
DS_TR, DS_LL, DS_VR, DS_EFD, DS_RATE = 4, 5, 6, 7, 8     # IEEEX1 (SEXS: DS_LL, DS_VR)
DS_LL1, DS_LL2, DS_WO = 9, 10, 11                         # IEEEST
N_DET = 12


class DetailedArrays(NamedTuple):
    """Detailed machine data of the batch (machine base unless stated)."""

    kind: np.ndarray        #: (n_mach) int, MK_CLASSICAL | MK_GENROU
    gr_par: np.ndarray      #: (n_mach, N_GP) GENROU parameters (GP_* slots)
    exc_kind: np.ndarray    #: (n_mach) int, EXC_*
    exc_par: np.ndarray     #: (n_mach, N_XP) exciter parameters (XP_* / SP_* slots)
    pss_kind: np.ndarray    #: (n_mach) int, PSS_*
    pss_par: np.ndarray     #: (n_mach, N_PP) stabiliser parameters (PP_* slots)
    x0: np.ndarray          #: (n_mach, N_DET) initial detail states
    vref: np.ndarray        #: (n_mach) exciter voltage reference [pu]
    vf0: np.ndarray         #: (n_mach) initial field voltage (constant without exciter) [pu]
    psi_d0: np.ndarray      #: (n_mach) initial psi''d (GENCLS: |E'|) [pu]
    psi_q0: np.ndarray      #: (n_mach) initial psi''q [pu]
    pq2z: bool              #: constant-power loads -> constant impedance outside [vmin, vmax]
    pq2z_vmin: float        #: lower voltage bound [pu]
    pq2z_vmax: float        #: upper voltage bound [pu]


# ---------------------------------------------------------------------------------------
# network equations with the pq2z switch
# ---------------------------------------------------------------------------------------

@njit(cache=True, error_model='numpy', inline='always')
def _pq_factor(vm, pq2z, vmin, vmax):
    """(factor, d factor / d|V|) of the constant-power share: 1 inside [vmin, vmax], else
    (|V|/bound)^2 (ANDES PQ ``Rlb``/``Rub``: constant impedance at the bound's power)."""
    if pq2z:
        if vm < vmin:
            return vm * vm / (vmin * vmin), 2.0 * vm / (vmin * vmin)
        if vm > vmax:
            return vm * vm / (vmax * vmax), 2.0 * vm / (vmax * vmax)
    return 1.0, 0.0


@njit(cache=True, error_model='numpy', fastmath=FASTMATH)
def mismatch_detailed(G, B, y, load_zip, p_gen, q_gen, pv_units, v_set, p_draw, vr, vi, pq2z,
                      vmin, vmax, f):
    """Network mismatch ``f`` (2 n_bus), real arithmetic; ``vr, vi``: node voltages (buses,
    then machine EMFs) consistent with ``y``. Returns max |f|."""
    n_bus = pv_units.shape[0]
    n_node = vr.shape[0]
    err = 0.0
    for i in range(n_bus):
        ir = 0.0
        ii = 0.0
        for j in range(n_node):
            ir += G[i, j] * vr[j] - B[i, j] * vi[j]
            ii += G[i, j] * vi[j] + B[i, j] * vr[j]
        p = vr[i] * ir + vi[i] * ii
        q = vi[i] * ir - vr[i] * ii
        vm = y[n_bus + i]
        fac, _ = _pq_factor(vm, pq2z, vmin, vmax)
        pl = load_zip[i, 0] * fac + load_zip[i, 1] * vm + load_zip[i, 2] * vm * vm
        fp = p - (p_gen[i] - pl - p_draw[i])
        if pv_units[i] > 0:
            fq = vm - v_set[i]
        else:
            ql = load_zip[i, 3] * fac + load_zip[i, 4] * vm + load_zip[i, 5] * vm * vm
            fq = q - (q_gen[i] - ql)
        f[i] = fp
        f[n_bus + i] = fq
        err = max(err, abs(fp), abs(fq))
    return err


@njit(cache=True, error_model='numpy')
def refresh_detailed(Y, y, e, rot, load_zip, pv_units, in_service, pq2z, vmin, vmax, v, i_bus,
                     jac, pivots, jac_inv, jac_u, dy_du, didq_du, u_cols, dy_du_in, didq_du_in):
    """Factor the network Jacobian at ``y`` and fill columns ``u_cols`` of ``dy_du`` and of
    ``didq_du`` (rows ``g``: d Id_g, rows ``n_mach + g``: d Iq_g; system base) for
    ``u = [delta, psi''d, psi''q (n_mach each), P_draw at each retained bus]``, and the
    columns in use side by side, ``dy_du_in[:, ci] = dy_du[:, u_cols[ci]]``,
    ``didq_du_in[:, ci] = didq_du[:, u_cols[ci]]`` (columns past ``u_cols`` stay 0), which the
    step multiplies by the contiguous ``du`` row by row.

    ``e``: machine EMF nodes E'' (complex), ``rot``: exp(j(delta - pi/2)) per machine.
    ``jac_u`` (n_u, n_y): dF/du transposed, so that ``dy_du = -J^-1 dF/du`` takes contiguous
    dot products. Returns False if the Jacobian is singular.
    """
    n_bus = pv_units.shape[0]
    n_mach = e.shape[0]
    n_y = 2 * n_bus
    for i in range(n_bus):
        v[i] = y[n_bus + i] * complex(math.cos(y[i]), math.sin(y[i]))
    for i in range(n_bus):
        acc = 0j
        for j in range(n_bus):
            acc += Y[i, j] * v[j]
        for g in range(n_mach):
            acc += Y[i, n_bus + g] * e[g]
        i_bus[i] = acc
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
        _, dfac = _pq_factor(vm_i, pq2z, vmin, vmax)
        jac[i, n_bus + i] += load_zip[i, 0] * dfac + load_zip[i, 1] + 2.0 * load_zip[i, 2] * vm_i
        if pv_units[i] > 0:
            jac[n_bus + i, n_bus + i] = 1.0
        else:
            jac[n_bus + i, n_bus + i] += (load_zip[i, 3] * dfac + load_zip[i, 4]
                                          + 2.0 * load_zip[i, 5] * vm_i)
        for g in range(n_mach):
            # dS_i/du = V_i conj(Y_ig dE_g/du): delta: j E, psi''d: j rot, psi''q: rot
            yig = Y[i, n_bus + g]
            ds_delta = vi * (yig * 1j * e[g]).conjugate()
            ds_psid = vi * (yig * 1j * rot[g]).conjugate()
            ds_psiq = vi * (yig * rot[g]).conjugate()
            jac_u[g, i] = ds_delta.real
            jac_u[n_mach + g, i] = ds_psid.real
            jac_u[2 * n_mach + g, i] = ds_psiq.real
            if pv_units[i] == 0:
                jac_u[g, n_bus + i] = ds_delta.imag
                jac_u[n_mach + g, n_bus + i] = ds_psid.imag
                jac_u[2 * n_mach + g, n_bus + i] = ds_psiq.imag
        jac_u[3 * n_mach + i, i] = 1.0     # dF_P,i / dP_draw,i
    if not lu_factor(jac, pivots):
        return False
    lu_inverse(jac, pivots, jac_inv)
    for ci in range(u_cols.shape[0]):
        c = u_cols[ci]
        for r in range(n_y):
            acc = 0.0
            for q in range(n_y):
                acc -= jac_inv[r, q] * jac_u[c, q]
            dy_du[r, c] = acc
    # machine currents in the rotor frame: I_dq,g = conj(rot_g) (Y_gN V + Y_gG E); the factors
    # of d V_j = j V_j d theta_j + V_j / |V_j| d|V_j| once per bus, conj(rot_g) Y_gj once per
    # machine and bus (the same products as written in the sum, out of the input loop)
    v_rot = np.empty(n_bus, dtype=np.complex128)
    v_mag = np.empty(n_bus, dtype=np.complex128)
    cy = np.empty(n_bus, dtype=np.complex128)
    for j in range(n_bus):
        v_rot[j] = 1j * v[j]
        v_mag[j] = v[j] / y[n_bus + j]
    for g in range(n_mach):
        for ci in range(u_cols.shape[0]):
            didq_du[g, u_cols[ci]] = 0.0
            didq_du[n_mach + g, u_cols[ci]] = 0.0
        if in_service[g] == 0:
            continue
        r = n_bus + g
        cr = rot[g].conjugate()
        acc = 0j
        for j in range(n_bus):
            acc += Y[r, j] * v[j]
        for hh in range(n_mach):
            acc += Y[r, n_bus + hh] * e[hh]
        idq = cr * acc
        for j in range(n_bus):
            cy[j] = cr * Y[r, j]
        for ci in range(u_cols.shape[0]):
            c = u_cols[ci]
            d = 0j
            for j in range(n_bus):
                d += cy[j] * (v_rot[j] * dy_du[j, c] + v_mag[j] * dy_du[n_bus + j, c])
            if c < n_mach:
                d += cr * Y[r, n_bus + c] * 1j * e[c]
                if c == g:
                    d -= 1j * idq
            elif c < 2 * n_mach:
                d += cr * Y[r, n_bus + c - n_mach] * 1j * rot[c - n_mach]
            elif c < 3 * n_mach:
                d += cr * Y[r, n_bus + c - 2 * n_mach] * rot[c - 2 * n_mach]
            didq_du[g, c] = d.real
            didq_du[n_mach + g, c] = d.imag
    for r in range(n_y):
        for ci in range(u_cols.shape[0]):
            dy_du_in[r, ci] = dy_du[r, u_cols[ci]]
    for r in range(2 * n_mach):
        for ci in range(u_cols.shape[0]):
            didq_du_in[r, ci] = didq_du[r, u_cols[ci]]
    return True


# ---------------------------------------------------------------------------------------
# machine, exciter and stabiliser derivatives
# ---------------------------------------------------------------------------------------

@njit(cache=True, error_model='numpy', inline='always')
def _air_gap_flux(kind, gd1, gq1, e1q, e1d, e2d, e2q, psi_d0):
    """(psi''d, psi''q) of a machine from its detail states e'q, e'd, e''d, e''q and its
    ``GP_GD1``, ``GP_GQ1`` (GENCLS: ``psi_d0``, 0). Scalars only, like every helper of the
    stage loop: an inlined helper with array arguments that inlines another one keeps two
    reference-count updates per array at every call (``docs/machines.md`` §9)."""
    if kind == MK_GENROU:
        return gd1 * e1q + (1.0 - gd1) * e2d, gq1 * e1d + (1.0 - gq1) * e2q
    return psi_d0, 0.0


# reciprocals and ratios of the detail time constants (slots of ``_detail_recip``), so that
# the derivatives in the hot loop multiply instead of divide; 0 where a block is bypassed
(DR_INV_TD0P, DR_INV_TQ0P, DR_INV_TD0PP, DR_INV_TQ0PP, DR_INV_TR, DR_KF_TF1, DR_INV_TF1,
 DR_LL_INV, DR_LL_RATIO, DR_INV_TA, DR_INV_TE, DR_PSS1_INV, DR_PSS1_RATIO, DR_PSS2_INV,
 DR_PSS2_RATIO, DR_INV_T6, DR_T5_T6) = range(17)
N_DR = 17


@njit(cache=True, error_model='numpy')
def _lead_lag_recip(num, den, rc, g, inv_slot):
    """Fill ``rc[g, inv_slot]`` = 1/den and ``rc[g, inv_slot + 1]`` = num/den of the lead-lag
    (1 + s num)/(1 + s den); both 0 for den = 0 (the block is bypassed)."""
    if den > 0.0:
        rc[g, inv_slot] = 1.0 / den
        rc[g, inv_slot + 1] = num / den


@njit(cache=True, error_model='numpy')
def _detail_recip(det):
    """(n_mach, N_DR) reciprocals and ratios of every unit's detail time constants, once per
    run."""
    n_mach = det.kind.shape[0]
    rc = np.zeros((n_mach, N_DR))
    gp, xp, pp = det.gr_par, det.exc_par, det.pss_par
    for g in range(n_mach):
        if det.kind[g] == MK_GENROU:
            rc[g, DR_INV_TD0P] = 1.0 / gp[g, GP_TD0P]
            rc[g, DR_INV_TQ0P] = 1.0 / gp[g, GP_TQ0P]
            rc[g, DR_INV_TD0PP] = 1.0 / gp[g, GP_TD0PP]
            rc[g, DR_INV_TQ0PP] = 1.0 / gp[g, GP_TQ0PP]
        if det.exc_kind[g] == EXC_IEEEX1:
            if xp[g, XP_TR] > 0.0:
                rc[g, DR_INV_TR] = 1.0 / xp[g, XP_TR]
            rc[g, DR_KF_TF1] = xp[g, XP_KF] / xp[g, XP_TF1]
            rc[g, DR_INV_TF1] = 1.0 / xp[g, XP_TF1]
            _lead_lag_recip(xp[g, XP_TC], xp[g, XP_TB], rc, g, DR_LL_INV)
            rc[g, DR_INV_TA] = 1.0 / xp[g, XP_TA]
            rc[g, DR_INV_TE] = 1.0 / xp[g, XP_TE]
        elif det.exc_kind[g] == EXC_SEXS:
            _lead_lag_recip(xp[g, SP_TA], xp[g, SP_TB], rc, g, DR_LL_INV)
            if xp[g, SP_TE] > 0.0:
                rc[g, DR_INV_TE] = 1.0 / xp[g, SP_TE]
        if det.pss_kind[g] == PSS_IEEEST:
            _lead_lag_recip(pp[g, PP_T1], pp[g, PP_T2], rc, g, DR_PSS1_INV)
            _lead_lag_recip(pp[g, PP_T3], pp[g, PP_T4], rc, g, DR_PSS2_INV)
            rc[g, DR_INV_T6] = 1.0 / pp[g, PP_T6]
            rc[g, DR_T5_T6] = pp[g, PP_T5] / pp[g, PP_T6]
    return rc


@njit(cache=True, error_model='numpy', inline='always')
def _lead_lag(state, u, inv_den, ratio):
    """(output, d state/dt) of (1 + s t_num)/(1 + s t_den) with state ``state``, given
    ``inv_den = 1/t_den`` and ``ratio = t_num/t_den`` (inv_den = 0: t_den = 0, passes ``u``,
    derivative 0). Scalars only (see :func:`_air_gap_flux`)."""
    if inv_den > 0.0:
        return ratio * (u - state) + state, (u - state) * inv_den
    return u, 0.0


@njit(cache=True, error_model='numpy', inline='always')
def _terminal_voltage(ra, xpp, psi_d, psi_q, id_, iq):
    """|V_t| = |E''_dq - (ra + j X'') I_dq| (machine base)."""
    vd = psi_q + xpp * iq - ra * id_
    vq = psi_d - xpp * id_ - ra * iq
    return math.sqrt(vd * vd + vq * vq)


@njit(cache=True, error_model='numpy', inline='always')
def _mean_angle(x, n_mach, in_service):
    """Mean rotor angle of the machines in service [rad]."""
    acc = 0.0
    n = 0
    for g in range(n_mach):
        if in_service[g] > 0:
            acc += x[g]
            n += 1
    return acc / n if n > 0 else 0.0


# ---------------------------------------------------------------------------------------
# one scenario
# ---------------------------------------------------------------------------------------

@njit(cache=True, nogil=True, error_model='numpy', fastmath=FASTMATH)
def simulate_scenario_detailed(si, network, machines, det, meters, datacenters, events,
                               settings, out):
    """Scenario ``si`` of a batch with detailed machines (serial; ``nogil``, as
    :func:`dcffr.kernels.network.simulate_scenario`, with :class:`DetailedArrays` third)."""
    n_bus = network.pv_units.shape[0]
    n_mach = machines.emf.shape[0]
    n_meter = meters.bus_pos.shape[0]
    n_dc_max = datacenters.params.shape[1]
    n_dc = datacenters.count[si]
    n_y = 2 * n_bus
    n_u = 3 * n_mach + n_bus
    gov_off = 2 * n_mach
    meter_off = gov_off + n_mach * N_GOV_STATES
    dc_off = meter_off + 2 * n_meter
    det_off = dc_off + n_dc_max * N_STATES
    n_states = det_off + n_mach * N_DET
    f0_hz = network.f0_hz
    h = settings.step_s
    n_steps = settings.n_steps
    tol_pu = settings.tol_pu
    max_iter = settings.max_iter
    tw_s = meters.tw_s
    gov_kind = machines.gov_kind
    gov_par = machines.gov_par
    pm0 = machines.pm0
    damping = machines.damping
    meter_bus_pos = meters.bus_pos
    # the detail data as local arrays: the stage loop reads them directly (no helper with array
    # arguments there, and no tuple attribute: each costs reference-count updates per call)
    mach_kind = det.kind
    gp = det.gr_par
    exc_kind = det.exc_kind
    xp = det.exc_par
    pss_kind = det.pss_kind
    pp = det.pss_par
    vref = det.vref
    vf0 = det.vf0
    psi_d0 = det.psi_d0
    n_rec = out.frequency_hz.shape[1]
    pq2z = det.pq2z
    vmin = det.pq2z_vmin
    vmax = det.pq2z_vmax
    x = np.zeros(n_states)
    x_stage = np.zeros(n_states)
    dx_stage = np.zeros(n_states)
    dx_sum = np.zeros(n_states)
    dx_unused = np.zeros(n_states)
    omega0 = 2.0 * math.pi * f0_hz
    load_zip = network.load_zip[si].copy()
    p_gen = network.p_gen.copy()
    q_gen = network.q_gen.copy()
    pv_units = network.pv_units.copy()
    in_service = np.ones(n_mach, dtype=np.int64)
    pm_step = np.zeros(n_mach)
    y = network.y0.copy()
    v_bus = np.zeros(n_bus, dtype=np.complex128)
    i_bus = np.zeros(n_bus, dtype=np.complex128)
    e_mach = np.zeros(n_mach, dtype=np.complex128)
    rot = np.zeros(n_mach, dtype=np.complex128)
    n_node = n_bus + n_mach
    # node voltages and the real/imaginary reduced matrices padded with zero nodes to a
    # multiple of 16, as in the classical kernel: no scalar remainder in the rows of the
    # mismatch and of the machine currents
    n_node_pad = (n_node + 15) // 16 * 16
    v_re = np.zeros(n_node_pad)
    v_im = np.zeros(n_node_pad)
    n_topology = network.g_cfg.shape[0]
    g_pad = np.zeros((n_topology, n_node, n_node_pad))
    b_pad = np.zeros((n_topology, n_node, n_node_pad))
    for c in range(n_topology):
        for i in range(n_node):
            for j in range(n_node):
                g_pad[c, i, j] = network.g_cfg[c, i, j]
                b_pad[c, i, j] = network.b_cfg[c, i, j]
    mismatch = np.zeros(n_y)
    jac = np.zeros((n_y, n_y))
    pivots = np.zeros(n_y, dtype=np.int64)
    jac_inv = np.zeros((n_y, n_y))
    jac_u = np.zeros((n_u, n_y))       # dF/du transposed (refresh_detailed)
    dy_du = np.zeros((n_y, n_u))
    didq_du = np.zeros((2 * n_mach, n_u))
    n_in = 3 * n_mach + n_dc           # inputs in use (u_cols)
    # the sensitivities to the inputs in use, one contiguous row per output, padded with zero
    # columns to a multiple of 8: the predictor and the stages take one dot product per row
    # with ``du`` (a vectorised reduction with no store in the loop, so no run-time alias check)
    n_in_pad = (n_in + 7) // 8 * 8
    dy_du_in = np.zeros((n_y, n_in_pad))
    didq_du_in = np.zeros((2 * n_mach, n_in_pad))
    idq_lin = np.zeros(2 * n_mach)           # I_dq at a stage: idq_step + didq_du du
    y_step = np.zeros(n_y)
    y_pred = np.zeros(n_y)
    y_pred_err = np.zeros(n_y)
    bus_cos = np.cos(y[:n_bus])        # cos / sin of the bus angles, kept by small rotations
    bus_sin = np.sin(y[:n_bus])        # (kernels.network._rotate_all), re-synchronised exactly
    rotor_cos = np.cos(machines.delta0)   # at refreshes and after a fault's clearing
    rotor_sin = np.sin(machines.delta0)
    rotor_trig_angle = machines.delta0.copy()
    d_rotor = np.zeros(n_mach)
    y_saved = y.copy()                 # network solution before the last fault
    angle_saved = 0.0                  # mean rotor angle then [rad]
    p_dc_bus = np.zeros(n_bus)
    u_now = np.zeros(3 * n_mach)       # [delta, psi''d, psi''q] now, at the step start, at
    u_step = np.zeros(3 * n_mach)      # the last network solve
    u_prev = np.zeros(3 * n_mach)
    du = np.zeros(max(3 * n_mach + n_dc_max, n_in_pad))    # 0 past the inputs in use
    idq_step = np.zeros(2 * n_mach)    # machine currents at the step start [pu system base]
    p_dc_mw = np.zeros(n_dc_max)
    p_dc_stage_mw = np.zeros(n_dc_max)
    p_dc_step_mw = np.zeros(n_dc_max)
    p_dc_prev_mw = np.zeros(n_dc_max)
    theta_meter_step = np.zeros(n_meter)
    theta0_meter = np.zeros(n_meter)
    dc_out = np.zeros(n_dc_max * N_OUT)
    dc_out_stage = np.zeros(n_dc_max * N_OUT)
    df_held_hz = np.zeros(n_dc_max)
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
    inertia_h_s = machines.inertia_h_s[si]
    inertia_weight = np.zeros(n_mach)
    inv_2h = np.zeros(n_mach)
    inv_mbase = np.zeros(n_mach)
    ra = np.zeros(n_mach)
    xpp = np.zeros(n_mach)
    for g in range(n_mach):
        inertia_weight[g] = inertia_h_s[g] * machines.mbase[g]
        inv_2h[g] = 1.0 / (2.0 * inertia_h_s[g])
        inv_mbase[g] = 1.0 / machines.mbase[g]
        ra[g] = gp[g, GP_RA]
        xpp[g] = gp[g, GP_XDPP]
    gov_recip = _governor_recip(gov_kind, gov_par)
    # the governors' non-windup valve limits as scalars per machine, once per run: the limits
    # after a step then take no array-argument helper (kernels.network._clamp_governor costs
    # four reference-count updates per machine and step)
    gov_lim_slot = np.full(n_mach, -1, dtype=np.int64)
    gov_lim_lo = np.zeros(n_mach)
    gov_lim_hi = np.zeros(n_mach)
    for g in range(n_mach):
        gov_lim_slot[g], gov_lim_lo[g], gov_lim_hi[g] = _governor_limit(gov_kind[g], gov_par, g)
    dr = _detail_recip(det)            # DR_* slots, once per run
    inv_base = 1.0 / network.base_mva
    inv_tf = 1.0 / meters.tf_s
    inv_tw = 1.0 / tw_s
    u_cols = np.zeros(3 * n_mach + n_dc, dtype=np.int64)
    for c in range(3 * n_mach):
        u_cols[c] = c
    for d in range(n_dc):
        u_cols[3 * n_mach + d] = 3 * n_mach + dc_bus[d]
    # ---- initial state
    for g in range(n_mach):
        x[g] = machines.delta0[g]
        s0 = gov_off + g * N_GOV_STATES
        if gov_kind[g] == GOV_TGOV1:
            x[s0] = pm0[g]
            x[s0 + 1] = pm0[g]
        elif gov_kind[g] == GOV_IEEEG1:
            for j in range(1, N_GOV_STATES):
                x[s0 + j] = pm0[g]
        for j in range(N_DET):
            x[det_off + g * N_DET + j] = det.x0[g, j]
    for m in range(n_meter):
        theta0_meter[m] = network.y0[meter_bus_pos[m]]
    for d in range(n_dc):
        dc_initial_state(x, dc_off + d * N_STATES, dc_params_flat, d * N_PARAMS, 1, 0)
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
    y_red = network.y_cfg[0]
    g_red = g_pad[0]
    b_red = b_pad[0]
    for k in range(n_steps + 1):
        t = k * h
        event_now = False
        while next_event < events.count[si] and events.step[si, next_event] <= k:
            event_now = True
            kind = events.kind[si, next_event]
            if _apply_event(kind, events.target[si, next_event], events.value[si, next_event],
                            events.value2[si, next_event], network.load_model, network.v0,
                            in_service, p_gen, q_gen, pv_units, load_zip, pm_step):
                need_refresh = True
            if events.topology[si, next_event] >= 0:
                topology = events.topology[si, next_event]
            if kind == EV_FAULT_ON:
                # keep the pre-fault solution: the start of the solve when the fault clears
                # (from the faulted voltages Newton's method can diverge; ANDES's Fault
                # restores the pre-fault voltages too)
                angle_saved = _mean_angle(x, n_mach, in_service)
                for r in range(n_y):
                    y_saved[r] = y[r]
            elif kind == EV_FAULT_OFF:
                shift = _mean_angle(x, n_mach, in_service) - angle_saved
                for i in range(n_bus):
                    y[i] = y_saved[i] + shift
                    y[n_bus + i] = y_saved[n_bus + i]
                    bus_cos[i] = math.cos(y[i])
                    bus_sin[i] = math.sin(y[i])
            next_event += 1
        if event_now:
            y_red = network.y_cfg[topology]
            g_red = g_pad[topology]
            b_red = b_pad[topology]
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
        for d in range(n_dc):
            df_dc_hz[0] = _dc_signal_hz(x, d, dc_meter, n_mach, meter_off, in_service,
                                        inertia_weight, tw_s, f0_hz)
            if meas_on:
                df_dc_hz[0] = meas_value(meas_state, d, dc_params_flat, d * N_PARAMS + P_MEAS0,
                                         1, 0, df_dc_hz[0])
            dc_eval(x, dc_off + d * N_STATES, dc_params_flat, d * N_PARAMS, df_dc_hz, 0,
                    df_held_hz, d, dx_unused, dc_out, d * N_OUT, 1)
            p_dc_mw[d] = scale_to_connected(dc_out, d * N_OUT, 1, 0,
                                            row_connected_fraction(dc_trip, d, t, t))
        for i in range(n_bus):
            p_dc_bus[i] = 0.0
        for d in range(n_dc):
            p_dc_bus[dc_bus[d]] += (p_dc_mw[d] - dc_params[d, P_P0]) * inv_base
        # ---- machine EMF nodes from the states
        for g in range(n_mach):
            d_rotor[g] = x[g] - rotor_trig_angle[g]
            rotor_trig_angle[g] = x[g]
        _rotate_all(rotor_cos, rotor_sin, d_rotor, 1.0, n_mach)
        for g in range(n_mach):
            s0 = det_off + g * N_DET
            psi_d, psi_q = _air_gap_flux(mach_kind[g], gp[g, GP_GD1], gp[g, GP_GQ1],
                                         x[s0 + DS_E1Q], x[s0 + DS_E1D], x[s0 + DS_E2D],
                                         x[s0 + DS_E2Q], psi_d0[g])
            rot[g] = complex(rotor_sin[g], -rotor_cos[g])     # exp(j(delta - pi/2))
            e_mach[g] = complex(psi_q, psi_d) * rot[g]
            v_re[n_bus + g] = e_mach[g].real
            v_im[n_bus + g] = e_mach[g].imag
            u_now[g] = x[g]
            u_now[n_mach + g] = psi_d
            u_now[2 * n_mach + g] = psi_q
        carry = k > 1 and not need_refresh and not event_now
        jumped = need_refresh          # an event or a failed step: no prediction error to keep
        if k > 0 and not need_refresh:
            for c in range(3 * n_mach):
                du[c] = u_now[c] - u_prev[c]
            for d in range(n_dc):
                du[3 * n_mach + d] = (p_dc_mw[d] - p_dc_prev_mw[d]) * inv_base
            for r in range(n_y):
                y_lin = 0.0                  # dy_du du
                for c in range(n_in_pad):
                    y_lin += dy_du_in[r, c] * du[c]
                y_step[r] = y_lin + y_pred_err[r] if carry else y_lin
            _rotate_all(bus_cos, bus_sin, y_step, 1.0, n_bus)
            for r in range(n_y):
                y[r] += y_step[r]
        for r in range(n_y):
            y_pred[r] = y[r]
        for i in range(n_bus):
            v_re[i] = y[n_bus + i] * bus_cos[i]
            v_im[i] = y[n_bus + i] * bus_sin[i]
        if need_refresh:
            if not refresh_detailed(y_red, y, e_mach, rot, load_zip, pv_units, in_service, pq2z,
                                    vmin, vmax, v_bus, i_bus, jac, pivots, jac_inv, jac_u,
                                    dy_du, didq_du, u_cols, dy_du_in, didq_du_in):
                out.status[si] = STATUS_NETWORK
                out.fail_time_s[si] = t
                break
            stats[ST_REFRESH] += 1.0
            need_refresh = False
            since_refresh = 0
        iterations = 0
        refreshes = 0
        ok = True
        while True:
            err = mismatch_detailed(g_red, b_red, y, load_zip, p_gen, q_gen, pv_units,
                                    network.v_set, p_dc_bus, v_re, v_im, pq2z, vmin, vmax,
                                    mismatch)
            if err < tol_pu:
                break
            if not math.isfinite(err):
                ok = False
                break
            if iterations >= max_iter:
                if refreshes >= MAX_SOLVE_REFRESHES:
                    ok = False
                    break
                if not refresh_detailed(y_red, y, e_mach, rot, load_zip, pv_units, in_service,
                                        pq2z, vmin, vmax, v_bus, i_bus, jac, pivots, jac_inv,
                                        jac_u, dy_du, didq_du, u_cols, dy_du_in,
                                        didq_du_in):
                    ok = False
                    break
                stats[ST_REFRESH] += 1.0
                refreshes += 1
                since_refresh = 0
                iterations = 0
            matvec(jac_inv, mismatch, y_step)
            step_max = 0.0
            for r in range(n_y):
                y[r] -= y_step[r]
                step_max = max(step_max, abs(y_step[r]))
            _rotate_all(bus_cos, bus_sin, y_step, -1.0, n_bus)
            for i in range(n_bus):
                v_re[i] = y[n_bus + i] * bus_cos[i]
                v_im[i] = y[n_bus + i] * bus_sin[i]
            iterations += 1
            stats[ST_NEWTON] += 1.0
            if step_max < INCREMENT_FACTOR * tol_pu:
                break
        if not ok:
            out.status[si] = STATUS_NETWORK
            out.fail_time_s[si] = t
            break
        stats[ST_MAXIT] = max(stats[ST_MAXIT], float(iterations))
        for r in range(n_y):
            if jumped:
                y_pred_err[r] = 0.0
            else:
                y_pred_err[r] = y[r] - y_pred[r] + (y_pred_err[r] if carry else 0.0)
        since_refresh += 1
        if iterations > 3 or since_refresh >= settings.refresh_every:
            # re-synchronise the kept cos/sin exactly (bounds round-off drift)
            for i in range(n_bus):
                bus_cos[i] = math.cos(y[i])
                bus_sin[i] = math.sin(y[i])
                v_re[i] = y[n_bus + i] * bus_cos[i]
                v_im[i] = y[n_bus + i] * bus_sin[i]
            for g in range(n_mach):
                rotor_cos[g] = math.cos(x[g])
                rotor_sin[g] = math.sin(x[g])
            if not refresh_detailed(y_red, y, e_mach, rot, load_zip, pv_units, in_service, pq2z,
                                    vmin, vmax, v_bus, i_bus, jac, pivots, jac_inv, jac_u,
                                    dy_du, didq_du, u_cols, dy_du_in, didq_du_in):
                out.status[si] = STATUS_NETWORK
                out.fail_time_s[si] = t
                break
            stats[ST_REFRESH] += 1.0
            since_refresh = 0
        # machine currents (rotor frame) at the converged solution
        for g in range(n_mach):
            if in_service[g] == 0:
                idq_step[g] = 0.0
                idq_step[n_mach + g] = 0.0
                continue
            r = n_bus + g
            ir = 0.0
            ii = 0.0
            for j in range(n_node_pad):
                ir += g_red[r, j] * v_re[j] - b_red[r, j] * v_im[j]
                ii += g_red[r, j] * v_im[j] + b_red[r, j] * v_re[j]
            idq = complex(ir, ii) * rot[g].conjugate()
            idq_step[g] = idq.real
            idq_step[n_mach + g] = idq.imag
        for c in range(3 * n_mach):
            u_step[c] = u_now[c]
            u_prev[c] = u_now[c]
        for d in range(n_dc):
            p_dc_step_mw[d] = p_dc_mw[d]
            p_dc_prev_mw[d] = p_dc_mw[d]
        for m in range(n_meter):
            theta_meter_step[m] = y[meter_bus_pos[m]]
        # ---- sample k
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
                        pe = (u_now[n_mach + g] * idq_step[n_mach + g]
                              + u_now[2 * n_mach + g] * idq_step[g])
                        out.machines_mw[si, r, g] = pe * network.base_mva
                        if in_service[g] > 0:
                            pm = _governor(gov_kind[g], gov_par, gov_recip, g, x, dx_unused,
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
        # ---- one step on the network linearised about the step start
        for j in range(n_states):
            x_stage[j] = x[j]
            dx_sum[j] = 0.0
        stage = 0
        while True:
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
            for g in range(n_mach):
                sd = det_off + g * N_DET
                psi_d, psi_q = _air_gap_flux(mach_kind[g], gp[g, GP_GD1], gp[g, GP_GQ1],
                                             x_stage[sd + DS_E1Q], x_stage[sd + DS_E1D],
                                             x_stage[sd + DS_E2D], x_stage[sd + DS_E2Q],
                                             psi_d0[g])
                du[g] = x_stage[g] - u_step[g]
                du[n_mach + g] = psi_d - u_step[n_mach + g]
                du[2 * n_mach + g] = psi_q - u_step[2 * n_mach + g]
            for d in range(n_dc):
                du[3 * n_mach + d] = (p_dc_stage_mw[d] - p_dc_step_mw[d]) * inv_base
            if stage > 0:                   # the first stage is at the step start: du = 0
                for r in range(2 * n_mach):
                    acc = idq_step[r]
                    for c in range(n_in_pad):
                        acc += didq_du_in[r, c] * du[c]
                    idq_lin[r] = acc
            else:
                for r in range(2 * n_mach):
                    idq_lin[r] = idq_step[r]
            for g in range(n_mach):
                s0 = gov_off + g * N_GOV_STATES
                sd = det_off + g * N_DET
                if in_service[g] == 0:
                    dx_stage[g] = 0.0
                    dx_stage[n_mach + g] = 0.0
                    for j in range(N_GOV_STATES):
                        dx_stage[s0 + j] = 0.0
                    for j in range(N_DET):
                        dx_stage[sd + j] = 0.0
                    continue
                id_ = idq_lin[g] * inv_mbase[g]       # machine base
                iq = idq_lin[n_mach + g] * inv_mbase[g]
                psi_d = u_step[n_mach + g] + du[n_mach + g]
                psi_q = u_step[2 * n_mach + g] + du[2 * n_mach + g]
                pe = psi_d * iq + psi_q * id_           # air-gap power [pu machine base]
                dw = x_stage[n_mach + g]
                vt = _terminal_voltage(ra[g], xpp[g], psi_d, psi_q, id_, iq)
                # ---- detail derivatives of machine g (docs/machines.md §7), written out here:
                # as an inlined helper with array arguments they cost ~30 reference-count
                # updates per machine and stage (callgrind: 16 % of a run's instructions)
                vs = 0.0                    # stabiliser output (IEEEST, filter A1..A6 bypassed)
                if pss_kind[g] == PSS_IEEEST:
                    mode = int(pp[g, PP_MODE])
                    if mode == PSS_SPEED:
                        sig = dw
                    elif mode == PSS_POWER:
                        sig = pe
                    else:
                        sig = vt
                    y1, dx_stage[sd + DS_LL1] = _lead_lag(x_stage[sd + DS_LL1], sig,
                                                          dr[g, DR_PSS1_INV], dr[g, DR_PSS1_RATIO])
                    y2, dx_stage[sd + DS_LL2] = _lead_lag(x_stage[sd + DS_LL2], y1,
                                                          dr[g, DR_PSS2_INV], dr[g, DR_PSS2_RATIO])
                    vks = pp[g, PP_KS] * y2
                    xw = x_stage[sd + DS_WO]
                    dx_stage[sd + DS_WO] = (vks - xw) * dr[g, DR_INV_T6]
                    wo = dr[g, DR_T5_T6] * (vks - xw) if pp[g, PP_T5] > 0.0 else xw
                    vss = min(max(wo, pp[g, PP_LSMIN]), pp[g, PP_LSMAX])
                    if pp[g, PP_VCL] < vt < pp[g, PP_VCU]:
                        vs = vss
                ek = exc_kind[g]            # exciter -> field voltage vf
                if ek == EXC_IEEEX1:
                    if xp[g, XP_TR] > 0.0:
                        dx_stage[sd + DS_TR] = (vt - x_stage[sd + DS_TR]) * dr[g, DR_INV_TR]
                        v_meas = x_stage[sd + DS_TR]
                    else:
                        v_meas = vt
                    efd = x_stage[sd + DS_EFD]
                    rate = dr[g, DR_KF_TF1] * (efd - x_stage[sd + DS_RATE])
                    dx_stage[sd + DS_RATE] = (efd - x_stage[sd + DS_RATE]) * dr[g, DR_INV_TF1]
                    vi = vref[g] - v_meas - rate + vs
                    yll, dx_stage[sd + DS_LL] = _lead_lag(x_stage[sd + DS_LL], vi,
                                                          dr[g, DR_LL_INV], dr[g, DR_LL_RATIO])
                    vr = x_stage[sd + DS_VR]
                    dvr = (xp[g, XP_KA] * yll - vr) * dr[g, DR_INV_TA]
                    if (vr >= xp[g, XP_VRMAX] and dvr > 0.0) or (vr <= xp[g, XP_VRMIN]
                                                                 and dvr < 0.0):
                        dvr = 0.0
                    dx_stage[sd + DS_VR] = dvr
                    sat = 0.0
                    if efd > xp[g, XP_SAT_A]:
                        sat = xp[g, XP_SAT_B] * (efd - xp[g, XP_SAT_A]) ** 2
                    dx_stage[sd + DS_EFD] = (vr - xp[g, XP_KE] * efd - sat) * dr[g, DR_INV_TE]
                    vf = efd
                elif ek == EXC_SEXS:
                    vi = vref[g] - vt + vs
                    yll, dx_stage[sd + DS_LL] = _lead_lag(x_stage[sd + DS_LL], vi,
                                                          dr[g, DR_LL_INV], dr[g, DR_LL_RATIO])
                    if xp[g, SP_TE] > 0.0:
                        vf = x_stage[sd + DS_VR]
                        dvf = (xp[g, SP_K] * yll - vf) * dr[g, DR_INV_TE]
                        if (vf >= xp[g, SP_EMAX] and dvf > 0.0) or (vf <= xp[g, SP_EMIN]
                                                                    and dvf < 0.0):
                            dvf = 0.0
                        dx_stage[sd + DS_VR] = dvf
                    else:
                        vf = min(max(xp[g, SP_K] * yll, xp[g, SP_EMIN]), xp[g, SP_EMAX])
                else:
                    vf = vf0[g]
                if mach_kind[g] == MK_GENROU:   # GENROU fluxes
                    psi = math.sqrt(psi_d * psi_d + psi_q * psi_q)
                    se = 0.0
                    if psi > gp[g, GP_SAT_A]:
                        se = gp[g, GP_SAT_B] * (psi - gp[g, GP_SAT_A]) ** 2 / psi
                    e1q = x_stage[sd + DS_E1Q]
                    e1d = x_stage[sd + DS_E1D]
                    e2d = x_stage[sd + DS_E2D]
                    e2q = x_stage[sd + DS_E2Q]
                    xad_ifd = e1q + (gp[g, GP_XD] - gp[g, GP_XDP]) * (
                        gp[g, GP_GD1] * id_ - gp[g, GP_GD2] * e2d + gp[g, GP_GD2] * e1q) \
                        + se * psi_d
                    xaq_i1q = e1d + (gp[g, GP_XQ] - gp[g, GP_XQP]) * (
                        gp[g, GP_GQ2] * e1d - gp[g, GP_GQ2] * e2q - gp[g, GP_GQ1] * iq) \
                        + se * psi_q * gp[g, GP_GQD]
                    dx_stage[sd + DS_E1Q] = (vf - xad_ifd) * dr[g, DR_INV_TD0P]
                    dx_stage[sd + DS_E1D] = -xaq_i1q * dr[g, DR_INV_TQ0P]
                    dx_stage[sd + DS_E2D] = ((-e2d + e1q - (gp[g, GP_XDP] - gp[g, GP_XL]) * id_)
                                             * dr[g, DR_INV_TD0PP])
                    dx_stage[sd + DS_E2Q] = ((-e2q + e1d + (gp[g, GP_XQP] - gp[g, GP_XL]) * iq)
                                             * dr[g, DR_INV_TQ0PP])
                pm = (_governor(gov_kind[g], gov_par, gov_recip, g, x_stage, dx_stage, s0, dw,
                                pm0[g]) - pm_step[g])
                dx_stage[g] = omega0 * dw
                dx_stage[n_mach + g] = (pm - pe - damping[g] * dw) * inv_2h[g]
            for m in range(n_meter):
                row = meter_bus_pos[m]
                theta = theta_meter_step[m]
                for c in range(n_in_pad):
                    theta += dy_du_in[row, c] * du[c]
                s0 = meter_off + 2 * m
                dx_stage[s0] = ((theta - theta0_meter[m]) - x_stage[s0]) * inv_tf
                dx_stage[s0 + 1] = (x_stage[s0] - x_stage[s0 + 1]) * inv_tw
            if settings.method == METHOD_RK4:
                weight = 1.0 if (stage == 0 or stage == 3) else 2.0
                c_next = 0.5 * h if stage < 2 else h
                for j in range(n_states):
                    dx_sum[j] += weight * dx_stage[j]
                    x_stage[j] = x[j] + c_next * dx_stage[j]
                stage += 1
                if stage == 4:
                    for j in range(n_states):
                        x[j] += h / 6.0 * dx_sum[j]
                    break
            else:
                if stage == 0:
                    for j in range(n_states):
                        dx_sum[j] = dx_stage[j]
                        x_stage[j] = x[j] + h * dx_stage[j]
                else:
                    change = 0.0
                    for j in range(n_states):
                        x_new = x[j] + 0.5 * h * (dx_sum[j] + dx_stage[j])
                        change = max(change, abs(x_new - x_stage[j]) / (1.0 + abs(x_new)))
                        x_stage[j] = x_new
                    if change < TRAPEZOID_TOL or stage >= NETWORK_TRAPEZOID_MAX_STAGES:
                        for j in range(n_states):
                            x[j] = x_stage[j]
                        break
                stage += 1
        for g in range(n_mach):
            if gov_lim_slot[g] >= 0:
                sg = gov_off + g * N_GOV_STATES + gov_lim_slot[g]
                x[sg] = min(max(x[sg], gov_lim_lo[g]), gov_lim_hi[g])
            if in_service[g] > 0:     # non-windup limits of the exciter states
                sv = det_off + g * N_DET + DS_VR
                if exc_kind[g] == EXC_IEEEX1:
                    x[sv] = min(max(x[sv], xp[g, XP_VRMIN]), xp[g, XP_VRMAX])
                elif exc_kind[g] == EXC_SEXS and xp[g, SP_TE] > 0.0:
                    x[sv] = min(max(x[sv], xp[g, SP_EMIN]), xp[g, SP_EMAX])
        for d in range(n_dc):
            dc_clamp(x, dc_off + d * N_STATES, dc_params_flat, d * N_PARAMS, 1)
        n_bad = 0                         # branch-free: the loop vectorises
        for j in range(n_states):
            xj = x[j]
            x[j] = 0.0 if abs(xj) < 1e-150 else xj
            n_bad += not math.isfinite(xj)
        bad = n_bad > 0
        for g in range(n_mach):
            if in_service[g] > 0 and abs(x[n_mach + g]) > MAX_DEVIATION_PU:
                bad = True
        if bad:
            out.status[si] = STATUS_DIVERGED
            out.fail_time_s[si] = t + h
            break

    write_scenario_metrics(grid_acc, dc_acc.reshape((n_dc_max, D_SIZE)), n_dc, dc_params, h,
                           out.status[si] == STATUS_OK, si, out.metrics_grid, out.metrics_dc)
