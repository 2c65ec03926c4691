"""Trajectories against ANDES (stored references from scripts/andes_reference.py; a live
check runs when ANDES is importable).

* like-for-like: the implicit trapezoidal rule at 10 ms, as ANDES integrates;
* the default RK4 at 10 ms against ANDES' converged solution (2.5 ms steps): ANDES' own
  trapezoidal phase error at 10 ms grows to ~4 mHz on bus 18 late in the generator-trip run.

Tolerances (issue #3): COI frequency within 2 mHz over 0-60 s, bus-18 frequency within
3 mHz from 0.5 s after the event.
"""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dcffr.network import load_ieee39
from dcffr.network import GeneratorTrip, LoadStep, NetworkScenario, simulate_network

DATA = Path(__file__).resolve().parents[1] / "data" / "andes"
EVENTS = {"load_step": LoadStep(5.0, 18, 150.0), "gen_trip": GeneratorTrip(5.0, 37)}
COI_TOL_HZ = 2e-3
BUS_TOL_HZ = 3e-3


def _reference(name):
    d = pd.read_csv(DATA / f"{name}.csv")
    t = d.time_s.values
    keep = np.r_[np.diff(np.round(t, 7)) > 0, True]
    return d[keep]


def _deviation(res, ref, t_event=5.0):
    fa = np.interp(res.time_s, ref.time_s.values, ref.frequency_hz.values)
    fb = np.interp(res.time_s, ref.time_s.values, ref.bus_18_frequency_hz.values)
    late = res.time_s >= t_event + 0.5
    d_coi = np.abs(res.frequency_hz[0] - fa).max()
    d_bus = np.abs(res.bus_frequency_hz[18][0] - fb)[late].max()
    return d_coi, d_bus


@pytest.fixture(scope="module")
def runs():
    case = load_ieee39()
    out = {}
    for method in ("trapezoidal", "rk4"):
        r = simulate_network(case, [NetworkScenario(events=(ev,)) for ev in EVENTS.values()],
                             buses=(18,), method=method)
        assert (r.status == 0).all()
        out[method] = r
    return out


def _one(res, i):
    class R:  # one scenario view
        time_s = res.time_s
        frequency_hz = res.frequency_hz[i:i + 1]
        bus_frequency_hz = {18: res.bus_frequency_hz[18][i:i + 1]}
    return R


@pytest.mark.parametrize("i, name", list(enumerate(EVENTS)))
def test_like_for_like_trapezoid(runs, i, name):
    d_coi, d_bus = _deviation(_one(runs["trapezoidal"], i), _reference(name))
    assert d_coi < COI_TOL_HZ, f"{name}: max |dCOI| = {d_coi * 1e3:.3f} mHz"
    assert d_bus < BUS_TOL_HZ, f"{name}: max |df18| = {d_bus * 1e3:.3f} mHz"


@pytest.mark.parametrize("i, name", list(enumerate(EVENTS)))
def test_default_rk4_against_converged_andes(runs, i, name):
    d_coi, d_bus = _deviation(_one(runs["rk4"], i), _reference(f"{name}_fine"))
    assert d_coi < COI_TOL_HZ, f"{name}: max |dCOI| = {d_coi * 1e3:.3f} mHz"
    assert d_bus < BUS_TOL_HZ, f"{name}: max |df18| = {d_bus * 1e3:.3f} mHz"


def test_nadirs_match(runs):
    for i, name in enumerate(EVENTS):
        ref = _reference(name)
        assert runs["trapezoidal"].frequency_hz[i].min() == pytest.approx(ref.frequency_hz.min(), abs=5e-4)


@pytest.mark.slow
def test_live_andes_short_run():
    """Same model in ANDES now (10 s, load step at 2 s), if ANDES is installed."""
    pytest.importorskip("andes")
    import importlib.util
    spec = importlib.util.spec_from_file_location(
        "andes_reference", Path(__file__).resolve().parents[2] / "scripts" / "andes_reference.py")
    ar = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ar)
    ar.DURATION_S, ar.EVENT_T_S = 10.0, 2.0
    t, coi, f18, _ = ar.run("load_step")
    ref = pd.DataFrame({"time_s": t, "frequency_hz": coi, "bus_18_frequency_hz": f18})
    r = simulate_network(load_ieee39(), NetworkScenario(events=(LoadStep(2.0, 18, 150.0),)),
                         buses=(18,), duration_s=10.0, method="trapezoidal")
    d_coi, d_bus = _deviation(r, ref, t_event=2.0)
    assert d_coi < COI_TOL_HZ and d_bus < BUS_TOL_HZ


def test_ieeeg1_against_andes():
    """IEEEG1 on every unit (ANDES defaults, wide rate limits), +150 MW at bus 16, 30 s."""
    from dcffr.network import ieee39_paths, load_case
    raw, _ = ieee39_paths()
    case = load_case(raw, DATA / "ieee39_ieeeg1.dyr")
    ref = _reference("ieeeg1_load_step")
    out = {}
    for method in ("trapezoidal", "rk4"):
        r = simulate_network(case, NetworkScenario(events=(LoadStep(5.0, 16, 150.0),)),
                             buses=(18,), duration_s=30.0, method=method)
        out[method] = _deviation(r, ref)
    d_coi, d_bus = out["trapezoidal"]
    assert d_coi < COI_TOL_HZ and d_bus < BUS_TOL_HZ, out
    assert out["rk4"][0] < COI_TOL_HZ, out
