"""End-to-end sweep benchmark: throughput and peak memory of ``dcffr sweep`` (metrics only).

Builds a grid sweep over the paper's Scenario A case 3 (aggregated model with the data center,
60 s at 10 ms, RK4): H x K_ups x event size, sized to ``--n`` scenarios, runs it in this process
through ``dcffr.sweep.run_sweep`` (validation, fast packing, kernel, chunk files, assembly of
metrics.parquet/csv and the plot) and prints JSON: wall time by phase, end-to-end
scenario-steps/s and the peak resident memory of the process.

    .venv/bin/python benchmarks/bench_sweep.py --n 1000000      # memory goal (~10-20 min idle)
    .venv/bin/python benchmarks/bench_sweep.py --n 1000000 --duration 6   # same, 10x quicker
    .venv/bin/python benchmarks/bench_sweep.py --n 20000        # quick throughput figure
    .venv/bin/python benchmarks/bench_sweep.py --n 2000 --cold  # includes compilation (empty cache)
    .venv/bin/python benchmarks/bench_sweep.py --n 1000 --base benchmarks/sweep_network_base.toml
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CASE = ROOT / "src" / "dcffr" / "cases" / "paper" / "scenario_a_case3_h2.toml"


def sweep_text(base: Path, n: int, network: bool) -> str:
    k = max(1, round(n ** (1 / 2 if network else 1 / 3)))
    a = k
    b = k if not network else max(1, math.ceil(n / a))
    c = max(1, math.ceil(n / (a * b)))
    size_path = "event.0.size_mw"
    return (f'base = "{base}"\n'
            f'[[axis]]\npath = "grid.inertia_h_s"\nlinspace = [2.0, 5.0, {a}]\n'
            f'[[axis]]\npath = "datacenter.ups.k_mw_per_hz"\nlinspace = [5.0, 50.0, {b}]\n'
            + ("" if network else f'[[axis]]\npath = "{size_path}"\nlinspace = [100.0, 300.0, {c}]\n'))


def run(n: int, base: Path, out: Path, chunk: int | None, network: bool,
        duration_s: float | None) -> dict:
    from dcffr.sweep import build_plan, load_sweep, run_sweep

    if duration_s is not None:          # same scenario, shorter run (memory does not depend on it)
        text = base.read_text()
        short = out.parent / "base.toml"
        short.write_text(text.replace("duration_s = 60.0", f"duration_s = {duration_s}"))
        base = short
    sweep = out.parent / "sweep.toml"
    sweep.write_text(sweep_text(base, n, network))
    t0 = time.perf_counter()
    spec = load_sweep(sweep)
    plan = build_plan(spec)             # also compiles/loads the kernel (one base run)
    t1 = time.perf_counter()
    summary = run_sweep(spec, out, chunk_size=chunk, progress=sys.stderr.isatty(), verbose=False)
    t2 = time.perf_counter()
    steps = plan.base.simulation.n_steps()
    return {"n_scenarios": plan.n, "n_steps": steps, "chunks": summary["n_chunks"],
            "duration_s": plan.base.simulation.duration_s,
            "fast_path": summary["fast_path"], "plan_s": t1 - t0,
            "sweep_s": t2 - t1,
            "end_to_end_scenario_steps_per_s": plan.n * steps / (t2 - t1),
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "metrics_csv_mb": (out / "metrics.csv").stat().st_size / 1e6}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n", type=int, default=20_000)
    parser.add_argument("--chunk-size", type=int, default=None)
    parser.add_argument("--base", type=Path, default=CASE, help="base scenario (default: paper A3)")
    parser.add_argument("--cold", action="store_true",
                        help="run in a subprocess with an empty numba cache (includes compilation)")
    parser.add_argument("--duration", type=float, default=None,
                        help="override simulation.duration_s (e.g. 6 for a quicker memory run)")
    parser.add_argument("--out", type=Path, default=None, help="keep the output folder here")
    args = parser.parse_args()
    if args.cold:
        with tempfile.TemporaryDirectory() as cache:
            env = dict(os.environ, NUMBA_CACHE_DIR=cache)
            cmd = [sys.executable, __file__, "--n", str(args.n), "--base", str(args.base)]
            if args.duration is not None:
                cmd += ["--duration", str(args.duration)]
            t = time.perf_counter()
            res = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
            report = json.loads(res.stdout)
            report["cold_total_s"] = time.perf_counter() - t
            print(json.dumps(report, indent=2))
        return
    network = "network" in args.base.read_text()
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp) / "out"
        out.parent.mkdir(parents=True, exist_ok=True)
        print(json.dumps(run(args.n, args.base.resolve(), out, args.chunk_size, network,
                                  args.duration), indent=2))


if __name__ == "__main__":
    main()
