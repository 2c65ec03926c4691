"""Strict readers for PSS/E v33 RAW (power-flow data) and DYR (dynamic data) files.

Why a parser of our own: ANDES' reader (``andes.io.psse``) is bound to an ANDES ``System``
and ANDES is only a test-time peer here; ``grg-pssedata`` (last release 2020) reads RAW but
not DYR and is not maintained. Both are lenient (unknown models are logged and skipped).
For a frequency study a silently dropped record changes the answer, so this reader is strict:
every record it cannot represent raises :class:`CaseFormatError` naming the file and the line.

What is read (PSS/E v33 field order, program operation manual, "Power Flow Raw Data File")

* case identification (``IC, SBASE, REV, XFRRAT, NXFRAT, BASFRQ``); ``REV`` must be 33;
* buses (isolated buses, IDE 4, are dropped; an in-service element there raises), loads (``PL, QL, IP, IQ, YP, YQ``), fixed shunts, generators (incl. ``ZSORCE`` =
  ``ZR + jZX`` on ``MBASE``), non-transformer branches, two-winding transformers
  (``CW`` 1–3, ``CZ`` 1–2, ``CM`` 1), switched shunts (held at ``BINIT``);
* area, zone, owner, inter-area transfer and multi-section-line records are checked for
  shape and otherwise ignored (they do not change the electrical network);
* two-terminal / VSC / multi-terminal DC lines, FACTS devices, GNE devices, induction
  machines and three-winding transformers are *unsupported*: a non-empty section raises.

DYR: ``GENCLS``, ``GENROU`` (machines), ``IEEEX1``, ``SEXS`` (exciters), ``IEEEST``
(stabiliser), ``TGOV1``, ``IEEEG1`` (governors) records (``BUS 'MODEL' ID p1 p2 ... /``, records
may span lines), each with its PSS/E parameter list (:data:`DYR_MODELS`) and range checks
(:func:`_check_dyr_record`). Any other model name raises. Formats and conventions:
``docs/machines.md``.

All returned values are in the file's own units (MW, Mvar, kV, per unit on the stated
bases); conversion to a common base is done in :mod:`dcffr.network.case`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence


class CaseFormatError(ValueError):
    """A malformed or unsupported record in a PSS/E file.

    ``str(err)`` reads ``"<file>:<line>: <message>"``; the parts are kept in ``path``,
    ``line`` (1-based, ``None`` if the problem is not tied to one line) and ``reason``.
    """

    def __init__(self, path: str | os.PathLike, line: int | None, reason: str):
        self.path = str(path)
        self.line = line
        self.reason = reason
        where = f"{self.path}:{line}" if line is not None else self.path
        super().__init__(f"{where}: {reason}")


# ---------------------------------------------------------------------------------------
# records (file units)
# ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class RawBus:
    number: int
    name: str
    base_kv: float
    ide: int               #: 1 load bus, 2 generator bus, 3 swing bus, 4 isolated (dropped)
    area: int
    zone: int
    owner: int
    vm_pu: float
    va_deg: float
    line: int              #: line number in the RAW file


@dataclass(frozen=True)
class RawLoad:
    bus: int
    id: str
    status: int
    pl_mw: float           #: constant-power active load [MW]
    ql_mvar: float         #: constant-power reactive load [Mvar]
    ip_mw: float           #: constant-current active load [MW at 1 pu V]
    iq_mvar: float         #: constant-current reactive load [Mvar at 1 pu V]
    yp_mw: float           #: constant-admittance active load [MW at 1 pu V]
    yq_mvar: float         #: constant-admittance reactive load [Mvar at 1 pu V], < 0 inductive
    line: int


@dataclass(frozen=True)
class RawFixedShunt:
    bus: int
    id: str
    status: int
    gl_mw: float           #: [MW at 1 pu V]
    bl_mvar: float         #: [Mvar at 1 pu V], > 0 capacitive
    line: int


@dataclass(frozen=True)
class RawGenerator:
    bus: int
    id: str
    pg_mw: float
    qg_mvar: float
    qt_mvar: float
    qb_mvar: float
    vs_pu: float
    ireg: int
    mbase_mva: float
    zr_pu: float           #: ZSORCE real part [pu on MBASE]
    zx_pu: float           #: ZSORCE imaginary part [pu on MBASE]
    rt_pu: float
    xt_pu: float
    gtap: float
    status: int
    pt_mw: float
    pb_mw: float
    wmod: int
    line: int


@dataclass(frozen=True)
class RawBranch:
    from_bus: int
    to_bus: int
    ckt: str
    r_pu: float
    x_pu: float
    b_pu: float            #: total line charging [pu on SBASE]
    gi_pu: float
    bi_pu: float
    gj_pu: float
    bj_pu: float
    status: int
    line: int


@dataclass(frozen=True)
class RawTransformer:
    """Two-winding transformer; impedances already on system base and bus-base kV."""

    from_bus: int
    to_bus: int
    ckt: str
    status: int
    r_pu: float            #: on SBASE (CZ converted)
    x_pu: float
    mag_g_pu: float        #: magnetising admittance at the winding-1 bus, on SBASE
    mag_b_pu: float
    tap_ratio: float       #: off-nominal turns ratio t (winding 1 / winding 2), bus-base pu
    shift_deg: float       #: phase shift of winding 1 [deg]
    line: int


@dataclass(frozen=True)
class RawSwitchedShunt:
    bus: int
    status: int
    binit_mvar: float      #: initial susceptance [Mvar at 1 pu V]; held constant
    line: int


@dataclass(frozen=True)
class RawCase:
    """Everything read from a RAW file that affects the electrical network."""

    path: str
    base_mva: float
    frequency_hz: float
    title: tuple[str, str]
    buses: tuple[RawBus, ...]
    loads: tuple[RawLoad, ...]
    fixed_shunts: tuple[RawFixedShunt, ...]
    generators: tuple[RawGenerator, ...]
    branches: tuple[RawBranch, ...]
    transformers: tuple[RawTransformer, ...]
    switched_shunts: tuple[RawSwitchedShunt, ...]


# ---------------------------------------------------------------------------------------
# tokenising
# ---------------------------------------------------------------------------------------

def _strip_comment(text: str) -> str:
    """Drop a trailing ``/ comment`` that is not inside a quoted string."""
    in_quote = False
    for i, ch in enumerate(text):
        if ch == "'":
            in_quote = not in_quote
        elif ch == "/" and not in_quote:
            return text[:i]
    return text


def _split_fields(text: str, path, lineno) -> list[str]:
    """Comma-separated fields; quoted strings keep commas, blanks stay as ``''``."""
    fields, cur, in_quote = [], [], False
    for ch in text:
        if ch == "'":
            in_quote = not in_quote
            cur.append(ch)
        elif ch == "," and not in_quote:
            fields.append("".join(cur).strip())
            cur = []
        else:
            cur.append(ch)
    if in_quote:
        raise CaseFormatError(path, lineno, "unterminated quoted string")
    fields.append("".join(cur).strip())
    if len(fields) == 1 and fields[0] == "":
        return []
    return fields


_INT, _FLOAT, _STR = "int", "float", "str"


def _convert(token: str, kind: str, name: str, path, lineno):
    try:
        if kind == _STR:
            t = token.strip()
            if len(t) >= 2 and t[0] == "'" and t[-1] == "'":
                t = t[1:-1]
            return t.strip()
        if kind == _INT:
            value = float(token)
            if not value.is_integer():
                raise ValueError
            return int(value)
        value = float(token)
        if not math.isfinite(value):
            raise ValueError
        return value
    except ValueError:
        raise CaseFormatError(path, lineno, f"field {name} = {token!r} is not a valid "
                              f"{'integer' if kind == _INT else 'number'}") from None


_MISSING = object()


def _parse_record(fields: Sequence[str], spec, what: str, path, lineno) -> dict:
    """Map fields onto ``spec`` = [(name, kind, default or _MISSING)]; blank -> default."""
    if len(fields) > len(spec):
        raise CaseFormatError(path, lineno, f"{what} record has {len(fields)} fields, at most "
                              f"{len(spec)} are defined in PSS/E v33")
    out = {}
    for i, (name, kind, default) in enumerate(spec):
        token = fields[i] if i < len(fields) else ""
        if token == "" or token == "''" and kind != _STR:
            if default is _MISSING:
                raise CaseFormatError(path, lineno, f"{what} record: required field {name} "
                                      f"(field {i + 1}) is missing")
            out[name] = default
        else:
            out[name] = _convert(token, kind, name, path, lineno)
    return out


M = _MISSING
_BUS = [("I", _INT, M), ("NAME", _STR, ""), ("BASKV", _FLOAT, 0.0), ("IDE", _INT, 1),
        ("AREA", _INT, 1), ("ZONE", _INT, 1), ("OWNER", _INT, 1), ("VM", _FLOAT, 1.0),
        ("VA", _FLOAT, 0.0), ("NVHI", _FLOAT, 1.1), ("NVLO", _FLOAT, 0.9), ("EVHI", _FLOAT, 1.1),
        ("EVLO", _FLOAT, 0.9)]
_LOAD = [("I", _INT, M), ("ID", _STR, "1"), ("STATUS", _INT, 1), ("AREA", _INT, 1),
         ("ZONE", _INT, 1), ("PL", _FLOAT, 0.0), ("QL", _FLOAT, 0.0), ("IP", _FLOAT, 0.0),
         ("IQ", _FLOAT, 0.0), ("YP", _FLOAT, 0.0), ("YQ", _FLOAT, 0.0), ("OWNER", _INT, 1),
         ("SCALE", _INT, 1), ("INTRPT", _INT, 0)]
_FSHUNT = [("I", _INT, M), ("ID", _STR, "1"), ("STATUS", _INT, 1), ("GL", _FLOAT, 0.0),
           ("BL", _FLOAT, 0.0)]
_GEN = ([("I", _INT, M), ("ID", _STR, "1"), ("PG", _FLOAT, 0.0), ("QG", _FLOAT, 0.0),
         ("QT", _FLOAT, 9999.0), ("QB", _FLOAT, -9999.0), ("VS", _FLOAT, 1.0), ("IREG", _INT, 0),
         ("MBASE", _FLOAT, M), ("ZR", _FLOAT, 0.0), ("ZX", _FLOAT, 1.0), ("RT", _FLOAT, 0.0),
         ("XT", _FLOAT, 0.0), ("GTAP", _FLOAT, 1.0), ("STAT", _INT, 1), ("RMPCT", _FLOAT, 100.0),
         ("PT", _FLOAT, 9999.0), ("PB", _FLOAT, -9999.0)]
        + [(f"{k}{n}", _INT if k == "O" else _FLOAT, 1 if k == "O" else 1.0)
           for n in range(1, 5) for k in ("O", "F")]
        + [("WMOD", _INT, 0), ("WPF", _FLOAT, 1.0)])
_BRANCH = ([("I", _INT, M), ("J", _INT, M), ("CKT", _STR, "1"), ("R", _FLOAT, 0.0),
            ("X", _FLOAT, M), ("B", _FLOAT, 0.0), ("RATEA", _FLOAT, 0.0), ("RATEB", _FLOAT, 0.0),
            ("RATEC", _FLOAT, 0.0), ("GI", _FLOAT, 0.0), ("BI", _FLOAT, 0.0), ("GJ", _FLOAT, 0.0),
            ("BJ", _FLOAT, 0.0), ("ST", _INT, 1), ("MET", _INT, 1), ("LEN", _FLOAT, 0.0)]
           + [(f"{k}{n}", _INT if k == "O" else _FLOAT, 1 if k == "O" else 1.0)
              for n in range(1, 5) for k in ("O", "F")])
_XF1 = ([("I", _INT, M), ("J", _INT, M), ("K", _INT, 0), ("CKT", _STR, "1"), ("CW", _INT, 1),
         ("CZ", _INT, 1), ("CM", _INT, 1), ("MAG1", _FLOAT, 0.0), ("MAG2", _FLOAT, 0.0),
         ("NMETR", _INT, 2), ("NAME", _STR, ""), ("STAT", _INT, 1)]
        + [(f"{k}{n}", _INT if k == "O" else _FLOAT, 1 if k == "O" else 1.0)
           for n in range(1, 5) for k in ("O", "F")]
        + [("VECGRP", _STR, "")])
_XF2 = [("R1-2", _FLOAT, 0.0), ("X1-2", _FLOAT, M), ("SBASE1-2", _FLOAT, M)]
_XF3 = [("WINDV1", _FLOAT, 1.0), ("NOMV1", _FLOAT, 0.0), ("ANG1", _FLOAT, 0.0),
        ("RATA1", _FLOAT, 0.0), ("RATB1", _FLOAT, 0.0), ("RATC1", _FLOAT, 0.0),
        ("COD1", _INT, 0), ("CONT1", _INT, 0), ("RMA1", _FLOAT, 1.1), ("RMI1", _FLOAT, 0.9),
        ("VMA1", _FLOAT, 1.1), ("VMI1", _FLOAT, 0.9), ("NTP1", _INT, 33), ("TAB1", _INT, 0),
        ("CR1", _FLOAT, 0.0), ("CX1", _FLOAT, 0.0), ("CNXA1", _FLOAT, 0.0)]
_XF4 = [("WINDV2", _FLOAT, 1.0), ("NOMV2", _FLOAT, 0.0)]
_SWSHUNT = ([("I", _INT, M), ("MODSW", _INT, 1), ("ADJM", _INT, 0), ("STAT", _INT, 1),
             ("VSWHI", _FLOAT, 1.0), ("VSWLO", _FLOAT, 1.0), ("SWREM", _INT, 0),
             ("RMPCT", _FLOAT, 100.0), ("RMIDNT", _STR, ""), ("BINIT", _FLOAT, 0.0)]
            + [(f"{k}{n}", _INT if k == "N" else _FLOAT, 0 if k == "N" else 0.0)
               for n in range(1, 9) for k in ("N", "B")])
del M

# v33 section order after the bus data; value: (name, supported?)
_SECTIONS_V33 = ("bus", "load", "fixed shunt", "generator", "branch", "transformer", "area",
                 "two-terminal dc", "vsc dc", "impedance correction", "multi-terminal dc",
                 "multi-section line", "zone", "inter-area transfer", "owner", "facts",
                 "switched shunt", "gne", "induction machine")
_IGNORED = {"area", "zone", "owner", "inter-area transfer", "multi-section line",
            "impedance correction"}
_UNSUPPORTED = {"two-terminal dc", "vsc dc", "multi-terminal dc", "facts", "gne",
                "induction machine"}


def _logical_lines(path) -> list[tuple[int, str]]:
    try:
        text = Path(path).read_text(encoding="utf-8", errors="strict")
    except UnicodeDecodeError:
        text = Path(path).read_text(encoding="latin-1")
    except OSError as exc:
        raise CaseFormatError(path, None, f"cannot read file: {exc.strerror or exc}") from None
    return [(i + 1, ln.rstrip("\r\n")) for i, ln in enumerate(text.splitlines())]


def _is_terminator(body: str) -> bool:
    f = body.strip().split(",")[0].strip()
    return f == "0"


def read_raw(path: str | os.PathLike) -> RawCase:
    """Read a PSS/E v33 RAW file (see the module docstring for what is supported).

    Raises :class:`CaseFormatError` (file:line) for malformed or unsupported records, an
    unknown version, a missing ``Q`` record or a reference to an undefined bus.
    """
    lines = _logical_lines(path)
    if len(lines) < 3:
        raise CaseFormatError(path, len(lines) or None, "a RAW file needs three header lines")
    ln0, head = lines[0]
    hf = _split_fields(_strip_comment(head), path, ln0)
    h = _parse_record(hf, [("IC", _INT, 0), ("SBASE", _FLOAT, 100.0), ("REV", _INT, 33),
                           ("XFRRAT", _FLOAT, 0.0), ("NXFRAT", _FLOAT, 0.0),
                           ("BASFRQ", _FLOAT, 60.0)], "case identification", path, ln0)
    if h["IC"] != 0:
        raise CaseFormatError(path, ln0, f"IC = {h['IC']}: only a base case (IC = 0) is supported")
    if h["REV"] != 33:
        raise CaseFormatError(path, ln0, f"REV = {h['REV']}: only PSS/E version 33 is supported")
    if h["SBASE"] <= 0:
        raise CaseFormatError(path, ln0, f"SBASE = {h['SBASE']}: must be > 0 MVA")
    if h["BASFRQ"] <= 0:
        raise CaseFormatError(path, ln0, f"BASFRQ = {h['BASFRQ']}: must be > 0 Hz")
    sbase = h["SBASE"]
    title = (lines[1][1].strip(), lines[2][1].strip())

    out = {k: [] for k in _SECTIONS_V33}
    section = 0
    i = 3
    saw_q = False
    while i < len(lines):
        lineno, raw = lines[i]
        body = _strip_comment(raw)
        if body.strip() == "":
            i += 1
            continue
        if body.strip().upper().startswith("Q") and body.strip().upper() == "Q":
            saw_q = True
            break
        if section >= len(_SECTIONS_V33):
            raise CaseFormatError(path, lineno, "data after the last v33 section "
                                  "(expected the end-of-data record 'Q')")
        name = _SECTIONS_V33[section]
        if _is_terminator(body):
            section += 1
            i += 1
            continue
        if name in _UNSUPPORTED:
            raise CaseFormatError(path, lineno, f"unsupported {name} data: this reader "
                                  "handles AC networks only (remove the record or the device)")
        if name == "transformer":
            rec_lines = []
            f1 = _split_fields(body, path, lineno)
            r1 = _parse_record(f1, _XF1, "transformer (line 1)", path, lineno)
            if r1["K"] != 0:
                raise CaseFormatError(path, lineno, f"three-winding transformer "
                                      f"{r1['I']}-{r1['J']}-{r1['K']} is not supported")
            for k, spec in enumerate((_XF2, _XF3, _XF4), start=2):
                if i + k - 1 >= len(lines):
                    raise CaseFormatError(path, lineno, f"transformer record is truncated "
                                          f"(line {k} of 4 is missing)")
                lk, rawk = lines[i + k - 1]
                fk = _split_fields(_strip_comment(rawk), path, lk)
                rec_lines.append((lk, _parse_record(fk, spec, f"transformer (line {k})", path, lk)))
            out[name].append((lineno, r1, rec_lines))
            i += 4
            continue
        if name == "impedance correction":
            i += 1          # table rows only matter if a transformer uses TAB1 (checked below)
            out[name].append((lineno, None))
            continue
        fields = _split_fields(body, path, lineno)
        if name in _IGNORED:
            if not fields:
                raise CaseFormatError(path, lineno, f"empty {name} record")
            i += 1
            continue
        spec = {"bus": _BUS, "load": _LOAD, "fixed shunt": _FSHUNT, "generator": _GEN,
                "branch": _BRANCH, "switched shunt": _SWSHUNT}[name]
        out[name].append((lineno, _parse_record(fields, spec, name, path, lineno)))
        i += 1
    if not saw_q:
        raise CaseFormatError(path, lines[-1][0], "end-of-data record 'Q' not found (file "
                              "truncated, or a section terminator '0 /' is missing)")

    # ---- build typed records with cross checks ----------------------------------------
    buses: dict[int, RawBus] = {}
    for ln, r in out["bus"]:
        if r["I"] <= 0 or r["I"] > 999997:
            raise CaseFormatError(path, ln, f"bus number I = {r['I']}: must be in [1, 999997]")
        if r["I"] in buses:
            raise CaseFormatError(path, ln, f"bus {r['I']} defined twice (first on line "
                                  f"{buses[r['I']].line})")
        if r["IDE"] not in (1, 2, 3, 4):
            raise CaseFormatError(path, ln, f"bus {r['I']}: IDE = {r['IDE']} is not a bus type "
                                  "(1 load, 2 generator, 3 swing, 4 isolated)")
        if r["BASKV"] <= 0:
            raise CaseFormatError(path, ln, f"bus {r['I']}: BASKV = {r['BASKV']} must be > 0 kV")
        if r["VM"] <= 0:
            raise CaseFormatError(path, ln, f"bus {r['I']}: VM = {r['VM']} must be > 0 pu")
        buses[r["I"]] = RawBus(r["I"], r["NAME"], r["BASKV"], r["IDE"], r["AREA"], r["ZONE"],
                               r["OWNER"], r["VM"], r["VA"], ln)
    if not buses:
        raise CaseFormatError(path, None, "no bus records")
    if sum(1 for b in buses.values() if b.ide == 3) != 1:
        raise CaseFormatError(path, None, "exactly one swing bus (IDE = 3) is required, found "
                              f"{sum(1 for b in buses.values() if b.ide == 3)}")

    def need_bus(num, ln, what):
        if abs(num) not in buses:
            raise CaseFormatError(path, ln, f"{what} refers to bus {num}, which is not defined")
        return abs(num)

    loads = []
    for ln, r in out["load"]:
        loads.append(RawLoad(need_bus(r["I"], ln, "load"), r["ID"], r["STATUS"], r["PL"],
                             r["QL"], r["IP"], r["IQ"], r["YP"], r["YQ"], ln))
    fshunts = []
    for ln, r in out["fixed shunt"]:
        fshunts.append(RawFixedShunt(need_bus(r["I"], ln, "fixed shunt"), r["ID"], r["STATUS"],
                                     r["GL"], r["BL"], ln))
    gens = []
    seen = {}
    for ln, r in out["generator"]:
        b = need_bus(r["I"], ln, "generator")
        key = (b, r["ID"])
        if key in seen:
            raise CaseFormatError(path, ln, f"generator {b} '{r['ID']}' defined twice (first on "
                                  f"line {seen[key]})")
        seen[key] = ln
        if r["MBASE"] <= 0:
            raise CaseFormatError(path, ln, f"generator {b} '{r['ID']}': MBASE = {r['MBASE']} "
                                  "must be > 0 MVA")
        if r["IREG"] not in (0, b):
            raise CaseFormatError(path, ln, f"generator {b} '{r['ID']}': remote voltage "
                                  f"regulation (IREG = {r['IREG']}) is not supported")
        if r["VS"] <= 0:
            raise CaseFormatError(path, ln, f"generator {b} '{r['ID']}': VS = {r['VS']} must be > 0")
        if r["GTAP"] != 1.0 or r["RT"] != 0.0 or r["XT"] != 0.0:
            raise CaseFormatError(path, ln, f"generator {b} '{r['ID']}': a step-up transformer "
                                  "modelled inside the generator record (RT, XT, GTAP) is not "
                                  "supported; model it as a transformer branch")
        gens.append(RawGenerator(b, r["ID"], r["PG"], r["QG"], r["QT"], r["QB"], r["VS"],
                                 r["IREG"], r["MBASE"], r["ZR"], r["ZX"], r["RT"], r["XT"],
                                 r["GTAP"], r["STAT"], r["PT"], r["PB"], r["WMOD"], ln))
    branches = []
    for ln, r in out["branch"]:
        i_, j_ = need_bus(r["I"], ln, "branch"), need_bus(r["J"], ln, "branch")
        if i_ == j_:
            raise CaseFormatError(path, ln, f"branch {r['I']}-{r['J']} connects a bus to itself")
        if r["R"] == 0.0 and r["X"] == 0.0:
            raise CaseFormatError(path, ln, f"branch {i_}-{j_} '{r['CKT']}': zero impedance "
                                  "(R = X = 0) branches are not supported")
        branches.append(RawBranch(i_, j_, r["CKT"], r["R"], r["X"], r["B"], r["GI"], r["BI"],
                                  r["GJ"], r["BJ"], r["ST"], ln))
    xfs = []
    for ln, r1, rest in out["transformer"]:
        (l2, r2), (l3, r3), (l4, r4) = rest
        i_, j_ = need_bus(r1["I"], ln, "transformer"), need_bus(r1["J"], ln, "transformer")
        kv_i, kv_j = buses[i_].base_kv, buses[j_].base_kv
        if r3["TAB1"] != 0:
            raise CaseFormatError(path, l3, f"transformer {i_}-{j_}: impedance correction table "
                                  f"TAB1 = {r3['TAB1']} is not supported")
        # off-nominal turns ratio
        w1, w2 = r3["WINDV1"], r4["WINDV2"]
        nom1 = r3["NOMV1"] or kv_i
        nom2 = r4["NOMV2"] or kv_j
        if r1["CW"] == 1:
            t1, t2 = w1, w2
        elif r1["CW"] == 2:
            t1, t2 = w1 / kv_i, w2 / kv_j
        elif r1["CW"] == 3:
            t1, t2 = w1 * nom1 / kv_i, w2 * nom2 / kv_j
        else:
            raise CaseFormatError(path, ln, f"transformer {i_}-{j_}: CW = {r1['CW']} must be 1, 2 or 3")
        if t1 <= 0 or t2 <= 0:
            raise CaseFormatError(path, l3, f"transformer {i_}-{j_}: winding voltages "
                                  f"WINDV1 = {w1}, WINDV2 = {w2} must be > 0")
        # impedance on system base
        rr, xx, sb12 = r2["R1-2"], r2["X1-2"], r2["SBASE1-2"]
        if r1["CZ"] == 1:
            pass
        elif r1["CZ"] == 2:
            if sb12 <= 0:
                raise CaseFormatError(path, l2, f"transformer {i_}-{j_}: SBASE1-2 = {sb12} must be > 0")
            scale = (sbase / sb12) * (nom1 / kv_i) ** 2
            rr, xx = rr * scale, xx * scale
        else:
            raise CaseFormatError(path, ln, f"transformer {i_}-{j_}: CZ = {r1['CZ']} is not "
                                  "supported (1: system base, 2: winding base)")
        # two ideal transformers t1, t2 around the series impedance are folded into one
        # ratio t = t1/t2 on the winding-1 side with the impedance scaled by t2**2
        rr, xx = rr * t2 ** 2, xx * t2 ** 2
        if rr == 0.0 and xx == 0.0:
            raise CaseFormatError(path, l2, f"transformer {i_}-{j_}: zero impedance")
        if r1["CM"] != 1:
            raise CaseFormatError(path, ln, f"transformer {i_}-{j_}: CM = {r1['CM']} is not "
                                  "supported (1: magnetising admittance in pu on system base)")
        xfs.append(RawTransformer(i_, j_, r1["CKT"], r1["STAT"], rr, xx, r1["MAG1"], r1["MAG2"],
                                  t1 / t2, r3["ANG1"], ln))
    swsh = []
    for ln, r in out["switched shunt"]:
        swsh.append(RawSwitchedShunt(need_bus(r["I"], ln, "switched shunt"), r["STAT"],
                                     r["BINIT"], ln))
    isolated = {n for n, b in buses.items() if b.ide == 4}
    if isolated:
        for what, recs, on in (("load", loads, lambda r: r.status == 1),
                               ("fixed shunt", fshunts, lambda r: r.status == 1),
                               ("generator", gens, lambda r: r.status == 1),
                               ("switched shunt", swsh, lambda r: r.status == 1)):
            for r in recs:
                if r.bus in isolated and on(r):
                    raise CaseFormatError(path, r.line, f"in-service {what} at isolated bus "
                                          f"{r.bus} (IDE = 4)")
        for what, recs in (("branch", branches), ("transformer", xfs)):
            for r in recs:
                if (r.from_bus in isolated or r.to_bus in isolated) and r.status == 1:
                    raise CaseFormatError(path, r.line, f"in-service {what} {r.from_bus}-"
                                          f"{r.to_bus} connects isolated bus (IDE = 4)")
    return RawCase(str(path), sbase, h["BASFRQ"], title, tuple(buses.values()), tuple(loads),
                   tuple(fshunts), tuple(gens), tuple(branches), tuple(xfs), tuple(swsh))


# ---------------------------------------------------------------------------------------
# DYR
# ---------------------------------------------------------------------------------------

#: parameter names per supported DYR model (after ``BUS 'MODEL' ID``), PSS/E order
#: (program operation manual / model library; the meaning and unit of each field is given in
#: the dataclasses of :mod:`dcffr.network.case` and in ``docs/machines.md``)
DYR_MODELS: dict[str, tuple[str, ...]] = {
    "GENCLS": ("H", "D"),
    "GENROU": ("Td0p", "Td0pp", "Tq0p", "Tq0pp", "H", "D", "Xd", "Xq", "Xdp", "Xqp", "Xdpp",
               "Xl", "S10", "S12"),
    "IEEEX1": ("TR", "KA", "TA", "TB", "TC", "VRMAX", "VRMIN", "KE", "TE", "KF", "TF1",
               "SWITCH", "E1", "SE1", "E2", "SE2"),
    "SEXS": ("TA/TB", "TB", "K", "TE", "EMIN", "EMAX"),
    "IEEEST": ("IC", "IB", "A1", "A2", "A3", "A4", "A5", "A6", "T1", "T2", "T3", "T4", "T5",
               "T6", "KS", "LSMAX", "LSMIN", "VCU", "VCL"),
    "TGOV1": ("R", "T1", "VMAX", "VMIN", "T2", "T3", "Dt"),
    "IEEEG1": ("JBUS", "M", "K", "T1", "T2", "T3", "UO", "UC", "PMAX", "PMIN", "T4", "K1", "K2",
               "T5", "K3", "K4", "T6", "K5", "K6", "T7", "K7", "K8"),
}
#: fields that are not real numbers: integer codes and a machine identifier
_DYR_KINDS = {("IEEEST", "IC"): _INT, ("IEEEST", "IB"): _INT, ("IEEEG1", "M"): _STR}
MACHINE_MODELS = ("GENCLS", "GENROU")
EXCITER_MODELS = ("IEEEX1", "SEXS")
STABILISER_MODELS = ("IEEEST",)
GOVERNOR_MODELS = ("TGOV1", "IEEEG1")
_DYR_CLASS = {**{m: "machine" for m in MACHINE_MODELS}, **{m: "exciter" for m in EXCITER_MODELS},
              **{m: "stabiliser" for m in STABILISER_MODELS},
              **{m: "governor" for m in GOVERNOR_MODELS}}


@dataclass(frozen=True)
class DyrRecord:
    model: str
    bus: int
    id: str
    params: dict = field(hash=False)
    line: int

    @property
    def label(self) -> str:
        """``"<MODEL> at bus <bus> '<id>'"``, the prefix of every message about the record."""
        return f"{self.model} at bus {self.bus} '{self.id}'"


@dataclass(frozen=True)
class DyrData:
    path: str
    records: tuple[DyrRecord, ...]

    def machines(self) -> tuple[DyrRecord, ...]:
        return tuple(r for r in self.records if r.model in MACHINE_MODELS)

    def exciters(self) -> tuple[DyrRecord, ...]:
        return tuple(r for r in self.records if r.model in EXCITER_MODELS)

    def stabilisers(self) -> tuple[DyrRecord, ...]:
        return tuple(r for r in self.records if r.model in STABILISER_MODELS)

    def governors(self) -> tuple[DyrRecord, ...]:
        return tuple(r for r in self.records if r.model in GOVERNOR_MODELS)


def _check_saturation(bad, x1: tuple, s1: tuple, x2: tuple, s2: tuple) -> None:
    """Two-point quadratic saturation data, each argument ``(name, value)``: none (both
    factors 0) or a rising curve.

    The quadratic ``S(x) = B (x - A)^2 / x`` passes through ``(x1, s1)`` and ``(x2, s2)`` with
    ``A < x1`` only if ``0 < x1 s1 < x2 s2``. ``s1 = 0 < s2`` is refused: the quadratic would
    start at ``x1`` while ANDES reads it as "no saturation" (its ``B`` is 0 when ``s1 = 0``).
    """
    (nx1, vx1), (ns1, vs1), (nx2, vx2), (ns2, vs2) = x1, s1, x2, s2
    if vs1 == 0.0 and vs2 == 0.0:
        return
    if vs1 <= 0.0 or vs2 <= 0.0:
        bad(f"{ns1} = {vs1}, {ns2} = {vs2}: give both saturation factors > 0, or both = 0 "
            "(no saturation)")
    if not 0.0 < vx1 < vx2:
        bad(f"saturation points {nx1} = {vx1}, {nx2} = {vx2} must satisfy 0 < {nx1} < {nx2}")
    if not vx1 * vs1 < vx2 * vs2:
        bad(f"{ns1} = {vs1}, {ns2} = {vs2} at {nx1} = {vx1}, {nx2} = {vx2}: the quadratic "
            f"saturation B (x - A)^2 / x needs {nx1}*{ns1} < {nx2}*{ns2}")


def _check_dyr_record(rec: DyrRecord, path) -> None:
    """Range checks that need no RAW data (the RAW cross-checks are in
    :func:`dcffr.network.case.build_case`). Raises :class:`CaseFormatError` at the record's
    line naming the field, its value and the valid range."""
    p, m = rec.params, rec.model

    def bad(msg):
        raise CaseFormatError(path, rec.line, f"{rec.label}: {msg}")

    def positive(*names, unit=" s"):
        for n in names:
            if not p[n] > 0:
                bad(f"{n} = {p[n]} must be > 0{unit}")

    def non_negative(*names, unit=" s"):
        for n in names:
            if not p[n] >= 0:
                bad(f"{n} = {p[n]} must be >= 0{unit}")

    def below(lo, hi, strict=True):
        if not (p[lo] < p[hi] if strict else p[lo] <= p[hi]):
            bad(f"{lo} = {p[lo]} must be {'<' if strict else '<='} {hi} = {p[hi]}")

    def lead_lag(lead, lag):
        # (1 + s lead) / (1 + s lag): a lead without a lag is an improper transfer function
        if p[lag] == 0 and p[lead] > 0:
            bad(f"{lead} = {p[lead]} with {lag} = 0: (1 + s{lead})/(1 + s{lag}) is improper; "
                f"{lag} must be > 0 s when {lead} > 0 (both 0 bypasses the block)")

    if m in MACHINE_MODELS:
        positive("H")
    if m == "GENROU":
        positive("Td0p", "Td0pp", "Tq0p", "Tq0pp")
        below("Td0pp", "Td0p")
        below("Tq0pp", "Tq0p")
        non_negative("D", unit=" pu")
        positive("Xdpp", unit=" pu")
        non_negative("Xl", unit=" pu")
        for lo, hi in (("Xdpp", "Xdp"), ("Xdp", "Xd"), ("Xdpp", "Xqp"), ("Xqp", "Xq")):
            below(lo, hi, strict=False)
        below("Xl", "Xdp")          # (X''d - Xl)/(X'd - Xl) and its q-axis twin are used
        below("Xl", "Xqp")
        _check_saturation(bad, ("x1", 1.0), ("S10", p["S10"]), ("x2", 1.2), ("S12", p["S12"]))
    elif m == "IEEEX1":
        non_negative("TR", "TB", "TC")
        positive("KA", unit="")
        positive("TA", "TE", "TF1")
        non_negative("KF", unit="")
        lead_lag("TC", "TB")
        below("VRMIN", "VRMAX")
        if p["SWITCH"] not in (0.0, 1.0):
            bad(f"SWITCH = {p['SWITCH']} must be 0 or 1 (it is not used: PSS/E does not "
                "implement it)")
        _check_saturation(bad, ("E1", p["E1"]), ("SE1", p["SE1"]), ("E2", p["E2"]),
                          ("SE2", p["SE2"]))
    elif m == "SEXS":
        non_negative("TA/TB", unit="")
        positive("TB")
        positive("K", unit=" pu")
        non_negative("TE")
        below("EMIN", "EMAX")
    elif m == "IEEEST":
        if p["IC"] not in range(1, 7):
            bad(f"IC = {p['IC']} must be an input signal code 1..6 (1 speed, 2 bus frequency, "
                "3 electrical power, 4 accelerating power, 5 bus voltage, 6 dV/dt)")
        if p["IB"] < 0:
            bad(f"IB = {p['IB']} must be a bus number, or 0 for the unit's own terminal")
        non_negative("A1", "A3", "A5", unit=" s")
        non_negative("A2", "A4", "A6", unit=" s^2")
        order = lambda a, b: 2 if p[b] > 0 else (1 if p[a] > 0 else 0)  # noqa: E731
        if order("A5", "A6") > order("A1", "A2") + order("A3", "A4"):
            bad(f"filter (1 + A5 s + A6 s^2)/((1 + A1 s + A2 s^2)(1 + A3 s + A4 s^2)) with "
                f"A1..A6 = {tuple(p[f'A{k}'] for k in range(1, 7))} is improper")
        non_negative("T1", "T2", "T3", "T4", "T5")
        lead_lag("T1", "T2")
        lead_lag("T3", "T4")
        positive("T6")
        below("LSMIN", "LSMAX")
        non_negative("VCU", "VCL", unit=" pu (0: no cutoff)")
        if p["VCU"] > 0 and p["VCL"] > 0:
            below("VCL", "VCU")
    elif m == "TGOV1":
        positive("R", unit="")
        positive("T3")
        non_negative("T1", "T2")
        below("VMIN", "VMAX", strict=False)
    elif m == "IEEEG1":
        if int(p["JBUS"]) != 0:
            bad(f"a cross-compound unit (second machine JBUS = {int(p['JBUS'])}) is not "
                "supported")
        positive("T3")
        non_negative("T1", "T2", "T4", "T5", "T6", "T7")
        if sum(p[f"K{i}"] for i in range(1, 9)) <= 0:
            bad("K1..K8 sum to <= 0")
        if p["UC"] > 0 or p["UO"] < 0:
            bad(f"need UC <= 0 <= UO (UC = {p['UC']}, UO = {p['UO']})")


def _dyr_tokens(text: str) -> list[str]:
    """Whitespace/comma separated tokens; a quoted string is one token."""
    toks, cur, in_quote = [], [], False
    for ch in text:
        if ch == "'":
            in_quote = not in_quote
            cur.append(ch)
        elif (ch.isspace() or ch == ",") and not in_quote:
            if cur:
                toks.append("".join(cur))
                cur = []
        else:
            cur.append(ch)
    if cur:
        toks.append("".join(cur))
    return toks


def read_dyr(path: str | os.PathLike) -> DyrData:
    """Read a DYR file with GENCLS, GENROU, IEEEX1, SEXS, IEEEST, TGOV1 and IEEEG1 records.

    Raises :class:`CaseFormatError` (file:line of the record's first line) for an unknown
    model, a wrong number of parameters, a non-numeric value, a parameter out of its range
    (see :func:`_check_dyr_record`), a record without its closing ``/`` or a duplicate
    (model class, bus, id).
    """
    lines = _logical_lines(path)
    records: list[DyrRecord] = []
    pending: list[str] = []
    start = None
    seen: dict = {}
    for lineno, raw in lines:
        text = raw
        if not text.strip() and not pending:
            continue
        if start is None:
            start = lineno
        in_quote, cut = False, None
        for k, ch in enumerate(text):
            if ch == "'":
                in_quote = not in_quote
            elif ch == "/" and not in_quote:
                cut = k
                break
        if cut is None:
            pending.append(text)
            continue
        pending.append(text[:cut])
        toks = _dyr_tokens(" ".join(pending))
        ln = start
        pending, start = [], None
        if not toks:
            continue
        if len(toks) < 3:
            raise CaseFormatError(path, ln, "DYR record needs at least BUS 'MODEL' ID")
        bus = _convert(toks[0], _INT, "BUS", path, ln)
        model = _convert(toks[1], _STR, "MODEL", path, ln).upper()
        if not (toks[1].startswith("'") and toks[1].endswith("'")):
            raise CaseFormatError(path, ln, f"model name {toks[1]!r} must be quoted, e.g. 'GENCLS'")
        if model not in DYR_MODELS:
            raise CaseFormatError(path, ln, f"unsupported dynamic model '{model}' at bus {bus} "
                                  f"(supported: {', '.join(DYR_MODELS)})")
        ident = _convert(toks[2], _STR, "ID", path, ln)
        names = DYR_MODELS[model]
        vals = toks[3:]
        if len(vals) != len(names):
            raise CaseFormatError(path, ln, f"{model} at bus {bus} id '{ident}': expected "
                                  f"{len(names)} parameters ({' '.join(names)}), got {len(vals)}")
        params = {name: _convert(tok, _DYR_KINDS.get((model, name), _FLOAT), name, path, ln)
                  for name, tok in zip(names, vals)}
        cls = _DYR_CLASS[model]
        key = (cls, bus, ident)
        if key in seen:
            raise CaseFormatError(path, ln, f"second {cls} record for generator {bus} '{ident}' "
                                  f"(first on line {seen[key]})")
        seen[key] = ln
        rec = DyrRecord(model, bus, ident, params, ln)
        _check_dyr_record(rec, path)
        records.append(rec)
    if pending and " ".join(pending).strip():
        raise CaseFormatError(path, start, "DYR record is not terminated by '/'")
    return DyrData(str(path), tuple(records))

