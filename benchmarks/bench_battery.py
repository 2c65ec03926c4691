"""Battery figures of a replayed year at 1 s (31.5 M samples): time per step and variant count.

A synthetic year: first-order (Ornstein–Uhlenbeck) frequency deviation, σ = 20 mHz,
τ = 60 s, a UPS with 20 mHz deadband and 5 MW/Hz droop on 2 MWh, SOC pulled back to 60 %
with a 1 h time constant. Prints warm times [s] for energy throughput, the rainflow DoD
histogram and the capacity fade (LFP, NMC) for ``--variants`` copies of the site (UPS size
scaled) and the process's peak resident memory (inputs included); ``--memory`` adds the
peak numpy memory these calls allocate on top of the inputs (tracemalloc; slows the
timings); ``--blast`` times NREL's blast-lite package on the same year (one cell, one
variant). Run:
.venv/bin/python benchmarks/bench_battery.py [--variants 16] [--days 365] [--memory] [--blast]
"""

from __future__ import annotations

import argparse
import json
import resource
import time
import tracemalloc
import warnings

import numpy as np
from scipy.signal import lfilter

from dcffr.replay import battery as bat


def synthetic_year(days: float, variants: int, seed: int = 0):
    n = int(days * 86400) + 1
    rng = np.random.default_rng(seed)
    a = np.exp(-1.0 / 60.0)
    df = lfilter([np.sqrt(1 - a * a) * 0.02], [1, -a], rng.standard_normal(n))
    p1 = np.where(np.abs(df) > 0.02, -5.0 * df, 0.0)               # MW, + = discharge
    energy = 2.0 * (1.0 + np.arange(variants) / max(variants, 1))  # MWh per variant
    pull = 1.0 / 3600.0
    soc = np.empty((variants, n))
    for v, e in enumerate(energy):
        cell = np.where(p1 > 0, p1 / 0.95, p1 * 0.9) / 3600.0 / e   # SOC drop per second
        soc[v] = lfilter([1.0], [1, -(1 - pull)], pull * 0.6 - cell, zi=[0.6 * (1 - pull)])[0]
    return np.arange(n, dtype=float), np.broadcast_to(p1, (variants, n)), np.clip(soc, 0, 1), energy


def _timed(fn):
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--variants", type=int, default=1)
    parser.add_argument("--days", type=float, default=365.0)
    parser.add_argument("--memory", action="store_true",
                        help="trace numpy allocations (slows the rainflow count ~10x)")
    parser.add_argument("--blast", action="store_true", help="also time blast-lite (≈ 1 min)")
    args = parser.parse_args()
    t, p, soc, energy = synthetic_year(args.days, args.variants)
    dt = bat.hold_intervals_s(t)
    short = slice(0, 86401)
    for v in (0, slice(None)):                                 # compile / load the cache
        bat.energy_throughput(p[v, short], dt[short], soc[v, short], energy_mwh=energy[v],
                              soc_max=0.8, soc_floor=0.2, eta_discharge=0.95, eta_charge=0.9)
        bat.dod_histogram(soc[v, short])
        for chem in ("lfp", "nmc"):
            bat.capacity_fade(t[short], soc[v, short], 25.0, chemistry=chem)
    report = {"samples": t.size, "variants": args.variants}
    if args.memory:
        tracemalloc.start()
    _, report["energy_throughput_s"] = _timed(lambda: bat.energy_throughput(
        p, dt, soc, energy_mwh=energy, soc_max=0.8, soc_floor=0.2, eta_discharge=0.95,
        eta_charge=0.9))
    tp, report["turning_points_s"] = _timed(lambda: bat.turning_points(soc[0]))
    report["turning_points_per_variant"] = int(tp.size)
    _, report["dod_histogram_s"] = _timed(lambda: bat.dod_histogram(soc))
    for chem in ("lfp", "nmc"):
        fade, report[f"capacity_fade_{chem}_s"] = _timed(
            lambda: bat.capacity_fade(t, soc, 25.0, chemistry=chem))
        report[f"capacity_fade_{chem}_fraction"] = float(fade["capacity_fade_fraction"][0])
        report[f"years_to_80_percent_{chem}"] = float(fade["years_to_80_percent"][0])
    if args.memory:
        report["battery_peak_numpy_mb"] = tracemalloc.get_traced_memory()[1] / 2**20
        tracemalloc.stop()
    if args.blast:
        np.trapz = np.trapezoid        # blast-lite 1.1.1 calls np.trapz (removed in numpy 2)
        from blast import models
        for chem in ("lfp", "nmc"):
            cell = getattr(models, bat.CELL_MODELS[chem].blast_class)()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                _, report[f"blast_lite_{chem}_s"] = _timed(lambda: cell.simulate_battery_life(
                    {"Time_s": t, "SOC": soc[0], "Temperature_C": np.full(t.size, 25.0)}))
            report[f"blast_lite_{chem}_fade_fraction"] = float(1 - cell.outputs["q"][-1])
    report["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
