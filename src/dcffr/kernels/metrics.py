"""Online (streaming) event metrics, updated sample by sample inside the compiled kernels.

Computing the metrics while simulating keeps sweeps metrics-only (no trajectories in memory).
Definitions follow the public metric table (README, ``docs/model.md``); the event window runs
from the first event to the end of the run. ``tests/test_metrics.py`` checks these against
straightforward numpy computations on recorded trajectories.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .common import FASTMATH
from .datacenter import O_ACTIVE, O_CMD, O_DEFER, O_P_DC, O_P_IT, O_P_UPS, O_SOC, P_IT0, P_P0

RECOVERY_BAND_HZ = 0.02
ROCOF_WINDOW_S = 0.1

GRID_METRICS = ("nadir_hz", "nadir_time_s", "zenith_hz", "rocof_max_hz_per_s",
                "recovery_time_s", "frequency_final_hz")
DC_METRICS = ("dc_energy_mwh", "ups_energy_mwh", "ups_power_peak_mw", "ups_power_mean_mw",
              "it_reduction_peak_mw", "task_delay_ratio", "soc_min", "response_latency_s")
# columns of metrics_grid / metrics_dc, looked up by name (the tuples above are the order)
(MG_NADIR, MG_NADIR_T, MG_ZENITH, MG_ROCOF, MG_RECOVERY, MG_FINAL) = (
    GRID_METRICS.index(name) for name in ("nadir_hz", "nadir_time_s", "zenith_hz",
                                          "rocof_max_hz_per_s", "recovery_time_s",
                                          "frequency_final_hz"))
(MD_ENERGY, MD_UPS_E, MD_UPS_PEAK, MD_UPS_MEAN, MD_IT_PEAK, MD_DELAY, MD_SOC_MIN, MD_LATENCY) = (
    DC_METRICS.index(name) for name in ("dc_energy_mwh", "ups_energy_mwh", "ups_power_peak_mw",
                                        "ups_power_mean_mw", "it_reduction_peak_mw",
                                        "task_delay_ratio", "soc_min", "response_latency_s"))

# grid accumulator slots (the rocof ring buffer follows)
(G_NADIR, G_NADIR_T, G_ZENITH, G_ROCOF, G_LAST_OUT, G_FINAL, G_COUNT, G_T_EVENT,
 G_T_LAST) = range(9)
G_HEADER = 9
# data-center accumulator slots
(D_ENERGY, D_UPS_E, D_UPS_PEAK, D_UPS_ACT_SUM, D_ACT_N, D_IT_PEAK, D_DEFER, D_SOC_MIN,
 D_LAT, D_T_CROSS, D_PREV_NET, D_PREV_UPS, D_PREV_DEF, D_PREV_IN, D_T_EVENT, D_T_LAST) = range(16)
D_SIZE = 16


def rocof_lag_steps(step_s: float) -> int:
    """Samples spanning the RoCoF window (0.1 s)."""
    return max(1, int(round(ROCOF_WINDOW_S / step_s)))


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def grid_metrics_init(g, go, t_event_s):
    """Reset the grid accumulator at offset ``go`` of ``g`` (G_HEADER slots + the ring)."""
    for j in range(G_HEADER):
        g[go + j] = 0.0
    g[go + G_NADIR] = np.inf
    g[go + G_ZENITH] = -np.inf
    g[go + G_NADIR_T] = np.nan
    g[go + G_LAST_OUT] = -np.inf
    g[go + G_T_EVENT] = t_event_s
    g[go + G_T_LAST] = np.nan


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def grid_metrics_update(g, go, k, t_s, f_hz, f0_hz, lag, step_s):
    """Feed sample k (time t_s, frequency f_hz) into the grid accumulator at offset ``go``.

    RoCoF is |f(t) - f(t - lag*step_s)| / (lag*step_s) over the whole run.
    """
    slot = go + G_HEADER + k % lag          # ring buffer of the last ``lag`` samples
    if k >= lag:
        r = abs(f_hz - g[slot]) / (lag * step_s)
        if r > g[go + G_ROCOF]:
            g[go + G_ROCOF] = r
    g[slot] = f_hz
    if t_s >= g[go + G_T_EVENT] - 1e-9:
        if f_hz < g[go + G_NADIR]:
            g[go + G_NADIR] = f_hz
            g[go + G_NADIR_T] = t_s - g[go + G_T_EVENT]
        if f_hz > g[go + G_ZENITH]:
            g[go + G_ZENITH] = f_hz
        if abs(f_hz - f0_hz) > RECOVERY_BAND_HZ:
            g[go + G_LAST_OUT] = t_s
        g[go + G_COUNT] += 1.0
    g[go + G_FINAL] = f_hz
    g[go + G_T_LAST] = t_s


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def grid_metrics_finish(g, step_s, res):
    """Write the GRID_METRICS values into ``res``."""
    res[MG_NADIR] = g[G_NADIR]
    res[MG_NADIR_T] = g[G_NADIR_T]
    res[MG_ZENITH] = g[G_ZENITH]
    res[MG_ROCOF] = g[G_ROCOF]
    if g[G_LAST_OUT] == -np.inf:
        res[MG_RECOVERY] = 0.0
    elif g[G_LAST_OUT] >= g[G_T_LAST] - 1e-9:
        res[MG_RECOVERY] = np.nan             # out of band at the end: never recovered
    else:
        res[MG_RECOVERY] = g[G_LAST_OUT] + step_s - g[G_T_EVENT]
    res[MG_FINAL] = g[G_FINAL]


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def dc_metrics_init(m, mo, t_event_s):
    """Reset one data center's accumulator: the D_SIZE slots from offset ``mo`` of ``m``."""
    for j in range(D_SIZE):
        m[mo + j] = 0.0
    m[mo + D_SOC_MIN] = np.inf
    m[mo + D_LAT] = np.nan
    m[mo + D_T_CROSS] = np.nan
    m[mo + D_T_EVENT] = t_event_s


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def dc_metrics_update(m, mo, t_s, dt_s, out, oo, p, po, lanes, b):
    """Feed lane b's outputs (rows ``oo + O_*`` of ``out``, layout of ``datacenter``) at sample
    time t_s into the accumulator at offset ``mo`` of ``m``; ``po`` is the parameter row offset."""
    net = p[(po + P_P0) * lanes + b] - out[(oo + O_P_DC) * lanes + b]   # net reduction [MW]
    ups = out[(oo + O_P_UPS) * lanes + b]
    defer = max(out[(oo + O_DEFER) * lanes + b], 0.0)
    soc = out[(oo + O_SOC) * lanes + b]
    in_win = t_s >= m[mo + D_T_EVENT] - 1e-9
    if soc < m[mo + D_SOC_MIN]:
        m[mo + D_SOC_MIN] = soc
    active = out[(oo + O_ACTIVE) * lanes + b] > 0.5
    if active and math.isnan(m[mo + D_T_CROSS]):
        m[mo + D_T_CROSS] = t_s
    if (not math.isnan(m[mo + D_T_CROSS])) and math.isnan(m[mo + D_LAT]) and active:
        cmd = out[(oo + O_CMD) * lanes + b]
        if cmd != 0.0 and net * np.sign(cmd) >= 0.9 * abs(cmd):
            m[mo + D_LAT] = t_s - m[mo + D_T_CROSS]
    if in_win:
        if m[mo + D_PREV_IN] > 0.5:
            m[mo + D_ENERGY] += 0.5 * (net + m[mo + D_PREV_NET]) * dt_s
            m[mo + D_UPS_E] += 0.5 * (max(ups, 0.0) + max(m[mo + D_PREV_UPS], 0.0)) * dt_s
            m[mo + D_DEFER] += 0.5 * (defer + m[mo + D_PREV_DEF]) * dt_s
        if ups > m[mo + D_UPS_PEAK]:
            m[mo + D_UPS_PEAK] = ups
        if active:
            m[mo + D_UPS_ACT_SUM] += ups
            m[mo + D_ACT_N] += 1.0
        red = p[(po + P_IT0) * lanes + b] - out[(oo + O_P_IT) * lanes + b]
        if red > m[mo + D_IT_PEAK]:
            m[mo + D_IT_PEAK] = red
        m[mo + D_PREV_IN] = 1.0
        m[mo + D_T_LAST] = t_s
    m[mo + D_PREV_NET] = net
    m[mo + D_PREV_UPS] = ups
    m[mo + D_PREV_DEF] = defer


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def dc_metrics_finish(m, d, p, res):
    """Write the DC_METRICS values into ``res`` (energies in MWh)."""
    window_s = m[d, D_T_LAST] - m[d, D_T_EVENT]
    res[MD_ENERGY] = m[d, D_ENERGY] / 3600.0
    res[MD_UPS_E] = m[d, D_UPS_E] / 3600.0
    res[MD_UPS_PEAK] = m[d, D_UPS_PEAK]
    res[MD_UPS_MEAN] = m[d, D_UPS_ACT_SUM] / m[d, D_ACT_N] if m[d, D_ACT_N] > 0 else np.nan
    res[MD_IT_PEAK] = m[d, D_IT_PEAK]
    res[MD_DELAY] = m[d, D_DEFER] / (p[d, P_IT0] * window_s) if window_s > 0 else 0.0
    res[MD_SOC_MIN] = m[d, D_SOC_MIN]
    res[MD_LATENCY] = m[d, D_LAT]


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def write_scenario_metrics(g, m, n_dc, p, step_s, ok, row, metrics_grid, metrics_dc):
    """Finish the accumulators of one scenario into row ``row`` of the metric arrays
    (NaN everywhere when the run failed, ``ok`` False)."""
    res = np.zeros(len(GRID_METRICS))
    grid_metrics_finish(g, step_s, res)
    for j in range(len(GRID_METRICS)):
        metrics_grid[row, j] = res[j] if ok else np.nan
    resd = np.zeros(len(DC_METRICS))
    for d in range(n_dc):
        dc_metrics_finish(m, d, p, resd)
        for j in range(len(DC_METRICS)):
            metrics_dc[row, d, j] = resd[j] if ok else np.nan
