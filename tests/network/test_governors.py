"""Governor models on the network: IEEEG1 next to TGOV1, limits, machines without governor."""

from pathlib import Path

import numpy as np
import pytest

from dcffr.network import (CaseDataError, LoadStep, NetworkScenario, ieee39_paths, load_case,
                           load_ieee39, simulate_network)
from dcffr.network.initialise import governor_arrays, init_machines
from dcffr.network.powerflow import solve_power_flow

RAW, DYR = ieee39_paths()


def _dyr_with(tmp_path, governor_line):
    """Bundled DYR with every TGOV1 replaced by ``governor_line.format(bus=...)``."""
    out = []
    for ln in Path(DYR).read_text().splitlines():
        if "'TGOV1'" in ln:
            bus = int(ln.split()[0])
            if governor_line:
                out.append(governor_line.format(bus=bus))
        else:
            out.append(ln)
    p = tmp_path / "gov.dyr"
    p.write_text("\n".join(out) + "\n")
    return p


# ANDES' IEEEG1 defaults with PMAX = 1.1: K = 20 (5 % droop), T1 = T2 = 1 s, T3 = 0.1 s,
# UO/UC = +-0.1 pu/s, T4 = 0.4 s, K1 = 0.5, T5 = 8 s (reheat), K3 = 0.5, T6 = 0.5, T7 = 0.05
IEEEG1 = ("{bus} 'IEEEG1' 1 0 0 20 1.0 1.0 0.1 0.1 -0.1 1.1 0.0 0.4 0.5 0 8.0 0.5 0 "
          "0.5 0 0 0.05 0 0 /")


def test_ieeeg1_flat_and_same_droop_as_tgov1(tmp_path):
    case_g1 = load_case(RAW, _dyr_with(tmp_path, IEEEG1))
    assert {g.model for g in case_g1.governors} == {"IEEEG1"}
    ev = (LoadStep(2.0, 16, 150.0),)
    flat = simulate_network(case_g1, NetworkScenario(), duration_s=20.0)
    assert np.abs(flat.frequency_hz - 60.0).max() < 1e-6
    a = simulate_network(case_g1, NetworkScenario(events=ev), duration_s=40.0)
    b = simulate_network(load_ieee39(), NetworkScenario(events=ev), duration_s=40.0)
    assert a.status[0] == 0 and b.status[0] == 0
    # same 5 % droop on every unit -> about the same quasi-steady frequency (the reheat stage
    # T5 = 8 s is not quite settled at 40 s; with D = 0 an IEEEG1 swing mode grows slowly, in
    # ANDES too, so the run is kept short)
    late = a.time_s > 35.0
    assert 60.0 - a.frequency_hz[0, late].mean() == pytest.approx(
        60.0 - b.frequency_hz[0, late].mean(), rel=0.1)
    # the reheat turbine responds more slowly -> deeper nadir
    assert a.frequency_hz[0].min() < b.frequency_hz[0].min()


def test_no_governor_frequency_keeps_falling(tmp_path):
    case = load_case(RAW, _dyr_with(tmp_path, ""))
    assert case.governors == ()
    r = simulate_network(case, NetworkScenario(events=(LoadStep(1.0, 16, 100.0),)),
                         duration_s=10.0)
    f = r.frequency_hz[0]
    assert f[-1] < f[len(f) // 2] < 60.0       # no primary response, constant-power loads


def test_governor_limit_checked_at_initialisation(tmp_path):
    low_vmax = "{bus} 'TGOV1' 1  0.05 0.5 0.3 0.0 1.0 2.1 0.0 /"
    case = load_case(RAW, _dyr_with(tmp_path, low_vmax))
    pf = solve_power_flow(case)
    with pytest.raises(CaseDataError, match=r"TGOV1 at bus 30: initial mechanical power .* VMAX"):
        governor_arrays(case, init_machines(case, pf))


def test_valve_limit_caps_response(tmp_path):
    # The bus-30 unit (275 MVA, 251 MW at the start) would rise by ~11 MW after a 300 MW load
    # step next to it; with VMAX lowered to 0.93 pu (255.75 MW) the valve must stop it there.
    # (Its bundled VMAX = 1.01 pu leaves 27 MW of headroom, which this event never reaches.)
    vmax_pu, mbase_mva = 0.93, 275.0
    lines = [ln.replace("0.5 1.01 0.0", f"0.5 {vmax_pu} 0.0") if ln.startswith("30 'TGOV1'")
             else ln for ln in Path(DYR).read_text().splitlines()]
    dyr = tmp_path / "vmax30.dyr"
    dyr.write_text("\n".join(lines) + "\n")
    scenario = NetworkScenario(events=(LoadStep(1.0, 2, 300.0),))
    free = simulate_network(load_ieee39(), scenario, record_machines=True, duration_s=30.0)
    capped = simulate_network(load_case(RAW, dyr), scenario, record_machines=True,
                              duration_s=30.0)
    j = capped.machine_buses.index(30)
    limit_mw = vmax_pu * mbase_mva
    pm_free, pm_capped = free.machine_pm_mw[0, :, j], capped.machine_pm_mw[0, :, j]
    assert pm_capped[0] < limit_mw - 4.0                   # it starts below the limit,
    assert pm_free.max() > limit_mw + 5.0                  # would go well beyond it,
    assert pm_capped.max() <= limit_mw + 1e-6              # is stopped at it
    assert pm_capped[-1] == pytest.approx(limit_mw, abs=0.05)   # and sits there at the end
