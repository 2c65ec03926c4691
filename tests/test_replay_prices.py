"""Prices per service (``price_per_mw_h_<product id>`` columns of ``--prices``): each service's
availability revenue with its own price and contracted MW, by hand; the single column keeps its
meaning; bad columns refused, naming the column."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from dcffr.cli import main
from dcffr.replay.battery import SECONDS_PER_YEAR
from dcffr.sweep import run_sweep_file
from tests.conftest import product_site_toml

LF, HF = "price_per_mw_h_gb-dc-lf", "price_per_mw_h_gb-dc-hf"


@pytest.fixture()
def case(tmp_path):
    """A 20 MWh battery at SOC 0.5 holds both services' 15 min: available all the time."""
    rng = np.random.default_rng(2)
    n = 3000
    f = 50.0 + np.clip(np.cumsum(rng.normal(0.0, 0.004, n)), -0.4, 0.4)
    pd.DataFrame({"time_s": np.arange(n, dtype=float), "frequency_hz": f}).to_csv(
        tmp_path / "f.csv", index=False)
    (tmp_path / "site.toml").write_text(product_site_toml())
    return tmp_path, float(n - 1)


def _run(tmp, prices: str, capsys, *extra, code=0):
    (tmp / "p.csv").write_text(prices)
    out = tmp / "out"
    assert main(["replay", str(tmp / "f.csv"), "--site", str(tmp / "site.toml"), "--out",
                 str(out), "--json", "--prices", str(tmp / "p.csv"), "--battery-cost", "200",
                 "--currency", "EUR", *extra]) == code
    captured = capsys.readouterr()
    if code:
        assert not out.exists()
        return captured.err
    return json.loads(captured.out)


def test_each_service_paid_its_own_price_by_hand(case, capsys):
    tmp, analysed = case
    row = _run(tmp, f"time,{LF},{HF}\n0,10,4\n600,30,4\n", capsys)
    assert row["availability_time_s"] == pytest.approx(analysed)
    lf = 3.0 * (10 * 600 + 30 * (analysed - 600)) / 3600      # 3 MW, 10 then 30 per MW h
    hf = 1.0 * 4 * analysed / 3600                            # 1 MW at 4 per MW h
    assert row["availability_revenue_gb-dc-lf"] == pytest.approx(lf, rel=1e-12)
    assert row["availability_revenue_gb-dc-hf"] == pytest.approx(hf, rel=1e-12)
    assert row["availability_revenue"] == pytest.approx(lf + hf, rel=1e-12)
    years = analysed / SECONDS_PER_YEAR
    assert row["availability_revenue_per_year_gb-dc-lf"] == pytest.approx(lf / years, rel=1e-12)
    assert row["availability_revenue_per_year_gb-dc-hf"] == pytest.approx(hf / years, rel=1e-12)
    assert row["net_value_per_year"] == pytest.approx(
        (lf + hf) / years - row["battery_wear_cost_per_year"], rel=1e-12)
    assert row["battery_wear_cost_per_year"] > 0


def test_one_price_for_all_services_keeps_its_meaning(case, capsys):
    """price_per_mw_h pays every service the same price: equal to per-service columns that
    repeat it; the total is price x (sum of the contracted MW) x available hours."""
    tmp, analysed = case
    single = _run(tmp, "time,price_per_mw_h\n0,12.5\n900,7\n", capsys)
    split = _run(tmp, f"time,{HF},{LF}\n0,12.5,12.5\n900,7,7\n", capsys)
    total = 4.0 * (12.5 * 900 + 7 * (analysed - 900)) / 3600
    assert single["availability_revenue"] == pytest.approx(total, rel=1e-12)
    assert single["availability_revenue_gb-dc-lf"] == pytest.approx(0.75 * total, rel=1e-12)
    for key in ("availability_revenue", "availability_revenue_gb-dc-hf",
                "availability_revenue_per_year", "net_value_per_year"):
        assert split[key] == pytest.approx(single[key], rel=1e-12), key


def test_contracted_mw_levels_scale_the_first_services_revenue(case, capsys):
    tmp, analysed = case
    doc = _run(tmp, f"time,{LF},{HF}\n0,10,4\n", capsys, "--contracted-mw", "1,5")
    for row, mw in zip(doc["variants"], (1.0, 5.0)):
        assert row["availability_revenue_gb-dc-lf"] == pytest.approx(
            mw * 10 * analysed / 3600, rel=1e-12)
        assert row["availability_revenue_gb-dc-hf"] == pytest.approx(
            4 * analysed / 3600, rel=1e-12)


@pytest.mark.parametrize("prices, match", [
    (f"time,{LF}\n0,10\n", "column 'price_per_mw_h_gb-dc-hf' missing: a site contracts "
                           "product 'gb-dc-hf'"),
    (f"time,{LF},{HF},price_per_mw_h_nordic-ffr-49.7\n0,1,2,3\n",
     "column 'price_per_mw_h_nordic-ffr-49.7': no site contracts product 'nordic-ffr-49.7' "
     "(contracted products: 'gb-dc-hf', 'gb-dc-lf')"),
    (f"time,price_per_mw_h,{LF}\n0,1,2\n", "column 'price_per_mw_h' and per-service column "
                                           "'price_per_mw_h_gb-dc-lf': give one"),
    (f"time,{LF},{HF}\n0,1,x\n", "price_per_mw_h_gb-dc-hf row 2 = 'x': must be a finite number"),
    ("time,price\n0,1\n", "column 'price_per_mw_h' missing"),
])
def test_bad_service_prices_exit_2_naming_the_column(case, capsys, prices, match):
    tmp, _ = case
    err = _run(tmp, prices, capsys, code=2)
    assert match in err, err


def test_sweep_carries_the_per_service_revenue_and_checks_the_columns_first(case, capsys):
    tmp, analysed = case
    (tmp / "p.csv").write_text(f"time,{LF},{HF}\n0,10,4\n")
    sweep = tmp / "sweep.toml"
    sweep.write_text('site = "site.toml"\n[replay]\ntraces = ["f.csv"]\nprices = "p.csv"\n'
                     'battery_cost = 300.0\ncurrency = "EUR"\n[[axis]]\n'
                     'path = "datacenter.control.service.1.contracted_mw"\nvalues = [1.0, 2.0]\n')
    run_sweep_file(sweep, tmp / "out", progress=False)
    table = pd.read_parquet(tmp / "out" / "metrics.parquet")
    for (_, row), hf_mw in zip(table.iterrows(), (1.0, 2.0)):
        assert row["availability_revenue_gb-dc-lf"] == pytest.approx(3 * 10 * analysed / 3600)
        assert row["availability_revenue_gb-dc-hf"] == pytest.approx(hf_mw * 4 * analysed / 3600)
        assert row["availability_revenue_per_year_gb-dc-hf"] == pytest.approx(
            hf_mw * 4 * SECONDS_PER_YEAR / 3600)
    (tmp / "p.csv").write_text(f"time,{LF}\n0,10\n")
    assert main(["sweep", str(sweep), "--out", str(tmp / "out2")]) == 2
    err = capsys.readouterr().err
    assert "replay.prices on trace 'f'" in err and "'price_per_mw_h_gb-dc-hf' missing" in err
    assert not (tmp / "out2").exists()


def test_sweep_over_the_product_prices_each_variant_with_its_own_column(case):
    """A product axis: each variant contracts another product; one variant per pass (chunk
    size 1) still finds its column, and the columns are checked against all variants."""
    tmp, analysed = case
    (tmp / "p.csv").write_text(f"time,{LF},{HF},price_per_mw_h_gb-dr-hf\n0,10,4,6\n")
    sweep = tmp / "sweep.toml"
    sweep.write_text('site = "site.toml"\n[replay]\ntraces = ["f.csv"]\nprices = "p.csv"\n'
                     'battery_cost = 300.0\ncurrency = "EUR"\n[[axis]]\n'
                     'path = "datacenter.control.service.1.product"\n'
                     'values = ["gb-dc-hf", "gb-dr-hf"]\n')
    run_sweep_file(sweep, tmp / "out", chunk_size=1, progress=False)
    table = pd.read_parquet(tmp / "out" / "metrics.parquet")
    hf, dr = table.iloc[0], table.iloc[1]
    assert hf["availability_revenue_gb-dc-hf"] == pytest.approx(
        4 * hf["availability_time_s"] / 3600)
    assert math.isnan(hf["availability_revenue_gb-dr-hf"])
    assert dr["availability_revenue_gb-dr-hf"] == pytest.approx(
        6 * dr["availability_time_s"] / 3600)
    assert dr["availability_revenue"] == pytest.approx(
        (3 * 10 + 6) * dr["availability_time_s"] / 3600)


def test_report_shows_each_services_revenue(case, capsys):
    """report.html has a row per priced service (over the period and per year), next to the
    total; the cells are summary.json's figures."""
    from test_replay_temperature import report_row

    tmp, analysed = case
    row = _run(tmp, f"time,{LF},{HF}\n0,10,4\n600,30,4\n", capsys)
    out = tmp / "out"
    for pid in ("gb-dc-lf", "gb-dc-hf"):
        for key in (f"availability_revenue_{pid}", f"availability_revenue_per_year_{pid}"):
            assert report_row(out, key) == [f"{row[key]:.0f}"], key
    html = (out / "report.html").read_text()
    keys = [k for k in ("availability_revenue_per_year", "availability_revenue_gb-dc-lf",
                        "availability_revenue_per_year_gb-dc-lf",
                        "availability_revenue_gb-dc-hf", "battery_wear_cost_per_year")]
    positions = [html.index(f'data-key="{k}"') for k in keys]
    assert positions == sorted(positions)
    hf = 1.0 * 4 * analysed / 3600                            # 1 MW at 4 per MW h, by hand
    assert report_row(out, "availability_revenue_gb-dc-hf") == [f"{hf:.0f}"]
