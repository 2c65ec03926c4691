"""Small-signal loop analysis against closed forms, a hand-built state-space model and the
simulator (0.9x and 1.1x the predicted gain limit must decay and grow)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from dcffr import ScenarioError, simulate
from dcffr.models.grid import AggregateGrid
from dcffr.stability import analyse, loop_model
from dcffr.stability.analysis import gain_limit, phase_margin
from tests.conftest import make_scenario

UPS_ONLY = {"name": "dc", "power_mw": 200.0, "pue": 1.2,
            "it": {"k_mw_per_hz": 0.0},
            "ups": {"k_mw_per_hz": 100.0, "tau_s": 0.1, "energy_mwh": 1000.0,
                    "power_max_mw": 2000.0, "soc_initial": 0.5, "soc_min": 0.0, "soc_max": 1.0},
            "measurement": {"delay_s": 0.3},
            "control": {"strategy": "ups_only", "deadband_hz": 0.0, "deadband_kind": "continuous"}}


def _ups_only(delay_s=0.3, k=100.0, **grid):
    dc = {**UPS_ONLY, "ups": {**UPS_ONLY["ups"], "k_mw_per_hz": k},
          "measurement": {"delay_s": delay_s}}
    return make_scenario(grid=grid or None, datacenter=dc,
                         events=[{"kind": "load_step", "time_s": 1.0, "size_mw": 20.0}])


def test_gain_limit_matches_the_closed_form_of_two_lags_with_delay():
    """Grid without governors, 1/(2Hs + D), and a UPS lag: L = a e^{-sτ}/((1+sT)(1+sτu)).
    The limit is where atan(ωT) + atan(ωτu) + ωτ = π: k = base D/f0 · |1+jωT| |1+jωτu|."""
    s = _ups_only(delay_s=0.25)
    grid = AggregateGrid(inertia_h_s=3.0, damping_pu=1.5, base_mw=5000.0, governor=())
    s = dataclasses.replace(s, grid=grid)
    t_grid, tau_u, tau = 2 * 3.0 / 1.5, 0.1, 0.25
    w = brentq(lambda w: math.atan(w * t_grid) + math.atan(w * tau_u) + w * tau - math.pi,
               1e-3, 100.0)
    k_closed = 5000.0 * 1.5 / 60.0 * math.hypot(1, w * t_grid) * math.hypot(1, w * tau_u)
    res = analyse(s)
    k_tool = dict(res.max_stable_gain)[0.25]
    assert k_tool == pytest.approx(k_closed, rel=1e-4)
    assert res.phase_crossover_rad_s == pytest.approx(w, rel=1e-4)
    assert res.gain_margin == pytest.approx(k_closed / 100.0, rel=1e-4)


def test_pade_eigenvalues_cross_the_axis_at_the_exact_limit():
    s = _ups_only(delay_s=0.3)
    model = loop_model(s)
    k_max, _ = gain_limit(model, 0.3)
    for factor, stable in ((0.98, True), (1.02, False)):
        eig = np.linalg.eigvals(model.closed_loop(pade_order=10, gain_scale=factor * k_max).A)
        assert bool(np.all(eig.real < 0)) is stable, factor


def test_eigenvalues_equal_a_hand_built_state_space_model():
    """TGOV1 with a valve lag, no AGC, UPS only, no filter and no delay: states ω, v, z, p_ups."""
    s = _ups_only(delay_s=0.0, k=40.0)
    g = s.grid
    gov = g.governor[0]
    h, d, base, f0 = g.inertia_h_s, g.damping_pu, g.base_mw, g.f_nominal_hz
    r, t1, t2, t3, dt, km, share = (gov.droop_pu, gov.t1_s, gov.t2_s, gov.t3_s, gov.dt_pu,
                                    gov.km, gov.share)
    k, tau_u = 40.0, 0.1
    a = np.array([
        # ω' = (share (z + T2/T3 (v - z) - Dt ω) + p_ups/base - D ω) / 2H
        [(-share * dt - d) / (2 * h), share * t2 / t3 / (2 * h), share * (1 - t2 / t3) / (2 * h),
         1 / (base * 2 * h)],
        [-km / r / t1, -1 / t1, 0, 0],                  # T1 v' = -(Km/R) ω - v
        [0, 1 / t3, -1 / t3, 0],                        # T3 z' = v - z
        [-k * f0 / tau_u, 0, 0, -1 / tau_u],            # τu p' = -k f0 ω - p
    ])
    expected = np.sort_complex(np.linalg.eigvals(a))
    got = np.sort_complex(analyse(s).eigenvalues)
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-12)


def test_phase_margin_and_delay_margin_are_consistent():
    """Adding the delay margin to the delay puts the loop on the stability limit (a gain
    above the grid's own stiffness, so that |L| crosses 1); a weak loop has no crossover."""
    assert math.isinf(analyse(_ups_only(delay_s=0.1, k=300.0)).delay_margin_s)
    s = _ups_only(delay_s=0.1, k=3000.0)
    res = analyse(s)
    assert res.phase_margin_deg > 0 and res.delay_margin_s > 0
    model = loop_model(s)
    k_at, _ = gain_limit(model, 0.1 + res.delay_margin_s)
    assert k_at == pytest.approx(1.0, rel=2e-3)
    pm, wc, dm = phase_margin(model)
    assert dm == pytest.approx(math.radians(pm) / wc)


def _oscillation(scenario, t_from, t_to):
    res = simulate(scenario)
    t = res.time_s
    f = res.signals["frequency_hz"][0]
    m = (t >= t_from) & (t < t_to)
    return np.abs(np.diff(f[m])).max()


def test_simulator_decays_below_and_grows_above_the_predicted_limit():
    """The simulator holds the delayed input over each step (≈ step/2 more delay), so the
    check is at 0.9x and 1.1x of the limit, where that is far from deciding."""
    delay = 0.3
    k_max = dict(analyse(_ups_only(delay_s=delay)).max_stable_gain)[delay]
    for factor, grows in ((0.9, False), (1.1, True)):
        s = _ups_only(delay_s=delay, k=factor * k_max)
        early, late = _oscillation(s, 5.0, 15.0), _oscillation(s, 45.0, 60.0)
        assert bool(late > early) is grows, (factor, early, late)


def test_bad_input_is_refused_with_the_field():
    with pytest.raises(ScenarioError, match="no data center"):
        analyse(make_scenario())
    s = _ups_only()
    with pytest.raises(ScenarioError, match="pade_order"):
        analyse(s, pade_order=0)
    none = dataclasses.replace(s, datacenters=(dataclasses.replace(
        s.datacenters[0], control=dataclasses.replace(s.datacenters[0].control,
                                                      strategy="none")),))
    with pytest.raises(ScenarioError, match="total droop gain"):
        analyse(none)


def test_cli_writes_outputs_and_json(tmp_path, capsys):
    import json

    from dcffr.cli import main

    case = "src/dcffr/cases/paper/scenario_a_case3_h2.toml"
    assert main(["stability", case, "--out", str(tmp_path / "st"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    for key in ("eigenvalues", "gain_margin", "phase_margin_deg", "delay_margin_s",
                "max_stable_gain"):
        assert key in doc
    assert doc["stable"] and all(re < 0 for re, _ in doc["eigenvalues"])
    delays = [row["delay_s"] for row in doc["max_stable_gain"]]
    assert delays[0] == 0.0 and delays[-1] >= 1.0
    for name in ("stability.json", "max_stable_gain.csv", "gain_vs_delay.png", "bode.png",
                 "nyquist.png"):
        assert (tmp_path / "st" / name).stat().st_size > 0
    assert main(["stability", str(tmp_path / "missing.toml")]) == 2


def _reference_jacobian(scenario, x, eps=1e-7):
    """Central-difference Jacobian of the plain-numpy reference model (dcffr.aggregate.reference)
    with the controller held active and no delay: the independent second path."""
    from dcffr.aggregate import reference as ref

    params = ref.reference_params(scenario)

    def f(state):
        i = 2 + 2 * len(params.governors)
        delayed = []
        for dc in params.datacenters:
            delayed.append(ref.measured_hz(state[i:i + 7], state[0] * params.f0_hz, dc))
            i += 7
        u = ref.Inputs(0.0, tuple(delayed), (True,) * len(params.datacenters))
        return ref.rhs(0.0, state, u, params)

    n = len(x)
    jac = np.zeros((n, n))
    for j in range(n):
        step = np.zeros(n)
        step[j] = eps * max(1.0, abs(x[j]))
        jac[:, j] = (f(x + step) - f(x - step)) / (2 * step[j])
    return jac


@pytest.mark.parametrize("case", ["scenario_a_case2_h2", "scenario_a_case3_h2",
                                  "scenario_b_case3_h4_agc"])
def test_eigenvalues_equal_those_of_the_reference_models_jacobian(case):
    """Paper scenarios: the block model's eigenvalues against the numerical Jacobian of the
    reference rhs, taken inside the active region (a small under-frequency, small IT and UPS
    support, so that no clip or max sits at its kink). States the loop does not see (battery
    energy, backlog, a filter or valve with no time constant, AGC when absent) are left out."""
    from dcffr import load_scenario

    from dcffr.aggregate import reference as ref

    s = load_scenario(f"src/dcffr/cases/paper/{case}.toml")

    params = ref.reference_params(s)
    names = ref.state_names(params)
    x = ref.initial_state(params).astype(float)
    x[0] = -2e-4                                            # Δf = -12 mHz
    for k, name in enumerate(names):
        if name.endswith(("r_fast_mw", "r_sched_mw", "p_ups_mw")):
            x[k] += 0.01                                    # MW, inside every window
    jac = _reference_jacobian(s, x)
    grid = s.grid
    dc = s.datacenters[0]
    keep = []
    for k, name in enumerate(names):
        drop = (name.endswith(("e_batt_mwh", "backlog_mwh"))
                or (name.endswith("f_filt_hz") and dc.measurement.filter_tau_s == 0.0)
                or (name == "p_agc_pu" and grid.agc is None)
                or (name.endswith("_valve_pu")
                    and grid.governor[int(name[3:].split("_")[0])].governor_lag_s() == 0)
                or (name.endswith(("r_fast_mw", "r_sched_mw", "p_cool_mw"))
                    and dc.control.strategy != "coordinated")
                or (name.endswith("r_sched_mw") and not dc.it.scheduler))
        if not drop:
            keep.append(k)
    expected = np.sort_complex(np.linalg.eigvals(jac[np.ix_(keep, keep)]))
    got = np.sort_complex(analyse(s).eigenvalues)
    assert len(got) == len(expected), (names, keep)
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-6)
