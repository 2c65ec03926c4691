"""Battery wear per year (issue #13 §2): the capacity lost over the first year of the fade
projection, so the same periodic service gives the same wear per year from a recording of an
hour, two days or a year; a pure calendar fade against its closed form k·t^p; the projection's
cost independent of how short the period is."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from dcffr.io.frequency import frequency_profile
from dcffr.replay import battery as bat
from dcffr.replay.money import add_wear_cost
from dcffr.replay.run import load_site, replay
from tests.conftest import product_site_toml

DAY = 86400.0
YEAR_DAYS = bat.SECONDS_PER_YEAR / DAY


def _k_cal_lfp(temp_c, soc):
    """BLAST-Lite's LFP calendar rate [1/day^0.526] at constant temperature and SOC, by hand."""
    p = bat._LFP
    tk = temp_c + 273.15
    ua = float(bat._anode_potential_v(np.array(soc)))
    return abs(p["p1"]) * math.exp(p["p2"] / tk) * math.exp(p["p3"] * ua / tk)


@pytest.mark.parametrize("period_s", [3600.0, 2 * DAY, bat.SECONDS_PER_YEAR,
                                      2 * bat.SECONDS_PER_YEAR])
def test_calendar_fade_per_year_is_the_closed_form_first_year(period_s):
    # constant SOC and temperature: loss = k·t_days^0.526 exactly, so the first year's loss is
    # k·365.25^0.526 whatever the recording's length (a longer one: its own first year)
    t = np.append(np.arange(0.0, period_s, 3600.0), period_s)
    r = bat.capacity_fade(t, np.full(t.size, 0.6), 30.0, chemistry="lfp")
    k = _k_cal_lfp(30.0, 0.6)
    assert r["cycle_fade_fraction"][0] == 0.0
    assert r["calendar_fade_fraction"][0] == pytest.approx(k * (period_s / DAY) ** 0.526,
                                                           rel=1e-9)
    assert r["fade_fraction_per_year"][0] == pytest.approx(k * YEAR_DAYS ** 0.526, rel=1e-9)
    if period_s == 3600.0:
        # what the linear scaling of the period's fade (before) would have said: 74x too much
        linear = r["capacity_fade_fraction"][0] * bat.SECONDS_PER_YEAR / period_s
        assert linear / r["fade_fraction_per_year"][0] == pytest.approx(
            (bat.SECONDS_PER_YEAR / period_s) ** (1 - 0.526), rel=1e-9)


@pytest.mark.parametrize("chem", ["lfp", "nmc"])
def test_a_recording_of_a_year_is_its_own_wear_per_year(chem):
    t = np.arange(0.0, bat.SECONDS_PER_YEAR + 1.0, 600.0)
    soc = 0.5 + 0.05 * np.sin(2 * np.pi * t / DAY)
    r = bat.capacity_fade(t, soc, 25.0, chemistry=chem)
    assert r["cycle_fade_fraction"][0] > 0
    assert r["fade_fraction_per_year"][0] == pytest.approx(r["capacity_fade_fraction"][0],
                                                           rel=1e-12)


@pytest.mark.parametrize("chem", ["lfp", "nmc"])
def test_the_same_periodic_service_gives_the_same_wear_per_year(chem):
    # an hourly SOC cycle (swing 0.02, about 0.5 EFC a day) recorded for 1 h, 2 days and a
    # year: the wear per year agrees within 1 % (segments of 1 h vs 1 day and block means
    # differ); the period's fade scaled linearly (before) spread over a factor of about 70
    def record(duration_s):
        t = np.arange(0.0, duration_s + 1.0, 60.0)
        return bat.capacity_fade(t, 0.5 + 0.01 * np.sin(2 * np.pi * t / 3600.0), 25.0,
                                 chemistry=chem)
    runs = {d: record(d) for d in (3600.0, 2 * DAY, bat.SECONDS_PER_YEAR)}
    year = runs[bat.SECONDS_PER_YEAR]["fade_fraction_per_year"][0]
    for d, r in runs.items():
        assert r["fade_fraction_per_year"][0] == pytest.approx(year, rel=1e-2), d
    linear = {d: r["capacity_fade_fraction"][0] * bat.SECONDS_PER_YEAR / d
              for d, r in runs.items()}
    assert linear[3600.0] / linear[bat.SECONDS_PER_YEAR] > 20


def test_end_of_life_within_the_first_year_uses_the_life_up():
    # 2 s of heavy cycling: 80 % is reached within the year, so the wear per year is the 20 %
    # of life used up 1/years_to_80_percent times a year (not a fade beyond 100 %)
    r = bat.capacity_fade(np.arange(3.0), np.array([0.5, 0.49, 0.5]), 25.0, chemistry="lfp")
    years = r["years_to_80_percent"][0]
    assert 0 < years < 1
    assert r["fade_fraction_per_year"][0] == pytest.approx(0.2 / years, rel=1e-12)


@pytest.mark.parametrize("chem", ["lfp", "nmc"])
def test_projection_of_a_two_second_period_is_fast(chem):
    # 3 samples (a 2 s period): the projection repeats it 1.6e9 times over 100 years; whole
    # passes are taken in closed form, so this is milliseconds (it was 100 s per call)
    t, soc = np.arange(3.0), np.full(3, 0.9)
    bat.capacity_fade(t, soc, 45.0, chemistry=chem)
    start = time.process_time()
    r = bat.capacity_fade(t, soc, 45.0, chemistry=chem)
    assert time.process_time() - start < 0.1
    if chem == "lfp":
        k = _k_cal_lfp(45.0, 0.9)
        assert r["years_to_80_percent"][0] == pytest.approx(
            (0.2 / k) ** (1 / 0.526) / YEAR_DAYS, rel=1e-9)


def test_wear_cost_is_the_first_year_loss_of_the_battery(tmp_path):
    # the audit's observation: a product site (2 MW low + 2 MW high, so the SOC stays within
    # 0.48-0.50) replaying an hour and two days of the same periodic frequency. The wear per
    # year is fade_fraction_per_year x energy x price, and the two agree within 2 % (measured
    # 0.4 %); the period's fade scaled linearly (before) differed by about 48^0.47 = 6
    path = tmp_path / "site.toml"
    path.write_text(product_site_toml(lf_mw=2.0, hf_mw=2.0))
    site = load_site(path)
    wear, linear = {}, {}
    for hours in (1, 48):
        t = np.arange(0.0, hours * 3600.0 + 1.0)
        f = 50.0 + 0.3 * np.sin(2 * np.pi * t / 600.0)
        result = replay(frequency_profile(t, f, nominal_hz=50.0), [site])
        add_wear_cost(result, 250.0, "EUR")
        s = result.summaries[0]
        assert s["capacity_lost_kwh"] == pytest.approx(s["capacity_fade_fraction"] * 20_000.0)
        assert s["capacity_lost_per_year_kwh"] == pytest.approx(
            s["fade_fraction_per_year"] * 20_000.0)
        assert s["battery_wear_cost_per_year"] == pytest.approx(
            s["capacity_lost_per_year_kwh"] * 250.0)
        wear[hours] = s["battery_wear_cost_per_year"]
        linear[hours] = s["capacity_lost_kwh"] * bat.SECONDS_PER_YEAR / s["analysed_time_s"]
    assert wear[1] == pytest.approx(wear[48], rel=0.02)
    assert linear[1] / linear[48] > 4
