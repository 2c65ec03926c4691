"""Network scenario files through the public API and the CLI (glue in dcffr.network.from_scenario)."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dcffr import ScenarioError, load_scenario, scenario_from_dict, simulate
from dcffr.cli import main

CASES = Path(__file__).resolve().parents[1] / "src" / "dcffr" / "cases" / "paper_network"


def test_all_shipped_network_scenarios_run_in_one_batch():
    files = sorted(CASES.glob("*.toml"))
    assert len(files) == 12
    r = simulate([load_scenario(p) for p in files], record=False)
    assert all(s == "ok" for s in r.status)
    table = r.metrics_table()
    assert table["nadir_hz"].between(59.0, 60.0).all()
    case1 = [i for i, p in enumerate(files) if "case1" in p.stem]
    assert (table.loc[case1, "dc_energy_mwh"] == 0.0).all()


def test_network_cli_run_writes_bus_frequencies(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["run", str(CASES / "scenario_a_case3_h2.toml"), "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    ts = pd.read_csv(out / "timeseries.csv")
    for col in ("time_s", "frequency_hz", "bus_18_frequency_hz", "bus_38_frequency_hz",
                "p_dc_mw", "p_ups_mw", "soc"):
        assert col in ts.columns
    assert doc["metrics"]["nadir_hz"] == pytest.approx(ts["frequency_hz"][ts.time_s >= 5].min())
    # the data center responds to its own (bus 18) frequency
    assert np.max(np.abs(ts["f_meas_dev_hz"] - (ts["bus_18_frequency_hz"] - 60.0))) < 1e-6  # CSV: 9 digits


def test_network_rejects_aggregate_only_events():
    with pytest.raises(ScenarioError, match="not available on the network model"):
        s = scenario_from_dict({"grid": {"model": "network"},
                                "event": [{"kind": "generation_loss", "size_mw": 100.0}]})
        simulate(s)


def test_network_bad_bus_is_a_clear_error():
    s = scenario_from_dict({"grid": {"model": "network"},
                            "event": [{"kind": "load_step", "bus": 999, "size_mw": 100.0}]})
    with pytest.raises(ScenarioError, match="999"):
        simulate(s)


def test_network_nominal_frequency_must_match_the_case():
    s = scenario_from_dict({"grid": {"model": "network", "f_nominal_hz": 50.0},
                            "event": [{"kind": "load_step", "bus": 18, "size_mw": 100.0}]})
    with pytest.raises(ScenarioError, match="grid.f_nominal_hz = 50.0"):
        simulate(s)


def test_line_and_generator_trips_through_scenario_files():
    base = {"grid": {"model": "network"}, "simulation": {"duration_s": 10.0}}
    trip = scenario_from_dict({**base, "event": [{"kind": "generator_trip", "bus": 37, "time_s": 2.0}]})
    both = scenario_from_dict({**base, "event": [
        {"kind": "line_trip", "bus": 16, "to_bus": 17, "time_s": 1.0},
        {"kind": "generator_trip", "bus": 37, "time_s": 2.0}]})
    r = simulate([trip, both])
    assert r.status == ("ok", "ok")
    # a 540 MW unit lost: a clear dip; the line trip changes the trajectory but not the COI much
    assert 59.5 < r.metrics(0)["nadir_hz"] < 59.9
    assert abs(r.signals["frequency_hz"][0][150] - 60.0) < 1e-9          # flat before the trip
    assert np.max(np.abs(r.signals["frequency_hz"][0] - r.signals["frequency_hz"][1])) > 1e-6
