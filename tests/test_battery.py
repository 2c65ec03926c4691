"""UPS battery over a replayed period: energy, rainflow, capacity fade (dcffr.replay.battery)."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import rainflow

from dcffr.models.datacenter import UpsParams
from dcffr.params import ScenarioError
from dcffr.replay import battery as bat

DAY = 86400.0


def _soc_from_power(p_mw, dt_s, soc0, energy_mwh, eta_dis, eta_ch):
    """Independent step-by-step integration of the simulator's battery model (held power)."""
    soc = [soc0]
    for p, dt in zip(p_mw[:-1], dt_s[:-1]):
        cell_mw = p / eta_dis if p > 0 else p * eta_ch
        soc.append(soc[-1] - cell_mw * dt / 3600.0 / energy_mwh)
    return np.array(soc)


# --- energy throughput ------------------------------------------------------------------------

def test_energy_and_efc_by_hand():
    # 1 h steps: discharge 2 MW, rest, charge 1 MW, discharge 1 MW; the last sample holds 0 s
    t = np.array([0.0, 3600.0, 7200.0, 10800.0, 14400.0])
    p = np.array([2.0, 0.0, -1.0, 1.0, 5.0])
    soc = np.full(5, 0.5)
    r = bat.energy_throughput(p, bat.hold_intervals_s(t), soc, energy_mwh=10.0, soc_max=0.8,
                              soc_floor=0.2, eta_discharge=0.95, eta_charge=0.9)
    assert r["energy_discharged_mwh"][0] == pytest.approx(3.0)
    assert r["energy_charged_mwh"][0] == pytest.approx(1.0)
    assert r["cell_energy_discharged_mwh"][0] == pytest.approx(3.0 / 0.95)
    assert r["cell_energy_charged_mwh"][0] == pytest.approx(0.9)
    assert r["usable_capacity_mwh"][0] == pytest.approx(6.0)
    assert r["equivalent_full_cycles"][0] == pytest.approx(3.0 / 0.95 / 6.0)
    assert r["equivalent_full_cycles_nominal"][0] == pytest.approx(3.0 / 0.95 / 10.0)
    assert r["time_at_soc_floor_s"][0] == 0.0


def test_energy_conservation_with_efficiencies():
    rng = np.random.default_rng(3)
    n = 5000
    t = np.cumsum(rng.uniform(0.1, 2.0, n))
    p = rng.normal(0.0, 2.0, n)
    dt = bat.hold_intervals_s(t)
    e, eta_dis, eta_ch = 5.0, 0.95, 0.9
    soc = _soc_from_power(p, dt, 0.6, e, eta_dis, eta_ch)
    r = bat.energy_throughput(p, dt, soc, energy_mwh=e, soc_max=0.8, soc_floor=0.2,
                              eta_discharge=eta_dis, eta_charge=eta_ch)
    stored = (soc[-1] - soc[0]) * e
    balance = r["energy_charged_mwh"][0] * eta_ch - r["energy_discharged_mwh"][0] / eta_dis
    assert stored == pytest.approx(balance, rel=1e-9, abs=1e-12)
    assert stored == pytest.approx(r["cell_energy_charged_mwh"][0]
                                   - r["cell_energy_discharged_mwh"][0], rel=1e-9, abs=1e-12)


def test_time_and_energy_not_delivered_at_floor():
    # 10 s steps; the floor is the backup reserve (0.3) above soc_min (0.2)
    ups = UpsParams(energy_mwh=10.0, soc_min=0.2, backup_reserve_mwh=3.0)
    floor = ups.soc_floor()
    t = np.arange(6) * 10.0
    soc = np.array([0.35, 0.31, floor, floor, floor, 0.32])
    delivered = np.array([1.0, 1.0, 0.0, 0.5, 0.0, -1.0])
    requested = np.array([1.0, 1.0, 2.0, 2.0, 0.0, -1.0])
    r = bat.energy_throughput(delivered, bat.hold_intervals_s(t), soc, energy_mwh=10.0,
                              soc_max=0.8, soc_floor=floor, eta_discharge=0.95, eta_charge=0.9,
                              requested_ups_mw=requested)
    assert r["time_at_soc_floor_s"][0] == pytest.approx(30.0)
    assert r["energy_not_delivered_at_floor_mwh"][0] == pytest.approx((2.0 + 1.5) * 10 / 3600)


def test_gaps_are_left_out():
    t = np.array([0.0, 1.0, 2.0, 100.0, 101.0])
    dt = bat.hold_intervals_s(t, max_interval_s=2.0)
    np.testing.assert_array_equal(dt, [1.0, 1.0, 0.0, 1.0, 0.0])


def test_energy_batched_equals_single():
    rng = np.random.default_rng(4)
    p = rng.normal(size=(3, 200))
    soc = np.clip(0.5 + 0.01 * np.cumsum(p, axis=1), 0, 1)
    dt = np.full(200, 1.0)
    e = np.array([1.0, 2.0, 5.0])
    both = bat.energy_throughput(p, dt, soc, energy_mwh=e, soc_max=0.8, soc_floor=0.45,
                                 eta_discharge=0.95, eta_charge=0.9)
    for v in range(3):
        one = bat.energy_throughput(p[v], dt, soc[v], energy_mwh=e[v], soc_max=0.8,
                                    soc_floor=0.45, eta_discharge=0.95, eta_charge=0.9)
        for k in one:
            assert both[k][v] == pytest.approx(one[k][0], rel=1e-12)


# --- rainflow ---------------------------------------------------------------------------------

# ASTM E1049-85 (2011) Fig. 6 example; by hand with the three-point rule: half cycles of range
# 3 (-2→1) and 4 (1→-3); full cycle 4 (-1→3); half 8 (-3→5); residue halves 9, 8, 6
ASTM = [-2.0, 1.0, -3.0, 5.0, -1.0, 3.0, -4.0, 4.0, -2.0]
ASTM_COUNTS = {3.0: 0.5, 4.0: 1.5, 6.0: 0.5, 8.0: 1.0, 9.0: 0.5}


def test_rainflow_astm_example_on_dense_soc():
    # the example as SOC (0.5 + 0.05 x), densified with ramps and plateaus between reversals
    soc = np.concatenate([np.linspace(a, b, 7)[:-1].tolist() + [b] * 3
                          for a, b in zip(ASTM[:-1], ASTM[1:])]) * 0.05 + 0.5
    c = bat.rainflow_cycles(soc)
    got = {}
    for depth, count in zip(np.round(c[:, 0] / 0.05, 9), c[:, 2]):
        got[depth] = got.get(depth, 0.0) + count
    assert got == ASTM_COUNTS
    hist = bat.dod_histogram(soc, bin_edges=[0.0, 0.175, 0.225, 0.35, 0.425, 0.5])
    np.testing.assert_allclose(hist, [[0.5, 1.5, 0.5, 1.0, 0.5]])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_turning_points_give_the_same_cycles_as_the_full_series(seed):
    rng = np.random.default_rng(seed)
    soc = 0.5 + np.round(np.cumsum(rng.normal(size=20000)), 0) / 500     # plateaus included
    soc[:5] = soc[0]
    soc[-7:] = soc[-1]
    full = np.array(list(rainflow.extract_cycles(soc)))
    np.testing.assert_array_equal(bat.rainflow_cycles(soc), full)


def test_turning_points_of_monotonic_and_flat_series():
    np.testing.assert_array_equal(bat.turning_points(np.linspace(0.2, 0.8, 50)), [0, 49])
    np.testing.assert_array_equal(bat.turning_points(np.full(10, 0.5)), [0, 9])
    assert bat.rainflow_cycles(np.full(10, 0.5)).shape == (1, 5)     # one zero-range half cycle


# --- capacity fade ----------------------------------------------------------------------------

def _k_cal_lfp(temp_c, soc):
    p = bat._LFP
    tk = temp_c + 273.15
    ua = bat._anode_potential_v(np.array(soc))
    return abs(p["p1"]) * math.exp(p["p2"] / tk) * math.exp(p["p3"] * float(ua) / tk)


def test_constant_soc_is_calendar_ageing_only_and_grows_with_temperature():
    t = np.arange(0.0, 30 * DAY + 1, 600.0)
    soc = np.full(t.size, 0.5)
    fades = []
    for temp in (15.0, 25.0, 35.0):
        for chem in ("lfp", "nmc"):
            r = bat.capacity_fade(t, soc, temp, chemistry=chem)
            assert r["cycle_fade_fraction"][0] == 0.0
            assert r["capacity_fade_fraction"][0] == r["calendar_fade_fraction"][0] > 0
            if chem == "lfp":          # closed form k_cal t^0.526 of the fitted model
                assert r["calendar_fade_fraction"][0] == pytest.approx(
                    _k_cal_lfp(temp, 0.5) * 30**0.526, rel=1e-9)
            fades.append(r["calendar_fade_fraction"][0])
    lfp, nmc = fades[0::2], fades[1::2]
    assert lfp[0] < lfp[1] < lfp[2] and nmc[0] < nmc[1] < nmc[2]


def test_temperature_series_equals_constant():
    t = np.arange(0.0, 3 * DAY + 1, 60.0)
    soc = 0.6 + 0.05 * np.sin(t / 3000)
    const = bat.capacity_fade(t, soc, 30.0, chemistry="lfp")
    series = bat.capacity_fade(t, soc, np.full(t.size, 30.0), chemistry="lfp")
    assert series["capacity_fade_fraction"][0] == pytest.approx(const["capacity_fade_fraction"][0],
                                                                rel=1e-12)


@pytest.mark.parametrize("chem", ["lfp", "nmc"])
def test_more_cycling_more_fade(chem):
    t = np.arange(0.0, 10 * DAY + 1, 30.0)
    cycle = []
    for amplitude in (0.0, 0.02, 0.05, 0.1, 0.2):
        soc = 0.5 + amplitude * np.sin(2 * np.pi * t / 7200)
        cycle.append(bat.capacity_fade(t, soc, 25.0, chemistry=chem)["cycle_fade_fraction"][0])
    assert cycle[0] == 0.0
    assert all(a < b for a, b in zip(cycle, cycle[1:])), cycle
    # same swing, twice as many cycles
    soc_slow = 0.5 + 0.1 * np.sin(2 * np.pi * t / 14400)
    slow = bat.capacity_fade(t, soc_slow, 25.0, chemistry=chem)["cycle_fade_fraction"][0]
    assert slow < cycle[3]


def test_years_to_80_percent_calendar_closed_form():
    t = np.arange(0.0, DAY + 1, 600.0)
    r = bat.capacity_fade(t, np.full(t.size, 0.9), 45.0, chemistry="lfp")
    days = (0.2 / _k_cal_lfp(45.0, 0.9)) ** (1 / 0.526)
    assert 5 < days / 365.25 < 100
    assert r["years_to_80_percent"][0] == pytest.approx(days * DAY / bat.SECONDS_PER_YEAR,
                                                        rel=1e-6)


@pytest.mark.parametrize("chem", ["lfp", "nmc"])
def test_years_to_80_percent_matches_the_repeated_trace(chem):
    # the projection from one day equals the fade of the day actually repeated
    t_day = np.arange(0.0, DAY, 900.0)
    soc_day = 0.55 + 0.15 * np.sin(2 * np.pi * t_day / DAY * 2)   # < 1 EFC a day: daily segments
    t1 = np.append(t_day, DAY)
    soc1 = np.append(soc_day, soc_day[0])
    years = bat.capacity_fade(t1, soc1, 35.0, chemistry=chem)["years_to_80_percent"][0]
    assert 2 < years < 60
    days = years * bat.SECONDS_PER_YEAR / DAY
    fade = []
    for n_days in (math.floor(days), math.ceil(days)):
        t = (np.arange(n_days)[:, None] * DAY + t_day).ravel()
        soc = np.tile(soc_day, n_days)
        t, soc = np.append(t, n_days * DAY), np.append(soc, soc_day[0])
        fade.append(bat.capacity_fade(t, soc, 35.0, chemistry=chem,
                                      max_years=1.0)["capacity_fade_fraction"][0])
    assert fade[0] < 0.2 <= fade[1] + 1e-12


def test_capacity_fade_batched_equals_single():
    t = np.arange(0.0, 2 * DAY + 1, 60.0)
    soc = np.stack([0.5 + a * np.sin(t / 2000) for a in (0.01, 0.1)])
    both = bat.capacity_fade(t, soc, 25.0)
    for v in range(2):
        one = bat.capacity_fade(t, soc[v], 25.0)
        for k in one:
            assert both[k][v] == one[k][0]


def _blast_cell(name, monkeypatch):
    models = pytest.importorskip("blast.models")
    # blast-lite 1.1.1 calls np.trapz (removed in numpy 2); np.trapezoid is the same function
    monkeypatch.setattr(np, "trapz", np.trapezoid, raising=False)
    return getattr(models, name)()


def _run_blast(cell, t, soc, temp):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cell.simulate_battery_life({"Time_s": t, "SOC": soc,
                                    "Temperature_C": np.full(t.size, temp)})
    return 1 - cell.outputs["q_t"][-1], 1 - cell.outputs["q_EFC"][-1]


@pytest.mark.parametrize("chem", ["lfp", "nmc"])
@pytest.mark.parametrize("temp", [15.0, 25.0, 40.0])
def test_one_segment_equals_blast_lite(chem, temp, monkeypatch):
    """Peer: NREL's blast-lite package. Over one segment (< 1 EFC, ≤ 1 day) both take one
    exact power-law step, so the stressor → rate equations are compared directly."""
    cell = _blast_cell(bat.CELL_MODELS[chem].blast_class, monkeypatch)
    t = np.arange(0.0, DAY + 1, 10.0)
    soc = 0.6 + 0.1 * np.sin(2 * np.pi * t / 20000)
    cal, cyc = _run_blast(cell, t, soc, temp)
    r = bat.capacity_fade(t, soc, temp, chemistry=chem)
    assert r["segments"][0] == 1
    assert r["calendar_fade_fraction"][0] == pytest.approx(cal, rel=1e-5)
    assert r["cycle_fade_fraction"][0] == pytest.approx(cyc, rel=1e-4)   # C-rate quadrature


@pytest.mark.parametrize("chem", ["lfp", "nmc"])
def test_many_segments_close_to_blast_lite(chem, monkeypatch):
    """Over many segments blast-lite advances the states with an explicit Euler step of the
    equivalent-time rule, which over-predicts a concave power law (2 % after 20 equal steps);
    this implementation takes the exact step, so it is slightly below."""
    cell = _blast_cell(bat.CELL_MODELS[chem].blast_class, monkeypatch)
    t = np.arange(0.0, 20 * DAY + 1, 60.0)
    soc = 0.6 + 0.1 * np.sin(2 * np.pi * t / 5400) * (0.5 + 0.5 * np.sin(2 * np.pi * t / 3 / DAY))
    cal, cyc = _run_blast(cell, t, soc, 25.0)
    r = bat.capacity_fade(t, soc, 25.0, chemistry=chem)
    for ours, theirs in ((r["calendar_fade_fraction"][0], cal), (r["cycle_fade_fraction"][0], cyc)):
        assert 0.9 * theirs < ours < theirs


# --- summary and input errors -----------------------------------------------------------------

def test_summary_is_flat_with_units():
    ups = UpsParams(energy_mwh=2.0, soc_initial=0.7)
    t = np.arange(0.0, DAY + 1, 10.0)
    p = 0.5 * np.sin(2 * np.pi * t / 3600)
    dt = bat.hold_intervals_s(t)
    soc = _soc_from_power(p, dt, 0.7, 2.0, ups.eta_discharge, ups.eta_charge)
    (row,) = bat.battery_summary(t, p, soc, ups, temperature_c=25.0, chemistry="nmc")
    for key in ("energy_discharged_mwh", "energy_charged_mwh", "equivalent_full_cycles",
                "time_at_soc_floor_s", "soc_min", "capacity_fade_fraction", "years_to_80_percent",
                "rainflow_cycle_counts", "energy_not_delivered_at_floor_mwh"):
        assert key in row
    assert all(isinstance(v, (int, float, str, list)) or v is None for v in row.values())
    assert row["soc_min"] == pytest.approx(soc.min())
    assert sum(row["rainflow_cycle_counts"]) == pytest.approx(row["rainflow_cycles"])
    assert row["energy_discharged_mwh"] == pytest.approx(0.5 / math.pi * 24, rel=1e-3)


def test_chunked_tally_equals_one_pass():
    """The replay streams its trace: any chunking gives the figures of one pass."""
    rng = np.random.default_rng(7)
    n = 3 * 8640
    t = np.arange(n) * 10.0
    p = np.stack([3 * np.sin(t / 900) + 0.3 * rng.normal(size=n), 0.5 * np.sin(t / 4000)])
    ups = [UpsParams(energy_mwh=2.0), UpsParams(energy_mwh=1.0, backup_reserve_mwh=0.45)]
    dt = bat.hold_intervals_s(t)
    soc = 0.5 + 0.25 * np.cos(t / 900) + 0.01 * rng.normal(size=(2, n))
    soc = np.maximum(soc, [[u.soc_floor()] for u in ups])
    temp = 25.0 + 5.0 * np.sin(t / 20000)
    whole = bat.battery_summary(t, p, soc, ups, temperature_c=temp)
    assert whole[1]["time_at_soc_floor_s"] > 0
    tally = bat.BatteryTally(ups)
    cuts = np.sort(rng.choice(np.arange(1, n), 9, replace=False))
    for i, chunk in enumerate(np.split(np.arange(n), cuts)):
        tally.add(p[:, chunk], soc[:, chunk], dt[chunk], temperature_c=temp[chunk])
        if i == 4:
            tally.summary()                      # a look half-way does not end the stream
    for one, many in zip(whole, tally.summary()):
        assert one.keys() == many.keys()
        assert one["segments"] == many["segments"] > 10          # 1-EFC segments
        for k, v in one.items():
            if isinstance(v, float):
                assert many[k] == pytest.approx(v, rel=1e-9, abs=1e-15), k
            else:
                assert many[k] == v, k


def test_summary_leaves_gaps_out_of_ageing():
    # two days of cycling with a 10-day gap between them (held 0 s) age as two days
    t_day = np.arange(0.0, DAY, 60.0)
    soc_day = 0.6 + 0.1 * np.sin(2 * np.pi * t_day / 7200)
    t = np.concatenate([t_day, t_day + 11 * DAY])
    soc = np.tile(soc_day, 2)
    p = np.zeros(t.size)
    dt = bat.hold_intervals_s(t, max_interval_s=120.0)
    assert dt.sum() == pytest.approx(2 * DAY - 120.0)
    (row,) = bat.battery_summary(t, p, soc, UpsParams(), interval_s=dt)
    t_held = np.concatenate([t_day, t_day + DAY - 60.0])
    ref = bat.capacity_fade(t_held, soc, 25.0)
    assert row["capacity_fade_fraction"] == pytest.approx(ref["capacity_fade_fraction"][0],
                                                          rel=1e-12)


@pytest.mark.parametrize("call, field", [
    (lambda: bat.capacity_fade([0, 1], [0.5, 0.5], chemistry="lead"), "chemistry"),
    (lambda: bat.capacity_fade([0, 1], [0.5, 1.5]), "soc"),
    (lambda: bat.capacity_fade([0, 1, 0.5], [0.5, 0.5, 0.5]), "time_s"),
    (lambda: bat.capacity_fade([0, 1], [0.5, 0.5], 120.0), "temperature_c"),
    (lambda: bat.capacity_fade([0, 1], [0.5, np.nan]), "soc"),
    (lambda: bat.energy_throughput([1, 2], [1, 0], [0.5], energy_mwh=1, soc_max=0.8,
                                   soc_floor=0.2, eta_discharge=0.9, eta_charge=0.9), "soc"),
    (lambda: bat.energy_throughput([1, 2], [1, 0], [0.5, 0.5], energy_mwh=0, soc_max=0.8,
                                   soc_floor=0.2, eta_discharge=0.9, eta_charge=0.9),
     "energy_mwh"),
    (lambda: bat.energy_throughput([1, 2], [1, 0], [0.5, 0.5], energy_mwh=1, soc_max=0.2,
                                   soc_floor=0.2, eta_discharge=0.9, eta_charge=0.9), "soc_max"),
])
def test_bad_input_names_the_field(call, field):
    with pytest.raises(ScenarioError, match=field):
        call()


@pytest.mark.parametrize("seed", range(4))
def test_streamed_rainflow_equals_the_whole_series_count(seed):
    """CyclingStream's rainflow count (the replay's chunked count) gives dod_histogram's counts
    exactly for any chunking, plateaus, a constant series, a single sample and empty chunks
    included."""
    rng = np.random.default_rng(seed)
    for trial in range(60):
        n = int(rng.integers(1, 400))
        kind = trial % 4
        if kind == 0:
            x = 0.5 + np.cumsum(rng.normal(0, 0.01, n))
        elif kind == 1:
            x = 0.5 + np.round(np.cumsum(rng.normal(0, 0.01, n)), 2)       # plateaus
        elif kind == 2:
            x = np.full(n, 0.5)
        else:
            x = 0.5 + 0.3 * np.sin(np.arange(n) * rng.uniform(0.01, 2)) * np.linspace(0, 1, n)
        edges = bat.DOD_BIN_EDGES if trial % 2 else (0.0, 0.005, 0.01, 0.03, 0.2)
        stream = bat.CyclingStream(bat.CELL_MODELS["lfp"], bin_edges=edges)
        for part in np.split(x, np.sort(rng.integers(0, n + 1, int(rng.integers(0, 6))))):
            stream.add(np.ascontiguousarray(part), np.ones(part.size), np.array([25.0]))
            stream.histogram()                       # a look in between changes nothing
        np.testing.assert_array_equal(stream.histogram(), bat.dod_histogram(x, edges)[0])
