"""Energy requested at the SOC floor but not delivered, for a product site (hand-computed):
a UPS that starts on its floor cannot discharge, and with nothing curtailable the whole
request goes undelivered."""

from __future__ import annotations

import numpy as np
import pytest

from dcffr.io.frequency import frequency_profile
from dcffr.replay.report import summary_document, write_replay_outputs
from dcffr.replay.run import load_site, replay

SITE = """name = "floor"
[datacenter]
name = "dc"
power_mw = 20.0
[datacenter.it]
noncritical_fraction = 0.0
[datacenter.ups]
energy_mwh = 20.0
soc_min = 0.2
soc_initial = 0.2
[datacenter.control]
strategy = "product"
[[datacenter.control.service]]
product = "gb-dc-lf"
contracted_mw = {mw}
"""


def _replay(tmp_path, f_hz, mw=5.0, n=601):
    path = tmp_path / "site.toml"
    path.write_text(SITE.format(mw=mw))
    rec = frequency_profile(np.arange(n, dtype=float), np.full(n, f_hz), nominal_hz=50.0)
    return replay(rec, [load_site(path)]).summaries[0]


def test_request_at_the_floor_is_not_delivered(tmp_path):
    # 49.5 Hz is gb-dc-lf's full-delivery point: the request ramps to 5 MW within its 1 s
    # full-activation time and stays there for the 600 s analysed; the UPS (on its floor)
    # and IT (nothing curtailable) deliver none of it: 5 MW x 600 s = 0.8333 MWh, less at
    # most the ramp's 5 MW x 1 s (6e-3 of it) and the first sample (the request is 0 there)
    s = _replay(tmp_path, 49.5)
    assert s["time_at_soc_floor_s"] == pytest.approx(600.0)
    assert s["energy_discharged_mwh"] == pytest.approx(0.0, abs=1e-9)
    expected = 5.0 * 600.0 / 3600.0
    assert s["energy_not_delivered_at_floor_mwh"] <= expected
    assert s["energy_not_delivered_at_floor_mwh"] == pytest.approx(expected, rel=6e-3)


def test_nothing_requested_nothing_missing(tmp_path):
    # at nominal the product asks for nothing (its state-of-energy management recharges the
    # UPS off the floor after the first sample): no shortfall
    s = _replay(tmp_path, 50.0)
    assert 0.0 < s["time_at_soc_floor_s"] < 600.0
    assert s["energy_not_delivered_at_floor_mwh"] == 0.0


def test_the_floor_shortfall_is_a_reported_failure(tmp_path):
    # the request at the floor is not delivered: soc_floor_failure, stated in report.html
    s = _replay(tmp_path, 49.5)
    assert s["soc_floor_failure"] is True
    path = tmp_path / "site.toml"
    rec = frequency_profile(np.arange(601.0), np.full(601, 49.5), nominal_hz=50.0)
    result = replay(rec, [load_site(path)])
    write_replay_outputs(tmp_path / "out", result, summary_document(result))
    html = (tmp_path / "out" / "report.html").read_text()
    assert (f"<b>FAILURE: <code>{result.lane_names[0]}</code> ran its battery onto the SOC "
            "floor</b>") in html


@pytest.mark.parametrize("f_hz", [50.0, 49.9])
def test_no_failure_without_a_shortfall(tmp_path, f_hz):
    # at nominal the UPS rests at its floor with nothing asked (time there, no failure); a
    # site with its UPS at 0.6 answering 49.9 Hz never reaches its floor
    if f_hz == 50.0:
        s = _replay(tmp_path, f_hz)
        assert s["time_at_soc_floor_s"] > 0
    else:
        path = tmp_path / "site.toml"
        path.write_text(SITE.format(mw=5.0).replace("soc_initial = 0.2", "soc_initial = 0.6"))
        rec = frequency_profile(np.arange(601.0), np.full(601, f_hz), nominal_hz=50.0)
        result = replay(rec, [load_site(path)])
        s = result.summaries[0]
        assert s["time_at_soc_floor_s"] == 0.0 and s["energy_discharged_mwh"] > 0
        write_replay_outputs(tmp_path / "out", result, summary_document(result))
        assert "FAILURE" not in (tmp_path / "out" / "report.html").read_text()
    assert s["soc_floor_failure"] is False
