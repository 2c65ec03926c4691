"""A mixed batch gives, scenario by scenario, the results of single runs (to 1e-9 Hz)."""

import numpy as np
import pytest

from dcffr.models.datacenter import DataCenter, MeasurementParams
from dcffr.network import load_ieee39
from dcffr.network import (LineTrip, GeneratorTrip, LoadStep, MechanicalPowerStep,
                           NetworkDataCenter, NetworkScenario, simulate_network)


def _mixed_scenarios():
    delayed = DataCenter(measurement=MeasurementParams(filter_tau_s=0.05, delay_s=0.1))
    return [
        NetworkScenario(events=(LoadStep(1.0, 18, 120.0),), inertia_h_s=2.0),
        NetworkScenario(events=(GeneratorTrip(0.5, 33),), inertia_h_s=3.0),
        NetworkScenario(events=(LineTrip(1.5, 16, 17), MechanicalPowerStep(2.0, 38, 150.0))),
        NetworkScenario(events=(GeneratorTrip(1.0, 25),)),            # wind unit (static PV)
        NetworkScenario(events=(MechanicalPowerStep(0.7, 38, 200.0),), inertia_h_s=4.0,
                        datacenters=(NetworkDataCenter(18, DataCenter()),
                                     NetworkDataCenter(4, DataCenter(power_mw=30.0),
                                                       signal="coi"))),
        NetworkScenario(events=(LoadStep(1.2, 16, 80.0), GeneratorTrip(2.5, 30)),
                        datacenters=(NetworkDataCenter(18, delayed),)),
        NetworkScenario(),                                              # flat run
    ]


@pytest.mark.parametrize("method", ["rk4", "trapezoidal"])
def test_mixed_batch_equals_single_runs(method):
    case = load_ieee39()
    scs = _mixed_scenarios()
    kw = dict(buses=(18, 4), duration_s=6.0, method=method)
    batch = simulate_network(case, scs, **kw)
    assert (batch.status == 0).all()
    for i, sc in enumerate(scs):
        one = simulate_network(case, sc, **kw)
        np.testing.assert_allclose(batch.frequency_hz[i], one.frequency_hz[0], rtol=0, atol=1e-9)
        for b in (18, 4):
            np.testing.assert_allclose(batch.bus_frequency_hz[b][i], one.bus_frequency_hz[b][0],
                                       rtol=0, atol=1e-9)
        for name, vals in batch.metrics.items():
            np.testing.assert_allclose(vals[i], one.metrics[name][0], rtol=0, atol=1e-9,
                                       err_msg=name)
        nd = len(sc.datacenters)
        if nd:
            np.testing.assert_allclose(batch.datacenter[i, :, :nd], one.datacenter[0, :, :nd],
                                       rtol=0, atol=1e-9)


def test_constant_impedance_batch_equals_single_runs():
    """With constant-impedance loads a load step is an admittance step of the network, so a
    scenario's retained buses do not depend on the load steps of the others in its batch: the
    batch gives each single run exactly."""
    case = load_ieee39()
    scs = _mixed_scenarios() + [NetworkScenario(events=(LoadStep(1.0, 3, 90.0),
                                                        LoadStep(2.0, 3, -40.0)))]
    kw = dict(buses=(18, 4), duration_s=6.0, load_model="constant_impedance")
    batch = simulate_network(case, scs, **kw)
    assert (batch.status == 0).all()
    for i, sc in enumerate(scs):
        one = simulate_network(case, sc, **kw)
        np.testing.assert_allclose(batch.frequency_hz[i], one.frequency_hz[0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(batch.bus_frequency_hz[18][i], one.bus_frequency_hz[18][0],
                                   rtol=0, atol=1e-9)
        np.testing.assert_allclose(batch.bus_voltage_pu[4][i], one.bus_voltage_pu[4][0],
                                   rtol=0, atol=1e-9)
