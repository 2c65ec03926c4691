"""Throughput of the aggregated model with the data center (60 s at 10 ms, RK4).

Prints the cold first call (numba compilation into an empty cache, in a fresh subprocess) and
the warm figures: one scenario with trajectories, and a metrics-only batch, in scenario-steps
per second. Run: .venv/bin/python benchmarks/bench_aggregate.py [--n 10000]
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

CASE = Path(__file__).resolve().parents[1] / "src" / "dcffr" / "cases" / "paper" / "scenario_a_case3_h2.toml"


def _cold_first_call_s() -> float:
    code = ("import time; t = time.perf_counter(); from dcffr import load_scenario, simulate; "
            f"simulate(load_scenario({str(CASE)!r})); print(time.perf_counter() - t)")
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                             text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--n", type=int, default=10_000, help="scenarios in the batch")
    parser.add_argument("--no-cold", action="store_true", help="skip the compilation measurement")
    args = parser.parse_args()
    from dcffr import load_scenario, simulate

    scenario = load_scenario(CASE)
    simulate(scenario)                                     # warm (compile or load the cache)
    steps = scenario.simulation.n_steps()
    t = time.perf_counter()
    simulate(scenario)
    single_s = time.perf_counter() - t
    batch = [scenario] * args.n
    simulate(batch[:10], record=False)
    t = time.perf_counter()
    simulate(batch, record=False)
    batch_s = time.perf_counter() - t
    report = {"single_run_s": single_s, "batch_n": args.n, "batch_s": batch_s,
              "scenario_steps_per_s": args.n * steps / batch_s,
              "cold_first_call_s": None if args.no_cold else _cold_first_call_s()}
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
