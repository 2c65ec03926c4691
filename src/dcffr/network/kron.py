"""Admittance matrices of the network and their Kron reduction to the retained nodes [pu]."""

from __future__ import annotations

from typing import TYPE_CHECKING, Iterable

import numpy as np

from .case import CaseDataError, NetworkCase

if TYPE_CHECKING:
    from .initialise import MachineInit


def branch_admittances(case: NetworkCase, k: int) -> tuple[complex, complex, complex, complex]:
    """(Y_ff, Y_ft, Y_tf, Y_tt) of branch ``k`` (π model, tap at the from end)."""
    y = 1.0 / case.br_z_pu[k]
    t = case.br_tap[k]
    yff = (y + case.br_ysh_from_pu[k]) / (abs(t) ** 2)
    return yff, -y / np.conj(t), -y / t, y + case.br_ysh_to_pu[k]


def ybus(case: NetworkCase, tripped_branches: Iterable[int] = ()) -> np.ndarray:
    """Dense bus admittance matrix [pu] (branches, shunts; no loads or machines)."""
    n = case.n_bus
    y = np.zeros((n, n), dtype=np.complex128)
    off = set(int(k) for k in tripped_branches)
    for k in range(len(case.br_from)):
        if case.br_status[k] != 1 or k in off:
            continue
        f, t = case.br_from[k], case.br_to[k]
        yff, yft, ytf, ytt = branch_admittances(case, k)
        y[f, f] += yff; y[f, t] += yft; y[t, f] += ytf; y[t, t] += ytt
    y[np.arange(n), np.arange(n)] += case.shunt_pu
    return y


def machine_norton_ybus(case: NetworkCase, mi: MachineInit, tripped_machines=(),
                        tripped_branches=()) -> np.ndarray:
    """Admittance matrix of buses + machine internal nodes (n_bus + n_machine square).

    Internal node ``n_bus + m`` connects to machine ``m``'s terminal through 1/(ra + jX'd);
    a tripped machine is disconnected.
    """
    n = case.n_bus
    nm = len(case.machines)
    y = np.zeros((n + nm, n + nm), dtype=np.complex128)
    y[:n, :n] = ybus(case, tripped_branches)
    off = set(int(k) for k in tripped_machines)
    for k, m in enumerate(case.machines):
        if k in off:
            continue
        b = int(case.gen_bus[m.gen])
        yn = mi.y_norton_pu[k]
        y[b, b] += yn; y[n + k, n + k] += yn
        y[b, n + k] -= yn; y[n + k, b] -= yn
    return y


def kron_reduce(y_full: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Eliminate every node not in ``keep`` (no current injection there)."""
    keep = np.asarray(keep, dtype=np.int64)
    mask = np.ones(y_full.shape[0], dtype=bool)
    mask[keep] = False
    elim = np.nonzero(mask)[0]
    ykk = y_full[np.ix_(keep, keep)]
    if len(elim) == 0:
        return ykk.copy()
    yee = y_full[np.ix_(elim, elim)]
    yke = y_full[np.ix_(keep, elim)]
    yek = y_full[np.ix_(elim, keep)]
    try:
        return ykk - yke @ np.linalg.solve(yee, yek)
    except np.linalg.LinAlgError:
        raise CaseDataError("the network has an island without a retained bus (singular "
                            "admittance matrix in the Kron reduction)") from None
