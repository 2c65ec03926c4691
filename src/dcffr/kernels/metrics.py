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
from numba.extending import register_jitable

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


@register_jitable(error_model="numpy", fastmath=FASTMATH)   # typed once, not per constant slot
def _slot(offset, j, stride):
    """Index of accumulator slot ``j``: offset + j * stride, unsigned (numba then does not wrap
    negative indices, a select that would stop the vectorisation of a lane loop)."""
    return np.uint64(offset + j * stride)


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def add_if(cond, acc, value):
    """acc + value if cond else acc (a select: no branch in a lane loop)."""
    return acc + value if cond else acc


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def min_if(cond, value, current):
    """value if cond and value < current else current (a running minimum; NaN never wins)."""
    return value if cond & (value < current) else current


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def max_if(cond, value, current):
    """value if cond and value > current else current (a running maximum; NaN never wins)."""
    return value if cond & (value > current) else current


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def grid_metrics_reset(g, go, stride, t_event_s):
    """Reset a grid accumulator whose slot ``j`` is ``g[go + j * stride]`` (G_HEADER slots + the
    ring): ``stride`` 1 for one scenario's contiguous slots, ``lanes`` for lane ``go`` of a
    structure-of-arrays block."""
    for j in range(G_HEADER):
        g[go + j * stride] = 0.0
    g[go + G_NADIR * stride] = np.inf
    g[go + G_ZENITH * stride] = -np.inf
    g[go + G_NADIR_T * stride] = np.nan
    g[go + G_LAST_OUT * stride] = -np.inf
    g[go + G_T_EVENT * stride] = t_event_s
    g[go + G_T_LAST * stride] = np.nan


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def grid_metrics_init(g, go, t_event_s):
    """Reset the grid accumulator at offset ``go`` of ``g`` (contiguous slots)."""
    grid_metrics_reset(g, go, 1, t_event_s)


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def grid_metrics_sample(g, go, stride, k, t_s, f_hz, f0_hz, lag, step_s):
    """Feed sample k (time t_s, frequency f_hz) into the grid accumulator of slots
    ``g[go + j * stride]`` (see :func:`grid_metrics_reset`).

    RoCoF is |f(t) - f(t - lag*step_s)| / (lag*step_s) over the whole run. Branch-free
    (selects of values already loaded), so that a loop over the lanes of a block vectorises.
    """
    grid_metrics_sample_at(g, go, stride, g, _slot(go, G_HEADER + k % lag, stride), k >= lag,
                           t_s, f_hz, f0_hz, lag, step_s)


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def grid_metrics_sample_at(g, go, stride, r, slot, past_lag, t_s, f_hz, f0_hz, lag, step_s):
    """:func:`grid_metrics_sample` with the sample's RoCoF ring slot given: ``r[slot]`` holds
    the frequency of sample k - lag and gets sample k's, ``past_lag`` = k >= lag. A lane loop
    of a block keeps its ring in a buffer ``r`` of its own, at a row chosen outside the loop:
    with a modulo in the loop, or the ring at a run-time row of ``g``, LLVM cannot prove the
    loop's memory accesses independent and leaves it scalar."""
    i_rocof = _slot(go, G_ROCOF, stride)
    g[i_rocof] = max_if(past_lag, abs(f_hz - r[slot]) / (lag * step_s), g[i_rocof])
    r[slot] = f_hz
    t_event = g[_slot(go, G_T_EVENT, stride)]
    in_win = t_s >= t_event - 1e-9
    i_nadir = _slot(go, G_NADIR, stride)
    i_nadir_t = _slot(go, G_NADIR_T, stride)
    i_zenith = _slot(go, G_ZENITH, stride)
    i_last_out = _slot(go, G_LAST_OUT, stride)
    i_count = _slot(go, G_COUNT, stride)
    nadir = g[i_nadir]
    lower = in_win & (f_hz < nadir)
    g[i_nadir] = f_hz if lower else nadir
    g[i_nadir_t] = t_s - t_event if lower else g[i_nadir_t]
    g[i_zenith] = max_if(in_win, f_hz, g[i_zenith])
    out_of_band = in_win & (abs(f_hz - f0_hz) > RECOVERY_BAND_HZ)
    g[i_last_out] = t_s if out_of_band else g[i_last_out]
    g[i_count] = add_if(in_win, g[i_count], 1.0)
    g[_slot(go, G_FINAL, stride)] = f_hz
    g[_slot(go, G_T_LAST, stride)] = t_s


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def grid_metrics_update(g, go, k, t_s, f_hz, f0_hz, lag, step_s):
    """Feed sample k into the grid accumulator at offset ``go`` of ``g`` (contiguous slots;
    :func:`grid_metrics_sample`)."""
    grid_metrics_sample(g, go, 1, k, t_s, f_hz, f0_hz, lag, step_s)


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
def dc_metrics_reset(m, mo, stride, t_event_s):
    """Reset one data center's accumulator of D_SIZE slots ``m[mo + j * stride]``."""
    for j in range(D_SIZE):
        m[mo + j * stride] = 0.0
    m[mo + D_SOC_MIN * stride] = np.inf
    m[mo + D_LAT * stride] = np.nan
    m[mo + D_T_CROSS * stride] = np.nan
    m[mo + D_T_EVENT * stride] = t_event_s


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def dc_metrics_init(m, mo, t_event_s):
    """Reset one data center's accumulator: the D_SIZE slots from offset ``mo`` of ``m``."""
    dc_metrics_reset(m, mo, 1, t_event_s)


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def dc_metrics_sample(m, mo, stride, t_s, dt_s, out, oo, p, po, lanes, b):
    """Feed lane b's outputs (rows ``oo + O_*`` of ``out``, layout of ``datacenter``) at sample
    time t_s into the accumulator of slots ``m[mo + j * stride]``; ``po`` is the parameter row
    offset. Branch-free, so that a loop over the lanes of a block vectorises."""
    net = p[np.uint64((po + P_P0) * lanes + b)] - out[np.uint64((oo + O_P_DC) * lanes + b)]
    ups = out[np.uint64((oo + O_P_UPS) * lanes + b)]
    defer = max(out[np.uint64((oo + O_DEFER) * lanes + b)], 0.0)
    soc = out[np.uint64((oo + O_SOC) * lanes + b)]
    active = out[np.uint64((oo + O_ACTIVE) * lanes + b)] > 0.5
    cmd = out[np.uint64((oo + O_CMD) * lanes + b)]
    red = p[np.uint64((po + P_IT0) * lanes + b)] - out[np.uint64((oo + O_P_IT) * lanes + b)]
    i_energy, i_ups_e = _slot(mo, D_ENERGY, stride), _slot(mo, D_UPS_E, stride)
    i_ups_peak, i_act_sum = _slot(mo, D_UPS_PEAK, stride), _slot(mo, D_UPS_ACT_SUM, stride)
    i_act_n, i_it_peak = _slot(mo, D_ACT_N, stride), _slot(mo, D_IT_PEAK, stride)
    i_defer, i_soc_min = _slot(mo, D_DEFER, stride), _slot(mo, D_SOC_MIN, stride)
    i_lat, i_t_cross = _slot(mo, D_LAT, stride), _slot(mo, D_T_CROSS, stride)
    i_prev_net, i_prev_ups = _slot(mo, D_PREV_NET, stride), _slot(mo, D_PREV_UPS, stride)
    i_prev_def, i_prev_in = _slot(mo, D_PREV_DEF, stride), _slot(mo, D_PREV_IN, stride)
    i_t_last = _slot(mo, D_T_LAST, stride)
    in_win = t_s >= m[_slot(mo, D_T_EVENT, stride)] - 1e-9
    integrate = in_win & (m[i_prev_in] > 0.5)     # trapezoids from the second window sample
    m[i_soc_min] = min_if(True, soc, m[i_soc_min])
    t_cross = m[i_t_cross]
    t_cross = t_s if active & math.isnan(t_cross) else t_cross
    m[i_t_cross] = t_cross
    sign_cmd = 1.0 if cmd > 0.0 else (-1.0 if cmd < 0.0 else 0.0)
    reached = (cmd != 0.0) & (net * sign_cmd >= 0.9 * abs(cmd))
    lat = m[i_lat]
    m[i_lat] = t_s - t_cross if active & reached & math.isnan(lat) else lat
    m[i_energy] = add_if(integrate, m[i_energy], 0.5 * (net + m[i_prev_net]) * dt_s)
    m[i_ups_e] = add_if(integrate, m[i_ups_e],
                        0.5 * (max(ups, 0.0) + max(m[i_prev_ups], 0.0)) * dt_s)
    m[i_defer] = add_if(integrate, m[i_defer], 0.5 * (defer + m[i_prev_def]) * dt_s)
    m[i_ups_peak] = max_if(in_win, ups, m[i_ups_peak])
    m[i_act_sum] = add_if(in_win & active, m[i_act_sum], ups)
    m[i_act_n] = add_if(in_win & active, m[i_act_n], 1.0)
    m[i_it_peak] = max_if(in_win, red, m[i_it_peak])
    m[i_prev_in] = 1.0 if in_win else m[i_prev_in]
    m[i_t_last] = t_s if in_win else m[i_t_last]
    m[i_prev_net] = net
    m[i_prev_ups] = ups
    m[i_prev_def] = defer


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def dc_metrics_update(m, mo, t_s, dt_s, out, oo, p, po, lanes, b):
    """Feed lane b's outputs at sample time t_s into the accumulator at offset ``mo`` of ``m``
    (contiguous slots; :func:`dc_metrics_sample`)."""
    dc_metrics_sample(m, mo, 1, t_s, dt_s, out, oo, p, po, lanes, b)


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


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def write_lane_metrics(g, m, stride, b, n_slots, n_dc, p, step_s, ok, row, metrics_grid,
                       metrics_dc):
    """:func:`write_scenario_metrics` for lane b of a block whose accumulators have the lanes
    innermost: grid slot j at ``g[j * stride + b]``, slot j of data center d at
    ``m[(d * D_SIZE + j) * stride + b]`` (``n_slots`` data-center slots per lane; the grid
    accumulator's length is a multiple of ``stride``)."""
    gsz = len(g) // stride
    g_lane = np.empty(gsz)
    m_lane = np.empty((n_slots, D_SIZE))
    for j in range(gsz):
        g_lane[j] = g[j * stride + b]
    for d in range(n_slots):
        for j in range(D_SIZE):
            m_lane[d, j] = m[(d * D_SIZE + j) * stride + b]
    write_scenario_metrics(g_lane, m_lane, n_dc, p, step_s, ok, row, metrics_grid, metrics_dc)
