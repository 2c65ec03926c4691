"""Simulation results: named trajectories and metrics of a batch, in SI units.

``BatchResult`` holds what one solver call produced for ``n`` scenarios. Trajectories are
optional (sweeps keep metrics only). Results are plain data: tables and plots are made from
them (or from the CSV/JSON they write) without re-simulating.

This module is the one adapter from kernel output to names: the ``<dc>_`` signal and metric
prefixes (:func:`datacenter_prefix`), the status text (:func:`status_text`) and the metrics
table (:func:`metrics_frame`) serve both grid paths and the sweeps. What every output means
and its unit: :mod:`dcffr.outputs`.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .io.files import atomic_write_text, holds_only
from .kernels.common import STATUS_DIVERGED, STATUS_OK
from .kernels.metrics import DC_METRICS, GRID_METRICS

METRIC_NAMES = GRID_METRICS + DC_METRICS


def datacenter_prefix(dc_names: tuple[str, ...], d: int, single: bool | None = None) -> str:
    """Prefix of data center ``d``'s signals and metrics: none when ``single`` (default: the
    scenario has at most one data center; for a batch's signals: each of its scenarios has),
    else ``<name>_`` (``dc<d+1>_`` for a padding slot)."""
    if single is None:
        single = len(dc_names) <= 1
    if single:
        return ""
    return f"{dc_names[d]}_" if d < len(dc_names) else f"dc{d + 1}_"


def status_text(code: int, fail_time_s: float) -> str:
    """Status of one scenario from the kernel's code: "ok" or why and when it failed."""
    if code == STATUS_OK:
        return "ok"
    if code == STATUS_DIVERGED:
        return f"diverged at t = {fail_time_s:.3f} s"
    return f"network solution failed at t = {fail_time_s:.3f} s"


def _finite_or_nan(a) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a[~np.isfinite(a)] = np.nan
    return a


def metrics_frame(metrics_grid: np.ndarray, metrics_dc: np.ndarray,
                  dc_names: tuple[tuple[str, ...], ...], status) -> pd.DataFrame:
    """One row per scenario: ``status`` then every metric (data-center metrics prefixed as
    :func:`datacenter_prefix` says; no data center: its metrics are NaN). Non-finite values
    become NaN. Scenarios may differ in their data centers; columns are the union, in order."""
    n = metrics_grid.shape[0]
    columns: dict[str, np.ndarray] = {"status": np.array(list(status), dtype=object)}
    for j, name in enumerate(GRID_METRICS):
        columns[name] = _finite_or_nan(metrics_grid[:, j])
    groups: dict[tuple[str, ...], list[int]] = {}
    for i, names in enumerate(dc_names):
        groups.setdefault(tuple(names), []).append(i)
    for names, rows in groups.items():
        slots = [(d, datacenter_prefix(names, d)) for d in range(len(names))] or [(None, "")]
        for d, prefix in slots:
            for j, name in enumerate(DC_METRICS):
                col = columns.setdefault(prefix + name, np.full(n, np.nan))
                if d is not None:
                    col[rows] = _finite_or_nan(metrics_dc[rows, d, j])
    return pd.DataFrame(columns)


@dataclass(frozen=True)
class BatchResult:
    """Output of one batched simulation.

    time_s: (n_rec,) sample times [s]; signals: name -> (n, n_rec) arrays (SI units, names
    carry the unit; data-center signals prefixed ``<dc name>_`` when a scenario has several);
    metrics_grid: (n, len(GRID_METRICS)); metrics_dc: (n, n_dc, len(DC_METRICS));
    status: per scenario "ok" or why it failed.
    """

    time_s: np.ndarray
    signals: dict[str, np.ndarray]
    metrics_grid: np.ndarray
    metrics_dc: np.ndarray
    dc_names: tuple[tuple[str, ...], ...]
    status: tuple[str, ...]

    @property
    def n_scenarios(self) -> int:
        return self.metrics_grid.shape[0]

    def ok(self, i: int = 0) -> bool:
        return self.status[i] == "ok"

    def timeseries(self, i: int = 0) -> pd.DataFrame:
        """Trajectories of scenario i as a table with a ``time_s`` column."""
        if not self.signals:
            raise ValueError("this result holds no trajectories (run with record=True)")
        cols = {"time_s": self.time_s}
        cols.update({k: v[i] for k, v in self.signals.items() if not np.all(np.isnan(v[i]))})
        return pd.DataFrame(cols)

    def metrics(self, i: int = 0) -> dict[str, float | None]:
        """Metrics of scenario i (``None`` where not finite); names as :func:`metrics_frame`."""
        row = metrics_frame(self.metrics_grid[i:i + 1], self.metrics_dc[i:i + 1],
                            self.dc_names[i:i + 1], self.status[i:i + 1]).iloc[0]
        return {k: (None if math.isnan(v) else float(v)) for k, v in row.items() if k != "status"}

    def metrics_table(self) -> pd.DataFrame:
        """One row per scenario: status then every metric (first data center unprefixed)."""
        return metrics_frame(self.metrics_grid, self.metrics_dc, self.dc_names, self.status)


RUN_FILES = ("timeseries.csv", "metrics.json")


def is_run_output(folder: Path) -> bool:
    """Whether ``folder`` holds what :func:`write_run_outputs` writes and nothing else."""
    return holds_only(folder, "metrics.json", RUN_FILES, ("dcffr_version", "scenario_hash"))


def write_run_outputs(out_dir: Path, result: BatchResult, metrics_doc: dict, i: int = 0) -> None:
    """Write ``timeseries.csv`` and ``metrics.json`` of scenario i, each atomically (the CLI
    writes them into a staging folder that replaces ``--out`` as a whole)."""
    out_dir = Path(out_dir)
    table = result.timeseries(i)
    atomic_write_text(out_dir / "timeseries.csv", table.to_csv(index=False, float_format="%.9g"))
    atomic_write_text(out_dir / "metrics.json", json.dumps(metrics_doc, indent=2) + "\n")
