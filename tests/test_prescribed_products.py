"""Product sites (``strategy = "product"``) on the prescribed-frequency kernel, against the
plain-numpy reference integrated by solve_ivp (``simulate_prescribed_reference``).

Tolerance (docs/replay.md, "Product sub-steps"). The kernel integrates each service request
exactly for the held input (checked to 1e-8 MW); what it approximates is the rest of the site
following the request R: the UPS and IT commands of the request at the end of a sub-step are
held over it. A sample is
sub-stepped so that every request moves by at most ε_k = PRODUCT_STEP_FRACTION × C_k per
sub-step, or, when it is not, the request is within ε_k of its target, which bounds its change
over the whole sample by the same ε_k. The allocation splits R into two commands that are
non-decreasing in R and sum to at most R, so together they move by at most ε = Σ ε_k, and a
first-order lag (unit gain, non-windup at fixed limits) never amplifies its input error: the
UPS and IT powers stay within ε of the exact ones, the site draw (cooling without lag:
P_dc = PUE · P_it − P_ups) within PUE · ε. The end of an activation (|R| falls to 1e-6 MW
with no target) is seen at a sample boundary, so for up to one sample δ the kernel already
commands the state-of-energy recharge instead of R: in the window (t_idle − δ, t_idle + δ +
10 τ_ups] the UPS (and site) bound grows by the recharge power. SOC: the UPS power error integrated over
the run, divided by η_dis E.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from dcffr.aggregate.reference import simulate_prescribed_reference
from dcffr.cli import main
from dcffr.kernels.datacenter import O_ACTIVE, O_CMD, O_P_DC, O_P_IT, O_P_UPS, O_SOC
from dcffr.kernels.prescribed import PRODUCT_STEP_FRACTION, product_step_s, rate_limited_lag
from dcffr.prescribed.engine import PrescribedLanes
from dcffr.scenario import scenario_from_dict

DT = 0.1                     # sampling interval of the prescribed profiles [s]
CONTRACTED_MW = 6.0          # beyond the UPS rating (4 MW): the allocation rule matters
PROFILES = ("step", "ramp")


def _site(product_id, allocation):
    return scenario_from_dict({"grid": {"f_nominal_hz": 50.0}, "datacenter": {
        "power_mw": 20.0, "pue": 1.2, "cooling": {"tau_s": 0.0}, "it": {"scheduler": False},
        "ups": {"tau_s": 0.05, "energy_mwh": 2.0, "soc_initial": 0.5, "soc_max": 0.9,
                "power_max_mw": 4.0, "recharge_power_mw": 0.5},
        "control": {"strategy": "product", "allocation": allocation,
                    "service": [{"product": product_id, "contracted_mw": CONTRACTED_MW}]}}}
    ).datacenters[0]


def _profile(kind):
    """Deviation [Hz] held per 0.1 s sample: to -0.5 Hz at 5 s (a step, or a ramp over 9.7 s),
    back to nominal at 35 s; 100 s. (The ramp's samples stay off the products' deadband edges:
    the kernel does not round deviations to 1 nHz as dcffr.products does.)"""
    t = np.arange(1000) * DT
    if kind == "step":
        df = np.where(t >= 5.0, -0.5, 0.0)
    else:
        df = -0.5 * np.clip((t - 5.0) / 9.7, 0.0, 1.0)
    return t, np.where(t < 35.0, df, 0.0)


@pytest.mark.parametrize("allocation", ["ups_first", "it_first", "proportional"])
@pytest.mark.parametrize("product_id", ["gb-dc-lf", "gb-dr-lf", "nordic-ffr-49.6"])
@pytest.mark.parametrize("kind", PROFILES)
def test_product_site_matches_the_reference(product_id, allocation, kind):
    dc = _site(product_id, allocation)
    t, df = _profile(kind)
    hold = np.full(t.size, DT)
    hold[-1] = 0.0
    rec = PrescribedLanes([dc], DT).run(df[None], hold)[:, 0]
    ref = simulate_prescribed_reference(dc, t, df)

    # the request is integrated exactly
    np.testing.assert_allclose(rec[O_CMD], ref["command_mw"], rtol=0, atol=1e-8)
    assert ref["command_mw"].max() > 0.99 * CONTRACTED_MW
    # both resources take part (the UPS alone cannot deliver 6 MW)
    assert (ref["p_ups_mw"].max() > 1.0) and (dc.it_power_mw() - ref["p_it_mw"]).max() > 1.0

    eps = PRODUCT_STEP_FRACTION * CONTRACTED_MW
    ends = t[1:][(ref["active"][:-1] > 0.5) & (ref["active"][1:] < 0.5)]
    assert ends.size >= 1
    window = np.zeros(t.size, dtype=bool)
    for t_end in ends:
        window |= (t > t_end - DT) & (t <= t_end + DT + 10 * dc.ups.tau_s)
    extra = np.where(window, dc.ups.recharge_power_mw, 0.0) + 1e-6
    assert np.all(np.abs(rec[O_P_UPS] - ref["p_ups_mw"]) <= eps + extra)
    assert np.all(np.abs(rec[O_P_IT] - ref["p_it_mw"]) <= eps + 1e-6)
    assert np.all(np.abs(rec[O_P_DC] - ref["p_dc_mw"]) <= dc.pue * eps + extra)
    energy_bound = (eps * t[-1] + dc.ups.recharge_power_mw * (DT + dc.ups.tau_s) * ends.size) / (
        3600.0 * dc.ups.eta_discharge * dc.ups.energy_mwh)
    assert np.all(np.abs(rec[O_SOC] - ref["soc"]) <= energy_bound)
    # the modes agree except at the sample where an activation ends
    assert np.count_nonzero(rec[O_ACTIVE] != ref["active"]) <= ends.size


def test_product_sub_step_is_the_fraction_of_the_fastest_ramp():
    """GB DC (start 0.5 s, full 1 s): T_r = 0.5 s, rate 2 C/s: sub-step 1 % of C / (2 C/s)."""
    dc = _site("gb-dc-lf", "ups_first")
    lanes = PrescribedLanes([dc], 1.0)
    assert product_step_s(lanes.p, 1, 0) == pytest.approx(PRODUCT_STEP_FRACTION * 0.5)


@pytest.mark.parametrize("y, c, up, down, h", [
    (0.0, 5.0, 10.0, 10.0, 0.3),      # linear, then exponential
    (0.0, 5.0, 10.0, 10.0, 0.05),     # linear only
    (4.0, 0.0, 10.0, 1.0, 3.0),       # falling at the slow rate
    (3.0, -2.0, 10.0, 1.0, 2.0),      # falling at the slow rate, then rising past 0 (switch)
    (-1.0, 2.0, 1.0, 10.0, 5.0),      # sign reversal from below
])
def test_rate_limited_lag_is_the_exact_solution(y, c, up, down, h):
    from scipy.integrate import solve_ivp
    inv_tau = 10.0

    def rhs(t, z):
        r = up if abs(c) > abs(z[0]) else down
        return [np.clip((c - z[0]) * inv_tau, -r, r)]
    exact = solve_ivp(rhs, (0.0, h), [y], method="DOP853", rtol=1e-12, atol=1e-14).y[0, -1]
    assert rate_limited_lag(y, c, inv_tau, up, down, h, math.exp(-inv_tau * h)) == \
        pytest.approx(exact, abs=1e-9)


def test_prescribed_grid_runs_a_product_site(tmp_path, capsys):
    """`dcffr run` with [grid] model = "prescribed" and a product site: GB DC-LF at 5 MW on a
    step to -0.5 Hz delivers the full 5 MW (UPS first, within its rating)."""
    path = tmp_path / "p.toml"
    path.write_text(
        '[simulation]\nduration_s = 20.0\nstep_s = 0.01\n'
        '[grid]\nmodel = "prescribed"\nf_nominal_hz = 50.0\n'
        'time_s = [0.0, 5.0, 5.01, 20.0]\nfrequency_hz = [50.0, 50.0, 49.5, 49.5]\n'
        '[datacenter.control]\nstrategy = "product"\n'
        '[[datacenter.control.service]]\nproduct = "gb-dc-lf"\ncontracted_mw = 5.0\n')
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["metrics"]["nadir_hz"] == pytest.approx(49.5)
    ts = pd.read_csv(tmp_path / "out" / "timeseries.csv")
    assert ts["command_mw"].iloc[-1] == pytest.approx(5.0, rel=1e-9)
    support = ts["p_dc_mw"].iloc[0] - ts["p_dc_mw"].iloc[-1]
    # (the battery starts at its SOE target, soc_max = soc_initial = 0.8: no recharge before)
    assert support == pytest.approx(5.0, rel=1e-6)
