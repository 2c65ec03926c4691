"""Multi-machine network model: case data, Ybus, AC power flow and dynamic initialisation.

Physics and data only (no time stepping): the compiled simulator is
:mod:`dcffr.kernels.network`, the public entry point :func:`dcffr.network.simulate_network`.
Equations, conventions and decisions: ``docs/network.md``.

Per-unit conventions
    Network quantities are per unit on the case base ``base_mva`` (100 MVA for IEEE 39) and
    the bus base voltages; machine and governor parameters are per unit on the unit's
    ``MBASE`` (PSS/E convention), converted where the two meet.

Power flow
    Newton–Raphson in polar coordinates on the full Ybus. One swing bus (angle from the RAW
    file, |V| = the swing generator's VS); every other bus with an in-service generator is
    PV (|V| = VS); generator reactive limits are **not** enforced (as ANDES' default).
    Loads are ZIP: ``P(V) = PL + IP·V + YP·V²``, ``Q(V) = QL + IQ·V − YQ·V²`` [MW, Mvar].
    Switched shunts are held at BINIT.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Iterable

import numpy as np

from ..io.psse import CaseFormatError, DyrData, RawCase, read_dyr, read_raw


class CaseDataError(ValueError):
    """Case data that parse but cannot be simulated (names the device and the value)."""


LOAD_MODELS = ("constant_power", "constant_current", "constant_impedance")
STATIC_GEN_MODES = ("pv", "constant_pq")
GOV_NONE, GOV_TGOV1, GOV_IEEEG1 = 0, 1, 2
N_GOV_PAR = 24
# TGOV1 parameter slots
TG_R, TG_T1, TG_VMAX, TG_VMIN, TG_T2, TG_T3, TG_DT = range(7)
# IEEEG1 parameter slots (K1n..K8n normalised so that they sum to 1)
IG_K, IG_T1, IG_T2, IG_T3, IG_UO, IG_UC, IG_PMAX, IG_PMIN, IG_T4, IG_T5, IG_T6, IG_T7 = range(12)
IG_KN = 12  # 8 slots: K1n..K8n


@dataclass(frozen=True)
class Machine:
    """Classical synchronous machine (GENCLS, or GENROU reduced to classical)."""

    gen: int                 #: index into the case's generator arrays
    model: str               #: DYR model name it came from
    inertia_h_s: float       #: H on MBASE [s]
    damping_pu: float        #: D on MBASE [pu power / pu speed]
    xdp_pu: float            #: X'd on MBASE [pu] (GENCLS: ZSORCE imaginary part)
    ra_pu: float             #: armature resistance on MBASE [pu] (ZSORCE real part)


@dataclass(frozen=True)
class Governor:
    gen: int
    model: str               #: "TGOV1" or "IEEEG1"
    params: tuple            #: DYR parameters in PSS/E order (machine base)


@dataclass(frozen=True)
class NetworkCase:
    """An electrical network with its dynamic data (file units converted to pu)."""

    name: str
    base_mva: float
    f0_hz: float
    bus_numbers: np.ndarray      #: PSS/E bus numbers, (n_bus,)
    bus_names: tuple
    bus_type: np.ndarray         #: RAW IDE (1, 2, 3)
    bus_vm_raw: np.ndarray       #: RAW VM [pu] (only a starting point)
    bus_va_raw_rad: np.ndarray   #: RAW VA [rad]
    slack: int                   #: bus index of the swing bus
    shunt_pu: np.ndarray         #: fixed + switched (BINIT) shunt admittance per bus, complex
    br_from: np.ndarray
    br_to: np.ndarray
    br_z_pu: np.ndarray          #: series impedance, complex
    br_ysh_from_pu: np.ndarray   #: shunt admittance at the from end (B/2 + GI + jBI, magnetising)
    br_ysh_to_pu: np.ndarray
    br_tap: np.ndarray           #: complex off-nominal ratio t·e^{jφ} at the from end (1 for lines)
    br_status: np.ndarray        #: 1 in service
    br_label: tuple              #: "I-J 'CKT'"
    load_bus: np.ndarray         #: bus index per in-service load
    load_zip_pu: np.ndarray      #: (n_load, 6): PL, IP, YP, QL, IQ, -YQ  [pu on base_mva]
    gen_bus: np.ndarray          #: bus index per in-service generator
    gen_id: tuple
    gen_pg_pu: np.ndarray
    gen_qg_pu: np.ndarray
    gen_vs_pu: np.ndarray
    gen_mbase_mva: np.ndarray
    gen_zsorce_pu: np.ndarray    #: ZR + jZX on MBASE
    gen_pmax_pu: np.ndarray
    machines: tuple              #: Machine records
    governors: tuple             #: Governor records
    notes: tuple = ()            #: decisions taken while loading (skipped records, ...)
    source: tuple = ()           #: file paths

    # ---- lookups ------------------------------------------------------------------------
    @property
    def n_bus(self) -> int:
        return len(self.bus_numbers)

    def bus_index(self, bus: int) -> int:
        """Index of PSS/E bus number ``bus``; raises ``ValueError`` naming the valid buses."""
        hit = np.nonzero(self.bus_numbers == int(bus))[0]
        if len(hit) == 0:
            raise ValueError(f"bus = {bus!r}: not a bus of case {self.name!r} (valid: "
                             f"{int(self.bus_numbers.min())}..{int(self.bus_numbers.max())}, "
                             f"{self.n_bus} buses)")
        return int(hit[0])

    def generator_index(self, bus: int, gen_id: str | None = None) -> int:
        """Index of the in-service generator at PSS/E bus ``bus`` (``gen_id`` if several)."""
        b = self.bus_index(bus)
        cand = [g for g in range(len(self.gen_bus)) if self.gen_bus[g] == b]
        if gen_id is not None:
            cand = [g for g in cand if self.gen_id[g] == str(gen_id).strip()]
        if not cand:
            raise ValueError(f"bus = {bus}, id = {gen_id!r}: no in-service generator there "
                             f"(generators at buses {sorted(set(int(self.bus_numbers[i]) for i in self.gen_bus))})")
        if len(cand) > 1:
            raise ValueError(f"bus = {bus}: {len(cand)} generators, give id (one of "
                             f"{[self.gen_id[g] for g in cand]})")
        return cand[0]

    def machine_of_gen(self, g: int) -> int:
        """Machine index of generator ``g`` or -1 if it has no dynamic record."""
        for m, mach in enumerate(self.machines):
            if mach.gen == g:
                return m
        return -1

    def branch_index(self, from_bus: int, to_bus: int, ckt: str | None = None) -> int:
        a, b = self.bus_index(from_bus), self.bus_index(to_bus)
        cand = [k for k in range(len(self.br_from))
                if {int(self.br_from[k]), int(self.br_to[k])} == {a, b}]
        if ckt is not None:
            cand = [k for k in cand if self.br_label[k].endswith(f"'{str(ckt).strip()}'")]
        if not cand:
            raise ValueError(f"branch {from_bus}-{to_bus} (ckt {ckt!r}): not in case {self.name!r}")
        if len(cand) > 1:
            raise ValueError(f"branch {from_bus}-{to_bus}: {len(cand)} circuits, give ckt")
        return cand[0]


# ---------------------------------------------------------------------------------------
# loading
# ---------------------------------------------------------------------------------------

def _bundled(name: str) -> Path:
    return Path(str(resources.files("dcffr").joinpath("cases", "ieee39", name)))


def ieee39_paths() -> tuple[Path, Path]:
    """Paths of the bundled IEEE 39-bus RAW and classical DYR files."""
    return _bundled("ieee39.raw"), _bundled("ieee39_classical.dyr")


def load_ieee39(**kwargs) -> NetworkCase:
    """The bundled modified IEEE 39-bus case (10 classical machines + TGOV1, 4 wind units)."""
    raw, dyr = ieee39_paths()
    return load_case(raw, dyr, name="ieee39", **kwargs)


def load_case(raw_path, dyr_path=None, *, name: str | None = None,
              genrou_as_classical: bool = False) -> NetworkCase:
    """Read a PSS/E v33 RAW file and an optional DYR file into a :class:`NetworkCase`.

    ``genrou_as_classical``: GENROU records are represented by a classical machine behind
    their X'd (H, D kept); otherwise a GENROU record raises :class:`CaseDataError`.
    """
    raw = read_raw(raw_path)
    dyr = read_dyr(dyr_path) if dyr_path is not None else DyrData("", ())
    return build_case(raw, dyr, name=name or Path(raw_path).stem,
                      genrou_as_classical=genrou_as_classical)


def build_case(raw: RawCase, dyr: DyrData, *, name: str, genrou_as_classical: bool = False
               ) -> NetworkCase:
    sb = raw.base_mva
    # isolated buses (IDE 4) and the out-of-service devices at them are dropped (the reader
    # has already rejected in-service devices there)
    iso = {b.number for b in raw.buses if b.ide == 4}
    if iso:
        raw = dataclasses.replace(
            raw, buses=tuple(b for b in raw.buses if b.ide != 4),
            loads=tuple(r for r in raw.loads if r.bus not in iso),
            fixed_shunts=tuple(r for r in raw.fixed_shunts if r.bus not in iso),
            switched_shunts=tuple(r for r in raw.switched_shunts if r.bus not in iso),
            branches=tuple(r for r in raw.branches if r.from_bus not in iso and r.to_bus not in iso),
            transformers=tuple(r for r in raw.transformers
                               if r.from_bus not in iso and r.to_bus not in iso))
    nums = np.array([b.number for b in raw.buses], dtype=np.int64)
    index = {int(n): i for i, n in enumerate(nums)}
    nb = len(nums)
    shunt = np.zeros(nb, dtype=np.complex128)
    for s in raw.fixed_shunts:
        if s.status == 1:
            shunt[index[s.bus]] += (s.gl_mw + 1j * s.bl_mvar) / sb
    for s in raw.switched_shunts:
        if s.status == 1:
            shunt[index[s.bus]] += 1j * s.binit_mvar / sb
    bf, bt, bz, ysf, yst, tap, st, lab = [], [], [], [], [], [], [], []
    for br in raw.branches:
        bf.append(index[br.from_bus]); bt.append(index[br.to_bus])
        bz.append(complex(br.r_pu, br.x_pu))
        ysf.append(complex(br.gi_pu, br.b_pu / 2 + br.bi_pu))
        yst.append(complex(br.gj_pu, br.b_pu / 2 + br.bj_pu))
        tap.append(1.0 + 0j); st.append(1 if br.status == 1 else 0)
        lab.append(f"{br.from_bus}-{br.to_bus} '{br.ckt}'")
    for xf in raw.transformers:
        bf.append(index[xf.from_bus]); bt.append(index[xf.to_bus])
        bz.append(complex(xf.r_pu, xf.x_pu))
        ysf.append(complex(xf.mag_g_pu, xf.mag_b_pu)); yst.append(0j)
        tap.append(xf.tap_ratio * np.exp(1j * math.radians(xf.shift_deg)))
        st.append(1 if xf.status == 1 else 0)
        lab.append(f"{xf.from_bus}-{xf.to_bus} '{xf.ckt}'")
    lb, lz = [], []
    for ld in raw.loads:
        if ld.status != 1:
            continue
        lb.append(index[ld.bus])
        lz.append([ld.pl_mw / sb, ld.ip_mw / sb, ld.yp_mw / sb,
                   ld.ql_mvar / sb, ld.iq_mvar / sb, -ld.yq_mvar / sb])
    gens = [g for g in raw.generators if g.status == 1]
    notes = []
    for g in raw.generators:
        if g.status != 1:
            notes.append(f"generator {g.bus} '{g.id}' is out of service (STAT = 0) and ignored")
    gidx = {(g.bus, g.id): k for k, g in enumerate(gens)}
    slack = [i for i, b in enumerate(raw.buses) if b.ide == 3][0]
    if not any(index[g.bus] == slack for g in gens):
        raise CaseFormatError(raw.path, raw.buses[slack].line, f"swing bus {nums[slack]} has no "
                              "in-service generator")
    machines, governors = [], []
    machine_of = {}
    for rec in dyr.machines():
        key = (rec.bus, rec.id)
        if key not in gidx:
            if any(g.bus == rec.bus and g.id == rec.id for g in raw.generators):
                notes.append(f"{rec.model} record for out-of-service generator {rec.bus} "
                             f"'{rec.id}' ignored (DYR line {rec.line})")
                continue
            raise CaseFormatError(dyr.path, rec.line, f"{rec.model} record for generator "
                                  f"{rec.bus} '{rec.id}', which is not in the RAW file")
        g = gens[gidx[key]]
        p = rec.params
        if p["H"] <= 0:
            raise CaseFormatError(dyr.path, rec.line, f"{rec.model} {rec.bus} '{rec.id}': "
                                  f"H = {p['H']} must be > 0 s")
        if rec.model == "GENCLS":
            xdp = g.zx_pu
            if xdp <= 0:
                raise CaseFormatError(raw.path, g.line, f"generator {g.bus} '{g.id}': ZX = "
                                      f"{g.zx_pu} must be > 0 (GENCLS takes X'd from ZSORCE)")
        else:  # GENROU
            if not genrou_as_classical:
                raise CaseDataError(f"{dyr.path}:{rec.line}: GENROU at bus {rec.bus} '{rec.id}': "
                                    "the round-rotor model's dynamics are not implemented; pass "
                                    "genrou_as_classical=True to represent it by a classical "
                                    "machine behind X'd")
            xdp = p["Xdp"]
            if xdp <= 0:
                raise CaseFormatError(dyr.path, rec.line, f"GENROU {rec.bus} '{rec.id}': "
                                      f"Xdp = {xdp} must be > 0")
            notes.append(f"GENROU {rec.bus} '{rec.id}' represented as classical (X'd = {xdp})")
        machine_of[key] = len(machines)
        machines.append(Machine(gidx[key], rec.model, float(p["H"]), float(p["D"]), float(xdp),
                                float(g.zr_pu)))
    for rec in dyr.governors():
        key = (rec.bus, rec.id)
        if key not in machine_of:
            if key in gidx or any(g.bus == rec.bus and g.id == rec.id for g in raw.generators):
                if key not in gidx:
                    notes.append(f"{rec.model} for out-of-service generator {rec.bus} '{rec.id}' ignored")
                    continue
            raise CaseFormatError(dyr.path, rec.line, f"{rec.model} record for generator "
                                  f"{rec.bus} '{rec.id}', which has no machine record")
        p = rec.params
        if rec.model == "TGOV1":
            vals = tuple(float(p[k]) for k in ("R", "T1", "VMAX", "VMIN", "T2", "T3", "Dt"))
            if vals[TG_R] <= 0:
                raise CaseFormatError(dyr.path, rec.line, f"TGOV1 {rec.bus}: R = {vals[0]} must be > 0")
            if vals[TG_T3] <= 0:
                raise CaseFormatError(dyr.path, rec.line, f"TGOV1 {rec.bus}: T3 = {vals[5]} must be > 0 s")
            if vals[TG_T1] < 0 or vals[TG_T2] < 0:
                raise CaseFormatError(dyr.path, rec.line, f"TGOV1 {rec.bus}: T1, T2 must be >= 0 s")
            if vals[TG_VMIN] > vals[TG_VMAX]:
                raise CaseFormatError(dyr.path, rec.line, f"TGOV1 {rec.bus}: VMIN > VMAX")
        else:
            if int(p["JBUS"]) != 0:
                raise CaseFormatError(dyr.path, rec.line, f"IEEEG1 {rec.bus}: a cross-compound "
                                      f"unit (second machine JBUS = {int(p['JBUS'])}) is not supported")
            vals = tuple(float(p[k]) for k in ("K", "T1", "T2", "T3", "UO", "UC", "PMAX", "PMIN",
                                               "T4", "K1", "K2", "T5", "K3", "K4", "T6", "K5",
                                               "K6", "T7", "K7", "K8"))
            if p["T3"] <= 0:
                raise CaseFormatError(dyr.path, rec.line, f"IEEEG1 {rec.bus}: T3 = {p['T3']} must be > 0 s")
            if any(p[k] < 0 for k in ("T1", "T2", "T4", "T5", "T6", "T7")):
                raise CaseFormatError(dyr.path, rec.line, f"IEEEG1 {rec.bus}: time constants must be >= 0 s")
            if sum(p[f"K{i}"] for i in range(1, 9)) <= 0:
                raise CaseFormatError(dyr.path, rec.line, f"IEEEG1 {rec.bus}: K1..K8 sum to <= 0")
            if p["UC"] > 0 or p["UO"] < 0:
                raise CaseFormatError(dyr.path, rec.line, f"IEEEG1 {rec.bus}: need UC <= 0 <= UO")
        governors.append(Governor(machines[machine_of[key]].gen, rec.model, vals))
    return NetworkCase(
        name=name, base_mva=sb, f0_hz=raw.frequency_hz, bus_numbers=nums,
        bus_names=tuple(b.name for b in raw.buses),
        bus_type=np.array([b.ide for b in raw.buses]),
        bus_vm_raw=np.array([b.vm_pu for b in raw.buses]),
        bus_va_raw_rad=np.radians([b.va_deg for b in raw.buses]),
        slack=slack, shunt_pu=shunt,
        br_from=np.array(bf, dtype=np.int64), br_to=np.array(bt, dtype=np.int64),
        br_z_pu=np.array(bz), br_ysh_from_pu=np.array(ysf), br_ysh_to_pu=np.array(yst),
        br_tap=np.array(tap), br_status=np.array(st, dtype=np.int64), br_label=tuple(lab),
        load_bus=np.array(lb, dtype=np.int64), load_zip_pu=np.array(lz).reshape(-1, 6),
        gen_bus=np.array([index[g.bus] for g in gens], dtype=np.int64),
        gen_id=tuple(g.id for g in gens),
        gen_pg_pu=np.array([g.pg_mw / sb for g in gens]),
        gen_qg_pu=np.array([g.qg_mvar / sb for g in gens]),
        gen_vs_pu=np.array([g.vs_pu for g in gens]),
        gen_mbase_mva=np.array([g.mbase_mva for g in gens]),
        gen_zsorce_pu=np.array([complex(g.zr_pu, g.zx_pu) for g in gens]),
        gen_pmax_pu=np.array([g.pt_mw / sb for g in gens]),
        machines=tuple(machines), governors=tuple(governors), notes=tuple(notes),
        source=(raw.path, dyr.path))


# ---------------------------------------------------------------------------------------
# inertia
# ---------------------------------------------------------------------------------------

def system_inertia_h_s(case: NetworkCase) -> float:
    """Rating-weighted inertia ``sum(H_i S_i) / sum(S_i)`` of the synchronous machines [s]."""
    h = np.array([m.inertia_h_s for m in case.machines])
    s = np.array([case.gen_mbase_mva[m.gen] for m in case.machines])
    if len(h) == 0:
        raise CaseDataError(f"case {case.name!r} has no synchronous machines")
    return float((h * s).sum() / s.sum())


def kinetic_energy_mws(case: NetworkCase) -> float:
    """Stored kinetic energy ``sum(H_i S_i)`` at nominal speed [MW·s]."""
    return float(sum(m.inertia_h_s * case.gen_mbase_mva[m.gen] for m in case.machines))


def scale_inertia(case: NetworkCase, inertia_h_s: float) -> NetworkCase:
    """Multiply every machine's H (the bus-39 equivalent included) by one factor so that
    :func:`system_inertia_h_s` equals ``inertia_h_s`` [s]."""
    if not (isinstance(inertia_h_s, (int, float)) and math.isfinite(inertia_h_s)
            and 0.05 <= inertia_h_s <= 100.0):
        raise ValueError(f"inertia_h_s = {inertia_h_s!r}: must be a number in [0.05, 100] s")
    k = float(inertia_h_s) / system_inertia_h_s(case)
    machines = tuple(dataclasses.replace(m, inertia_h_s=m.inertia_h_s * k) for m in case.machines)
    return dataclasses.replace(case, machines=machines,
                               notes=case.notes + (f"machine inertias scaled by {k:.6g} to "
                                                   f"H = {inertia_h_s} s",))


# ---------------------------------------------------------------------------------------
# admittance matrix and power flow
# ---------------------------------------------------------------------------------------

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


def bus_load_zip(case: NetworkCase) -> np.ndarray:
    """Per-bus ZIP load (n_bus, 6): P_p, P_i, P_z, Q_p, Q_i, Q_z [pu]."""
    z = np.zeros((case.n_bus, 6))
    np.add.at(z, case.load_bus, case.load_zip_pu)
    return z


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
        dx = np.linalg.solve(np.vstack([jp, jq]), -f)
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


# ---------------------------------------------------------------------------------------
# dynamic initialisation
# ---------------------------------------------------------------------------------------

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
    """E' = V + (ra + jX'd)·I with I = conj(S/V) from the power flow (ANDES GENCLS init)."""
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
