"""Simulation results: named trajectories and metrics of a batch, in SI units.

``BatchResult`` holds what one solver call produced for ``n`` scenarios. Trajectories are
optional (sweeps keep metrics only). Results are plain data: tables and plots are made from
them (or from the CSV/JSON they write) without re-simulating.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .kernels.metrics import DC_METRICS, GRID_METRICS

METRIC_NAMES = GRID_METRICS + DC_METRICS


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
        """Metrics of scenario i; data-center metrics prefixed when there are several."""
        out: dict[str, float | None] = {}
        for j, name in enumerate(GRID_METRICS):
            out[name] = _clean(self.metrics_grid[i, j])
        names = self.dc_names[i]
        if len(names) == 0:
            for name in DC_METRICS:
                out[name] = None
        for d, dc in enumerate(names):
            prefix = "" if len(names) == 1 else f"{dc}_"
            for j, name in enumerate(DC_METRICS):
                out[prefix + name] = _clean(self.metrics_dc[i, d, j])
        return out

    def metrics_table(self) -> pd.DataFrame:
        """One row per scenario: status then every metric (first data center unprefixed)."""
        rows = []
        for i in range(self.n_scenarios):
            row = {"status": self.status[i]}
            row.update(self.metrics(i))
            rows.append(row)
        return pd.DataFrame(rows)


def _clean(value: float) -> float | None:
    v = float(value)
    return None if math.isnan(v) or math.isinf(v) else v


def atomic_write_text(path: Path, text: str) -> None:
    """Write a file atomically (temporary file in the same folder, then rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_run_outputs(out_dir: Path, result: BatchResult, metrics_doc: dict, i: int = 0) -> None:
    """Write ``timeseries.csv`` and ``metrics.json`` of scenario i, each atomically."""
    out_dir = Path(out_dir)
    table = result.timeseries(i)
    atomic_write_text(out_dir / "timeseries.csv", table.to_csv(index=False, float_format="%.9g"))
    atomic_write_text(out_dir / "metrics.json", json.dumps(metrics_doc, indent=2) + "\n")
