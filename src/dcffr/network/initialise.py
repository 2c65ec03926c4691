"""Dynamic initialisation from the power flow: classical machines and governors."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..kernels.common import GOV_IEEEG1, GOV_TGOV1, IG_KN, N_GOV_PAR, TG_VMAX, TG_VMIN
from .case import CaseDataError, NetworkCase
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
    """E' = V + (ra + jX'd)·I with I = conj(S/V) from the power flow (ANDES GENCLS init).

    Raises :class:`CaseDataError` for a case loaded with ``detailed_machines=True``: the
    network kernel does not simulate GENROU, exciters or stabilisers yet.
    """
    if case.genrou or case.exciters or case.stabilisers:
        raise CaseDataError(f"case {case.name!r} has detailed machine data (GENROU, exciters, "
                            "stabilisers) that the network kernel does not simulate yet; load "
                            "it with genrou_as_classical=True")
    nm = len(case.machines)
    e = np.zeros(nm); d = np.zeros(nm); pm = np.zeros(nm); yn = np.zeros(nm, complex)
    pt = np.zeros(nm); qt = np.zeros(nm)
    v = pf.bus_voltage()
    for k, m in enumerate(case.machines):
        g = m.gen
        sn = case.gen_mbase_mva[g]
        z_sys = complex(m.ra_pu, m.xdp_pu) * case.base_mva / sn
        s = complex(pf.gen_p_pu[g], pf.gen_q_pu[g])
        vt = v[case.gen_bus[g]]
        i = np.conj(s / vt)
        ee = vt + z_sys * i
        e[k] = abs(ee); d[k] = np.angle(ee)
        pm[k] = (s.real + z_sys.real * abs(i) ** 2) * case.base_mva / sn
        yn[k] = 1.0 / z_sys
        pt[k] = s.real; qt[k] = s.imag
    # keep delta in the same branch as the terminal angle (no 2*pi jump)
    for k, m in enumerate(case.machines):
        th = pf.va_rad[case.gen_bus[m.gen]]
        d[k] = th + np.angle(np.exp(1j * (d[k] - th)))
    return MachineInit(e, d, pm, yn, pt, qt)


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
