"""Battery figures of a replayed year at 1 s (31.5 M samples), streamed as the replay does.

A synthetic year, generated day by day: first-order (Ornstein–Uhlenbeck) frequency
deviation, σ = 20 mHz, τ = 60 s; a UPS with 20 mHz deadband and 5 MW/Hz droop; SOC pulled
back to 60 % with a 1 h time constant; ``--variants`` sites with UPS energy from 2 MWh up.
Each day is fed to :class:`dcffr.replay.battery.BatteryTally` (LFP) and, with ``--nmc``, a
second tally (NMC). Prints the time spent in the tallies (generation excluded), split into
``add`` (throughput, reversals, ageing scan) and ``summary`` (rainflow count, projection),
and the peak resident memory. ``--blast`` also times NREL's blast-lite package on the first
variant's full year (one cell, one call; needs the year in memory). Run:
.venv/bin/python benchmarks/bench_battery.py [--variants 16] [--days 365] [--nmc] [--blast]
"""

from __future__ import annotations

import argparse
import json
import resource
import time
import warnings

import numpy as np
from scipy.signal import lfilter

from dcffr.models.datacenter import UpsParams
from dcffr.replay import battery as bat

DAY_S = 86400


def synthetic_days(days: int, energy_mwh: np.ndarray, seed: int = 0):
    """Yield (ups_power_mw (variants, day), soc (variants, day)) day by day, 1 s samples."""
    rng = np.random.default_rng(seed)
    a = np.exp(-1.0 / 60.0)
    pull = 1.0 / 3600.0
    zf = np.zeros(1)
    zs = np.full((energy_mwh.size, 1), 0.6 * (1 - pull))
    for _ in range(days):
        df, zf = lfilter([np.sqrt(1 - a * a) * 0.02], [1, -a], rng.standard_normal(DAY_S), zi=zf)
        p = np.where(np.abs(df) > 0.02, -5.0 * df, 0.0)                 # MW, + = discharge
        cell = np.where(p > 0, p / 0.95, p * 0.9) / 3600.0 / energy_mwh[:, None]
        soc, zs = lfilter([1.0], [1, -(1 - pull)], pull * 0.6 - cell, axis=1, zi=zs)
        yield np.broadcast_to(p, soc.shape), np.clip(soc, 0.0, 1.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--variants", type=int, default=1)
    parser.add_argument("--days", type=int, default=365)
    parser.add_argument("--nmc", action="store_true", help="also an NMC tally")
    parser.add_argument("--blast", action="store_true", help="also time blast-lite (minutes)")
    args = parser.parse_args()
    energy = 2.0 * (1.0 + np.arange(args.variants) / args.variants)
    ups = [UpsParams(energy_mwh=e, power_max_mw=1.0) for e in energy]
    chems = ("lfp", "nmc") if args.nmc else ("lfp",)
    interval = np.ones(DAY_S)
    warm = bat.BatteryTally(ups[:1])                                # compile / load the cache
    warm.add(*next(synthetic_days(1, energy[:1])), interval)
    warm.summary()
    tallies = [bat.BatteryTally(ups, chemistry=c) for c in chems]
    add_s = 0.0
    keep = [] if args.blast else None
    for p, soc in synthetic_days(args.days, energy):
        t = time.perf_counter()
        for tally in tallies:
            tally.add(p, soc, interval)
        add_s += time.perf_counter() - t
        if keep is not None:
            keep.append(soc[0].copy())
    t = time.perf_counter()
    rows = {c: tally.summary() for c, tally in zip(chems, tallies)}
    summary_s = time.perf_counter() - t
    first = rows["lfp"][0]
    report = {"samples_per_variant": args.days * DAY_S, "variants": args.variants,
              "tallies": list(chems), "add_s": add_s, "summary_s": summary_s,
              "total_s": add_s + summary_s,
              "equivalent_full_cycles": first["equivalent_full_cycles"],
              "rainflow_cycles": first["rainflow_cycles"]}
    for c in chems:
        report[f"capacity_fade_{c}_fraction"] = rows[c][0]["capacity_fade_fraction"]
        report[f"years_to_80_percent_{c}"] = rows[c][0]["years_to_80_percent"]
    if args.blast:
        np.trapz = np.trapezoid        # blast-lite 1.1.1 calls np.trapz (removed in numpy 2)
        from blast import models
        soc0 = np.concatenate(keep + [keep[-1][-1:]])
        time_s = np.arange(soc0.size, dtype=float)
        for c in chems:
            cell = getattr(models, bat.CELL_MODELS[c].blast_class)()
            t = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                cell.simulate_battery_life({"Time_s": time_s, "SOC": soc0,
                                            "Temperature_C": np.full(soc0.size, 25.0)})
            report[f"blast_lite_{c}_s"] = time.perf_counter() - t
            report[f"blast_lite_{c}_fade_fraction"] = float(1 - cell.outputs["q"][-1])
    report["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
