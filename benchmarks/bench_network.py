"""Speed of the multi-machine network simulator against ANDES, on this machine.

1. One 60 s run at 10 ms steps of the IEEE 39-bus classical model (trip of the unit at
   bus 37 at 5 s, constant-power loads, bus-18 meter): the project (compiled, warm; the
   whole ``simulate_network`` call, power flow and set-up included) against ANDES
   ``TDS.run()`` alone (set-up and power flow outside the timer), one after the other.
2. A batch of 100 scenarios in one call against 100 single calls.

Run: ``.venv/bin/python benchmarks/bench_network.py [--repeat N] [--no-andes]``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from dcffr.models.network import load_ieee39  # noqa: E402
from dcffr.network import (GeneratorTrip, LoadStep, MechanicalPowerStep,  # noqa: E402
                           NetworkScenario, simulate_network)


def _time(fn, repeat):
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return min(ts), statistics.median(ts)


def bench_project(repeat, method):
    case = load_ieee39()
    sc = NetworkScenario(events=(GeneratorTrip(5.0, 37),))
    run = lambda: simulate_network(case, sc, buses=(18,), method=method)  # noqa: E731
    run()  # compile / load the cache
    return _time(run, repeat)


def bench_andes(repeat):
    sys.path.insert(0, str(ROOT / "scripts"))
    import andes_reference as ar
    ts = []
    for _ in range(repeat):
        ss = ar.build("gen_trip")
        ss.PFlow.run()
        t0 = time.perf_counter()
        ss.TDS.run()
        ts.append(time.perf_counter() - t0)
    return min(ts), statistics.median(ts)


def batch_scenarios(n=100):
    rng = np.random.default_rng(1)
    buses = [3, 4, 7, 8, 15, 16, 18, 20, 21, 23, 24, 27, 28, 29]
    out = []
    for i in range(n):
        h = float(rng.choice([2.0, 3.0, 4.0, 5.0]))
        if i % 3 == 0:
            ev = LoadStep(5.0, int(rng.choice(buses)), float(rng.uniform(50, 250)))
        elif i % 3 == 1:
            ev = MechanicalPowerStep(5.0, 38, float(rng.uniform(50, 250)))
        else:
            ev = GeneratorTrip(5.0, int(rng.choice([30, 32, 33, 34, 35, 36, 37, 38])))
        out.append(NetworkScenario(events=(ev,), inertia_h_s=h))
    return out


def bench_batch(method):
    case = load_ieee39()
    scs = batch_scenarios()
    simulate_network(case, scs[:2], buses=(18,), method=method)
    t0 = time.perf_counter()
    r = simulate_network(case, scs, buses=(18,), method=method)
    t_batch = time.perf_counter() - t0
    assert (r.status == 0).all(), r.status
    t0 = time.perf_counter()
    for sc in scs:
        simulate_network(case, sc, buses=(18,), method=method)
    t_single = time.perf_counter() - t0
    return t_batch, t_single


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--andes-repeat", type=int, default=2)
    ap.add_argument("--no-andes", action="store_true")
    ap.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = ap.parse_args(argv)
    res = {}
    for method in ("rk4", "trapezoid"):
        best, med = bench_project(args.repeat, method)
        res[f"project_{method}_s"] = best
        print(f"project ({method}, 60 s at 10 ms, warm): best {best * 1e3:.1f} ms, "
              f"median {med * 1e3:.1f} ms")
    if not args.no_andes:
        import importlib.util
        if importlib.util.find_spec("andes") is None:
            print("ANDES not installed: skipping the peer timing")
        else:
            best, med = bench_andes(args.andes_repeat)
            res["andes_tds_s"] = best
            print(f"ANDES TDS.run() (60 s at 10 ms):       best {best:.2f} s, median {med:.2f} s")
            for method in ("rk4", "trapezoid"):
                print(f"ratio ANDES / project ({method}): "
                      f"{best / res[f'project_{method}_s']:.0f}x")
    import numba
    threads = numba.get_num_threads()
    for n in sorted({1, threads}):
        numba.set_num_threads(n)
        t_batch, t_single = bench_batch("rk4")
        res.update({f"batch_100_s_{n}thr": t_batch, f"single_100_s_{n}thr": t_single})
        print(f"100 scenarios, {n} thread(s): one batch call {t_batch:.2f} s, 100 single calls "
              f"{t_single:.2f} s ({t_single / t_batch:.1f}x)")
    numba.set_num_threads(threads)
    try:
        import os
        print(f"load average during the run: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    except OSError:
        pass
    if args.json:
        args.json.write_text(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
