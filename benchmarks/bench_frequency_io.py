"""Read speed of the frequency reader on a synthetic year at 1 s (31.5 M samples).

Writes the year to a temporary folder as CSV (ISO-8601 timestamps with ``Z``; and seconds)
and as Parquet (UTC timestamps, row groups of 1 M rows), then reads each one with
:func:`dcffr.io.frequency.read_frequency` in a fresh process (the file is in the page cache
after writing). It prints the wall time and the CPU time (user + system, all threads; less
sensitive to other jobs on the host), the resident memory after the imports, the peak resident
memory of that process (VmHWM) and the host's load average: wall times are only comparable on
an idle host.
Run: .venv/bin/python benchmarks/bench_frequency_io.py [--days 365] [--keep DIR [--reuse]]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
from scipy.signal import lfilter

# peak RSS from VmHWM (reset at exec; ru_maxrss would carry over the parent's high-water mark)
_READ = """
import json, resource, sys, time
def status_mb(key):
    text = open("/proc/self/status").read()
    return int(text.split(key + ":")[1].split()[0]) / 1024
t0 = time.perf_counter()
from dcffr.io.frequency import read_frequency
t1 = time.perf_counter()
after_import = status_mb("VmRSS")
cpu = lambda: sum(resource.getrusage(resource.RUSAGE_SELF)[:2])
c1 = cpu()
rec = read_frequency(sys.argv[1])
t2 = time.perf_counter()
print(json.dumps({"read_s": t2 - t1, "cpu_s": cpu() - c1, "import_s": t1 - t0,
                  "samples": rec.samples,
                  "rss_after_import_mb": after_import, "peak_rss_mb": status_mb("VmHWM"),
                  "result_mb": (rec.time_s.nbytes + rec.frequency_hz.nbytes) / 1e6}))
"""


def synthetic_year(days: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """1 s samples: 50 Hz + an AR(1) deviation (5 min correlation, ~20 mHz std), 1 mHz steps."""
    n = days * 86_400
    a = np.exp(-1.0 / 300.0)
    noise = np.random.default_rng(seed).normal(0.0, 0.02 * np.sqrt(1 - a * a), n)
    return np.arange(n, dtype=np.int64), np.round(50.0 + lfilter([1.0], [1.0, -a], noise), 3)


def write_files(folder: Path, days: int) -> dict[str, Path]:
    seconds, freq = synthetic_year(days)
    ts = pa.array(seconds * 1_000_000_000 + 1_704_067_200 * 1_000_000_000,
                  type=pa.timestamp("ns", "UTC"))
    files = _names(folder)
    iso = pa.compute.strftime(ts.cast(pa.timestamp("s", "UTC")), format="%Y-%m-%dT%H:%M:%SZ")
    pacsv.write_csv(pa.table({"time": iso, "frequency_hz": freq}), files["csv_iso"])
    pacsv.write_csv(pa.table({"time_s": seconds, "frequency_hz": freq}), files["csv_seconds"])
    pq.write_table(pa.table({"time": ts, "frequency_hz": freq}), files["parquet"],
                   row_group_size=1 << 20)
    return files


def _names(folder: Path) -> dict[str, Path]:
    return {"parquet": folder / "year.parquet", "csv_iso": folder / "year_iso.csv",
            "csv_seconds": folder / "year_seconds.csv"}


def read_in_fresh_process(path: Path) -> dict:
    env = dict(os.environ)
    src = str(Path(__file__).resolve().parents[1] / "src")
    env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    out = subprocess.run([sys.executable, "-c", _READ, str(path)], env=env, capture_output=True,
                         text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--days", type=int, default=365)
    parser.add_argument("--keep", type=Path, help="write the files here and keep them")
    parser.add_argument("--reuse", action="store_true",
                        help="with --keep: read the files already there instead of writing them")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.keep or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        t = time.perf_counter()
        files = _names(folder) if args.reuse else write_files(folder, args.days)
        report = {"days": args.days, "samples": args.days * 86_400, "reused": args.reuse,
                  "write_s": time.perf_counter() - t, "cpus": os.cpu_count(),
                  "load_average_1min": os.getloadavg()[0]}
        for name, path in files.items():
            result = read_in_fresh_process(path)
            result["file_mb"] = path.stat().st_size / 1e6
            result["samples_per_s"] = result["samples"] / result["read_s"]
            report[name] = result
        print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
