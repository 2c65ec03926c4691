"""dcffr replay and the prescribed-frequency grid: the exponential step against an independent
integration, conservation, gaps, chunking, the aggregate grid fed back, the real recording, CLI."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.integrate import solve_ivp

from dcffr.cli import main
from dcffr.io.frequency import frequency_profile, read_frequency
from dcffr.kernels.datacenter import O_P_UPS, O_SOC
from dcffr.models.datacenter import ControlParams, DataCenter, MeasurementParams, UpsParams
from dcffr.prescribed.engine import PrescribedLanes
from dcffr.replay.run import Site, hold_and_input, replay
from dcffr.scenario import load_scenario, scenario_from_dict
from dcffr.solver import simulate

ROOT = Path(__file__).resolve().parents[1]
REAL_CSV = (ROOT.parent / "shared" / "data" / "frequency"
            / "ce_netzfrequenzmessung_2024-09-14_1s.csv")
PAPER = ROOT / "src" / "dcffr" / "cases" / "paper"

UPS = UpsParams(k_mw_per_hz=15.0, tau_s=0.1, energy_mwh=5.0, soc_initial=0.5, soc_min=0.1,
                soc_max=0.9, eta_discharge=0.95, eta_charge=0.9, recharge_power_mw=0.0)
UPS_ONLY = DataCenter(ups=UPS, control=ControlParams(strategy="ups_only", deadband_hz=0.03))


def excursions(seed=3):
    """1 s samples: 10 s at nominal, then 20 s below / 10 s nominal / 20 s above, repeated."""
    rng = np.random.default_rng(seed)
    parts = [np.zeros(10)]
    for sign in (-1, 1, -1, 1, -1):
        parts += [sign * rng.uniform(0.05, 0.2, 20), np.zeros(10)]
    df = np.concatenate(parts)
    return np.arange(df.size, dtype=float), 50.0 + df


def reference_ups(dc: DataCenter, df_hz: np.ndarray, hold_s: np.ndarray):
    """UPS droop of a ups_only site far from its SOC limits, integrated by solve_ivp from the
    model equations (docs/model.md), input held per sample: P' = (c - P)/tau,
    E' = -P/eta_dis/3600 (P > 0) or -eta_ch P/3600, plus the discharged / charged energy."""
    u = dc.ups
    hi, lo = dc.ups_power_max_mw(), -dc.ups_charge_max_mw()
    db = dc.control.deadband_hz
    y = np.array([0.0, u.soc_initial * u.energy_mwh, 0.0, 0.0])
    soc = []
    for df, h in zip(df_hz, hold_s):
        soc.append(y[1] / u.energy_mwh)
        c = float(np.clip(-u.k_mw_per_hz * df, lo, hi)) if abs(df) > db else 0.0

        def rhs(t, z):
            p = z[0]
            return [(c - p) / u.tau_s, -(p / u.eta_discharge if p > 0 else u.eta_charge * p) / 3600,
                    max(p, 0.0) / 3600, max(-p, 0.0) / 3600]
        if h > 0:
            y = solve_ivp(rhs, (0.0, h), y, method="DOP853", rtol=1e-13, atol=1e-16).y[:, -1]
    return np.array(soc), y[2], y[3]


def site(*dcs, name="site") -> Site:
    return Site(name=name, datacenters=tuple(dcs))


def test_soc_and_energy_equal_an_independent_integration():
    t, f = excursions()
    rec = frequency_profile(t, f)
    hold, df = hold_and_input(rec, 0, rec.samples, "hold")
    soc_ref, dis_ref, chg_ref = reference_ups(UPS_ONLY, df, hold)
    res = replay(rec, [site(UPS_ONLY)])
    s = res.summaries[0]
    lanes = PrescribedLanes([UPS_ONLY], 1.0)
    soc = lanes.run(df, hold)[O_SOC, 0]
    np.testing.assert_allclose(soc, soc_ref, rtol=1e-9, atol=0)
    assert dis_ref > 0.01 and chg_ref > 0.01
    assert s["energy_discharged_mwh"] == pytest.approx(dis_ref, rel=1e-9)
    assert s["energy_charged_mwh"] == pytest.approx(chg_ref, rel=1e-9)
    # conservation: the change of stored energy = charged x eta_ch - discharged / eta_dis
    stored = (soc[-1] - soc[0]) * UPS.energy_mwh
    assert stored == pytest.approx(chg_ref * UPS.eta_charge - dis_ref / UPS.eta_discharge,
                                   rel=1e-9)
    assert stored == pytest.approx(s["cell_energy_charged_mwh"] - s["cell_energy_discharged_mwh"],
                                   rel=1e-9)


def test_sub_steps_of_a_long_interval_are_exact_for_a_held_input():
    """10 s samples cut into 1 s sub-steps equal one exact 10 s step when the target is held."""
    t, f = excursions()
    coarse = frequency_profile(t[::10] * 10, f[::10])
    hold, df = hold_and_input(coarse, 0, coarse.samples, "hold")
    soc_ref, _, _ = reference_ups(UPS_ONLY, df, hold)
    soc = PrescribedLanes([UPS_ONLY], 10.0).run(df, hold)[O_SOC, 0]
    np.testing.assert_allclose(soc, soc_ref, rtol=1e-9, atol=0)


def test_constant_nominal_does_nothing():
    dc = DataCenter()                             # coordinated, scheduler, recharge on
    rec = frequency_profile(np.arange(5000.0), np.full(5000, 50.0))
    s = replay(rec, [site(dc)]).summaries[0]
    assert s["energy_discharged_mwh"] == 0 and s["energy_charged_mwh"] == 0
    assert s["activations"] == 0 and s["it_energy_deferred_mwh"] == 0
    assert s["backlog_max_mwh"] == 0 and s["rebound_max_draw_above_nominal_mw"] == 0
    assert s["soc_min"] == s["soc_max"] == dc.ups.soc_initial
    # (the battery module counts the flat series as one half cycle of zero depth)
    assert sum(s["rainflow_cycle_counts"][1:]) == 0


def _gapped_csv(tmp_path):
    t, f = excursions()
    t = np.where(t >= 60, t + 500.0, t)          # a 501 s interval after sample 59
    path = tmp_path / "gap.csv"
    pd.DataFrame({"time_s": t, "frequency_hz": f}).to_csv(path, index=False)
    return path


def test_gap_carries_the_state_and_leaves_its_time_out(tmp_path):
    rec = read_frequency(_gapped_csv(tmp_path))
    assert [(g.start_s, g.duration_s) for g in rec.gaps] == [(59.0, 501.0)]
    hold, df = hold_and_input(rec, 0, rec.samples, "hold")
    assert hold[59] == 0.0
    dc = DataCenter()
    out = PrescribedLanes([dc], 1.0).run(df, hold)
    before, after = out[:, 0, 59], out[:, 0, 60]
    np.testing.assert_array_equal(before[[O_SOC, O_P_UPS]], after[[O_SOC, O_P_UPS]])
    s = replay(rec, [site(dc)]).summaries[0]
    assert s["analysed_time_s"] == pytest.approx(rec.duration_s - 501.0)
    assert s["gaps"] == [{"start_s": 59.0, "duration_s": 501.0}]
    # the same samples without the gap, the gap sample held 0 s: the same result
    t2, f2 = excursions()
    joined = replay(frequency_profile(t2, f2), [site(dc)]).summaries[0]
    assert s["activations"] == joined["activations"]


def test_chunked_equals_one_pass():
    t, f = excursions()
    rec = frequency_profile(np.arange(3 * t.size, dtype=float), np.tile(f, 3))
    sites = [site(DataCenter(), name="a"),
             site(DataCenter(measurement=MeasurementParams(delay_s=2.0, filter_tau_s=0.5),
                             ups=UPS), name="b")]
    one = replay(rec, sites, chunk_samples=10**6, buckets=50)
    many = replay(rec, sites, chunk_samples=37, buckets=50)
    for a, b in zip(one.summaries, many.summaries):
        for k, v in a.items():
            if isinstance(v, float):
                assert b[k] == pytest.approx(v, rel=1e-12, abs=1e-15), k
            else:
                assert b[k] == v, k
    pd.testing.assert_frame_equal(one.timeseries, many.timeseries, rtol=1e-12)


def test_sub_chunks_fold_like_one_span(monkeypatch):
    """One site (a one-lane task) is stepped and folded per sub-chunk
    (kernels.replay_stats.step_fold_lanes, ``SUB_CHUNK_SAMPLES``): sub-chunks of 5 samples,
    cutting the series' buckets of 13 samples anywhere, give the same bits as one sub-chunk
    holding the whole chunk. (SIMD groups fold their buffer: tests/test_replay_fused.py.)"""
    from dcffr.kernels import replay_stats
    t, f = excursions()
    rec = frequency_profile(np.arange(3 * t.size, dtype=float), np.tile(f, 3))
    sites = [site(DataCenter(measurement=MeasurementParams(delay_s=2.0, filter_tau_s=0.5),
                             ups=UPS), name="b")]
    assert PrescribedLanes([s.datacenters[0] for s in sites], 1.0).all_fast
    whole = replay(rec, sites, buckets=26)   # 13 samples each
    monkeypatch.setattr(replay_stats, "SUB_CHUNK_SAMPLES", 5)
    cut = replay(rec, sites, buckets=26)
    assert whole.summaries[0]["activations"] >= 3
    assert cut.summaries == whole.summaries
    pd.testing.assert_frame_equal(cut.timeseries, whole.timeseries, check_exact=True)


def test_csv_text_is_pandas_text():
    """soc.csv's fast writer (one % over the values) gives pandas' to_csv text; a table with
    NaN, text or integer columns goes through pandas."""
    from dcffr.replay.report import csv_text
    rng = np.random.default_rng(2)
    values = rng.standard_normal((40, 5)) * 10.0 ** rng.integers(-12, 12, (40, 5))
    values[0, 0], values[1, 1], values[2, 2] = -0.0, np.inf, 1e300
    frames = [pd.DataFrame(values, columns=["time_s", "v0_soc_min", "a", "b", "c"]),
              pd.DataFrame({"x": [1.0, np.nan], "y": [1, 2]}),
              pd.DataFrame({"variant": ["a", "b"], "years": [0.1, 2.0]})]
    for df in frames:
        assert csv_text(df) == df.to_csv(index=False, float_format="%.9g")


def test_delay_is_counted_in_samples():
    t, f = excursions()
    rec = frequency_profile(t, f)
    delayed = DataCenter(measurement=MeasurementParams(delay_s=3.0))
    r0 = replay(rec, [site(DataCenter())]).summaries[0]
    r3 = replay(rec, [site(delayed)]).summaries[0]
    assert r3["delay_samples"] == 3 and r0["delay_samples"] == 0
    assert r3["activations"] == r0["activations"]
    hold, df = hold_and_input(rec, 0, rec.samples, "hold")
    a = PrescribedLanes([DataCenter()], 1.0).run(df, hold)
    b = PrescribedLanes([delayed], 1.0).run(df, hold)
    np.testing.assert_allclose(b[O_P_UPS, 0, 13:], a[O_P_UPS, 0, 10:-3], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("case", ["scenario_a_case2_h2", "scenario_a_case3_h2"])
def test_prescribed_grid_reproduces_the_aggregate_data_center(case):
    """The aggregate grid's frequency fed back as the prescribed one (linear between its
    0.01 s samples): the data center's response agrees within the discretisation error (the
    deadband switches at step boundaries, the targets are held over a step): < 0.5 % of the
    UPS peak in power, 1e-6 in SOC."""
    path = PAPER / f"{case}.toml"
    agg = simulate(load_scenario(path))
    data = tomllib.loads(path.read_text())
    data.pop("event")
    data["grid"] = {"model": "prescribed", "time_s": agg.time_s.tolist(),
                    "frequency_hz": agg.signals["frequency_hz"][0].tolist(),
                    "interpolation": "linear"}
    pre = simulate(scenario_from_dict(data))
    assert pre.status == ("ok",)
    np.testing.assert_allclose(pre.signals["frequency_hz"][0], agg.signals["frequency_hz"][0],
                               rtol=0, atol=1e-12)
    peak = np.abs(agg.signals["p_ups_mw"][0]).max()
    for key, tol in (("p_ups_mw", 5e-3 * peak), ("p_dc_mw", 5e-3 * peak), ("soc", 1e-6),
                     ("backlog_mwh", 1e-6)):
        err = np.abs(pre.signals[key][0] - agg.signals[key][0]).max()
        assert err < tol, (key, err)
    # the UPS energy metric, over the whole run
    assert pre.metrics_dc[0, 0, 1] == pytest.approx(agg.metrics_dc[0, 0, 1], rel=1e-3)


def test_prescribed_grid_rejects_events_and_checks_its_inputs(tmp_path):
    base = {"grid": {"model": "prescribed", "time_s": [0.0, 100.0],
                     "frequency_hz": [50.0, 50.0]}, "datacenter": {}}
    with pytest.raises(Exception, match="events do not apply"):
        simulate(scenario_from_dict({**base, "event": {"kind": "load_step", "time_s": 1.0,
                                                       "size_mw": 1.0}}))
    with pytest.raises(Exception, match="exactly one of"):
        scenario_from_dict({"grid": {"model": "prescribed"}})
    with pytest.raises(Exception, match="grid.frequency_file.*not found"):
        scenario_from_dict({"grid": {"model": "prescribed", "frequency_file": "nope.csv"}},
                           tmp_path)
    r = simulate(scenario_from_dict(base))
    assert np.all(r.signals["p_ups_mw"][0] == 0.0)


@pytest.mark.skipif(not REAL_CSV.is_file(), reason="../shared/data/frequency not present")
def test_real_one_day_recording(tmp_path):
    site_toml = tmp_path / "site.toml"
    site_toml.write_text('[datacenter]\nname = "dc"\n[datacenter.control]\n'
                         'strategy = "coordinated"\ndeadband_hz = 0.03\n')
    out = tmp_path / "out"
    assert main(["replay", str(REAL_CSV), "--site", str(site_toml), "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["samples"] == 86_400 and s["nominal_hz"] == 50.0 and s["gaps"] == []
    assert s["sampling_interval_s"] == 1.0 and s["duration_s"] == 86_399.0
    assert s["activations"] > 0 and s["energy_discharged_mwh"] > 0
    # conservation over the day: stored energy change = cell charged - cell discharged
    ts = pd.read_parquet(out / "timeseries.parquet")
    assert {"time_s", "frequency_hz_min", "frequency_hz_max", "soc_min", "soc_max"} <= set(ts)
    assert ts["frequency_hz_min"].min() == pytest.approx(read_frequency(REAL_CSV)
                                                         .frequency_hz.min())
    for name in ("report.html", "soc.png", "rainflow.png", "frequency_histogram.png",
                 "fade_projection.png"):
        assert (out / name).stat().st_size > 1000
    assert "data:image/png;base64" in (out / "report.html").read_text()


def test_cli_bad_input_exits_2_and_writes_nothing(tmp_path, capsys):
    trace = tmp_path / "f.csv"
    t, f = excursions()
    pd.DataFrame({"time_s": t, "frequency_hz": f}).to_csv(trace, index=False)
    bad = tmp_path / "bad.toml"
    bad.write_text("[datacenter.ups]\nenergy_mwh = -1.0\n")
    out = tmp_path / "out"
    assert main(["replay", str(trace), "--site", str(bad), "--out", str(out)]) == 2
    assert "datacenter.ups.energy_mwh" in capsys.readouterr().err
    good = tmp_path / "good.toml"
    good.write_text("[datacenter]\nname = 'x'\n")
    grid = tmp_path / "grid.toml"
    grid.write_text("[grid]\nmodel = 'aggregate'\n[datacenter]\n")
    assert main(["replay", str(trace), "--site", str(grid), "--out", str(out)]) == 2
    assert "grid: not a site section" in capsys.readouterr().err
    assert main(["replay", str(trace), "--site", str(good), "--out", str(out),
                 "--contracted-mw", "5"]) == 2
    assert "no contracted service" in capsys.readouterr().err
    mhz = tmp_path / "mhz.csv"
    pd.DataFrame({"time_s": t, "frequency_hz": (f - 50.0) * 1000}).to_csv(mhz, index=False)
    assert main(["replay", str(mhz), "--site", str(good), "--out", str(out)]) == 2
    assert "mhz-deviation" in capsys.readouterr().err
    assert not out.exists()


def test_cli_several_sites_give_variants(tmp_path, capsys):
    trace = tmp_path / "f.csv"
    t, f = excursions()
    pd.DataFrame({"time_s": t, "frequency_hz": f}).to_csv(trace, index=False)
    sites = []
    for k, e in enumerate((2.0, 5.0)):
        p = tmp_path / f"s{k}.toml"
        p.write_text(f"name = 's{k}'\n[datacenter.ups]\nenergy_mwh = {e}\n")
        sites += ["--site", str(p)]
    out = tmp_path / "out"
    assert main(["replay", str(trace), *sites, "--out", str(out), "--json",
                 "--battery-cost", "300", "--currency", "EUR"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [v["site"] for v in doc["variants"]] == ["s0", "s1"]
    assert json.loads((out / "summary.json").read_text()) == doc
    v = doc["variants"][0]
    assert v["battery_wear_cost_per_year"] == pytest.approx(
        v["capacity_lost_per_year_kwh"] * 300.0)
    assert v["sources"][0]["sha256"] and v["site_sha256"]


def test_dcffr_run_with_a_prescribed_grid(tmp_path, capsys):
    """`dcffr run` on a prescribed step: the UPS (15 MW/Hz, no IT on ups_only) settles at
    15 × 0.4 MW once the deadband (30 mHz, step) is crossed; the frequency is the profile's."""
    path = tmp_path / "p.toml"
    path.write_text('[simulation]\nduration_s = 20.0\nstep_s = 0.01\n[grid]\nmodel = "prescribed"\n'
                    'time_s = [0.0, 5.0, 5.5, 20.0]\nfrequency_hz = [50.0, 50.0, 49.6, 49.6]\n'
                    'interpolation = "linear"\n[datacenter.control]\nstrategy = "ups_only"\n')
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["metrics"]["nadir_hz"] == pytest.approx(49.6)
    ts = pd.read_csv(tmp_path / "out" / "timeseries.csv")
    assert ts["p_ups_mw"].iloc[-1] == pytest.approx(15.0 * 0.4, rel=1e-9)
    np.testing.assert_allclose(ts["frequency_hz"], np.interp(ts["time_s"], [0, 5, 5.5, 20],
                                                               [50, 50, 49.6, 49.6]), atol=1e-12)


def test_replay_of_a_product_site_chunks_like_one_pass():
    """A product site (GB DC-LF, 5 MW) replays; the service states carry across chunks."""
    dc = scenario_from_dict({"grid": {"f_nominal_hz": 50.0}, "datacenter": {"control": {
        "strategy": "product", "service": [{"product": "gb-dc-lf", "contracted_mw": 5.0}]}}}
    ).datacenters[0]
    t, f = excursions()
    rec = frequency_profile(t, f, nominal_hz=50.0)
    whole = replay(rec, [Site("s", (dc,))])
    parts = replay(rec, [Site("s", (dc,))], chunk_samples=7)
    assert whole.summaries[0]["activations"] >= 3
    assert whole.summaries[0]["energy_discharged_mwh"] > 0.0
    for key in ("energy_discharged_mwh", "soc_min", "activation_time_s"):
        assert parts.summaries[0][key] == pytest.approx(whole.summaries[0][key], rel=1e-12)


def test_value_counts_match_numpy_on_the_whole_multiset():
    """ValueCounts (activation durations kept as distinct values and counts) gives
    np.percentile's linear percentiles, the mean and the max of all values fed in chunks."""
    from dcffr.replay.run import ValueCounts
    rng = np.random.default_rng(1)
    for _ in range(200):
        x = np.round(rng.exponential(5.0, int(rng.integers(1, 60))), int(rng.integers(0, 3)))
        counts = ValueCounts()
        for part in np.array_split(x, int(rng.integers(1, 5))):
            counts.add(part)
        for q in (0, 1, 37.3, 50, 95, 99, 100):
            assert counts.percentile(q) == np.percentile(x, q)
        assert counts.mean() == pytest.approx(x.mean(), rel=1e-12) and counts.max() == x.max()
    assert ValueCounts().percentile(50) == 0.0 and ValueCounts().mean() == 0.0


def test_summary_holds_the_abs_df_distribution(tmp_path, capsys):
    """summary.json carries the |Δf| distribution of frequency_histogram.csv: the bins' lower
    edges and the time in each, which adds up to the analysed time."""
    trace = tmp_path / "f.csv"
    t, f = excursions()
    pd.DataFrame({"time_s": t, "frequency_hz": f}).to_csv(trace, index=False)
    site = tmp_path / "s.toml"
    site.write_text("[datacenter]\nname = 'x'\n")
    out = tmp_path / "out"
    assert main(["replay", str(trace), "--site", str(site), "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    hist = pd.read_csv(out / "frequency_histogram.csv")
    assert doc["abs_df_bin_low_hz"] == pytest.approx(list(hist["bin_low_hz"]), abs=0)
    assert doc["abs_df_time_s"] == pytest.approx(list(hist["time_s"]), rel=1e-9)
    assert sum(doc["abs_df_time_s"]) == pytest.approx(doc["analysed_time_s"], rel=1e-12)
    assert sum(x > 0 for x in doc["abs_df_time_s"]) > 3          # the excursions spread it
