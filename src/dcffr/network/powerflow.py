"""AC power flow of a network case.

Newton–Raphson in polar coordinates on the full Ybus. One swing bus (angle from the RAW
file, |V| = the swing generator's VS); every other bus with an in-service generator is
PV (|V| = VS); generator reactive limits are **not** enforced (as ANDES' default).
Loads are ZIP: ``P(V) = PL + IP·V + YP·V²``, ``Q(V) = QL + IQ·V − YQ·V²`` [MW, Mvar].
Switched shunts are held at BINIT.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .case import CaseDataError, NetworkCase, bus_load_zip
from .kron import ybus


@dataclass(frozen=True)
class PowerFlowResult:
    vm_pu: np.ndarray
    va_rad: np.ndarray
    gen_p_pu: np.ndarray         #: per in-service generator [pu]
    gen_q_pu: np.ndarray
    load_p_pu: np.ndarray        #: per bus, at the solved voltage
    load_q_pu: np.ndarray
    iterations: int
    max_mismatch_pu: float
    q_limits_enforced: bool = False

    def bus_voltage(self) -> np.ndarray:
        return self.vm_pu * np.exp(1j * self.va_rad)


def solve_power_flow(case: NetworkCase, *, tol_pu: float = 1e-12, max_iter: int = 30,
                     flat_start: bool = False) -> PowerFlowResult:
    """AC power flow by Newton–Raphson (polar, dense Jacobian); reactive limits not enforced.

    Raises :class:`CaseDataError` if it does not converge to ``tol_pu`` in ``max_iter``.
    """
    n = case.n_bus
    Y = ybus(case)
    zip_ = bus_load_zip(case)
    slack = case.slack
    pv_set = {}
    for g in range(len(case.gen_bus)):
        b = int(case.gen_bus[g])
        vs = float(case.gen_vs_pu[g])
        if b in pv_set and abs(pv_set[b] - vs) > 1e-9:
            raise CaseDataError(f"bus {case.bus_numbers[b]}: generators with different VS "
                                f"({pv_set[b]} and {vs}) regulate the same bus")
        pv_set[b] = vs
    is_pv = np.zeros(n, dtype=bool)
    for b in pv_set:
        if b != slack:
            is_pv[b] = True
    pg_bus = np.zeros(n)
    np.add.at(pg_bus, case.gen_bus, case.gen_pg_pu)
    vm = np.ones(n) if flat_start else case.bus_vm_raw.astype(float).copy()
    va = np.zeros(n) if flat_start else case.bus_va_raw_rad.astype(float).copy()
    for b, vs in pv_set.items():
        vm[b] = vs
    va[slack] = case.bus_va_raw_rad[slack]
    pvq = [i for i in range(n) if i != slack]          # angle unknowns
    pq = [i for i in range(n) if i != slack and not is_pv[i]]  # magnitude unknowns
    npv = len(pvq)

    def mismatch(vm, va):
        v = vm * np.exp(1j * va)
        i = Y @ v
        s = v * np.conj(i)
        pl = zip_[:, 0] + zip_[:, 1] * vm + zip_[:, 2] * vm ** 2
        ql = zip_[:, 3] + zip_[:, 4] * vm + zip_[:, 5] * vm ** 2
        dp = s.real - (pg_bus - pl)
        dq = s.imag + ql          # generator Q is free at PV / slack buses
        return v, i, s, dp, dq, pl, ql

    it = 0
    while True:
        v, i, s, dp, dq, pl, ql = mismatch(vm, va)
        f = np.concatenate([dp[pvq], dq[pq]])
        err = float(np.max(np.abs(f))) if len(f) else 0.0
        if err < tol_pu:
            break
        if it >= max_iter or not np.isfinite(err):
            raise CaseDataError(f"power flow of case {case.name!r} did not converge: max "
                                f"mismatch {err:.3g} pu after {it} iterations")
        # MATPOWER dSbus/dV
        vn = v / vm
        ds_dva = 1j * np.diag(v) @ np.conj(np.diag(i) - Y @ np.diag(v))
        ds_dvm = np.diag(v) @ np.conj(Y @ np.diag(vn)) + np.conj(np.diag(i)) @ np.diag(vn)
        dpl = zip_[:, 1] + 2 * zip_[:, 2] * vm
        dql = zip_[:, 4] + 2 * zip_[:, 5] * vm
        jp = np.hstack([ds_dva.real[np.ix_(pvq, pvq)],
                        (ds_dvm.real + np.diag(dpl))[np.ix_(pvq, pq)]])
        jq = np.hstack([ds_dva.imag[np.ix_(pq, pvq)],
                        (ds_dvm.imag + np.diag(dql))[np.ix_(pq, pq)]])
        try:
            dx = np.linalg.solve(np.vstack([jp, jq]), -f)
        except np.linalg.LinAlgError:
            raise CaseDataError(f"power flow of case {case.name!r}: singular Jacobian after {it} "
                                "iterations (a bus or island without a path to the swing bus, "
                                "or a voltage collapse)") from None
        va[pvq] += dx[:npv]
        vm[pq] += dx[npv:]
        it += 1
    # generator dispatch: P as scheduled (swing takes the balance), Q of each bus shared
    # in proportion to MBASE
    s_gen_bus = s + (pl + 1j * ql)
    gp = case.gen_pg_pu.copy()
    gq = np.zeros(len(case.gen_bus))
    for b in set(int(x) for x in case.gen_bus):
        gs = [g for g in range(len(case.gen_bus)) if case.gen_bus[g] == b]
        w = case.gen_mbase_mva[gs] / case.gen_mbase_mva[gs].sum()
        gq[gs] = s_gen_bus[b].imag * w
        if b == slack:
            gp[gs] = s_gen_bus[b].real * w
    return PowerFlowResult(vm, va, gp, gq, pl, ql, it, err)
