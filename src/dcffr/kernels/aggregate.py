"""Compiled batch kernel of the aggregated grid with governors, AGC and data centers.

One call simulates ``n`` scenarios in parallel (``prange`` over scenarios, the time loop
inside, fixed step, RK4 or implicit trapezoidal). State of scenario i::

    [omega, p_agc_pu, (valve_g, leadlag_g) for g < G, dc states (N_STATES each) for d < ND]

Parameter arrays (built by :mod:`dcffr.system`):
    grid[n, N_GRID]; gov[n, G, N_GOV]; dc[n, ND, N_PARAMS]; n_dc[n];
    step_t[n, S], step_mw[n, S] (step disturbances, MW of extra load, t = inf padding);
    prof_t[n, K], prof_mw[n, K], n_prof[n] (piecewise-linear extra load [MW]).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .datacenter import (FASTMATH, N_OUT, N_STATES, O_P_DC, P_DELAY_STEPS, dc_clamp, dc_eval,
                         dc_initial_state, measured_hz)
from .metrics import (D_SIZE, G_HEADER, dc_metrics_init, dc_metrics_update, grid_metrics_init,
                      grid_metrics_update, write_scenario_metrics)

(GR_F0, GR_BASE, GR_H, GR_D, GR_AGC_ON, GR_AGC_KI, GR_AGC_BETA, GR_AGC_MIN, GR_AGC_MAX,
 GR_SUM_SHARE, GR_N_GOV, GR_T_EVENT, GR_INV_2H, GR_INV_BASE, GR_INV_SUM_SHARE) = range(15)
N_GRID = 15
(GV_SHARE, GV_PREF, GV_R, GV_T1, GV_T2, GV_T3, GV_VMAX, GV_VMIN, GV_DT, GV_KM,
 GV_KM_OVER_R, GV_INV_T1, GV_INV_T3, GV_T2_OVER_T3) = range(14)
N_GOV = 14

GRID_SIGNALS = ("frequency_hz", "p_mech_mw", "p_disturbance_mw", "p_agc_mw")
N_GRID_SIG = 4
MAX_DEVIATION_PU = 0.25      # |omega| beyond this (15 Hz at 60 Hz) is reported as divergence
STATUS_OK, STATUS_DIVERGED = 0, 1


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def _disturbance_mw(t, t_step, step_t, step_mw, prof_t, prof_mw, n_prof):
    """Extra load at stage time t [MW]: steps plus a linearly interpolated profile.

    A step event acts from the first integration step starting at or after its time
    (t_step is the start of the current step), so no stage of the preceding step sees it.
    """
    total = 0.0
    for j in range(step_t.shape[0]):
        if t_step >= step_t[j] - 1e-9:
            total += step_mw[j]
    if n_prof > 0:
        if t <= prof_t[0]:
            total += prof_mw[0]
        elif t >= prof_t[n_prof - 1]:
            total += prof_mw[n_prof - 1]
        else:
            j = np.searchsorted(prof_t[:n_prof], t) - 1
            w = (t - prof_t[j]) / (prof_t[j + 1] - prof_t[j])
            total += prof_mw[j] + w * (prof_mw[j + 1] - prof_mw[j])
    return total


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def _rhs(t, t_step, x, grid, gov, dcp, n_dc, held, step_t, step_mw, prof_t, prof_mw, n_prof,
         dx, dc_out, sig):
    """State derivatives of one scenario; fills ``dc_out[d]`` and grid signals ``sig``."""
    f0 = grid[GR_F0]
    base = grid[GR_BASE]
    omega = x[0]
    p_agc = x[1]
    n_gov = int(grid[GR_N_GOV])
    # AGC: integral of the area control error, non-windup limited
    d_agc = -grid[GR_AGC_KI] * grid[GR_AGC_BETA] * omega if grid[GR_AGC_ON] > 0.0 else 0.0
    if (p_agc >= grid[GR_AGC_MAX] and d_agc > 0.0) or (p_agc <= grid[GR_AGC_MIN] and d_agc < 0.0):
        d_agc = 0.0
    dx[1] = d_agc
    agc_group = p_agc * grid[GR_INV_SUM_SHARE]
    p_mech = 0.0
    for g in range(n_gov):
        u = gov[g, GV_PREF] + agc_group - gov[g, GV_KM_OVER_R] * omega
        iv = 2 + 2 * g
        if gov[g, GV_T1] > 0.0:
            v = x[iv]
            dv = (u - v) * gov[g, GV_INV_T1]
            if (v >= gov[g, GV_VMAX] and dv > 0.0) or (v <= gov[g, GV_VMIN] and dv < 0.0):
                dv = 0.0
            dx[iv] = dv
        else:
            v = min(max(u, gov[g, GV_VMIN]), gov[g, GV_VMAX])
            dx[iv] = 0.0
        z = x[iv + 1]
        dx[iv + 1] = (v - z) * gov[g, GV_INV_T3]
        pm = z + gov[g, GV_T2_OVER_T3] * (v - z) - gov[g, GV_DT] * omega
        p_mech += gov[g, GV_SHARE] * (pm - gov[g, GV_PREF])
    # data centers, all seeing the system frequency
    df_hz = omega * f0
    dp_dc = 0.0
    off = 2 + 2 * gov.shape[0]
    for d in range(n_dc):
        dc_eval(x, off + d * N_STATES, dcp, d, df_hz, held[d], dx, dc_out)
        dp_dc += dc_out[d, O_P_DC] - dcp[d, 0]
    p_dist = _disturbance_mw(t, t_step, step_t, step_mw, prof_t, prof_mw, n_prof)
    dx[0] = (p_mech - (p_dist + dp_dc) * grid[GR_INV_BASE] - grid[GR_D] * omega) * grid[GR_INV_2H]
    sig[0] = f0 * (1.0 + omega)
    sig[1] = p_mech * base
    sig[2] = p_dist
    sig[3] = p_agc * base


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def _initial_state(x, grid, gov, dcp, n_dc):
    x[:] = 0.0
    for g in range(int(grid[GR_N_GOV])):
        x[2 + 2 * g] = gov[g, GV_PREF]
        x[3 + 2 * g] = gov[g, GV_PREF]
    off = 2 + 2 * gov.shape[0]
    for d in range(n_dc):
        dc_initial_state(x, off + d * N_STATES, dcp, d)


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def _clamp(x, grid, gov, dcp, n_dc):
    x[1] = min(max(x[1], grid[GR_AGC_MIN]), grid[GR_AGC_MAX])
    for g in range(int(grid[GR_N_GOV])):
        if gov[g, GV_T1] > 0.0:
            x[2 + 2 * g] = min(max(x[2 + 2 * g], gov[g, GV_VMIN]), gov[g, GV_VMAX])
    off = 2 + 2 * gov.shape[0]
    for d in range(n_dc):
        dc_clamp(x, off + d * N_STATES, dcp, d)
    if abs(x[0]) < 1e-150:
        x[0] = 0.0


@njit(parallel=True, cache=True, error_model="numpy", fastmath=FASTMATH)
def simulate_batch(grid, gov, dcp, n_dc, step_t, step_mw, prof_t, prof_mw, n_prof,
                   step_s, n_steps, method, record_every, record, rocof_lag,
                   rec, metrics_grid, metrics_dc, status, fail_time):
    """Simulate all scenarios; fill ``rec`` (if record), metrics, status and failure time."""
    n = grid.shape[0]
    nd_max = dcp.shape[1]
    n_states = 2 + 2 * gov.shape[1] + nd_max * N_STATES
    for i in prange(n):
        x = np.zeros(n_states)
        xs = np.zeros(n_states)
        x_new = np.zeros(n_states)
        k1 = np.zeros(n_states)
        k2 = np.zeros(n_states)
        kst = np.zeros((4, n_states))               # RK4 stage derivatives
        dc_out = np.zeros((nd_max, N_OUT))
        dc_tmp = np.zeros((nd_max, N_OUT))
        sig = np.zeros(N_GRID_SIG)
        sig_tmp = np.zeros(N_GRID_SIG)
        held = np.zeros(nd_max)
        max_delay = 0
        for d in range(n_dc[i]):
            max_delay = max(max_delay, int(dcp[i, d, P_DELAY_STEPS]))
        ring = np.zeros((nd_max, max_delay + 1))
        gm = np.zeros(G_HEADER + rocof_lag)
        dm = np.zeros((nd_max, D_SIZE))
        grid_i = grid[i]
        gov_i = gov[i]
        dcp_i = dcp[i]
        nd = n_dc[i]
        st_i = step_t[i]
        sm_i = step_mw[i]
        pt_i = prof_t[i]
        pm_i = prof_mw[i]
        np_i = n_prof[i]
        off = 2 + 2 * gov.shape[1]
        _initial_state(x, grid_i, gov_i, dcp_i, nd)
        grid_metrics_init(gm, grid_i[GR_T_EVENT])
        for d in range(nd):
            dc_metrics_init(dm, d, grid_i[GR_T_EVENT])
        status[i] = STATUS_OK
        fail_time[i] = np.nan
        h = step_s
        for k in range(n_steps + 1):
            t = k * h
            # delayed controller inputs, held over the step
            for d in range(nd):
                dd = int(dcp_i[d, P_DELAY_STEPS])
                if dd > 0:
                    ring[d, k % (dd + 1)] = measured_hz(x, off + d * N_STATES, dcp_i, d,
                                                        x[0] * grid_i[GR_F0])
                    held[d] = ring[d, (k + 1) % (dd + 1)] if k >= dd else 0.0
            _rhs(t, t, x, grid_i, gov_i, dcp_i, nd, held, st_i, sm_i, pt_i,
                 pm_i, np_i, k1, dc_out, sig)
            for j in range(n_states):
                kst[0, j] = k1[j]
            # sample k: metrics and recording
            grid_metrics_update(gm, k, t, sig[0], grid_i[GR_F0], rocof_lag, h)
            for d in range(nd):
                dc_metrics_update(dm, d, t, h, dc_out, dcp_i)
            if record and k % record_every == 0:
                r = k // record_every
                for j in range(N_GRID_SIG):
                    rec[i, r, j] = sig[j]
                for d in range(nd):
                    for j in range(N_OUT):
                        rec[i, r, N_GRID_SIG + d * N_OUT + j] = dc_out[d, j]
            if k == n_steps:
                break
            # stage evaluations share one call site (each call site inlines the whole model)
            n_eval = 3 if method == 0 else 50
            for j in range(n_states):
                x_new[j] = x[j] + h * k1[j]          # trapezoidal predictor (explicit Euler)
            for it in range(n_eval):
                if method == 0:                      # classical RK4 stages 2..4
                    a_s = 1.0 if it == 2 else 0.5
                    for j in range(n_states):
                        xs[j] = x[j] + a_s * h * kst[it, j]
                    t_s = t + a_s * h
                else:                                # implicit trapezoidal, fixed point
                    for j in range(n_states):
                        xs[j] = x_new[j]
                    t_s = t + h
                _rhs(t_s, t, xs, grid_i, gov_i, dcp_i, nd, held, st_i, sm_i, pt_i, pm_i, np_i,
                     k2, dc_tmp, sig_tmp)
                if method == 0:
                    for j in range(n_states):
                        kst[it + 1, j] = k2[j]
                else:
                    change = 0.0
                    for j in range(n_states):
                        v = x[j] + 0.5 * h * (k1[j] + k2[j])
                        change = max(change, abs(v - x_new[j]) / (1.0 + abs(v)))
                        x_new[j] = v
                    if change < 1e-13:
                        break
            if method == 0:
                for j in range(n_states):
                    x[j] += h / 6.0 * (kst[0, j] + 2.0 * kst[1, j] + 2.0 * kst[2, j] + kst[3, j])
            else:
                for j in range(n_states):
                    x[j] = x_new[j]
            _clamp(x, grid_i, gov_i, dcp_i, nd)
            total = 0.0
            for j in range(n_states):
                total += x[j]
            if not (abs(x[0]) < MAX_DEVIATION_PU and total - total == 0.0):   # NaN/inf anywhere
                status[i] = STATUS_DIVERGED
                fail_time[i] = t + h
                break
        write_scenario_metrics(gm, dm, nd, dcp_i, h, status[i] == STATUS_OK, i, metrics_grid,
                               metrics_dc)
