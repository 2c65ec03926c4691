"""The full linear model (deadband and limits off) against scipy.signal, <= 0.1 mHz."""

import numpy as np
from scipy import signal

from dcffr import simulate
from tests.conftest import make_scenario

F0, BASE, H, D = 60.0, 6100.0, 2.0, 0.8
R, T1, T2, T3 = 0.05, 0.5, 1.0, 2.1
K_IT, K_UPS, TAU_IT, TAU_UPS, TAU_COOL, PUE = 100.0, 150.0, 0.05, 0.1, 5.0, 1.2
SIZE_MW = 200.0


def linear_state_space():
    """States [omega, valve, leadlag, r_it, p_ups, dp_cool]; input: extra load [MW]."""
    a = np.zeros((6, 6))
    b = np.zeros((6, 1))
    # swing: 2H w' = (z + T2/T3 (v - z)) - (P + dPdc)/base - D w ;  dPdc = -r + dpc - pups
    a[0, 0] = -D / (2 * H)
    a[0, 1] = (T2 / T3) / (2 * H)
    a[0, 2] = (1 - T2 / T3) / (2 * H)
    a[0, 3] = 1.0 / BASE / (2 * H)
    a[0, 4] = 1.0 / BASE / (2 * H)
    a[0, 5] = -1.0 / BASE / (2 * H)
    b[0, 0] = -1.0 / BASE / (2 * H)
    a[1, 0] = -1.0 / (R * T1)
    a[1, 1] = -1.0 / T1
    a[2, 1] = 1.0 / T3
    a[2, 2] = -1.0 / T3
    a[3, 0] = -K_IT * F0 / TAU_IT
    a[3, 3] = -1.0 / TAU_IT
    a[4, 0] = -K_UPS * F0 / TAU_UPS
    a[4, 4] = -1.0 / TAU_UPS
    a[5, 3] = -(PUE - 1.0) / TAU_COOL
    a[5, 5] = -1.0 / TAU_COOL
    c = np.zeros((1, 6))
    c[0, 0] = F0
    return signal.StateSpace(a, b, c, np.zeros((1, 1)))


def test_linear_model_matches_transfer_function_solution():
    dc = {"power_mw": 200.0, "pue": PUE,
          "it": {"k_mw_per_hz": K_IT, "tau_s": TAU_IT, "scheduler": False, "catchup_mw": 0.0,
                 "idle_fraction": 0.0, "noncritical_fraction": 1.0, "utilization": 1.0},
          "cooling": {"tau_s": TAU_COOL},
          "ups": {"k_mw_per_hz": K_UPS, "tau_s": TAU_UPS, "energy_mwh": 1e6, "power_max_mw": 1e4,
                  "soc_min": 0.0, "soc_max": 1.0, "soc_initial": 0.5, "recharge_target_soc": 0.5},
          "control": {"strategy": "coordinated", "deadband_hz": 0.0, "deadband_kind": "continuous"}}
    gov = {"kind": "tgov1", "share": 1.0, "loading_pu": 0.8, "droop_pu": R, "t1_s": T1,
           "t2_s": T2, "t3_s": T3, "vmax_pu": 100.0, "vmin_pu": -100.0}
    s = make_scenario(grid={"base_mw": BASE, "inertia_h_s": H, "damping_pu": D, "governor": [gov]},
                      events=[{"kind": "generation_loss", "time_s": 0.0, "size_mw": SIZE_MW}],
                      datacenter=dc, simulation={"duration_s": 30.0, "step_s": 0.01})
    res = simulate(s)
    t = res.time_s
    _, y, _ = signal.lsim(linear_state_space(), np.full_like(t, SIZE_MW), t)
    df_model = res.signals["frequency_hz"][0] - F0
    assert np.max(np.abs(df_model - y)) < 1e-4          # 0.1 mHz
    assert np.max(np.abs(y)) > 0.1                     # the event is not trivial
    # the data center really acted: IT reduction and UPS discharge are both present
    assert res.metrics()["it_reduction_peak_mw"] > 5.0
    assert res.metrics()["ups_power_peak_mw"] > 5.0
