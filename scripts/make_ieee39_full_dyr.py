"""Write ``src/dcffr/cases/ieee39/ieee39_full.dyr`` from ANDES's ``ieee39_full`` case, and
``ieee39_sexs_ieeeg1.dyr`` (the same GENROU data with SEXS exciters and IEEEG1 governors).

The machine (GENROU), exciter (IEEEX1), stabiliser (IEEEST) and governor (TGOV1N) sheets of
``andes/cases/ieee39/ieee39_full.xlsx`` are written as PSS/E DYR records for the units of the
bundled RAW file, per unit on the RAW's MBASE. Where the sheet's rating ``Sn`` differs from
the RAW's ``MBASE`` (only the unit at bus 30: 1040 vs 275 MVA) the per-unit parameters are
rebased exactly, keeping every physical quantity (ohms, MW·s, MW/Hz, MW) unchanged, with
``k = MBASE_raw / Sn_andes``:

* reactances (Xd, Xq, X'd, X'q, X''d, Xl) and the droop R:        x_raw = x_andes · k
  (an impedance in ohms is x · Vb² / S; R is pu speed per pu power: R_raw = R_andes · k);
* inertia H, damping D, turbine damping Dt, valve limits VMAX, VMIN: v_raw = v_andes / k
  (H = kinetic energy / S; power quantities in pu of S);
* IEEEST gain KS when its input is a power (MODE 3 electrical power, 4 accelerating power,
  both pu on MBASE in ANDES and PSS/E): KS_raw = KS_andes · k (same output for the same MW);
* time constants, saturation factors and the exciter data (pu of the field-voltage base,
  which does not depend on MBASE) unchanged.

ANDES's M is 2H: H = M / 2. Models that differ: the sheet's TGOV1N (``pref`` added after the
droop gain) is written as PSS/E TGOV1 (identical dynamics for a constant reference, no AGC
here); IEEEX1's SWITCH, absent from the sheet, is written as 0 (PSS/E does not use it).
Where the RAW's dispatch puts a unit below its governor's VMIN (only the slack unit at bus 39:
41 MW against 0.1 pu x 1199 MVA), VMIN is set to 0 so that the governor can initialise.
Dropped: ``BusFreq`` (used by IEEEST only in MODE 2, the sheet uses MODE 3), ``ACEc`` (an
area-control-error meter without an AGC) and the disabled ``Toggler`` (u = 0). Details:
``src/dcffr/cases/ieee39/SOURCE.md``. Run with an environment that has ANDES::

    /work/andes-venv/bin/python scripts/make_ieee39_full_dyr.py
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CASE = ROOT / "src" / "dcffr" / "cases" / "ieee39"
RAW = CASE / "ieee39.raw"
OUT = CASE / "ieee39_full.dyr"
OUT_SEXS = CASE / "ieee39_sexs_ieeeg1.dyr"
#: the second file's exciter, the same for every unit: TA/TB, TB [s], K, TE [s], EMIN, EMAX
#: (a fast static exciter with transient gain K·TA/TB = 10; EMAX above every unit's initial
#: field voltage, at most 4.4 pu at bus 31)
SEXS = (0.1, 10.0, 100.0, 0.1, 0.0, 6.0)
#: the second file's governor, the same for every unit, as in tests/data/andes/ieee39_ieeeg1.dyr:
#: JBUS M K T1 T2 T3 UO UC PMAX PMIN T4 K1 K2 T5 K3 K4 T6 K5 K6 T7 K7 K8 (rate limits wide open:
#: ANDES applies UO/UC on the system base)
IEEEG1 = (0, 0, 20, 1.0, 1.0, 0.1, 10.0, -10.0, 1.1, 0.0, 0.4, 0.5, 0, 8.0, 0.5, 0, 0.5, 0, 0,
          0.05, 0, 0)

GENROU_ORDER = ("Td10", "Td20", "Tq10", "Tq20", "H", "D", "xd", "xq", "xd1", "xq1", "xd2",
                "xl", "S10", "S12")
IEEEX1_ORDER = ("TR", "KA", "TA", "TB", "TC", "VRMAX", "VRMIN", "KE", "TE", "KF1", "TF1",
                "SWITCH", "E1", "SE1", "E2", "SE2")
IEEEST_ORDER = ("MODE", "BUSR", "A1", "A2", "A3", "A4", "A5", "A6", "T1", "T2", "T3", "T4",
                "T5", "T6", "KS", "LSMAX", "LSMIN", "VCU", "VCL")
TGOV1_ORDER = ("R", "T1", "VMAX", "VMIN", "T2", "T3", "Dt")


def fmt(v) -> str:
    """Shortest text that reads back as the same double (exact rebase, no rounding)."""
    v = float(v)
    return str(int(v)) if v.is_integer() else repr(v)


def record(bus: int, model: str, values, per_line: int = 8) -> str:
    vals = [fmt(v) for v in values]
    lines = [" ".join(vals[i:i + per_line]) for i in range(0, len(vals), per_line)]
    return f"{bus} '{model}' 1  " + "\n      ".join(lines) + " /"


def raw_units() -> tuple[dict[int, float], dict[int, float]]:
    """MBASE [MVA] and power-flow output [MW] of every generator of the RAW file (ANDES)."""
    import andes
    ss = andes.load(str(RAW), no_output=True, default_config=True)
    ss.PFlow.run()
    mbase, p_mw = {}, {}
    for mdl in (ss.PV, ss.Slack):
        mbase.update({int(b): float(s) for b, s in zip(mdl.bus.v, mdl.Sn.v)})
        p_mw.update({int(b): float(p) * ss.config.mva for b, p in zip(mdl.bus.v, mdl.p.v)})
    return mbase, p_mw


def main() -> int:
    try:
        import andes
        import pandas as pd
    except ImportError:
        print("needs ANDES (pip install andes) and pandas", file=sys.stderr)
        return 1
    andes.config_logger(stream_level=40)
    sheets = pd.read_excel(andes.get_case("ieee39/ieee39_full.xlsx"), sheet_name=None)
    mbase, p_mw = raw_units()
    gen = sheets["GENROU"].set_index("idx")
    exc = sheets["IEEEX1"].set_index("syn")
    pss = sheets["IEEEST"].set_index("avr")
    gov = sheets["TGOV1N"].set_index("syn")
    if (sheets["IEEEST"]["MODE"] == 2).any():
        raise SystemExit("IEEEST MODE 2 (bus frequency) would need the BusFreq sheet")
    out, out_sexs = [], []
    rebased, lowered = [], []
    for idx, g in gen.iterrows():
        bus = int(g["bus"])
        k = mbase[bus] / float(g["Sn"])
        if k != 1.0:
            rebased.append(f"bus {bus}: Sn {g['Sn']} MVA -> MBASE {mbase[bus]} MVA, k = {k:.6g}")
        m = dict(g)
        m["H"] = float(g["M"]) / 2.0 / k
        m["D"] = float(g["D"]) / k
        for x in ("xd", "xq", "xd1", "xq1", "xd2", "xl"):
            m[x] = float(g[x]) * k
        if float(g["xq2"]) != float(g["xd2"]):
            raise SystemExit(f"GENROU {idx}: xq2 != xd2, PSS/E GENROU has one X''")
        out.append(record(bus, "GENROU", [m[c] for c in GENROU_ORDER], per_line=7))
        out_sexs += [out[-1], record(bus, "SEXS", SEXS), record(bus, "IEEEG1", IEEEG1, 11)]
        e = dict(exc.loc[idx])
        e["SWITCH"] = 0
        out.append(record(bus, "IEEEX1", [e[c] for c in IEEEX1_ORDER]))
        s = dict(pss.loc[e["idx"]])
        if s["MODE"] in (3, 4):
            s["KS"] = float(s["KS"]) * k
        s["BUSR"] = 0 if pd.isna(s["busr"]) else int(s["busr"])
        out.append(record(bus, "IEEEST", [s[c] for c in IEEEST_ORDER], per_line=10))
        t = dict(gov.loc[idx])
        t["R"] = float(t["R"]) * k
        for c in ("VMAX", "VMIN", "Dt"):
            t[c] = float(t[c]) / k
        if p_mw[bus] < t["VMIN"] * mbase[bus]:
            # the sheet's VMIN is above the unit's output in the RAW's dispatch (the slack at
            # bus 39 makes 41 MW there, 574 MW in the sheet's own power flow); ANDES and the
            # project both refuse to initialise a governor outside its limits
            lowered.append(f"bus {bus}: VMIN {t['VMIN']:g} -> 0 (output {p_mw[bus]:.1f} MW < "
                           f"VMIN x MBASE = {t['VMIN'] * mbase[bus]:.1f} MW)")
            t["VMIN"] = 0.0
        out.append(record(bus, "TGOV1", [t[c] for c in TGOV1_ORDER]))
    OUT.write_text("\n".join(out) + "\n")
    OUT_SEXS.write_text("\n".join(out_sexs) + "\n")
    print(f"wrote {OUT} ({len(gen)} units); rebased: {'; '.join(rebased) or 'none'}; "
          f"TGOV1 VMIN lowered: {'; '.join(lowered) or 'none'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
