"""`dcffr replay` end to end on a synthetic year at 1 s (31.5 M samples), one site and 16.

The year (first-order frequency deviation, σ = 20 mHz, τ = 60 s, around 50 Hz) is written once
to a temporary Parquet file (not timed). Each case runs in a fresh process: a warm-up replay of
nine hours (numba's cache, imports; 1.5 chunks, so that the full and the shorter last chunk,
whose record views numba compiles separately, are both loaded), then ``dcffr replay YEAR --site ... --out DIR`` through
:func:`dcffr.cli.main`, timed: wall and CPU time (user + system), peak resident memory
(VmHWM) of that process. Site variants: the default coordinated site with UPS energy 2–5 MWh
and droop 10–25 MW/Hz; a product site (PRODUCT_SITE) at ``--product-levels`` contracted-MW
levels in one batched pass (``--contracted-mw 1:N:N``). In the same invocation the prescribed
kernel alone is timed on the year (lane-steps/s per second of wall time and of process CPU time, 1 lane and 16 lanes) and
``../shared/bench/limit_sfr.py``'s fastest variant ``c`` (RK4 scenario-steps/s of the reference
SFR model, N = 1000), and their ratio (1 lane, wall) is printed; all depend on the host's load,
the ratio and the CPU rates less (on a loaded host the thread pool's waiting counts as CPU
time of the 16 lanes). Run:
.venv/bin/python benchmarks/bench_replay.py [--days 365] [--variants 1 16] [--product-levels 16]
[--json out.json]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from scipy.signal import lfilter

WARM_SAMPLES = 9 * 3600        #: the warm-up trace: 1.5 replay chunks at 1 s
LIMIT_SFR = Path(__file__).resolve().parents[2] / "shared" / "bench" / "limit_sfr.py"

CHILD = r"""
import json, os, sys, time
from dcffr.cli import main
year, warm, out, sites = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4:]
extra = sites[sites.index("--") + 1:] if "--" in sites else []
sites = sites[:len(sites) - len(extra) - (1 if extra else 0)]
args = [a for s in sites for a in ("--site", s)] + extra
assert main(["replay", warm, *args, "--out", out + "-warm"]) == 0
t0, c0 = time.perf_counter(), os.times()
code = main(["replay", year, *args, "--out", out, "--force"])
t1, c1 = time.perf_counter(), os.times()
peak = [l for l in open("/proc/self/status") if l.startswith("VmHWM")][0].split()[1]
print("RESULT " + json.dumps({"code": code, "wall_s": t1 - t0,
      "cpu_s": (c1.user - c0.user) + (c1.system - c0.system), "peak_gb": int(peak) / 1e6}))
"""


def write_year(folder: Path, days: int, seed: int = 0) -> tuple[Path, Path]:
    """The synthetic year as Parquet (time_s, frequency_hz; row groups of 1 M) and its first
    nine hours as the warm-up file."""
    n = days * 86400
    rng = np.random.default_rng(seed)
    a = np.exp(-1.0 / 60.0)
    f = 50.0 + lfilter([np.sqrt(1 - a * a) * 0.02], [1, -a], rng.standard_normal(n))
    t = np.arange(n, dtype=np.float64)
    year, warm = folder / "year.parquet", folder / "warm.parquet"
    pq.write_table(pa.table({"time_s": t, "frequency_hz": f}), year, row_group_size=1 << 20)
    w = WARM_SAMPLES
    pq.write_table(pa.table({"time_s": t[:w], "frequency_hz": f[:w]}), warm)
    return year, warm


def site_files(folder: Path, variants: int) -> list[str]:
    paths = []
    for k in range(variants):
        x = k / max(variants - 1, 1)
        p = folder / f"site{k}.toml"
        p.write_text(f'name = "v{k}"\n[datacenter]\nname = "dc"\n[datacenter.ups]\n'
                     f"energy_mwh = {2.0 + 3.0 * x}\nk_mw_per_hz = {10.0 + 15.0 * x}\n")
        paths.append(str(p))
    return paths


#: the product site of ``--product-levels`` (tests/conftest.py ``product_site_toml``): a 20 MW
#: data center whose 20 MWh UPS sells GB DC-LF 3 MW and DC-HF 1 MW
PRODUCT_SITE = ('name = "s"\n[datacenter]\nname = "dc"\npower_mw = 20.0\n[datacenter.ups]\n'
                'energy_mwh = 20.0\nsoc_initial = 0.5\nsoc_max = 0.9\n[datacenter.control]\n'
                'strategy = "product"\n[[datacenter.control.service]]\nproduct = "gb-dc-lf"\n'
                'contracted_mw = 3.0\n[[datacenter.control.service]]\nproduct = "gb-dc-hf"\n'
                'contracted_mw = 1.0\n')


def run_case(year: Path, warm: Path, sites: list[str], out: Path,
             extra: tuple[str, ...] = ()) -> dict:
    env = dict(os.environ)
    tail = ["--", *extra] if extra else []
    proc = subprocess.run([sys.executable, "-c", CHILD, str(year), str(warm), str(out), *sites,
                           *tail],
                          capture_output=True, text=True, env=env, check=True)
    line = [x for x in proc.stdout.splitlines() if x.startswith("RESULT ")][-1]
    return json.loads(line[len("RESULT "):])


def kernel_steps_per_s(year: Path, variants: int) -> tuple[float, float]:
    """Lane-steps/s of the prescribed kernel alone on the year (one call per day chunk):
    (per second of wall time, per second of the process's CPU time)."""
    from dcffr.io.frequency import read_frequency
    from dcffr.models.datacenter import DataCenter
    from dcffr.prescribed.engine import PrescribedLanes
    from dcffr.replay.run import hold_and_input

    rec = read_frequency(year)
    lanes = PrescribedLanes([DataCenter()] * variants, 1.0)
    hold, df = hold_and_input(rec, 0, 3600, "hold")
    lanes.run(df, hold)                                        # compile / load
    lanes = PrescribedLanes([DataCenter()] * variants, 1.0)
    out, chunk = None, 86400
    t0, c0 = time.perf_counter(), time.process_time()
    for a in range(0, rec.samples, chunk):
        hold, df = hold_and_input(rec, a, min(a + chunk, rec.samples), "hold")
        out = lanes.run(df, hold, out)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return rec.samples * variants / wall, rec.samples * variants / cpu


def numba_threads() -> int:
    import numba

    return numba.get_num_threads()


def limit_sfr_steps_per_s(n: int = 1000) -> float | None:
    """RK4 scenario-steps/s of limit_sfr.py's variant c (6000 steps per scenario)."""
    if not LIMIT_SFR.is_file():
        return None
    spec = importlib.util.spec_from_file_location("limit_sfr", LIMIT_SFR)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    c = mod.coefficients(mod.make_scenarios(n))
    mod.run_c(c)                                               # compile
    t0 = time.perf_counter()
    mod.run_c(c)
    return n * mod.N_STEPS / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--days", type=int, default=365)
    parser.add_argument("--variants", type=int, nargs="+", default=[1, 16])
    parser.add_argument("--product-levels", type=int, default=16,
                        help="also replay PRODUCT_SITE at this many contracted-MW levels of its "
                             "first service (--contracted-mw 1:N:N; 0: not)")
    parser.add_argument("--json", default=None, help="also write the figures to this file")
    args = parser.parse_args()
    report = {"days": args.days, "samples": args.days * 86400,
              "load_average_start": os.getloadavg()}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        year, warm = write_year(tmp, args.days)
        for v in args.variants:
            res = run_case(year, warm, site_files(tmp, v), tmp / f"out{v}")
            report[f"replay_{v}_variants"] = res
            print(f"dcffr replay, {v:2d} variant(s): {res['wall_s']:.2f} s wall, "
                  f"{res['cpu_s']:.2f} s CPU, peak {res['peak_gb']:.2f} GB (exit {res['code']})")
        if args.product_levels:
            n = args.product_levels
            site = tmp / "product_site.toml"
            site.write_text(PRODUCT_SITE)
            res = run_case(year, warm, [str(site)], tmp / "out_product",
                           ("--contracted-mw", f"1:{n}:{n}"))
            report[f"replay_product_{n}_levels"] = res
            print(f"dcffr replay, product site at {n} contracted-MW levels: {res['wall_s']:.2f} "
                  f"s wall, {res['cpu_s']:.2f} s CPU, peak {res['peak_gb']:.2f} GB "
                  f"(exit {res['code']})")
        kernel, kernel_cpu = kernel_steps_per_s(year, 1)
        kernel16, kernel16_cpu = kernel_steps_per_s(year, 16)
    sfr = limit_sfr_steps_per_s()
    report.update(kernel_lane_steps_per_s=kernel, kernel_lane_steps_per_cpu_s=kernel_cpu,
                  kernel_16_lanes_lane_steps_per_s=kernel16,
                  kernel_16_lanes_lane_steps_per_cpu_s=kernel16_cpu,
                  limit_sfr_c_scenario_steps_per_s=sfr, load_average_end=os.getloadavg())
    print(f"prescribed kernel: {kernel / 1e6:.2f} M lane-steps/s (1 lane), "
          f"{kernel_cpu / 1e6:.2f} M per CPU-second")
    print(f"prescribed kernel: {kernel16 / 1e6:.2f} M lane-steps/s (16 lanes, "
          f"{numba_threads()} threads), {kernel16_cpu / 1e6:.2f} M per CPU-second")
    if sfr is not None:
        report["kernel_to_limit_sfr_ratio"] = kernel / sfr
        print(f"limit_sfr.py variant c: {sfr / 1e6:.2f} M RK4 scenario-steps/s (N = 1000); "
              f"ratio {kernel / sfr:.3f}")
    print(f"load average {report['load_average_start']} -> {report['load_average_end']}")
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2) + "\n")


if __name__ == "__main__":
    main()
