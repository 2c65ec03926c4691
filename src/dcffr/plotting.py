"""Figures of the reproduction report. The only module of dcffr that imports matplotlib.

Every function takes plain tables (``pandas.DataFrame``, the same tables the report writes as
CSV next to each PNG) and returns a :class:`matplotlib.figure.Figure`; :func:`save_png` writes
it. So a reader can re-plot any figure from its CSV without re-simulating::

    import pandas as pd
    from dcffr import plotting
    fig = plotting.frequency_trajectories(pd.read_csv("out/reproduce/fig7_frequency.csv"))

Column conventions: ``time_s`` [s] and one column per curve whose name carries the unit.
The Agg backend is used (no display needed).
"""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from .io.files import atomic_write_bytes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

CASE_LABELS = {1: "Case 1: baseline (no data center FFR)", 2: "Case 2: UPS only",
               3: "Case 3: coordinated FFR (IT + UPS)"}
CASE_COLORS = {1: "#444444", 2: "#1f77b4", 3: "#d62728"}
DPI = 110

plt.rcParams.update({"font.size": 10, "axes.titlesize": 11, "axes.labelsize": 10,
                     "legend.fontsize": 8.5, "axes.grid": True, "grid.alpha": 0.3})


def save_png(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` as PNG through the one atomic writer (:mod:`dcffr.io.files`) and close it."""
    path = Path(path)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
    return path


def disturbance_profiles(df: pd.DataFrame) -> Figure:
    """Fig. 6. Columns: time_s, scenario_a_mw, scenario_b_mw (disturbance, > 0 worse for the grid)."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.4), sharey=True)
    specs = (("scenario_a_mw", "(a) Scenario A: generation trip", "lost generation [MW]"),
             ("scenario_b_mw", "(b) Scenario B: load step increase", "added load [MW]"))
    for ax, (col, title, ylabel) in zip(axes, specs):
        ax.step(df["time_s"], df[col], where="post", color="#d62728", lw=2)
        ax.set_title(title)
        ax.set_xlabel("time [s]")
        ax.set_ylabel(f"disturbance power, {ylabel}")
        ax.set_xlim(0, min(20.0, float(df["time_s"].max())))
        ax.set_ylim(-10, max(float(df[col].max()) * 1.15, 10))
    fig.suptitle("Disturbance profiles (both events at t = 5 s)")
    fig.tight_layout()
    return fig


def frequency_trajectories(df: pd.DataFrame, band_hz: float = 0.02, f0_hz: float = 60.0,
                           panels: Sequence[tuple[str, str]] = (("", "(a) as in the paper: no AGC"),
                                                                ("_agc", "(b) AGC variant"))) -> Figure:
    """Fig. 7. Columns: time_s, case{1,2,3}_hz and case{1,2,3}_agc_hz [Hz].

    Marks each nadir (dot + value) and the ±band_hz recovery band around f0.
    """
    panels = [p for p in panels if f"case1{p[0]}_hz" in df.columns]
    fig, axes = plt.subplots(1, len(panels), figsize=(6.0 * len(panels), 4.6), sharey=True,
                             squeeze=False)
    t = df["time_s"].to_numpy()
    for ax, (suffix, title) in zip(axes[0], panels):
        ax.axhspan(f0_hz - band_hz, f0_hz + band_hz, color="#2ca02c", alpha=0.15,
                   label=f"recovery band ±{band_hz:g} Hz")
        zoom = ax.inset_axes([0.42, 0.36, 0.55, 0.36])
        lines, lows = [], []
        for c in (1, 2, 3):
            col = f"case{c}{suffix}_hz"
            if col not in df.columns:
                continue
            f = df[col].to_numpy()
            k = int(np.nanargmin(f))
            for a in (ax, zoom):
                a.plot(t, f, color=CASE_COLORS[c], lw=1.6, label=CASE_LABELS[c] if a is ax else None)
                a.plot(t[k], f[k], "o", color=CASE_COLORS[c], ms=4)
            lines.append(f"C{c}: {f[k]:.3f} Hz at t = {t[k]:.2f} s")
            lows.append((t[k], f[k]))
        tk = min(x for x, _ in lows)
        fk = min(y for _, y in lows)
        zoom.set_xlim(tk - 0.6, tk + 0.9)
        zoom.set_ylim(fk - 0.004, fk + 0.016)
        zoom.set_title("zoom on the nadirs", fontsize=8)
        zoom.tick_params(labelsize=7)
        ax.text(0.42, 0.95, "nadir  " + "\n           ".join(lines), transform=ax.transAxes,
                va="top", fontsize=7.5, family="monospace")
        ax.set_title(title)
        ax.set_xlabel("time [s] (event at 5 s)")
        ax.set_ylabel("frequency [Hz]")
        ax.set_xlim(0, float(t.max()))
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.suptitle("System frequency, Scenario A (200 MW generation trip), H = 2 s")
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=8)
    return fig


def power_decomposition(df: pd.DataFrame, panels: Sequence[tuple[str, str]] = (
        ("", "(a) as in the paper: no AGC"), ("_agc", "(b) AGC variant"))) -> Figure:
    """Fig. 8. Columns: time_s, p_it_mw, p_cool_mw, p_ups_mw, p_dc_mw (+ the same with _agc) [MW]."""
    panels = [p for p in panels if f"p_dc{p[0]}_mw" in df.columns]
    fig, axes = plt.subplots(1, len(panels), figsize=(5.3 * len(panels), 4.0), sharey=True,
                             squeeze=False)
    t = df["time_s"]
    curves = (("p_it", "IT (servers)", "#1f77b4"), ("p_cool", "cooling", "#2ca02c"),
              ("p_ups", "UPS discharge (> 0)", "#ff7f0e"), ("p_dc", "total grid draw", "#000000"))
    for ax, (suffix, title) in zip(axes[0], panels):
        for key, label, color in curves:
            ax.plot(t, df[f"{key}{suffix}_mw"], color=color, lw=1.6, label=label)
        ax.set_title(title)
        ax.set_xlabel("time [s] (event at 5 s)")
        ax.set_ylabel("power [MW]")
        ax.set_xlim(0, float(t.max()))
    axes[0][0].legend(loc="center right")
    fig.suptitle("Data-center power, Scenario A, Case 3 (coordinated), H = 2 s")
    fig.tight_layout()
    return fig


def ups_soc(df: pd.DataFrame, soc_window: tuple[float, float] = (0.2, 0.8)) -> Figure:
    """Fig. 9. Columns: time_s and soc_* columns (fraction) named case{2,3}[_agc]_soc."""
    fig, ax = plt.subplots(figsize=(7.5, 4.0))
    styles = {"case2_soc": ("Case 2 (UPS only), no AGC", CASE_COLORS[2], "-"),
              "case3_soc": ("Case 3 (coordinated), no AGC", CASE_COLORS[3], "-"),
              "case2_agc_soc": ("Case 2, AGC variant", CASE_COLORS[2], "--"),
              "case3_agc_soc": ("Case 3, AGC variant", CASE_COLORS[3], "--")}
    for col, (label, color, ls) in styles.items():
        if col in df.columns:
            ax.plot(df["time_s"], 100.0 * df[col], color=color, ls=ls, lw=1.6, label=label)
    ax.set_xlabel("time [s] (event at 5 s)")
    ax.set_ylabel("UPS state of charge [%]")
    ax.set_title(f"UPS state of charge, Scenario A, H = 2 s (operating window "
                 f"{100 * soc_window[0]:.0f}–{100 * soc_window[1]:.0f} %)")
    ax.legend(loc="lower left")
    fig.tight_layout()
    return fig


def nadir_sensitivity(df: pd.DataFrame) -> Figure:
    """Fig. 10. Tidy columns: inertia_h_s, k_dc_mw_per_hz, nadir_improvement_hz."""
    fig, ax = plt.subplots(figsize=(7.0, 4.2))
    for h, grp in df.groupby("inertia_h_s"):
        grp = grp.sort_values("k_dc_mw_per_hz")
        ax.plot(grp["k_dc_mw_per_hz"], 1000.0 * grp["nadir_improvement_hz"], "o-", ms=3,
                label=f"H = {h:g} s")
    ax.set_xlabel("aggregate data-center gain K_dc [MW/Hz] (K_srv : K_UPS = 0.4 : 0.6)")
    ax.set_ylabel("nadir improvement vs. no FFR [mHz]")
    ax.set_title("Sensitivity of the nadir improvement, Scenario A, Case 3")
    ax.legend()
    fig.tight_layout()
    return fig


def bus_vs_coi(df: pd.DataFrame, bus: int = 18, machines: str = "") -> Figure:
    """Network model: bus frequency vs centre-of-inertia frequency.

    Columns: time_s and pairs case{c}_coi_hz, case{c}_bus_hz [Hz]. ``machines``: the machine
    set, named in the title (e.g. "classical machines").
    """
    fig, ax = plt.subplots(figsize=(7.5, 4.0))
    for c in (1, 2, 3):
        if f"case{c}_coi_hz" not in df.columns:
            continue
        ax.plot(df["time_s"], df[f"case{c}_coi_hz"], color=CASE_COLORS[c], lw=1.6,
                label=f"{CASE_LABELS[c]}: COI")
        ax.plot(df["time_s"], df[f"case{c}_bus_hz"], color=CASE_COLORS[c], lw=1.0, ls="--",
                label=f"{CASE_LABELS[c]}: bus {bus}")
    ax.set_xlabel("time [s] (event at 5 s)")
    ax.set_ylabel("frequency [Hz]")
    ax.set_title(f"Network model{f' ({machines})' if machines else ''}: bus {bus} vs "
                 "centre-of-inertia frequency, Scenario A, H = 2 s", fontsize=10)
    ax.legend(fontsize=7.5)
    fig.tight_layout()
    return fig


def requirement_curves(df: pd.DataFrame, targets: dict[str, float]) -> Figure:
    """'What it would take': nadir vs fleet size / gain. Tidy columns: method, case, x, nadir_hz."""
    methods = list(dict.fromkeys(df["method"]))
    fig, axes = plt.subplots(1, len(methods), figsize=(4.6 * len(methods), 3.8), squeeze=False)
    for ax, m in zip(axes[0], methods):
        sub = df[df["method"] == m]
        for c, grp in sub.groupby("case"):
            grp = grp.sort_values("x")
            ax.semilogx(grp["x"], grp["nadir_hz"], "-", color=CASE_COLORS.get(int(c), "k"),
                        label=f"case {int(c)}")
        for label, value in targets.items():
            ax.axhline(value, color="#888888", lw=0.8, ls=":")
            ax.annotate(label, (ax.get_xlim()[0], value), fontsize=7, color="#555555",
                        xytext=(2, 2), textcoords="offset points")
        ax.set_xlabel(str(sub["x_label"].iloc[0]))
        ax.set_ylabel("frequency nadir [Hz]")
        ax.set_title(str(sub["method_label"].iloc[0]), fontsize=9)
        ax.legend(loc="lower right")
    fig.tight_layout()
    return fig


def _log_y(ax) -> None:
    """Log y axis with plain tick labels (1, 10, 0.1: no mathtext, which is slow to lay out)."""
    ax.set_yscale("log")
    ax.yaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}"))
    ax.yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())


#: margins of the replay's figures [in]: y tick labels and label, x ones, the title, the edge;
#: fixed, so that their PNGs are saved without ``bbox_inches="tight"`` (one draw, not two)
REPLAY_MARGINS_IN = dict(left=0.85, bottom=0.6, top=0.4, right=0.2)
LEGEND_GAP_IN = 0.12         #: between the axes and a legend beside them [in]


def replay_layout(fig: Figure, ax=None, *, bottom_in: float | None = None) -> Figure:
    """Fixed margins in inches (:data:`REPLAY_MARGINS_IN`; ``bottom_in`` for rotated tick
    labels); with ``ax``, its legend (if any) beside the axes and the figure widened by the
    legend's measured width (the text is measured, nothing is drawn), so no label is cut."""
    m = dict(REPLAY_MARGINS_IN, **({} if bottom_in is None else {"bottom": bottom_in}))
    width, height = fig.get_size_inches()
    legend = None if ax is None else ax.get_legend()
    right = m["right"]
    if legend is not None:
        legend.set_loc("upper left")
        legend.borderaxespad = 0.0
        renderer = fig.canvas.get_renderer()
        extent = legend.get_window_extent(renderer)
        room_in, ncol = height - m["top"] - 0.05, 1
        while extent.height / fig.dpi > room_in and ncol < 8:   # columns until it fits
            ncol = max(ncol + 1, math.ceil(ncol * extent.height / fig.dpi / room_in))
            legend = ax.legend(*ax.get_legend_handles_labels(), loc="upper left", ncol=ncol,
                               borderaxespad=0.0, fontsize=legend.get_texts()[0].get_fontsize())
            extent = legend.get_window_extent(renderer)
        right = LEGEND_GAP_IN + extent.width / fig.dpi + m["right"]
        legend.set_bbox_to_anchor((1.0 + LEGEND_GAP_IN / (width - m["left"] - m["right"]), 1.0))
        width += right - m["right"]
        fig.set_size_inches(width, height)
    fig.subplots_adjust(left=m["left"] / width, right=1.0 - right / width,
                        bottom=m["bottom"] / height, top=1.0 - m["top"] / height)
    return fig


def replay_abs_df_histogram(df: pd.DataFrame) -> Figure:
    """Time per |f − f0| bin of a replayed recording. Columns: bin_low_hz, bin_high_hz
    (inf for the open last bin), time_s."""
    fig, ax = plt.subplots(figsize=(7, 3.4))
    width = float((df["bin_high_hz"] - df["bin_low_hz"]).replace(np.inf, np.nan).median())
    hours = df["time_s"] / 3600.0
    ax.bar(df["bin_low_hz"] * 1e3, hours.where(hours > 0), width=width * 1e3, align="edge",
           color="#1f77b4")
    _log_y(ax)
    ax.set_xlabel("|f − f0| [mHz] (last bar: this and above)")
    ax.set_ylabel("time [h]")
    ax.set_title("Frequency deviation over the replayed period")
    return replay_layout(fig)


def replay_soc(df: pd.DataFrame) -> Figure:
    """SOC over a replayed period from the downsampled series. Columns: time_s, and per
    variant ``<label>soc_min``, ``<label>soc_max`` (the label may be empty)."""
    fig, ax = plt.subplots(figsize=(9, 3.4))
    days = df["time_s"] / 86400.0
    for col in [c for c in df.columns if c.endswith("soc_min")]:
        label = col[:-len("soc_min")].rstrip("_") or "SOC"
        ax.fill_between(days, df[col], df[col[:-3] + "max"], step="post", alpha=0.6, lw=0.5,
                        label=f"{label} (min–max per bucket)")
    ax.set_xlabel("time [days from the start]")
    ax.set_ylabel("state of charge [1]")
    ax.set_title("UPS state of charge over the replayed period")
    ax.legend(loc="lower left")
    return replay_layout(fig, ax)


def replay_rainflow(df: pd.DataFrame) -> Figure:
    """Rainflow cycles per depth-of-discharge bin. Columns: dod_low, dod_high, then one
    column of cycle counts per variant."""
    fig, ax = plt.subplots(figsize=(7, 4.0))
    labels = [f"{a:g}–{b:g}" for a, b in zip(df["dod_low"], df["dod_high"])]
    curves = [c for c in df.columns if c not in ("dod_low", "dod_high")]
    x = np.arange(len(df))
    w = 0.8 / max(len(curves), 1)
    for j, col in enumerate(curves):
        ax.bar(x + j * w, df[col].where(df[col] > 0), width=w, label=col)
    ax.set_xticks(x + 0.4 - w / 2, labels, rotation=45, ha="right")
    _log_y(ax)
    ax.set_xlabel("depth of discharge [1]")
    ax.set_ylabel("cycles")
    ax.set_title("Rainflow cycle count (ASTM E1049)")
    if len(curves) > 1:
        ax.legend()
    return replay_layout(fig, ax, bottom_in=1.15)


def replay_fade(df: pd.DataFrame) -> Figure:
    """Capacity projection points per variant. Columns: variant, years, capacity (relative);
    the points are computed (start, end of the period, 80 %), the lines only join them."""
    fig, ax = plt.subplots(figsize=(7, 3.4))
    for name, part in df.groupby("variant", sort=False):
        ax.plot(part["years"], part["capacity"] * 100.0, "o-", label=str(name))
    ax.axhline(80.0, color="#d62728", lw=1, ls="--")
    ax.set_xlabel("time [years]")
    ax.set_ylabel("capacity [% of nominal]")
    ax.set_title("Capacity fade: replayed period and projection to 80 %")
    ax.legend()
    return replay_layout(fig, ax)


def fleet_totals(df: pd.DataFrame, fleet: str) -> Figure:
    """A fleet's totals over time (docs/fleets.md): grid frequency [Hz]; the fleet's grid draw,
    IT and UPS power [MW]; its energy-weighted SOC and the share of sites whose controller is
    active [1]. Columns: time_s, frequency_hz, <fleet>_p_dc_mw, _p_it_mw, _p_ups_mw, _soc,
    _active (``BatchResult.timeseries`` or a run's timeseries.csv)."""
    t = df["time_s"]
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 7.5), sharex=True)
    axes[0].plot(t, df["frequency_hz"], color="#000000", lw=1.4)
    axes[0].set_ylabel("frequency [Hz]")
    for key, label, color in (("p_dc", "grid draw", "#000000"), ("p_it", "IT", "#1f77b4"),
                              ("p_ups", "UPS discharge (> 0)", "#ff7f0e")):
        axes[1].plot(t, df[f"{fleet}_{key}_mw"], color=color, lw=1.4, label=label)
    axes[1].set_ylabel("fleet power [MW]")
    axes[1].legend(loc="center right", fontsize=8)
    axes[2].plot(t, df[f"{fleet}_soc"], color="#2ca02c", lw=1.4, label="SOC (energy-weighted)")
    axes[2].plot(t, df[f"{fleet}_active"], color="#9467bd", lw=1.0, label="share of sites active")
    axes[2].set_ylabel("fraction [1]")
    axes[2].set_ylim(-0.05, 1.05)
    axes[2].legend(loc="center right", fontsize=8)
    axes[2].set_xlabel("time [s]")
    axes[2].set_xlim(0, float(t.max()))
    fig.suptitle(f"Fleet {fleet!r}: totals over its sites")
    fig.tight_layout()
    return fig


def dispatch_comparison(runs: Mapping[str, pd.DataFrame], prefix: str = "") -> Figure:
    """Runs of one scenario with different measurement or dispatch (docs/measurement.md):
    grid frequency [Hz] and the data centers' grid draw [MW], one curve per run. ``runs``:
    label -> timeseries (columns time_s, frequency_hz, <prefix>p_dc_mw; ``prefix`` a fleet's
    or data center's ``name_``, empty for a single data center)."""
    fig, axes = plt.subplots(2, 1, figsize=(7.5, 5.5), sharex=True)
    for label, df in runs.items():
        axes[0].plot(df["time_s"], df["frequency_hz"], lw=1.3, label=label)
        axes[1].plot(df["time_s"], df[f"{prefix}p_dc_mw"], lw=1.3, label=label)
    axes[0].set_ylabel("frequency [Hz]")
    axes[0].legend(loc="lower right", fontsize=8)
    axes[1].set_ylabel("data-center grid draw [MW]")
    axes[1].set_xlabel("time [s]")
    t_end = max(float(df["time_s"].max()) for df in runs.values())
    axes[1].set_xlim(0, t_end)
    fig.tight_layout()
    return fig


def replay_net_value(df: pd.DataFrame) -> Figure:
    """Net value per year vs contracted MW (the replayed levels). Columns: site, datacenter,
    contracted_mw, availability_revenue_per_year, battery_wear_cost_per_year,
    net_value_per_year, currency; one curve per site and data center."""
    fig, ax = plt.subplots(figsize=(7, 3.4))
    currency = str(df["currency"].iloc[0]) if "currency" in df and len(df) else ""
    for (site, dc), part in df.groupby(["site", "datacenter"], sort=False):
        label = site if df["datacenter"].nunique() == 1 else f"{site}/{dc}"
        line, = ax.plot(part["contracted_mw"], part["net_value_per_year"], "o-",
                        label=f"{label}: net value")
        ax.plot(part["contracted_mw"], part["availability_revenue_per_year"], ":",
                color=line.get_color(), label=f"{label}: availability revenue")
    ax.axhline(0.0, color="#555555", lw=0.8)
    ax.set_xlabel("contracted MW of the first service [MW]")
    ax.set_ylabel(f"per year [{currency}]")
    ax.set_title("Net value (availability revenue − battery wear) per year")
    ax.legend(fontsize=7)
    return replay_layout(fig, ax)


#: the worst-event figure: panels per row at most, and each panel's size [in]
WORST_EVENT_COLUMNS = 4
WORST_EVENT_PANEL_IN = (3.4, 2.2)


def replay_worst_event(df: pd.DataFrame) -> Figure:
    """Delivered vs required power around the worst scored instant, one panel per variant in
    rows of at most WORST_EVENT_COLUMNS, one legend for all. Columns: variant, time_s,
    required_mw, delivered_mw, envelope_low_mw."""
    names = list(dict.fromkeys(df["variant"]))
    ncols = min(WORST_EVENT_COLUMNS, len(names))
    nrows = -(-len(names) // ncols)
    legend_in = 0.35
    top_in = REPLAY_MARGINS_IN["top"] + legend_in
    width = ncols * WORST_EVENT_PANEL_IN[0] + REPLAY_MARGINS_IN["left"] + REPLAY_MARGINS_IN["right"]
    height = nrows * WORST_EVENT_PANEL_IN[1] + top_in + REPLAY_MARGINS_IN["bottom"]
    fig, axes = plt.subplots(nrows, ncols, figsize=(width, height), squeeze=False)
    for ax, name in zip(axes.flat, names):
        part = df[df["variant"] == name]
        ax.step(part["time_s"], part["required_mw"], where="post", color="#555555",
                label="required")
        ax.fill_between(part["time_s"], part["envelope_low_mw"], part["required_mw"],
                        step="post", color="#cccccc", alpha=0.6, label="tolerance")
        ax.step(part["time_s"], part["delivered_mw"], where="post", color="#1f77b4",
                label="delivered")
        ax.set_title(name, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.locator_params(nbins=4)
    for ax in axes.flat[len(names):]:
        ax.set_visible(False)
    for ax in axes[:, 0]:
        ax.set_ylabel("power [MW]", fontsize=8)
    for ax in axes[-1, :]:
        ax.set_xlabel("time [s from the trace start]", fontsize=8)
    fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="upper center", ncol=3,
               fontsize=8, frameon=False, bbox_to_anchor=(0.5, 1.0 - 0.1 / height))
    fig.subplots_adjust(left=REPLAY_MARGINS_IN["left"] / width,
                        right=1.0 - REPLAY_MARGINS_IN["right"] / width,
                        bottom=REPLAY_MARGINS_IN["bottom"] / height, top=1.0 - top_in / height,
                        wspace=0.35, hspace=0.55)
    return fig


def trip_comparison(runs: dict[str, pd.DataFrame], prefix: str = "") -> Figure:
    """A data-center trip (docs/datacenter-trip.md) with and without the remaining sites'
    response: grid frequency [Hz] and the sites' grid draw and UPS power [MW] per run.
    ``runs``: label -> timeseries (columns time_s, frequency_hz, <prefix>p_dc_mw,
    <prefix>p_ups_mw; ``prefix`` is ``<name>_`` when a scenario has several data centers)."""
    fig, axes = plt.subplots(2, 1, figsize=(7.5, 5.5), sharex=True)
    colors = ("#000000", "#d62728", "#1f77b4", "#2ca02c")
    for (label, df), color in zip(runs.items(), colors):
        t = df["time_s"]
        axes[0].plot(t, df["frequency_hz"], color=color, lw=1.4, label=label)
        axes[1].plot(t, df[f"{prefix}p_dc_mw"], color=color, lw=1.4, label=f"grid draw, {label}")
        axes[1].plot(t, df[f"{prefix}p_ups_mw"], color=color, lw=1.0, ls="--",
                     label=f"UPS (> 0 discharging), {label}")
    axes[0].set_ylabel("frequency [Hz]")
    axes[0].legend(loc="best", fontsize=8)
    axes[1].set_ylabel("data centers [MW]")
    axes[1].legend(loc="best", fontsize=7)
    axes[1].set_xlabel("time [s]")
    axes[1].set_xlim(0, float(max(df["time_s"].max() for df in runs.values())))
    fig.suptitle("Data-center load lost: with and without the remaining sites' response")
    fig.tight_layout()
    return fig
