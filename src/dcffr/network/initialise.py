"""Dynamic initialisation from the power flow: machines (classical, GENROU), exciters,
stabilisers and governors."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..kernels import network_detailed as detailed_kernel
from ..kernels.common import GOV_IEEEG1, GOV_TGOV1, IG_KN, N_GOV_PAR, TG_VMAX, TG_VMIN
from .case import CaseDataError, NetworkCase, Sexs, saturation_factor
from .powerflow import PowerFlowResult


@dataclass(frozen=True)
class MachineInit:
    """Initial conditions of the classical machines (system base unless stated)."""

    emf_pu: np.ndarray           #: |E'| behind ra + jX'd
    delta0_rad: np.ndarray       #: rotor angle = angle of E' (same frame as bus angles)
    pm0_pu_mach: np.ndarray      #: initial mechanical power = air-gap power, on MBASE
    y_norton_pu: np.ndarray      #: 1/(ra + jX'd) on system base
    p_term_pu: np.ndarray        #: terminal P (system base)
    q_term_pu: np.ndarray


def init_machines(case: NetworkCase, pf: PowerFlowResult) -> MachineInit:
    """Machines from the power flow: ``I = conj(S/V)`` at the terminal.

    Classical (GENCLS): ``E' = V + (ra + jX'd) I`` (ANDES GENCLS), ``delta0 = arg E'``.
    GENROU (case loaded with ``detailed_machines=True``): behind ``ra + jX''d``, with the
    rotor angle of ANDES GENROU (:func:`_genrou_rotor_angle`); ``emf_pu`` is then |E''|
    and ``delta0_rad`` the rotor angle (not the angle of E''). ``pm0`` is the air-gap power
    ``P + ra |I|^2`` on MBASE in both cases.
    """
    nm = len(case.machines)
    e = np.zeros(nm); d = np.zeros(nm); pm = np.zeros(nm); yn = np.zeros(nm, complex)
    pt = np.zeros(nm); qt = np.zeros(nm)
    v = pf.bus_voltage()
    genrou = {r.gen: r for r in case.genrou}
    for k, m in enumerate(case.machines):
        g = m.gen
        sn = case.gen_mbase_mva[g]
        x_int = genrou[g].xdpp_pu if g in genrou else m.xdp_pu
        z_sys = complex(m.ra_pu, x_int) * case.base_mva / sn
        s = complex(pf.gen_p_pu[g], pf.gen_q_pu[g])
        vt = v[case.gen_bus[g]]
        i = np.conj(s / vt)
        ee = vt + z_sys * i
        e[k] = abs(ee)
        d[k] = (_genrou_rotor_angle(genrou[g], ee, i * case.base_mva / sn) if g in genrou
                else np.angle(ee))
        pm[k] = (s.real + z_sys.real * abs(i) ** 2) * case.base_mva / sn
        yn[k] = 1.0 / z_sys
        pt[k] = s.real; qt[k] = s.imag
    # keep delta in the same branch as the terminal angle (no 2*pi jump)
    for k, m in enumerate(case.machines):
        th = pf.va_rad[case.gen_bus[m.gen]]
        d[k] = th + np.angle(np.exp(1j * (d[k] - th)))
    return MachineInit(e, d, pm, yn, pt, qt)


def _genrou_rotor_angle(gr, psi2: complex, i_mach: complex) -> float:
    """Rotor angle [rad] of a GENROU unit with air-gap flux ``psi2`` = E'' (network frame)
    and terminal current ``i_mach`` [pu on MBASE] (ANDES GENROU ``delta0``, after OpenIPSL):
    the angle at which the q-axis saturation balances, ``atan(b cos(phi) / (b sin(phi) - a))
    + arg psi2`` with ``a = |psi2| (1 + Se gqd)``, ``b = |I| (X''q - Xq)``, ``phi = arg psi2 -
    arg I``."""
    a_sat, b_sat = gr.saturation
    se0 = saturation_factor(abs(psi2), a_sat, b_sat)
    gqd = (gr.xq_pu - gr.xl_pu) / (gr.xd_pu - gr.xl_pu)
    a = abs(psi2) * (1.0 + se0 * gqd)
    b = abs(i_mach) * (gr.xdpp_pu - gr.xq_pu)
    phi = np.angle(psi2) - np.angle(i_mach)
    return float(np.arctan(b * np.cos(phi) / (b * np.sin(phi) - a)) + np.angle(psi2))


@dataclass(frozen=True)
class DetailedInit:
    """Initial conditions and packed parameters of the detailed machines (the fields of
    :class:`dcffr.kernels.network_detailed.DetailedArrays` except the load switch)."""

    kind: np.ndarray
    gr_par: np.ndarray
    exc_kind: np.ndarray
    exc_par: np.ndarray
    pss_kind: np.ndarray
    pss_par: np.ndarray
    x0: np.ndarray
    vref: np.ndarray
    vf0: np.ndarray
    psi_d0: np.ndarray
    psi_q0: np.ndarray


def init_detailed(case: NetworkCase, pf: PowerFlowResult, mi: MachineInit) -> DetailedInit:
    """GENROU fluxes, exciter and stabiliser states from the power flow (ANDES GENROU,
    IEEEX1/EXDC2, SEXS, IEEEST initialisation; machine base).

    Raises :class:`CaseDataError` for what the kernel does not simulate: IEEEST with a
    non-zero filter A1..A6, input codes 2, 4, 6 or a remote bus (``docs/machines.md``).
    """
    nm = len(case.machines)
    kind = np.zeros(nm, dtype=np.int64)
    gp = np.zeros((nm, detailed_kernel.N_GP))
    exc_kind = np.zeros(nm, dtype=np.int64)
    xp = np.zeros((nm, detailed_kernel.N_XP))
    pss_kind = np.zeros(nm, dtype=np.int64)
    pp = np.zeros((nm, detailed_kernel.N_PP))
    x0 = np.zeros((nm, detailed_kernel.N_DET))
    vref = np.zeros(nm); vf0 = np.zeros(nm); psi_d0 = np.zeros(nm); psi_q0 = np.zeros(nm)
    sig0 = np.zeros(nm); vt0 = np.zeros(nm); pe0 = np.zeros(nm)
    genrou = {r.gen: r for r in case.genrou}
    v = pf.bus_voltage()
    for k, m in enumerate(case.machines):
        g = m.gen
        sn = case.gen_mbase_mva[g]
        vt = v[case.gen_bus[g]]
        vt0[k] = abs(vt)
        i_mach = np.conj(complex(pf.gen_p_pu[g], pf.gen_q_pu[g]) / vt) * case.base_mva / sn
        if g not in genrou:
            psi_d0[k] = mi.emf_pu[k]
            gp[k, detailed_kernel.GP_RA] = m.ra_pu
            gp[k, detailed_kernel.GP_XDPP] = m.xdp_pu
            continue
        r = genrou[g]
        kind[k] = detailed_kernel.MK_GENROU
        a_sat, b_sat = r.saturation
        xd, xq, xd1, xq1, xd2, xl = (r.xd_pu, r.xq_pu, r.xdp_pu, r.xqp_pu, r.xdpp_pu, r.xl_pu)
        gd1 = (xd2 - xl) / (xd1 - xl); gq1 = (xd2 - xl) / (xq1 - xl)
        gd2 = (xd1 - xd2) / (xd1 - xl) ** 2; gq2 = (xq1 - xd2) / (xq1 - xl) ** 2
        gqd = (xq - xl) / (xd - xl)
        gp[k] = (r.td0p_s, r.td0pp_s, r.tq0p_s, r.tq0pp_s, xd, xq, xd1, xq1, xd2, xl, a_sat,
                 b_sat, m.ra_pu, gd1, gq1, gd2, gq2, gqd)
        psi2 = vt + complex(m.ra_pu, xd2) * i_mach          # E'' in the network frame
        se0 = saturation_factor(abs(psi2), a_sat, b_sat)
        rot = np.exp(-1j * (mi.delta0_rad[k] - np.pi / 2))
        psi_dq = psi2 * rot                                  # psi''q + j psi''d
        idq = i_mach * rot                                   # Id + j Iq
        psi_q0[k], psi_d0[k] = psi_dq.real, psi_dq.imag
        id0, iq0 = idq.real, idq.imag
        vf0[k] = (se0 + 1.0) * psi_d0[k] + (xd - xd2) * id0
        x0[k, detailed_kernel.DS_E1Q] = id0 * (xd1 - xd) - se0 * psi_d0[k] + vf0[k]
        x0[k, detailed_kernel.DS_E1D] = iq0 * (xq - xq1) - se0 * gqd * psi_q0[k]
        x0[k, detailed_kernel.DS_E2D] = id0 * (xl - xd) - se0 * psi_d0[k] + vf0[k]
        x0[k, detailed_kernel.DS_E2Q] = -iq0 * (xl - xq) - se0 * gqd * psi_q0[k]
        pe0[k] = psi_d0[k] * iq0 + psi_q0[k] * id0
    machine_of = {m.gen: k for k, m in enumerate(case.machines)}
    for ex in case.exciters:
        k = machine_of[ex.gen]
        if isinstance(ex, Sexs):
            exc_kind[k] = detailed_kernel.EXC_SEXS
            xp[k, :6] = (ex.ta_s, ex.tb_s, ex.k_pu, ex.te_s, ex.emin_pu, ex.emax_pu)
            _check_limit(case, ex, vf0[k], ex.emin_pu, ex.emax_pu, "EFD", "EMIN, EMAX")
            x0[k, detailed_kernel.DS_LL] = vf0[k] / ex.k_pu
            x0[k, detailed_kernel.DS_VR] = vf0[k]
            vref[k] = vt0[k] + vf0[k] / ex.k_pu
        else:
            exc_kind[k] = detailed_kernel.EXC_IEEEX1
            a_sat, b_sat = ex.saturation
            xp[k, :13] = (ex.tr_s, ex.ka_pu, ex.ta_s, ex.tb_s, ex.tc_s, ex.vrmax_pu, ex.vrmin_pu,
                          ex.ke_pu, ex.te_s, ex.kf_pu, ex.tf1_s, a_sat, b_sat)
            vr0 = (ex.ke_pu + saturation_factor(vf0[k], a_sat, b_sat)) * vf0[k]
            _check_limit(case, ex, vr0, ex.vrmin_pu, ex.vrmax_pu, "VR", "VRMIN, VRMAX")
            x0[k, detailed_kernel.DS_TR] = vt0[k]
            x0[k, detailed_kernel.DS_LL] = vr0 / ex.ka_pu
            x0[k, detailed_kernel.DS_VR] = vr0
            x0[k, detailed_kernel.DS_EFD] = vf0[k]
            x0[k, detailed_kernel.DS_RATE] = vf0[k]
            vref[k] = vt0[k] + vr0 / ex.ka_pu
    for st in case.stabilisers:
        k = machine_of[st.gen]
        label = f"IEEEST at bus {case.bus_numbers[case.gen_bus[st.gen]]}"
        if any((st.a1_s, st.a2_s2, st.a3_s, st.a4_s2, st.a5_s, st.a6_s2)):
            raise CaseDataError(f"{label}: the filter A1..A6 is not simulated (only A1 = ... = "
                                "A6 = 0, a bypassed filter, is)")
        if st.input_code not in (detailed_kernel.PSS_SPEED, detailed_kernel.PSS_POWER,
                                 detailed_kernel.PSS_VOLTAGE):
            raise CaseDataError(f"{label}: input code IC = {st.input_code} is not simulated "
                                "(supported: 1 speed, 3 electrical power, 5 bus voltage)")
        if st.remote_bus >= 0 and st.remote_bus != case.gen_bus[st.gen]:
            raise CaseDataError(f"{label}: a remote bus (IB = "
                                f"{case.bus_numbers[st.remote_bus]}) is not simulated")
        pss_kind[k] = detailed_kernel.PSS_IEEEST
        pp[k] = (st.input_code, st.t1_s, st.t2_s, st.t3_s, st.t4_s, st.t5_s, st.t6_s, st.ks_pu,
                 st.lsmax_pu, st.lsmin_pu, st.vcu_pu, st.vcl_pu)
        sig0[k] = {detailed_kernel.PSS_SPEED: 0.0, detailed_kernel.PSS_POWER: pe0[k],
                   detailed_kernel.PSS_VOLTAGE: vt0[k]}[st.input_code]
        x0[k, detailed_kernel.DS_LL1] = sig0[k]
        x0[k, detailed_kernel.DS_LL2] = sig0[k]
        x0[k, detailed_kernel.DS_WO] = st.ks_pu * sig0[k]
    return DetailedInit(kind, gp, exc_kind, xp, pss_kind, pp, x0, vref, vf0, psi_d0, psi_q0)


def _check_limit(case, ex, value, lo, hi, what, limits):
    if not (lo - 1e-9 <= value <= hi + 1e-9):
        raise CaseDataError(f"{ex.model} at bus {case.bus_numbers[case.gen_bus[ex.gen]]}: "
                            f"initial {what} = {value:.4f} pu is outside [{limits}] = "
                            f"[{lo:.4f}, {hi:.4f}]")


def governor_arrays(case: NetworkCase, mi: MachineInit) -> tuple[np.ndarray, np.ndarray]:
    """(kind (n_machine,), params (n_machine, N_GOV_PAR)) in machine-base per unit.

    Raises :class:`CaseDataError` if the initial mechanical power lies outside the
    governor's limits (VMIN..VMAX for TGOV1, PMIN..PMAX for IEEEG1).
    """
    nm = len(case.machines)
    kind = np.zeros(nm, dtype=np.int64)
    par = np.zeros((nm, N_GOV_PAR))
    for gov in case.governors:
        m = case.machine_of_gen(gov.gen)
        pm0 = mi.pm0_pu_mach[m]
        label = f"{gov.model} at bus {case.bus_numbers[case.gen_bus[gov.gen]]}"
        if gov.model == "TGOV1":
            kind[m] = GOV_TGOV1
            par[m, :7] = gov.params
            if not (gov.params[TG_VMIN] - 1e-9 <= pm0 <= gov.params[TG_VMAX] + 1e-9):
                raise CaseDataError(f"{label}: initial mechanical power {pm0:.4f} pu (machine "
                                    f"base) is outside [VMIN, VMAX] = [{gov.params[TG_VMIN]}, "
                                    f"{gov.params[TG_VMAX]}]")
        else:
            kind[m] = GOV_IEEEG1
            (k_, t1, t2, t3, uo, uc, pmax, pmin, t4, k1, k2, t5, k3, k4, t6, k5, k6, t7, k7,
             k8) = gov.params
            par[m, :12] = (k_, t1, t2, t3, uo, uc, pmax, pmin, t4, t5, t6, t7)
            ks = np.array([k1, k2, k3, k4, k5, k6, k7, k8])
            par[m, IG_KN:IG_KN + 8] = ks / ks.sum()
            if not (pmin - 1e-9 <= pm0 <= pmax + 1e-9):
                raise CaseDataError(f"{label}: initial mechanical power {pm0:.4f} pu is outside "
                                    f"[PMIN, PMAX] = [{pmin}, {pmax}]")
    return kind, par
