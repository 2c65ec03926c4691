"""Aggregate grid against closed-form solutions."""

import numpy as np
import pytest

from dcffr import simulate
from tests.conftest import make_scenario

# A governor that does nothing within 60 s: huge lag, valve pinned at its loading.
NO_GOV = {"kind": "tgov1", "share": 1.0, "loading_pu": 0.8, "droop_pu": 0.05, "t1_s": 1e1,
          "t2_s": 0.0, "t3_s": 1.0, "vmax_pu": 0.8, "vmin_pu": 0.8}


def test_initial_rocof_matches_swing_equation():
    """RoCoF right after a step = dP f0 / (2H), dP in pu of base."""
    s = make_scenario(grid={"base_mw": 5000.0, "inertia_h_s": 5.0, "damping_pu": 0.0,
                            "governor": [NO_GOV]},
                      events=[{"kind": "generation_loss", "time_s": 0.0, "size_mw": 500.0}],
                      simulation={"duration_s": 1.0, "step_s": 0.001})
    r = simulate(s)
    f = r.signals["frequency_hz"][0]
    rocof = (f[10] - f[0]) / 0.01
    assert rocof == pytest.approx(-0.1 * 60.0 / 10.0, rel=1e-9)


def test_damping_only_exponential():
    """With damping only: df(t) = -dP/D (1 - exp(-D t / 2H)) in pu."""
    h, d, dp = 3.0, 2.0, 0.05
    s = make_scenario(grid={"base_mw": 1000.0, "inertia_h_s": h, "damping_pu": d,
                            "f_nominal_hz": 50.0, "governor": [NO_GOV]},
                      events=[{"kind": "load_step", "time_s": 0.0, "size_mw": dp * 1000.0}],
                      simulation={"duration_s": 20.0, "step_s": 0.01})
    r = simulate(s)
    t = r.time_s
    expected = 50.0 * (1.0 - dp / d * (1.0 - np.exp(-d * t / (2 * h))))
    assert np.max(np.abs(r.signals["frequency_hz"][0] - expected)) < 1e-9


@pytest.mark.parametrize("size_pu, nadir_hz", [(0.1, -0.650), (0.2, -1.300)])
def test_anderson_mirheydar_nadir(size_pu, nadir_hz):
    """Reheat SFR nadir against the closed form (field research 4.1 golden values)."""
    h, r_, d, km, fh, tr = 4.0, 0.05, 1.0, 0.95, 0.3, 8.0
    gov = {"kind": "reheat", "share": 1.0, "loading_pu": 0.5, "droop_pu": r_, "t1_s": 0.0,
           "km": km, "fh": fh, "tr_s": tr, "vmax_pu": 10.0, "vmin_pu": -10.0}
    s = make_scenario(grid={"base_mw": 1000.0, "inertia_h_s": h, "damping_pu": d,
                            "governor": [gov]},
                      events=[{"kind": "load_step", "time_s": 0.0, "size_mw": size_pu * 1000.0}],
                      simulation={"duration_s": 30.0, "step_s": 0.001})
    res = simulate(s)
    m = res.metrics()
    # closed form (Anderson & Mirheydar 1990)
    wn = np.sqrt((d * r_ + km) / (2 * h * r_ * tr))
    zeta = (2 * h * r_ + (d * r_ + km * fh) * tr) / (2 * (d * r_ + km)) * wn
    wr = wn * np.sqrt(1 - zeta ** 2)
    tz = np.arctan(wr * tr / (zeta * wn * tr - 1)) / wr
    alpha = np.sqrt((1 - 2 * tr * zeta * wn + tr ** 2 * wn ** 2) / (1 - zeta ** 2))
    nadir_pu = -(r_ * size_pu / (d * r_ + km)) * (1 + np.sqrt(1 - zeta ** 2) * alpha * np.exp(-zeta * wn * tz))
    assert nadir_pu * 60 == pytest.approx(nadir_hz, abs=6e-4)       # golden value, 3 digits
    assert m["nadir_hz"] - 60.0 == pytest.approx(nadir_pu * 60, abs=1e-5)
    assert m["nadir_time_s"] == pytest.approx(tz, abs=2e-3)
    ss = -r_ * size_pu / (d * r_ + km) * 60
    assert m["frequency_final_hz"] - 60.0 == pytest.approx(ss, abs=1e-4)


def test_flat_run_stays_at_nominal(paper_dc):
    s = make_scenario(events=[], datacenter=paper_dc)
    r = simulate(s)
    f = r.signals["frequency_hz"][0]
    assert np.max(np.abs(f - 60.0)) < 1e-12
    assert np.max(np.abs(r.signals["p_dc_mw"][0] - 20.0)) < 1e-12
    assert np.all(r.signals["soc"][0] == 0.8)


def test_rk4_and_trapezoidal_agree(paper_dc):
    a = simulate(make_scenario(datacenter=paper_dc))
    b = simulate(make_scenario(datacenter=paper_dc, simulation={"duration_s": 60.0, "step_s": 0.01,
                                                                "method": "trapezoidal"}))
    assert np.max(np.abs(a.signals["frequency_hz"][0] - b.signals["frequency_hz"][0])) < 2e-4
