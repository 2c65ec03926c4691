"""Frequency measurement as a device does it (kernels/measurement.py, docs/measurement.md).

The estimators are checked on synthetic frequency signals against closed forms (moving
average, type-2 loop tracking) and against the stated transfer function simulated by
scipy.signal.lsim; the noise generator against its distribution; the kernels' wiring by
re-running the recorded meter input through the estimator.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from scipy import signal, stats
from scipy.linalg import expm

import dcffr.aggregate.simulate as aggregate_simulate
from dcffr import ScenarioError, scenario_from_dict, simulate
from dcffr.kernels.datacenter import P_MEAS0, pack_datacenter
from dcffr.kernels.measurement import M_SEED, gaussian, measure_series, pll_coefficients
from dcffr.models.datacenter import DataCenter, MeasurementParams

H = 0.01


def _row(site: int = 0, **measurement) -> np.ndarray:
    return pack_datacenter(DataCenter(measurement=MeasurementParams(**measurement)), H, site)


def _series(df_hz, site: int = 0, held: bool = False, **measurement) -> np.ndarray:
    return measure_series(_row(site, **measurement), P_MEAS0, np.asarray(df_hz, float), H, held)


def _pll_tf(bandwidth_hz: float, damping: float) -> tuple[float, float]:
    wn = 2 * math.pi * bandwidth_hz
    return 2 * damping * wn, wn * wn


# --- window -------------------------------------------------------------------------------

def test_window_steady_state_is_exact():
    out = _series(np.full(300, 0.137), method="window", window_s=0.2, interval_s=0.01)
    assert np.allclose(out, 0.137, rtol=0, atol=1e-12)


def test_window_step_ramps_over_the_window():
    """A step of the sampled deviation at sample k0: the phase advance grows linearly, the
    estimate ramps to the step over window_s (the first interval carries half the step: the
    phase is linear between samples)."""
    w, k0, a = 20, 50, 0.1
    df = np.where(np.arange(200) >= k0, a, 0.0)
    out = _series(df, method="window", window_s=w * H, interval_s=H)
    j = np.arange(200) - k0
    expected = a * np.clip((j + 0.5) / w, 0.0, 1.0)
    expected[j < 0] = 0.0
    expected[j >= w] = a
    assert np.allclose(out, expected, rtol=0, atol=1e-12)
    # 90 % of the step is reached window_s after it (the ramp's length), not before
    t90 = (np.argmax(out >= 0.9 * a) - k0) * H
    assert t90 == pytest.approx(0.9 * w * H - 0.5 * H + H, abs=H)


def test_window_reports_every_interval_and_holds():
    t = np.arange(400) * H
    df = 0.05 * np.sin(2 * math.pi * 0.7 * t)
    every = _series(df, method="window", window_s=0.3, interval_s=H)
    held = _series(df, method="window", window_s=0.3, interval_s=0.1)
    for k in range(400):
        assert held[k] == every[k - k % 10]          # reported at multiples of 10 steps


def test_window_is_the_moving_average_of_a_modulated_frequency():
    """Δf = A sin(2π fm t): the estimate is (1/W)∫_{t-W}^{t} Δf (closed form), to the
    trapezoid rule's O(h²) error of the sampled phase."""
    fm, a, w_s = 0.5, 0.2, 0.25
    t = np.arange(1000) * H
    out = _series(a * np.sin(2 * math.pi * fm * t), method="window", window_s=w_s, interval_s=H)
    om = 2 * math.pi * fm
    exact = a * (np.cos(om * (t - w_s)) - np.cos(om * t)) / (om * w_s)
    k = t >= w_s
    err = a * om * om * H * H / 12 * 2                   # trapezoid bound, with margin
    assert np.max(np.abs(out[k] - exact[k])) < err


def test_window_lags_a_frequency_ramp_by_half_the_window():
    rocof, w_s = -0.4, 0.2
    t = np.arange(500) * H
    out = _series(rocof * t, method="window", window_s=w_s, interval_s=H)
    k = t > w_s
    assert np.allclose(out[k], rocof * (t[k] - w_s / 2), rtol=0, atol=1e-12)


# --- PLL ------------------------------------------------------------------------------------

def test_pll_discretisation_is_the_matrix_exponential():
    kp, ki = _pll_tf(5.0, 0.7)
    m = np.zeros((3, 3))
    m[:2, :2] = [[-kp, -1.0], [ki, 0.0]]
    m[0, 2] = 1.0
    e = expm(m * H)
    got = pll_coefficients(kp, ki, H)
    assert np.allclose(got, [e[0, 0], e[0, 1], e[1, 0], e[1, 1], e[0, 2], e[1, 2]], rtol=1e-13,
                       atol=1e-15)


@pytest.mark.parametrize("bandwidth_hz, damping", [(5.0, 0.7071), (2.0, 1.0), (1.0, 2.0)])
def test_pll_step_response_matches_its_transfer_function(bandwidth_hz, damping):
    """Estimate/true frequency (Kp s + Ki)/(s² + Kp s + Ki): from the sampled phase
    φ (linear between samples, as lsim interpolates) the estimate is s·that/(2π)."""
    kp, ki = _pll_tf(bandwidth_hz, damping)
    n, k0, a = 600, 30, -0.15
    t = np.arange(n) * H
    df = np.where(np.arange(n) >= k0, a, 0.0)
    phase = np.concatenate([[0.0], np.cumsum(0.5 * (df[1:] + df[:-1]) * H)]) * 2 * math.pi
    tf = signal.lti([kp / (2 * math.pi), ki / (2 * math.pi), 0.0], [1.0, kp, ki])
    _, expected, _ = signal.lsim(tf, phase, t)
    out = _series(df, method="pll", bandwidth_hz=bandwidth_hz, damping=damping)
    assert np.allclose(out, expected, rtol=0, atol=1e-9 * abs(a))
    assert out[-1] == pytest.approx(a, rel=1e-4)          # and it settles to the step


def test_pll_tracks_offset_and_ramp_without_steady_error():
    kp, ki = _pll_tf(5.0, 0.7071)
    t = np.arange(800) * H
    assert np.allclose(_series(np.full(800, 0.2), method="pll"), 0.2, atol=1e-12)
    rocof = -0.5
    out = _series(rocof * np.maximum(t - 1.0, 0.0), method="pll")
    # a type-2 loop tracks a frequency ramp R without steady error in continuous time; the
    # sampled phase is linear between samples, short of the true parabola by R 2π h²/12 on
    # average, which Kp turns into a constant lag of R Kp h² / 12 [Hz]
    lag = -rocof * kp * H * H / 12
    assert out[-1] - rocof * (t[-1] - 1.0) == pytest.approx(lag, rel=0.01)


# --- noise and resolution --------------------------------------------------------------------

def test_noise_statistics_and_determinism():
    n, sigma, df = 20000, 0.02, 0.05
    a = _series(np.full(n, df), site=0, noise_hz=sigma, seed=7) - df
    b = _series(np.full(n, df), site=0, noise_hz=sigma, seed=7) - df
    c = _series(np.full(n, df), site=1, noise_hz=sigma, seed=7) - df
    d = _series(np.full(n, df), site=0, noise_hz=sigma, seed=8) - df
    assert np.array_equal(a, b)                       # same seed and site: same draws
    assert abs(a.mean()) < 4 * sigma / math.sqrt(n)
    assert abs(a.std() / sigma - 1) < 4 * math.sqrt(0.5 / n)
    assert stats.kstest(a / sigma, "norm").pvalue > 1e-3
    assert abs(np.corrcoef(a, c)[0, 1]) < 4 / math.sqrt(n)   # the next site differs
    assert np.array_equal(c, d)                       # site 1 of seed 7 = site 0 of seed 8
    assert abs(np.corrcoef(a[1:], a[:-1])[0, 1]) < 4 / math.sqrt(n)   # white


def test_gaussian_generator_is_standard_normal():
    z = np.array([gaussian(3, i) for i in range(50000)])
    assert stats.kstest(z, "norm").pvalue > 1e-3
    assert gaussian(3, 11) == gaussian(3, 11) and gaussian(3, 11) != gaussian(4, 11)


def test_noise_on_a_window_estimate_is_added_per_report():
    out = _series(np.zeros(1000), method="window", interval_s=0.1, noise_hz=0.01)
    blocks = out.reshape(-1, 10)
    assert np.all(blocks == blocks[:, :1])            # held over the interval
    assert len(np.unique(blocks[:, 0])) == 100


def test_resolution_quantises_the_reading():
    t = np.arange(500) * H
    df = 0.1 * np.sin(2 * math.pi * 0.3 * t)
    for method in ("ideal", "window", "pll"):
        exact = _series(df, method=method)
        q = _series(df, method=method, resolution_hz=0.01)
        assert np.allclose(q / 0.01, np.round(q / 0.01), atol=1e-9)
        assert np.max(np.abs(q - exact)) <= 0.005 + 1e-12


# --- in the kernels ---------------------------------------------------------------------------

BASE = {"simulation": {"duration_s": 12.0, "step_s": H},
        "grid": {"base_mw": 1000.0, "inertia_h_s": 3.0},
        "event": [{"kind": "generation_loss", "time_s": 1.0, "size_mw": 60.0}],
        "datacenter": {"power_mw": 20.0}}


def _scenario(measurement: dict, base: dict = BASE):
    data = copy.deepcopy(base)
    data["datacenter"]["measurement"] = measurement
    return scenario_from_dict(data)


@pytest.mark.parametrize("measurement", [
    {"method": "window", "window_s": 0.1, "interval_s": 0.05},
    {"method": "pll", "bandwidth_hz": 3.0, "noise_hz": 0.005, "resolution_hz": 0.001},
    {"noise_hz": 0.01, "resolution_hz": 0.002}])
def test_aggregate_kernel_feeds_the_estimator_the_grid_frequency(measurement):
    """The controller input the kernel records equals the estimator run on the recorded
    frequency (at each step start), so the kernel samples, holds and seeds as documented."""
    s = _scenario(measurement)
    ts = simulate([s]).timeseries(0)
    df = ts["frequency_hz"].to_numpy() - 60.0
    expected = measure_series(pack_datacenter(s.datacenters[0], H), P_MEAS0, df, H, False)
    assert np.allclose(ts["f_meas_dev_hz"].to_numpy(), expected, rtol=0, atol=1e-9)


def test_ideal_site_in_a_measured_block_is_bit_identical(monkeypatch):
    """A block with a measured lane runs the measurement code for every lane; an ideal one
    must give exactly what it gives in a block without, both on the general kernel (a batch
    of ideal sites alone would take the fused kernels, equal to it only to rounding)."""
    ideal = _scenario({})
    window = _scenario({"method": "window"})
    mixed = simulate([ideal, window]).timeseries(0)
    monkeypatch.setattr(aggregate_simulate, "fused_shape", lambda *args: False)
    alone = simulate([ideal, ideal]).timeseries(0)
    assert np.array_equal(alone.to_numpy(), mixed.to_numpy())


def test_prescribed_kernel_measures_the_held_input():
    data = {"simulation": {"duration_s": 6.0, "step_s": 0.02},
            "grid": {"model": "prescribed", "time_s": [0.0, 1.0, 1.5, 6.0],
                     "frequency_hz": [50.0, 50.0, 49.7, 49.8]},
            "datacenter": [{"name": "a", "measurement": {"method": "pll", "bandwidth_hz": 2.0,
                                                          "noise_hz": 0.003}},
                           {"name": "b"}]}
    s = scenario_from_dict(data)
    ts = simulate([s]).timeseries(0)
    df = ts["frequency_hz"].to_numpy() - 50.0
    expected = measure_series(pack_datacenter(s.datacenters[0], 0.02), P_MEAS0, df, 0.02, True)
    assert np.allclose(ts["a_f_meas_dev_hz"].to_numpy(), expected, rtol=0, atol=1e-12)
    alone = simulate([scenario_from_dict(dict(data, datacenter=[{"name": "b"}]))]).timeseries(0)
    assert np.array_equal(ts["b_p_dc_mw"].to_numpy(), alone["p_dc_mw"].to_numpy())


@pytest.mark.parametrize("measurement, field", [
    ({"method": "fft"}, "datacenter.measurement.method"),
    ({"method": "window", "window_s": 0.0}, "datacenter.measurement.window_s"),
    ({"method": "pll", "bandwidth_hz": 50.0}, "measurement.bandwidth_hz"),
    ({"noise_hz": -0.1}, "datacenter.measurement.noise_hz"),
    ({"seed": 1.5}, "datacenter.measurement.seed")])
def test_bad_measurement_input_names_the_field(measurement, field):
    with pytest.raises(ScenarioError, match=field.replace(".", r"\.")):
        _scenario(measurement)


@pytest.mark.parametrize("measurement", [{"method": "window", "window_s": 0.2, "interval_s": 0.1},
                                         {"method": "pll", "bandwidth_hz": 3.0, "damping": 0.8}])
def test_reference_model_agrees_with_the_kernel(measurement):
    """The plain-numpy reference (its own window and FOH-discretised PLL, DOP853 between the
    samples) against the kernel (RK4): both hold the meter's report over each step, so they
    differ by the integrators only."""
    from dcffr.aggregate.reference import simulate_reference

    base = copy.deepcopy(BASE)
    base["simulation"]["duration_s"] = 6.0
    s = _scenario(measurement, base)
    ts = simulate([s]).timeseries(0)
    ref = simulate_reference(s)
    # measured 2026-12-16: 3e-9 Hz, 2.5e-9 Hz and 5.5e-6 MW (the UPS's and IT's lags
    # between samples); each bound below is < 1e-5 of the frequency dip (0.17 Hz) and of the
    # site's 20 MW
    f_k, f_r = ts["frequency_hz"].to_numpy(), ref.signals["frequency_hz"]
    assert 60.0 - f_r.min() > 0.1                          # the comparison is not empty
    assert np.max(np.abs(f_k - f_r)) < 1e-6
    assert np.max(np.abs(ts["f_meas_dev_hz"].to_numpy() - ref.signals["f_meas_dev_hz"])) < 1e-6
    assert np.max(np.abs(ts["p_dc_mw"].to_numpy() - ref.signals["p_dc_mw"])) < 1e-4
    assert np.array_equal(ts["active"].to_numpy(), ref.signals["active"])


def test_a_fleet_varies_measurement_parameters_per_site():
    data = copy.deepcopy(BASE)
    del data["datacenter"]
    data["fleet"] = [{"name": "edge", "count": 3, "datacenter": {"power_mw": 5.0},
                      "vary": {"measurement.noise_hz": {"dist": "uniform", "low": 0.001,
                                                        "high": 0.02}}}]
    s = scenario_from_dict(data)
    noise = [dc.measurement.noise_hz for dc in s.datacenters]
    assert len(set(noise)) == 3 and all(0.001 <= v <= 0.02 for v in noise)
    seeds = [pack_datacenter(dc, H, d)[P_MEAS0 + M_SEED] for d, dc in enumerate(s.datacenters)]
    assert seeds == [0.0, 1.0, 2.0]                       # seed + site index
