"""Generate the ANDES reference trajectories used by ``tests/network/test_andes_agreement.py``.

Case: the bundled IEEE 39 RAW + classical DYR (GENCLS + TGOV1), run with ANDES (a peer
simulator, test-time only). Settings that matter, chosen to match the project's conventions:

* loads constant power in the time-domain run: ``PQ.config.p2p = q2q = 1``, ``p2z = q2z = 0``
  (ANDES' default converts loads to constant impedance);
* fixed steps of 10 ms (``TDS.config.tstep = 0.01``, ``fixt = 1``, ``shrinkt = 0``), implicit
  trapezoidal rule (ANDES default), 60 s; ``criteria = 0`` (a tripped unit's frozen rotor
  angle otherwise stops the run at 180 degrees of separation);
* a ``BusFreq`` meter at bus 18 with ``Tf = Tw = 0.02 s``;
* COI frequency computed here from the machine speeds with weights ``M_i = 2 H_i S_i``
  (ANDES' COI model uses the same weights, but keeps a tripped unit in the average; here a
  tripped machine is excluded, as in the project).

Events (both at t = 5 s): (a) ``load_step``: +150 MW constant-power load at bus 18
(``Alter`` of the bus-18 PQ's ``Ppf``); (b) ``gen_trip``: trip of the unit at bus 37
(``Toggle`` of its GENCLS; its TGOV1 follows).

Writes ``tests/data/andes/<event>.csv`` with ``time_s, frequency_hz, bus_18_frequency_hz``
(10 ms steps, the like-for-like reference), ``<event>_fine.csv`` (ANDES at 2.5 ms steps
resampled every 10 ms: the converged solution, for the project's RK4 default) and
``tests/data/andes/power_flow.csv`` with the solved bus voltages. Run::

    .venv/bin/python scripts/andes_reference.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "tests" / "data" / "andes"
RAW = ROOT / "src" / "dcffr" / "cases" / "ieee39" / "ieee39.raw"
DYR = ROOT / "src" / "dcffr" / "cases" / "ieee39" / "ieee39_classical.dyr"
STEP_S = 0.01
DURATION_S = 60.0
EVENT_T_S = 5.0
FINE_STEP_S = 0.0025


def build(event: str | None, dyr: Path = DYR):
    """A set-up ANDES system with the reference settings and the requested event."""
    import andes
    andes.config_logger(stream_level=40)
    ss = andes.load(str(RAW), addfile=str(dyr), setup=False, no_output=True,
                    default_config=True)
    ss.add("BusFreq", dict(bus=18, Tf=0.02, Tw=0.02))
    if event == "gen_trip":
        gen37 = [i for i, b in zip(ss.GENCLS.idx.v, ss.GENCLS.bus.v) if b == 37][0]
        ss.add("Toggle", dict(model="GENCLS", dev=gen37, t=EVENT_T_S))
    return setup_fixed_step(ss, DURATION_S, STEP_S)


def setup_fixed_step(ss, duration_s: float, step_s: float):
    """Set up ``ss`` with constant-power loads and fixed steps of ``step_s`` for ``duration_s``
    [s], no angle-separation stop (see the module docstring); returns it."""
    ss.setup()
    ss.PQ.config.p2p = 1.0
    ss.PQ.config.q2q = 1.0
    ss.PQ.config.p2i = ss.PQ.config.q2i = 0.0
    ss.PQ.config.p2z = ss.PQ.config.q2z = 0.0
    ss.TDS.config.tf = duration_s
    ss.TDS.config.tstep = step_s
    ss.TDS.config.fixt = 1
    ss.TDS.config.shrinkt = 0
    ss.TDS.config.criteria = 0
    ss.TDS.config.no_tqdm = 1
    return ss


def run(event: str, step_s: float = STEP_S, dyr: Path = DYR, duration_s: float | None = None,
        load_bus: int = 18):
    duration = DURATION_S if duration_s is None else duration_s
    ss = build(event, dyr)
    ss.TDS.config.tstep = step_s
    ss.PFlow.run()
    if event == "load_step":
        pq = [i for i, b in zip(ss.PQ.idx.v, ss.PQ.bus.v) if b == load_bus][0]
        k = ss.PQ.idx.v.index(pq)
        ss.TDS.config.tf = EVENT_T_S
        t0 = time.perf_counter()
        ss.TDS.run()
        ss.PQ.Ppf.v[k] += 150.0 / ss.config.mva
        ss.TDS.config.tf = duration
        ss.TDS.run()
        elapsed = time.perf_counter() - t0
    else:
        ss.TDS.config.tf = duration
        t0 = time.perf_counter()
        ss.TDS.run()
        elapsed = time.perf_counter() - t0
    ts = ss.dae.ts
    t = np.asarray(ts.t)
    w = np.asarray(ts.x[:, ss.GENCLS.omega.a])
    m = np.asarray(ss.GENCLS.M.v)              # 2H on system base (2 H Sn / Sb)
    alive = np.ones((len(t), len(m)))
    if event == "gen_trip":
        j = list(ss.GENCLS.bus.v).index(37)
        alive[t >= EVENT_T_S - 1e-9, j] = 0.0
    coi = (w * m * alive).sum(axis=1) / (m * alive).sum(axis=1)
    f18 = np.asarray(ts.y[:, ss.BusFreq.f.a])[:, 0]
    fn = ss.config.freq
    # ANDES stores the event instant twice (before/after); keep the last sample of each time
    keep = np.r_[np.diff(np.round(t, 7)) > 0, True]
    return t[keep], coi[keep] * fn, f18[keep] * fn, elapsed


def power_flow_table():
    ss = build(None)
    ss.PFlow.run()
    return np.asarray(ss.Bus.idx.v), np.asarray(ss.Bus.v.v), np.asarray(ss.Bus.a.v)


def main() -> int:
    try:
        import andes  # noqa: F401
    except ImportError:
        print("ANDES is not installed (pip install andes); nothing generated", file=sys.stderr)
        return 1
    import pandas as pd
    OUT.mkdir(parents=True, exist_ok=True)
    bus, vm, va = power_flow_table()
    pd.DataFrame({"bus": bus, "vm_pu": vm, "va_rad": va}).to_csv(OUT / "power_flow.csv",
                                                                 index=False, float_format="%.10g")
    for event in (() if "--ieeeg1-only" in sys.argv else ("load_step", "gen_trip")):
        t, coi, f18, elapsed = run(event)
        pd.DataFrame({"time_s": np.round(t, 6), "frequency_hz": coi,
                      "bus_18_frequency_hz": f18}).to_csv(OUT / f"{event}.csv", index=False,
                                                          float_format="%.9f")
        print(f"{event}: {len(t)} samples, TDS {elapsed:.2f} s, COI nadir {coi.min():.4f} Hz")
        # converged reference: ANDES at 2.5 ms (its trapezoidal phase error is 64x smaller),
        # resampled on the 10 ms grid
        t, coi, f18, elapsed = run(event, FINE_STEP_S)
        grid = np.round(np.arange(0.0, DURATION_S + 1e-9, STEP_S), 6)
        pd.DataFrame({"time_s": grid, "frequency_hz": np.interp(grid, t, coi),
                      "bus_18_frequency_hz": np.interp(grid, t, f18)}).to_csv(
            OUT / f"{event}_fine.csv", index=False, float_format="%.9f")
        print(f"{event} at {FINE_STEP_S * 1e3:g} ms: TDS {elapsed:.2f} s")
    # IEEEG1 check: every TGOV1 replaced by an IEEEG1 (ANDES defaults, rate limits wide open
    # because ANDES keeps UO/UC on the system base), +150 MW at bus 16, 30 s
    t, coi, f18, elapsed = run("load_step", dyr=OUT / "ieee39_ieeeg1.dyr", duration_s=30.0,
                               load_bus=16)
    pd.DataFrame({"time_s": np.round(t, 6), "frequency_hz": coi,
                  "bus_18_frequency_hz": f18}).to_csv(OUT / "ieeeg1_load_step.csv", index=False,
                                                      float_format="%.9f")
    print(f"ieeeg1_load_step: TDS {elapsed:.2f} s")
    print(f"andes {andes.__version__}; written to {OUT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
