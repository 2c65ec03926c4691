"""``dcffr reproduce``: run the studies, write their tables and figures, then the report.

Steps (each timed into ``manifest.json``): paper scenarios → network model → Fig. 10 sweep →
sensitivity → what it would take → illustrative grids (issue #12 §5) → fleet requirement (issue 14
§5) → claims and errata →
figures → report. Every file goes
through the one atomic writer, :mod:`dcffr.io.files` (figures by :func:`dcffr.plotting.save_png`).
"""

from __future__ import annotations

import contextlib
import json
import sys
import time
from pathlib import Path

import pandas as pd
from tqdm import tqdm

from .. import __version__, plotting
from ..io.files import atomic_write_text
from .claims import claims_table, errata_checks
from .data import CASES, ERRATA_SOURCE, TABLE3_PAPER, load_errata, paper_name
from .illustrative import illustrative_study
from .plotting import fleet_requirement_figure, illustrative_figure
from .sections import ReportContent, build_document
from .studies import (FIG10_CODE_PATH, NETWORK_MACHINES, Run, as_float, baseline_requirement,
                      build_table3, bus_vs_coi_analysis, fig10_sweep_specs, fig10_table,
                      network_blocks, network_study, paper_scenarios, requirement_study, run_batch,
                      sensitivity_table)
from .what_it_takes import fleet_requirement_study

MODELS = ("aggregate", "network", "both")
#: how the figures name each network machine set (Table 3 label -> title)
NETWORK_MACHINE_TITLES = {"network": "classical machines",
                          "network_full": "full machines: GENROU, IEEEX1, IEEEST"}
REPORT_TITLE = "dcffr — reproduction of Tao & Gadh"


class _Output:
    """The output folder; remembers every file written (for the manifest)."""

    def __init__(self, path: Path):
        self.path = path
        self.written: list[str] = []
        path.mkdir(parents=True, exist_ok=True)

    def text(self, name: str, text: str) -> str:
        atomic_write_text(self.path / name, text)
        self.written.append(name)
        return name

    def csv(self, name: str, df: pd.DataFrame) -> str:
        return self.text(name, df.to_csv(index=False, float_format="%.10g"))

    def json(self, name: str, data, ensure_ascii: bool = True) -> str:
        return self.text(name, json.dumps(data, indent=2, ensure_ascii=ensure_ascii) + "\n")


class _Stages:
    """Progress bar on stderr and the runtime [s] of each stage."""

    def __init__(self, total: int):
        self.bar = tqdm(total=total, file=sys.stderr, desc="reproduce", unit="step",
                        bar_format="{desc}: {percentage:3.0f}%|{bar}| {n}/{total} [{elapsed}] {postfix}")
        self.runtime_s: dict[str, float] = {}

    @contextlib.contextmanager
    def stage(self, label: str, status: str | None = None):
        t0 = time.perf_counter()
        self.bar.set_postfix_str(status or label)
        self.bar.refresh()
        yield
        self.runtime_s[label] = round(time.perf_counter() - t0, 3)
        self.bar.update(1)


def _paper_study(out: _Output) -> tuple[dict, Run]:
    """The 24 paper scenarios in one batch, trajectories kept for the figures and claims."""
    scenario_list = paper_scenarios()
    keep = [paper_name("a", c, 2, agc) for c in CASES for agc in (False, True)] + \
           [paper_name("b", 1, 2, False)]
    run = run_batch(scenario_list, record=True, keep=keep)
    failed = {n: s for n, s in run.status.items() if s != "ok"}
    if failed:
        raise RuntimeError(f"paper scenarios failed: {failed}")
    out.csv("metrics_paper_scenarios.csv",
            pd.DataFrame([{"scenario": n, **run.metrics[n]} for n in run.metrics]))
    return {s.name: s for s in scenario_list}, run


def _table3(out: _Output, model: str, run: Run) -> tuple[pd.DataFrame, dict[str, Run]]:
    """table3.csv: the aggregate blocks, and the network ones on every machine set of
    :data:`NETWORK_MACHINES` (classical and full) when the network model is asked for; returns
    the network runs by their Table 3 label."""
    t3 = build_table3(run.metrics, "aggregate")
    network_runs: dict[str, Run] = {}
    if model in ("network", "both"):
        for machines, (_, label) in NETWORK_MACHINES.items():
            network_runs[label] = network_study(machines)
            t3 = pd.concat([t3, build_table3(network_runs[label].metrics, label,
                                             network_blocks(network_runs[label]))],
                           ignore_index=True)
        if model == "network":
            t3 = t3[t3.model != "aggregate"]
    out.csv("table3.csv", t3)
    return t3, network_runs


def _network_analysis(out: _Output, network_runs: dict[str, Run]) -> pd.DataFrame | None:
    """network_bus18_vs_coi.csv: the bus-18 vs COI swing and the deadband logic on each machine
    set (:func:`~dcffr.paper.studies.bus_vs_coi_analysis`); None without the network model."""
    if not network_runs:
        return None
    analysis = bus_vs_coi_analysis(network_runs)
    out.csv("network_bus18_vs_coi.csv", analysis)
    return analysis


def _fig10(out: _Output) -> pd.DataFrame:
    fig10 = fig10_table()
    for key, spec_data in fig10_sweep_specs().items():
        out.json(f"fig10_sweep_{key}.json", spec_data)
    return fig10


def _errata(out: _Output, metrics: dict, scenarios: dict) -> list[dict[str, str]]:
    """errata.json: errata.csv with a computed check per row."""
    checks = errata_checks(metrics, scenarios)
    rows = [{**row, "check": checks[row["eq"]]} for row in load_errata()]
    out.json("errata.json", {"source": ERRATA_SOURCE, "rows": rows}, ensure_ascii=False)
    return rows


def _figures(out: _Output, run: Run, network_runs: dict[str, Run], fig10: pd.DataFrame,
             requirement_curves: pd.DataFrame) -> list[tuple[str, str, list[str]]]:
    """Every figure as PNG plus the CSV behind it; returns (stem, caption, data files)."""
    figures: list[tuple[str, str, list[str]]] = []

    def figure(stem: str, df: pd.DataFrame, maker, caption: str) -> None:
        csv = out.csv(f"{stem}.csv", df)
        plotting.save_png(maker(df), out.path / f"{stem}.png")
        out.written.append(f"{stem}.png")
        figures.append((stem, caption, [csv]))

    t, traj = run.time_s, run.traj
    figure("fig6_disturbances", pd.DataFrame({
        "time_s": t, "scenario_a_mw": traj[paper_name("a", 1, 2, False)]["p_disturbance_mw"],
        "scenario_b_mw": traj[paper_name("b", 1, 2, False)]["p_disturbance_mw"]}),
        plotting.disturbance_profiles,
        "Fig. 6 — disturbance profiles: (a) 200 MW generation trip, (b) 150 MW load step, at t = 5 s.")
    frequency = {"time_s": t}
    for c in CASES:
        frequency[f"case{c}_hz"] = traj[paper_name("a", c, 2, False)]["frequency_hz"]
        frequency[f"case{c}_agc_hz"] = traj[paper_name("a", c, 2, True)]["frequency_hz"]
    figure("fig7_frequency", pd.DataFrame(frequency), plotting.frequency_trajectories,
           "Fig. 7 — frequency after the 200 MW trip (H = 2 s), three cases; dots mark the nadirs, "
           "the green band is the ±0.02 Hz recovery band. (a) as the paper (no AGC), (b) AGC variant.")
    power = {"time_s": t}
    for suffix, agc in (("", False), ("_agc", True)):
        tr = traj[paper_name("a", 3, 2, agc)]
        for key in ("p_it", "p_cool", "p_ups", "p_dc"):
            power[f"{key}{suffix}_mw"] = tr[f"{key}_mw"]
    figure("fig8_dc_power", pd.DataFrame(power), plotting.power_decomposition,
           "Fig. 8 — data-center power decomposition, Case 3: IT, cooling, UPS discharge and total grid draw.")
    soc = {"time_s": t}
    for c in (2, 3):
        soc[f"case{c}_soc"] = traj[paper_name("a", c, 2, False)]["soc"]
        soc[f"case{c}_agc_soc"] = traj[paper_name("a", c, 2, True)]["soc"]
    figure("fig9_soc", pd.DataFrame(soc), plotting.ups_soc,
           "Fig. 9 — UPS state of charge, Cases 2 and 3, without and with AGC.")
    figure("fig10_sensitivity", fig10, plotting.nadir_sensitivity,
           "Fig. 10 — nadir improvement vs K_dc (10–30 MW/Hz, K_srv : K_UPS = 0.4 : 0.6) for H = 2–5 s, "
           "Scenario A, Case 3, no AGC. Computed with " + FIG10_CODE_PATH
           + "; sweep specs: fig10_sweep_*.json.")
    paper_nadirs = {f"{TABLE3_PAPER['nadir_hz'][c]:.2f}": TABLE3_PAPER["nadir_hz"][c] for c in (2, 3)}
    figure("what_it_takes_curves", requirement_curves,
           lambda df: plotting.requirement_curves(df, paper_nadirs),
           "Nadir vs fleet size / gain multiplier (Scenario A, H = 2 s, no AGC); dotted: the paper's nadirs.")
    for label, network_run in network_runs.items():
        bus = {"time_s": network_run.time_s}
        for c in CASES:
            tr = network_run.traj[paper_name("a", c, 2, False)]
            bus[f"case{c}_coi_hz"] = tr["frequency_hz"]
            bus[f"case{c}_bus_hz"] = tr["bus_18_frequency_hz"]
        machines = NETWORK_MACHINE_TITLES[label]
        stem = "fig_" + label + "_bus18_vs_coi"       # fig_network_…, fig_network_full_…
        figure(stem, pd.DataFrame(bus), lambda df, m=machines: plotting.bus_vs_coi(df, machines=m),
               f"Network model ({machines}): bus-18 frequency (dashed) vs centre-of-inertia "
               "frequency, Scenario A, H = 2 s.")
    return figures


def _illustrative(out: _Output) -> pd.DataFrame:
    """The illustrative 50 Hz grids: one batched call, its table, traces and figure."""
    table, traces = illustrative_study()
    failed = table[table.status != "ok"]
    if not failed.empty:
        raise RuntimeError(f"illustrative scenarios failed: {dict(zip(failed.scenario, failed.status))}")
    out.csv("illustrative_grids.csv", table)
    out.csv("illustrative_grids_frequency.csv", traces)
    plotting.save_png(illustrative_figure(table, traces), out.path / "illustrative_grids.png")
    out.written.append("illustrative_grids.png")
    return table


def _fleet_requirement(out: _Output) -> dict:
    """What it would take at fleet scale (issue 14 §5): tables, H* and the figure."""
    study = fleet_requirement_study()
    out.csv("what_it_takes_fleet.csv", study["table"])
    out.csv("what_it_takes_fleet_scan.csv", study["scan"])
    out.json("what_it_takes_fleet.json", {"h_star_s": study["h_star_s"],
                                          "h_bracket_s": list(study["h_bracket_s"]),
                                          "central_update_interval_s": study["update_interval_s"],
                                          "batched_calls": study["calls"]})
    plotting.save_png(fleet_requirement_figure(study["table"], study["scan"]),
                      out.path / "what_it_takes_fleet.png")
    out.written.append("what_it_takes_fleet.png")
    return study


def reproduce(out_dir: Path | str, model: str = "both", quick: bool = False) -> dict:
    """Redo the paper's case study and write the report into ``out_dir``.

    model: "aggregate", "network" or "both" (which Table 3 blocks and figures; the claims are
    judged on the aggregate model). quick: fewer search points (tests). Returns the manifest.
    """
    if model not in MODELS:
        raise ValueError(f"model = {model!r}: must be 'aggregate', 'network' or 'both'")
    t_start = time.perf_counter()
    out = _Output(Path(out_dir))
    stages = _Stages(total=10)

    with stages.stage("paper scenarios", "paper scenarios (first run compiles the kernels)"):
        scenarios, run = _paper_study(out)
        metrics = run.metrics
    with stages.stage("network model", "network model (classical and full machines)"):
        t3, network_runs = _table3(out, model, run)
        network_analysis = _network_analysis(out, network_runs)
    with stages.stage("fig10 sweep", "Fig. 10 sweep"):
        fig10 = _fig10(out)
    with stages.stage("sensitivity", "sensitivity to interpretation"):
        sensitivity = sensitivity_table()
        out.csv("sensitivity.csv", sensitivity)
    with stages.stage("what it would take"):
        base_nadir_hz = as_float(metrics[paper_name("a", 1, 2, False)]["nadir_hz"])
        requirement_curves, requirements = requirement_study(base_nadir_hz, quick=quick)
        baseline = baseline_requirement(quick=quick)
        out.csv("what_it_takes.csv", requirements)
        out.csv("what_it_takes_baseline.csv", baseline)
    with stages.stage("illustrative grids", "illustrative 50 Hz grids (contracted products)"):
        illustrative = _illustrative(out)
    with stages.stage("fleet requirement", "what it would take at fleet scale (issue 14 §5)"):
        fleet_requirement = _fleet_requirement(out)
    with stages.stage("claims"):
        claims = claims_table(metrics, run, fig10, scenarios)
        out.csv("claims.csv", claims)
        out.json("claims.json", claims.to_dict(orient="records"), ensure_ascii=False)
        errata = _errata(out, metrics, scenarios)
    with stages.stage("figures"):
        figures = _figures(out, run, network_runs, fig10, requirement_curves)
    with stages.stage("report"):
        content = ReportContent(model=model, quick=quick, metrics=metrics, scenarios=scenarios,
                                table3=t3, sensitivity=sensitivity, requirements=requirements,
                                baseline_requirement=baseline, claims=claims, errata=errata,
                                figures=figures, out=out.path,
                                elapsed_s=time.perf_counter() - t_start,
                                illustrative=illustrative, fleet_requirement=fleet_requirement,
                                network_analysis=network_analysis)
        doc = build_document(content)
        out.text("report.md", doc.markdown())
        out.text("report.html", doc.html(REPORT_TITLE))
        manifest = {"dcffr_version": __version__, "model": model, "quick": quick,
                    "runtime_s": round(time.perf_counter() - t_start, 2),
                    "stage_runtime_s": stages.runtime_s,
                    "network_note": None,          # kept for readers of earlier manifests
                    "fig10_code_path": FIG10_CODE_PATH, "errata_source": ERRATA_SOURCE,
                    "files": sorted(set(out.written)) + ["manifest.json"],
                    "scenario_hashes": {n: s.hash() for n, s in scenarios.items()},
                    "illustrative_scenario_hashes": dict(zip(illustrative.scenario,
                                                             illustrative.scenario_hash))}
        out.json("manifest.json", manifest)
    stages.bar.close()
    return manifest
