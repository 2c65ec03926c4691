"""Speed of the multi-machine network simulator against ANDES, on this machine.

1. One 60 s run at 10 ms steps of the IEEE 39-bus classical model (trip of the unit at
   bus 37 at 5 s, constant-power loads, bus-18 meter): the project (compiled, warm; the
   whole ``simulate_network`` call, power flow and set-up included) against ANDES
   ``TDS.run()`` alone (set-up and power flow outside the timer), one after the other.
2. A batch of 100 scenarios in one call against 100 single calls.
3. ``--cli``: the same comparison as a user makes it, one command per scenario: one
   ``dcffr sweep`` of 100 network scenarios (H x K_ups, 10 x 10, over
   ``benchmarks/sweep_network_base.toml``) against 100 ``dcffr run`` of the same scenarios,
   each a fresh process (start-up, compiled-cache load, power flow, outputs included); the
   metrics of the two must agree (checked).
4. ``--kernel``: the compiled kernel alone (arguments captured from ``simulate_network``,
   set-up outside the timer) on one thread, for the single run and the 100-scenario batch:
   the per-step cost; then the batch again on every thread. For deterministic instruction counts run that under
   ``valgrind --tool=callgrind --toggle-collect='*call_cfunc*'`` with
   ``NUMBA_CPU_NAME=haswell NUMBA_CPU_FEATURES=+avx,+avx2,+fma`` (valgrind has no AVX-512;
   compile once natively with the same variables so that the cache is hit).

5. ``--cold``: a cold first network run in a fresh process with ``NUMBA_CACHE_DIR`` an empty
   folder (what a newcomer's first run costs: compiling the kernels).
6. ``--full``: the detailed model (``ieee39_full.dyr``: GENROU, IEEEX1, IEEEST, TGOV1; trip
   of the unit at bus 37 at 5 s, 60 s at 10 ms, bus-18 meter): the project (compiled, warm,
   the whole ``simulate_network`` call) against ANDES ``TDS.run()`` on the same RAW + DYR
   (``scripts/andes_reference_full.py`` settings; set-up and power flow outside the timer),
   ANDES run by ``--andes-python`` (default ``/work/andes-venv/bin/python``) in a subprocess,
   one after the other.

Run: ``.venv/bin/python benchmarks/bench_network.py [--repeat N] [--no-andes] [--kernel]
[--cli] [--cold] [--full [--andes-python PATH]] [--load-model M] [--static-gen-mode S]``
(the last two: the classical model's ``load_model`` and ``static_gen_mode`` for the single,
batch and ``--kernel`` runs; default constant power and PV units).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from dcffr.network import load_ieee39  # noqa: E402
from dcffr.network import (GeneratorTrip, LoadStep, MechanicalPowerStep,  # noqa: E402
                           NetworkScenario, simulate_network)


def _time(fn, repeat):
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return min(ts), statistics.median(ts)


def bench_project(repeat, method, **options):
    case = load_ieee39()
    sc = NetworkScenario(events=(GeneratorTrip(5.0, 37),))
    run = lambda: simulate_network(case, sc, buses=(18,), method=method, **options)  # noqa: E731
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


FULL_DYR = ROOT / "src" / "dcffr" / "cases" / "ieee39" / "ieee39_full.dyr"

_ANDES_FULL_SNIPPET = """
import sys, time
sys.path.insert(0, {scripts!r})
import andes_reference_full as ar
best = float("inf")
for _ in range({repeat}):
    ss = ar.build("gen_trip", ar.DYRS["full"], 60.0)
    ss.PFlow.run()
    t0 = time.perf_counter()
    ss.TDS.run()
    best = min(best, time.perf_counter() - t0)
print(best)
"""


def bench_full_project(repeat):
    """Best and median wall time [s] of one 60 s / 10 ms detailed-model run (warm)."""
    import warnings
    from dcffr.network import DyrDataWarning, ieee39_paths, load_case
    raw, _ = ieee39_paths()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DyrDataWarning)
        case = load_case(raw, FULL_DYR, detailed_machines=True)
    sc = NetworkScenario(events=(GeneratorTrip(5.0, 37),))
    run = lambda: simulate_network(case, sc, buses=(18,))  # noqa: E731
    res = run()  # compile / load the cache
    assert res.status[0] == 0
    return _time(run, repeat)


def bench_full_andes(python, repeat):
    """Best ANDES ``TDS.run()`` wall time [s] on the detailed model, in a subprocess."""
    code = _ANDES_FULL_SNIPPET.format(scripts=str(ROOT / "scripts"), repeat=repeat)
    out = subprocess.run([python, "-c", code], capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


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


def bench_batch(method, **options):
    case = load_ieee39()
    scs = batch_scenarios()
    simulate_network(case, scs[:2], buses=(18,), method=method, **options)
    t0 = time.perf_counter()
    r = simulate_network(case, scs, buses=(18,), method=method, **options)
    t_batch = time.perf_counter() - t0
    assert (r.status == 0).all(), r.status
    t0 = time.perf_counter()
    for sc in scs:
        simulate_network(case, sc, buses=(18,), method=method, **options)
    t_single = time.perf_counter() - t0
    return t_batch, t_single


def _kernel_args(case, scenarios, **options):
    """The named argument groups ``simulate_network`` passes to the compiled scenario kernel
    (``options``: further keyword arguments of ``simulate_network``)."""
    from dcffr.network import simulate as network_simulate
    captured = {}
    orig = network_simulate.run_blocks

    def capture(kernel, n, block, *groups):
        captured["groups"] = groups
        return orig(kernel, n, block, *groups)
    network_simulate.run_blocks = capture
    try:
        simulate_network(case, scenarios, buses=(18,), **options)
    finally:
        network_simulate.run_blocks = orig
    return captured["groups"]


def _fresh_copy(groups):
    """The argument groups with every array copied (the kernel writes some in place)."""
    return tuple(type(g)(*(v.copy() if isinstance(v, np.ndarray) else v for v in g))
                 for g in groups)


def _best_kernel_time(groups, repeat, threads):
    """Best time [s] of the batch's scenarios on the calling thread (``threads`` 1) or on the
    cores' threads (``dcffr.kernels.threads.run_blocks``, as ``simulate_network`` runs them)."""
    from dcffr.kernels import network as network_kernel
    from dcffr.kernels.threads import run_blocks
    n = groups[0].load_zip.shape[0]
    best = float("inf")
    for _ in range(repeat + 1):           # the first call only warms up
        fresh = _fresh_copy(groups)
        t0 = time.perf_counter()
        if threads == 1:
            for si in range(n):
                network_kernel.simulate_scenario(si, *fresh)
        else:
            run_blocks(network_kernel.simulate_scenario, n, 1, *fresh)
        best = min(best, time.perf_counter() - t0)
    return best


def bench_kernel(repeat, **options):
    """Kernel alone on one thread: (single run best [s], batch of 100 best [s], n_steps,
    single run with the Jacobian refreshed only at events and slow solves [s], batch of 100
    on every thread best [s], that thread count); ``options``: ``load_model``,
    ``static_gen_mode`` of ``simulate_network``."""
    import numba
    case = load_ieee39()
    threads = numba.get_num_threads()
    groups = _kernel_args(case, [NetworkScenario(events=(GeneratorTrip(5.0, 37),))], **options)
    *rest, settings, out = groups
    n_steps = settings.n_steps
    single = _best_kernel_time(groups, repeat, 1)
    rare = (*rest, settings._replace(refresh_every=n_steps + 1), out)
    single_rare = _best_kernel_time(rare, repeat, 1)
    batch_groups = _kernel_args(case, batch_scenarios(), **options)
    batch = _best_kernel_time(batch_groups, max(1, repeat // 4), 1)
    batch_all = _best_kernel_time(batch_groups, max(1, repeat // 4), threads)
    return single, batch, n_steps, single_rare, batch_all, threads


COLD_RUN = """
import json, time
t0, c0 = time.perf_counter(), time.process_time()
from dcffr.models.datacenter import DataCenter
from dcffr.network import (GeneratorTrip, NetworkDataCenter, NetworkScenario, load_ieee39,
                           simulate_network)
simulate_network(load_ieee39(), NetworkScenario(events=(GeneratorTrip(5.0, 37),),
                 datacenters=(NetworkDataCenter(18, DataCenter()),)), buses=(18,),
                 duration_s=10.0)
print(json.dumps({"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}))
"""


def bench_cold():
    """A cold first network run: a fresh process with ``NUMBA_CACHE_DIR`` an empty folder
    (import, then one 10 s run with a data center, so that every network kernel compiles):
    (wall [s], process CPU [s])."""
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "NUMBA_CACHE_DIR": tmp, "PYTHONPATH": str(ROOT / "src")}
        done = subprocess.run([sys.executable, "-c", COLD_RUN], env=env, check=True,
                              capture_output=True, text=True)
    res = json.loads(done.stdout.splitlines()[-1])
    return res["wall_s"], res["cpu_s"]


CLI_BASE = ROOT / "benchmarks" / "sweep_network_base.toml"
#: the two sweep axes (start, stop, count): system inertia [s] and UPS droop gain [MW/Hz]
CLI_AXES = {"grid.inertia_h_s": (2.0, 5.0, 10), "datacenter.ups.k_mw_per_hz": (5.0, 50.0, 10)}


def _dcffr(*args):
    exe = Path(sys.executable).with_name("dcffr")
    subprocess.run([str(exe), *map(str, args)], check=True, capture_output=True, text=True)


def bench_cli():
    """(one ``dcffr sweep`` of 100 [s], 100 ``dcffr run`` [s], max |nadir difference| [Hz])."""
    import pandas as pd
    base = CLI_BASE.read_text()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        sweep = tmp / "sweep.toml"
        sweep.write_text(f'base = "{CLI_BASE}"\n' + "".join(
            f'[[axis]]\npath = "{path}"\nlinspace = [{a}, {b}, {n}]\n'
            for path, (a, b, n) in CLI_AXES.items()))
        _dcffr("sweep", sweep, "--out", tmp / "warm")          # compiled cache warm
        t0 = time.perf_counter()
        _dcffr("sweep", sweep, "--out", tmp / "sweep")
        t_sweep = time.perf_counter() - t0
        metrics = pd.read_csv(tmp / "sweep" / "metrics.csv")
        t_single = 0.0
        worst = 0.0
        assert base.count("inertia_h_s = 3.0") == 1 and "[datacenter.ups]" not in base
        for h in np.linspace(*CLI_AXES["grid.inertia_h_s"]):
            for k in np.linspace(*CLI_AXES["datacenter.ups.k_mw_per_hz"]):
                text = base.replace("inertia_h_s = 3.0", f"inertia_h_s = {float(h)!r}")
                text += f"[datacenter.ups]\nk_mw_per_hz = {float(k)!r}\n"
                path = tmp / "one.toml"
                path.write_text(text)
                t0 = time.perf_counter()
                _dcffr("run", path, "--out", tmp / "one")
                t_single += time.perf_counter() - t0
                one = json.loads((tmp / "one" / "metrics.json").read_text())
                nadir = one["metrics"]["nadir_hz"]
                row = metrics[np.isclose(metrics["grid.inertia_h_s"], h)
                              & np.isclose(metrics["datacenter.ups.k_mw_per_hz"], k)]
                worst = max(worst, abs(float(row["nadir_hz"].iloc[0]) - nadir))
    return t_sweep, t_single, worst


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--andes-repeat", type=int, default=2)
    ap.add_argument("--no-andes", action="store_true")
    ap.add_argument("--json", type=Path, default=None, help="also write the figures here")
    ap.add_argument("--kernel", action="store_true",
                    help="only time the compiled kernel alone on one thread")
    ap.add_argument("--cli", action="store_true",
                    help="only compare one dcffr sweep of 100 with 100 dcffr run (~5 min)")
    ap.add_argument("--cold", action="store_true",
                    help="only time a cold first network run (empty NUMBA_CACHE_DIR; ~1-2 min)")
    ap.add_argument("--full", action="store_true",
                    help="only the detailed model (GENROU, IEEEX1, IEEEST) against ANDES")
    ap.add_argument("--andes-python", default="/work/andes-venv/bin/python",
                    help="Python with ANDES for --full")
    ap.add_argument("--load-model", default="constant_power",
                    help="load model of the classical-model runs (default constant_power)")
    ap.add_argument("--static-gen-mode", default="pv",
                    help="generators without a dynamic record: pv (default) or constant_pq")
    args = ap.parse_args(argv)
    options = {"load_model": args.load_model, "static_gen_mode": args.static_gen_mode}
    print(f"classical model: load_model = {args.load_model}, "
          f"static_gen_mode = {args.static_gen_mode}")
    res = {}
    if args.full:
        best, med = bench_full_project(args.repeat)
        res.update({"full_project_s": best})
        print(f"project, full model (rk4, 60 s at 10 ms, warm): best {best * 1e3:.1f} ms, "
              f"median {med * 1e3:.1f} ms")
        if not args.no_andes:
            andes_s = bench_full_andes(args.andes_python, args.andes_repeat)
            res["full_andes_tds_s"] = andes_s
            print(f"ANDES TDS.run(), full model (60 s at 10 ms): best {andes_s:.2f} s")
            print(f"ratio ANDES / project: {andes_s / best:.0f}x")
        print(f"load average: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
        if args.json:
            args.json.write_text(json.dumps(res, indent=2))
        return 0
    if args.cold:
        wall, cpu = bench_cold()
        res.update({"cold_first_run_s": wall, "cold_first_run_cpu_s": cpu})
        print(f"cold first network run (compiles the kernels): {wall:.1f} s wall, "
              f"{cpu:.1f} s process CPU; load average {os.getloadavg()[0]:.2f} on "
              f"{os.cpu_count()} cores")
        if args.json:
            args.json.write_text(json.dumps(res, indent=2))
        return 0
    if args.cli:
        t_sweep, t_single, worst = bench_cli()
        res.update({"cli_sweep_100_s": t_sweep, "cli_run_100_s": t_single})
        print(f"100 network scenarios as commands: one dcffr sweep {t_sweep:.1f} s, "
              f"100 dcffr run {t_single:.1f} s ({t_single / t_sweep:.0f}x); "
              f"max |nadir difference| {worst:.1e} Hz")
        print(f"load average: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
        if args.json:
            args.json.write_text(json.dumps(res, indent=2))
        return 0
    if args.kernel:
        single, batch, n_steps, single_rare, batch_all, threads = bench_kernel(args.repeat,
                                                                              **options)
        res.update({"kernel_single_s": single, "kernel_batch_100_s": batch,
                    "kernel_single_no_periodic_refresh_s": single_rare,
                    f"kernel_batch_100_s_{threads}thr": batch_all})
        print(f"kernel alone, 1 thread: single run {single * 1e3:.2f} ms "
              f"({single / n_steps * 1e6:.2f} us per step), batch of 100 {batch:.3f} s "
              f"({batch / 100 * 1e3:.2f} ms per scenario)")
        print(f"single run without the periodic Jacobian refresh: {single_rare * 1e3:.2f} ms "
              f"(the refreshes cost {(1 - single_rare / single) * 100:.0f} % of a run)")
        print(f"kernel alone, {threads} thread(s): batch of 100 {batch_all:.3f} s "
              f"({batch_all / 100 * 1e3:.2f} ms per scenario)")
        print(f"load average: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
        if args.json:
            args.json.write_text(json.dumps(res, indent=2))
        return 0
    for method in ("rk4", "trapezoidal"):
        best, med = bench_project(args.repeat, method, **options)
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
            for method in ("rk4", "trapezoidal"):
                print(f"ratio ANDES / project ({method}): "
                      f"{best / res[f'project_{method}_s']:.0f}x")
    import numba
    threads = numba.get_num_threads()
    for n in sorted({1, threads}):
        numba.set_num_threads(n)
        t_batch, t_single = bench_batch("rk4", **options)
        res.update({f"batch_100_s_{n}thr": t_batch, f"single_100_s_{n}thr": t_single})
        print(f"100 scenarios, {n} thread(s): one batch call {t_batch:.2f} s, 100 single calls "
              f"{t_single:.2f} s ({t_single / t_batch:.1f}x)")
        print(f"  per scenario, the whole simulate_network call: batch {t_batch * 10:.2f} ms, "
              f"single {t_single * 10:.2f} ms")
    numba.set_num_threads(threads)
    try:
        print(f"load average during the run: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    except OSError:
        pass
    if args.json:
        args.json.write_text(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
