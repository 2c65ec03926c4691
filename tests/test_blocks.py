"""Each control block of ``kernels.blocks`` alone, against hand-computed or closed-form values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dcffr.kernels import blocks


@pytest.mark.parametrize("df, expected", [(0.05, 0.05), (-0.05, -0.05), (0.03, 0.0),
                                          (-0.03, 0.0), (0.0299, 0.0), (0.0, 0.0)])
def test_step_deadband_passes_the_whole_deviation_outside_the_band(df, expected):
    assert blocks.deadband_step(df, 0.03) == expected


@pytest.mark.parametrize("df, expected", [(0.05, 0.02), (-0.05, -0.02), (0.03, 0.0),
                                          (-0.01, 0.0), (0.53, 0.5)])
def test_continuous_deadband_subtracts_the_band(df, expected):
    assert blocks.deadband_continuous(df, 0.03) == pytest.approx(expected, abs=1e-15)


def test_continuous_deadband_has_no_jump_at_the_edge_and_step_deadband_does():
    just_out = 0.03 + 1e-9
    assert blocks.deadband_continuous(just_out, 0.03) == pytest.approx(1e-9, rel=1e-6)
    assert blocks.deadband_step(just_out, 0.03) == just_out


@pytest.mark.parametrize("x, u, expected", [
    (0.5, 1.0, 1.0),     # inside: (u - x) / T with T = 0.5 s
    (1.0, 2.0, 0.0),     # at the upper limit, pushed further up: held
    (1.0, 0.5, -1.0),    # at the upper limit, pulled down: leaves at once (no windup)
    (0.0, -1.0, 0.0),    # at the lower limit, pushed down: held
    (0.0, 1.0, 2.0),     # at the lower limit, pulled up: leaves at once
])
def test_nonwindup_lag_rates(x, u, expected):
    assert blocks.nonwindup_lag(x, u, 2.0, 0.0, 1.0) == expected


def test_nonwindup_rate_is_the_integrator_form():
    assert blocks.nonwindup_rate(0.3, 0.2, -0.5, 0.5) == 0.3
    assert blocks.nonwindup_rate(0.3, 0.5, -0.5, 0.5) == 0.0
    assert blocks.nonwindup_rate(-0.3, 0.5, -0.5, 0.5) == -0.3
    assert blocks.nonwindup_rate(-0.3, -0.5, -0.5, 0.5) == 0.0


def test_nonwindup_lag_trajectory_matches_the_closed_form():
    """T = 0.5 s, u = 2 from x = 0, limit 1: x = 2(1 - exp(-t/T)) until t* = T ln 2, then 1;
    u = 0 from t = 1 s: x = exp(-(t - 1)/T) at once (a windup lag would first unwind)."""
    tau, dt = 0.5, 1e-4
    x, t, worst = 0.0, 0.0, 0.0
    while t < 2.0 - 1e-12:
        u = 2.0 if t < 1.0 - 1e-12 else 0.0
        x = min(max(x + dt * blocks.nonwindup_lag(x, u, 1.0 / tau, 0.0, 1.0), 0.0), 1.0)
        t += dt
        if t <= 1.0:
            exact = min(2.0 * (1.0 - math.exp(-t / tau)), 1.0)
        else:
            exact = math.exp(-(t - 1.0) / tau)
        worst = max(worst, abs(x - exact))
    assert worst < 2e-4                      # explicit Euler, O(dt)
    assert x == pytest.approx(math.exp(-2.0), abs=2e-4)


@pytest.mark.parametrize("margin, expected", [(0.05, 0.5), (0.1, 1.0), (0.3, 1.0), (0.0, 0.0),
                                              (-0.2, 0.0), (0.025, 0.25)])
def test_soc_taper_is_linear_over_the_taper_width(margin, expected):
    assert blocks.soc_taper(margin, 1.0 / 0.1) == pytest.approx(expected, abs=1e-15)


def test_ups_limits_hand_computed():
    # 10 MW discharge, 8 MW charge, SOC window [0.2, 0.8], 0.1 taper: at SOC 0.25 the
    # discharge limit is half the rating, the charge limit the full one
    args = dict(discharge_max_mw=10.0, charge_max_mw=8.0, soc_floor=0.2, soc_max=0.8,
                inv_taper=10.0)
    lo, hi = blocks.ups_limits(0.25, 30.0, allow_export=True, **args)
    assert (lo, hi) == pytest.approx((-8.0, 5.0))
    assert blocks.ups_limits(0.25, 3.0, allow_export=False, **args)[1] == pytest.approx(3.0)
    assert blocks.ups_limits(0.25, 3.0, allow_export=True, **args)[1] == pytest.approx(5.0)
    assert blocks.ups_limits(0.25, -2.0, allow_export=False, **args)[1] == 0.0
    lo, hi = blocks.ups_limits(0.76, 30.0, allow_export=False, **args)   # near the top
    assert (lo, hi) == pytest.approx((-8.0 * 0.4, 10.0))
    lo, hi = blocks.ups_limits(0.2, 30.0, allow_export=False, **args)    # at the floor (reserve)
    assert (lo, hi) == (-8.0, 0.0)


def test_lane_accessors_address_row_times_lanes_plus_lane():
    a = np.arange(12.0)                       # 3 rows of 4 lanes
    assert blocks.lane(a, 2, 4, 1) == 9.0
    blocks.set_lane(a, 1, 4, 3, -1.0)
    assert a[7] == -1.0


def test_flush_tiny():
    assert blocks.flush_tiny(1e-200) == 0.0
    assert blocks.flush_tiny(-1e-151) == 0.0
    assert blocks.flush_tiny(1e-100) == 1e-100
    assert math.isnan(blocks.flush_tiny(math.nan))
