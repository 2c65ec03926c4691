"""kernels.prescribed_block.run_plain_block against kernels.prescribed.run_one_lane, lane by
lane: the same states, record, clock, delay ring, held input and step coefficients, bit for
bit, on site variants that exercise every branch of the plain-lane model, over several
chunks with gaps (zero holds), holds that need sub-steps and UPS zero crossings."""

from __future__ import annotations

import numpy as np
import pytest

from dcffr.kernels import prescribed as K
from dcffr.kernels.datacenter import O_P_UPS, O_SOC
from dcffr.kernels.prescribed_block import GROUP_LANES, run_plain_block
from dcffr.models.datacenter import (ControlParams, CoolingParams, DataCenter, ItParams,
                                     MeasurementParams, UpsParams)
from dcffr.prescribed.engine import PrescribedLanes

SAMPLE_S = 0.5


def _variants() -> list[DataCenter]:
    """16 plain sites (no product controller, ideal meter) that differ in every branch."""
    return [
        DataCenter(),
        DataCenter(control=ControlParams(strategy="ups_only")),
        DataCenter(control=ControlParams(strategy="none")),
        DataCenter(measurement=MeasurementParams(delay_s=1.0)),
        DataCenter(measurement=MeasurementParams(filter_tau_s=0.4)),
        DataCenter(measurement=MeasurementParams(filter_tau_s=0.3, delay_s=1.5)),
        DataCenter(control=ControlParams(deadband_kind="continuous", deadband_hz=0.01)),
        DataCenter(ups=UpsParams(allow_export=False, k_mw_per_hz=200.0)),
        DataCenter(ups=UpsParams(energy_mwh=0.05, k_mw_per_hz=60.0)),
        DataCenter(ups=UpsParams(soc_initial=0.25, soc_min=0.2, recharge_power_mw=3.0)),
        DataCenter(ups=UpsParams(backup_reserve_mwh=2.0, soc_initial=0.45)),
        DataCenter(ups=UpsParams(soc_taper=0.1, energy_mwh=0.5, k_mw_per_hz=40.0)),
        DataCenter(it=ItParams(scheduler=False)),
        DataCenter(cooling=CoolingParams(tau_s=0.0)),
        DataCenter(ups=UpsParams(tau_s=2.0, k_mw_per_hz=30.0),
                   control=ControlParams(deadband_hz=0.0)),
        DataCenter(it=ItParams(tau_s=0.5, catchup_mw=0.2, backlog_taper_mwh=1e-2),
                   control=ControlParams(strategy="ups_only", deadband_hz=0.005)),
    ]


def _chunks(n_chunks: int, n: int, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """(df_hz (2, n), hold_s (n,)) per chunk: 50 mHz noise with events that swing it through
    ±0.3 Hz (UPS zero crossings), holds of SAMPLE_S with gaps (0), runs of short holds and
    holds of 0.7 and 2.5 s (sub-steps of a 1 s maximum step)."""
    rng = np.random.default_rng(seed)
    out = []
    for c in range(n_chunks):
        t = np.arange(n) * SAMPLE_S
        df = 0.05 * rng.standard_normal((2, n)).cumsum(axis=1) / np.sqrt(np.arange(1, n + 1))
        df += 0.3 * np.sin(2 * np.pi * t / (40.0 + 13.0 * c))[None, :] * (rng.random(n) < 0.6)
        df[1] *= -0.7
        hold = np.full(n, SAMPLE_S)
        hold[rng.random(n) < 0.03] = 0.0
        hold[n // 5:n // 5 + 40] = 0.25
        hold[n // 3:n // 3 + 30] = 0.7
        hold[n // 2:n // 2 + 20] = 2.5
        out.append((df, hold))
    return out


def _fresh(dcs, trace):
    return PrescribedLanes(dcs, SAMPLE_S, trace=trace)


def _state(pl: PrescribedLanes) -> dict:
    return dict(x=pl.x.copy(), clock=pl.clock.copy(), ring=pl.ring.copy(),
                held=pl.held.copy(), coef=pl.coef.copy())


def _by_lane(pl: PrescribedLanes, chunks) -> tuple[list[np.ndarray], dict]:
    recs = []
    for df, hold in chunks:
        rec = np.full((K.N_REC, pl.lanes, hold.size), np.nan)
        clock0 = pl.clock.copy()
        for b in range(pl.lanes):
            clock = clock0.copy()
            K.run_one_lane(pl.p, pl.lanes, b, df, pl.trace, hold, pl.max_step_s, pl.x, clock,
                           pl.ring, pl.held, pl.coef, rec)
        pl.clock[:] = clock
        recs.append(rec)
    return recs, _state(pl)


def _by_block(pl: PrescribedLanes, chunks, b0: int, nb: int) -> tuple[list[np.ndarray], dict]:
    recs = []
    for df, hold in chunks:
        rec = np.full((K.N_REC, pl.lanes, hold.size), np.nan)
        run_plain_block(pl.p, pl.lanes, b0, nb, df, pl.trace, hold, pl.max_step_s, pl.x,
                        pl.clock, pl.ring, pl.held, pl.coef, rec)
        recs.append(rec)
    return recs, _state(pl)


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal as float64 bit patterns (NaN where unwritten included), up to the sign of a
    zero (fast-math's nsz: max(-0, 0) may give either)."""
    a = np.where(a == 0.0, 0.0, a)
    b = np.where(b == 0.0, 0.0, b)
    return np.array_equal(a.view(np.int64), b.view(np.int64))


@pytest.fixture(scope="module")
def reference():
    dcs = _variants()
    trace = np.arange(len(dcs)) % 2
    chunks = _chunks(3, 1500)
    return dcs, trace, chunks, _by_lane(_fresh(dcs, trace), chunks)


def test_variants_exercise_the_crossing_and_the_limits(reference):
    """The reference run has UPS zero crossings in most lanes and lanes at their SOC limits
    (otherwise the test below would not test the scalar crossing or the limits)."""
    dcs, trace, chunks, (recs, _) = reference
    p_ups = np.concatenate([r[O_P_UPS] for r in recs], axis=1)
    crossings = (p_ups[:, 1:] * p_ups[:, :-1] < 0.0).sum(axis=1)
    assert (crossings > 0).sum() >= 10
    soc = np.concatenate([r[O_SOC] for r in recs], axis=1)
    assert soc.min() < 0.21 and soc.max() >= 0.8 - 1e-12


def test_all_lanes_in_one_block_equal_lane_by_lane(reference):
    dcs, trace, chunks, (recs, state) = reference
    got_recs, got = _by_block(_fresh(dcs, trace), chunks, 0, len(dcs))
    for r, g in zip(recs, got_recs):
        assert _same_bits(r, g)
    for key in state:
        assert _same_bits(state[key], got[key]), key


@pytest.mark.parametrize("nb", range(1, 17))
def test_partial_blocks_equal_lane_by_lane(reference, nb):
    """nb = 1..16 lanes from lane 16 - nb (short groups pad with their last lane), the
    other lanes untouched."""
    dcs, trace, chunks, (recs, state) = reference
    b0 = len(dcs) - nb
    got_recs, got = _by_block(_fresh(dcs, trace), chunks, b0, nb)
    for r, g in zip(recs, got_recs):
        assert _same_bits(r[:, b0:], g[:, b0:])
        assert np.isnan(g[:, :b0]).all()
    lanes = len(dcs)
    for key in ("x", "coef"):
        rows = state[key].reshape(-1, lanes)
        grows = got[key].reshape(-1, lanes)
        assert _same_bits(rows[:, b0:], grows[:, b0:]), key
    assert _same_bits(state["ring"][b0:], got["ring"][b0:])
    assert _same_bits(state["held"][b0:], got["held"][b0:])
    assert _same_bits(state["clock"], got["clock"])


def test_group_width_is_covered():
    assert GROUP_LANES < 16        # the 16-lane case above runs more than one group


@pytest.mark.parametrize("threads", [1, 2])
def test_prescribed_run_fast_blocks_equal_lane_by_lane(reference, threads):
    """PrescribedLanes.run (kernels.prescribed.prescribed_run: its fast blocks go through
    run_plain_block, on numba's threads) gives the lane-by-lane result."""
    import numba

    dcs, trace, chunks, (recs, state) = reference
    old = numba.get_num_threads()
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    try:
        pl = _fresh(dcs, trace)
        assert pl.all_fast and pl.blocks.size - 1 == numba.get_num_threads()
        got_recs = [pl.run(df, hold).copy() for df, hold in chunks]
    finally:
        numba.set_num_threads(old)
    for r, g in zip(recs, got_recs):
        assert _same_bits(r, g)
    got = _state(pl)
    for key in state:
        assert _same_bits(state[key], got[key]), key


def test_sub_chunk_views_equal_whole_chunks(reference):
    """Sub-chunks of a chunk (views of the input and of the record, as a replay's
    step-then-fold loop passes them) give the whole chunks' results."""
    dcs, trace, chunks, (recs, state) = reference
    pl = _fresh(dcs, trace)
    b0, nb = 3, 11
    for (df, hold), r in zip(chunks, recs):
        rec = np.full((K.N_REC, pl.lanes, hold.size), np.nan)
        for a in range(0, hold.size, 700):
            e = min(a + 700, hold.size)
            run_plain_block(pl.p, pl.lanes, b0, nb, df[:, a:e], pl.trace, hold[a:e],
                            pl.max_step_s, pl.x, pl.clock, pl.ring, pl.held, pl.coef,
                            rec[:, :, a:e])
        assert _same_bits(r[:, b0:b0 + nb], rec[:, b0:b0 + nb])
    got = _state(pl)
    lanes = len(dcs)
    assert _same_bits(state["x"].reshape(-1, lanes)[:, b0:b0 + nb],
                      got["x"].reshape(-1, lanes)[:, b0:b0 + nb])
    assert _same_bits(state["clock"], got["clock"])
