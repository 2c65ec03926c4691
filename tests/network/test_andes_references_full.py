"""The stored ANDES references of the detailed IEEE 39 cases (scripts/andes_reference_full.py):
complete, on ANDES's 10 ms time points, and flat before the event (ANDES initialised the
dynamic files of this branch consistently from the RAW's power flow)."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

DATA = Path(__file__).resolve().parents[1] / "data" / "andes"
RUNS = [f"{d}_{e}" for d in ("full", "sexs_ieeeg1") for e in ("load_step", "gen_trip", "bus_fault")]
COLUMNS = (["time_s", "frequency_hz", "bus_18_frequency_hz"]
           + [f"bus_{b}_voltage_pu" for b in range(30, 40)])


@pytest.mark.parametrize("run", RUNS)
def test_reference_file(run):
    d = pd.read_csv(DATA / f"{run}.csv")
    assert list(d.columns) == COLUMNS
    t = d.time_s.values
    assert t[0] == 0.0 and t[-1] == pytest.approx(60.0) and (np.diff(t) > 0).all()
    assert np.diff(t).max() == pytest.approx(0.01, abs=1e-9)
    pre = t < 5.0 - 1e-6
    assert np.abs(d.frequency_hz.values[pre] - 60.0).max() < 1e-9
    assert np.abs(d.bus_18_frequency_hz.values[pre] - 60.0).max() < 1e-9
    v = d[COLUMNS[3:]].values
    assert np.abs(v[pre] - v[0]).max() < 1e-9
    assert np.isfinite(d.values).all()
    assert np.abs(d.frequency_hz.values[~pre] - 60.0).max() > 5e-3    # the event acts


def test_reference_metadata():
    meta = json.loads((DATA / "full_references.json").read_text())
    assert meta["andes"].startswith("2.")
    assert sorted(meta["runs"]) == sorted(RUNS)
    assert all(r["duration_s"] == 60.0 and r["tds_run_wall_s"] > 0 for r in meta["runs"].values())
