"""Speed of the multi-machine network simulator against ANDES, on this machine.

1. One 60 s run at 10 ms steps of the IEEE 39-bus classical model (trip of the unit at
   bus 37 at 5 s, constant-power loads, bus-18 meter): the project (compiled, warm; the
   whole ``simulate_network`` call, power flow and set-up included) against ANDES
   ``TDS.run()`` alone (set-up and power flow outside the timer), one after the other.
2. A batch of 100 scenarios in one call against 100 single calls.
3. ``--kernel``: the compiled kernel alone (arguments captured from ``simulate_network``,
   set-up outside the timer) on one thread, for the single run and the 100-scenario batch:
   the per-step cost. For deterministic instruction counts run that under
   ``valgrind --tool=callgrind --toggle-collect='*call_cfunc*'`` with
   ``NUMBA_CPU_NAME=haswell NUMBA_CPU_FEATURES=+avx,+avx2,+fma`` (valgrind has no AVX-512;
   compile once natively with the same variables so that the cache is hit).

Run: ``.venv/bin/python benchmarks/bench_network.py [--repeat N] [--no-andes] [--kernel]``.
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


def _kernel_args(case, scenarios):
    """The arguments ``simulate_network`` passes to the compiled batch kernel."""
    from dcffr.kernels import network as kn
    captured = {}
    orig = kn.simulate_network_batch

    def capture(*args):
        captured["args"] = args
        return orig(*args)
    kn.simulate_network_batch = capture
    try:
        simulate_network(case, scenarios, buses=(18,))
    finally:
        kn.simulate_network_batch = orig
    return captured["args"]


def bench_kernel(repeat):
    """Kernel alone on one thread: (single run best [s], batch of 100 best [s], n_steps)."""
    import numba
    from dcffr.kernels import network as kn
    case = load_ieee39()
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    out = []
    try:
        for scs, rep in (([NetworkScenario(events=(GeneratorTrip(5.0, 37),))], repeat),
                         (batch_scenarios(), max(1, repeat // 4))):
            args = _kernel_args(case, scs)
            best = float("inf")
            for _ in range(rep + 1):           # the first call only warms up
                a = [x.copy() if isinstance(x, np.ndarray) else x for x in args]
                t0 = time.perf_counter()
                kn.simulate_network_batch(*a)
                best = min(best, time.perf_counter() - t0)
            out.append(best)
            n_steps = args[36]
    finally:
        numba.set_num_threads(threads)
    return out[0], out[1], n_steps


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--andes-repeat", type=int, default=2)
    ap.add_argument("--no-andes", action="store_true")
    ap.add_argument("--json", type=Path, default=None, help="also write the figures here")
    ap.add_argument("--kernel", action="store_true",
                    help="only time the compiled kernel alone on one thread")
    args = ap.parse_args(argv)
    res = {}
    if args.kernel:
        single, batch, n_steps = bench_kernel(args.repeat)
        res.update({"kernel_single_s": single, "kernel_batch_100_s": batch})
        print(f"kernel alone, 1 thread: single run {single * 1e3:.2f} ms "
              f"({single / n_steps * 1e6:.2f} us per step), batch of 100 {batch:.3f} s "
              f"({batch / 100 * 1e3:.2f} ms per scenario)")
        import os
        print(f"load average: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
        if args.json:
            args.json.write_text(json.dumps(res, indent=2))
        return 0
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
