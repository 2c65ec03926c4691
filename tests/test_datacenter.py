"""Data-center behaviour: measurement, over-frequency mirror, recharge, reserve, rebound."""

import numpy as np
import pytest
from scipy import signal

from dcffr import simulate
from tests.conftest import make_scenario


def _dc(**sections):
    base = {"power_mw": 20.0, "pue": 1.2, "it": {"k_mw_per_hz": 10.0},
            "ups": {"k_mw_per_hz": 15.0, "energy_mwh": 5.0},
            "control": {"strategy": "coordinated"}}
    for key, value in sections.items():
        if isinstance(value, dict):
            base[key] = {**base.get(key, {}), **value}
        else:
            base[key] = value
    return base


def test_measurement_delay_is_exact():
    s = make_scenario(datacenter=_dc(measurement={"delay_s": 0.25}))
    r = simulate(s)
    raw = r.signals["frequency_hz"][0] - 60.0
    seen = r.signals["f_meas_dev_hz"][0]
    assert np.max(np.abs(seen[25:] - raw[:-25])) < 1e-12 and np.all(seen[:25] == 0.0)
    m0 = simulate(make_scenario(datacenter=_dc())).metrics()
    assert r.metrics()["nadir_hz"] < m0["nadir_hz"]          # a late response helps less


def test_measurement_filter_is_a_first_order_lag():
    tau = 0.2
    r = simulate(make_scenario(datacenter=_dc(measurement={"filter_tau_s": tau})))
    t = r.time_s
    raw = r.signals["frequency_hz"][0] - 60.0
    _, y, _ = signal.lsim(signal.lti([1.0], [tau, 1.0]), raw, t)
    assert np.max(np.abs(r.signals["f_meas_dev_hz"][0] - y)) < 2e-5


def test_over_frequency_mirror_charges_the_ups_and_resumes_deferred_work():
    # under-frequency first (queue builds), then a large load drop drives over-frequency
    events = [{"kind": "load_step", "time_s": 2.0, "size_mw": 200.0},
              {"kind": "load_step", "time_s": 20.0, "size_mw": -600.0}]
    r = simulate(make_scenario(events=events, datacenter=_dc(ups={"soc_initial": 0.5})))
    t, f = r.time_s, r.signals["frequency_hz"][0]
    over = (t > 20.5) & (f > 60.03)
    assert over.any()
    assert np.all(r.signals["p_ups_mw"][0][over][5:] < 0.0)               # charging
    assert r.signals["soc"][0][-1] > r.signals["soc"][0][t <= 20.0][-1]
    assert np.any(r.signals["p_it_mw"][0][over] > 20.0 / 1.2)            # deferred work runs


def test_recharge_only_inside_the_deadband():
    dc = _dc(ups={"soc_initial": 0.6, "recharge_target_soc": 0.8, "recharge_power_mw": 1.0},
             control={"strategy": "ups_only"})
    r = simulate(make_scenario(events=[], datacenter=dc, simulation={"duration_s": 10.0, "step_s": 0.01}))
    p = r.signals["p_ups_mw"][0]
    assert p[-1] == pytest.approx(-1.0, abs=1e-6)                         # lag settles at -1 MW
    assert r.signals["soc"][0][-1] > 0.6
    # during an event outside the band the UPS discharges instead of recharging
    r2 = simulate(make_scenario(datacenter=dc))
    act = r2.signals["active"][0] > 0.5
    assert np.all(r2.signals["p_ups_mw"][0][act][20:] > 0.0)


def test_backup_reserve_is_never_used():
    dc = _dc(ups={"energy_mwh": 0.05, "k_mw_per_hz": 200.0, "backup_reserve_mwh": 0.03,
                  "soc_initial": 0.8}, control={"strategy": "ups_only"})
    r = simulate(make_scenario(datacenter=dc))
    assert r.metrics()["soc_min"] >= 0.6 - 1e-12
    assert r.metrics()["soc_min"] < 0.61                                  # it did reach the floor


def test_deferred_work_is_caught_up_with_a_visible_rebound():
    grid = {"agc": {"ki_per_s": 0.2}}
    dc = _dc(it={"catchup_mw": 1.0})
    r = simulate(make_scenario(grid=grid, datacenter=dc, simulation={"duration_s": 300.0, "step_s": 0.01}))
    backlog = r.signals["backlog_mwh"][0]
    p_it = r.signals["p_it_mw"][0]
    assert backlog.max() > 1e-3
    assert backlog[-1] < 0.02 * backlog.max()                             # queue drained
    assert p_it.max() > 20.0 / 1.2 + 0.5                                  # rebound above nominal
    # the work deferred equals the extra work done later (energy conservation of the queue)
    t = r.time_s
    dp = (20.0 / 1.2) - p_it
    assert np.trapezoid(dp, t) / 3600 == pytest.approx(backlog[-1], abs=2e-5)


def test_no_datacenter_section_means_no_data_center():
    r = simulate(make_scenario())
    m = r.metrics()
    assert m["ups_energy_mwh"] is None and "p_dc_mw" not in r.timeseries().columns
