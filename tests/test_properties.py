"""Property tests (hypothesis) of the data-center model inside the aggregate grid."""

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dcffr import simulate
from tests.conftest import make_scenario

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def dc_config(k_it, k_ups, energy, p_max, soc0, strategy, export=True):
    return {"power_mw": 20.0, "pue": 1.2,
            "it": {"k_mw_per_hz": k_it, "tau_s": 0.05},
            "ups": {"k_mw_per_hz": k_ups, "tau_s": 0.1, "energy_mwh": energy,
                    "power_max_mw": p_max, "soc_initial": soc0, "soc_min": 0.2, "soc_max": 0.8,
                    "allow_export": export, "recharge_power_mw": 2.0},
            "control": {"strategy": strategy}}


@SETTINGS
@given(k_ups=st.floats(0.0, 400.0), energy=st.floats(0.1, 5.0), p_max=st.floats(0.1, 40.0),
       soc0=st.floats(0.2, 0.8), size=st.floats(-400.0, 400.0),
       strategy=st.sampled_from(["ups_only", "coordinated"]), export=st.booleans())
def test_soc_window_and_power_limits_hold(k_ups, energy, p_max, soc0, size, strategy, export):
    s = make_scenario(events=[{"kind": "load_step", "time_s": 1.0, "size_mw": size}],
                      datacenter=dc_config(10.0, k_ups, energy, p_max, soc0, strategy, export),
                      simulation={"duration_s": 20.0, "step_s": 0.01})
    r = simulate(s)
    soc, p_ups = r.signals["soc"][0], r.signals["p_ups_mw"][0]
    assert np.all(soc >= min(0.2, soc0) - 1e-12) and np.all(soc <= 0.8 + 1e-12)
    assert np.all(p_ups <= p_max + 1e-9) and np.all(p_ups >= -p_max - 1e-9)
    dc = s.datacenters[0]
    red = dc.it_power_mw() - r.signals["p_it_mw"][0]
    assert np.all(red <= dc.it_curtailable_mw() + 1e-9)
    if not export:
        assert np.all(r.signals["p_dc_mw"][0] >= -1e-9)


@SETTINGS
@given(k_ups=st.floats(5.0, 300.0), energy=st.floats(0.02, 2.0), size=st.floats(-300.0, 300.0),
       eta_d=st.floats(0.8, 1.0), eta_c=st.floats(0.8, 1.0))
def test_battery_energy_balance_with_efficiencies(k_ups, energy, size, eta_d, eta_c):
    """Cell energy change = -(terminal discharge / eta_dis) + terminal charge * eta_ch."""
    dcc = dc_config(0.0, k_ups, energy, 30.0, 0.5, "ups_only")
    dcc["ups"].update(eta_discharge=eta_d, eta_charge=eta_c, recharge_target_soc=0.5)
    s = make_scenario(events=[{"kind": "load_step", "time_s": 1.0, "size_mw": size}],
                      datacenter=dcc, simulation={"duration_s": 20.0, "step_s": 0.005})
    r = simulate(s)
    t, p, soc = r.time_s, r.signals["p_ups_mw"][0], r.signals["soc"][0]
    cell_power = np.where(p > 0, p / eta_d, p * eta_c)
    expected_mwh = -np.trapezoid(cell_power, t) / 3600.0
    actual_mwh = (soc[-1] - soc[0]) * energy
    assert abs(actual_mwh - expected_mwh) <= 2e-3 * np.trapezoid(np.abs(cell_power), t) / 3600.0 + 1e-9


@SETTINGS
@given(db=st.floats(0.01, 0.2), kind=st.sampled_from(["step", "continuous"]))
def test_deadband_gives_zero_inside_the_band(db, kind):
    """A disturbance whose deviation stays inside the band leaves the data center untouched."""
    # steady-state deviation ~ size/base/(1/R + D) * f0: choose the size for 30 % of db (the nadir overshoots ~2.5x)
    size = 0.3 * db / 60.0 * (20.0 + 0.8) * 6100.0
    dcc = dc_config(10.0, 15.0, 5.0, 10.0, 0.8, "coordinated")
    dcc["control"].update(deadband_hz=db, deadband_kind=kind)
    s = make_scenario(events=[{"kind": "load_step", "time_s": 1.0, "size_mw": size}],
                      datacenter=dcc, simulation={"duration_s": 30.0, "step_s": 0.01})
    r = simulate(s)
    assert np.max(np.abs(r.signals["frequency_hz"][0] - 60.0)) < db
    assert np.all(r.signals["p_dc_mw"][0] == 20.0)
    assert np.all(r.signals["active"][0] == 0.0)


@SETTINGS
@given(k1=st.floats(0.0, 100.0), dk=st.floats(0.1, 100.0), h=st.floats(1.0, 6.0),
       kind=st.sampled_from(["step", "continuous"]))
def test_larger_gain_never_worsens_the_nadir(k1, dk, h, kind):
    """With catch-up off and no limit binding, more gain never lowers the nadir."""
    def nadir(k):
        dcc = {"power_mw": 200.0, "pue": 1.2,
               "it": {"k_mw_per_hz": 0.0, "catchup_mw": 0.0},
               "ups": {"k_mw_per_hz": k, "energy_mwh": 1e4, "power_max_mw": 1e4,
                       "soc_min": 0.0, "soc_max": 1.0, "soc_initial": 0.5},
               "control": {"strategy": "ups_only", "deadband_kind": kind}}
        s = make_scenario(grid={"inertia_h_s": h}, datacenter=dcc,
                          simulation={"duration_s": 15.0, "step_s": 0.01})
        return simulate(s).metrics()["nadir_hz"]
    assert nadir(k1 + dk) >= nadir(k1) - 1e-9
