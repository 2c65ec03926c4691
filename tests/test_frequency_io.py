"""The frequency-recording reader (dcffr.io.frequency), each rule on a file built in tmp_path.

Expected values are written by hand from the constructed files; the real one-day recording is
checked against the statistics its provider computed independently (manifest.json).
"""

from __future__ import annotations

import gzip
import hashlib
import json
import math
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.csv as pacsv
import pytest

from dcffr.io.frequency import FrequencyGap, frequency_profile, read_frequency
from dcffr.params import ScenarioError

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT.parent / "shared" / "data" / "frequency"
REAL_CSV = REAL / "ce_netzfrequenzmessung_2024-09-14_1s.csv"


def write(tmp_path, name: str, text: str | bytes) -> Path:
    path = tmp_path / name
    path.write_bytes(text.encode() if isinstance(text, str) else text)
    return path


def series_csv(tmp_path, name, t, f, header="time_s,frequency_hz") -> Path:
    lines = [header] + [f"{float(a)!r},{'' if b is None else repr(float(b))}" for a, b in zip(t, f)]
    return write(tmp_path, name, "\n".join(lines) + "\n")


def wave(n, nominal=50.0, dt=1.0):
    """n samples at dt around nominal (±20 mHz, 1 mHz resolution)."""
    t = np.arange(n) * dt
    return t, np.round(nominal + 0.02 * np.sin(t / 7.0), 3)


def raises(match, fn, *args, **kw):
    with pytest.raises(ScenarioError, match=match) as info:
        fn(*args, **kw)
    return str(info.value)


# --------------------------------------------------------------------------- nominal, unit

@pytest.mark.parametrize("nominal", [50.0, 60.0])
def test_nominal_detected(tmp_path, nominal):
    t, f = wave(100, nominal)
    rec = read_frequency(series_csv(tmp_path, "f.csv", t, f))
    assert rec.nominal_hz == nominal and rec.nominal_source == "detected"
    assert rec.samples == 100 and rec.sampling_interval_s == 1.0 and rec.duration_s == 99.0
    np.testing.assert_array_equal(rec.frequency_hz, f)
    np.testing.assert_array_equal(rec.time_s, t)
    assert rec.gaps == () and rec.start is None


def test_nominal_given_must_match_the_data(tmp_path):
    path = series_csv(tmp_path, "f.csv", *wave(50, 50.0))
    assert read_frequency(path, nominal_hz=50).nominal_source == "given"
    raises(r"median frequency 50.* not within 1 Hz of nominal_hz = 60", read_frequency, path,
           nominal_hz=60)
    raises(r"neither 50 nor 60", read_frequency, series_csv(tmp_path, "g.csv", *wave(50, 55.0)))
    odd = series_csv(tmp_path, "h.csv", *wave(50, 55.0))
    assert read_frequency(odd, nominal_hz=55).nominal_hz == 55


def test_mhz_column_refused_with_the_option_named(tmp_path):
    t, f = wave(100, 50.0)
    path = series_csv(tmp_path, "f.csv", t, np.round(f * 1000.0, 0))
    msg = raises(r"absolute frequency in mHz", read_frequency, path)
    assert "unit='mhz'" in msg and "--unit mhz" in msg and str(path) in msg
    rec = read_frequency(path, unit="mhz")
    np.testing.assert_allclose(rec.frequency_hz, f, rtol=0, atol=1e-12)
    assert rec.nominal_hz == 50.0 and rec.unit == "mhz"


def test_deviation_refused_with_the_option_named(tmp_path):
    t, f = wave(200, 50.0)
    dev_mhz = np.round((f - 50.0) * 1000.0, 0)
    p_mhz = series_csv(tmp_path, "mhz.csv", t, dev_mhz)
    msg = raises(r"deviation from nominal in mHz", read_frequency, p_mhz)
    assert "unit='mhz-deviation'" in msg and "--unit mhz-deviation" in msg and "--nominal" in msg
    raises(r"give nominal_hz", read_frequency, p_mhz, unit="mhz-deviation")
    rec = read_frequency(p_mhz, unit="mhz-deviation", nominal_hz=50)
    np.testing.assert_allclose(rec.frequency_hz, 50.0 + dev_mhz / 1000.0, rtol=0, atol=1e-12)
    # a Hz deviation
    p_hz = series_csv(tmp_path, "hz.csv", t, np.round(f - 50.0, 3))
    assert "unit='hz-deviation'" in raises(r"deviation from nominal in Hz", read_frequency, p_hz)
    rec = read_frequency(p_hz, unit="hz-deviation", nominal_hz=60)
    np.testing.assert_allclose(rec.frequency_hz, 60.0 + np.round(f - 50.0, 3), atol=1e-12)
    # mHz read as a Hz deviation is impossible (|values| up to 20 "Hz"): refused, not clipped
    raises(r"deviation from nominal in mHz", read_frequency, p_mhz, unit="hz-deviation",
           nominal_hz=50)
    # absolute Hz declared as a deviation is refused too
    raises(r"absolute frequency in Hz", read_frequency, series_csv(tmp_path, "abs.csv", t, f),
           unit="mhz-deviation", nominal_hz=50)


# --------------------------------------------------------------------------- sample rules

def test_gaps_listed_and_policies(tmp_path):
    # 1 s samples 0..99, a single missing sample at 50 (a 2 s interval: not a gap),
    # then nothing from 99 to 111 (a 12 s interval: a gap)
    t = [float(x) for x in range(100) if x != 50] + [float(x) for x in range(111, 150)]
    f = [50.0 + 0.001 * (i % 7) for i in range(len(t))]
    path = series_csv(tmp_path, "f.csv", t, f)
    rec = read_frequency(path)
    assert rec.sampling_interval_s == 1.0
    assert rec.gaps == (FrequencyGap(start_s=99.0, duration_s=12.0),)
    assert rec.gap_time_s == 12.0
    assert rec.summary()["gaps"] == [{"start_s": 99.0, "duration_s": 12.0}]
    assert rec.segments == (slice(0, 99), slice(99, len(t)))
    assert rec.time_s[rec.segments[1]][0] == 111.0
    np.testing.assert_array_equal(rec.in_gap([98.0, 99.0, 99.5, 105.0, 111.0, 112.0]),
                                  [False, False, True, True, False, False])
    held = read_frequency(path, gaps="hold")
    assert held.gaps == rec.gaps and held.segments == (slice(0, len(t)),)
    msg = raises(r"1 gap\(s\).*12 s at 99 s.*gaps='fail'", read_frequency, path, gaps="fail")
    assert "'skip'" in msg and "'hold'" in msg


@pytest.mark.parametrize("dt", [0.01, 0.1, 60.0])
def test_sampling_interval_range_ends_and_float_rounding(tmp_path, dt):
    """k × dt written as decimals: intervals differ from dt by rounding only, so no gaps."""
    t = np.arange(3000) * dt
    rec = read_frequency(series_csv(tmp_path, "f.csv", t, np.full(t.size, 50.0)))
    assert rec.sampling_interval_s == dt and rec.gaps == ()


def test_irregular_sampling(tmp_path):
    """Per-cycle timestamps (20 ms ± 10 % jitter): the median interval, no gaps; one lost
    stretch of 0.2 s is a gap."""
    rng = np.random.default_rng(1)
    dt = 0.02 * (1.0 + rng.uniform(-0.1, 0.1, 5000))
    dt[2500] = 0.2
    t = np.concatenate(([0.0], np.cumsum(dt)))
    rec = read_frequency(series_csv(tmp_path, "f.csv", t, np.full(t.size, 50.0)))
    assert rec.sampling_interval_s == pytest.approx(float(np.median(dt)), rel=1e-6)
    assert len(rec.gaps) == 1 and rec.gaps[0].start_s == pytest.approx(t[2500], abs=1e-9)
    assert rec.gaps[0].duration_s == pytest.approx(0.2, abs=1e-9)


def test_duplicates_dropped_keeping_the_first(tmp_path):
    t = [0, 1, 1, 2, 3, 3, 3, 4, 5]
    f = [50.0, 50.01, 50.01, 50.02, 50.03, 50.05, 50.03, 50.04, 50.05]
    rec = read_frequency(series_csv(tmp_path, "f.csv", t, f))
    assert rec.duplicate_timestamps == 3 and rec.conflicting_duplicates == 1
    np.testing.assert_array_equal(rec.time_s, [0, 1, 2, 3, 4, 5])
    np.testing.assert_array_equal(rec.frequency_hz, [50.0, 50.01, 50.02, 50.03, 50.04, 50.05])


def test_local_disorder_sorted_and_counted_a_clock_jump_refused(tmp_path):
    t = [0, 1, 3, 2, 4, 6, 5, 7]
    f = [50.0, 50.001, 50.003, 50.002, 50.004, 50.006, 50.005, 50.007]
    rec = read_frequency(series_csv(tmp_path, "f.csv", t, f))
    assert rec.out_of_order_samples == 2
    np.testing.assert_array_equal(rec.time_s, np.arange(8.0))
    np.testing.assert_allclose(rec.frequency_hz, 50.0 + 0.001 * np.arange(8), atol=1e-12)
    # an hour repeated (naive local time at a daylight-saving change): refused
    iso = ["2024-10-27T01:59:58", "2024-10-27T01:59:59", "2024-10-27T02:00:00",
           "2024-10-27T02:00:01", "2024-10-27T01:00:00", "2024-10-27T01:00:01"]
    path = write(tmp_path, "dst.csv", "timestamp,f\n" + "".join(f"{s},50.0\n" for s in iso))
    msg = raises(r"time goes back by 3601 s at data row 5", read_frequency, path)
    assert "daylight-saving" in msg


def test_nan_and_impossible_values_counted_and_dropped(tmp_path):
    text = ("time,frequency\n0,50.0\n1,\n2,NaN\n3,50.01\n4,0\n5,49.99\n6,57.0\n7,50.02\n"
            "8,nan\n,50.0\n9,50.03\n")
    rec = read_frequency(write(tmp_path, "f.csv", text))
    assert rec.rows_read == 11
    assert rec.nan_samples == 4            # rows 1, 2, 8 (frequency) and the row without a time
    assert rec.impossible_samples == 2     # 0 Hz and 57 Hz are outside 50 ± 5 Hz
    np.testing.assert_array_equal(rec.time_s, [0, 3, 5, 7, 9])
    np.testing.assert_array_equal(rec.frequency_hz, [50.0, 50.01, 49.99, 50.02, 50.03])
    assert rec.sampling_interval_s == 1.0   # the timestamps of the dropped rows count
    assert rec.gaps == (FrequencyGap(0.0, 3.0),)   # 0 → 3 s (> 2 × 1 s); 3 → 5 is not a gap


@pytest.mark.parametrize("suffix, offset_s", [("Z", 0), ("+02:00", -7200), ("-05:30", 19800)])
def test_iso_timestamps_with_a_zone(tmp_path, suffix, offset_s):
    text = "timestamp,frequency_hz\n" + "".join(
        f"2024-03-31T00:00:{s:02d}.{ms:03d}{suffix},{50 + 0.001 * s}\n"
        for s in range(10) for ms in (0, 500))
    rec = read_frequency(write(tmp_path, "f.csv", text))
    assert rec.start == pd.Timestamp("2024-03-31T00:00:00Z") + pd.Timedelta(seconds=offset_s)
    assert str(rec.start.tz) == "UTC"
    np.testing.assert_array_equal(rec.time_s, np.arange(20) * 0.5)
    assert rec.sampling_interval_s == 0.5


def test_naive_timestamps_and_mixed_refused(tmp_path):
    rec = read_frequency(write(tmp_path, "n.csv", "time,f\n2024-01-01 23:59:59,50\n"
                               "2024-01-02 00:00:00,50.01\n2024-01-02 00:00:01,50.02\n"))
    assert rec.start == pd.Timestamp("2024-01-01 23:59:59") and rec.start.tz is None
    np.testing.assert_array_equal(rec.time_s, [0.0, 1.0, 2.0])
    mixed = write(tmp_path, "m.csv", "time,f\n2024-01-01T00:00:00Z,50\n2024-01-01T00:00:01,50\n")
    raises(r"zone offset", read_frequency, mixed)


def test_parquet_reads_like_csv(tmp_path):
    t, f = wave(500, 60.0, dt=0.1)
    stamps = pd.Timestamp("2024-06-01T12:00:00Z") + pd.to_timedelta(t, unit="s")
    pq_path = tmp_path / "f.bin"          # found by its magic bytes, not its name
    pd.DataFrame({"timestamp": stamps, "frequency_hz": f}).to_parquet(pq_path, row_group_size=128)
    rec = read_frequency(pq_path)
    assert rec.start == pd.Timestamp("2024-06-01T12:00:00Z") and rec.nominal_hz == 60.0
    np.testing.assert_allclose(rec.time_s, t, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(rec.frequency_hz, f)
    assert rec.sampling_interval_s == 0.1
    secs = tmp_path / "s.parquet"
    pd.DataFrame({"t": t.astype(np.float32), "f": f.astype(np.float32)}).to_parquet(secs)
    assert read_frequency(secs).samples == 500
    raises(r"not numeric", read_frequency, _parquet(tmp_path, {"time": t, "f": f.astype(str)}))


def _parquet(tmp_path, columns) -> Path:
    path = tmp_path / "x.parquet"
    pd.DataFrame(columns).to_parquet(path)
    return path


# --------------------------------------------------------------------------- several files

def _day_files(tmp_path, days=3, step_s=60.0, iso=True):
    """One file per day (1 min samples), the last sample of a day 23:59."""
    paths, t_all, f_all = [], [], []
    for d in range(days):
        t = np.arange(0.0, 86400.0, step_s) + 86400.0 * d
        f = np.round(50.0 + 0.02 * np.sin(t / 3000.0), 3)
        if iso:
            stamps = (pd.Timestamp("2024-09-14T00:00:00Z") + pd.to_timedelta(t, unit="s"))
            col = stamps.strftime("%Y-%m-%dT%H:%M:%SZ")
        else:
            col = t - 86400.0 * d                       # seconds restarted in each file
        path = tmp_path / f"day{d}.csv"
        pd.DataFrame({"time": col, "frequency_hz": f}).to_csv(path, index=False)
        paths.append(path)
        t_all.append(t)
        f_all.append(f)
    return paths, np.concatenate(t_all), np.concatenate(f_all)


def test_several_files_form_one_recording(tmp_path):
    paths, t, f = _day_files(tmp_path)
    rec = read_frequency([paths[2], paths[0], paths[1]])          # any order
    np.testing.assert_array_equal(rec.time_s, t)
    np.testing.assert_array_equal(rec.frequency_hz, f)
    assert rec.start == pd.Timestamp("2024-09-14T00:00:00Z") and rec.gaps == ()
    assert [Path(s.path).name for s in rec.sources] == ["day0.csv", "day1.csv", "day2.csv"]
    assert all(len(s.sha256) == 64 for s in rec.sources)
    assert rec.sources[0].sha256 == hashlib.sha256(paths[0].read_bytes()).hexdigest()
    # a missing day between two files is a gap; a shared boundary sample is a duplicate
    rec = read_frequency([paths[0], paths[2]])
    assert rec.gaps == (FrequencyGap(86340.0, 86460.0),)
    extra = pd.read_csv(paths[1])
    pd.concat([extra, pd.read_csv(paths[2]).iloc[:1]]).to_csv(paths[1], index=False)
    rec = read_frequency(paths)
    assert rec.duplicate_timestamps == 1 and rec.conflicting_duplicates == 0
    np.testing.assert_array_equal(rec.time_s, t)


def test_files_with_seconds_on_one_origin_join(tmp_path):
    t, f = wave(200, 60.0)
    first = series_csv(tmp_path, "a.csv", t[:100] + 1e9, f[:100])
    second = series_csv(tmp_path, "b.csv", t[100:] + 1e9, f[100:])
    rec = read_frequency([second, first])
    np.testing.assert_array_equal(rec.time_s, t)
    np.testing.assert_array_equal(rec.frequency_hz, f)
    assert rec.start is None and rec.gaps == () and rec.nominal_hz == 60.0


def test_overlapping_files_refused(tmp_path):
    paths, _, _ = _day_files(tmp_path, days=2)
    day1 = pd.read_csv(paths[1])
    pd.concat([pd.read_csv(paths[0]).iloc[-10:], day1]).to_csv(paths[1], index=False)
    raises(r"day1.csv overlaps .*day0.csv: it starts at 2024-09-14T23:50:00\+00:00",
           read_frequency, paths)
    restarted, _, _ = _day_files(tmp_path / "..", days=2, iso=False)
    raises(r"restarted at 0 in each file", read_frequency, restarted)
    mixed = series_csv(tmp_path, "secs.csv", *wave(10))
    raises(r"one kind of time", read_frequency, [paths[0], mixed])
    other = tmp_path / "us.csv"
    frame = pd.read_csv(paths[1])
    frame["frequency_hz"] += 10.0
    frame.to_csv(other, index=False)
    raises(r"nominal frequency 60 Hz, but .*day0.csv has 50 Hz", read_frequency, [paths[0], other])


# --------------------------------------------------------------------------- interpolation

def test_interpolation_hold_and_linear_hand_values():
    prof = frequency_profile([0.0, 1.0, 2.0, 4.0], [50.0, 49.9, 49.8, 50.2])
    grid = [0.0, 0.5, 1.0, 1.999, 3.0, 4.0]
    np.testing.assert_array_equal(prof.frequency_at(grid), [50.0, 50.0, 49.9, 49.9, 49.8, 50.2])
    np.testing.assert_allclose(prof.frequency_at(grid, "linear"),
                               [50.0, 49.95, 49.9, 49.8001, 50.0, 50.2], rtol=0, atol=1e-12)
    # a grid time a rounding error before a sample is at the sample
    assert prof.frequency_at([0.1 * 3 * (1 / 0.3) - 1e-12])[0] == 49.9
    raises(r"covers only \[0, 4.0\] s", prof.frequency_at, [0.0, 4.5])
    raises(r"interpolation = 'cubic'", prof.frequency_at, [0.0], "cubic")


def test_interpolation_holds_across_a_gap(tmp_path):
    t = [0.0, 1.0, 2.0, 10.0, 11.0]
    rec = read_frequency(series_csv(tmp_path, "f.csv", t, [50.0, 50.1, 50.2, 49.8, 49.9]))
    np.testing.assert_allclose(rec.frequency_at([1.5, 6.0, 10.5], "linear"), [50.15, 50.2, 49.85],
                               atol=1e-12)
    np.testing.assert_array_equal(rec.in_gap([1.5, 6.0, 10.5]), [False, True, False])


def test_profile_constructor_checks():
    raises(r"start at 0 and increase strictly", frequency_profile, [0, 2, 1], [50, 50, 50])
    raises(r"start at 0", frequency_profile, [1, 2], [50, 50])
    raises(r"at least 2", frequency_profile, [0], [50])
    raises(r"finite", frequency_profile, [0, 1], [50, np.nan])
    raises(r"frequency_hz = 44.0 at time_s = 1.0", frequency_profile, [0, 1, 2], [50, 44, 50])
    raises(r"neither 50 nor 60", frequency_profile, [0, 1], [0.0, -0.1])
    prof = frequency_profile([0, 10], [59.9, 60.0])
    assert prof.nominal_hz == 60.0 and prof.segments == (slice(0, 2),)
    assert not prof.time_s.flags.writeable


# --------------------------------------------------------------------------- formats, bad files

def test_columns_by_name_or_given(tmp_path):
    text = "Zeit;Frequency [Hz];other\n0;50.0;x\n1;50.1;y\n2;50.0;z\n"
    path = write(tmp_path, "semi.csv", text)
    raises(r"no time column among \['Zeit', 'Frequency \[Hz\]', 'other'\].*--time-column",
           read_frequency, path)
    rec = read_frequency(path, time_column="Zeit")
    np.testing.assert_array_equal(rec.frequency_hz, [50.0, 50.1, 50.0])
    both = write(tmp_path, "two.csv", "time,f,frequency_hz\n0,50,50\n1,50,50\n")
    raises(r"several frequency columns \['f', 'frequency_hz'\].*--frequency-column",
           read_frequency, both)
    assert read_frequency(both, frequency_column="f").samples == 2
    raises(r"no column 'hz' \(frequency_column\)", read_frequency, both, frequency_column="hz")


def test_gzip_bom_and_crlf(tmp_path):
    body = "\ufefftime_s,frequency_hz\r\n0,50.0\r\n1,50.01\r\n2,50.02\r\n"
    path = tmp_path / "f.csv.gz"
    path.write_bytes(gzip.compress(body.encode()))
    np.testing.assert_array_equal(read_frequency(path).frequency_hz, [50.0, 50.01, 50.02])
    plain = write(tmp_path, "p.csv", body)
    np.testing.assert_array_equal(read_frequency(plain).time_s, [0.0, 1.0, 2.0])


@pytest.mark.parametrize("name, content, match", [
    ("empty.csv", "", r"empty"),
    ("header.csv", "time,frequency_hz\n", r"empty \(a header, no data rows\)"),
    ("one.csv", "time,frequency_hz\n0,50\n", r"single sample|at least two"),
    ("latin1.csv", "Zeit,Frequenz_ä\n0,50\n".encode("latin-1"), r"not UTF-8 text \(byte 0xe4"),
    ("utf16.csv", "time,f\n0,50\n".encode("utf-16"), r"UTF-16"),
    ("nofreq.csv", "time,power_mw\n0,5\n1,5\n",
     r"no frequency column among \['time', 'power_mw'\]"),
    ("text.csv", "time,frequency_hz\n0,50.0\n1,abc\n",
     r"frequency column 'frequency_hz' is not numeric"),
    ("comma.csv", "time;frequency_hz\n0;50,003\n1;50,004\n", r"not numeric.*'\.' point"),
    ("badtime.csv", "time,f\n14.09.2024 00:00:00,50\n14.09.2024 00:00:01,50\n",
     r"neither seconds nor ISO-8601 \(first value '14.09.2024 00:00:00'\)"),
    ("slow.csv", "time,f\n0,50\n120,50\n240,50\n",
     r"median sampling interval 120 s: must be within \[0.01, 60\]"),
    ("fast.csv", "time,f\n0,50\n0.001,50\n0.002,50\n", r"median sampling interval 0.001 s"),
    ("nan.csv", "time,f\n0,\n1,\n", r"holds no number"),
])
def test_bad_files_refused_with_file_reason_and_what_is_accepted(tmp_path, name, content, match):
    path = write(tmp_path, name, content)
    msg = raises(match, read_frequency, path)
    assert str(path) in msg


def test_missing_file_and_bad_options(tmp_path):
    assert "accepted:" in raises(r"no such file", read_frequency, tmp_path / "none.csv")
    raises(r"not a file", read_frequency, tmp_path)
    with zipfile.ZipFile(tmp_path / "month.zip", "w") as archive:
        archive.writestr("day.csv", "time,f\n0,50\n1,50\n")
    raises(r"a ZIP archive .*unpack it", read_frequency, tmp_path / "month.zip")
    raises(r"not a readable Parquet file", read_frequency,
           write(tmp_path, "x.parquet", b"PAR1garbage"))
    path = series_csv(tmp_path, "f.csv", *wave(10))
    raises(r"unit = 'khz'", read_frequency, path, unit="khz")
    raises(r"gaps = 'drop'", read_frequency, path, gaps="drop")
    raises(r"nominal_hz = -50", read_frequency, path, nominal_hz=-50)
    raises(r"no file given", read_frequency, [])


# --------------------------------------------------------------------------- scale

_MEMORY_PROBE = """
import json, sys, tracemalloc
import numpy as np, pandas as pd, pyarrow as pa
from dcffr.io import frequency as fr
def status_bytes(key):      # VmHWM is per process image (reset at exec), unlike ru_maxrss
    return int(open("/proc/self/status").read().split(key + ":")[1].split()[0]) * 1024
before = status_bytes("VmRSS")
if sys.argv[2] == "naive":                 # the whole file at once, with pandas
    frame = pd.read_csv(sys.argv[1])
    t = pd.to_datetime(frame["time"], format="ISO8601").to_numpy()
    out = {}
else:
    fr._CSV_CHUNK_BYTES = 1 << 20
    warm = sys.argv[1] + ".warm.csv"       # load the compiled checks first: numba's memory
    with open(warm, "w") as fh:            # is not the reader's
        fh.write("time,frequency_hz\\n" + "".join(f"2024-01-01T00:00:{i:02d}Z,50.0{i % 7}\\n"
                                                  for i in range(60)))
    fr.read_frequency(warm)
    tracemalloc.start()
    rec = fr.read_frequency(sys.argv[1])
    out = {"samples": rec.samples, "peak_numpy": tracemalloc.get_traced_memory()[1],
           "peak_arrow": pa.default_memory_pool().max_memory(),
           "first": rec.frequency_hz[0], "last": rec.frequency_hz[-1],
           "end": rec.time_s[-1], "start": rec.start.isoformat()}
out["rss_bytes"] = status_bytes("VmHWM") - before
print(json.dumps(out))
"""


def _probe(path, mode):
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    out = subprocess.run([sys.executable, "-c", _MEMORY_PROBE, str(path), mode], env=env,
                         check=True, capture_output=True, text=True)
    return json.loads(out.stdout)


@pytest.mark.slow
def test_long_file_read_in_chunks_with_bounded_memory(tmp_path):
    """2 M rows of ISO timestamps (59 MB of text) read in 1 MB chunks. Besides the result
    arrays (16 B/sample) the reader holds a constant few tens of MB (block temporaries, the
    unit-check sample), never the text, a string column or the intervals (4 B/sample: the
    median is a radix selection block by block); reading the whole file with pandas needs
    several times as much."""
    n = 2_000_000
    seconds = np.arange(n, dtype=np.int64)
    stamps = pa.array((seconds + 1_700_000_000) * 1_000_000_000, type=pa.timestamp("ns", "UTC"))
    iso = pa.compute.strftime(stamps.cast(pa.timestamp("s", "UTC")), format="%Y-%m-%dT%H:%M:%SZ")
    freq = np.round(50.0 + 0.02 * np.sin(seconds / 100.0), 3)
    path = tmp_path / "long.csv"
    pacsv.write_csv(pa.table({"time": iso, "frequency_hz": freq}), path)
    got = _probe(path, "reader")
    assert got["samples"] == n and got["end"] == n - 1.0
    assert got["first"] == freq[0] and got["last"] == freq[-1]
    assert got["start"] == "2023-11-14T22:13:20+00:00"
    assert got["peak_arrow"] < 16e6                           # a few 1 MB chunks in flight
    assert got["peak_numpy"] < 1.1 * 16 * n + 24e6
    naive = _probe(path, "naive")
    assert naive["rss_bytes"] > 16 * n                         # the probe sees the memory
    assert got["rss_bytes"] < 0.5 * naive["rss_bytes"], (got["rss_bytes"], naive["rss_bytes"])


# --------------------------------------------------------------------------- real recording

@pytest.mark.skipif(not REAL_CSV.is_file(), reason="../shared/data/frequency not present")
def test_real_one_day_recording():
    manifest = json.loads((REAL / "manifest.json").read_text())[REAL_CSV.name]
    rec = read_frequency(REAL_CSV)
    assert rec.samples == manifest["n"] == 86_400
    assert rec.nominal_hz == manifest["nominal"] and rec.nominal_source == "detected"
    assert rec.sampling_interval_s == manifest["median_dt_s"]
    assert len(rec.gaps) == manifest["gaps"]
    assert rec.duration_s == pytest.approx(manifest["span_h"] * 3600.0, abs=1e-6)
    assert rec.frequency_hz.min() == manifest["fmin"] and rec.frequency_hz.max() == manifest["fmax"]
    # the manifest's mean is of the raw values before rounding to 1 mHz (each moved ≤ 0.5 mHz)
    assert rec.frequency_hz.mean() == pytest.approx(manifest["mean"], abs=5e-4)
    independent = pd.read_csv(REAL_CSV)
    np.testing.assert_array_equal(rec.frequency_hz, independent["frequency_hz"].to_numpy())
    np.testing.assert_array_equal(rec.time_s, independent["time"].to_numpy(dtype=float))
    assert (rec.nan_samples, rec.duplicate_timestamps, rec.out_of_order_samples,
            rec.impossible_samples) == (0, 0, 0, 0)
    summary = json.loads(json.dumps(rec.summary()))
    assert summary["samples"] == 86_400 and summary["gaps"] == [] and summary["start"] is None
    assert summary["sources"][0]["sha256"] == (
        "1456223b0140a7c7d23c58d53d15933e7d33773d38f7d3fa26ee38dd20c45ad4")   # SOURCE.md
    # time-weighted share outside ±15 mHz, holding each sample for 1 s (the provider's method)
    grid = np.arange(0.0, 86_400.0, 0.25)
    grid = grid[grid <= rec.duration_s]
    outside = np.abs(rec.frequency_at(grid) - 50.0) > 0.015
    assert 100.0 * outside.mean() == pytest.approx(manifest["pct_outside_0.015"], abs=0.01)


def test_median_interval_by_radix_selection_equals_numpy_median(monkeypatch):
    """The block-wise radix selection gives np.median of the whole float32 interval array
    exactly (rounded to 7 digits as before): odd and even counts, negative and zero intervals,
    the positive-only median of an out-of-order file; the interval scan as the array's."""
    import dcffr.io.frequency as fr
    monkeypatch.setattr(fr, "_BLOCK", 1000)
    rng = np.random.default_rng(5)
    for trial in range(100):
        n = int(rng.integers(2, 5000))
        steps = [np.full(n, 1.0), rng.choice([0.0, 0.5, 1.0, 1.0, 2.0], n),
                 rng.normal(1.0, 0.7, n), rng.exponential(0.013, n)][trial % 4]
        t = np.cumsum(steps) + (1e6 if trial % 4 == 3 else 0.0)
        d32 = np.diff(t).astype(np.float32)
        for positive, sel in ((False, d32), (True, d32[d32 > 0])):
            want = float(f"{float(np.median(sel)):.7g}") if sel.size else math.nan
            got = fr._median_interval(t, positive_only=positive)
            assert got == want or (math.isnan(got) and math.isnan(want))
        backward, worst, worst_dt, dups = fr._interval_scan(t)
        assert backward == np.count_nonzero(d32 < 0) and worst == np.argmin(d32)
        assert worst_dt == float(d32[worst])
        np.testing.assert_array_equal(dups, np.flatnonzero(d32 == 0) + 1)
