"""Fused-step kernels of the aggregated grid for scenarios of its common shape: one governor
group, one data center, RK4, no power profile, an ideal meter without delay, no trip, no
product controller (:func:`fused_shape`; ``aggregate.simulate.run_packed`` chooses the kernel).

The general kernel (:mod:`dcffr.kernels.aggregate`) evaluates each RK4 stage as a sequence of
lane loops over state rows in memory (the number of governor groups and data centers is a
run-time value). Here the shape is known, and a lane's stage is one inlined right-hand side
(:func:`_stage`):

* a single run (:func:`simulate_block_fused`, one lane): one loop per step does the lane's
  whole step -- its four stages with the states and stage derivatives in registers, the
  limits after the step, the divergence check and the metrics of the sample;
* a batch (:func:`simulate_block_batch`, blocks of :data:`~.aggregate.LANES` lanes, each called
  from Python, on the cores' threads by :func:`~.threads.run_blocks`): per step, a lane loop for
  stage 1 and the sample, a loop over one lane loop each for stages 2-4 (two inlined copies of
  the batch model, :mod:`.fused_batch_model`), then two lane loops for the end of the step and
  the grid metrics; every lane loop is vectorised (SIMD across scenarios), as in the
  speed-of-light kernel ``../shared/bench/limit_sfr.py``. The block's parameters and work rows
  are one flat buffer with compile-time row offsets, its grid metric accumulators and their
  RoCoF ring two more, all used through their data pointers (:func:`data_pointer`):
  docs/kernels.md says why each of these choices is needed for LLVM to vectorise.

The physics is the general kernel's: the single run calls the same functions
(:func:`~.aggregate.agc_rate`, :func:`~.aggregate.governor_rates`,
:func:`~.aggregate.swing_rate`, :func:`~.datacenter.dc_measured`,
:func:`~.datacenter.dc_response`, :func:`~.datacenter.dc_limit_lane`, the metric samplers),
the batch their copy in :mod:`.fused_batch_model`; arguments and outputs are those of
:func:`~.aggregate.simulate_block`. Results agree with the general kernel to rounding; a
batch agrees with the single run within 1e-12 Hz (tests/test_batch_blocks.py).
"""

from __future__ import annotations

import numpy as np
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from .aggregate import (GR_AGC_MAX, GR_AGC_MIN, GR_BASE, GR_F0, GR_N_GOV,
                        GR_T_EVENT, GV_PREF, GV_T1, GV_VMAX, GV_VMIN, N_GOV, N_GRID,
                        N_GRID_SIG, STRATEGY_PRODUCT, agc_rate, governor_rates, swing_rate)
from .blocks import clip, flush_tiny, lane, set_lane
from .borrowed import data_pointer
from .common import FASTMATH, MAX_DEVIATION_PU, METHOD_RK4, STATUS_DIVERGED, STATUS_OK
from .datacenter import (N_OUT, N_PARAMS, N_STATES, O_ACTIVE, O_BACKLOG, O_CMD, O_DEFER, O_F_MEAS,
                         O_P_COOL, O_P_DC, O_P_IT, O_P_UPS, O_SOC, P_DELAY_STEPS, P_MEAS0, P_P0,
                         P_STRATEGY, S_SLOT0, dc_initial_state, dc_limit_lane, dc_measured,
                         dc_response)
from .measurement import M_METHOD, M_NOISE_HZ, M_RESOLUTION_HZ
from .metrics import (D_SIZE, G_HEADER, dc_metrics_reset, dc_metrics_sample, grid_metrics_reset,
                      grid_metrics_sample_at, write_lane_metrics, write_scenario_metrics)
from .fused_batch_model import N_DERIVED, derive_rows, limited_lane, stage_lane

#: states of a lane: omega, p_agc, valve, lead-lag, then the data center's S_* before its
#: service slots (which stay 0 without a product controller)
N_FUSED = 4 + S_SLOT0
DC_ROW = 4                                    # first data-center state row
STAGE_OUT = N_FUSED                           # first output entry of a _stage result

_JIT = dict(cache=True, error_model="numpy", fastmath=FASTMATH)


#: packed data-center columns that are > 0 outside the common shape (a measurement delay, a
#: meter's noise and resolution), and the ones that are != 0 (a meter other than the ideal
#: one); a product controller is the strategy STRATEGY_PRODUCT (kernels.aggregate.products_token)
_ABOVE_ZERO = np.array([P_DELAY_STEPS, P_MEAS0 + M_NOISE_HZ, P_MEAS0 + M_RESOLUTION_HZ])
_NONZERO = np.array([P_MEAS0 + M_METHOD])


def fused_shape(gov: np.ndarray, dc: np.ndarray, n_prof: np.ndarray, trip: np.ndarray,
                method: int) -> bool:
    """True if a packed batch (rows of :class:`~.aggregate.Inputs`) has the shape of this
    kernel in every scenario: one governor group, one data-center slot without a product
    controller, a measurement delay, a meter other than the ideal one (kernels.measurement,
    central dispatch included) or a trip, no power profile, RK4."""
    if gov.shape[1] != 1 or dc.shape[1] != 1 or method != METHOD_RK4:
        return False
    # one test of the packed columns (eight np.any calls cost ~20 us, as much as the packing)
    row = dc[:, 0]
    return not ((n_prof > 0).any() or (row[:, _ABOVE_ZERO] > 0.0).any()
                or (row[:, _NONZERO] != 0.0).any() or (trip[..., 0] != 0.0).any()
                or (row[:, P_STRATEGY] == STRATEGY_PRODUCT).any())


@njit(**_JIT)
def _add_scaled(s, a, k):
    """s + a * k for the N_FUSED entries of a lane's state tuple."""
    return (s[0] + a * k[0], s[1] + a * k[1], s[2] + a * k[2], s[3] + a * k[3],
            s[4] + a * k[4], s[5] + a * k[5], s[6] + a * k[6], s[7] + a * k[7],
            s[8] + a * k[8], s[9] + a * k[9], s[10] + a * k[10])


@njit(inline="always", **_JIT)
def _stage(s, p_dist_mw, grid_params, governor_params, go, dc_params, po, L, b):
    """Derivatives of lane b's state tuple ``s`` (entries 0..10, order of :data:`N_FUSED`),
    then its outputs (from :data:`STAGE_OUT`: data-center outputs O_* without the backlog, the
    mechanical power change [pu]) -- one flat tuple: numba's parfor analysis fails on nested
    tuples returned by an inlined function. The governor group's rows start at row ``go`` of
    ``governor_params``, the data center's at row ``po`` of ``dc_params``; the grid rows at
    row 0 of ``grid_params``."""
    omega = s[0]
    p_agc = s[1]
    d_agc = agc_rate(omega, p_agc, grid_params, L, b)
    dv, dz, p_mech = governor_rates(omega, p_agc, s[2], s[3], grid_params, governor_params, go,
                                    L, b)
    d_meas, df = dc_measured(s[4], omega * lane(grid_params, GR_F0, L, b), 0.0, dc_params, po,
                             L, b)
    (d_fast, d_sched, d_cool, d_ups, d_e, d_backlog, p_dc, p_it, p_cool, p_ups, soc, command,
     active, r_it) = dc_response(df, s[5], s[6], s[7], s[8], s[9], s[10], 0.0, False, dc_params,
                                 po, L, b, False)
    d_omega = swing_rate(omega, p_mech, p_dist_mw, p_dc - lane(dc_params, po + P_P0, L, b),
                         grid_params, L, b)
    return (d_omega, d_agc, dv, dz, d_meas, d_fast, d_sched, d_ups, d_cool, d_e, d_backlog,
            p_dc, p_it, p_cool, p_ups, soc, command, active, df, r_it, p_mech)


@njit(inline="always", **_JIT)
def _stage_outputs(r):
    """The outputs of a :func:`_stage` result ``r`` (its entries from :data:`STAGE_OUT`, with
    literal indices: numba compiles a tuple index it cannot see as a constant into a switch,
    which stops vectorisation)."""
    return (r[11], r[12], r[13], r[14], r[15], r[16], r[17], r[18], r[19], r[20])


@njit(inline="always", **_JIT)
def _sample_lane(o, s, dist, grid_params, dc_params, po, out, oo, sig, so, dm, mo, t, h, L, b):
    """Sample at time t (state ``s``) of lane b: the stage-1 outputs ``o``
    (:func:`_stage_outputs`) into the rows from ``oo`` of ``out`` (datacenter O_*) and from
    ``so`` of ``sig`` (GRID_SIGNALS), and into the data center's metric accumulator (slots
    ``dm[mo + j * L]``). The grid metrics are the caller's (:func:`grid_metrics_sample` of the
    frequency in ``sig``; in a loop of their own for a block: their RoCoF ring has a run-time
    offset, and with it in the loop LLVM needs too many alias checks to vectorise)."""
    set_lane(out, oo + O_P_DC, L, b, o[0])
    set_lane(out, oo + O_P_IT, L, b, o[1])
    set_lane(out, oo + O_P_COOL, L, b, o[2])
    set_lane(out, oo + O_P_UPS, L, b, o[3])
    set_lane(out, oo + O_SOC, L, b, o[4])
    set_lane(out, oo + O_BACKLOG, L, b, s[10])
    set_lane(out, oo + O_CMD, L, b, o[5])
    set_lane(out, oo + O_ACTIVE, L, b, o[6])
    set_lane(out, oo + O_F_MEAS, L, b, o[7])
    set_lane(out, oo + O_DEFER, L, b, o[8])
    f_hz = lane(grid_params, GR_F0, L, b) * (1.0 + s[0])
    base = lane(grid_params, GR_BASE, L, b)
    set_lane(sig, so, L, b, f_hz)
    set_lane(sig, so + 1, L, b, o[9] * base)
    set_lane(sig, so + 2, L, b, dist)
    set_lane(sig, so + 3, L, b, s[1] * base)
    dc_metrics_sample(dm, mo, L, t, h, out, oo, dc_params, po, L, b)


@njit(inline="always", **_JIT)
def _limited_lane(n, grid_params, governor_params, go, dc_params, po, L, b):
    """The RK4 result ``n`` of lane b with the limits after a step (:func:`.aggregate._clamp`)
    and the subnormal flush, then whether it is finite and not running away (the divergence
    check of :func:`~.aggregate.simulate_block`): one flat tuple of N_FUSED states and a bool
    (entry 11)."""
    p_agc = clip(n[1], lane(grid_params, GR_AGC_MIN, L, b), lane(grid_params, GR_AGC_MAX, L, b))
    valve = clip(n[2], lane(governor_params, go + GV_VMIN, L, b),
                 lane(governor_params, go + GV_VMAX, L, b)) \
        if lane(governor_params, go + GV_T1, L, b) > 0.0 else n[2]
    f_meas, r_fast, r_sched, x_ups, x_cool, e_batt, backlog = dc_limit_lane(
        n[4], n[5], n[6], n[7], n[8], n[9], n[10], dc_params, po, L, b)
    omega = flush_tiny(n[0])
    total = (omega + p_agc + valve + n[3] + f_meas + r_fast + r_sched + x_ups + x_cool
             + e_batt + backlog)
    finite = (abs(omega) < MAX_DEVIATION_PU) & (total - total == 0.0)
    return (omega, p_agc, valve, n[3], f_meas, r_fast, r_sched, x_ups, x_cool, e_batt, backlog,
            finite)


@njit(inline="always", **_JIT)
def _finish_lane(s, n, o1, dist, grid_params, governor_params, dc_params, ring_slot, past_lag,
                 t, h, lag, gm, dm, out, sig, L, b):
    """Lane b after its four stages: sample k (:func:`_sample_lane`; its RoCoF ring slot of
    ``gm`` and whether k >= lag given, :func:`~.metrics.grid_metrics_sample_at`), then the RK4
    result ``n`` limited and checked (:func:`_limited_lane`: the N_FUSED states and whether
    they are finite and not running away)."""
    _sample_lane(_stage_outputs(o1), s, dist, grid_params, dc_params, 0, out, 0, sig, 0, dm, b,
                 t, h, L, b)
    grid_metrics_sample_at(gm, b, L, gm, ring_slot, past_lag, t, sig[b],
                           lane(grid_params, GR_F0, L, b), lag, h)
    return _limited_lane(n, grid_params, governor_params, 0, dc_params, 0, L, b)


@intrinsic
def _stack_copy(typingctx, row, n):
    """A copy of the first ``n`` (a literal) entries of the contiguous row ``row`` on the
    stack, as a pointer (index it as the row). The one-lane loop reads its parameters from
    such copies: LLVM knows that no store of the loop (states, outputs, metric accumulators,
    recording) writes to a stack object whose address is not passed on, so it loads each
    parameter once before the loop instead of once per step (it cannot prove that for the
    caller's arrays)."""
    if not (isinstance(row, types.Array) and row.ndim == 1 and row.layout == "C"
            and isinstance(n, types.IntegerLiteral)):
        return None
    size = n.literal_value
    sig = types.CPointer(row.dtype)(row, n)

    def codegen(context, builder, signature, args):
        src = context.make_array(row)(context, builder, args[0]).data
        dst = cgutils.alloca_once(builder, context.get_value_type(row.dtype), size=size)
        for j in range(size):
            at = context.get_constant(types.intp, j)
            builder.store(builder.load(builder.gep(src, [at])), builder.gep(dst, [at]))
        return dst

    return sig, codegen


@njit(inline="always", **_JIT)
def _load_lane(x, L, b):
    """Lane b's state tuple (order of :data:`N_FUSED`) from the rows of ``x``."""
    return (x[b], x[L + b], x[2 * L + b], x[3 * L + b], x[4 * L + b], x[5 * L + b],
            x[6 * L + b], x[7 * L + b], x[8 * L + b], x[9 * L + b], x[10 * L + b])


@njit(inline="always", **_JIT)
def simulate_block_fused(i0, lanes, grid, gov, dcp, n_dc, step_t, step_mw, prof_t, prof_mw,
                         n_prof, step_s, n_steps, method, record_every, record, rocof_lag,
                         rec, metrics_grid, metrics_dc, status, fail_time):
    """:func:`~.aggregate.simulate_block` (without its product token) for scenario i0 of a
    batch of :func:`fused_shape`, as one lane (``lanes`` is :data:`~.aggregate.ONE_LANE`).

    With one lane, the lane-innermost rows of a block are the scenario's own rows: the
    parameters are read from stack copies of ``grid[i0]``, ``gov[i0, 0]`` and ``dcp[i0, 0]``
    (:func:`_stack_copy`), the states are carried in registers from step to step, and the
    lane's liveness, failure time and disturbance are scalars. If ``record``, every entry of
    the scenario's recording is written (NaN after a divergence and without a data center):
    ``rec`` needs no NaN fill before the call."""
    L = len(lanes)                             # 1: the rows below are the lane's entries
    gsz = G_HEADER + rocof_lag
    n_stp = step_t.shape[1]
    grid_row = grid[i0]
    governor_row = gov[i0, 0]
    datacenter_row = dcp[i0, 0]
    x = np.zeros((DC_ROW + N_STATES) * L)     # the service rows stay 0 (dc_initial_state)
    out = np.zeros(N_OUT * L)
    sig = np.zeros(N_GRID_SIG * L)
    gm = np.zeros(gsz * L)                     # metric accumulators
    dm = np.zeros((1, D_SIZE * L))            # (data centers, slots): write_scenario_metrics
    if grid_row[GR_N_GOV] >= 1.0:
        x[2] = governor_row[GV_PREF]
        x[3] = governor_row[GV_PREF]
    dc_initial_state(x, DC_ROW, datacenter_row, 0, L, 0)
    dc_metrics_reset(dm[0], 0, L, grid_row[GR_T_EVENT])
    grid_metrics_reset(gm, 0, L, grid_row[GR_T_EVENT])
    s = _load_lane(x, L, 0)                    # the states, carried in registers
    grid_params = _stack_copy(grid_row, N_GRID)  # the parameters (see _stack_copy)
    governor_params = _stack_copy(governor_row, N_GOV)
    dc_params = _stack_copy(datacenter_row, N_PARAMS)
    alive = True
    ftime = np.nan
    with_dc = n_dc[i0] > 0
    h = step_s
    to_record = 0                              # samples until the next recorded one
    r = 0                                      # its row of the recording
    ring = 0                                   # k % rocof_lag, counted (no division per step)
    for k in range(n_steps + 1):
        t = k * h
        dist = 0.0                             # step events act from the step at their time
        for j in range(n_stp):
            size = step_mw[i0, j]
            dist += size if t >= step_t[i0, j] - 1e-9 else 0.0
        # sample k and, if k < n_steps, the RK4 step to k + 1: the four stages a loop over one
        # inlined right-hand side (a quarter of the model to compile; four copies ran 7 %
        # faster but compile four copies of the model, docs/kernels.md), the update
        # s + h/6 (k1 + 2 k2 + 2 k3 + k4) summed in that order. The arrays are used through
        # their data pointers: no reference counts in the inlined code (see data_pointer);
        # the arrays themselves stay alive through the loop.
        k_sum = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        k_stage = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                   0.0, 0.0, 0.0, 0.0, 0.0, 0.0)    # a _stage result; stage 1 is at s + 0 = s
        k1 = k_stage
        for st in range(4):
            a = 0.5 * h if st < 3 else h
            k_stage = _stage(_add_scaled(s, a, k_stage), dist, grid_params, governor_params, 0,
                             dc_params, 0, L, 0)
            k1 = k_stage if st == 0 else k1
            k_sum = _add_scaled(k_sum, 1.0 if (st == 0) | (st == 3) else 2.0, k_stage)
        m = _finish_lane(s, _add_scaled(s, h / 6.0, k_sum), k1, dist, grid_params,
                         governor_params, dc_params, np.uint64(G_HEADER + ring), k >= rocof_lag,
                         t, h, rocof_lag,
                         data_pointer(gm), data_pointer(dm), data_pointer(out),
                         data_pointer(sig), L, 0)
        # a lane that turns non-finite or runs away in a step dies at its end (the general
        # kernel also sets its states to 0: here the loop ends after this sample instead)
        alive = (k == n_steps) | m[11]
        ftime = ftime if alive else t + h
        s = (m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8], m[9], m[10])
        ring = ring + 1 if ring + 1 < rocof_lag else 0
        if record and to_record == 0:          # recording (the lane is live at sample k: the
            to_record = record_every           # loop ends after the step it dies in)
            for j in range(N_GRID_SIG):
                rec[i0, r, j] = sig[j]
            for j in range(N_OUT):
                rec[i0, r, N_GRID_SIG + j] = out[j] if with_dc else np.nan
            r += 1
        to_record -= 1
        if not alive:
            break
    if record:                                 # the samples after a divergence
        rec[i0, r:] = np.nan
    status[i0] = STATUS_OK if alive else STATUS_DIVERGED
    fail_time[i0] = ftime
    # one lane: the accumulators are the scenario's own slots (no copy, metrics.write_lane_metrics)
    write_scenario_metrics(gm, dm, n_dc[i0], dcp[i0], h, alive, i0, metrics_grid, metrics_dc)


# --- batches of the common shape: flat buffers per block ------------------------------------
# Row r of lane b of a buffer is at [r * L + b], L the constant block width. The block's
# parameters (rows P_*) and work rows (W_*) are one buffer: every row a lane loop of the
# model touches is at a compile-time offset of it, so LLVM proves the rows disjoint (as
# limit_sfr's ``make_blocked``) and vectorises those loops without a run-time alias check or
# a scalar fallback copy. This needs every parameter to be loaded unconditionally: a select
# of two parameter rows would be a gather, which LLVM cannot prove independent of the stores
# ("unsafe indirect dependence"; datacenter.dc_response selects loaded values). The grid
# metric accumulators G and their RoCoF ring R are buffers of their own (the ring's row is a
# run-time value), checked against the block buffer once per loop at run time.
# Parameter rows, read-only in the lane loops. The grid rows come first: agc_rate and
# swing_rate read them from row 0.
P_GRID = 0                                    # N_GRID rows, aggregate.GR_*
P_GOV = P_GRID + N_GRID                       # N_GOV rows, aggregate.GV_*
P_DC = P_GOV + N_GOV                          # N_PARAMS rows, datacenter.P_*
P_DER = P_DC + N_PARAMS                       # N_DERIVED rows, fused_batch_model.D_*
N_P_ROWS = P_DER + N_DERIVED
# Work rows (written in the lane loops), after the parameters
W_X = N_P_ROWS                                # DC_ROW + N_STATES states (N_FUSED in use)
W_K = W_X + DC_ROW + N_STATES                 # N_FUSED derivatives of the last stage
W_KSUM = W_K + N_FUSED                        # N_FUSED: k1 + 2 k2 + 2 k3 + k4 so far
W_OUT = W_KSUM + N_FUSED                      # N_OUT data-center outputs of the sample
W_SIG = W_OUT + N_OUT                         # N_GRID_SIG grid signals of the sample
W_DIST = W_SIG + N_GRID_SIG                   # disturbance held over the step [MW]
W_ALIVE = W_DIST + 1                          # 1.0 while the lane has not diverged
W_FTIME = W_ALIVE + 1                         # failure time [s] (NaN)
W_DM = W_FTIME + 1                            # D_SIZE data-center metric slots
N_W_ROWS = W_DM + D_SIZE
# the grid metric accumulators (metrics.G_*, then the RoCoF ring) are a third buffer G


@njit(**_JIT)
def _load_rows(W, r, L, b):
    """Lane b's N_FUSED entries from rows r, r + 1, ... of W."""
    return (lane(W, r, L, b), lane(W, r + 1, L, b), lane(W, r + 2, L, b), lane(W, r + 3, L, b),
            lane(W, r + 4, L, b), lane(W, r + 5, L, b), lane(W, r + 6, L, b),
            lane(W, r + 7, L, b), lane(W, r + 8, L, b), lane(W, r + 9, L, b),
            lane(W, r + 10, L, b))


@njit(**_JIT)
def _store_rows(W, r, L, b, v):
    """The first N_FUSED entries of tuple v into lane b of rows r, r + 1, ... of W."""
    set_lane(W, r, L, b, v[0])
    set_lane(W, r + 1, L, b, v[1])
    set_lane(W, r + 2, L, b, v[2])
    set_lane(W, r + 3, L, b, v[3])
    set_lane(W, r + 4, L, b, v[4])
    set_lane(W, r + 5, L, b, v[5])
    set_lane(W, r + 6, L, b, v[6])
    set_lane(W, r + 7, L, b, v[7])
    set_lane(W, r + 8, L, b, v[8])
    set_lane(W, r + 9, L, b, v[9])
    set_lane(W, r + 10, L, b, v[10])


@njit(inline="always", **_JIT)
def _first_stage_lanes(P, W, t, h, L):
    """RK4 stage 1 of all lanes of the block buffer W and the sample at t: the right-hand
    side at x, its derivatives k1 into the W_K rows and as the running sum into the W_KSUM
    rows, its outputs sampled (:func:`_sample_lane`: the W_OUT/W_SIG rows and the
    data-center metric rows). A second inlined copy of the model (:func:`_stage_lanes`
    serves stages 2-4): no x + a k, no running sum to load, and the later stages store no
    outputs. LLVM's fast-math reassociation orders the model's longer sums differently in
    the copies, so the batch agrees with the one-lane single run to rounding (within 1e-12 Hz,
    docs/kernels.md), not bit for bit."""
    for b in range(L):
        x = _load_rows(W, W_X, L, b)
        dist = lane(W, W_DIST, L, b)
        r = stage_lane(x, dist, P, P_GOV, P_DC, P_DER, L, b)
        _store_rows(W, W_K, L, b, r)
        _store_rows(W, W_KSUM, L, b, r)
        _sample_lane(_stage_outputs(r), x, dist, P, P, P_DC, W, W_OUT, W, W_SIG, W,
                     W_DM * L + b, t, h, L, b)


@njit(inline="always", **_JIT)
def _stage_lanes(P, W, st, h, L):
    """RK4 stage ``st`` (1..3) of all lanes of the block buffer W: the right-hand side at
    x + a k_{st-1} (a = h/2, h/2, h), its derivatives into the W_K rows and into the running
    sum of the W_KSUM rows (+ 2 k2, + 2 k3, + k4; the arithmetic of the one-lane step). One
    inlined copy of the model serves the three stages; the lane loop is branch-free (the
    stage only picks constants outside it)."""
    a = h if st == 3 else 0.5 * h
    w = 1.0 if st == 3 else 2.0
    for b in range(L):
        x = _load_rows(W, W_X, L, b)
        r = stage_lane(_add_scaled(x, a, _load_rows(W, W_K, L, b)), lane(W, W_DIST, L, b), P,
                       P_GOV, P_DC, P_DER, L, b)
        _store_rows(W, W_K, L, b, r)
        _store_rows(W, W_KSUM, L, b, _add_scaled(_load_rows(W, W_KSUM, L, b), w, r))


@njit(**_JIT)
def _end_step_lanes(P, W, t, h, advance, L):
    """All lanes of the block at the end of the step from time t: the RK4 result limited and
    checked (:func:`_limited_lane`) into the W_X rows (if ``advance``, a lane that turns
    non-finite or runs away gets W_ALIVE 0, its failure time in W_FTIME and its states set to
    0).

    A function of its own, not inlined: inlined into the block's step loop, this loop was
    left scalar (LLVM: "value that could not be identified as reduction is used outside the
    loop"); compiled alone it is vectorised (docs/kernels.md)."""
    h6 = h / 6.0
    for b in range(L):
        s = _load_rows(W, W_X, L, b)
        m = limited_lane(_add_scaled(s, h6, _load_rows(W, W_KSUM, L, b)), P, P_GOV, P_DC, P_DER,
                         L, b)
        alive = lane(W, W_ALIVE, L, b) > 0.0
        fail = advance & alive & (not m[11])
        ftime = lane(W, W_FTIME, L, b)
        set_lane(W, W_ALIVE, L, b, 0.0 if fail | (not alive) else 1.0)
        set_lane(W, W_FTIME, L, b, t + h if fail else ftime)
        _store_rows(W, W_X, L, b, (0.0 if fail else m[0], 0.0 if fail else m[1],
                                   0.0 if fail else m[2], 0.0 if fail else m[3],
                                   0.0 if fail else m[4], 0.0 if fail else m[5],
                                   0.0 if fail else m[6], 0.0 if fail else m[7],
                                   0.0 if fail else m[8], 0.0 if fail else m[9],
                                   0.0 if fail else m[10]))


@njit(nogil=True, **_JIT)
def simulate_block_batch(i0, lanes, grid, gov, dcp, n_dc, step_t, step_mw, prof_t, prof_mw,
                         n_prof, step_s, n_steps, method, record_every, record, rocof_lag,
                         rec, metrics_grid, metrics_dc, status, fail_time):
    """:func:`simulate_block_fused` for a block of ``len(lanes)`` lanes (a batch of
    :func:`fused_shape`): the block's parameters (rows P_*) and its states, stage
    derivatives, outputs and data-center metric accumulators (rows W_*) in one buffer, its
    grid metric accumulators in G (metrics.G_*) and their RoCoF ring in R; per step the lane
    loop of stage 1 with the sample (:func:`_first_stage_lanes`), a loop over one lane loop
    each for stages 2-4 (:func:`_stage_lanes`), then the step's end (:func:`_end_step_lanes`)
    and the grid metrics. The model is the batch copy of :mod:`.fused_batch_model`, with
    parameter-only terms in derived rows (P_DER, computed once per block).

    Released GIL (``nogil``): a batch of more than one block calls it per block from the
    threads of :func:`~.threads.run_blocks` (kernels/threads.py says why not from a parallel
    kernel). The buffers are allocated here, so their lane loops need no ``noalias``
    arguments.
    """
    n = grid.shape[0]
    n_stp = step_t.shape[1]
    L = len(lanes)
    nl = min(L, n - i0)
    W_owner = np.zeros(N_W_ROWS * L)          # the parameter and work rows
    G_owner = np.zeros(G_HEADER * L)
    R_owner = np.zeros(rocof_lag * L)
    W = data_pointer(W_owner)                 # the owners are used to the end (below)
    P = W                                      # P: the parameter rows (the name says which)
    G = data_pointer(G_owner)
    R = data_pointer(R_owner)
    step_times_s = np.empty(n_stp * L)
    step_sizes_mw = np.empty(n_stp * L)
    for b in range(L):
        i = i0 + min(b, nl - 1)               # a short block repeats its last scenario
        for j in range(N_GRID):
            P[(P_GRID + j) * L + b] = grid[i, j]
        for j in range(N_GOV):
            P[(P_GOV + j) * L + b] = gov[i, 0, j]
        for j in range(N_PARAMS):
            P[(P_DC + j) * L + b] = dcp[i, 0, j]
        derive_rows(P, P_DC, P_DER, L, b)
        for j in range(n_stp):
            step_times_s[j * L + b] = step_t[i, j]
            step_sizes_mw[j * L + b] = step_mw[i, j]
        if P[(P_GRID + GR_N_GOV) * L + b] >= 1.0:
            W[(W_X + 2) * L + b] = P[(P_GOV + GV_PREF) * L + b]
            W[(W_X + 3) * L + b] = P[(P_GOV + GV_PREF) * L + b]
        dc_initial_state(W, W_X + DC_ROW, P, P_DC, L, b)
        t_event = P[(P_GRID + GR_T_EVENT) * L + b]
        dc_metrics_reset(W, W_DM * L + b, L, t_event)
        grid_metrics_reset(G, b, L, t_event)
        W[W_ALIVE * L + b] = 1.0
        W[W_FTIME * L + b] = np.nan
    was_alive = np.ones(L, dtype=np.bool_)
    h = step_s
    for k in range(n_steps + 1):
        t = k * h
        for b in range(L):                     # step events act from the step at their time
            W[W_DIST * L + b] = 0.0
        for j in range(n_stp):
            for b in range(L):
                size = step_sizes_mw[j * L + b]
                W[W_DIST * L + b] += size if t >= step_times_s[j * L + b] - 1e-9 else 0.0
        for b in range(L):
            was_alive[b] = W[W_ALIVE * L + b] > 0.0
        _first_stage_lanes(P, W, t, h, L)      # and the sample at t
        for st in range(1, 4):
            _stage_lanes(P, W, st, h, L)
        _end_step_lanes(P, W, t, h, k < n_steps, L)
        ring = (k % rocof_lag) * L              # the ring row of this sample, outside the loop
        past_lag = k >= rocof_lag
        for b in range(L):
            grid_metrics_sample_at(G, b, L, R, np.uint64(ring + b), past_lag, t,
                                   lane(W, W_SIG, L, b), lane(P, P_GRID + GR_F0, L, b),
                                   rocof_lag, h)
        if record and k % record_every == 0:     # recording: the lanes live at sample k
            r = k // record_every
            for b in range(nl):
                if not was_alive[b]:
                    continue
                for j in range(N_GRID_SIG):
                    rec[i0 + b, r, j] = W[(W_SIG + j) * L + b]
                if n_dc[i0 + b] > 0:
                    for j in range(N_OUT):
                        rec[i0 + b, r, N_GRID_SIG + j] = W[(W_OUT + j) * L + b]
        n_alive = 0
        for b in range(nl):
            n_alive += 1 if W[W_ALIVE * L + b] > 0.0 else 0
        if n_alive == 0:
            break
    metrics_rows = W_owner[W_DM * L:]          # the ring R is not needed to finish them
    for b in range(nl):
        i = i0 + b
        ok = W_owner[W_ALIVE * L + b] > 0.0
        status[i] = STATUS_OK if ok else STATUS_DIVERGED
        fail_time[i] = W_owner[W_FTIME * L + b]
        write_lane_metrics(G_owner, metrics_rows, L, b, 1, n_dc[i], dcp[i], h, ok, i,
                           metrics_grid, metrics_dc)
    W_owner[0] = 0.0                           # W, G and R are not used after this line
    G_owner[0] = 0.0
    R_owner[0] = 0.0
