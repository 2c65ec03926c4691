"""A recording of any length in bounded memory (issue #13 §1; docs/frequency-data.md
"Recordings of any length"): beyond ``SPILL_SAMPLES`` the reader holds the recording in
temporary files and drops the pages it is done with.

The spilled path is checked against the in-memory one on constructed files (the same arrays,
counts, gaps and median, the same replay), the resident memory of reading and walking N and
4 N samples in a subprocess (bounded spilled, growing by 16 B/sample held in memory), and that
no temporary file is left, also when a replay fails.
"""

from __future__ import annotations

import errno
import gc
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import dcffr.io.frequency as fr
from dcffr.models.datacenter import ControlParams, DataCenter, UpsParams
from dcffr.params import ScenarioError
from dcffr.replay.run import Site, replay

ROOT = Path(__file__).resolve().parents[1]
UPS = UpsParams(k_mw_per_hz=15.0, tau_s=0.1, energy_mwh=5.0, soc_initial=0.5, soc_min=0.1,
                soc_max=0.9, eta_discharge=0.95, eta_charge=0.9, recharge_power_mw=0.0)
SITE = Site("s", (DataCenter(ups=UPS, control=ControlParams(strategy="ups_only",
                                                            deadband_hz=0.03)),))


def _dirty(n, seed):
    """1 s samples with every rule's case: NaN times and values, impossible values,
    duplicates (equal and conflicting), late-logged rows, gaps; a temperature per row."""
    rng = np.random.default_rng(seed)
    t = np.arange(n, dtype=np.float64) + 1000.0
    t[n // 3:] += 50.0                                      # gaps
    t[2 * n // 3:] += 7.5
    f = np.round(50.0 + 0.1 * np.sin(t / 40.0) + rng.normal(0, 0.01, n), 3)
    temp = 25.0 + 5.0 * np.sin(t / 5000.0)
    for i in rng.integers(1, n - 2, n // 50):              # late-logged rows: swapped pairs
        if t[i + 1] - t[i] == 1.0:                          # (not across a gap)
            t[i], t[i + 1] = t[i + 1], t[i]
    dup = rng.integers(1, n, n // 40)
    t[dup] = t[dup - 1]
    f[dup[::2]] += 0.005                                   # half of them conflicting
    t[rng.integers(0, n, n // 200)] = np.nan
    f[rng.integers(0, n, n // 100)] = np.nan
    f[rng.integers(0, n, n // 300)] = 58.0
    return t, f, temp


def _same(a: fr.FrequencyRecording, b: fr.FrequencyRecording):
    np.testing.assert_array_equal(a.time_s, b.time_s)
    np.testing.assert_array_equal(a.frequency_hz, b.frequency_hz)
    np.testing.assert_array_equal(a.gap_index, b.gap_index)
    if a.temperature_c is None:
        assert b.temperature_c is None
    else:
        np.testing.assert_array_equal(a.temperature_c, b.temperature_c)
    assert a.summary() == b.summary() and a.sampling_interval_s == b.sampling_interval_s


def _both(monkeypatch, paths, **kw):
    """(in memory, whole arrays in one block; spilled, in blocks of 777 samples)."""
    with monkeypatch.context() as m:
        m.setattr(fr, "_BLOCK", 1 << 40)
        held = fr.read_frequency(paths, **kw)
    with monkeypatch.context() as m:
        m.setattr(fr, "SPILL_SAMPLES", 0)
        m.setattr(fr, "_BLOCK", 777)
        spilled = fr.read_frequency(paths, **kw)
    assert held.spill is None and spilled.spill is not None
    _same(held, spilled)
    return held, spilled


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_dirty_file_spilled_as_in_memory(tmp_path, monkeypatch, suffix):
    t, f, temp = _dirty(20_000, seed=1)
    path = tmp_path / f"dirty{suffix}"
    df = pd.DataFrame({"time_s": t, "frequency_hz": f, "cell_c": temp})
    df.to_csv(path, index=False) if suffix == ".csv" else df.to_parquet(path)
    held, _ = _both(monkeypatch, path, temperature_column="cell_c")
    assert min(held.nan_samples, held.out_of_order_samples, held.duplicate_timestamps,
               held.conflicting_duplicates, held.impossible_samples, len(held.gaps)) > 0
    # the insertion pass sorts as the stable argsort of the rows with a time
    ok = np.isfinite(t)
    order = np.argsort(t[ok], kind="stable")
    ts, fs = t[ok][order], f[ok][order]
    first = np.concatenate(([True], np.diff(ts).astype(np.float32) != 0))
    ts, fs = ts[first], fs[first]
    valid = np.isfinite(fs) & (np.abs(fs - 50.0) <= fr.IMPOSSIBLE_BAND_HZ)
    np.testing.assert_array_equal(held.time_s, ts[valid] - ts[valid][0])
    np.testing.assert_array_equal(held.frequency_hz, fs[valid])


def test_argsort_fallback_sorts_the_same(tmp_path, monkeypatch):
    """A file whose rows move back further than _SORT_MOVES_PER_ROW places per row: the
    insertion pass gives way to the argsort, with the same result."""
    t, f, temp = _dirty(5_000, seed=2)
    path = tmp_path / "dirty.parquet"
    pd.DataFrame({"time_s": t, "frequency_hz": f, "cell_c": temp}).to_parquet(path)
    want = fr.read_frequency(path, temperature_column="cell_c")
    monkeypatch.setattr(fr, "_SORT_MOVES_PER_ROW", 0)
    monkeypatch.setattr(fr, "SPILL_SAMPLES", 0)
    monkeypatch.setattr(fr, "_BLOCK", 1000)
    _same(want, fr.read_frequency(path, temperature_column="cell_c"))


def test_mhz_utc_day_files_spilled_as_in_memory(tmp_path, monkeypatch):
    """Three day files (one Parquet, two CSV) of UTC timestamps in mHz, boundary duplicates."""
    paths = []
    for d in range(3):
        t = np.arange(0.0, 86_401.0, 10.0) + 86_400.0 * d        # 00:00 to 24:00 inclusive
        f = np.round(50_000.0 + 20.0 * np.sin(t / 3000.0))
        stamps = pd.Timestamp("2024-09-14T00:00:00Z") + pd.to_timedelta(t, unit="s")
        df = pd.DataFrame({"time": stamps.strftime("%Y-%m-%dT%H:%M:%SZ"), "frequency_mhz": f})
        if d == 1:
            paths.append(tmp_path / f"day{d}.parquet")
            df.assign(time=stamps).to_parquet(paths[-1])
        else:
            paths.append(tmp_path / f"day{d}.csv")
            df.to_csv(paths[-1], index=False)
    held, _ = _both(monkeypatch, paths, unit="mhz")
    assert held.samples == 3 * 8640 + 1 and held.duplicate_timestamps == 2
    assert len(held.sources) == 3 and str(held.start) == "2024-09-14 00:00:00+00:00"


def test_buffer_grows_from_memory_into_files(monkeypatch):
    """An under-estimated CSV: the buffer grows in memory, then into files, then the files."""
    monkeypatch.setattr(fr, "SPILL_SAMPLES", 3000)
    monkeypatch.setattr(fr, "_BLOCK", 500)
    buf = fr._Buffer(1024, temperature=True)
    values = np.arange(20_000, dtype=np.float64)
    kinds = []
    for a in range(0, values.size, 700):
        x = values[a:a + 700]
        buf.append(x, x + 0.5, 0.0, "seconds", x + 0.25)
        kinds.append(buf.spill is not None)
    assert kinds[0] is False and kinds[-1] is True and buf.spill.capacity >= 20_000
    np.testing.assert_array_equal(buf.t[:buf.n], values)
    np.testing.assert_array_equal(buf.v[:buf.n], values + 0.5)
    np.testing.assert_array_equal(buf.w[:buf.n], values + 0.25)


def _spill_files(folder: Path) -> list[str]:
    """The mappings of this process backed by files in ``folder`` (unlinked files too)."""
    with open("/proc/self/maps") as fh:
        return [line for line in fh if str(folder) in line]


def test_no_temporary_file_left_after_a_replay_or_a_failed_one(tmp_path, monkeypatch):
    folder = tmp_path / "spill"
    folder.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(folder))
    monkeypatch.setattr(fr, "SPILL_SAMPLES", 0)
    t, f, temp = _dirty(30_000, seed=3)
    path = tmp_path / "trace.parquet"
    pd.DataFrame({"time_s": t, "frequency_hz": f, "cell_c": temp}).to_parquet(path)
    rec = fr.read_frequency(path, temperature_column="cell_c")
    assert rec.spill is not None and rec.spill.folder == str(folder)
    assert len(_spill_files(folder)) == 3 and not list(folder.iterdir())   # unnamed files
    monkeypatch.setattr(fr, "SPILL_SAMPLES", 1 << 40)
    held = fr.read_frequency(path, temperature_column="cell_c")
    # the replay gives the same figures from the files (release_before once per chunk)
    a = replay(rec, [SITE], temperature_c=None, chunk_samples=4096)
    b = replay(held, [SITE], temperature_c=None, chunk_samples=4096)
    assert json.dumps(a.summaries) == json.dumps(b.summaries)
    pd.testing.assert_frame_equal(a.timeseries, b.timeseries)
    with pytest.raises(ScenarioError, match="give one"):
        replay(rec, [SITE], temperature_c=30.0)
    assert not list(folder.iterdir())
    del rec, a
    gc.collect()
    assert _spill_files(folder) == [] and not list(folder.iterdir())


def test_full_disk_is_a_clear_error(tmp_path, monkeypatch):
    def full(fd, offset, length):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(fr, "SPILL_SAMPLES", 0)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    monkeypatch.setattr(os, "posix_fallocate", full)
    t = np.arange(5000.0)
    path = tmp_path / "trace.parquet"
    pd.DataFrame({"time_s": t, "frequency_hz": 50.0 + 0.01 * np.sin(t)}).to_parquet(path)
    with pytest.raises(ScenarioError, match=f"temporary file in {tmp_path} \\(disk full\\).*"
                                            "TMPDIR"):
        fr.read_frequency(path)


_WALK = """
import json, sys
import dcffr.io.frequency as fr
from dcffr.replay.run import hold_and_input
fr.SPILL_SAMPLES = int(sys.argv[2])
rec = fr.read_frequency(sys.argv[1])
chunk = 1 << 18
for a in range(0, rec.samples, chunk):          # as the replay walks it
    rec.release_before(a)
    hold, df = hold_and_input(rec, a, min(a + chunk, rec.samples), "hold")
    float(rec.frequency_hz[a:a + chunk].sum())
rec.summary()
status = open("/proc/self/status").read()
print(json.dumps({"hwm": int(status.split("VmHWM:")[1].split()[0]) * 1024,
                  "spilled": rec.spill is not None, "samples": rec.samples}))
"""


def test_memory_bounded_for_any_length(tmp_path):
    """Peak resident memory (VmHWM: file-backed pages included) of reading and walking a
    recording of N and of 4 N samples (Parquet, 1 s). Spilled, the peak is the imports, the
    Arrow row groups and a few blocks, whatever the length (measured: 323-336 MB for 4, 8, 16
    and 32 M samples, the spread from the threads' timing): it grows by less than 32 MB
    (a sixth of the in-memory growth). Held in memory (main's reader), it grows by the 3 N
    samples of time and frequency, 16 B each (192 MB): the bound fails."""
    n = 1 << 22
    paths = {}
    for k in (1, 4):
        t = np.arange(k * n, dtype=np.float64)
        paths[k] = tmp_path / f"n{k}.parquet"
        pq.write_table(pa.table({"time_s": t, "frequency_hz": np.round(
            50.0 + 0.02 * np.sin(t / 300.0), 3)}), paths[k], row_group_size=1 << 20)
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"), TMPDIR=str(tmp_path))
    peak = {}
    for spill, threshold in (("files", 0), ("memory", 1 << 40)):
        for k in (1, 4):
            out = subprocess.run([sys.executable, "-c", _WALK, str(paths[k]), str(threshold)],
                                 env=env, capture_output=True, text=True, check=True)
            got = json.loads(out.stdout)
            assert got["samples"] == k * n and got["spilled"] == (spill == "files")
            peak[spill, k] = got["hwm"]
    growth = {s: peak[s, 4] - peak[s, 1] for s in ("files", "memory")}
    assert growth["files"] < 32 << 20, growth
    assert growth["memory"] > 0.8 * 16 * 3 * n, growth       # the test can fail
    assert sorted(p.name for p in tmp_path.iterdir()) == ["n1.parquet", "n4.parquet"]
