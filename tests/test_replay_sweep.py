"""Sweeps over traces (``[replay]`` sweep files): equal to the single replays, one pass per
trace, resumable, the same on Dask, bad input refused before anything is written."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dcffr.cli import main
from dcffr.io.frequency import read_frequency
from dcffr.replay.run import load_site, replay
from dcffr.sweep import parse_replay_sweep, run_replay_sweep, run_sweep_file
from dcffr.io.toml import read_toml
import dcffr.sweep.replay as replay_sweep

SITE = """name = "s"
[datacenter]
name = "dc"
power_mw = 20.0
[datacenter.it]
k_mw_per_hz = 10.0
tau_s = 0.05
[datacenter.ups]
k_mw_per_hz = {k}
tau_s = 0.1
energy_mwh = {e}
soc_initial = 0.6
soc_min = 0.2
soc_max = 0.8
[datacenter.control]
strategy = "coordinated"
deadband_hz = 0.02
"""
K_VALUES = (10.0, 15.0, 25.0)          # the swept UPS droop [MW/Hz]
E_BASE = 2.0                           # UPS energy [MWh] of the base site


def excursions(n: int, seed: int) -> np.ndarray:
    """Frequency [Hz] at 1 s: random excursions of 20-80 s beyond the deadband, both ways."""
    rng = np.random.default_rng(seed)
    f = np.full(n, 50.0)
    k = 10
    while k < n:
        length = int(rng.integers(20, 80))
        f[k:k + length] = 50.0 + rng.choice((-1, 1)) * rng.uniform(0.03, 0.2, min(length, n - k))
        k += length + int(rng.integers(10, 60))
    return f


@pytest.fixture()
def case(tmp_path):
    """Two traces: a.csv (one file), b = b1.parquet + b2.parquet (one recording, a gap in b1)."""
    (tmp_path / "site.toml").write_text(SITE.format(k=15.0, e=E_BASE))
    fa = excursions(1500, 1)
    pd.DataFrame({"time_s": np.arange(fa.size, dtype=float), "frequency_hz": fa}).to_csv(
        tmp_path / "a.csv", index=False)
    fb = excursions(2000, 2)
    tb = np.arange(fb.size, dtype=float)
    keep = (tb < 400) | (tb > 430)                         # a 31 s gap
    pd.DataFrame({"time": tb[keep][:900], "f": fb[keep][:900]}).to_parquet(tmp_path / "b1.parquet")
    pd.DataFrame({"time": tb[keep][900:], "f": fb[keep][900:]}).to_parquet(tmp_path / "b2.parquet")
    body = f"""site = "site.toml"
[replay]
traces = ["a.csv", ["b1.parquet", "b2.parquet"]]
names = ["a", "b"]
temperature_c = 30.0
[[axis]]
path = "datacenter.ups.k_mw_per_hz"
values = {list(K_VALUES)}
"""
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(body)
    return tmp_path, sweep


def single_replays(tmp: Path) -> dict:
    """(trace, k) -> the summary of one replay of one site file written for that k."""
    out = {}
    traces = {"a": [tmp / "a.csv"], "b": [tmp / "b1.parquet", tmp / "b2.parquet"]}
    for j, k in enumerate(K_VALUES):
        path = tmp / f"site_{j}.toml"
        path.write_text(SITE.format(k=k, e=E_BASE))
        site = load_site(path)
        for name, files in traces.items():
            rec = read_frequency(files)
            out[name, k] = replay(rec, [site], temperature_c=30.0).summaries[0]
    return out


def test_sweep_equals_the_single_replays_one_pass_per_trace(case, monkeypatch):
    tmp, sweep = case
    passes = []
    real = replay_sweep.replay

    def counted(rec, sites, **kw):
        if rec.sources:                   # not the probe of the figures' names (inline, no file)
            passes.append(len(sites))
        return real(rec, sites, **kw)
    monkeypatch.setattr(replay_sweep, "replay", counted)
    summary = run_sweep_file(sweep, tmp / "out", progress=False)
    assert passes == [3, 3], "each trace is replayed once, its 3 variants as lanes"
    assert summary["n_scenarios"] == 6 and summary["failed"] == 0
    table = pd.read_parquet(tmp / "out" / "metrics.parquet")
    assert list(table.columns[:3]) == ["trace", "datacenter.ups.k_mw_per_hz", "status"]
    assert list(table["trace"]) == ["a"] * 3 + ["b"] * 3
    ref = single_replays(tmp)
    assert ref["b", 15.0]["gap_time_s"] > 30 and ref["a", 15.0]["activations"] > 5
    for _, row in table.iterrows():
        s = ref[row["trace"], row["datacenter.ups.k_mw_per_hz"]]
        numbers = {k: v for k, v in s.items() if isinstance(v, (int, float)) or v is None}
        numbers = {k: v for k, v in numbers.items() if k not in replay_sweep.TEXT_KEYS}
        assert set(numbers) == set(table.columns[3:])
        for key, v in numbers.items():
            want = math.nan if v is None else float(v)
            assert row[key] == want or (math.isnan(want) and math.isnan(row[key])), key
    # the swept parameter really differs between the rows
    a = table[table["trace"] == "a"]
    assert a["energy_discharged_mwh"].is_monotonic_increasing
    assert a["energy_discharged_mwh"].nunique() == 3
    csv = pd.read_csv(tmp / "out" / "metrics.csv")
    assert len(csv) == 6 and list(csv.columns) == list(table.columns)


def test_trace_axis_selects_and_orders_traces(case):
    tmp, sweep = case
    sweep.write_text(sweep.read_text() + '[[axis]]\npath = "replay.trace"\nvalues = ["b", 0]\n')
    spec = parse_replay_sweep(read_toml(sweep, "sweep"), sweep)
    assert [t.name for t in spec.traces] == ["b", "a"] and spec.n == 6
    sweep.write_text(sweep.read_text().replace('values = ["b", 0]', 'values = [1]'))
    run_sweep_file(sweep, tmp / "out", progress=False)
    table = pd.read_parquet(tmp / "out" / "metrics.parquet")
    assert list(table["trace"]) == ["b"] * 3


def test_resume_after_an_interruption_does_not_redo_finished_chunks(case):
    tmp, sweep = case
    spec = parse_replay_sweep(read_toml(sweep, "sweep"), sweep)
    ref_dir, out = tmp / "ref", tmp / "out"
    run_replay_sweep(spec, ref_dir, chunk_size=2, progress=False, verbose=False)

    class Interrupted(Exception):
        pass

    def stop_at_2(cid):
        if cid == 2:
            raise Interrupted
    with pytest.raises(Interrupted):
        run_replay_sweep(spec, out, chunk_size=2, progress=False, verbose=False,
                         _chunk_hook=stop_at_2)
    chunks = sorted((out / "chunks").glob("metrics_*.parquet"))
    assert [p.name for p in chunks] == ["metrics_000000.parquet", "metrics_000001.parquet"]
    assert not (out / "metrics.parquet").exists()
    stamps = {p.name: p.stat().st_mtime_ns for p in chunks}
    computed = []
    summary = run_replay_sweep(spec, out, progress=False, verbose=False,
                               _chunk_hook=computed.append)
    assert computed == [2, 3]            # 2 chunks per trace (3 variants, 2 per chunk)
    assert summary["chunks_done_before"] == 2 and summary["chunks_computed"] == 2
    assert {p.name: p.stat().st_mtime_ns for p in chunks} == stamps
    pd.testing.assert_frame_equal(pd.read_parquet(ref_dir / "metrics.parquet"),
                                  pd.read_parquet(out / "metrics.parquet"), check_exact=True)
    assert (ref_dir / "metrics.csv").read_bytes() == (out / "metrics.csv").read_bytes()
    # a finished sweep resumed is a no-op; a changed input is refused
    assert run_replay_sweep(spec, out, progress=False, verbose=False)["chunks_computed"] == 0
    (tmp / "site.toml").write_text(SITE.format(k=15.0, e=3.0))
    spec2 = parse_replay_sweep(read_toml(sweep, "sweep"), sweep)
    with pytest.raises(replay_sweep.ScenarioError, match="holds a different sweep"):
        run_replay_sweep(spec2, out, progress=False, verbose=False)


def test_dask_loopback_cluster_equals_the_local_run(case):
    pytest.importorskip("distributed")
    tmp, sweep = case
    spec = parse_replay_sweep(read_toml(sweep, "sweep"), sweep)
    run_replay_sweep(spec, tmp / "local", chunk_size=2, progress=False, verbose=False)
    run_replay_sweep(spec, tmp / "dask", chunk_size=2, workers=2, progress=False, verbose=False)
    pd.testing.assert_frame_equal(pd.read_parquet(tmp / "local" / "metrics.parquet"),
                                  pd.read_parquet(tmp / "dask" / "metrics.parquet"),
                                  check_exact=True)
    assert (tmp / "local" / "metrics.csv").read_bytes() == (tmp / "dask" / "metrics.csv").read_bytes()


BAD = [
    ('[replay]\ntraces = []\n', "replay.traces = []"),
    ('[replay]\ntraces = ["missing.csv"]\n', "replay.traces[0] = 'missing.csv': no such file"),
    ('[replay]\ntraces = ["a.csv"]\ninterpolation = "cubic"\n', "replay.interpolation = 'cubic'"),
    ('[replay]\ntraces = ["a.csv"]\ntemperature_c = 100.0\n', "replay.temperature_c = 100.0"),
    ('[replay]\ntraces = ["a.csv"]\nnominal_hz = 3.0\n', "replay.nominal_hz = 3.0"),
    ('[replay]\ntraces = ["a.csv"]\nspeed = 1\n', "replay.speed: unknown key"),
    ('[replay]\ntraces = ["a.csv", "a.csv"]\n', "two traces are named 'a'"),
    ('[replay]\ntraces = ["a.csv"]\n[[axis]]\npath = "grid.inertia_h_s"\nvalues = [2.0]\n',
     "a replay sweep moves site parameters"),
    ('[replay]\ntraces = ["a.csv"]\n[[axis]]\npath = "datacenter.ups.soc_min"\n'
     'values = [0.1, 0.9]\n', "soc_min"),
    ('[replay]\ntraces = ["a.csv"]\n[[axis]]\npath = "datacenter.ups.energy_mwh"\n'
     'values = [2.0, -1.0]\n', "energy_mwh = -1.0"),
    ('[replay]\ntraces = ["a.csv"]\n[[axis]]\npath = "datacenter.ups.k_mw_per_hr"\n'
     'values = [1.0]\n', "k_mw_per_hr"),
    ('[replay]\ntraces = ["a.csv"]\n[[axis]]\npath = "replay.trace"\nvalues = [3]\n',
     "3 is not a trace (valid: indices 0..0 or names 'a')"),
    ('[replay]\ntraces = ["a.csv"]\n[[axis]]\npath = "replay.trace"\nlinspace = [0, 1, 2]\n',
     "linspace: not for the trace axis"),
    ('base = "site.toml"\n[replay]\ntraces = ["a.csv"]\n', "a replay sweep has site instead of base"),
    ('[replay]\ntraces = ["mhz.csv"]\n', "mhz"),
    ('[replay]\ntraces = ["a.csv"]\n[[axis]]\npath = "datacenter.ups.energy_mwh"\n'
     'name = "soc_min"\nvalues = [2.0]\n', "axis name 'soc_min': a figure"),
    ('[replay]\ntraces = ["a.csv"]\n[[axis]]\npath = "datacenter.ups.soc_taper"\n'
     'values = [0.0001]\n', "soc_taper"),
]


@pytest.mark.parametrize("body, match", BAD)
def test_bad_replay_sweeps_exit_2_and_write_nothing(case, capsys, body, match):
    tmp, sweep = case
    pd.DataFrame({"time_s": np.arange(100.0), "frequency_hz": 1000.0 * excursions(100, 3)}).to_csv(
        tmp / "mhz.csv", index=False)
    sweep.write_text(('' if body.startswith("base") else 'site = "site.toml"\n') + body)
    out = tmp / "out"
    assert main(["sweep", str(sweep), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert match in err, err
    assert "Traceback" not in err
    assert not out.exists()


def test_site_without_datacenter_and_bad_chunk_size(case, capsys):
    tmp, sweep = case
    (tmp / "empty_site.toml").write_text('name = "x"\n')
    sweep.write_text(sweep.read_text().replace('site = "site.toml"', 'site = "empty_site.toml"'))
    assert main(["sweep", str(sweep), "--out", str(tmp / "out")]) == 2
    assert "datacenter: missing" in capsys.readouterr().err
    sweep.write_text(sweep.read_text().replace('empty_site.toml', 'site.toml'))
    assert main(["sweep", str(sweep), "--out", str(tmp / "out"), "--chunk-size", "100000"]) == 2
    assert "--chunk-size 100000" in capsys.readouterr().err
    assert not (tmp / "out").exists()


def test_assembled_table_has_the_union_of_the_chunks_columns(tmp_path):
    """Variants may report different figures (e.g. only product sites score delivery): the
    table has every column, in order of first appearance, null where a chunk lacks it."""
    from dcffr.sweep.runner import _assemble, _chunk_path

    chunks = [pd.DataFrame({"trace": ["a"], "status": ["ok"], "x_mw": [1.0]}),
              pd.DataFrame({"trace": ["b", "b"], "status": ["ok", "ok"], "y_s": [2.0, 3.0],
                            "x_mw": [4.0, 5.0]}),
              pd.DataFrame({"trace": ["c"], "status": ["ok"], "x_mw": [6.0]})]
    for cid, c in enumerate(chunks):
        _chunk_path(tmp_path, cid).parent.mkdir(exist_ok=True)
        c.to_parquet(_chunk_path(tmp_path, cid), index=False)
    summary = _assemble(tmp_path, {"n_chunks": 3, "n_scenarios": 4, "axes": ["trace"]})
    assert list(summary.columns) == ["trace", "status"]
    got = pd.read_parquet(tmp_path / "metrics.parquet")
    assert list(got.columns) == ["trace", "status", "x_mw", "y_s"]
    np.testing.assert_array_equal(got["x_mw"], [1.0, 4.0, 5.0, 6.0])
    np.testing.assert_array_equal(got["y_s"], [np.nan, 2.0, 3.0, np.nan])
    csv = pd.read_csv(tmp_path / "metrics.csv")
    pd.testing.assert_frame_equal(csv, got)


def test_sites_with_several_datacenters_prefix_their_figures(case):
    tmp, _ = case
    one = SITE.format(k=15.0, e=E_BASE).split("\n", 1)[1].replace("[datacenter]", "[[datacenter]]")
    two = one.replace('name = "dc"', 'name = "dc2"')
    (tmp / "site2.toml").write_text('name = "two"\n' + one + two)
    sweep = tmp / "two.toml"
    sweep.write_text('site = "site2.toml"\n[replay]\ntraces = ["a.csv"]\n'
                     '[[axis]]\npath = "datacenter.1.ups.energy_mwh"\nvalues = [2.0, 4.0]\n')
    run_sweep_file(sweep, tmp / "out", progress=False)
    table = pd.read_parquet(tmp / "out" / "metrics.parquet")
    assert "samples" in table and "dc_samples" not in table
    rec = read_frequency(tmp / "a.csv")
    ref = replay(rec, [load_site(tmp / "site2.toml")]).summaries
    for lane in ref:
        for key in ("energy_discharged_mwh", "soc_min", "activations"):
            assert table[f"{lane['datacenter']}_{key}"].iloc[0] == lane[key]
    # the second data center's UPS energy is swept: its cycles shrink, the first's do not
    efc = "equivalent_full_cycles"
    assert table[f"dc_{efc}"].iloc[0] == table[f"dc_{efc}"].iloc[1] > 0
    assert table[f"dc2_{efc}"].iloc[1] < 0.6 * table[f"dc2_{efc}"].iloc[0]


def test_axis_name_probe_replays_an_hour_at_the_trace_interval(tmp_path, monkeypatch):
    """The probe that names the figures replays an hour, not three samples: the fade
    projection repeats the replayed period segment by segment for up to 100 years, so a
    2 s probe cost ≈ 1.6e9 steps (≈ 100 s CPU) in every replay sweep's plan."""
    (tmp_path / "site.toml").write_text(SITE.format(k=15.0, e=E_BASE))
    (tmp_path / "a.csv").write_text("time_s,frequency_hz\n0,50\n1,50\n2,50\n")
    site = load_site(tmp_path / "site.toml")
    seen = []

    def spy(rec, sites):
        seen.append((rec.samples, rec.time_s[-1], rec.sampling_interval_s))
        return replay(rec, sites)

    monkeypatch.setattr(replay_sweep, "replay", spy)
    spec = parse_replay_sweep({"site": "site.toml", "replay": {"traces": ["a.csv"]},
                               "axis": [{"path": "datacenter.ups.energy_mwh", "name": "soc_min",
                                         "values": [1.0, 2.0]}]}, tmp_path / "sweep.toml")
    with pytest.raises(replay_sweep.ScenarioError, match="axis name .soc_min."):
        replay_sweep._check_axis_names(spec, site, 0.5)
    assert seen == [(7201, 3600.0, 0.5)]
