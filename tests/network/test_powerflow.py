"""Power flow against ANDES (stored CSV; live when ANDES is importable), Ybus, inertia."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dcffr.network.case import kinetic_energy_mws, load_ieee39, scale_inertia, system_inertia_h_s
from dcffr.network.kron import ybus
from dcffr.network.powerflow import solve_power_flow

DATA = Path(__file__).resolve().parents[1] / "data" / "andes"


@pytest.fixture(scope="module")
def case():
    return load_ieee39()


def test_power_flow_matches_stored_andes(case):
    pf = solve_power_flow(case)
    ref = pd.read_csv(DATA / "power_flow.csv")
    assert list(ref.bus) == list(case.bus_numbers)
    assert np.max(np.abs(pf.vm_pu - ref.vm_pu.values)) < 1e-5
    assert np.max(np.abs(pf.va_rad - ref.va_rad.values)) < 1e-5
    assert pf.max_mismatch_pu < 1e-10 and not pf.q_limits_enforced


def test_power_flow_live_andes(case):
    andes = pytest.importorskip("andes")
    andes.config_logger(stream_level=40)
    raw, dyr = case.source
    ss = andes.load(raw, addfile=dyr, no_output=True, default_config=True)
    ss.PFlow.run()
    pf = solve_power_flow(case)
    assert np.max(np.abs(pf.vm_pu - ss.Bus.v.v)) < 1e-5
    assert np.max(np.abs(pf.va_rad - ss.Bus.a.v)) < 1e-5


def test_power_flow_flat_start_same_solution(case):
    a = solve_power_flow(case)
    b = solve_power_flow(case, flat_start=True)
    assert np.allclose(a.vm_pu, b.vm_pu, atol=1e-10) and np.allclose(a.va_rad, b.va_rad, atol=1e-10)


def test_balance_and_voltage_setpoints(case):
    pf = solve_power_flow(case)
    # wind units and PV machines hold VS; generation = load + losses
    for g in range(len(case.gen_bus)):
        assert pf.vm_pu[case.gen_bus[g]] == pytest.approx(case.gen_vs_pu[g], abs=1e-12)
    losses = pf.gen_p_pu.sum() - pf.load_p_pu.sum()
    assert 0.0 < losses < 0.05 * pf.load_p_pu.sum()


def test_ybus_symmetric_without_phase_shifters(case):
    y = ybus(case)
    assert np.allclose(y, y.T)


def test_inertia_scaling(case):
    h0 = system_inertia_h_s(case)
    assert h0 == pytest.approx(8.914, rel=1e-3)
    for target in (2.0, 4.0):
        scaled = scale_inertia(case, target)
        assert system_inertia_h_s(scaled) == pytest.approx(target, rel=1e-12)
        ratios = [m2.inertia_h_s / m1.inertia_h_s for m1, m2 in zip(case.machines, scaled.machines)]
        assert np.allclose(ratios, target / h0)       # one factor, bus-39 equivalent included
        assert kinetic_energy_mws(scaled) == pytest.approx(kinetic_energy_mws(case) * target / h0)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), "2", 1000.0])
def test_inertia_scaling_bad_input(case, bad):
    with pytest.raises(ValueError, match="inertia_h_s"):
        scale_inertia(case, bad)
