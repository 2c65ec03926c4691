"""Multi-machine dynamics: flat runs, events, inertia, data centers, batching, bad input."""

import numpy as np
import pytest

from dcffr.kernels.datacenter import O_P_DC, O_P_UPS
from dcffr.models.datacenter import ControlParams, DataCenter
from dcffr.network import CaseDataError, load_ieee39
from dcffr.network import (LineTrip, GeneratorTrip, LoadStep, MechanicalPowerStep,
                           NetworkDataCenter, NetworkScenario, simulate_network)
from dcffr.network.powerflow import solve_power_flow


@pytest.fixture(scope="module")
def case():
    return load_ieee39()


@pytest.mark.parametrize("load_model", ["constant_power", "constant_current", "constant_impedance"])
def test_flat_run_stays_flat(case, load_model):
    dc = NetworkDataCenter(bus=18, model=DataCenter())
    r = simulate_network(case, [NetworkScenario(), NetworkScenario(datacenters=(dc,)),
                                NetworkScenario(inertia_h_s=2.0)],
                         buses=(18, 30), load_model=load_model)
    assert (r.status == 0).all()
    assert np.abs(r.frequency_hz - 60.0).max() < 1e-6
    for b in (18, 30):
        assert np.abs(r.bus_frequency_hz[b] - 60.0).max() < 1e-6
    assert r.datacenter[1, :, 0, O_P_DC] == pytest.approx(20.0)


def test_flat_run_constant_pq_wind(case):
    r = simulate_network(case, NetworkScenario(), static_gen_mode="constant_pq", duration_s=10.0)
    assert np.abs(r.frequency_hz - 60.0).max() < 1e-6


def test_load_step_lowers_frequency_and_settles_by_droop(case):
    r = simulate_network(case, NetworkScenario(events=(LoadStep(5.0, 18, 150.0),)),
                         record_machines=True)
    f = r.frequency_hz[0]
    assert f[r.time_s < 5.0] == pytest.approx(60.0, abs=1e-9)
    assert f.min() < 59.95 and f[-1] < 60.0
    # quasi-steady state: governors pick up the 150 MW (plus a little loss change)
    dpm = r.machine_pm_mw[0, -1].sum() - r.machine_pm_mw[0, 0].sum()
    assert dpm == pytest.approx(150.0, rel=0.05)
    # steady-state deviation ~ dP / sum(S/R) with constant-power loads (no load damping)
    s_total = sum(case.gen_mbase_mva[m.gen] for m in case.machines)
    assert 60.0 - f[-1] == pytest.approx(150.0 * 0.05 / s_total * 60.0, rel=0.1)


def test_initial_rocof_matches_inertia(case):
    """df/dt right after a load step = -dP f0 / (2 sum H S) (all machines share the step)."""
    for h in (2.0, 4.0):
        r = simulate_network(case, NetworkScenario(events=(LoadStep(1.0, 16, 200.0),),
                                                   inertia_h_s=h), duration_s=2.0, step_s=0.005)
        ke = h * sum(case.gen_mbase_mva[m.gen] for m in case.machines)
        k = np.searchsorted(r.time_s, 1.0)
        rocof = (r.frequency_hz[0, k + 20] - r.frequency_hz[0, k]) / (r.time_s[k + 20] - r.time_s[k])
        assert rocof == pytest.approx(-200.0 * 60.0 / (2 * ke), rel=0.1)


def test_generator_trip_excluded_from_coi(case):
    r = simulate_network(case, [NetworkScenario(events=(GeneratorTrip(5.0, 37),))],
                         record_machines=True, duration_s=20.0)
    j = r.machine_buses.index(37)
    after = r.time_s >= 5.0
    assert np.all(r.machine_pe_mw[0, after, j] == 0.0)
    assert np.all(r.machine_pm_mw[0, after, j] == 0.0)
    assert r.machine_pe_mw[0, 0, j] == pytest.approx(540.0, rel=0.01)   # air-gap: + ra losses
    assert r.frequency_hz[0].min() < 59.8


def test_mechanical_step_equals_load_step_in_coi(case):
    """200 MW less mechanical power on one unit ~ 200 MW more load (COI view)."""
    r = simulate_network(case, [NetworkScenario(events=(MechanicalPowerStep(5.0, 38, 200.0),)),
                                NetworkScenario(events=(LoadStep(5.0, 29, 200.0),))],
                         record_machines=True, duration_s=30.0)
    a, b = r.frequency_hz
    assert a.min() == pytest.approx(b.min(), abs=0.01)
    assert a[-1] == pytest.approx(b[-1], abs=0.005)
    j = r.machine_buses.index(38)
    k = np.searchsorted(r.time_s, 5.0)
    assert r.machine_pm_mw[0, k, j] - r.machine_pm_mw[0, k - 1, j] == pytest.approx(-200.0, abs=1.0)


def test_wind_trip_and_branch_trip(case):
    r = simulate_network(case, [NetworkScenario(events=(GeneratorTrip(5.0, 25),)),
                                NetworkScenario(events=(LineTrip(5.0, 16, 17),))],
                         duration_s=20.0)
    assert (r.status == 0).all()
    assert r.frequency_hz[0].min() < 59.92          # 250 MW of wind lost
    assert abs(r.frequency_hz[1] - 60.0).max() < 0.05


def test_lower_inertia_deeper_nadir(case):
    ev = (MechanicalPowerStep(5.0, 38, 200.0),)
    r = simulate_network(case, [NetworkScenario(events=ev, inertia_h_s=h) for h in (2.0, 4.0, None)],
                         duration_s=30.0)
    n2, n4, n0 = r.frequency_hz.min(axis=1)
    assert n2 < n4 < n0


def test_datacenter_support_improves_nadir(case):
    ev = (MechanicalPowerStep(5.0, 38, 200.0),)
    none = DataCenter(control=ControlParams(strategy="none"))
    coord = DataCenter()
    r = simulate_network(case, [NetworkScenario(events=ev, inertia_h_s=2.0, datacenters=(dc,))
                                for dc in (none, coord)], duration_s=30.0)
    assert (r.status == 0).all()
    assert r.frequency_hz[1].min() > r.frequency_hz[0].min() + 0.001
    assert r.datacenter[0, :, 0, O_P_DC] == pytest.approx(20.0)      # strategy none: constant
    assert r.datacenter[1, :, 0, O_P_UPS].max() > 1.0                 # UPS discharged
    assert 18 in r.bus_frequency_hz


def test_datacenter_any_bus_several_and_coi_signal(case):
    dcs = (NetworkDataCenter(bus=18, model=DataCenter()),
           NetworkDataCenter(bus=4, model=DataCenter(power_mw=30.0), signal="coi"))
    r = simulate_network(case, NetworkScenario(events=(LoadStep(2.0, 3, 150.0),), datacenters=dcs),
                         duration_s=10.0)
    assert r.status[0] == 0
    assert r.datacenter.shape[2] == 2
    assert r.datacenter[0, 0, 1, O_P_DC] == pytest.approx(30.0)
    assert 4 not in r.bus_frequency_hz        # COI-driven data center needs no meter


def test_datacenter_larger_than_bus_load_rejected(case):
    big = NetworkDataCenter(bus=18, model=DataCenter(power_mw=200.0))
    with pytest.raises(CaseDataError, match="bus 18"):
        simulate_network(case, NetworkScenario(datacenters=(big,)), duration_s=1.0)


def test_batch_equals_single_runs(case):
    scs = [NetworkScenario(events=(LoadStep(1.0, 18, 100.0),)),
           NetworkScenario(events=(GeneratorTrip(1.0, 33),), inertia_h_s=3.0),
           NetworkScenario(datacenters=(NetworkDataCenter(18, DataCenter()),),
                           events=(MechanicalPowerStep(1.0),))]
    batch = simulate_network(case, scs, buses=(18,), duration_s=5.0)
    for i, sc in enumerate(scs):
        one = simulate_network(case, sc, buses=(18,), duration_s=5.0)
        assert np.allclose(one.frequency_hz[0], batch.frequency_hz[i], atol=1e-9)
        assert np.allclose(one.bus_frequency_hz[18][0], batch.bus_frequency_hz[18][i], atol=1e-9)


def test_step_refinement_converges(case):
    ev = (GeneratorTrip(1.0, 37),)
    a = simulate_network(case, NetworkScenario(events=ev), duration_s=6.0, step_s=0.01, buses=(18,))
    b = simulate_network(case, NetworkScenario(events=ev), duration_s=6.0, step_s=0.005, buses=(18,))
    assert np.abs(a.frequency_hz[0] - b.frequency_hz[0][::2]).max() < 2e-4
    late = a.time_s > 1.5
    assert np.abs(a.bus_frequency_hz[18][0] - b.bus_frequency_hz[18][0][::2])[late].max() < 1e-3


def test_to_frame_columns(case):
    r = simulate_network(case, NetworkScenario(), buses=(18, 5), duration_s=0.1)
    df = r.to_frame(0)
    assert list(df.columns) == ["time_s", "frequency_hz", "bus_18_frequency_hz",
                                "bus_5_frequency_hz", "bus_18_voltage_pu", "bus_5_voltage_pu"]
    assert len(df) == 11
    pf = solve_power_flow(case)          # a flat run keeps the power-flow voltages
    for b in (18, 5):
        np.testing.assert_allclose(df[f"bus_{b}_voltage_pu"], pf.vm_pu[case.bus_index(b)],
                                   atol=1e-9)


@pytest.mark.parametrize("kwargs, match", [
    (dict(load_model="zip"), "load_model = 'zip'"),
    (dict(static_gen_mode="off"), "static_gen_mode"),
    (dict(step_s=0.0), "step_s = 0.0"),
    (dict(step_s=0.01, duration_s=1.005), "whole number of steps"),
    (dict(buses=(99,)), "bus = 99"),
    (dict(method="euler"), "method = 'euler'"),
    (dict(record_every=0), "record_every"),
    (dict(refresh_every=0), r"refresh_every = 0: must be an integer >= 1"),
    (dict(refresh_every=2.5), "refresh_every = 2.5"),
    (dict(max_iter=0), r"max_iter = 0: must be an integer in \[1, 100\]"),
    (dict(tol_pu=0.1), "tol_pu = 0.1"),
])
def test_bad_options(case, kwargs, match):
    with pytest.raises(ValueError, match=match):
        simulate_network(case, NetworkScenario(), **{"duration_s": 1.0, **kwargs})


@pytest.mark.parametrize("event, match", [
    (GeneratorTrip(1.0, 18), "no in-service generator"),
    (MechanicalPowerStep(1.0, 25, 50.0), "no dynamic"),
    (LoadStep(5.0, 18, 10.0), "after the end"),
    (LineTrip(0.5, 1, 30), "branch 1-30"),
    (LoadStep(0.5, 77, 10.0), "bus = 77"),
])
def test_bad_events(case, event, match):
    with pytest.raises(ValueError, match=match):
        simulate_network(case, NetworkScenario(events=(event,)), duration_s=1.0)


def test_bad_event_fields():
    with pytest.raises(ValueError, match="load_step.size_mw"):
        LoadStep(1.0, 18, float("inf"))
    with pytest.raises(ValueError, match="generator_trip.time_s"):
        GeneratorTrip(-1.0, 30)
    with pytest.raises(ValueError, match="signal"):
        NetworkDataCenter(18, None, signal="local")


def test_trip_twice_rejected(case):
    with pytest.raises(ValueError, match="tripped twice"):
        simulate_network(case, NetworkScenario(events=(GeneratorTrip(0.1, 30), GeneratorTrip(0.2, 30))),
                         duration_s=1.0)


def test_unstable_run_reports_failure(case):
    """Losing most of the generation: the network has no solution (status 2) or the speed
    runs past the divergence limit (status 1);
    failure time set, NaN afterwards (no exception from inside the kernel)."""
    evs = tuple(GeneratorTrip(1.0, b) for b in (31, 32, 33, 34, 35, 36, 37, 38))
    r = simulate_network(case, NetworkScenario(events=evs), duration_s=20.0)
    assert r.status[0] in (1, 2)
    assert 1.0 <= r.fail_time_s[0] < 20.0
    assert np.isnan(r.frequency_hz[0, -1]) and np.isfinite(r.frequency_hz[0, 0])


def test_metrics_match_trajectories_and_metrics_only_mode(case):
    scs = [NetworkScenario(events=(MechanicalPowerStep(5.0),), inertia_h_s=2.0,
                           datacenters=(NetworkDataCenter(18, DataCenter()),)),
           NetworkScenario(events=(LoadStep(3.0, 18, 150.0),))]
    r = simulate_network(case, scs, duration_s=30.0, buses=(18,))
    for i in range(2):
        assert r.metrics["nadir_hz"][i] == pytest.approx(r.frequency_hz[i].min(), abs=1e-12)
    assert r.datacenter_metrics.shape[:2] == (2, 1)
    assert np.isnan(r.datacenter_metrics[1]).all()            # no data center there
    m_only = simulate_network(case, scs, duration_s=30.0, buses=(18,), record=False)
    assert m_only.frequency_hz is None and m_only.time_s.size == 0
    for k, v in r.metrics.items():
        assert np.allclose(m_only.metrics[k], v, equal_nan=True), k
    on_bus = simulate_network(case, scs[1], duration_s=30.0, metrics_bus=18)
    assert on_bus.metrics["nadir_hz"][0] == pytest.approx(on_bus.bus_frequency_hz[18][0].min())


def test_constant_impedance_loads_folded_into_the_network(case):
    """Eliminating constant-impedance load buses (their admittance in Ybus) gives the same
    trajectories as keeping them as retained buses with Z loads (forced here by metering)."""
    sc = NetworkScenario(events=(GeneratorTrip(1.0, 37),))
    load_buses = sorted({int(case.bus_numbers[b]) for b in case.load_bus})
    small = simulate_network(case, sc, load_model="constant_impedance", duration_s=5.0,
                             buses=(18,), tol_pu=1e-10, refresh_every=1)
    full = simulate_network(case, sc, load_model="constant_impedance", duration_s=5.0,
                            buses=tuple(load_buses), tol_pu=1e-10, refresh_every=1)
    assert np.abs(small.frequency_hz - full.frequency_hz).max() < 1e-7
    assert np.abs(small.bus_frequency_hz[18] - full.bus_frequency_hz[18]).max() < 1e-6


def test_constant_impedance_load_step_as_admittance_step(case, monkeypatch):
    """A constant-impedance load step as an admittance step of the reduced network (its bus
    eliminated) against the same step as a Z load on a retained bus in the Newton solve: the
    same trajectories (tight Newton tolerance, so only the formulation differs)."""
    from dcffr.network import simulate as simulate_module
    scs = [NetworkScenario(events=(LoadStep(1.0, 3, 150.0),)),
           NetworkScenario(events=(LoadStep(1.0, 18, 100.0), LoadStep(2.0, 18, 60.0),
                                   GeneratorTrip(3.0, 33)))]
    kw = dict(load_model="constant_impedance", duration_s=5.0, buses=(18,), tol_pu=1e-10,
              refresh_every=1)
    folded = simulate_network(case, scs, **kw)
    monkeypatch.setattr(simulate_module, "_load_steps_in_network", lambda opts, detailed: False)
    retained = simulate_network(case, scs, **kw)
    assert (folded.status == 0).all() and (retained.status == 0).all()
    assert np.abs(folded.frequency_hz - retained.frequency_hz).max() < 1e-7
    assert np.abs(folded.bus_frequency_hz[18] - retained.bus_frequency_hz[18]).max() < 1e-6
    assert np.abs(folded.bus_voltage_pu[18] - retained.bus_voltage_pu[18]).max() < 1e-8
    # and the step does act: the frequency falls by about the droop share of 150 MW
    assert 60.0 - folded.frequency_hz[0, -1] > 0.01
