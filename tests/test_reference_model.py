"""The compiled kernel (``dcffr.simulate``) against the plain-numpy reference model.

``dcffr.aggregate.reference`` integrates the same equations (docs/model.md §1–2) with
``scipy.integrate.solve_ivp`` (DOP853, rtol 1e-9), locating every deadband crossing and
applying the measurement delay exactly; the kernel steps fixed RK4 at ``h = step_s``. Both are
sampled on the same grid ``k·h`` and the metrics use the same definitions, so what differs is
the kernel's discretisation:

* Where a deadband crossing falls inside a step, the kernel switches the support where its
  RK4 stages see the new side: it evaluates the mode ``|Δf_m| > Δf_th`` at each of the four
  stages, from the stage's state (kernels/datacenter.py ``dc_response``), and weights their
  rates 1/6, 1/3, 1/3, 1/6 at 0, h/2, h/2, h. A switch at ``s`` inside the step reaches
  stages 2–4 (``s ≤ h/2``) or stage 4 alone (``s > h/2``), so the step acts as if the support
  switched at ``h/6`` or ``5h/6``: shifted by ``|s − h/6| ≤ h/3`` or ``|s − 5h/6| ≤ h/3``.
  This holds where the controller input is read at the stage: the grid frequency through an
  ideal meter, with or without the filter (a state). It is up to a whole step ``h`` where the
  kernel holds the input over a step: a measurement delay (the delayed sample, rounded to
  whole steps, held over the step), a sampled meter (its report held), and a Zeno point of
  the deadband, where the frequency comes to rest on the band edge and the reference holds a
  mode ``DWELL_S`` (``ReferenceResult.dwell_hold``) while the kernel switches once per step.
  So the support's shift is at most ``h_shift = h/3``, or ``h`` in those three cases
  (``_shift_steps``; before 2026-12-17 it was ``h`` everywhere). A support ``P(t)`` shifted
  by ``δ ≤ h_shift`` moves at most ``h_shift·TV(P)`` of energy (TV = total variation, from
  the reference trajectory), and energy ``ΔE`` into the rotating mass moves the frequency by
  at most ``f0·ΔE / (2H·base_mw)`` (the governors and the damping only reduce it
  afterwards). Hence:

      frequency (whole trajectory, nadir):  f0 · h_shift · Σ TV(P_dc0 − P_dc) / (2H · base_mw)
      dc_energy_mwh:                        h_shift · TV(P_dc0 − P_dc) / 3600
      ups_energy_mwh:                       h_shift · TV(P_ups) / 3600
      soc_min:                              h_shift · TV(P_ups) / (3600 · η_dis · E_ups)

* RK4's truncation error with ``h/τ ≤ 0.2`` is far smaller: 4.5e-10 Hz on the scenarios
  without any data-center response (measured). A floor of 1e-8 Hz, 1e-9 MWh and 1e-9 SOC
  covers it.

* A data-center trip (docs/datacenter-trip.md) acts at its exact time in both (the kernel's
  trip and return are on the step grid of the shipped cases, its ramp follows the stage
  time), so the support is measured against the connected part's pre-event draw
  ``c(t)·P_dc0``: the trip's own jump is not a support shifted in time.
* A product controller (docs/product-control.md) switches at instants of the same kind, and
  the same ``h_shift·TV(P)`` term covers them. The reference locates each exactly (state events:
  the curve's deadband, knee and full points and a step product's trigger, crossed by the
  measured frequency; the hold and re-arm times, reached by the timer state; the end of an
  activation, where the request falls to 1e-6 MW). The kernel's stages see the curve, the
  trigger, the hold time and the idle level: with RK4's weights (1/6, 1/3, 1/3, 1/6 at 0,
  h/2, h/2, h) a switch at ``s`` inside a step acts as at ``h/6`` (s ≤ h/2) or ``5h/6``
  (s > h/2), i.e. shifted by at most ``h/3`` (``h`` behind a delay or a sampled meter, as
  above). A step product's timer starts with that shift, and the stages see it reach the
  hold time, so its hold end is shifted by at most another ``h/3``: ``(2/3)·h`` (``(4/3)·h``
  behind a delay). The re-arm is on the step grid (the kernel resets the timer after the
  step that reaches it): up to ``h`` on top of the trigger's shift, so where a step product
  can re-arm within the run the shift term is ``(4/3)·h`` (``_shift_steps``;
  no shipped 60-s case: the Nordic FFR re-arms after 1,216 s). The curve sees the deviation
  rounded to 1 nHz in the reference (dcffr.products), not in the kernel: ~1e-9 Hz, a
  shift of nanoseconds.
* A governor valve reaching its limit inside a step: the kernel's stages run past the kink of
  ``P_m(t)`` by at most ``h·|jump of dP_m/dt|`` (the reference locates the kink and reports the
  jump), i.e. ``h²·|jump|`` of energy, ``f0·h²·Σ|jump|/(2H·base_mw)`` of frequency.

Which shipped aggregate scenarios are compared: every case file on the aggregate grid under
``src/dcffr/cases/*/`` (glob), except those in NOT_COMPARED (none), the 1,000-site fleet
``fleets/edge_fleet`` included: the reference integrates its sites as one block of 7,000
states (``DataCenterGroup``), ~35 s and ~1.4 GB peak for the test; the fleet's kernel run is
its own (a batch shares its fleets). ``test_fleet_block_equals_one_data_center_at_a_time``
checks that block path against the one-site path. Measured (2026-12-17 11:22–11:27 UTC, this
file with ``DCFFR_REFERENCE_REPORT=report.csv``, which appends every comparison's figures
to that file: rerun it so to re-measure; load ~2 on 2 cores), max |Δf| over the trajectory
and its share of the bound, then (in brackets) the share of the former bound with
``h_shift = h``: the 24 paper scenarios, max |Δf| 1.0e-5 Hz, ≤ 19 % of the bound (6.5 %);
the 10 illustrative droop / no-service ones 1.9e-5 Hz, ≤ 3.0 % (3.0 %: gb_no_service
9.7e-8 Hz at its valve limit, bound 3.2e-6 Hz from the kink term); the 4 trips 2.4e-5 Hz,
≤ 3.3 % (1.1 %); the 12 product scenarios, curve products (GB DC, FCR-D up) ≤ 6.9e-7 Hz,
< 0.1 %, the step product (Nordic FFR 49.7 Hz, shift (2/3)·h) 1.2e-4–7.2e-4 Hz, 15.7 %
(10.5 %), its tolerance 0.65 % of the largest deviation at 1,500 MW (0.98 %); the whole fleet
1.3e-6 Hz, 0.19 % of its bound (0.06 %), the bound 0.35 % of its 0.197 Hz deviation (1.04 %:
over the 1 % rule below, so the fleet could not be compared before), every site's
dc_energy, ups_energy and soc_min within 3.8 % of its bound; the 10 feature scenarios
≤ 16.3 % (the delay case, h kept; the product site behind a delay, shift (4/3)·h, 7.8 %;
the recharge Zeno point, the only dwell hold, h kept, 1.3 %). Per data center, the
energies and SOC are within 14 % of their bounds (paper scenario b_case2_h4_agc).
The extra scenarios below cover what the shipped ones do not reach (reheat, T1 = 0, two
governor groups, filter + delay, continuous deadband, no-export, SOC floor with a backup
reserve, valve and AGC limits, the IT reduction at its bound, instantaneous cooling, the
recharge policy at a Zeno point of the deadband, over-frequency with charging, a power
profile, two data centers, a product site with low, high and step services behind a filter
and a delay). Each tolerance must also stay below 1 % of the largest frequency
deviation and 5 % of the energy the data center moved, so that a tolerance can never make a
comparison empty.

The reference itself is checked alone, too: flat pre-event start, the swing equation's initial
RoCoF, and the linear transfer-function solution of tests/test_linear_tf.py (< 1e-9 Hz).
"""

from __future__ import annotations

import copy
import csv
import os
import tomllib
from functools import lru_cache
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dcffr import ScenarioError, load_scenario, scenario_from_dict, simulate
from dcffr.aggregate.reference import (Inputs, initial_state, reference_params, rhs,
                                      simulate_reference)

CASE_ROOT = Path(__file__).resolve().parents[1] / "src" / "dcffr" / "cases"
CASES = CASE_ROOT / "paper"
FLOOR_HZ, FLOOR_MWH, FLOOR_SOC = 1e-8, 1e-9, 1e-9
DC_METRICS = ("dc_energy_mwh", "ups_energy_mwh", "soc_min")   # compared per data center
#: shipped aggregate scenarios not compared, and why (docs/model.md, the reference model):
#: none since the reference integrates a fleet's sites as one block (the 1,000-site fleet in
#: ~30 s, DataCenterGroup)
NOT_COMPARED: dict[str, str] = {}


def _aggregate_cases() -> list[str]:
    """Every shipped scenario file on the aggregate grid (``<folder>/<name>`` under
    ``cases``), found by glob: a new case file is compared unless it is in NOT_COMPARED."""
    found = []
    for path in sorted(CASE_ROOT.glob("*/*.toml")):
        data = tomllib.loads(path.read_text())
        if "grid" in data and data["grid"].get("model", "aggregate") == "aggregate":
            found.append(path.relative_to(CASE_ROOT).with_suffix("").as_posix())
    return found


AGGREGATE = _aggregate_cases()
SHIPPED = [c for c in AGGREGATE if c not in NOT_COMPARED]


@lru_cache(maxsize=1)
def _kernel_shipped():
    """The compared shipped aggregate scenarios, and those without a fleet in one batched
    kernel call (a batch shares its fleets: a fleet scenario runs alone)."""
    scenarios = {c: load_scenario(CASE_ROOT / f"{c}.toml") for c in SHIPPED}
    batch = [c for c in SHIPPED if not scenarios[c].fleets]
    return scenarios, batch, simulate([scenarios[c] for c in batch])


def _total_variation(x: np.ndarray) -> float:
    return float(np.sum(np.abs(np.diff(x))))


def _shift_steps(scenario, ref) -> float:
    """Largest shift of the support in steps h (module docstring): 1/3 for a switch the
    kernel's RK4 stages see (the deadband, a product's curve and trigger); 1 where its
    controller input is held over a step (a measurement delay, a sampled meter) or at a Zeno
    point of the deadband (the reference held a mode DWELL_S, ``ref.dwell_hold``: the kernel
    chatters once per step there); a step product adds 1/3 for its hold end, or 1 where its
    timer can reach its re-arm time within the run (the kernel resets it after the step)."""
    duration_s = scenario.simulation.duration_s
    worst = 0.0
    for dc in reference_params(scenario).datacenters:
        held = dc.delay_s > 0.0 or dc.sampled_meter or ref.dwell_hold
        switch = 1.0 if held else 1.0 / 3.0
        worst = max([worst, switch] + [switch + (1.0 if svc.rearm_s < duration_s else 1.0 / 3.0)
                                       for svc in dc.services if svc.step])
    return worst


def _kernel_site_metrics(scenario, kernel, i) -> dict[str, dict]:
    """Per data center name, the kernel's metrics of run i (a fleet's sites have no metrics
    of their own in ``metrics()``: ``BatchResult.sites_table``)."""
    mk = kernel.metrics(i)
    several = len(scenario.datacenters) > 1
    out = {dc.name: {m: mk.get(f"{dc.name}_{m}" if several else m) for m in DC_METRICS}
           for dc in scenario.datacenters}
    for fleet in scenario.fleets:
        for row in kernel.sites_table(fleet.name, i).to_dict("records"):
            out[row["site"]] = row
    return out


def _compare(scenario, kernel, i):
    """Assert the kernel's run i agrees with the reference within the stated bounds."""
    ref = simulate_reference(scenario)
    assert kernel.ok(i), kernel.status[i]
    grid = scenario.grid
    h = scenario.simulation.step_s
    mk, mr = kernel.metrics(i), ref.metrics
    sites = _kernel_site_metrics(scenario, kernel, i)
    several = len(scenario.datacenters) > 1

    def name(dc, signal):
        return f"{dc.name}_{signal}" if several else signal

    # the support against the connected part's pre-event draw c·P_dc0 (c = 1 without a trip:
    # a trip acts at the same instant in both, it is not a support shifted in time)
    support = {dc.name: ref.signals[name(dc, "connected_fraction")] * dc.power_mw
               - ref.signals[name(dc, "p_dc_mw")] for dc in scenario.datacenters}
    tv_net = {dc.name: _total_variation(support[dc.name]) for dc in scenario.datacenters}
    h_shift = h * _shift_steps(scenario, ref)
    # a governor valve reaching (or leaving) its limit inside a step: the kernel's stages
    # overshoot the kink of P_m(t), by at most h·|jump of dP_m/dt|, i.e. h²·|jump| of energy
    kinks_mw_per_s = sum(jump for _, jump in ref.valve_kinks)
    hz_per_mwh = grid.f_nominal_hz / (2.0 * grid.inertia_h_s * grid.base_mw)   # [Hz per MW·s]
    tol_hz = FLOOR_HZ + hz_per_mwh * (h_shift * sum(tv_net.values()) + h * h * kinks_mw_per_s)
    f_kernel = kernel.signals["frequency_hz"][i]
    deviation_hz = np.max(np.abs(ref.signals["frequency_hz"] - grid.f_nominal_hz))
    report = {"scenario": scenario.name, "sites": len(scenario.datacenters),
              "shift_steps": h_shift / h, "dwell_hold": ref.dwell_hold,
              "max_df_hz": float(np.max(np.abs(f_kernel - ref.signals["frequency_hz"]))),
              "tol_hz": tol_hz, "shift_term_hz_per_step": hz_per_mwh * h * sum(tv_net.values()),
              "kink_term_hz": hz_per_mwh * h * h * kinks_mw_per_s,
              "deviation_hz": deviation_hz, "site_metric_share_max": 0.0}
    assert np.max(np.abs(f_kernel - ref.signals["frequency_hz"])) <= tol_hz
    assert mk["nadir_hz"] == pytest.approx(mr["nadir_hz"], abs=tol_hz)
    assert mk["zenith_hz"] == pytest.approx(mr["zenith_hz"], abs=tol_hz)   # a trip's peak
    assert tol_hz < 0.01 * deviation_hz
    for dc in scenario.datacenters:
        tol_net = FLOOR_MWH + h_shift * tv_net[dc.name] / 3600.0
        tv_ups = _total_variation(ref.signals[name(dc, "p_ups_mw")])
        tol_ups = FLOOR_MWH + h_shift * tv_ups / 3600.0
        tol_soc = FLOOR_SOC + h_shift * tv_ups / (3600.0 * dc.ups.eta_discharge
                                                  * dc.ups.energy_mwh)
        for metric, tol in (("dc_energy_mwh", tol_net), ("ups_energy_mwh", tol_ups),
                            ("soc_min", tol_soc)):
            key = name(dc, metric)
            value = sites[dc.name][metric]
            assert value == pytest.approx(mr[key], abs=tol), (key, value, mr[key], tol)
            report["site_metric_share_max"] = max(report["site_metric_share_max"],
                                                  abs(value - mr[key]) / tol)
        # the energy moved (dc_energy_mwh is net of the rebound, ups_energy_mwh of charging)
        moved_mwh = np.sum(np.abs(support[dc.name])) * h / 3600.0
        moved_ups_mwh = np.sum(np.abs(ref.signals[name(dc, "p_ups_mw")])) * h / 3600.0
        assert tol_net < 0.05 * moved_mwh or moved_mwh < 1e-12, (moved_mwh, tol_net)
        assert tol_ups < 0.05 * moved_ups_mwh or moved_ups_mwh < 1e-12, (moved_ups_mwh, tol_ups)
    _report(report)


def _report(row: dict) -> None:
    """With DCFFR_REFERENCE_REPORT=<file.csv>, append the comparison's figures there (how the
    figures of the module docstring are re-measured); else nothing."""
    path = os.environ.get("DCFFR_REFERENCE_REPORT")
    if not path:
        return
    new = not os.path.exists(path)
    with open(path, "a", newline="") as out:
        writer = csv.DictWriter(out, fieldnames=list(row))
        if new:
            writer.writeheader()
        writer.writerow(row)


@pytest.mark.parametrize("case", SHIPPED)
def test_shipped_scenario_matches_reference(case):
    scenarios, batch, kernel = _kernel_shipped()
    if case in batch:
        _compare(scenarios[case], kernel, batch.index(case))
    else:
        _compare(scenarios[case], simulate(scenarios[case]), 0)


def test_every_shipped_aggregate_scenario_is_compared_or_listed():
    """The glob finds the paper, illustrative (droop, no-service and product), trip and fleet
    cases; every entry of NOT_COMPARED is a shipped aggregate case."""
    folders = {c.split("/")[0] for c in SHIPPED}
    assert {"paper", "illustrative", "trip"} <= folders, folders
    strategies = {dc.control.strategy for c in SHIPPED if c.startswith("illustrative/")
                  for dc in load_scenario(CASE_ROOT / f"{c}.toml").datacenters}
    assert "product" in strategies, strategies
    assert set(NOT_COMPARED) <= set(AGGREGATE), set(NOT_COMPARED) - set(AGGREGATE)
    assert len(SHIPPED) + len(NOT_COMPARED) == len(AGGREGATE)


PAPER_DC = {"name": "dc", "power_mw": 20.0, "pue": 1.2,
            "it": {"k_mw_per_hz": 10.0, "tau_s": 0.05},
            "ups": {"k_mw_per_hz": 15.0, "tau_s": 0.1, "energy_mwh": 5.0},
            "control": {"strategy": "coordinated", "deadband_hz": 0.03}}


def _dc(**sections):
    dc = copy.deepcopy(PAPER_DC)
    for key, value in sections.items():
        if isinstance(value, dict):
            dc.setdefault(key, {}).update(value)
        else:
            dc[key] = value
    return dc


def _product_dc(**sections):
    """The paper's site with a product controller (its droop keys removed: refused there)."""
    dc = _dc(**sections)
    del dc["it"]["k_mw_per_hz"], dc["ups"]["k_mw_per_hz"], dc["control"]["deadband_hz"]
    return dc


LOSS = [{"kind": "generation_loss", "time_s": 5.0, "size_mw": 200.0}]
FEATURES = {
    "reheat_t1_zero_two_groups": ({"governor": [
        {"kind": "reheat", "share": 0.6, "t1_s": 0.0, "dt_pu": 0.5},
        {"kind": "tgov1", "share": 0.4, "t1_s": 0.3}]}, LOSS, _dc()),
    "filter_delay_continuous_deadband": ({}, LOSS, _dc(
        measurement={"filter_tau_s": 0.2, "delay_s": 0.25},
        control={"deadband_kind": "continuous"})),
    "no_export": ({}, LOSS, _dc(power_mw=2.0, control={"strategy": "ups_only"}, ups={
        "k_mw_per_hz": 200.0, "allow_export": False, "power_max_mw": 10.0})),
    "soc_floor_backup_reserve": ({}, LOSS, _dc(control={"strategy": "ups_only"}, ups={
        "k_mw_per_hz": 150.0, "energy_mwh": 0.2, "backup_reserve_mwh": 0.1, "soc_taper": 0.02})),
    "valve_and_agc_limits": ({"governor": [{"vmax_pu": 0.82}],
                              "agc": {"ki_per_s": 0.5, "p_max_mw": 50.0}}, LOSS, _dc()),
    "two_losses_it_reduction_at_its_bound": ({}, [
        {"kind": "generation_loss", "time_s": 5.0, "size_mw": 100.0},
        {"kind": "generation_loss", "time_s": 20.0, "size_mw": 400.0}],
        _dc(it={"k_mw_per_hz": 40.0})),
    "recharge_zeno_point_instant_cooling": ({"agc": {}}, LOSS, _dc(cooling={"tau_s": 0.0}, ups={
        "soc_initial": 0.5, "recharge_power_mw": 2.0, "charge_power_max_mw": 1.0})),
    "overfrequency_charging": ({}, [{"kind": "load_step", "time_s": 5.0, "size_mw": -200.0}],
                               _dc(ups={"soc_initial": 0.6, "recharge_target_soc": 0.6})),
    # low and high curve services and a step product behind a filter and a delay, IT first;
    # the loss takes the measured frequency to 49.65 Hz, past the FFR trigger (49.7 Hz), the
    # load drop to 50.46 Hz, into the high service
    "products_three_services_filter_delay": (
        {"f_nominal_hz": 50.0},
        [{"kind": "generation_loss", "time_s": 5.0, "size_mw": 350.0},
         {"kind": "load_step", "time_s": 30.0, "size_mw": -600.0}],
        _product_dc(measurement={"filter_tau_s": 0.1, "delay_s": 0.2}, ups={"soc_initial": 0.6},
                    control={"strategy": "product", "allocation": "it_first", "service": [
                        {"product": "gb-dc-lf", "contracted_mw": 12.0},
                        {"product": "gb-dc-hf", "contracted_mw": 6.0},
                        {"product": "nordic-ffr-49.7", "contracted_mw": 4.0}]})),
    "profile_overfrequency_two_dcs": (
        {"agc": {}},
        [{"kind": "power_profile", "file": "profile.csv", "time_s": 0.0},
         {"kind": "load_step", "time_s": 2.0, "size_mw": 100.0}],
        [_dc(name="east"), _dc(name="west", it={"scheduler": False},
                               control={"strategy": "ups_only"})]),
}


@pytest.mark.parametrize("case", sorted(FEATURES))
def test_feature_scenario_matches_reference(case, tmp_path):
    grid, events, datacenter = FEATURES[case]
    pd.DataFrame({"time_s": [0.0, 10.0, 20.0, 30.0],
                  "power_mw": [0.0, -120.0, 60.0, 0.0]}).to_csv(tmp_path / "profile.csv",
                                                               index=False)
    data = {"simulation": {"duration_s": 60.0, "step_s": 0.01}, "grid": copy.deepcopy(grid),
            "event": copy.deepcopy(events), "datacenter": copy.deepcopy(datacenter)}
    scenario = scenario_from_dict(data, base_dir=tmp_path, name=case)
    _compare(scenario, simulate(scenario), 0)


def test_fleet_block_equals_one_data_center_at_a_time():
    """The reference's vectorised path against its scalar path (DataCenterGroup): a 4-site
    cut of the shipped fleet (same template, draws and seed) is one block of 4; its rates
    equal those of each site on its own, exactly, at a state with every site moved off its
    steady state, active and in band; and the two integrations agree to 1e-12 relative."""
    path = CASE_ROOT / "fleets" / "edge_fleet.toml"
    data = tomllib.loads(path.read_text())
    data["fleet"][0]["count"] = 4
    data["simulation"]["duration_s"] = 20.0             # the loss at 5 s, the sites active
    scenario = scenario_from_dict(data, base_dir=path.parent, name="edge_fleet_4")
    block, single = reference_params(scenario), reference_params(scenario, group=False)
    assert [g.size for g in block.groups] == [4] and [g.size for g in single.groups] == [1] * 4
    assert len(set(block.groups[0].constants.power_mw)) == 4           # drawn per site
    x = initial_state(block)
    rng = np.random.default_rng(1)
    o = 2 + 2 * len(block.governors)                    # the sites' states, 7 each in turn
    for k, scale in ((1, 0.01), (2, 0.01), (3, 0.02), (4, 0.01), (5, 0.005), (6, 1e-6)):
        x[o + k::7] += scale * rng.random(4)            # r_fast, r_sched, p_ups [MW], ...
    x[0] = -2e-4
    for active in (True, False):
        u = Inputs(200.0, (0.0,) * 4, (active,) * 4)
        a, b = rhs(5.0, x, u, block), rhs(5.0, x, u, single)
        assert np.array_equal(a[1:], b[1:])
        assert a[0] == pytest.approx(b[0], rel=1e-14, abs=0.0)   # Σ over the sites: the order
    ref_block, ref_single = simulate_reference(scenario), simulate_reference(scenario, group=False)
    assert ref_block.signals.keys() == ref_single.signals.keys()
    assert ref_block.metrics["edge_1_ups_energy_mwh"] > 0.0            # the band was left
    for name, values in ref_single.signals.items():
        scale = max(np.max(np.abs(values)), 1e-9)
        assert np.max(np.abs(ref_block.signals[name] - values)) <= 1e-12 * scale, name


def test_reference_starts_flat_and_its_initial_rocof_is_the_swing_equation():
    """The reference alone: zero rates in the pre-event state, and at the event
    dω/dt = −ΔP / (2H · base_mw), i.e. RoCoF = −ΔP·f0 / (2H · base_mw) (docs/model.md §1)."""
    from dcffr.aggregate.reference import state_names
    scenario = load_scenario(CASES / "scenario_a_case3_h2_agc.toml")
    params = reference_params(scenario)
    x0 = initial_state(params)
    assert len(state_names(params)) == len(x0)
    n_dc = len(params.datacenters)
    steady = Inputs(0.0, (0.0,) * n_dc, (False,) * n_dc)
    assert np.max(np.abs(rhs(0.0, x0, steady, params))) < 1e-12
    loss = Inputs(200.0, (0.0,) * n_dc, (False,) * n_dc)
    rocof_hz_per_s = rhs(5.0, x0, loss, params)[0] * params.f0_hz
    assert rocof_hz_per_s == pytest.approx(-200.0 * 60.0 / (2.0 * 2.0 * 6100.0), rel=1e-12)


def test_reference_matches_the_linear_transfer_function_solution():
    """The reference alone against scipy.signal.lsim of the linearised model of
    tests/test_linear_tf.py (deadband 0, limits out of reach): exact up to rtol, < 1e-9 Hz."""
    from scipy import signal

    from tests import test_linear_tf as lin
    dc = {"power_mw": 200.0, "pue": lin.PUE,
          "it": {"k_mw_per_hz": lin.K_IT, "tau_s": lin.TAU_IT, "scheduler": False,
                 "catchup_mw": 0.0, "idle_fraction": 0.0, "noncritical_fraction": 1.0,
                 "utilization": 1.0},
          "cooling": {"tau_s": lin.TAU_COOL},
          "ups": {"k_mw_per_hz": lin.K_UPS, "tau_s": lin.TAU_UPS, "energy_mwh": 1e6,
                  "power_max_mw": 1e4, "soc_min": 0.0, "soc_max": 1.0, "soc_initial": 0.5,
                  "recharge_target_soc": 0.5},
          "control": {"strategy": "coordinated", "deadband_hz": 0.0,
                      "deadband_kind": "continuous"}}
    gov = {"kind": "tgov1", "share": 1.0, "loading_pu": 0.8, "droop_pu": lin.R, "t1_s": lin.T1,
           "t2_s": lin.T2, "t3_s": lin.T3, "vmax_pu": 100.0, "vmin_pu": -100.0}
    data = {"simulation": {"duration_s": 30.0, "step_s": 0.01},
            "grid": {"base_mw": lin.BASE, "inertia_h_s": lin.H, "damping_pu": lin.D,
                     "governor": [gov]},
            "event": [{"kind": "generation_loss", "time_s": 0.0, "size_mw": lin.SIZE_MW}],
            "datacenter": dc}
    ref = simulate_reference(scenario_from_dict(data))
    t = ref.time_s
    _, y, _ = signal.lsim(lin.linear_state_space(), np.full_like(t, lin.SIZE_MW), t)
    assert np.max(np.abs(ref.signals["frequency_hz"] - lin.F0 - y)) < 1e-9
    assert np.max(np.abs(y)) > 0.1                       # the event is not trivial
    assert ref.metrics["it_reduction_peak_mw"] > 5.0 and ref.metrics["ups_power_peak_mw"] > 5.0


def test_reference_refuses_the_events_it_does_not_integrate():
    """An event kind the reference has no equations for is refused by name, never dropped
    silently (a network-only kind forced onto a shipped aggregate scenario, past the loader's
    validation)."""
    import dataclasses

    scenario = load_scenario(CASES / "scenario_a_case1_h2.toml")
    assert reference_params(scenario).step_events
    forced = dataclasses.replace(scenario, events=(
        dataclasses.replace(scenario.events[0], kind="generator_trip"),))
    with pytest.raises(ScenarioError, match="event kind = 'generator_trip'"):
        reference_params(forced)


def test_reference_trip_drops_the_tripped_share_and_the_swing_equation_gives_its_rocof():
    """The reference alone on a shipped trip (Virginia: half of 3,000 MW of data centers off
    at 5 s, docs/datacenter-trip.md): from the steady state, the grid draw falls by exactly
    share · P_dc at the trip time, the SOC stays, and dω/dt = +share · P_dc / (2H · base_mw)."""
    from dcffr.aggregate.reference import outputs
    trip = load_scenario(CASE_ROOT / "trip" / "virginia_2024_1500mw.toml")
    params = reference_params(trip)
    x0 = initial_state(params)
    steady = Inputs(0.0, (0.0,), (False,))
    before, after = outputs(5.0 - 1e-6, x0, steady, params), outputs(5.0, x0, steady, params)
    assert before["p_dc_mw"] == 3000.0 and before["connected_fraction"] == 1.0
    assert after["p_dc_mw"] == pytest.approx(1500.0, rel=1e-15)
    assert after["soc"] == before["soc"] and after["connected_fraction"] == 0.5
    rocof_hz_per_s = rhs(5.0, x0, steady, params)[0] * params.f0_hz
    assert rocof_hz_per_s == pytest.approx(1500.0 * 60.0 / (2.0 * 4.0 * 450000.0), rel=1e-12)
