"""Parameter sweeps: file format, overrides, fast packing == slow path, resumability."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dcffr import ScenarioError, scenario_from_dict, simulate
from dcffr.aggregate.pack import pack
from dcffr.cli import main
from dcffr.results import METRIC_NAMES
from dcffr.sweep import apply_override, build_plan, load_sweep, run_sweep
from dcffr.aggregate.simulate import simulate_packed
from dcffr.sweep.plan import compute_chunk

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "src" / "dcffr" / "cases" / "paper"
BASE = PAPER / "scenario_a_case3_h2.toml"


def write_sweep(tmp_path: Path, body: str, base: Path = BASE, name: str = "sweep.toml") -> Path:
    path = tmp_path / name
    path.write_text(f'base = "{base}"\n' + body)
    return path


GRID4 = """
[[axis]]
path = "grid.inertia_h_s"
values = [2.0, 4.0]
[[axis]]
paths = ["datacenter.it.k_mw_per_hz", "datacenter.ups.k_mw_per_hz"]
name = "k_dc_mw_per_hz"
weights = [0.4, 0.6]
linspace = [10.0, 30.0, 3]
[[axis]]
path = "datacenter.control.strategy"
values = ["none", "ups_only", "coordinated"]
[[axis]]
path = "event.0.size_mw"
values = [150.0, 200.0]
"""


# --- overrides ---------------------------------------------------------------------------

def test_apply_override_paths():
    data = tomllib.loads(BASE.read_text())
    apply_override(data, "grid.governor.0.droop_pu", 0.04)
    apply_override(data, "event.0.size_mw", 123.0)
    apply_override(data, "datacenter.ups.k_mw_per_hz", 7.0)
    apply_override(data, "grid.agc.ki_per_s", 0.1)          # section the base lacks: created
    assert data["grid"]["governor"][0]["droop_pu"] == 0.04
    assert data["event"][0]["size_mw"] == 123.0
    assert data["datacenter"]["ups"]["k_mw_per_hz"] == 7.0
    assert data["grid"]["agc"] == {"ki_per_s": 0.1}
    s = scenario_from_dict(data)
    assert s.grid.agc.ki_per_s == 0.1 and s.grid.governor[0].droop_pu == 0.04
    apply_override(data, "datacenter.0.pue", 1.3)            # a single table is element 0
    assert data["datacenter"]["pue"] == 1.3
    with pytest.raises(ScenarioError, match="beyond the list"):
        apply_override(data, "event.1.size_mw", 1.0)
    with pytest.raises(ScenarioError, match="not a scalar"):
        apply_override(data, "datacenter.ups", 1.0)
    empty: dict = {}
    apply_override(empty, "grid.governor.0.droop_pu", 0.04)   # missing list: created for index 0
    assert empty == {"grid": {"governor": [{"droop_pu": 0.04}]}}
    with pytest.raises(ScenarioError, match="beyond"):
        apply_override({}, "event.2.size_mw", 1.0)
    multi = {"datacenter": [{"name": "a"}, {"name": "b"}]}
    with pytest.raises(ScenarioError, match="give an index"):
        apply_override(multi, "datacenter.pue", 1.3)


# --- rejected before anything runs ---------------------------------------------------------

@pytest.mark.parametrize("body, match", [
    ('[[axis]]\npath = "grid.inertia_hs"\nvalues = [2.0]\n', "inertia_hs: unknown key"),
    ('[[axis]]\npath = "grid.inertia_h_s"\nvalues = [2.0, -1.0]\n', "inertia_h_s = -1.0"),
    ('[[axis]]\npath = "event.3.size_mw"\nvalues = [1.0]\n', "beyond the list"),
    ('[[axis]]\npath = "datacenter.control.strategy"\nvalues = ["bogus"]\n', "strategy"),
    ('[[axis]]\npath = "grid.inertia_h_s"\nlinspace = [1.0, 2.0]\n', "linspace"),
    ('[[axis]]\npaths = ["grid.inertia_h_s", "grid.damping_pu"]\nvalues = [1.0]\n', "name"),
    ('[[axis]]\npath = "grid.inertia_h_s"\nvalues = [2.0]\n[output]\nsignals = ["nope"]\n',
     "unknown signal"),
    ('[[axis]]\npath = "datacenter.ups.soc_min"\nvalues = [0.1, 0.9]\n', "soc_min"),
    ('[sample]\nmethod = "lhs"\nn = 10\n[[axis]]\npath = "grid.inertia_h_s"\nrange = [-1.0, 2.0]\n',
     "inertia_h_s"),
    ('bogus = 1\n', "unknown key"),
])
def test_bad_sweeps_exit_2_and_write_nothing(tmp_path, capsys, body, match):
    sweep = write_sweep(tmp_path, body)
    out = tmp_path / "out"
    assert main(["sweep", str(sweep), "--out", str(out)]) == 2
    assert match in capsys.readouterr().err
    assert not out.exists()


# --- fast path == slow path -----------------------------------------------------------------

def test_fast_packing_equals_pack_of_full_scenarios(tmp_path):
    body = GRID4 + """
[[axis]]
path = "grid.governor.0.droop_pu"
values = [0.04, 0.05]
[[axis]]
path = "grid.agc.ki_per_s"
values = [0.0, 0.1]
[[axis]]
path = "datacenter.ups.energy_mwh"
values = [2.0, 5.0]
"""
    plan = build_plan(load_sweep(write_sweep(tmp_path, body)))
    assert plan.fast and plan.n == 2 * 3 * 3 * 2 * 2 * 2 * 2
    idx = np.arange(plan.n)
    fast = plan.pack_chunk(idx)
    slow = pack([plan.build_scenario(i) for i in idx])
    for name in ("grid", "gov", "dc", "n_dc", "step_t", "step_mw", "prof_t", "prof_mw", "n_prof"):
        a, b = getattr(fast, name), getattr(slow, name)
        assert a.dtype == b.dtype and a.shape == b.shape and a.flags.c_contiguous, name
        np.testing.assert_array_equal(a, b, err_msg=name)
    assert (fast.step_s, fast.n_steps, fast.method, fast.record_every) == \
        (slow.step_s, slow.n_steps, slow.method, slow.record_every)


def test_sweep_equals_single_runs(tmp_path):
    spec = load_sweep(write_sweep(tmp_path, GRID4))
    summary = run_sweep(spec, tmp_path / "out", progress=False, verbose=False)
    assert summary["fast_path"] and summary["failed"] == 0
    table = pd.read_parquet(tmp_path / "out" / "metrics.parquet")
    csv = pd.read_csv(tmp_path / "out" / "metrics.csv")
    assert list(table.columns) == ["grid.inertia_h_s", "k_dc_mw_per_hz",
                                   "datacenter.control.strategy", "event.0.size_mw", "status",
                                   *METRIC_NAMES]
    assert len(table) == len(csv) == 36
    np.testing.assert_allclose(csv["nadir_hz"], table["nadir_hz"], rtol=0, atol=1e-12)
    assert (tmp_path / "out" / "summary.png").stat().st_size > 1000
    plan = build_plan(spec)
    for i in (0, 7, 20, 35):                     # each against its own single run
        s = plan.build_scenario(i)
        ref = simulate([s], record=False).metrics(0)
        row = table.iloc[i]
        assert row["grid.inertia_h_s"] == s.grid.inertia_h_s
        assert row["datacenter.control.strategy"] == s.datacenters[0].control.strategy
        assert s.datacenters[0].ups.k_mw_per_hz == pytest.approx(0.6 * row["k_dc_mw_per_hz"], abs=1e-12)
        for name, value in ref.items():
            if value is None:
                assert np.isnan(row[name]), name
            else:
                assert abs(row[name] - value) <= 1e-9, name


def test_gathered_chunk_equals_simulating_the_built_scenarios(tmp_path):
    """The fast path's gathered kernel rows give the metrics of the fully built scenarios."""
    plan = build_plan(load_sweep(write_sweep(tmp_path, GRID4)))
    idx = np.arange(plan.n)
    scenarios = [plan.build_scenario(i) for i in idx]
    ref = simulate(scenarios, record=False).metrics_table()
    got = simulate_packed(plan.pack_chunk(idx), (plan.dc_names,) * len(idx), False).metrics_table()
    ref = ref.astype({c: float for c in METRIC_NAMES})
    pd.testing.assert_frame_equal(got, ref, check_exact=True, check_dtype=False)


def test_full_path_equals_fast_path(tmp_path):
    """simulation.* axes take the full path (validate each scenario, simulate()); same numbers."""
    fast = build_plan(load_sweep(write_sweep(tmp_path, GRID4, name="a.toml")))
    slow_body = GRID4 + '[[axis]]\npath = "simulation.method"\nvalues = ["rk4"]\n'
    slow = build_plan(load_sweep(write_sweep(tmp_path, slow_body, name="b.toml")))
    assert fast.fast and not slow.fast
    a, _ = compute_chunk(fast, 0, fast.n)
    b, _ = compute_chunk(slow, 0, slow.n)
    pd.testing.assert_frame_equal(a, b.drop(columns="simulation.method"), check_exact=True)


def test_failed_scenarios_do_not_stop_the_sweep(tmp_path):
    body = '[[axis]]\npath = "event.0.size_mw"\nvalues = [100.0, 5000.0, 200.0]\n'
    run_sweep(load_sweep(write_sweep(tmp_path, body)), tmp_path / "o", progress=False, verbose=False)
    table = pd.read_parquet(tmp_path / "o" / "metrics.parquet")
    assert table["status"].tolist()[0] == "ok" and table["status"].tolist()[2] == "ok"
    assert table["status"][1].startswith("diverged at t = ")
    assert np.isnan(table["nadir_hz"][1]) and np.isfinite(table["nadir_hz"][2])


# --- samples and trajectories ---------------------------------------------------------------

def test_lhs_samples_reproducible_and_invalid_samples_reported(tmp_path):
    body = """
[sample]
method = "lhs"
n = 40
seed = 3
[[axis]]
path = "grid.inertia_h_s"
range = [2.0, 5.0]
[[axis]]
path = "datacenter.ups.soc_initial"
range = [0.2, 0.8]
[[axis]]
path = "datacenter.ups.soc_max"
range = [0.5, 0.9]
[[axis]]
path = "datacenter.control.strategy"
values = ["ups_only", "coordinated"]
"""
    spec = load_sweep(write_sweep(tmp_path, body))
    run_sweep(spec, tmp_path / "o", chunk_size=16, progress=False, verbose=False)
    table = pd.read_parquet(tmp_path / "o" / "metrics.parquet")
    h = table["grid.inertia_h_s"].to_numpy()
    assert len(table) == 40 and h.min() >= 2.0 and h.max() <= 5.0
    assert np.array_equal(np.sort(np.floor((h - 2.0) / 3.0 * 40)), np.arange(40))   # one per stratum
    plan = build_plan(spec)

    def valid(i):
        try:
            plan.build_scenario(i)
            return True
        except ScenarioError:
            return False

    invalid = ~np.array([valid(i) for i in range(40)])
    assert invalid.any() and (~invalid).any()
    assert (table["datacenter.ups.soc_initial"] > table["datacenter.ups.soc_max"])[~invalid].sum() == 0
    assert table["status"][invalid].str.startswith("invalid: ").all()
    assert (table["status"][~invalid] == "ok").all()
    run_sweep(spec, tmp_path / "o2", chunk_size=7, progress=False, verbose=False)
    pd.testing.assert_frame_equal(table, pd.read_parquet(tmp_path / "o2" / "metrics.parquet"))


def test_trajectories_per_chunk(tmp_path):
    body = ('[[axis]]\npath = "grid.inertia_h_s"\nvalues = [2.0, 3.0, 4.0]\n'
            '[output]\nsignals = ["frequency_hz", "p_ups_mw"]\nrecord_every = 10\n')
    spec = load_sweep(write_sweep(tmp_path, body))
    run_sweep(spec, tmp_path / "o", chunk_size=2, progress=False, verbose=False)
    files = sorted((tmp_path / "o" / "trajectories").glob("chunk_*.npz"))
    assert len(files) == 2
    z = [np.load(f) for f in files]
    assert z[0]["frequency_hz"].dtype == np.float32 and z[0]["frequency_hz"].shape == (2, 601)
    assert z[1]["scenario"].tolist() == [2]
    s = build_plan(spec).build_scenario(2)
    ref = simulate([s], record=True)
    np.testing.assert_allclose(z[1]["time_s"], ref.time_s)
    np.testing.assert_allclose(z[1]["frequency_hz"][0], ref.signals["frequency_hz"][0], rtol=1e-7)


# --- resumability -------------------------------------------------------------------------------

def test_changed_inputs_are_refused(tmp_path, capsys):
    base = tmp_path / "base.toml"
    base.write_text(BASE.read_text())
    sweep = write_sweep(tmp_path, '[[axis]]\npath = "grid.inertia_h_s"\nvalues = [2.0, 3.0]\n', base=base)
    out = tmp_path / "out"
    assert main(["sweep", str(sweep), "--out", str(out)]) == 0
    assert main(["sweep", str(sweep), "--out", str(out)]) == 0          # complete: a no-op resume
    assert main(["sweep", str(sweep), "--out", str(out), "--chunk-size", "1"]) == 2
    assert "chunk-size" in capsys.readouterr().err
    base.write_text(BASE.read_text().replace("damping_pu = 0.8", "damping_pu = 0.9"))
    assert main(["sweep", str(sweep), "--out", str(out)]) == 2
    assert "holds a different sweep" in capsys.readouterr().err
    base.write_text(BASE.read_text())
    sweep.write_text(sweep.read_text().replace("[2.0, 3.0]", "[2.0, 3.5]"))
    assert main(["sweep", str(sweep), "--out", str(out)]) == 2
    assert "holds a different sweep" in capsys.readouterr().err


def test_kill_9_mid_run_then_resume_gives_identical_table(tmp_path):
    base = tmp_path / "base.toml"
    base.write_text(BASE.read_text().replace("duration_s = 60.0", "duration_s = 150.0"))
    body = ('[[axis]]\npath = "grid.inertia_h_s"\nlinspace = [2.0, 5.0, 30]\n'
            '[[axis]]\npath = "datacenter.ups.k_mw_per_hz"\nlinspace = [5.0, 50.0, 20]\n')
    sweep = write_sweep(tmp_path, body, base=base)
    ref_dir, out = tmp_path / "ref", tmp_path / "out"
    run_sweep(load_sweep(sweep), ref_dir, chunk_size=8, progress=False, verbose=False)
    cmd = [sys.executable, "-m", "dcffr.cli", "sweep", str(sweep), "--out", str(out),
           "--chunk-size", "8"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if len(list((out / "chunks").glob("metrics_*.parquet"))) >= 5:
            break
        time.sleep(0.005)
    assert proc.poll() is None, "the sweep finished before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    done = len(list((out / "chunks").glob("metrics_*.parquet")))
    assert 5 <= done < 75 and not (out / "metrics.parquet").exists()
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert res.returncode == 0, res.stderr
    assert f"({done} already done, {75 - done} computed)" in res.stderr
    a = pd.read_parquet(ref_dir / "metrics.parquet")
    b = pd.read_parquet(out / "metrics.parquet")
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    assert (ref_dir / "metrics.csv").read_bytes() == (out / "metrics.csv").read_bytes()
    assert not list(out.rglob(".*.tmp"))


# --- network model ------------------------------------------------------------------------------

NETWORK_BASE = """
name = "net"
[simulation]
duration_s = 20.0
step_s = 0.01
[grid]
model = "network"
inertia_h_s = 3.0
[[event]]
kind = "generator_trip"
time_s = 1.0
bus = 32
[datacenter]
name = "dc18"
bus = 18
[datacenter.control]
strategy = "coordinated"
"""


def test_network_sweep_equals_single_runs(tmp_path):
    base = tmp_path / "net.toml"
    base.write_text(NETWORK_BASE)
    body = ('[[axis]]\npath = "grid.inertia_h_s"\nvalues = [2.0, 4.0]\n'
            '[[axis]]\npath = "datacenter.ups.k_mw_per_hz"\nvalues = [5.0, 30.0]\n')
    spec = load_sweep(write_sweep(tmp_path, body, base=base))
    summary = run_sweep(spec, tmp_path / "o", chunk_size=3, progress=False, verbose=False)
    assert not summary["fast_path"]
    table = pd.read_parquet(tmp_path / "o" / "metrics.parquet")
    plan = build_plan(spec)
    for i in range(4):
        ref = simulate([plan.build_scenario(i)], record=False).metrics(0)
        assert table["status"][i] == "ok"
        assert abs(table["nadir_hz"][i] - ref["nadir_hz"]) <= 1e-9


def test_several_datacenters_prefixed_columns(tmp_path):
    base = tmp_path / "multi.toml"
    base.write_text('[simulation]\nduration_s = 30.0\n[[event]]\nkind = "generation_loss"\n'
                    'time_s = 2.0\nsize_mw = 200.0\n[[datacenter]]\nname = "a"\n'
                    '[[datacenter]]\nname = "b"\npower_mw = 40.0\n')
    body = ('[[axis]]\npath = "datacenter.1.ups.k_mw_per_hz"\nvalues = [5.0, 40.0]\n'
            '[[axis]]\npath = "datacenter.0.control.strategy"\nvalues = ["none", "coordinated"]\n')
    plan = build_plan(load_sweep(write_sweep(tmp_path, body, base=base)))
    assert plan.fast and plan.dc_names == ("a", "b")
    table, _ = compute_chunk(plan, 0, plan.n)
    ref = simulate([plan.build_scenario(i) for i in range(plan.n)], record=False).metrics_table()
    cols = [c for c in ref.columns if c != "status"]
    assert "b_ups_energy_mwh" in cols and list(table.columns[2:]) == list(ref.columns)
    np.testing.assert_array_equal(table[cols].to_numpy(float), ref[cols].to_numpy(float))
