"""The cell temperature as a column of the trace (``--temperature-column``): carried by the
frequency reader with its samples, fed per sample into the ageing model; errors."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

import dcffr.io.frequency as fio
from dcffr.cli import main
from dcffr.io.frequency import read_frequency
from dcffr.models.datacenter import ControlParams, DataCenter, UpsParams
from dcffr.params import ScenarioError
from dcffr.replay import battery as bat
from dcffr.replay.run import Site, replay
from dcffr.sweep import run_sweep_file

DAY = 86400.0
UPS = UpsParams(k_mw_per_hz=15.0, tau_s=0.1, energy_mwh=5.0, soc_initial=0.5, soc_min=0.1,
                soc_max=0.9, eta_discharge=0.95, eta_charge=0.9, recharge_power_mw=0.0)
SITE = Site("s", (DataCenter(ups=UPS, control=ControlParams(strategy="ups_only",
                                                            deadband_hz=0.03)),))
SITE_TOML = """name = "s"
[datacenter]
power_mw = 20.0
[datacenter.ups]
k_mw_per_hz = 15.0
energy_mwh = 5.0
soc_initial = 0.5
[datacenter.control]
strategy = "ups_only"
"""


def excursions(n, seed=4):
    """1 s samples: excursions beyond the deadband both ways between quiet stretches."""
    rng = np.random.default_rng(seed)
    f = np.full(n, 50.0)
    k = 10
    while k < n:
        m = int(rng.integers(20, 80))
        f[k:k + m] = 50.0 + rng.choice((-1, 1)) * rng.uniform(0.05, 0.2, min(m, n - k))
        k += m + int(rng.integers(10, 40))
    return f


def write_trace(path, t, f, temp, name="cell_temp_c"):
    df = pd.DataFrame({"time_s": t, "frequency_hz": f, name: temp})
    if str(path).endswith(".parquet"):
        df.to_parquet(path)
    else:
        df.to_csv(path, index=False)
    return path


# --- the reader ---------------------------------------------------------------------------------

def test_temperature_travels_with_its_sample_through_the_rules(tmp_path):
    """Out of order, duplicates (first kept), NaN frequency (row dropped), an impossible value
    and a gap: the temperature of each kept sample is the one of its row."""
    rows = [(0, 50.0, 10), (1, 50.01, 11), (3, 49.99, 13), (2, 50.02, 12), (4, 50.0, 14),
            (4, 50.1, 99), (5, float("nan"), 99), (6, 57.0, 99), (7, 50.0, 17), (20, 50.0, 30),
            (21, 50.0, 31)]
    path = tmp_path / "f.csv"
    pd.DataFrame(rows, columns=["time_s", "frequency_hz", "T"]).to_csv(path, index=False)
    rec = read_frequency(path, temperature_column="T")
    assert rec.time_s.tolist() == [0, 1, 2, 3, 4, 7, 20, 21]
    assert rec.temperature_c.tolist() == [10, 11, 12, 13, 14, 17, 30, 31]
    assert (rec.out_of_order_samples, rec.duplicate_timestamps, rec.nan_samples,
            rec.impossible_samples, len(rec.gaps)) == (1, 1, 1, 1, 2)   # 4 -> 7 and 7 -> 20
    assert rec.temperature_column == "T" and not rec.temperature_c.flags.writeable
    # only when asked for ("T" would otherwise be a time column by name)
    assert read_frequency(path, time_column="time_s").temperature_c is None


def test_chunked_csv_parquet_and_several_files_give_the_same_temperatures(tmp_path, monkeypatch):
    n = 5000
    t = np.arange(n, dtype=float)
    f = excursions(n)
    temp = 20.0 + 10.0 * np.sin(t / 300.0)
    whole = read_frequency(write_trace(tmp_path / "a.csv", t, f, temp),
                           temperature_column="cell_temp_c")
    np.testing.assert_array_equal(whole.temperature_c, temp)
    monkeypatch.setattr(fio, "_CSV_CHUNK_BYTES", 4096)      # many CSV chunks
    chunked = read_frequency(tmp_path / "a.csv", temperature_column="cell_temp_c")
    np.testing.assert_array_equal(chunked.temperature_c, temp)
    pq = read_frequency(write_trace(tmp_path / "a.parquet", t, f, temp),
                        temperature_column="cell_temp_c")
    np.testing.assert_array_equal(pq.temperature_c, temp)
    parts = [write_trace(tmp_path / f"p{k}.csv", t[k * 2500:(k + 1) * 2500],
                         f[k * 2500:(k + 1) * 2500], temp[k * 2500:(k + 1) * 2500])
             for k in (1, 0)]
    np.testing.assert_array_equal(
        read_frequency(parts, temperature_column="cell_temp_c").temperature_c, temp)


@pytest.mark.parametrize("temps, match", [
    ([20.0, float("nan"), 21.0, float("nan")], r"2 of 4 samples are missing \(NaN\) or outside "
                                               r"\[-40, 80\] °C, the first at time_s = 1.0: nan"),
    ([20.0, 21.0, 85.0, 22.0], "1 of 4 samples .* the first at time_s = 2.0: 85.0"),
    ([293.0, 294.0, 295.0, 296.0], r"4 of 4 samples .*kelvin\? subtract 273.15"),
])
def test_bad_temperatures_refused_with_count_and_first_time(tmp_path, temps, match):
    path = write_trace(tmp_path / "f.csv", np.arange(4.0), [50.0] * 4, temps)
    with pytest.raises(ScenarioError, match=match):
        read_frequency(path, temperature_column="cell_temp_c")


def test_bad_temperature_columns_refused(tmp_path):
    path = write_trace(tmp_path / "f.csv", np.arange(4.0), [50.0] * 4, [20.0] * 4)
    with pytest.raises(ScenarioError, match=r"no column 'temp' \(temperature_column\); the "
                                            r"columns are \['time_s', 'frequency_hz', "
                                            r"'cell_temp_c'\]"):
        read_frequency(path, temperature_column="temp")
    with pytest.raises(ScenarioError, match="'frequency_hz' is the temperature column"):
        read_frequency(path, temperature_column="frequency_hz")
    with pytest.raises(ScenarioError, match="also the time or frequency column"):
        read_frequency(path, temperature_column="time_s", time_column="time_s")
    path.write_text("time_s,frequency_hz,T\n0,50,20\n1,50,warm\n")
    with pytest.raises(ScenarioError, match="temperature column 'T' is not numeric"):
        read_frequency(path, temperature_column="T")
    pd.DataFrame({"time_s": [0.0, 1.0], "f": [50.0, 50.0], "T": ["a", "b"]}).to_parquet(
        tmp_path / "f.parquet")
    with pytest.raises(ScenarioError, match="temperature column 'T' is not numeric"):
        read_frequency(tmp_path / "f.parquet", temperature_column="T")


# --- into the ageing ----------------------------------------------------------------------------

def test_a_constant_column_gives_exactly_the_constant_result(tmp_path):
    n = 4000
    t = np.arange(n, dtype=float)
    path = write_trace(tmp_path / "f.csv", t, excursions(n), np.full(n, 31.5))
    const = replay(read_frequency(path), [SITE], temperature_c=31.5, chunk_samples=1500)
    column = replay(read_frequency(path, temperature_column="cell_temp_c"), [SITE],
                    chunk_samples=1500)
    a, b = const.summaries[0], column.summaries[0]
    assert a["energy_discharged_mwh"] > 0.01 and a["cycle_fade_fraction"] > 0
    assert b.pop("temperature_column") == "cell_temp_c" and a.pop("temperature_column") is None
    assert a == b                     # every figure, bit for bit
    assert (b["temperature_c"], b["temperature_min_c"], b["temperature_max_c"]) == (31.5,) * 3


def _k_cal_lfp(temp_c, soc):
    """LFP calendar rate of the fitted model (as tests/test_battery.py)."""
    p = bat._LFP
    tk = temp_c + 273.15
    ua = bat._anode_potential_v(np.array(soc))
    return abs(p["p1"]) * math.exp(p["p2"] / tk) * math.exp(p["p3"] * float(ua) / tk)


def test_a_hotter_column_ages_faster_and_a_constant_soc_follows_the_closed_form(tmp_path):
    """Three days at nominal frequency (no activity, SOC constant at 0.5): the fade is the
    calendar closed form k_cal(T, 0.5) · t_days^0.526 for a column held at T; a column
    alternating between 15 and 35 °C every 6 h lies between the two."""
    t = np.arange(0.0, 3 * DAY + 1, 60.0)
    f = np.full(t.size, 50.0)
    fade = {}
    for name, temp in (("cold", np.full(t.size, 15.0)), ("hot", np.full(t.size, 35.0)),
                       ("mixed", np.where((t // 21600) % 2 == 0, 15.0, 35.0))):
        path = write_trace(tmp_path / f"{name}.csv", t, f, temp)
        s = replay(read_frequency(path, temperature_column="cell_temp_c"), [SITE]).summaries[0]
        assert s["soc_min"] == s["soc_max"] == 0.5 and s["cycle_fade_fraction"] == 0.0
        fade[name] = s["capacity_fade_fraction"]
        if name != "mixed":
            assert fade[name] == pytest.approx(_k_cal_lfp(temp[0], 0.5) * 3.0 ** 0.526,
                                               rel=1e-9)
    assert fade["cold"] < fade["mixed"] < fade["hot"]
    assert fade["hot"] > 2 * fade["cold"]


def test_summary_reports_the_time_weighted_temperature_of_the_analysed_time(tmp_path):
    """Gap skipped: the sample before the gap and the last hold 0 s and count nowhere."""
    t = np.array([0.0, 1, 2, 3, 10, 11])
    temp = np.array([10.0, 20, 30, 70, 50, 75])
    path = write_trace(tmp_path / "f.csv", t, [50.0] * 6, temp)
    s = replay(read_frequency(path, temperature_column="cell_temp_c"), [SITE]).summaries[0]
    assert s["analysed_time_s"] == 4.0
    assert s["temperature_c"] == pytest.approx((10 + 20 + 30 + 50) / 4, rel=1e-15)
    assert (s["temperature_min_c"], s["temperature_max_c"]) == (10.0, 50.0)


def test_constant_and_column_together_refused(tmp_path):
    path = write_trace(tmp_path / "f.csv", np.arange(4.0), [50.0] * 4, [20.0] * 4)
    rec = read_frequency(path, temperature_column="cell_temp_c")
    with pytest.raises(ScenarioError, match="temperature_c = 25.0 and temperature_column = "
                                            "'cell_temp_c': give one"):
        replay(rec, [SITE], temperature_c=25.0)


# --- the CLI and the sweep ----------------------------------------------------------------------

def replay_cli_with_column(tmp_path, capsys, temp):
    """``dcffr replay --json --temperature-column`` of a 1 s trace with excursions and the
    cell temperatures ``temp`` [°C]: (trace, site file, output folder, the printed summary)."""
    n = len(temp)
    trace = write_trace(tmp_path / "f.csv", np.arange(n, dtype=float), excursions(n), temp)
    site = tmp_path / "site.toml"
    site.write_text(SITE_TOML)
    out = tmp_path / "out"
    assert main(["replay", str(trace), "--site", str(site), "--out", str(out), "--json",
                 "--temperature-column", "cell_temp_c"]) == 0
    return trace, site, out, json.loads(capsys.readouterr().out)


def test_cli_temperature_column_and_its_errors(tmp_path, capsys):
    n = 600
    trace, site, _, doc = replay_cli_with_column(tmp_path, capsys, np.full(n, 40.0))
    assert doc["temperature_c"] == 40.0 and doc["temperature_column"] == "cell_temp_c"
    assert main(["replay", str(trace), "--site", str(site), "--out", str(tmp_path / "o2"),
                 "--temperature-column", "T"]) == 2
    err = capsys.readouterr().err
    assert "no column 'T'" in err and "'cell_temp_c'" in err and not (tmp_path / "o2").exists()
    with pytest.raises(SystemExit) as exc:
        main(["replay", str(trace), "--site", str(site), "--out", str(tmp_path / "o3"),
              "--temperature-column", "cell_temp_c", "--temperature-c", "20"])
    assert exc.value.code == 2
    assert "not allowed with argument" in capsys.readouterr().err
    assert not (tmp_path / "o3").exists()


def test_sweep_temperature_column_equals_the_replay(tmp_path, capsys):
    n = 1200
    t = np.arange(n, dtype=float)
    temp = 25.0 + 15.0 * np.sin(t / 100.0)
    write_trace(tmp_path / "a.csv", t, excursions(n, 7), temp)
    (tmp_path / "site.toml").write_text(SITE_TOML)
    sweep = tmp_path / "sweep.toml"
    sweep.write_text('site = "site.toml"\n[replay]\ntraces = ["a.csv"]\n'
                     'temperature_column = "cell_temp_c"\n[[axis]]\n'
                     'path = "datacenter.ups.energy_mwh"\nvalues = [5.0, 8.0]\n')
    run_sweep_file(sweep, tmp_path / "out", progress=False)
    table = pd.read_parquet(tmp_path / "out" / "metrics.parquet")
    rec = read_frequency(tmp_path / "a.csv", temperature_column="cell_temp_c")
    from dcffr.replay.run import load_site
    ref = replay(rec, [load_site(tmp_path / "site.toml")]).summaries[0]
    row = table.iloc[0]
    for key in ("temperature_c", "temperature_min_c", "temperature_max_c",
                "capacity_fade_fraction", "energy_discharged_mwh"):
        assert row[key] == ref[key], key
    assert 24.0 < ref["temperature_c"] < 26.0 and ref["temperature_max_c"] > 39.9
    sweep.write_text(sweep.read_text().replace("[replay]\n", "[replay]\ntemperature_c = 20.0\n"))
    assert main(["sweep", str(sweep), "--out", str(tmp_path / "out2")]) == 2
    assert ("replay.temperature_c = 20.0 and replay.temperature_column = 'cell_temp_c'"
            in capsys.readouterr().err)
    assert not (tmp_path / "out2").exists()


def report_row(out, key):
    """The cells after the label of the report table's row ``key`` (report.html)."""
    import re

    html = (out / "report.html").read_text()
    row = re.search(rf'<tr data-key="{re.escape(key)}">(.*?)</tr>', html)
    assert row, key
    return re.findall(r"<td>(.*?)</td>", row.group(1))[1:]


def test_report_shows_the_temperature_columns_lowest_mean_and_highest(tmp_path, capsys):
    """report.html carries the column's time-weighted mean, lowest and highest value over the
    held samples (the last sample, held 0 s, is in none): by hand from the column."""
    n = 900
    temp = 25.0 + 10.0 * np.sin(np.arange(n) / 60.0)
    temp[-1] = 70.0                      # held 0 s: in no figure
    _, _, out, doc = replay_cli_with_column(tmp_path, capsys, temp)
    held = temp[:-1]
    assert doc["temperature_c"] == pytest.approx(held.mean(), rel=1e-12)
    assert (doc["temperature_min_c"], doc["temperature_max_c"]) == (held.min(), held.max())
    for key, value in (("temperature_min_c", held.min()), ("temperature_c", held.mean()),
                       ("temperature_max_c", held.max())):
        assert report_row(out, key) == [f"{value:.2f}"], key
