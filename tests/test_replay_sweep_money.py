"""Money in [replay] sweeps: replay.prices / battery_cost / currency put the net-value figures
in the sweep's table, equal to the single replays' (and are checked before anything runs)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from dcffr.io.frequency import read_frequency
from dcffr.io.toml import read_toml
from dcffr.params import ScenarioError
from dcffr.replay.money import add_net_value, read_prices
from dcffr.replay.money import add_wear_cost
from dcffr.replay.run import load_site, replay
from dcffr.sweep import parse_replay_sweep, run_sweep_file
from tests.conftest import product_site_toml

E_VALUES = (10.0, 20.0)
MONEY = 'prices = "prices.csv"\nbattery_cost = 300.0\ncurrency = "EUR"\n'


@pytest.fixture()
def case(tmp_path):
    site = product_site_toml(energy_mwh=E_VALUES[0], lf_mw=4.0, hf_mw=None)
    (tmp_path / "site.toml").write_text(site)
    rng = np.random.default_rng(3)
    n = 2400
    f = 50.0 + np.clip(np.cumsum(rng.normal(0.0, 0.004, n)), -0.4, 0.4)
    pd.DataFrame({"time_s": np.arange(n, dtype=float), "frequency_hz": f}).to_csv(
        tmp_path / "a.csv", index=False)
    pd.DataFrame({"time": [0.0, 1200.0], "price_per_mw_h": [10.0, 20.0]}).to_csv(
        tmp_path / "prices.csv", index=False)
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(f'site = "site.toml"\n[replay]\ntraces = ["a.csv"]\n{MONEY}'
                     f'[[axis]]\npath = "datacenter.ups.energy_mwh"\nvalues = {list(E_VALUES)}\n')
    return tmp_path, sweep


def test_sweep_table_carries_the_single_replays_net_value(case):
    tmp, sweep = case
    summary = run_sweep_file(sweep, tmp / "out", progress=False)
    assert summary["failed"] == 0
    table = pd.read_parquet(tmp / "out" / "metrics.parquet")
    rec = read_frequency(tmp / "a.csv")
    for e, (_, row) in zip(E_VALUES, table.iterrows()):
        path = tmp / f"site_{e:g}.toml"
        path.write_text(product_site_toml(energy_mwh=e, lf_mw=4.0, hf_mw=None))
        result = replay(rec, [load_site(path)], prices=read_prices(tmp / "prices.csv", rec))
        add_wear_cost(result, 300.0, "EUR")
        add_net_value(result.summaries, "EUR")
        s = result.summaries[0]
        assert s["availability_revenue"] > 0.0
        for key in ("availability_revenue", "availability_revenue_per_year",
                    "battery_wear_cost_per_year", "net_value_per_year"):
            assert row[key] == pytest.approx(s[key], rel=1e-12), key
    assert table["battery_wear_cost_per_year"].nunique() == 2


@pytest.mark.parametrize("money, message", [
    ('prices = "prices.csv"\n', "replay.prices: the net value needs the battery wear"),
    ('battery_cost = 300.0\n', "replay.currency"),
    ('battery_cost = -1.0\ncurrency = "EUR"\n', "replay.battery_cost = -1.0"),
    ('prices = "nope.csv"\nbattery_cost = 1.0\ncurrency = "EUR"\n', "no such file"),
])
def test_bad_money_options_refused(case, money, message):
    tmp, sweep = case
    sweep.write_text(sweep.read_text().replace(MONEY, money))
    with pytest.raises(ScenarioError, match=message):
        parse_replay_sweep(read_toml(sweep, "sweep"), sweep)
