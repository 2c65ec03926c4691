"""``dcffr reproduce``: redo the paper's case study and put the paper's claims next to the physics.

Pipeline (one way): shipped paper scenarios (+ variants built from their TOML) → one batched
:func:`dcffr.simulate` call per study → metrics / trajectories → tables (CSV/JSON) and
figures (PNG + the CSV behind each, via :mod:`dcffr.plotting`) → ``report.md`` and a
self-contained ``report.html`` (figures embedded as data URIs, no network access).

Nothing here is tuned to match the paper: the scenarios are the shipped ones, the variants
change one documented parameter at a time, and every verdict is computed.
"""

from __future__ import annotations

import base64
import copy
import dataclasses
import html
import json
import math
import re
import sys
import time
import tomllib
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np
import pandas as pd

from . import __version__
from .io.files import atomic_write_text
from .scenario import Scenario, scenario_from_dict
from .solver import simulate

PAPER_DIR = Path(__file__).parent / "cases" / "paper"
CASES = (1, 2, 3)
CASE_NAMES = {1: "Case 1 (baseline)", 2: "Case 2 (UPS only)", 3: "Case 3 (coordinated)"}
STRATEGY = {1: "none", 2: "ups_only", 3: "coordinated"}
F0_HZ = 60.0

#: Table 3 of the paper (Scenario A, H = 2 s): key, label, unit, decimals, paper value per case
TABLE3_ROWS: tuple[tuple[str, str, str, int, dict[int, float | None]], ...] = (
    ("nadir_hz", "Frequency nadir", "Hz", 3, {1: 59.66, 2: 59.78, 3: 59.85}),
    ("nadir_improvement_hz", "Nadir improvement", "Hz", 3, {1: None, 2: 0.12, 3: 0.19}),
    ("recovery_time_s", "Recovery time", "s", 2, {1: 10.5, 2: 8.4, 3: 6.9}),
    ("energy_delivered_mwh", "Energy delivered", "MWh", 3, {1: None, 2: 0.41, 3: 0.55}),
    ("ups_power_mean_mw", "Average UPS power", "MW", 2, {1: None, 2: 6.8, 3: 7.5}),
    ("task_delay_pct", "Task delay ratio", "%", 2, {1: 0.0, 2: 0.0, 3: 1.8}),
)
TABLE3_DECIMALS = {key: dec for key, _, _, dec, _ in TABLE3_ROWS}

#: the blocks of table3.csv: scenario, H [s], AGC variant
TABLE3_BLOCKS = tuple((s, h, agc) for s in ("a", "b") for h in (2, 4) for agc in (False, True))

#: verdict tolerances (stated in the report)
TOL_HZ = 0.01
TOL_REL = 0.10
TOL_S = 0.05

#: fallback errata table, mirroring docs/model.md §5 (used only if that file is absent)
ERRATA_FALLBACK: tuple[dict[str, str], ...] = (
    {"eq": "1, 3", "paper": "2H dΔf/dt = P_m − P_e − DΔf with Δf in Hz and P in pu",
     "problem": "units: the left side is in Hz, the right in pu",
     "implemented": "2H dω/dt = ΔP_m − ΔP_e − Dω, ω = Δf/f0, powers in pu of base_mw"},
    {"eq": "4", "paper": "τ dP_dc/dt + P_dc = P_dc,0 − K_dc Δf",
     "problem": "sign: for Δf < 0 the draw rises above P_dc,0",
     "implemented": "τ dP_dc/dt + P_dc = P_dc,0 + K_dc Δf"},
    {"eq": "8", "paper": "ΔP_srv = −K_srv Δf",
     "problem": "sign: server power (a consumption in eq. 6) rises on under-frequency",
     "implemented": "ΔP_srv = +K_srv Δf (within the non-critical share)"},
    {"eq": "9", "paper": "ΔP_UPS = K_UPS Δf with P_UPS > 0 = discharge",
     "problem": "sign: the UPS would charge on under-frequency",
     "implemented": "ΔP_UPS = −K_UPS Δf"},
    {"eq": "10", "paper": "dE/dt = −η_dis P_dis + P_ch/η_ch, P_ch negative",
     "problem": "efficiencies inverted; with P_ch < 0 the charge term reduces E",
     "implemented": "dE/dt = −P_dis/η_dis + η_ch·|P_ch|"},
    {"eq": "11", "paper": "ΔP_dc = −K_srv Δf − K_UPS Δf = −K_dc Δf",
     "problem": "follows eqs. 6, 8, 9 and inherits their sign error",
     "implemented": "ΔP_dc = ΔP_srv − ΔP_UPS = +K_dc Δf"},
    {"eq": "12", "paper": "2H dΔf/dt = P_m − P_e + K_dc Δf − DΔf, 'effective damping D + K_dc'",
     "problem": "as written the damping is D − K_dc, contradicting the text; units as eq. 1",
     "implemented": "2H dω/dt = ΔP_m − ΔP_e − (D + K_dc f0/base) ω"},
    {"eq": "5", "paper": "Δf/ΔP = 1/(2Hs + D + K_dc/(1+τs))",
     "problem": "correct form (assumes corrected signs); K_dc must be in pu",
     "implemented": "linear check in tests/test_linear_tf.py"},
    {"eq": "Table 2", "paper": "S_base = 100 MVA", "problem": "inconsistent with H = 2–4 s",
     "implemented": "base_mw = 6100"},
)


# =========================================================================================
# scenarios
# =========================================================================================

def paper_name(scenario: str, case: int, h: int, agc: bool) -> str:
    return f"scenario_{scenario}_case{case}_h{h}{'_agc' if agc else ''}"


def _read_toml(path: Path) -> dict:
    return tomllib.loads(path.read_text())


def _set_path(data: dict, dotted: str, value: Any) -> None:
    """Set ``a.b[0].c`` in nested dicts/lists, creating dicts as needed."""
    parts = re.findall(r"[^.\[\]]+|\[\d+\]", dotted)
    node: Any = data
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        if part.startswith("["):
            idx = int(part[1:-1])
            if last:
                node[idx] = value
            else:
                node = node[idx]
        elif last:
            node[part] = value
        else:
            node = node.setdefault(part, {})


def variant_from(base: str, changes: dict[str, Any], name: str | None = None,
                 directory: Path = PAPER_DIR) -> Scenario:
    """A shipped scenario with some keys changed: ``{"grid.governor[0].t1_s": 0.2, ...}``."""
    data = copy.deepcopy(_read_toml(directory / f"{base}.toml"))
    for key, value in changes.items():
        _set_path(data, key, value)
    label = name or base
    data["name"] = label
    return scenario_from_dict(data, directory, name=label)


def fleet_changes(base_data: dict, n: float) -> dict[str, Any]:
    """N identical copies of the shipped data center lumped at one bus (aggregate model)."""
    dc = base_data["datacenter"]
    return {"datacenter.power_mw": dc["power_mw"] * n,
            "datacenter.it.k_mw_per_hz": dc["it"]["k_mw_per_hz"] * n,
            "datacenter.ups.k_mw_per_hz": dc["ups"]["k_mw_per_hz"] * n,
            "datacenter.ups.energy_mwh": dc["ups"]["energy_mwh"] * n,
            "datacenter.it.catchup_mw": dc["it"].get("catchup_mw", 2.0) * n,
            "datacenter.it.backlog_taper_mwh": dc["it"].get("backlog_taper_mwh", 1e-4) * n}


# =========================================================================================
# small helpers
# =========================================================================================

def _num(v: Any) -> float:
    """float, NaN for None."""
    return float("nan") if v is None else float(v)


def fmt(v: Any, dec: int, signed: bool = False) -> str:
    """Format a number for the report tables ('–' for missing)."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return f"{v:+.{dec}f}" if signed else f"{v:.{dec}f}"


def _close(paper: float, project: float, kind: str) -> bool:
    if not math.isfinite(project):
        return False
    if kind == "hz":
        return abs(project - paper) <= TOL_HZ + 1e-12
    if kind == "s":
        return abs(project - paper) <= max(TOL_S, TOL_REL * abs(paper)) + 1e-12
    return abs(project - paper) <= TOL_REL * abs(paper) + 1e-12


def _integrate_mwh(t_s: np.ndarray, p_mw: np.ndarray, t0: float, t1: float) -> float:
    sel = (t_s >= t0 - 1e-9) & (t_s <= t1 + 1e-9)
    return float(np.trapezoid(p_mw[sel], t_s[sel]) / 3600.0)


# =========================================================================================
# report document: one structure rendered to Markdown and to HTML
# =========================================================================================

@dataclasses.dataclass
class Doc:
    blocks: list[tuple] = dataclasses.field(default_factory=list)

    def h(self, level: int, text: str, anchor: str | None = None) -> None:
        self.blocks.append(("h", level, text, anchor))

    def p(self, text: str) -> None:
        self.blocks.append(("p", text))

    def note(self, text: str) -> None:
        self.blocks.append(("note", text))

    def ul(self, items: Iterable[str]) -> None:
        self.blocks.append(("ul", list(items)))

    def table(self, header: list[str], rows: list[list[str]], table_id: str | None = None,
              row_keys: list[str] | None = None, caption: str | None = None) -> None:
        self.blocks.append(("table", header, rows, table_id, row_keys, caption))

    def figure(self, png: Path, caption: str, data_files: list[str]) -> None:
        self.blocks.append(("fig", png, caption, data_files))

    # -- Markdown --------------------------------------------------------------------
    def markdown(self) -> str:
        out: list[str] = []
        for b in self.blocks:
            kind = b[0]
            if kind == "h":
                out.append(f"{'#' * b[1]} {b[2]}\n")
            elif kind == "p":
                out.append(f"{b[1]}\n")
            elif kind == "note":
                out.append(f"> **Note.** {b[1]}\n")
            elif kind == "ul":
                out.append("\n".join(f"- {item}" for item in b[1]) + "\n")
            elif kind == "table":
                _, header, rows, tid, _, caption = b
                if caption:
                    out.append(f"*{caption}*\n")
                lines = [f"<!-- table:{tid} -->"] if tid else []
                lines.append("| " + " | ".join(header) + " |")
                lines.append("|" + "---|" * len(header))
                for r in rows:
                    lines.append("| " + " | ".join(c.replace("|", "\\|") for c in r) + " |")
                out.append("\n".join(lines) + "\n")
            elif kind == "fig":
                _, png, caption, files = b
                out.append(f"![{caption}]({png.name})\n\n*{caption}* Data: "
                           + ", ".join(f"`{f}`" for f in files) + "\n")
        return "\n".join(out)

    # -- HTML --------------------------------------------------------------------------
    def html(self, title: str) -> str:
        e = html.escape
        body: list[str] = []
        for b in self.blocks:
            kind = b[0]
            if kind == "h":
                anchor = f' id="{e(b[3])}"' if b[3] else ""
                body.append(f"<h{b[1]}{anchor}>{e(b[2])}</h{b[1]}>")
            elif kind == "p":
                body.append(f"<p>{_inline(b[1])}</p>")
            elif kind == "note":
                body.append(f'<p class="note"><b>Note.</b> {_inline(b[1])}</p>')
            elif kind == "ul":
                body.append("<ul>" + "".join(f"<li>{_inline(i)}</li>" for i in b[1]) + "</ul>")
            elif kind == "table":
                _, header, rows, tid, keys, caption = b
                idattr = f' id="{e(tid)}"' if tid else ""
                cap = f"<caption>{_inline(caption)}</caption>" if caption else ""
                head = "".join(f"<th>{_inline(c)}</th>" for c in header)
                trs = []
                for k, r in enumerate(rows):
                    key = f' data-key="{e(keys[k])}"' if keys else ""
                    trs.append(f"<tr{key}>" + "".join(f"<td>{_inline(c)}</td>" for c in r) + "</tr>")
                body.append(f"<table{idattr}>{cap}<thead><tr>{head}</tr></thead><tbody>"
                            + "".join(trs) + "</tbody></table>")
            elif kind == "fig":
                _, png, caption, files = b
                data = base64.b64encode(Path(png).read_bytes()).decode("ascii")
                body.append(f'<figure><img alt="{e(caption)}" src="data:image/png;base64,{data}">'
                            f"<figcaption>{_inline(caption)} Data: "
                            + ", ".join(f"<code>{e(f)}</code>" for f in files)
                            + "</figcaption></figure>")
        return (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
                f"<title>{e(title)}</title><style>{_CSS}</style></head><body>\n"
                + "\n".join(body) + "\n</body></html>\n")


_CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;max-width:1180px;margin:2em auto;
padding:0 1em;color:#222;line-height:1.45}
table{border-collapse:collapse;margin:0.8em 0 1.4em;font-size:0.86em}
th,td{border:1px solid #ccc;padding:3px 7px;text-align:left;vertical-align:top}
th{background:#f0f0f0} tbody tr:nth-child(even){background:#fafafa}
caption{caption-side:top;text-align:left;font-style:italic;padding-bottom:4px}
figure{margin:1em 0 2em} figure img{max-width:100%;border:1px solid #ddd}
figcaption{font-size:0.9em;color:#444} code{background:#f4f4f4;padding:0 3px}
.note{background:#fff6dd;border-left:4px solid #e0b000;padding:6px 10px}
"""


def _inline(text: str) -> str:
    """Escape, then render `code` and **bold** (the only inline markup used)."""
    t = html.escape(text)
    t = re.sub(r"`([^`]+)`", r"<code>\1</code>", t)
    return re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", t)


# =========================================================================================
# studies
# =========================================================================================

@dataclasses.dataclass
class Run:
    """Metrics of every scenario of one study + trajectories of some."""
    metrics: dict[str, dict[str, float | None]]
    status: dict[str, str]
    time_s: np.ndarray | None = None
    traj: dict[str, dict[str, np.ndarray]] = dataclasses.field(default_factory=dict)


def run_batch(scenarios: list[Scenario], record: bool = False,
              keep: Iterable[str] = ()) -> Run:
    """One batched simulate call; keep trajectories of the scenarios named in ``keep``."""
    res = simulate(scenarios, record=record)
    names = [s.name for s in scenarios]
    run = Run(metrics={n: res.metrics(i) for i, n in enumerate(names)},
              status={n: res.status[i] for i, n in enumerate(names)})
    if record:
        run.time_s = res.time_s
        keep = set(keep)
        for i, n in enumerate(names):
            if n in keep:
                run.traj[n] = {k: np.asarray(v[i]) for k, v in res.signals.items()}
    return run


def paper_scenarios(directory: Path = PAPER_DIR) -> list[Scenario]:
    from .scenario import load_scenario

    return [load_scenario(directory / f"{paper_name(s, c, h, agc)}.toml")
            for s, h, agc in TABLE3_BLOCKS for c in CASES]


def table3_values(m: dict[str, dict], scenario: str, h: int, agc: bool) -> dict[int, dict[str, float]]:
    """Project values of the Table 3 rows for the three cases of one block."""
    base = m[paper_name(scenario, 1, h, agc)]
    out: dict[int, dict[str, float]] = {}
    for c in CASES:
        mc = m[paper_name(scenario, c, h, agc)]
        out[c] = {"nadir_hz": _num(mc["nadir_hz"]),
                  "nadir_improvement_hz": _num(mc["nadir_hz"]) - _num(base["nadir_hz"]),
                  "recovery_time_s": _num(mc["recovery_time_s"]),
                  "energy_delivered_mwh": _num(mc["dc_energy_mwh"]),
                  "ups_power_mean_mw": _num(mc["ups_power_mean_mw"]),
                  "task_delay_pct": 100.0 * _num(mc["task_delay_ratio"])}
    return out


def build_table3(m: dict[str, dict], model: str, blocks=TABLE3_BLOCKS) -> pd.DataFrame:
    """Tidy Table 3 (given blocks): paper value where the paper gives one (Scenario A, H = 2 s)."""
    rows = []
    for s, h, agc in blocks:
        vals = table3_values(m, s, h, agc)
        for key, label, unit, _, paper in TABLE3_ROWS:
            for c in CASES:
                pv = paper[c] if (s == "a" and h == 2) else None
                proj = vals[c][key]
                note = ""
                if key == "recovery_time_s" and not math.isfinite(proj):
                    note = "never: |Δf| > 0.02 Hz at the end of the 60 s run"
                rows.append({"model": model, "scenario": s.upper(), "inertia_h_s": h, "agc": agc,
                             "metric": key, "label": label, "unit": unit, "case": c,
                             "paper": _num(pv),
                             "project": proj,
                             "difference": proj - pv if pv is not None else float("nan"),
                             "note": note})
    return pd.DataFrame(rows)


def table3_id(model: str, scenario: str, h: int, agc: bool) -> str:
    return f"table3-{model}-{scenario.lower()}-h{h}-{'agc' if agc else 'noagc'}"


def table3_doc_rows(t3: pd.DataFrame, model: str, scenario: str, h: int, agc: bool
                    ) -> tuple[list[str], list[list[str]], list[str]]:
    sub = t3[(t3.model == model) & (t3.scenario == scenario.upper()) & (t3.inertia_h_s == h)
             & (t3.agc == agc)]
    header = ["Metric", "Unit"]
    for c in CASES:
        header += [f"C{c} paper", f"C{c} project", f"C{c} diff"]
    rows, keys = [], []
    for key, label, unit, dec, _ in TABLE3_ROWS:
        r = [label, unit]
        for c in CASES:
            x = sub[(sub.metric == key) & (sub.case == c)].iloc[0]
            proj = fmt(x.project, dec)
            if x.note:
                proj = "never"
            r += [fmt(x.paper, dec), proj, fmt(x.difference, dec, signed=True)]
        rows.append(r)
        keys.append(key)
    return header, rows, keys


# -- Fig. 10 -------------------------------------------------------------------------------

FIG10_H = (2.0, 3.0, 4.0, 5.0)
FIG10_K = tuple(float(k) for k in range(10, 31, 2))
IT_SHARE = 0.4


def fig10_sweep_specs() -> dict[str, dict]:
    """The Fig. 10 sweeps as ``dcffr sweep`` mappings: Case 3 over H × K_dc, Case 1 over H."""
    h_axis = {"path": "grid.inertia_h_s", "values": list(FIG10_H)}
    return {
        "case3": {"base": str(PAPER_DIR / "scenario_a_case3_h2.toml"),
                  "axis": [h_axis, {"paths": ["datacenter.it.k_mw_per_hz", "datacenter.ups.k_mw_per_hz"],
                                    "name": "k_dc_mw_per_hz", "weights": [IT_SHARE, 1 - IT_SHARE],
                                    "values": list(FIG10_K)}],
                  "output": {"plot": False}},
        "case1": {"base": str(PAPER_DIR / "scenario_a_case1_h2.toml"), "axis": [h_axis],
                  "output": {"plot": False}},
    }


def fig10_table() -> tuple[pd.DataFrame, str]:
    """Nadir improvement vs K_dc (IT:UPS = 0.4:0.6) for H = 2–5 s, Scenario A, Case 3.

    Runs through :mod:`dcffr.sweep` (in process, one batched call per sweep). Returns
    (table, code path used).
    """
    from .sweep import build_plan, compute_chunk, parse_sweep

    tables = {}
    for key, spec_data in fig10_sweep_specs().items():
        plan = build_plan(parse_sweep(spec_data, PAPER_DIR / f"fig10_{key}.toml"))
        tables[key] = compute_chunk(plan, 0, plan.n)[0]
    base = tables["case1"].set_index("grid.inertia_h_s")["nadir_hz"]
    t = tables["case3"]
    df = pd.DataFrame({"inertia_h_s": t["grid.inertia_h_s"].astype(float),
                       "k_dc_mw_per_hz": t["k_dc_mw_per_hz"].astype(float)})
    df["k_srv_mw_per_hz"] = IT_SHARE * df.k_dc_mw_per_hz
    df["k_ups_mw_per_hz"] = (1 - IT_SHARE) * df.k_dc_mw_per_hz
    df["nadir_hz"] = t["nadir_hz"].to_numpy(float)
    df["baseline_nadir_hz"] = base.reindex(df.inertia_h_s).to_numpy(float)
    df["nadir_improvement_hz"] = df.nadir_hz - df.baseline_nadir_hz
    df["ups_power_peak_mw"] = t["ups_power_peak_mw"].to_numpy(float)
    df["it_reduction_peak_mw"] = t["it_reduction_peak_mw"].to_numpy(float)
    df["task_delay_pct"] = 100 * t["task_delay_ratio"].to_numpy(float)
    return df, "dcffr.sweep (build_plan + compute_chunk)"


# -- sensitivity to the interpretation -----------------------------------------------------

def sensitivity_alternatives() -> list[tuple[str, str, dict[str, Any]]]:
    """(label, why, changes) — one documented parameter reading changed at a time."""
    d_100mva = 0.8 * 100.0 * F0_HZ / 6100.0       # 0.8 pu/Hz on 100 MVA = 80 MW/Hz, in pu/pu on 6100 MW
    return [
        ("as used", "docs/model.md §4", {}),
        ("D = 0.8 pu/Hz on 6100 MW", "= 48 pu/pu (4880 MW/Hz)", {"grid.damping_pu": 0.8 * F0_HZ}),
        ("D = 0.8 pu/Hz on 100 MVA", f"= 80 MW/Hz = {d_100mva:.3f} pu/pu", {"grid.damping_pu": d_100mva}),
        ("D = 0", "no load damping", {"grid.damping_pu": 0.0}),
        ("S_base = 100 MVA", "H, D, governor all on 100 MVA (Table 2 literally)", {"grid.base_mw": 100.0}),
        ("reheat governor", "Anderson–Mirheydar reheat (FH 0.3, TR 8 s) instead of TGOV1",
         {"grid.governor[0].kind": "reheat", "grid.governor[0].t1_s": 0.0}),
        ("governed share 50 %", "only half the 6.1 GW on droop control", {"grid.governor[0].share": 0.5}),
        ("faster governor T1 = 0.2 s, T3 = 1.0 s", "instead of the IEEE 39 DYR constants",
         {"grid.governor[0].t1_s": 0.2, "grid.governor[0].t3_s": 1.0, "grid.governor[0].t2_s": 0.5}),
        ("continuous deadband", "droop on the excess over 0.03 Hz", {"datacenter.control.deadband_kind": "continuous"}),
        ("UPS rating 1000 MW", "inverter limit removed", {"datacenter.ups.power_max_mw": 1000.0}),
    ]


def sensitivity_table() -> pd.DataFrame:
    alts = sensitivity_alternatives()
    scen = []
    for j, (_, _, ch) in enumerate(alts):
        for c in CASES:
            for agc in (False, True):
                scen.append(variant_from(paper_name("a", c, 2, agc), ch, f"alt{j}_c{c}_{int(agc)}"))
    run = run_batch(scen)
    rows = []
    for j, (label, why, _) in enumerate(alts):
        m1, m3 = run.metrics[f"alt{j}_c1_0"], run.metrics[f"alt{j}_c3_0"]
        g1, g3 = run.metrics[f"alt{j}_c1_1"], run.metrics[f"alt{j}_c3_1"]
        status = "; ".join(sorted({run.status[f"alt{j}_c{c}_{a}"] for c in CASES for a in (0, 1)}))
        rows.append({"alternative": label, "meaning": why, "status": status,
                     "nadir_case1_hz": _num(m1["nadir_hz"]), "nadir_case3_hz": _num(m3["nadir_hz"]),
                     "nadir_improvement_case3_hz": _num(m3["nadir_hz"]) - _num(m1["nadir_hz"]),
                     "rocof_max_hz_per_s": _num(m1["rocof_max_hz_per_s"]),
                     "recovery_case1_agc_s": _num(g1["recovery_time_s"]),
                     "recovery_case3_agc_s": _num(g3["recovery_time_s"]),
                     "task_delay_case3_pct": 100 * _num(m3["task_delay_ratio"])})
    return pd.DataFrame(rows)


# -- what it would take ------------------------------------------------------------------

REQ_METHODS = {
    "fleet": ("N identical 20 MW data centers (gains, UPS rating and energy × N)", "fleet size N [-]"),
    "gain": ("one 20 MW data center, K_srv and K_UPS × m (limits as shipped)", "gain multiplier m [-]"),
    "gain_unlimited_ups": ("one 20 MW data center, gains × m, UPS inverter unlimited, 1000 MWh",
                           "gain multiplier m [-]"),
}


def _req_changes(method: str, x: float, base_data: dict) -> dict[str, Any]:
    dc = base_data["datacenter"]
    if method == "fleet":
        return fleet_changes(base_data, x)
    ch = {"datacenter.it.k_mw_per_hz": dc["it"]["k_mw_per_hz"] * x,
          "datacenter.ups.k_mw_per_hz": dc["ups"]["k_mw_per_hz"] * x}
    if method == "gain_unlimited_ups":
        ch.update({"datacenter.ups.power_max_mw": 100000.0, "datacenter.ups.energy_mwh": 1000.0})
    return ch


def requirement_study(base_nadir_hz: float, quick: bool = False) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Find, for each paper nadir of Scenario A (H = 2 s, no AGC) not reproduced, what would reach
    it: a coarse log sweep then a refined one inside the bracket (two batched calls), then one
    call at the solutions to read the limits that bind.

    Returns (curves, solutions).
    """
    targets = []
    for c, absolute in ((2, 59.78), (3, 59.85)):
        targets.append((c, f"paper nadir case {c} ({absolute:.2f} Hz)", absolute))
        imp = {2: 0.12, 3: 0.19}[c]
        targets.append((c, f"paper improvement case {c} (+{imp:.2f} Hz → {base_nadir_hz + imp:.3f} Hz)",
                        base_nadir_hz + imp))
    base_data = {c: _read_toml(PAPER_DIR / f"{paper_name('a', c, 2, False)}.toml") for c in (2, 3)}
    xs = np.geomspace(1.0, 3000.0, 25 if quick else 49)

    def build(points: list[tuple[str, int, float]]) -> list[Scenario]:
        return [variant_from(paper_name("a", c, 2, False), _req_changes(meth, x, base_data[c]),
                             f"{meth}|{c}|{x:.9g}") for meth, c, x in points]

    methods = [("fleet", 2), ("fleet", 3), ("gain", 3), ("gain_unlimited_ups", 2),
               ("gain_unlimited_ups", 3)]
    coarse = [(meth, c, float(x)) for meth, c in methods for x in xs]
    run = run_batch(build(coarse))
    curves = [{"method": meth, "method_label": REQ_METHODS[meth][0], "x_label": REQ_METHODS[meth][1],
               "case": c, "x": x, "nadir_hz": _num(run.metrics[f"{meth}|{c}|{x:.9g}"]["nadir_hz"]),
               "status": run.status[f"{meth}|{c}|{x:.9g}"]} for meth, c, x in coarse]
    curves_df = pd.DataFrame(curves)

    # brackets, then a refined sweep inside each
    refine, brackets = [], {}
    for meth, c in methods:
        sub = curves_df[(curves_df.method == meth) & (curves_df.case == c)].sort_values("x")
        for tc, label, target in targets:
            if tc != c:
                continue
            above = np.flatnonzero(sub.nadir_hz.to_numpy() >= target)
            if len(above) == 0:
                brackets[(meth, c, label)] = None
                continue
            k = int(above[0])
            x_hi = float(sub.x.iloc[k])
            x_lo = float(sub.x.iloc[k - 1]) if k > 0 else x_hi
            brackets[(meth, c, label)] = (x_lo, x_hi)
            if x_hi > x_lo:
                refine += [(meth, c, float(x)) for x in np.geomspace(x_lo, x_hi, 9 if quick else 17)[1:-1]]
    if refine:
        run2 = run_batch(build(refine))
        extra = [{"method": meth, "method_label": REQ_METHODS[meth][0], "x_label": REQ_METHODS[meth][1],
                  "case": c, "x": x, "nadir_hz": _num(run2.metrics[f"{meth}|{c}|{x:.9g}"]["nadir_hz"]),
                  "status": run2.status[f"{meth}|{c}|{x:.9g}"]} for meth, c, x in refine]
        curves_df = pd.concat([curves_df, pd.DataFrame(extra)], ignore_index=True)

    sol_points, sol_rows = [], []
    for meth, c in methods:
        sub = curves_df[(curves_df.method == meth) & (curves_df.case == c)].sort_values("x")
        for tc, label, target in targets:
            if tc != c:
                continue
            f, x = sub.nadir_hz.to_numpy(), sub.x.to_numpy()
            ok = np.flatnonzero(f >= target)
            if len(ok) == 0:
                best = int(np.nanargmax(f))
                sol_rows.append({"method": meth, "case": c, "target": label, "target_nadir_hz": target,
                                 "reached": False, "x": float(x[best]), "x_is": "best in sweep"})
                sol_points.append((meth, c, float(x[best])))
                continue
            k = int(ok[0])
            if k == 0:
                xs_ = float(x[0])
            else:  # linear interpolation in log x between the bracketing samples
                lx = np.interp(target, [f[k - 1], f[k]], [math.log(x[k - 1]), math.log(x[k])])
                xs_ = float(math.exp(lx))
            sol_rows.append({"method": meth, "case": c, "target": label, "target_nadir_hz": target,
                             "reached": True, "x": xs_, "x_is": "solution"})
            sol_points.append((meth, c, xs_))
    run3 = run_batch(build(sol_points))
    scen3 = build(sol_points)
    for row, (meth, c, x), sc in zip(sol_rows, sol_points, scen3):
        mm = run3.metrics[f"{meth}|{c}|{x:.9g}"]
        dc = sc.datacenters[0]
        k_dc = dc.ups.k_mw_per_hz + (dc.it.k_mw_per_hz if c == 3 else 0.0)
        limits = []
        if _num(mm["ups_power_peak_mw"]) >= 0.99 * dc.ups_power_max_mw():
            limits.append(f"UPS inverter rating ({dc.ups_power_max_mw():.1f} MW)")
        if c == 3 and _num(mm["it_reduction_peak_mw"]) >= 0.99 * dc.it_curtailable_mw():
            limits.append(f"IT non-critical share ({dc.it_curtailable_mw():.1f} MW)")
        if _num(mm["soc_min"]) <= dc.ups.soc_floor() + 0.01:
            limits.append(f"UPS SOC floor ({100 * dc.ups.soc_floor():.0f} %)")
        row.update({"nadir_hz": _num(mm["nadir_hz"]), "k_dc_mw_per_hz": k_dc,
                    "facility_mw": dc.power_mw, "ups_rating_mw": dc.ups_power_max_mw(),
                    "ups_energy_capacity_mwh": dc.ups.energy_mwh,
                    "ups_power_peak_mw": _num(mm["ups_power_peak_mw"]),
                    "ups_energy_used_mwh": _num(mm["ups_energy_mwh"]),
                    "it_reduction_peak_mw": _num(mm["it_reduction_peak_mw"]),
                    "dc_energy_mwh": _num(mm["dc_energy_mwh"]),
                    "soc_min": _num(mm["soc_min"]),
                    "binding_limits": "; ".join(limits) if limits else
                    "none (support = K_dc·|Δf|, gain-limited)"})
    return curves_df, pd.DataFrame(sol_rows)


def baseline_requirement(quick: bool = False) -> pd.DataFrame:
    """Case 1 has no data center: which grid change would give the paper's 59.66 Hz."""
    sizes = np.linspace(200.0, 500.0, 16 if quick else 31)
    hs = np.linspace(0.4, 2.0, 17 if quick else 33)
    scen = [variant_from("scenario_a_case1_h2", {"event[0].size_mw": float(s)}, f"size|{s:.6g}")
            for s in sizes]
    scen += [variant_from("scenario_a_case1_h2", {"grid.inertia_h_s": float(h)}, f"h|{h:.6g}")
             for h in hs]
    run = run_batch(scen)
    rows = []
    for label, arr, key in (("event size [MW]", sizes, "size"), ("inertia H [s]", hs, "h")):
        f = np.array([_num(run.metrics[f"{key}|{v:.6g}"]["nadir_hz"]) for v in arr])
        order = np.argsort(f)
        if f.min() <= 59.66 <= f.max():
            val = float(np.interp(59.66, f[order], arr[order]))
        else:
            val = float("nan")
        rows.append({"parameter": label, "value_for_59_66_hz": val,
                     "range_searched": f"{arr.min():g}–{arr.max():g}",
                     "nadir_range_hz": f"{f.min():.3f}–{f.max():.3f}"})
    return pd.DataFrame(rows)


# -- network model ---------------------------------------------------------------------------

NETWORK_DIR = Path(__file__).parent / "cases" / "paper_network"


def network_study() -> Run:
    """Run the network versions of the paper scenarios (``cases/paper_network``)."""
    from .scenario import load_scenario

    files = sorted(p for p in NETWORK_DIR.glob("scenario_*.toml"))
    scen = [load_scenario(p) for p in files]
    keep = [paper_name("a", c, 2, False) for c in CASES]
    return run_batch(scen, record=True, keep=keep)


# =========================================================================================
# claims
# =========================================================================================

def _claim(rows: list, cid: str, where: str, quote: str, paper: str, project: str,
           verdict: str, reason: str) -> None:
    assert verdict in ("reproduced", "not reproduced", "not checkable")
    rows.append({"id": cid, "where": where, "claim": quote, "paper_value": paper,
                 "project_value": project, "verdict": verdict, "reason": reason})


def claims_table(m: dict[str, dict], run: Run, fig10: pd.DataFrame,
                 scen: dict[str, Scenario]) -> pd.DataFrame:
    """Every quantitative claim of the paper's text, with the computed counterpart and a verdict."""
    rows: list[dict] = []
    n1, n2, n3 = (paper_name("a", c, 2, False) for c in CASES)
    g1, g2, g3 = (paper_name("a", c, 2, True) for c in CASES)
    m1, m3, a1, a3 = m[n1], m[n3], m[g1], m[g3]
    s3 = scen[n3]
    dc = s3.datacenters[0]
    grid = s3.grid
    t_ev = s3.first_event_time_s()
    t = run.time_s
    tr3, tr2, tra3 = run.traj[n3], run.traj[n2], run.traj[g3]
    nad = {c: _num(m[paper_name("a", c, 2, False)]["nadir_hz"]) for c in CASES}
    dev = {c: F0_HZ - nad[c] for c in CASES}
    k_ups, k_it = dc.ups.k_mw_per_hz, dc.it.k_mw_per_hz
    gov = grid.governor[0]
    f_ss = -200.0 / grid.base_mw / (sum(g.share / g.droop_pu for g in grid.governor) + grid.damping_pu) * F0_HZ

    def v_hz(paper, proj):
        return "reproduced" if _close(paper, proj, "hz") else "not reproduced"

    # --- §5.1 -----------------------------------------------------------------------------
    _claim(rows, "C1", "§5.1, §6", "Case 1: frequency declines to 59.66 Hz", "59.66 Hz",
           f"{nad[1]:.3f} Hz", v_hz(59.66, nad[1]),
           f"200 MW = {200 / grid.base_mw:.4f} pu on {grid.base_mw:g} MW, H = {grid.inertia_h_s:g} s, "
           f"TGOV1 R = {gov.droop_pu}, T1 = {gov.t1_s} s, T3 = {gov.t3_s} s give a {dev[1]:.3f} Hz dip; "
           f"59.66 Hz needs a harder grid (see 'What it would take')")
    tn = _num(m1["nadir_time_s"])
    _claim(rows, "C2", "§5.1", "Case 1 nadir reached within 1.2 s", "≤ 1.2 s",
           f"{tn:.2f} s after the trip", "reproduced" if tn <= 1.2 else "not reproduced",
           f"initial RoCoF {_num(m1['rocof_max_hz_per_s']):.3f} Hz/s is arrested by the governor "
           f"(T1 = {gov.t1_s} s) after {tn:.2f} s")
    _claim(rows, "C3", "§5.1", "Case 2 (UPS only): nadir improves to 59.78 Hz", "59.78 Hz",
           f"{nad[2]:.3f} Hz (+{nad[2] - nad[1]:.4f} Hz)", v_hz(59.78, nad[2]),
           f"UPS support is K_UPS·|Δf| ≤ {k_ups:g} × {dev[2]:.3f} = {k_ups * dev[2]:.2f} MW at the nadir, "
           f"{100 * k_ups * dev[2] / 200:.1f} % of the 200 MW loss")
    _claim(rows, "C4", "§5.1, §6", "Case 3 (coordinated): nadir 59.85 Hz", "59.85 Hz",
           f"{nad[3]:.3f} Hz (+{nad[3] - nad[1]:.4f} Hz)", v_hz(59.85, nad[3]),
           f"K_dc = {k_ups + k_it:g} MW/Hz is {(k_ups + k_it) * F0_HZ / grid.base_mw:.3f} pu/pu, "
           f"{100 * (k_ups + k_it) * F0_HZ / grid.base_mw / (gov.share / gov.droop_pu):.1f} % of the "
           f"governors' 1/R = {gov.share / gov.droop_pu:g} pu/pu")
    r1, r3 = _num(a1["recovery_time_s"]), _num(a3["recovery_time_s"])
    _claim(rows, "C5", "§5.1", "Case 3 recovers ≈ 1.6 s faster than the baseline",
           "1.6 s faster (Table 3: 10.5 − 6.9 = 3.6 s)",
           f"no AGC: never recovers; AGC variant: {r1 - r3:+.2f} s ({r3:.2f} vs {r1:.2f} s)",
           "reproduced" if math.isfinite(r1 - r3) and abs((r1 - r3) - 1.6) <= 0.16 else "not reproduced",
           f"without AGC the offset is {f_ss:.3f} Hz, outside the ±0.02 Hz band; with AGC the recovery "
           f"is set by the AGC integral, and the data center's recharge/catch-up rebound delays it")
    # --- §5.2 -----------------------------------------------------------------------------
    win = (t >= t_ev - 1e-9) & (t <= t_ev + 0.2 + 1e-9)
    p02 = float(np.max(tr3["p_ups_mw"][win]))
    df02 = float(abs(tr3["frequency_hz"][win][-1] - F0_HZ))
    _claim(rows, "C6", "§5.2", "UPS discharges up to +8 MW within 0.2 s", "8 MW in 0.2 s",
           f"{p02:.2f} MW at 0.2 s; peak {_num(m3['ups_power_peak_mw']):.2f} MW",
           "reproduced" if p02 >= 8.0 * (1 - TOL_REL) else "not reproduced",
           f"at 0.2 s |Δf| = {df02:.3f} Hz so the droop asks K_UPS·|Δf| = {k_ups * df02:.2f} MW; 8 MW "
           f"needs |Δf| = {8 / k_ups:.2f} Hz, more than the paper's own worst dip (0.34 Hz)")
    itr = _num(m3["it_reduction_peak_mw"])
    _claim(rows, "C7", "§5.2", "the IT controller reduces server power by 4 MW", "4 MW",
           f"{itr:.2f} MW", "reproduced" if _close(4.0, itr, "rel") else "not reproduced",
           f"fast IT droop K_srv·|Δf| ≤ {k_it:g} × {dev[3]:.3f} = {k_it * dev[3]:.2f} MW plus the "
           f"scheduler's take-over; at most {dc.it_curtailable_mw():.2f} MW is curtailable")
    pc = tr3["p_cool_mw"]
    pc0 = float(pc[0])
    dcool = float(np.max(np.abs(pc - pc0)))
    _claim(rows, "C8", "§5.2", "the cooling load remains nearly constant", "≈ constant",
           f"max change {dcool:.3f} MW ({100 * dcool / pc0:.1f} % of {pc0:.2f} MW)",
           "reproduced" if dcool <= 0.1 * (itr + _num(m3["ups_power_peak_mw"])) else "not reproduced",
           f"cooling follows IT heat through τ_cool = {dc.cooling.tau_s:g} s ≫ the event; its change is "
           f"{100 * dcool / (itr + _num(m3['ups_power_peak_mw'])):.0f} % of the IT + UPS peak support "
           "(criterion: < 10 %)")
    lat = _num(m3["response_latency_s"])
    tau90 = -math.log(0.1) * dc.ups.tau_s
    _claim(rows, "C9", "§5.2, §6", "total response latency 0.15 s (power modulated within 150 ms)",
           "0.15 s", f"{lat:.2f} s", "reproduced" if _close(0.15, lat, "s") else "not reproduced",
           f"deadband crossing → 90 % of the command: the UPS lag τ = {dc.ups.tau_s:g} s alone needs "
           f"{tau90:.2f} s for a step, and the droop command keeps growing with |Δf|")
    # --- §5.3 -----------------------------------------------------------------------------
    e10 = _integrate_mwh(t, np.maximum(tr3["p_ups_mw"], 0.0), t_ev, t_ev + 10.0)
    e10_2 = _integrate_mwh(t, np.maximum(tr2["p_ups_mw"], 0.0), t_ev, t_ev + 10.0)
    pmax = dc.ups_power_max_mw()
    _claim(rows, "C10", "§5.3", "the battery discharges ≈ 1.65 MWh in the first 10 s", "1.65 MWh",
           f"{e10:.4f} MWh (case 3), {e10_2:.4f} MWh (case 2)",
           "reproduced" if _close(1.65, e10, "rel") else "not reproduced",
           f"1.65 MWh in 10 s needs {1.65 * 3600 / 10:.0f} MW on average; the UPS inverter is "
           f"{pmax:.1f} MW (at most {pmax * 10 / 3600:.3f} MWh in 10 s) and the facility draws 20 MW")
    isoc = int(np.searchsorted(t, t_ev + 10.0 - 1e-9))
    dsoc = 100 * (float(tr3["soc"][0]) - float(tr3["soc"][isoc]))
    dsoc2 = 100 * (float(tr2["soc"][0]) - float(tr2["soc"][isoc]))
    _claim(rows, "C11", "§5.3", "… corresponding to 33.3 % of its capacity (5 MWh)", "33.3 %",
           f"{dsoc:.3f} % (case 3), {dsoc2:.3f} % (case 2)",
           "reproduced" if _close(33.3, dsoc, "rel") else "not reproduced",
           "the paper's arithmetic 1.65/5 = 33 % holds, but the energy itself is not physical (C10); "
           f"the SOC falls by P/η_dis/E per hour ({pmax:.1f} MW → {100 * pmax / dc.ups.eta_discharge / dc.ups.energy_mwh / 360:.2f} % per 10 s at full rating)")
    e_cell = (dc.ups.soc_initial - _num(m[n2]["soc_min"])) * dc.ups.energy_mwh
    window = (dc.ups.soc_max - dc.ups.soc_min) * dc.ups.energy_mwh
    recharge_h = e_cell / (dc.ups.eta_charge * dc.ups.recharge_power_mw) if e_cell > 0 else 0.0
    per_hour = 1.0 / (60.0 / 3600 + recharge_h) if e_cell > 0 else float("inf")
    paper_recharge_h = 1.65 / (dc.ups.eta_charge * dc.ups.recharge_power_mw)
    _claim(rows, "C12", "§5.3", "UPS can sustain multiple FFR activations per hour within 20–80 % SOC",
           "multiple per hour",
           f"{e_cell * 1000:.1f} kWh of cells per event (case 2, no AGC): {window / e_cell:.0f} events fit "
           f"the window; recharge {recharge_h * 60:.1f} min at {dc.ups.recharge_power_mw:g} MW",
           "reproduced" if window / e_cell >= 2 and per_hour >= 2 else "not reproduced",
           f"with the project's energies ≈ {min(per_hour, window / e_cell):.0f} activations/h; with the "
           f"paper's own 1.65 MWh only {window / 1.65:.1f} fit the {window:.1f} MWh window and each "
           f"needs {paper_recharge_h:.1f} h to recharge at {dc.ups.recharge_power_mw:g} MW")
    pend = float(tr3["p_ups_mw"][-1])
    itend = float(tr3["it_reduction_mw"][-1])
    pend_a = float(tra3["p_ups_mw"][-1])
    itend_a = float(tra3["it_reduction_mw"][-1])
    restored = abs(pend_a) < 0.6 and abs(itend_a) < 0.05 * dc.it_power_mw()
    _claim(rows, "C13", "§5.2–5.3", "UPS output returns to zero, IT restored, then the UPS recharges",
           "qualitative", f"at 60 s, no AGC: P_ups = {pend:.2f} MW, IT reduced {itend:.2f} MW; "
           f"AGC: P_ups = {pend_a:.2f} MW, IT reduced {itend_a:.2f} MW",
           "reproduced" if restored else "not reproduced",
           f"the claim is conditional on the frequency recovering: judged on the AGC variant. Without AGC Δf stays at {f_ss:.3f} Hz, outside the ±{dc.control.deadband_hz} Hz deadband, so "
           "the controller never releases; only the AGC variant returns to the band, releases and recharges")
    # --- §5.4 (Fig. 10) --------------------------------------------------------------------
    f2 = fig10[fig10.inertia_h_s == 2.0].set_index("k_dc_mw_per_hz")["nadir_improvement_hz"]
    ks = f2.index.to_numpy()
    s_lo = (f2.iloc[2] - f2.iloc[0]) / (ks[2] - ks[0])
    k25 = int(np.searchsorted(ks, 25.0))
    s_hi = (f2.iloc[-1] - f2.iloc[k25]) / (ks[-1] - ks[k25])
    ratio = s_hi / s_lo if s_lo != 0 else float("nan")
    row25 = fig10[(fig10.inertia_h_s == 2.0) & (fig10.k_dc_mw_per_hz == 30.0)].iloc[0]
    _claim(rows, "C14", "§5.4", "diminishing returns beyond K_dc = 25 MW/Hz", "slope falls beyond 25",
           f"slope {1000 * s_hi:.3f} mHz per MW/Hz over 25–30 vs {1000 * s_lo:.3f} over 10–14 "
           f"(ratio {ratio:.2f})", "reproduced" if ratio < 0.5 else "not reproduced",
           f"at K_dc = 30 MW/Hz the UPS peaks at {row25.ups_power_peak_mw:.1f} MW < {pmax:.1f} MW rating and "
           f"IT at {row25.it_reduction_peak_mw:.1f} MW < {dc.it_curtailable_mw():.1f} MW: no limit binds, "
           "the response stays linear in K_dc")
    i2 = fig10[(fig10.inertia_h_s == 2.0) & (fig10.k_dc_mw_per_hz == 26.0)]
    i5 = fig10[(fig10.inertia_h_s == 5.0) & (fig10.k_dc_mw_per_hz == 26.0)]
    imp2, imp5 = float(i2.nadir_improvement_hz.iloc[0]), float(i5.nadir_improvement_hz.iloc[0])
    b2, b5 = float(i2.baseline_nadir_hz.iloc[0]), float(i5.baseline_nadir_hz.iloc[0])
    _claim(rows, "C15", "§5.4", "raising H from 2 s to 5 s reduces the need for strong FFR",
           "qualitative", f"baseline nadir {b2:.3f} → {b5:.3f} Hz; FFR gain at 26 MW/Hz "
           f"{1000 * imp2:.1f} → {1000 * imp5:.1f} mHz",
           "reproduced" if b5 > b2 and imp5 < imp2 else "not reproduced",
           "higher H gives a shallower dip, so the same gain has a smaller Δf to act on")
    # --- §5.5 -----------------------------------------------------------------------------
    red = 100 * (dev[1] - dev[3]) / dev[1]
    paper_red = 100 * (0.34 - 0.15) / 0.34
    _claim(rows, "C16", "§5.5", "coordinated FFR reduces the nadir deviation by 57 %",
           f"57 % (Table 3 itself: {paper_red:.1f} %)", f"{red:.2f} %",
           "reproduced" if _close(57.0, red, "rel") else "not reproduced",
           f"the data center's {k_ups * dev[3] + itr:.1f} MW at most of support against a 200 MW loss "
           f"cannot remove more than a few % of the {dev[1]:.3f} Hz dip")
    shorter = 100 * (1 - r3 / r1) if math.isfinite(r1) and math.isfinite(r3) else float("nan")
    _claim(rows, "C17", "§5.5, §6", "recovery time shortened by 34 %",
           f"34 % (Table 3: {100 * (1 - 6.9 / 10.5):.1f} %)",
           f"no AGC: never (both); AGC variant: {shorter:+.2f} %",
           "reproduced" if _close(34.0, shorter, "rel") else "not reproduced",
           f"recovery into ±0.02 Hz needs secondary control (offset {f_ss:.3f} Hz without AGC); the data "
           "center cannot remove a 200 MW steady deficit")
    td, tda = 100 * _num(m3["task_delay_ratio"]), 100 * _num(a3["task_delay_ratio"])
    _claim(rows, "C18", "§5.5, §5.6, §6", "task delay ratio below 2 % (Table 3: 1.8 %)", "< 2 %",
           f"{td:.2f} % (no AGC), {tda:.2f} % (AGC)",
           "reproduced" if td < 2.0 else "not reproduced",
           "without AGC the frequency never re-enters the deadband, so the non-critical IT work "
           f"({dc.it_curtailable_mw():.1f} MW) stays deferred for the whole 55 s window")
    _claim(rows, "C19", "Table 3", "Case 3: 0.55 MWh delivered at 7.5 MW average UPS power",
           "0.55 MWh, 7.5 MW", f"{_num(m3['dc_energy_mwh']):.4f} MWh, {_num(m3['ups_power_mean_mw']):.2f} MW",
           "not reproduced" if not (_close(0.55, _num(m3['dc_energy_mwh']), 'rel')) else "reproduced",
           f"0.55 MWh at 7.5 MW is {0.55 / 7.5 * 3600:.0f} s of full output, in a 55 s event window; and "
           f"7.5 MW needs |Δf| = {7.5 / k_ups:.2f} Hz at K_UPS = {k_ups:g} MW/Hz vs the paper's 0.15 Hz")
    # --- not checkable -----------------------------------------------------------------------
    _claim(rows, "C20", "§3.2", "server-side control delay < 0.1 s", "< 0.1 s",
           f"input: τ_it = {dc.it.tau_s:g} s", "not checkable",
           "a model input (taken from the paper), not an outcome")
    _claim(rows, "C21", "§3.3, Table 1", "UPS response time below 100 ms / τ_dc = 0.1 s", "≤ 0.1 s",
           f"input: τ_UPS = {dc.ups.tau_s:g} s", "not checkable",
           "a model input (taken from the paper), not an outcome")
    per_dc = (k_ups + k_it) * dev[3]
    _claim(rows, "C22", "§5.6, §6", "a regional fleet could provide hundreds of MW of FFR", "hundreds of MW",
           f"{per_dc:.1f} MW per facility at this event's nadir", "not checkable",
           f"an extrapolation beyond the case study; at K_dc·|Δf| ≈ {per_dc:.1f} MW per 20 MW facility, "
           f"100 MW needs ≈ {100 / per_dc:.0f} facilities at this dip")
    return pd.DataFrame(rows)


# =========================================================================================
# errata
# =========================================================================================

def errata_rows() -> tuple[list[dict[str, str]], str]:
    """The errata table of docs/model.md (section 'Errata'), else the mirrored fallback."""
    doc = Path(__file__).resolve().parents[2] / "docs" / "model.md"
    if doc.is_file():
        rows = _parse_errata(doc.read_text())
        if rows:
            return rows, "docs/model.md §Errata"
    return [dict(r) for r in ERRATA_FALLBACK], "report.py ERRATA_FALLBACK (docs/model.md absent)"


def _parse_errata(text: str) -> list[dict[str, str]]:
    lines = text.splitlines()
    start = next((i for i, ln in enumerate(lines) if ln.startswith("#") and "rrata" in ln), None)
    if start is None:
        return []
    table = []
    for ln in lines[start + 1:]:
        if ln.startswith("#"):
            break
        if ln.startswith("|"):
            table.append(ln)
        elif table:
            break
    if len(table) < 3:
        return []
    cells = [_split_row(ln) for ln in table]
    header = [h.lower() for h in cells[0]]
    keys = ["eq", "paper", "problem", "implemented"]
    if len(header) < 4:
        return []
    return [dict(zip(keys, r[:4])) for r in cells[2:] if len(r) >= 4]


def _split_row(line: str) -> list[str]:
    """Cells of a Markdown table row; a '|' inside `code` or escaped as '\\|' is kept."""
    cells, cur, in_code, i = [], [], False, 0
    while i < len(line):
        ch = line[i]
        if ch == "\\" and i + 1 < len(line) and line[i + 1] == "|":
            cur.append("|")
            i += 2
            continue
        if ch == "`":
            in_code = not in_code
        if ch == "|" and not in_code:
            cells.append("".join(cur).strip())
            cur = []
        else:
            cur.append(ch)
        i += 1
    cells.append("".join(cur).strip())
    return cells[1:-1]


def errata_checks(m: dict[str, dict], scen: dict[str, Scenario]) -> dict[str, str]:
    """A number computed from the model that shows each erratum, keyed by the eq. label."""
    s3 = scen[paper_name("a", 3, 2, False)]
    g, dc = s3.grid, s3.datacenters[0]
    dp = 200.0 / g.base_mw
    df3 = _num(m[paper_name("a", 3, 2, False)]["nadir_hz"]) - F0_HZ
    k_pu = (dc.it.k_mw_per_hz + dc.ups.k_mw_per_hz) * F0_HZ / g.base_mw
    rocof_sim = _num(m[paper_name("a", 1, 2, False)]["rocof_max_hz_per_s"])
    return {
        "1": (f"initial RoCoF of the 200 MW trip: as written {dp / (2 * g.inertia_h_s):.4f} Hz/s; pu form "
              f"{dp * F0_HZ / (2 * g.inertia_h_s):.3f} Hz/s; simulated (0.1 s window) {rocof_sim:.3f} Hz/s"),
        "4": (f"at the case-3 nadir (Δf = {df3:.3f} Hz) eq. 4 as written raises the draw by "
              f"{-(dc.it.k_mw_per_hz + dc.ups.k_mw_per_hz) * df3:.2f} MW"),
        "8": f"at Δf = {df3:.3f} Hz eq. 8 as written raises server power by {-dc.it.k_mw_per_hz * df3:.2f} MW",
        "9": f"at Δf = {df3:.3f} Hz eq. 9 as written gives ΔP_UPS = {dc.ups.k_mw_per_hz * df3:.2f} MW (charging)",
        "10": (f"delivering 1 MWh: as written the cells lose {dc.ups.eta_discharge:.3f} MWh (energy created); "
               f"corrected {1 / dc.ups.eta_discharge:.3f} MWh"),
        "11": f"as written ΔP_dc = {-(dc.it.k_mw_per_hz + dc.ups.k_mw_per_hz) * df3:+.2f} MW at the nadir (more load)",
        "12": (f"K_dc = {dc.it.k_mw_per_hz + dc.ups.k_mw_per_hz:g} MW/Hz = {k_pu:.3f} pu/pu: as written "
               f"D_eff = {g.damping_pu} − {k_pu:.3f} = {g.damping_pu - k_pu:.3f}; corrected "
               f"{g.damping_pu + k_pu:.3f} pu/pu"),
        "5": f"K_dc in pu: {k_pu:.3f}, vs governors 1/R = {1 / g.governor[0].droop_pu:g} pu/pu",
        "table 2": (f"on 100 MVA, 200 MW = 2 pu and the initial RoCoF is 2·60/(2·{g.inertia_h_s:g}) = "
                    f"{2 * F0_HZ / (2 * g.inertia_h_s):.0f} Hz/s"),
    }


def _check_for(label: str, checks: dict[str, str]) -> str:
    lab = label.strip().lower()
    if lab in checks:
        return checks[lab]
    first = re.split(r"[ ,]", lab)[0]
    return checks.get(first, "")


# =========================================================================================
# the reproduction
# =========================================================================================

class _Progress:
    def __init__(self, total: int):
        try:
            from tqdm import tqdm

            self.bar = tqdm(total=total, file=sys.stderr, desc="reproduce", unit="step",
                            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n}/{total} [{elapsed}] {postfix}")
        except ImportError:  # pragma: no cover
            self.bar = None

    def stage(self, text: str) -> None:
        if self.bar is not None:
            self.bar.set_postfix_str(text)
            self.bar.refresh()

    def done(self) -> None:
        if self.bar is not None:
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _write_csv(out: Path, name: str, df: pd.DataFrame, written: list[str]) -> str:
    atomic_write_text(out / name, df.to_csv(index=False, float_format="%.10g"))
    written.append(name)
    return name


def reproduce(out_dir: Path | str, model: str = "both", quick: bool = False) -> dict:
    """Redo the paper's case study and write the report into ``out_dir``.

    model: "aggregate", "network" or "both" (network parts need the network solver; when it is
    missing the report says so). quick: fewer sweep points (tests). Returns the manifest.
    """
    if model not in ("aggregate", "network", "both"):
        raise ValueError(f"model = {model!r}: must be 'aggregate', 'network' or 'both'")
    from . import plotting

    t_start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[str] = []
    prog = _Progress(total=8)
    timings: dict[str, float] = {}

    def timed(label: str):
        timings[label] = round(time.perf_counter() - t_stage[0], 3)
        t_stage[0] = time.perf_counter()
        prog.done()

    t_stage = [time.perf_counter()]

    # 1. the paper's 24 scenarios, one batch, trajectories kept for the figures --------------
    prog.stage("paper scenarios (first run compiles the kernels)")
    scen_list = paper_scenarios()
    scen = {s.name: s for s in scen_list}
    keep = [paper_name("a", c, 2, agc) for c in CASES for agc in (False, True)] + \
           [paper_name("b", 1, 2, False)]
    run = run_batch(scen_list, record=True, keep=keep)
    bad = {n: s for n, s in run.status.items() if s != "ok"}
    if bad:
        raise RuntimeError(f"paper scenarios failed: {bad}")
    m = run.metrics
    metrics_df = pd.DataFrame([{"scenario": n, **m[n]} for n in m])
    _write_csv(out, "metrics_paper_scenarios.csv", metrics_df, written)
    t3 = build_table3(m, "aggregate")
    timed("paper scenarios")

    # 2. network ------------------------------------------------------------------------------
    prog.stage("network model")
    net_run, net_note, net_dir = None, None, None
    if model in ("network", "both"):
        net_run, net_dir = network_study(), NETWORK_DIR
        if net_run is not None:
            needed = {paper_name(s, c, h, a) for s, h, a in TABLE3_BLOCKS for c in CASES}
            if needed <= set(net_run.metrics):
                t3 = pd.concat([t3, build_table3(net_run.metrics, "network")], ignore_index=True)
            else:
                have = [b for b in TABLE3_BLOCKS
                        if all(paper_name(b[0], c, b[1], b[2]) in net_run.metrics for c in CASES)]
                if have:      # the network model has no AGC: only the paper's own variant
                    t3 = pd.concat([t3, build_table3(net_run.metrics, "network", have)],
                                   ignore_index=True)
    if model == "network":
        t3 = t3[t3.model == "network"] if (t3.model == "network").any() else t3
    _write_csv(out, "table3.csv", t3, written)
    timed("network model")

    # 3. Fig. 10 sweep --------------------------------------------------------------------------
    prog.stage("Fig. 10 sweep")
    fig10, fig10_path = fig10_table()
    for key, spec_data in fig10_sweep_specs().items():
        atomic_write_text(out / f"fig10_sweep_{key}.json", json.dumps(spec_data, indent=2) + "\n")
        written.append(f"fig10_sweep_{key}.json")
    timed("fig10 sweep")

    # 4. sensitivity to the interpretation ------------------------------------------------------
    prog.stage("sensitivity to interpretation")
    sens = sensitivity_table()
    _write_csv(out, "sensitivity.csv", sens, written)
    timed("sensitivity")

    # 5. what it would take -------------------------------------------------------------------
    prog.stage("what it would take")
    base_nadir = _num(m[paper_name("a", 1, 2, False)]["nadir_hz"])
    req_curves, req_sol = requirement_study(base_nadir, quick=quick)
    req_base = baseline_requirement(quick=quick)
    _write_csv(out, "what_it_takes.csv", req_sol, written)
    _write_csv(out, "what_it_takes_baseline.csv", req_base, written)
    timed("what it would take")

    # 6. claims and errata ---------------------------------------------------------------------
    prog.stage("claims")
    claims = claims_table(m, run, fig10, scen)
    _write_csv(out, "claims.csv", claims, written)
    atomic_write_text(out / "claims.json", json.dumps(claims.to_dict(orient="records"), indent=2,
                                                      ensure_ascii=False) + "\n")
    written.append("claims.json")
    errata, errata_src = errata_rows()
    checks = errata_checks(m, scen)
    for r in errata:
        r["check"] = _check_for(r["eq"], checks)
    atomic_write_text(out / "errata.json", json.dumps({"source": errata_src, "rows": errata},
                                                      indent=2, ensure_ascii=False) + "\n")
    written.append("errata.json")
    timed("claims")

    # 7. figures (PNG + the CSV behind each) ----------------------------------------------------
    prog.stage("figures")
    t = run.time_s
    figs: list[tuple[str, str, list[str]]] = []

    def figure(stem: str, df: pd.DataFrame, maker: Callable[[pd.DataFrame], Any], caption: str,
               extra: list[str] | None = None) -> None:
        csv = _write_csv(out, f"{stem}.csv", df, written)
        plotting.save_png(maker(df), out / f"{stem}.png")
        written.append(f"{stem}.png")
        figs.append((stem, caption, [csv] + (extra or [])))

    tra = run.traj
    figure("fig6_disturbances", pd.DataFrame({
        "time_s": t, "scenario_a_mw": tra[paper_name("a", 1, 2, False)]["p_disturbance_mw"],
        "scenario_b_mw": tra[paper_name("b", 1, 2, False)]["p_disturbance_mw"]}),
        plotting.disturbance_profiles,
        "Fig. 6 — disturbance profiles: (a) 200 MW generation trip, (b) 150 MW load step, at t = 5 s.")
    f7 = {"time_s": t}
    for c in CASES:
        f7[f"case{c}_hz"] = tra[paper_name("a", c, 2, False)]["frequency_hz"]
        f7[f"case{c}_agc_hz"] = tra[paper_name("a", c, 2, True)]["frequency_hz"]
    figure("fig7_frequency", pd.DataFrame(f7), plotting.frequency_trajectories,
           "Fig. 7 — frequency after the 200 MW trip (H = 2 s), three cases; dots mark the nadirs, "
           "the green band is the ±0.02 Hz recovery band. (a) as the paper (no AGC), (b) AGC variant.")
    f8 = {"time_s": t}
    for suffix, agc in (("", False), ("_agc", True)):
        tr = tra[paper_name("a", 3, 2, agc)]
        for key in ("p_it", "p_cool", "p_ups", "p_dc"):
            f8[f"{key}{suffix}_mw"] = tr[f"{key}_mw"]
    figure("fig8_dc_power", pd.DataFrame(f8), plotting.power_decomposition,
           "Fig. 8 — data-center power decomposition, Case 3: IT, cooling, UPS discharge and total grid draw.")
    f9 = {"time_s": t}
    for c in (2, 3):
        f9[f"case{c}_soc"] = tra[paper_name("a", c, 2, False)]["soc"]
        f9[f"case{c}_agc_soc"] = tra[paper_name("a", c, 2, True)]["soc"]
    figure("fig9_soc", pd.DataFrame(f9), plotting.ups_soc,
           "Fig. 9 — UPS state of charge, Cases 2 and 3, without and with AGC.")
    figure("fig10_sensitivity", fig10, plotting.nadir_sensitivity,
           "Fig. 10 — nadir improvement vs K_dc (10–30 MW/Hz, K_srv : K_UPS = 0.4 : 0.6) for H = 2–5 s, "
           "Scenario A, Case 3, no AGC. Computed with " + fig10_path + "; sweep specs: fig10_sweep_*.json.")
    targets = {"59.78": 59.78, "59.85": 59.85}
    figure("what_it_takes_curves", req_curves,
           lambda df: plotting.requirement_curves(df, targets),
           "Nadir vs fleet size / gain multiplier (Scenario A, H = 2 s, no AGC); dotted: the paper's nadirs.")
    if net_run is not None:
        n_traj = {c: net_run.traj.get(paper_name("a", c, 2, False)) for c in CASES}
        if all(v is not None and "bus_18_frequency_hz" in v for v in n_traj.values()):
            fn = {"time_s": net_run.time_s}
            for c in CASES:
                fn[f"case{c}_coi_hz"] = n_traj[c]["frequency_hz"]
                fn[f"case{c}_bus_hz"] = n_traj[c]["bus_18_frequency_hz"]
            figure("fig_network_bus18_vs_coi", pd.DataFrame(fn), plotting.bus_vs_coi,
                   "Network model: bus-18 frequency (dashed) vs centre-of-inertia frequency, Scenario A, H = 2 s.")
        else:
            net_note = (net_note or "") + " The network result has no `bus_18_frequency_hz` signal: " \
                                          "the bus-18 vs COI figure is missing."
    timed("figures")

    # 8. report -----------------------------------------------------------------------------
    prog.stage("report")
    elapsed = time.perf_counter() - t_start
    doc = _build_doc(model, t3, claims, errata, errata_src, sens, req_sol, req_base, fig10, figs,
                     out, net_note, net_dir, m, scen, elapsed, quick)
    atomic_write_text(out / "report.md", doc.markdown())
    atomic_write_text(out / "report.html", doc.html("dcffr — reproduction of Tao & Gadh"))
    written += ["report.md", "report.html"]
    manifest = {"dcffr_version": __version__, "model": model, "quick": quick,
                "runtime_s": round(time.perf_counter() - t_start, 2), "stage_runtime_s": timings,
                "network_note": net_note, "fig10_code_path": fig10_path, "errata_source": errata_src,
                "files": sorted(set(written)) + ["manifest.json"],
                "scenario_hashes": {n: s.hash() for n, s in scen.items()}}
    atomic_write_text(out / "manifest.json", json.dumps(manifest, indent=2) + "\n")
    timed("report")
    prog.close()
    print(f"wrote {out / 'report.html'} ({manifest['runtime_s']:.1f} s)", file=sys.stderr)
    return manifest


def _network_summary(t3: pd.DataFrame) -> list[str]:
    """One summary line for the IEEE 39-bus network model, from its Table 3 rows (if run)."""
    rows = t3[(t3.model == "network") & (t3.scenario == "A") & (t3.inertia_h_s == 2)
              & (~t3.agc) & (t3.metric == "nadir_hz")].sort_values("case")
    if len(rows) != len(CASES):
        return []
    nad = rows.project.to_numpy()
    return [f"IEEE 39-bus network model (Scenario A as a 200 MW mechanical-power step on the bus-38 "
            f"unit, H = 2 s, data center driven by its bus-18 meter): COI nadir {nad[0]:.3f} / "
            f"{nad[1]:.3f} / {nad[2]:.3f} Hz for cases 1/2/3, an improvement of "
            f"{1000 * (nad[2] - nad[0]):.1f} mHz — the same conclusion as the aggregate model."]


def _build_doc(model, t3, claims, errata, errata_src, sens, req_sol, req_base, fig10, figs, out,
               net_note, net_dir, m, scen, elapsed, quick) -> Doc:
    d = Doc()
    s3 = scen[paper_name("a", 3, 2, False)]
    g, dc = s3.grid, s3.datacenters[0]
    d.h(1, "Reproduction of Tao & Gadh, “Fast Frequency Response Potential of Data Centers”")
    d.p(f"Generated by `dcffr reproduce` (dcffr {__version__}, model = {model}"
        f"{', quick mode' if quick else ''}). Every number below comes from the shipped scenarios in "
        "`src/dcffr/cases/paper/` (or one documented change of them), simulated with the corrected "
        "physics of `docs/model.md`; nothing is tuned to match the paper. The CSV/JSON next to this "
        "file hold every table and figure (re-plot with `dcffr.plotting` without re-simulating).")
    n_rep = int((claims.verdict == "reproduced").sum())
    n_not = int((claims.verdict == "not reproduced").sum())
    n_nc = int((claims.verdict == "not checkable").sum())
    a = table3_values(m, "a", 2, False)
    d.h(2, "Summary", "summary")
    d.ul([f"Scenario A, H = 2 s (no AGC, as the paper): nadir {a[1]['nadir_hz']:.3f} / "
          f"{a[2]['nadir_hz']:.3f} / {a[3]['nadir_hz']:.3f} Hz for cases 1/2/3 (paper 59.66 / 59.78 / 59.85 Hz); "
          f"the data center improves the nadir by {1000 * a[3]['nadir_improvement_hz']:.1f} mHz (paper 190 mHz).",
          f"Claims: {n_rep} reproduced, {n_not} not reproduced, {n_nc} not checkable (of {len(claims)}).",
          f"K_dc = 25 MW/Hz is {25 * F0_HZ / g.base_mw:.3f} pu/pu on {g.base_mw:g} MW, about "
          f"{100 * 25 * F0_HZ / g.base_mw / (1 / g.governor[0].droop_pu):.1f} % of the governors' 1/R; a "
          "single 20 MW data center cannot move the nadir of a 200 MW loss by tenths of a hertz.",
          "Without AGC the frequency settles ≈ 0.094 Hz low, outside the ±0.02 Hz band: no case ever "
          "“recovers”. The paper's recovery times need secondary control; the AGC variant is shown beside.",
          ] + _network_summary(t3) + ([f"**{net_note}**"] if net_note else []))

    # interpretation
    d.h(2, "Interpretation of ambiguous parameters", "interpretation")
    d.p(f"Per-unit base {g.base_mw:g} MW (the system's ≈ 6.1 GW; the paper's S_base = 100 MVA is "
        f"inconsistent with H = 2–4 s), D = {g.damping_pu} pu/pu on that base (≈ {g.damping_pu * g.base_mw / F0_HZ:.0f} MW/Hz; "
        f"the paper writes 0.8 p.u./Hz), TGOV1 governors with the bundled IEEE 39 DYR constants "
        f"(T1 = {g.governor[0].t1_s} s, T2 = {g.governor[0].t2_s} s, T3 = {g.governor[0].t3_s} s, R = {g.governor[0].droop_pu}), "
        f"UPS inverter rated at the IT load ({dc.ups_power_max_mw():.1f} MW), "
        f"{dc.it_curtailable_mw():.1f} MW of curtailable IT power, SOC window 20–80 % starting at 80 %. "
        "Full list: `docs/model.md` §4. Sensitivity of the key numbers to these readings "
        "(Scenario A, H = 2 s; one change at a time):")
    d.table(["Alternative", "Meaning", "Status", "Nadir C1 [Hz]", "Nadir C3 [Hz]", "Improvement C3 [mHz]",
             "RoCoF [Hz/s]", "Recovery C1, AGC [s]", "Recovery C3, AGC [s]", "Task delay C3 [%]"],
            [[r.alternative, r.meaning, r.status, fmt(r.nadir_case1_hz, 3), fmt(r.nadir_case3_hz, 3),
              fmt(1000 * r.nadir_improvement_case3_hz, 1), fmt(r.rocof_max_hz_per_s, 3),
              fmt(r.recovery_case1_agc_s, 2), fmt(r.recovery_case3_agc_s, 2), fmt(r.task_delay_case3_pct, 2)]
             for r in sens.itertuples()], table_id="sensitivity")
    d.p("Data: `sensitivity.csv`. A diverged row means the reading makes the model leave its validity "
        "range (|ω| > 0.25 pu): it cannot be what the paper simulated.")

    # Table 3
    d.h(2, "Table 3: paper vs project", "table3")
    d.p("Columns per case: the paper's value, the project's value and project − paper. The paper gives "
        "Table 3 only for Scenario A, H = 2 s (and does not mention AGC); other blocks have no paper "
        "column values. Energy delivered = ∫(P_dc,0 − P_dc) dt over the event window (net of rebound); "
        "average UPS power = mean P_ups while the controller is active; task delay = deferred IT energy "
        "÷ nominal IT energy in the window; “never” = not within ±0.02 Hz at the end of the 60 s run. "
        "Data: `table3.csv`.")
    for mdl in dict.fromkeys(t3.model):
        for s, h, agc in TABLE3_BLOCKS:
            if t3[(t3.model == mdl) & (t3.scenario == s.upper()) & (t3.inertia_h_s == h) & (t3.agc == agc)].empty:
                continue
            header, rows, keys = table3_doc_rows(t3, mdl, s, h, agc)
            d.table(header, rows, table_id=table3_id(mdl, s, h, agc), row_keys=keys,
                    caption=f"{mdl} model — Scenario {s.upper()} "
                            f"({'200 MW generation trip' if s == 'a' else '150 MW load step'}), H = {h} s, "
                            f"{'AGC variant' if agc else 'no AGC (as the paper)'}")
    if net_note:
        d.note(net_note)

    # figures
    d.h(2, "Figures (redrawn from simulation)", "figures")
    for stem, caption, files in figs:
        d.figure(out / f"{stem}.png", caption, files)
    if net_note:
        d.note(net_note + " (bus-18 vs COI figure not drawn)")

    # claims
    d.h(2, "Claims checked", "claims")
    d.p(f"Verdicts: reproduced = within ±{TOL_HZ} Hz for frequencies, ±{100 * TOL_REL:.0f} % otherwise "
        f"(times: ±max({TOL_S} s, 10 %)), or the stated inequality holds; not checkable = the statement "
        "is a model input or an extrapolation. Scenario A, H = 2 s, no AGC unless stated. Data: "
        "`claims.csv`, `claims.json`.")
    d.table(["ID", "Where", "Claim", "Paper", "Project", "Verdict", "Reason (computed)"],
            [[r.id, r.where, r.claim, r.paper_value, r.project_value, f"**{r.verdict}**", r.reason]
             for r in claims.itertuples()], table_id="claims", row_keys=list(claims.id))

    # errata
    d.h(2, "Errata: the paper's equations as corrected", "errata")
    d.p(f"Source: {errata_src}. The last column is a number computed from the shipped Scenario A "
        "(H = 2 s) that shows the problem. Note on eq. 12: substituting eq. 11 as written "
        "(ΔP_dc = −K_dc Δf) into eq. 3 (−P_dc on the right) gives exactly the paper's "
        "“+K_dc Δf − DΔf”, i.e. effective damping D − K_dc; the algebra is right, the sign of eq. 11 "
        "(inherited from eqs. 8 and 9) is wrong, and the text's “D + K_dc” only follows with "
        "ΔP_dc = +K_dc Δf.")
    d.table(["Eq.", "Paper", "Problem", "Implemented", "Check (computed)"],
            [[r["eq"], r["paper"], r["problem"], r["implemented"], r.get("check", "")] for r in errata],
            table_id="errata")

    # what it would take
    d.h(2, "What it would take", "what-it-takes")
    d.p("For each paper nadir not reproduced (Scenario A, H = 2 s, no AGC), the smallest change found "
        "by a log sweep and a refined sweep inside the bracket (batched simulate calls), read at the "
        "solution; ‘binding limits’ are the limits the solution hits. Targets are either the paper's "
        "absolute nadir or the paper's improvement added to the project's baseline. Data: "
        "`what_it_takes.csv`, `what_it_takes_curves.csv`.")
    d.table(["Method", "Case", "Target", "Reached", "x", "K_dc [MW/Hz]", "Facility [MW]", "UPS rating [MW]",
             "UPS peak [MW]", "UPS energy used [MWh]", "IT reduction [MW]", "SOC min", "Binding limits"],
            [[REQ_METHODS[r.method][0], str(r.case), r.target, "yes" if r.reached else "no (best)",
              fmt(r.x, 1), fmt(r.k_dc_mw_per_hz, 0), fmt(r.facility_mw, 0), fmt(r.ups_rating_mw, 0),
              fmt(r.ups_power_peak_mw, 1), fmt(r.ups_energy_used_mwh, 3), fmt(r.it_reduction_peak_mw, 1),
              fmt(r.soc_min, 3), r.binding_limits] for r in req_sol.itertuples()], table_id="what-it-takes")
    d.p("Case 1 has no data center: the paper's 59.66 Hz is a property of its grid model. One grid "
        "parameter at a time that would give it (Data: `what_it_takes_baseline.csv`):")
    d.table(["Parameter", "Value for 59.66 Hz", "Range searched", "Nadir range [Hz]"],
            [[r.parameter, fmt(r.value_for_59_66_hz, 2), r.range_searched, r.nadir_range_hz]
             for r in req_base.itertuples()], table_id="what-it-takes-baseline")

    d.h(2, "Files", "files")
    d.p("Every table and figure above has its data next to this report: `table3.csv`, `claims.csv`, "
        "`claims.json`, `errata.json`, `sensitivity.csv`, `what_it_takes*.csv`, `fig*.csv`, "
        "`metrics_paper_scenarios.csv`, `manifest.json` (version, runtimes, scenario hashes).")
    d.p(f"Simulation time for this report: {elapsed:.1f} s.")
    return d
