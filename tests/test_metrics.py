"""Streaming kernel metrics equal straightforward numpy computations on the trajectories."""

import numpy as np
import pytest

from dcffr import simulate
from tests.conftest import make_scenario


@pytest.mark.parametrize("agc", [False, True])
def test_kernel_metrics_match_numpy_on_trajectories(paper_dc, agc):
    grid = {"agc": {"ki_per_s": 0.1}} if agc else {}
    r = simulate(make_scenario(grid=grid, datacenter=paper_dc))
    m = r.metrics()
    t = r.time_s
    f = r.signals["frequency_hz"][0]
    win = t >= 5.0 - 1e-9
    assert m["nadir_hz"] == pytest.approx(f[win].min(), abs=1e-12)
    assert m["nadir_time_s"] == pytest.approx(t[win][np.argmin(f[win])] - 5.0, abs=1e-9)
    assert m["zenith_hz"] == pytest.approx(f[win].max(), abs=1e-12)
    lag = 10
    assert m["rocof_max_hz_per_s"] == pytest.approx(np.max(np.abs(f[lag:] - f[:-lag])) / 0.1, rel=1e-9)
    assert m["frequency_final_hz"] == f[-1]
    out = np.abs(f - 60.0) > 0.02
    if out[-1]:
        assert m["recovery_time_s"] is None
    else:
        last = np.nonzero(out & win)[0].max()
        assert m["recovery_time_s"] == pytest.approx(t[last + 1] - 5.0, abs=1e-9)
    p_dc, p_ups = r.signals["p_dc_mw"][0], r.signals["p_ups_mw"][0]
    assert m["dc_energy_mwh"] == pytest.approx(np.trapezoid(20.0 - p_dc[win], t[win]) / 3600, rel=1e-9)
    assert m["ups_energy_mwh"] == pytest.approx(
        np.trapezoid(np.maximum(p_ups[win], 0), t[win]) / 3600, rel=1e-9)
    assert m["ups_power_peak_mw"] == pytest.approx(p_ups[win].max())
    act = (r.signals["active"][0] > 0.5) & win
    assert m["ups_power_mean_mw"] == pytest.approx(p_ups[act].mean())
    p_it0 = 20.0 / 1.2
    assert m["it_reduction_peak_mw"] == pytest.approx((p_it0 - r.signals["p_it_mw"][0][win]).max())
    defer = np.maximum(r.signals["it_reduction_mw"][0], 0)
    assert m["task_delay_ratio"] == pytest.approx(
        np.trapezoid(defer[win], t[win]) / (p_it0 * (t[-1] - 5.0)), rel=1e-9)
    assert m["soc_min"] == r.signals["soc"][0].min()
    cross = np.nonzero(r.signals["active"][0] > 0.5)[0][0]
    net = 20.0 - p_dc
    cmd = r.signals["command_mw"][0]
    ok = np.nonzero((np.arange(len(t)) >= cross) & (net * np.sign(cmd) >= 0.9 * np.abs(cmd))
                    & (cmd != 0))[0]
    assert m["response_latency_s"] == pytest.approx(t[ok[0]] - t[cross])


def test_metrics_are_invariant_to_a_time_shift(paper_dc):
    a = simulate(make_scenario(datacenter=paper_dc)).metrics()
    b = simulate(make_scenario(datacenter=paper_dc,
                               events=[{"kind": "generation_loss", "time_s": 15.0, "size_mw": 200.0}],
                               simulation={"duration_s": 70.0, "step_s": 0.01})).metrics()
    for key in ("nadir_hz", "nadir_time_s", "zenith_hz", "dc_energy_mwh", "ups_energy_mwh",
                "it_reduction_peak_mw", "soc_min", "response_latency_s"):
        assert b[key] == pytest.approx(a[key], rel=1e-9, abs=1e-9), key


def test_scaling_all_mw_and_base_leaves_frequency_unchanged(paper_dc):
    """Scaling every MW quantity and the base together leaves pu trajectories unchanged."""
    a = simulate(make_scenario(datacenter=paper_dc))
    big = dict(paper_dc, power_mw=200.0)
    big["it"] = dict(paper_dc["it"], k_mw_per_hz=100.0, catchup_mw=20.0, backlog_taper_mwh=1e-3)
    big["ups"] = dict(paper_dc["ups"], k_mw_per_hz=150.0, energy_mwh=50.0, recharge_power_mw=5.0)
    b = simulate(make_scenario(grid={"base_mw": 61000.0}, datacenter=big,
                               events=[{"kind": "generation_loss", "time_s": 5.0, "size_mw": 2000.0}]))
    assert np.max(np.abs(a.signals["frequency_hz"][0] - b.signals["frequency_hz"][0])) < 1e-9
    assert np.max(np.abs(10 * a.signals["p_ups_mw"][0] - b.signals["p_ups_mw"][0])) < 1e-7
