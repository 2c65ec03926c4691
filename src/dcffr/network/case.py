"""Network case data: buses, branches, loads, generators, machines and governors in per unit.

Built from PSS/E v33 RAW + DYR records (:mod:`dcffr.io.psse`); physics and data only. Network
quantities are per unit on the case base ``base_mva`` (100 MVA for IEEE 39) and the bus base
voltages; machine and governor parameters are per unit on the unit's ``MBASE`` (PSS/E
convention), converted where the two meet. Conventions and decisions: ``docs/network.md``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from ..io.psse import CaseFormatError, DyrData, RawCase, read_dyr, read_raw
from ..kernels.common import TG_R, TG_T1, TG_T2, TG_T3, TG_VMAX, TG_VMIN


class CaseDataError(ValueError):
    """Case data that parse but cannot be simulated (names the device and the value)."""


LOAD_MODELS = ("constant_power", "constant_current", "constant_impedance")
STATIC_GEN_MODES = ("pv", "constant_pq")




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

    def branch_index(self, from_bus: int, to_bus: int, circuit: str | None = None) -> int:
        a, b = self.bus_index(from_bus), self.bus_index(to_bus)
        cand = [k for k in range(len(self.br_from))
                if {int(self.br_from[k]), int(self.br_to[k])} == {a, b}]
        if circuit is not None:
            cand = [k for k in cand if self.br_label[k].endswith(f"'{str(circuit).strip()}'")]
        if not cand:
            raise ValueError(f"branch {from_bus}-{to_bus} (id {circuit!r}): not in case {self.name!r}")
        if len(cand) > 1:
            raise ValueError(f"branch {from_bus}-{to_bus}: {len(cand)} circuits, give id")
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
    islands = islands_without(slack, nb, np.array(bf, dtype=np.int64), np.array(bt, dtype=np.int64),
                              np.array(st, dtype=bool))
    if islands:
        buses = ", ".join(str(int(nums[i])) for i in islands[0])
        raise CaseDataError(f"case {name!r}: buses {buses} form an island that no in-service "
                            f"branch connects to the swing bus {int(nums[slack])} (its power flow "
                            "has no solution); put a branch back in service or mark the buses "
                            "isolated (IDE = 4)" + (f"; {len(islands) - 1} more island(s)"
                                                    if len(islands) > 1 else ""))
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


def islands_without(root: int, n_bus: int, br_from: np.ndarray, br_to: np.ndarray,
                    in_service: np.ndarray) -> list[list[int]]:
    """Groups of bus indices that in-service branches do not connect to bus ``root``, sorted."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    on = np.asarray(in_service, dtype=bool)
    graph = coo_matrix((np.ones(int(on.sum())), (br_from[on], br_to[on])), shape=(n_bus, n_bus))
    _, label = connected_components(graph, directed=False)
    groups: dict[int, list[int]] = {}
    for i, lab in enumerate(label):
        if lab != label[root]:
            groups.setdefault(int(lab), []).append(i)
    return sorted(groups.values())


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


def bus_load_zip(case: NetworkCase) -> np.ndarray:
    """Per-bus ZIP load (n_bus, 6): P_p, P_i, P_z, Q_p, Q_i, Q_z [pu]."""
    z = np.zeros((case.n_bus, 6))
    np.add.at(z, case.load_bus, case.load_zip_pu)
    return z
