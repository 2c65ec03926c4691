"""Bad input never crashes, hangs or loses data (issue #11): one test per defect.

Each rule tested here is written in README "Exit codes and safety".
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dcffr import ScenarioError, load_scenario, scenario_from_dict, simulate
from dcffr.cli import main
from dcffr.io.toml import read_toml
from dcffr.sweep import load_sweep, run_sweep

ROOT = Path(__file__).resolve().parents[1]
CASES = ROOT / "src" / "dcffr" / "cases"
PAPER = CASES / "paper" / "scenario_a_case3_h2.toml"
SHORT = ('[simulation]\nduration_s = 2.0\nstep_s = 0.01\n[[grid.governor]]\nshare = 1.0\n'
         '[[event]]\nkind = "generation_loss"\ntime_s = 0.5\nsize_mw = 100.0\n')
PYTHON = sys.executable


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def _no_simulation(monkeypatch):
    """Make any simulation fail loudly: the checks under test must come before it."""
    import dcffr.solver

    def boom(*a, **k):
        raise AssertionError("simulated although the input was bad")

    monkeypatch.setattr(dcffr.solver, "simulate", boom)
    monkeypatch.setattr("dcffr.sweep.plan.simulate", boom)


def _sweep(tmp_path: Path, body: str, base: str = SHORT, name: str = "sweep.toml") -> Path:
    _write(tmp_path / "base.toml", base)
    return _write(tmp_path / name, 'base = "base.toml"\n' + body)


# -- 1. one rule for --out --------------------------------------------------------------------

def test_run_replaces_an_earlier_run_as_a_whole_and_refuses_foreign_folders(tmp_path, capsys,
                                                                           monkeypatch):
    a = _write(tmp_path / "a.toml", SHORT)
    b = _write(tmp_path / "b.toml", SHORT.replace("100.0", "50.0"))
    out = tmp_path / "out"
    assert main(["run", str(a), "--out", str(out)]) == 0
    first = json.loads((out / "metrics.json").read_text())
    assert main(["run", str(b), "--out", str(out)]) == 0        # an earlier run: replaced
    second = json.loads((out / "metrics.json").read_text())
    assert second["scenario_hash"] != first["scenario_hash"]
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "timeseries.csv"]
    (out / "notes.txt").write_text("mine")                       # now it holds a foreign file
    capsys.readouterr()
    assert main(["run", str(a), "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err
    assert (out / "notes.txt").read_text() == "mine"
    assert main(["run", str(a), "--out", str(out), "--force"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "timeseries.csv"]
    (tmp_path / "mine.txt").write_text("x")
    monkeypatch.chdir(out)
    assert main(["run", str(a), "--out", str(tmp_path), "--force"]) == 2   # never a parent
    assert "--force never replaces the current folder" in capsys.readouterr().err
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".dcffr-")]


def test_run_that_cannot_finish_writing_leaves_the_earlier_output(tmp_path, monkeypatch, capsys):
    a = _write(tmp_path / "a.toml", SHORT)
    out = tmp_path / "p"
    assert main(["run", str(a), "--out", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    import dcffr.results

    real = dcffr.results.atomic_write_text

    def fail_on_metrics(path, text):
        if Path(path).name == "metrics.json":
            raise OSError(28, "No space left on device")
        real(path, text)

    monkeypatch.setattr(dcffr.results, "atomic_write_text", fail_on_metrics)
    b = _write(tmp_path / "b.toml", SHORT.replace("100.0", "50.0"))
    assert main(["run", str(b), "--out", str(out)]) == 1
    assert "No space left" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before   # not half-new
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".dcffr-")]
    odd = tmp_path / "odd"
    (odd / "metrics.json").mkdir(parents=True)            # the issue's `mkdir -p p/metrics.json`
    assert main(["run", str(a), "--out", str(odd)]) == 2
    assert [p.name for p in odd.iterdir()] == ["metrics.json"]


def test_sweep_and_reproduce_follow_the_same_rule(tmp_path, monkeypatch, capsys):
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "thesis.tex").write_text("x")
    sweep = _sweep(tmp_path, '[[axis]]\npath = "grid.inertia_h_s"\nvalues = [3.0, 4.0]\n')
    assert main(["sweep", str(sweep), "--out", str(foreign)]) == 2
    assert main(["reproduce", "--out", str(foreign)]) == 2
    assert (foreign / "thesis.tex").exists()
    # reproduce writes into a staging folder: a failure half-way leaves --out as it was
    import dcffr.paper.reproduce

    def half_then_fail(out, model):
        (Path(out) / "table3.csv").write_text("partial")
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(dcffr.paper.reproduce, "reproduce", half_then_fail)
    empty = tmp_path / "rep"
    assert main(["reproduce", "--out", str(empty)]) == 1
    assert not empty.exists()
    # a different sweep into a sweep folder: refused, then replaced as a whole with --force
    out = tmp_path / "sw"
    assert main(["sweep", str(sweep), "--out", str(out)]) == 0
    other = _sweep(tmp_path, '[[axis]]\npath = "grid.inertia_h_s"\nvalues = [5.0]\n', name="o.toml")
    capsys.readouterr()
    assert main(["sweep", str(other), "--out", str(out)]) == 2
    assert "different sweep" in capsys.readouterr().err
    assert main(["sweep", str(other), "--out", str(out), "--force"]) == 0
    assert len(pd.read_parquet(out / "metrics.parquet")) == 1


# -- 2. a scheduler that accepts but never answers --------------------------------------------

def test_scheduler_that_never_answers_times_out_and_writes_nothing(tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    import dcffr.sweep.runner as runner

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(4)
    held = []
    stop = threading.Event()

    def accept():
        server.settimeout(0.2)
        while not stop.is_set():
            try:
                held.append(server.accept()[0])
            except OSError:
                pass

    thread = threading.Thread(target=accept, daemon=True)
    thread.start()
    monkeypatch.setattr(runner, "SCHEDULER_TIMEOUT_S", 2.0)
    sweep = _sweep(tmp_path, '[[axis]]\npath = "grid.inertia_h_s"\nvalues = [3.0, 4.0]\n')
    out = tmp_path / "out"
    t0 = time.monotonic()
    try:
        with pytest.raises(ScenarioError, match="cannot reach a Dask scheduler.*no answer within 2 s"):
            run_sweep(load_sweep(sweep), out, scheduler=f"tcp://127.0.0.1:{server.getsockname()[1]}",
                      progress=False, verbose=False)
    finally:
        stop.set()
        thread.join()
        for c in held:
            c.close()
        server.close()
    assert time.monotonic() - t0 < 30
    assert held, "the client never connected to the silent server"
    assert not (out / "manifest.json").exists()


# -- 3. sizes before running ------------------------------------------------------------------

@pytest.mark.parametrize("sim", ["duration_s = 1e7\nstep_s = 0.01", "duration_s = 60.0\nstep_s = 1e-9"])
def test_run_too_large_to_fit_is_refused_with_the_numbers(tmp_path, monkeypatch, capsys, sim):
    _no_simulation(monkeypatch)
    sc = _write(tmp_path / "big.toml", f"[simulation]\n{sim}\n")
    assert main(["run", str(sc), "--out", str(tmp_path / "o"), "--allow-large"]) == 2
    err = capsys.readouterr().err
    assert "GiB of memory" in err and "available" in err
    assert not (tmp_path / "o").exists()


def test_large_run_needs_allow_large(tmp_path, monkeypatch, capsys):
    _no_simulation(monkeypatch)
    sc = _write(tmp_path / "long.toml", "[simulation]\nduration_s = 36000.0\nstep_s = 0.01\n")
    assert main(["run", str(sc), "--out", str(tmp_path / "deep" / "o")]) == 2
    assert "--allow-large" in capsys.readouterr().err
    assert not (tmp_path / "deep").exists()                   # not even the parent folder


def test_sweep_size_is_checked_before_validation_or_allocation(tmp_path, monkeypatch):
    _no_simulation(monkeypatch)
    sample = _sweep(tmp_path, '[sample]\nn = 1000000000\n[[axis]]\npath = "grid.inertia_h_s"\n'
                              'range = [2.0, 5.0]\n', name="s.toml")
    t0 = time.monotonic()
    with pytest.raises(ScenarioError, match="1,000,000,000 scenarios"):
        run_sweep(load_sweep(sample), tmp_path / "o1", progress=False, verbose=False)
    axes = "".join(f'[[axis]]\npath = "{p}"\nlinspace = [{lo}, {hi}, 1000]\n' for p, lo, hi in
                   (("grid.inertia_h_s", 2.0, 5.0), ("grid.damping_pu", 0.0, 1.0),
                    ("simulation.duration_s", 1.0, 2.0)))
    grid = _sweep(tmp_path, axes, name="g.toml")
    with pytest.raises(ScenarioError, match="allow-large|available|is free"):
        run_sweep(load_sweep(grid), tmp_path / "o2", progress=False, verbose=False)
    assert time.monotonic() - t0 < 20
    assert not (tmp_path / "o1").exists() and not (tmp_path / "o2").exists()


def test_explicit_chunk_size_respects_the_memory_cap_and_never_locks_a_folder(tmp_path):
    sweep = _sweep(tmp_path, '[[axis]]\npath = "grid.inertia_h_s"\nvalues = [3.0, 4.0, 5.0]\n'
                             '[output]\nsignals = ["frequency_hz"]\n',
                   base=SHORT.replace("duration_s = 2.0", "duration_s = 600.0"))
    spec = load_sweep(sweep)
    out = tmp_path / "o"
    with pytest.raises(ScenarioError, match=r"--chunk-size 100000: .* at most \d+"):
        run_sweep(spec, out, chunk_size=100000, progress=False, verbose=False)
    assert not (out / "manifest.json").exists()
    # a manifest left with an unusable chunk size and no finished chunk does not lock the folder
    out.mkdir()
    from dcffr.sweep.plan import build_plan
    from dcffr.sweep.runner import _new_manifest

    (out / "manifest.json").write_text(json.dumps(_new_manifest(build_plan(spec), 10 ** 9)))
    summary = run_sweep(spec, out, chunk_size=2, progress=False, verbose=False)
    assert summary["n_chunks"] == 2
    assert json.loads((out / "manifest.json").read_text())["chunk_size"] == 2


# -- 4. a scalar or a string where a table belongs --------------------------------------------

@pytest.mark.parametrize("text, field", [
    ("simulation = 5", "simulation = 5: must be a table"),
    ("event = 5", "event = 5: must be one or more [[event]] tables"),
    ('datacenter = "x"', "datacenter = 'x': must be one or more [[datacenter]] tables"),
    ("[datacenter]\nups = 5", "datacenter.ups = 5: must be a table"),
    ("grid = 5", "grid = 5: must be a table"),
    ("output = 5", "output = 5: must be a table"),
    ("[grid]\ngovernor = [1, 2]", "grid.governor[0] = 1: must be a table"),
    ("event = [5]", "event[0] = 5: must be a table"),
    ("name = 5", "name = 5: must be a string"),
])
def test_scalar_where_a_table_belongs_names_the_field(tmp_path, capsys, text, field):
    sc = _write(tmp_path / "s.toml", text + "\n")
    assert main(["run", str(sc), "--out", str(tmp_path / "o")]) == 2
    assert field in capsys.readouterr().err


# -- 5. files that are not UTF-8, unreadable or not regular files -----------------------------

def test_unreadable_or_irregular_input_files_are_named(tmp_path, capsys):
    latin = tmp_path / "latin.toml"
    latin.write_bytes('name = "Düsseldorf"\n'.encode("latin-1"))
    with pytest.raises(ScenarioError, match=r"not UTF-8 text \(byte 0xfc at offset 9\)"):
        read_toml(latin, "scenario")
    with pytest.raises(ScenarioError, match="is a folder, not a file"):
        read_toml(tmp_path, "scenario")
    with pytest.raises(ScenarioError, match="not a regular file"):
        read_toml("/dev/null", "sweep")
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    with pytest.raises(ScenarioError, match="not a regular file"):   # never blocks on a FIFO
        read_toml(fifo, "scenario")
    with pytest.raises(ScenarioError, match="not found"):
        read_toml(tmp_path / "missing.toml", "scenario")
    sweep = _write(tmp_path / "sw.toml", 'base = "latin.toml"\n')
    assert main(["sweep", str(sweep), "--out", str(tmp_path / "o")]) == 2
    assert "not UTF-8" in capsys.readouterr().err


def test_a_file_that_cannot_be_read_is_named():
    with pytest.raises(ScenarioError, match=r"scenario file '/proc/self/mem': cannot read \("):
        read_toml("/proc/self/mem", "scenario")               # a regular file that fails to read


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads files whatever their permissions")
def test_a_file_without_read_permission_is_named(tmp_path, capsys):
    sc = _write(tmp_path / "s.toml", SHORT)
    os.chmod(sc, 0)
    assert main(["run", str(sc), "--out", str(tmp_path / "o")]) == 2
    assert "cannot read (Permission denied)" in capsys.readouterr().err


# -- 6. an unusable --out is refused before anything runs -------------------------------------

@pytest.mark.parametrize("kind", ["file", "below_file", "too_long", "proc"])
@pytest.mark.parametrize("command", ["run", "sweep", "reproduce"])
def test_unusable_out_is_refused_before_simulating(tmp_path, monkeypatch, capsys, kind, command):
    _no_simulation(monkeypatch)
    import dcffr.paper.reproduce

    monkeypatch.setattr(dcffr.paper.reproduce, "reproduce", lambda *a, **k: pytest.fail("reproduce ran"))
    (tmp_path / "f").write_text("x")
    out = {"file": tmp_path / "f", "below_file": tmp_path / "f" / "sub",
           "too_long": tmp_path / ("x" * 300), "proc": Path("/proc/dcffr-out")}[kind]
    args = {"run": ["run", str(_write(tmp_path / "s.toml", SHORT))],
            "sweep": ["sweep", str(_sweep(tmp_path, '[[axis]]\npath = "grid.inertia_h_s"\n'
                                                    'values = [3.0]\n'))],
            "reproduce": ["reproduce"]}[command]
    assert main(args + ["--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --out ") and "Traceback" not in err


# -- 7. no writable HOME; Ctrl-C ---------------------------------------------------------------

@pytest.fixture
def unwritable_install(tmp_path):
    """A copy of the package where numba can write neither beside the source nor in HOME
    (``__pycache__`` is a file; HOME below /dev/null): works for root and normal users alike."""
    import shutil

    pkg = tmp_path / "site"
    shutil.copytree(ROOT / "src" / "dcffr", pkg / "dcffr",
                    ignore=shutil.ignore_patterns("__pycache__", "cases"))
    for d in [p for p in (pkg / "dcffr").rglob("*") if p.is_dir()] + [pkg / "dcffr"]:
        (d / "__pycache__").write_text("not a folder")
    env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "PYTHONPATH": str(pkg),
           "HOME": "/dev/null/home"}
    return env


def _py(env: dict, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([PYTHON, *args], env=env, capture_output=True, text=True, timeout=300)


def test_version_works_without_a_writable_home(unwritable_install, tmp_path):
    env = unwritable_install
    r = _py(env, "-m", "dcffr.cli", "--version")
    assert r.returncode == 0 and r.stdout.startswith("dcffr "), r.stderr
    r = _py(env, "-c", "import os, dcffr; print(os.environ['NUMBA_CACHE_DIR'])")
    assert r.returncode == 0 and "dcffr-numba-cache" in r.stdout, r.stderr
    mine = tmp_path / "my-cache"
    r = _py({**env, "NUMBA_CACHE_DIR": str(mine)}, "-c",
            "import os, dcffr; print(os.environ['NUMBA_CACHE_DIR'])")
    assert r.returncode == 0 and r.stdout.strip() == str(mine), r.stderr   # the user's choice


def test_ctrl_c_prints_one_line_and_exits_130(tmp_path, monkeypatch, capsys):
    import dcffr.solver

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(dcffr.solver, "simulate", interrupted)
    sc = _write(tmp_path / "s.toml", SHORT)
    assert main(["run", str(sc), "--out", str(tmp_path / "o")]) == 130
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "interrupted" in err
    assert not (tmp_path / "o").exists()


# -- 8. one parameter, two spellings ------------------------------------------------------------

def test_same_parameter_under_two_spellings_is_refused(tmp_path):
    base = SHORT + '[datacenter]\npower_mw = 20.0\n[datacenter.ups]\nenergy_mwh = 5.0\n'
    sweep = _sweep(tmp_path, '[[axis]]\npath = "datacenter.0.ups.k_mw_per_hz"\nvalues = [5.0, 10.0]\n'
                             '[[axis]]\npath = "datacenter.ups.k_mw_per_hz"\nvalues = [15.0]\n', base=base)
    with pytest.raises(ScenarioError, match="moved by more than one axis .as 'datacenter.0.ups"):
        load_sweep(sweep)
    ok = _sweep(tmp_path, '[[axis]]\npath = "event.0.size_mw"\nvalues = [50.0]\n'
                          '[[axis]]\npath = "datacenter.ups.k_mw_per_hz"\nvalues = [15.0]\n',
                base=base, name="ok.toml")
    load_sweep(ok)


# -- 9. power_profile ----------------------------------------------------------------------------

def test_power_profile_time_shifts_the_profile(tmp_path):
    pd.DataFrame({"time_s": [0.0, 2.0, 4.0], "power_mw": [0.0, 100.0, 0.0]}).to_csv(
        tmp_path / "p.csv", index=False)
    s = scenario_from_dict({"simulation": {"duration_s": 12.0, "step_s": 0.01},
                            "event": {"kind": "power_profile", "file": "p.csv", "time_s": 5.0}},
                           base_dir=tmp_path)
    r = simulate(s)
    t, p = r.time_s, r.signals["p_disturbance_mw"][0]
    np.testing.assert_allclose(p, np.interp(t, [5.0, 7.0, 9.0], [0.0, 100.0, 0.0]), atol=1e-9)
    f = r.signals["frequency_hz"][0]
    assert np.all(f[t < 5.0] == 60.0)                     # nothing before the event
    assert r.metrics(0)["nadir_hz"] == pytest.approx(f.min())


@pytest.mark.parametrize("event, message", [
    ({"size_mw": 50.0, "time_s": 0.0}, "event[0].size_mw = 50.0: not used by a power_profile"),
    ({"time_s": 5.0}, "the profile starts at power_mw = 10 MW"),
])
def test_power_profile_rejects_what_it_would_ignore(tmp_path, event, message):
    pd.DataFrame({"time_s": [0.0, 2.0], "power_mw": [10.0, 100.0]}).to_csv(tmp_path / "p.csv",
                                                                           index=False)
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict({"event": {"kind": "power_profile", "file": "p.csv", **event}},
                           base_dir=tmp_path)
    assert message in str(err.value)


# -- 10. an event after the end of the run --------------------------------------------------------

@pytest.mark.parametrize("time_s", [60.0, 100.0])
def test_event_at_or_after_the_end_is_an_error_on_the_aggregate_model(time_s):
    with pytest.raises(ScenarioError, match=rf"event\[0\].time_s = {time_s}: at or after the end"):
        scenario_from_dict({"event": {"kind": "load_step", "time_s": time_s, "size_mw": 10.0}})


# -- 11. simulation as a list, empty input, the default governor ----------------------------------

@pytest.mark.parametrize("text, message", [
    ('simulation = [["duration_s", 1.0]]', "simulation = [['duration_s', 1.0]]: must be a table"),
    ("simulation = []", "simulation = []: must be a table"),
    ("", "empty"),
    ("# only a comment\n", "empty"),
])
def test_simulation_that_is_not_a_table_or_an_empty_file_is_an_error(tmp_path, capsys, text, message):
    sc = _write(tmp_path / "s.toml", text)
    assert main(["run", str(sc), "--out", str(tmp_path / "o")]) == 2
    assert message in capsys.readouterr().err


def test_a_default_governor_is_said_in_the_output(tmp_path, capsys):
    sc = _write(tmp_path / "s.toml", SHORT.replace("[[grid.governor]]\nshare = 1.0\n", ""))
    out = tmp_path / "o"
    assert main(["run", str(sc), "--out", str(out)]) == 0
    assert "note: grid.governor: none given" in capsys.readouterr().err
    assert "grid.governor" in json.loads((out / "metrics.json").read_text())["notes"][0]
    shipped = load_scenario(PAPER)
    assert shipped.notes == ()


# -- 12. a network sweep with a bad bus -------------------------------------------------------------

def test_network_sweep_with_a_bad_bus_exits_2_before_running(tmp_path, monkeypatch, capsys):
    base = ('[simulation]\nduration_s = 1.0\nstep_s = 0.01\n[grid]\nmodel = "network"\n'
            '[[event]]\nkind = "load_step"\nbus = 18\ntime_s = 0.5\nsize_mw = 50.0\n')
    sweep = _sweep(tmp_path, '[[axis]]\npath = "event.0.bus"\nvalues = [18, 999]\n', base=base)
    import dcffr.sweep.plan as plan

    calls = []
    monkeypatch.setattr(plan, "compute_chunk", lambda *a: calls.append(a))
    out = tmp_path / "o"
    assert main(["sweep", str(sweep), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "event.0.bus = 999" in err and "not a bus of case" in err
    assert not calls and not out.exists()


# -- 13. duration vs step; the hash; files of an earlier run after a divergence ---------------------

def test_duration_not_a_whole_number_of_steps_is_an_error():
    with pytest.raises(ScenarioError, match=r"duration_s = 1.005: not a whole number of steps .* "
                                            r"use 1 or 1.01"):
        scenario_from_dict({"simulation": {"duration_s": 1.005, "step_s": 0.01}})
    scenario_from_dict({"simulation": {"duration_s": 0.3, "step_s": 0.1}})   # 2.9999999999999996


def test_scenario_hash_does_not_depend_on_how_a_path_was_typed(tmp_path, monkeypatch):
    (tmp_path / "sub").mkdir()
    pd.DataFrame({"time_s": [0.0, 1.0], "power_mw": [0.0, 10.0]}).to_csv(tmp_path / "sub" / "p.csv",
                                                                         index=False)
    text = '[[event]]\nkind = "power_profile"\ntime_s = 1.0\nfile = "{}"\n'
    a = _write(tmp_path / "a.toml", text.format("sub/p.csv"))
    (tmp_path / "other").mkdir()
    b = _write(tmp_path / "other" / "a.toml", text.format("./../sub/../sub/p.csv"))
    monkeypatch.chdir(tmp_path)
    h = {load_scenario(a).hash(), load_scenario(b).hash(), load_scenario(Path("a.toml")).hash(),
         load_scenario(tmp_path / "sub" / ".." / "a.toml").hash()}
    assert len(h) == 1
    pd.DataFrame({"time_s": [0.0, 1.0], "power_mw": [0.0, 11.0]}).to_csv(tmp_path / "sub" / "p.csv",
                                                                         index=False)
    assert load_scenario(a).hash() not in h                 # the content counts


def test_a_diverged_run_leaves_no_earlier_output_behind(tmp_path, capsys):
    ok = _write(tmp_path / "ok.toml", SHORT)
    boom = _write(tmp_path / "boom.toml", '[grid]\nbase_mw = 100.0\ninertia_h_s = 0.5\n'
                                          '[[event]]\nkind = "generation_loss"\ntime_s = 1.0\n'
                                          'size_mw = 500.0\n')
    out = tmp_path / "o"
    assert main(["run", str(ok), "--out", str(out)]) == 0
    assert main(["run", str(boom), "--out", str(out)]) == 3
    assert "earlier output in --out was removed" in capsys.readouterr().err
    assert not out.exists()


# -- 14. messages ------------------------------------------------------------------------------------

def test_a_byte_order_mark_is_accepted(tmp_path):
    sc = tmp_path / "bom.toml"
    sc.write_bytes(b"\xef\xbb\xbf" + SHORT.encode())
    assert load_scenario(sc).simulation.duration_s == 2.0
    pd.DataFrame({"time_s": [0.0, 1.0], "power_mw": [0.0, 1.0]}).to_csv(tmp_path / "p.csv",
                                                                       index=False, encoding="utf-8-sig")
    scenario_from_dict({"event": {"kind": "power_profile", "file": "p.csv", "time_s": 0.0}},
                       base_dir=tmp_path)


def test_an_islanded_raw_names_the_island(tmp_path, capsys):
    raw = (CASES / "ieee39" / "ieee39.raw").read_text().splitlines(keepends=True)
    line = next(i for i, t in enumerate(raw) if t.lstrip().startswith("16,    19,"))
    raw[line] = raw[line].replace("0.00000,1,1,", "0.00000,0,1,", 1)      # open line 16-19
    (tmp_path / "island.raw").write_text("".join(raw))
    sc = _write(tmp_path / "s.toml", f'[simulation]\nduration_s = 1.0\n[grid]\nmodel = "network"\n'
                                     f'raw = "island.raw"\ndyr = "{CASES}/ieee39/ieee39_classical.dyr"\n')
    assert main(["run", str(sc), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "island" in err and "19, 20, 33, 34" in err and "Singular" not in err


def test_an_infinite_sample_range_gets_its_own_message(tmp_path):
    sweep = _sweep(tmp_path, '[sample]\nn = 4\n[[axis]]\npath = "grid.inertia_h_s"\nrange = [2, inf]\n')
    with pytest.raises(ScenarioError, match=r"range = \[2, inf\]: low and high must be finite"):
        load_sweep(sweep)


@pytest.mark.parametrize("name", ["a,b", "a\nb", "a b", "", "dc.1", "é"])
def test_datacenter_names_are_letters_digits_underscore_and_dash(name):
    with pytest.raises(ScenarioError, match="must be letters, digits, _ and -"):
        scenario_from_dict({"datacenter": [{"name": name}, {"name": "ok-2_B"}]})


def test_docs_give_no_numeric_range_for_booleans_and_strings():
    from dcffr.docs_tables import parameter_tables_markdown

    rows = [r for r in parameter_tables_markdown().splitlines() if r.startswith("| `")]
    assert not [r for r in rows if "(-inf, inf)" in r]
    by_key = {r.split("`")[1]: r for r in rows}
    assert "| true or false |" in by_key["allow_export"] and "| a string |" in by_key["raw"]
