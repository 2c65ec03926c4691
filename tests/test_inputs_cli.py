"""Bad input is rejected with a clear message (exit 2, nothing written); CLI round trip."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dcffr import ScenarioError, load_scenario
from dcffr.cli import main
from tests.conftest import make_scenario

CASES = Path(__file__).resolve().parents[1] / "src" / "dcffr" / "cases" / "paper"


@pytest.mark.parametrize("kwargs, message", [
    ({"grid": {"inertia_h_s": -1.0}}, "grid.inertia_h_s = -1.0: must be in (0.0, 100.0]"),
    ({"grid": {"inertia_hs": 2.0}}, "grid.inertia_hs: unknown key"),
    ({"grid": {"base_mw": "big"}}, "grid.base_mw = 'big': must be a number"),
    ({"datacenter": {"ups": {"soc_min": 0.9, "soc_max": 0.8, "soc_initial": 0.85}}},
     "datacenter.ups.soc_min = 0.9: must be <= soc_max (0.8)"),
    ({"datacenter": {"control": {"strategy": "max"}}},
     "datacenter.control.strategy = 'max': must be one of 'none', 'ups_only', 'coordinated'"),
    ({"datacenter": {"it": {"tau_s": 0.01}}}, "simulation.step_s = 0.01: too large for datacenter.it.tau_s"),
    ({"events": [{"kind": "power_profile", "file": "nope.csv"}]}, "event[0].file = "),
    ({"events": [{"kind": "generation_loss"}]}, "event[0].size_mw: required"),
    ({"events": [{"kind": "generator_trip", "bus": 30}]}, "only for grid.model = 'network'"),
    ({"grid": {"governor": [{"loading_pu": 1.2}]}}, "grid.governor.loading_pu = 1.2"),
    ({"simulation": {"duration_s": 60.0, "step_s": 0.0}}, "simulation.step_s = 0.0"),
])
def test_bad_input_names_field_value_and_range(kwargs, message):
    with pytest.raises(ScenarioError) as err:
        make_scenario(**kwargs)
    assert message in str(err.value)


def test_cli_bad_input_exits_2_and_writes_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('[grid]\ninertia_h_s = -2.0\n')
    out = tmp_path / "out"
    assert main(["run", str(bad), "--out", str(out)]) == 2
    assert "grid.inertia_h_s = -2.0" in capsys.readouterr().err
    assert not out.exists()
    bad.write_text('[grid\n')
    assert main(["run", str(bad), "--out", str(out)]) == 2
    assert main(["run", str(tmp_path / "missing.toml"), "--out", str(out)]) == 2
    assert not out.exists()


def test_cli_divergence_exits_3_and_writes_nothing(tmp_path, capsys):
    sc = tmp_path / "boom.toml"
    sc.write_text('[grid]\nbase_mw = 100.0\ninertia_h_s = 0.5\n'
                  '[[event]]\nkind = "generation_loss"\ntime_s = 1.0\nsize_mw = 500.0\n')
    out = tmp_path / "out"
    assert main(["run", str(sc), "--out", str(out)]) == 3
    assert "diverged at t = " in capsys.readouterr().err
    assert not out.exists()


def test_cli_run_writes_timeseries_and_metrics(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["run", str(CASES / "scenario_a_case3_h2.toml"), "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["dcffr_version"] and len(doc["scenario_hash"]) == 64
    ts = pd.read_csv(out / "timeseries.csv")
    for col in ("time_s", "frequency_hz", "p_dc_mw", "p_it_mw", "p_cool_mw", "p_ups_mw", "soc"):
        assert col in ts.columns
    assert json.loads((out / "metrics.json").read_text()) == doc
    assert doc["metrics"]["nadir_hz"] == pytest.approx(ts["frequency_hz"][ts.time_s >= 5].min())


def test_power_profile_is_interpolated(tmp_path):
    csv = tmp_path / "p.csv"
    pd.DataFrame({"time_s": [0.0, 10.0, 20.0], "power_mw": [0.0, 100.0, 0.0]}).to_csv(csv, index=False)
    from dcffr import scenario_from_dict, simulate
    s = scenario_from_dict({"event": [{"kind": "power_profile", "file": "p.csv", "time_s": 0.0}]},
                           base_dir=tmp_path)
    r = simulate(s)
    p = r.signals["p_disturbance_mw"][0]
    assert p[500] == pytest.approx(50.0) and p[1000] == pytest.approx(100.0) and p[-1] == 0.0


REGRESSION = pd.read_csv(Path(__file__).resolve().parent / "data" / "regression" /
                         "shipped_metrics.csv").set_index("scenario")


@pytest.mark.parametrize("path", sorted(CASES.glob("*.toml")), ids=lambda p: p.stem)
def test_shipped_scenarios_load_and_run(path):
    from dcffr import simulate
    r = simulate(load_scenario(path), record=False)      # alone, not in the table's batch
    assert r.ok(0)
    m = r.metrics(0)
    expected = REGRESSION.at[f"paper/{path.name}", "nadir_hz"]   # scripts/make_regression_table.py
    assert m["nadir_hz"] == pytest.approx(expected, rel=1e-9, abs=1e-9)
    if "case1" in path.stem:
        assert m["dc_energy_mwh"] == 0.0 and m["task_delay_ratio"] == 0.0


def test_several_datacenters_are_prefixed():
    from dcffr import simulate
    dcs = [{"name": "east", "power_mw": 20.0}, {"name": "west", "power_mw": 30.0}]
    s = make_scenario(datacenter=dcs)
    r = simulate(s)
    m = r.metrics()
    assert "east_ups_energy_mwh" in m and "west_soc_min" in m
    assert "east_p_ups_mw" in r.signals and "west_p_dc_mw" in r.signals
    assert np.all(np.isfinite(r.signals["west_p_dc_mw"][0]))
