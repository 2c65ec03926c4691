"""Money in dcffr replay: contracted-MW levels in one batched pass equal their single replays,
availability revenue on a constant price by hand, bad prices / levels refused (exit 2)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from dcffr.cli import main
from dcffr.io.frequency import frequency_profile
from dcffr.params import ScenarioError
from dcffr.replay.battery import SECONDS_PER_YEAR
from dcffr.replay.money import parse_contracted_mw, scale_first_service
from dcffr.replay.run import load_site, replay
from tests.conftest import product_site_toml


def _trace(n=3000, seed=2):
    rng = np.random.default_rng(seed)
    f = 50.0 + np.cumsum(rng.normal(0.0, 0.004, n))
    f = 50.0 + np.clip(f - 50.0, -0.4, 0.4)
    return np.arange(n, dtype=float), f


def _site(tmp_path, mw):
    path = tmp_path / f"site_{mw:g}.toml"
    path.write_text(product_site_toml(lf_mw=mw))
    return load_site(path)


def test_levels_in_one_batched_pass_equal_single_replays(tmp_path):
    t, f = _trace()
    rec = frequency_profile(t, f, nominal_hz=50.0)
    base = _site(tmp_path, 3.0)
    batched = replay(rec, scale_first_service(base, (2.0, 5.0)))
    for k, mw in enumerate((2.0, 5.0)):
        single = replay(rec, [_site(tmp_path, mw)]).summaries[0]
        got = batched.summaries[k]
        assert got["contracted_mw"] == mw + 1.0
        for key, value in single.items():
            if key in ("site", "site_sha256", "sources"):
                continue
            if isinstance(value, float):
                assert got[key] == pytest.approx(value, rel=1e-12, abs=1e-15), key
            else:
                assert got[key] == value, key
        assert single["delivery_required_time_s"] > 100.0


def test_revenue_on_a_constant_price_by_hand(tmp_path, capsys):
    """A 20 MWh battery at SOC 0.5 holds both services' 15 min at any level here, so the site
    is available all the time: revenue = price x (level + 1 MW) x analysed hours."""
    t, f = _trace()
    trace = tmp_path / "f.csv"
    pd.DataFrame({"time_s": t, "frequency_hz": f}).to_csv(trace, index=False)
    prices = tmp_path / "p.csv"
    prices.write_text("time,price_per_mw_h\n0,12.5\n")
    site = tmp_path / "site.toml"
    site.write_text(product_site_toml())
    out = tmp_path / "out"
    assert main(["replay", str(trace), "--site", str(site), "--out", str(out), "--json",
                 "--prices", str(prices), "--battery-cost", "200", "--currency", "EUR",
                 "--contracted-mw", "1,4"]) == 0
    doc = json.loads(capsys.readouterr().out)
    analysed = t[-1] - t[0]
    for row, mw in zip(doc["variants"], (1.0, 4.0)):
        assert row["availability_time_s"] == pytest.approx(analysed)
        assert row["availability_revenue"] == pytest.approx(12.5 * (mw + 1.0) * analysed / 3600)
        per_year = 12.5 * (mw + 1.0) * SECONDS_PER_YEAR / 3600
        assert row["availability_revenue_per_year"] == pytest.approx(per_year)
        assert row["net_value_per_year"] == pytest.approx(
            per_year - row["battery_wear_cost_per_year"])
        assert row["battery_wear_cost_per_year"] > 0 and row["currency"] == "EUR"
    curve = doc["net_value_curve"]
    assert [r["contracted_mw"] for r in curve] == [1.0, 4.0]
    assert curve[1]["net_value_per_year"] == doc["variants"][1]["net_value_per_year"]
    assert (out / "net_value.png").stat().st_size > 1000
    assert len(pd.read_csv(out / "net_value.csv")) == 2
    worst = pd.read_csv(out / "worst_event.csv")
    assert set(worst["variant"]) == {"s@1MW", "s@4MW"} and (out / "worst_event.png").exists()


def test_iso_prices_are_aligned_to_the_trace_start(tmp_path, capsys):
    """Prices as timestamps: 10 until 00:10 UTC, then 30 (the trace starts at 01:00+01:00)."""
    t, f = _trace(1800)
    trace = tmp_path / "f.csv"
    stamps = pd.Timestamp("2024-01-01T01:00:00+01:00") + pd.to_timedelta(t, unit="s")
    pd.DataFrame({"time": stamps.strftime("%Y-%m-%dT%H:%M:%S%z"), "frequency_hz": f}).to_csv(
        trace, index=False)
    prices = tmp_path / "p.csv"
    prices.write_text("time,price_per_mw_h\n2023-12-31T23:00:00Z,10\n2024-01-01T00:10:00Z,30\n")
    site = tmp_path / "site.toml"
    site.write_text(product_site_toml())
    assert main(["replay", str(trace), "--site", str(site), "--out", str(tmp_path / "o"),
                 "--json", "--prices", str(prices), "--battery-cost", "0", "--currency",
                 "EUR"]) == 0
    row = json.loads(capsys.readouterr().out)
    analysed = t[-1]
    assert row["availability_revenue"] == pytest.approx(
        4.0 * (10 * 600 + 30 * (analysed - 600)) / 3600)


@pytest.mark.parametrize("spec, match", [
    ("0,1", "level 0 MW"), ("a:b:c", "'start:stop:count'"), ("5:1:3", "stop must be greater"),
    ("1:2:0", "count must be a whole number"), ("1,1", "distinct"), ("", "MW levels"),
    ("1:100:65", "at most 64")])
def test_bad_contracted_mw_spec(spec, match):
    with pytest.raises(ScenarioError, match=match):
        parse_contracted_mw(spec)


def test_contracted_mw_spec_forms():
    assert parse_contracted_mw("1,2,5,10") == (1.0, 2.0, 5.0, 10.0)
    assert parse_contracted_mw("1:10:4") == (1.0, 4.0, 7.0, 10.0)
    assert parse_contracted_mw("2.5:2.5:1") == (2.5,)


@pytest.mark.parametrize("prices, extra, match", [
    ("when,price_per_mw_h\n0,1\n", [], "column 'time' missing"),
    ("time,price_per_mw_h\n5,1\n", [], "at or before the trace start"),
    ("time,price_per_mw_h\n0,1\n0,2\n", [], "increase strictly"),
    ("time,price_per_mw_h\n0,abc\n", [], "must be a finite number"),
    ("time,price_per_mw_h\n2024-01-01T00:00:00Z,1\n", [], "no absolute start"),
    ("time,price_per_mw_h\n0,1\n", ["--no-cost"], "needs the battery wear"),
])
def test_bad_prices_exit_2_and_write_nothing(tmp_path, capsys, prices, extra, match):
    t, f = _trace(200)
    trace = tmp_path / "f.csv"
    pd.DataFrame({"time_s": t, "frequency_hz": f}).to_csv(trace, index=False)
    p = tmp_path / "p.csv"
    p.write_text(prices)
    site = tmp_path / "site.toml"
    site.write_text(product_site_toml())
    out = tmp_path / "out"
    cost = [] if extra == ["--no-cost"] else ["--battery-cost", "100"]
    assert main(["replay", str(trace), "--site", str(site), "--out", str(out), "--prices",
                 str(p), "--currency", "EUR"] + cost) == 2
    assert match in capsys.readouterr().err
    assert not out.exists()
