"""Outputs of ``dcffr replay``: summary.json, timeseries.parquet, PNG plots (each with the
CSV behind it) and a self-contained report.html (the project's renderer,
:mod:`dcffr.paper.document`). The CLI writes them into a staged folder that replaces ``--out``
as a whole (as ``dcffr run``: :func:`is_replay_output` recognises an earlier replay)."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pandas as pd

from .. import __version__, plotting
from ..io.files import atomic_write, atomic_write_bytes, atomic_write_text, holds_only
from ..paper.document import Doc, format_value
from .battery import SECONDS_PER_YEAR
from .delivery import MAX_FAILURES_LISTED
from .run import ReplayResult

#: the headline figures of the report table: (key, label, decimals)
HEADLINE = (("samples", "samples", 0), ("duration_s", "duration [s]", 0),
            ("analysed_time_s", "analysed (gaps left out) [s]", 0),
            ("energy_discharged_mwh", "UPS energy discharged [MWh]", 4),
            ("energy_charged_mwh", "UPS energy charged [MWh]", 4),
            ("equivalent_full_cycles", "equivalent full cycles", 3),
            ("soc_min", "lowest SOC", 4), ("time_at_soc_floor_s", "time at the SOC floor [s]", 0),
            ("temperature_min_c", "cell temperature, lowest [°C]", 2),
            ("temperature_c", "cell temperature, time-weighted mean [°C]", 2),
            ("temperature_max_c", "cell temperature, highest [°C]", 2),
            ("rainflow_cycles", "rainflow cycles", 1),
            ("capacity_fade_fraction", "capacity fade over the period", 6),
            ("years_to_80_percent", "years to 80 % capacity", 1),
            ("activations", "activations (deadband crossings)", 0),
            ("activation_duration_p95_s", "activation duration p95 [s]", 1),
            ("it_energy_deferred_mwh", "IT energy deferred [MWh]", 4),
            ("backlog_max_mwh", "largest work backlog [MWh]", 4),
            ("time_with_deferred_work_s", "time with deferred work [s]", 0),
            ("task_delay_ratio", "task-delay ratio", 5),
            ("rebound_max_draw_above_nominal_mw", "largest draw above nominal [MW]", 3),
            ("contracted_mw", "contracted MW (all services)", 3),
            ("delivery_within_tolerance_share", "delivery within tolerance (share)", 4),
            ("delivery_failures", "delivery failures", 0),
            ("availability_share", "availability (share)", 4),
            ("availability_revenue_per_year", "availability revenue per year", 0),
            ("battery_wear_cost_per_year", "battery wear per year", 0),
            ("net_value_per_year", "net value per year", 0))


REPLAY_FILES = frozenset(
    ["summary.json", "timeseries.parquet", "report.html", "delivery_failures.csv"]
    + [f"{name}.{ext}" for name in ("frequency_histogram", "soc", "rainflow", "fade_projection",
                                    "net_value", "worst_event") for ext in ("png", "csv")])


def is_replay_output(folder: Path) -> bool:
    """Whether ``folder`` holds what :func:`write_replay_outputs` writes and nothing else."""
    return holds_only(folder, "summary.json", REPLAY_FILES)


def summary_document(result: ReplayResult, extra: dict | None = None,
                     net_value_curve: list[dict] | None = None) -> dict:
    """summary.json: one flat object, or ``{"variants": [...]}`` with several lanes; with
    contracted-MW levels also ``net_value_curve`` (one row per lane and level). Each row
    carries the trace's |Δf| distribution (``frequency_histogram.csv``): the bins' lower edges
    [Hz] (the last bin is open above) and the analysed time in each [s]."""
    abs_df = {"abs_df_bin_low_hz": [float(e) for e in result.abs_df_edges_hz[:-1]],
              "abs_df_time_s": [float(x) for x in result.abs_df_time_s]}
    rows = []
    for s in result.summaries:
        row = {"dcffr_version": __version__, **s, **abs_df, **(extra or {})}
        rows.append(row)
    curve = {} if net_value_curve is None else {"net_value_curve": net_value_curve}
    if len(rows) == 1:
        return {**rows[0], **curve}
    return {"dcffr_version": __version__, "variants": rows, **curve}


def headline_rows(summaries: list[dict]) -> list[tuple[str, str, int]]:
    """The report table's rows (key, label, decimals): :data:`HEADLINE`, with each priced
    service's availability revenue (``availability_revenue_<product id>`` over the period,
    and per year when the net value is computed) after the total revenue per year."""
    products = list(dict.fromkeys(svc["product"] for s in summaries
                                  for svc in s.get("services", ())
                                  if f"availability_revenue_{svc['product']}" in s))
    per_service = []
    for pid in products:
        per_service.append((f"availability_revenue_{pid}",
                            f"availability revenue, `{pid}` (over the period)", 0))
        if any(f"availability_revenue_per_year_{pid}" in s for s in summaries):
            per_service.append((f"availability_revenue_per_year_{pid}",
                                f"availability revenue per year, `{pid}`", 0))
    k = [key for key, _, _ in HEADLINE].index("availability_revenue_per_year") + 1
    return list(HEADLINE[:k]) + per_service + list(HEADLINE[k:])


def floor_failure_text(name: str, s: dict) -> str:
    """The report's statement of a SOC floor failure (``soc_floor_failure``) of lane ``name``."""
    return (f"**FAILURE: `{name}` ran its battery onto the SOC floor** "
            f"({s['soc_floor']:g}): {s['energy_not_delivered_at_floor_mwh']:.4g} MWh requested "
            f"there was not delivered ({s['time_at_soc_floor_s']:.0f} s at the floor).")


def _tables(result: ReplayResult) -> dict[str, pd.DataFrame]:
    edges = np.array(result.abs_df_edges_hz)
    freq = pd.DataFrame({"bin_low_hz": edges[:-1], "bin_high_hz": edges[1:],
                         "time_s": result.abs_df_time_s})
    first = result.summaries[0]
    dod = np.array(first["rainflow_dod_bin_edges"])
    rain = pd.DataFrame({"dod_low": dod[:-1], "dod_high": dod[1:]})
    fade_rows = []
    for name, s in zip(result.lane_names, result.summaries):
        rain[name] = s["rainflow_cycle_counts"]
        period_a = s["analysed_time_s"] / SECONDS_PER_YEAR
        fade_rows += [(name, 0.0, 1.0), (name, period_a, 1.0 - s["capacity_fade_fraction"])]
        if s["years_to_80_percent"] is not None:
            fade_rows.append((name, s["years_to_80_percent"], 0.8))
    fade = pd.DataFrame(fade_rows, columns=["variant", "years", "capacity"])
    soc_cols = ["time_s"] + [c for c in result.timeseries.columns if "soc_m" in c]
    return {"frequency_histogram": freq, "rainflow": rain, "fade_projection": fade,
            "soc": result.timeseries[soc_cols]}


def _worst_event_table(result: ReplayResult) -> pd.DataFrame | None:
    parts = [w.assign(variant=name) for name, w in
             zip(result.lane_names, result.extras.get("worst_events", [])) if w is not None]
    return pd.concat(parts, ignore_index=True) if parts else None


def _net_value_table(doc: dict) -> pd.DataFrame | None:
    curve = doc.get("net_value_curve")
    if not curve:
        return None
    rows = doc.get("variants", [doc])
    return pd.DataFrame(curve).assign(currency=rows[0].get("currency"))


def csv_text(table: pd.DataFrame) -> str:
    """``table.to_csv(index=False, float_format="%.9g")``, the same text: a table of float
    columns without NaN (soc.csv: 5 000 rows × 1 + 2 × variants columns) is formatted by one
    ``%`` over all its values (pandas formats each value through a Python call: 5× slower);
    any other table goes through pandas."""
    values = table.to_numpy()
    plain = (values.dtype.kind == "f" and not np.isnan(values).any()
             and all(isinstance(c, str) and not set(c) & set(',"\r\n') for c in table.columns))
    if not plain or not values.size:
        return table.to_csv(index=False, float_format="%.9g")
    row = ",".join(["%.9g"] * values.shape[1]) + "\n"
    text = (row * values.shape[0]) % tuple(values.ravel().tolist())
    return ",".join(table.columns) + "\n" + text


FAILURE_COLUMNS = ("variant", "start_s", "duration_s", "worst_ratio")


def write_failures(fh, result: ReplayResult) -> None:
    """delivery_failures.csv: every failure run of every variant with contracted services
    (summary.json lists the first 100 of each), in time order per variant, read back block by
    block (:meth:`dcffr.replay.delivery.DeliveryTally.failure_rows`)."""
    fh.write(",".join(FAILURE_COLUMNS) + "\n")
    rows_of = result.extras["failure_rows"]
    for b in result.extras["failure_lanes"]:
        name = result.lane_names[b]
        quoted = f'"{name.replace(chr(34), 2 * chr(34))}"' if set(name) & set(',"\r\n') else name
        line = quoted.replace("%", "%%") + ",%.9g,%.9g,%.9g\n"
        for block in rows_of(b):
            fh.write((line * len(block)) % tuple(block.ravel().tolist()))


def write_replay_outputs(out_dir: str | Path, result: ReplayResult, doc: dict) -> None:
    """Write every output of a replay into ``out_dir`` (created if needed)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "summary.json", json.dumps(doc, indent=2) + "\n")

    def parquet(f):
        result.timeseries.to_parquet(f, index=False)
    atomic_write(out / "timeseries.parquet", parquet)
    if result.extras.get("failure_lanes"):
        atomic_write(out / "delivery_failures.csv", lambda fh: write_failures(fh, result),
                     binary=False)
    tables = _tables(result)
    figures = [("frequency_histogram", plotting.replay_abs_df_histogram,
                "Time per |f − f0| bin over the analysed period (gaps left out)."),
               ("soc", plotting.replay_soc, "UPS SOC, minimum and maximum per bucket of the "
                "downsampled series (timeseries.parquet)."),
               ("rainflow", plotting.replay_rainflow, "Rainflow cycles per depth of discharge."),
               ("fade_projection", plotting.replay_fade, "Capacity at the start, at the end of "
                "the period and where the projection reaches 80 % (computed points; the lines "
                "only join them).")]
    worst = _worst_event_table(result)
    if worst is not None:
        tables["worst_event"] = worst
        figures.append(("worst_event", plotting.replay_worst_event,
                        "Delivered and required power around each variant's worst scored "
                        "instant (smallest delivered ÷ required), with the tolerance line "
                        "(1 − tolerance) × required; time from the trace start."))
    net_value = _net_value_table(doc)
    if net_value is not None:
        tables["net_value"] = net_value
        figures.append(("net_value", plotting.replay_net_value,
                        "Net value per year (availability revenue − battery wear) and revenue per "
                        "year against the contracted MW of the first service, each level "
                        "replayed (points); the lines only join them."))
    report = Doc()
    report.heading(1, "Replay of measured frequency")
    first = result.summaries[0]
    report.paragraph(f"{first['samples']} samples, median interval "
                     f"{first['sampling_interval_s']:g} s, nominal {first['nominal_hz']:g} Hz "
                     f"({first['nominal_source']}), {len(first['gaps'])} gaps "
                     f"({first['gap_time_s']:g} s, policy `{first['gap_policy']}`), frequency "
                     f"`{first['interpolation']}` between samples; dcffr {__version__}.")
    report.bullets([f"`{s['path']}` sha256 `{s['sha256']}`" for s in first["sources"]])
    for name, s in zip(result.lane_names, result.summaries):
        if s.get("soc_floor_failure"):
            report.paragraph(floor_failure_text(name, s))
    header = ["figure"] + result.lane_names
    headline = headline_rows(result.summaries)
    rows = [[label] + [format_value(s.get(key), dec) for s in result.summaries]
            for key, label, dec in headline]
    report.table(header, rows, table_id="summary", row_keys=[k for k, _, _ in headline],
                 caption="Headline figures (all of them, with units: summary.json)")
    for name, plot, caption in figures:
        csv = f"{name}.csv"
        atomic_write_text(out / csv, csv_text(tables[name]))
        fig = plot(tables[name])
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=plotting.DPI)    # fixed margins: plotting.replay_layout
        plotting.plt.close(fig)
        atomic_write_bytes(out / f"{name}.png", buf.getvalue())
        report.figure(out / f"{name}.png", caption, [csv])
    if result.extras.get("failure_lanes"):
        report.paragraph("Every delivery failure (a run of monitoring instants below the "
                         "tolerance: start, duration, worst delivered ÷ required) of each "
                         "variant: `delivery_failures.csv`; summary.json lists the first "
                         f"{MAX_FAILURES_LISTED} of each.")
    report.note("Definitions and limits of every figure: docs/replay.md.")
    atomic_write_text(out / "report.html", report.html("dcffr replay"))
