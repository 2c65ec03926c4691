"""kernels.prescribed_product_block.run_product_block against
kernels.prescribed_product.run_product_lane lane by lane (itself bit for bit with run_lanes,
tests/test_product_lanes.py): the same record, states, delay ring, held input, step
coefficients and clock as float64 bit patterns, on the product sites of test_product_lanes
and contracted-MW levels of the product site mixed in one group, on its inputs (±0.6 Hz
steps that force product sub-steps in some lanes only, gaps, holds of 0.25/0.7/2.5 s, SOC at
the floor and at soc_max), over 3 chunks carried over and in one pass, for short groups from
various first lanes and for sub-chunk views."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from dcffr.kernels import prescribed as K
from dcffr.kernels.datacenter import N_OUT, dc_eval
from dcffr.kernels.prescribed_block import GROUP_LANES
from dcffr.kernels.prescribed_product import run_product_lane
from dcffr.kernels.prescribed_product_block import (ALL_SLOTS, TWO_SLOTS, run_product_block,
                                                     slots_for, slots_used)
from dcffr.prescribed.engine import PrescribedLanes
from tests.test_product_lanes import SAMPLE_S, _chunks, _dc, _variants


def _sites():
    """The 11 product sites of test_product_lanes, then the product site at 5 other
    contracted-MW levels (their product sub-steps coincide, their need for them not)."""
    levels = [_dc((("gb-dc-lf", 3.0 * s), ("gb-dc-hf", 1.0 * s))) for s in (0.5, 2, 3, 4, 5)]
    return _variants() + levels


#: the lanes of the product site's contracted-MW levels (a short group from lane 11)
LEVELS = slice(11, 16)


def _fresh():
    dcs = _sites()
    return PrescribedLanes(dcs, SAMPLE_S, trace=[b % 2 for b in range(len(dcs))])


def _state(pl):
    return dict(x=pl.x.copy(), clock=pl.clock.copy(), ring=pl.ring.copy(),
                held=pl.held.copy(), coef=pl.coef.copy())


def _bits(a):
    return np.ascontiguousarray(a, dtype=np.float64).view(np.int64)


def _same(a, b):
    np.testing.assert_array_equal(_bits(a), _bits(b), strict=True)


def _by_lane(pl, chunks):
    """run_product_lane for each lane from the chunk's first clock, chunk by chunk."""
    recs = []
    for df, hold in chunks:
        rec = np.full((K.N_REC, pl.lanes, hold.size), np.nan)
        clock0 = pl.clock.copy()
        for b in range(pl.lanes):
            clock = clock0.copy()
            run_product_lane(pl.p, pl.lanes, b, df, pl.trace, hold, pl.max_step_s, pl.x,
                             clock, pl.ring, pl.held, pl.coef, rec)
        pl.clock[:] = clock
        recs.append(rec)
    return recs, _state(pl)


def _by_block(pl, chunks, b0, nb, slots=None):
    """run_product_block for lanes b0..b0 + nb - 1, chunk by chunk (``slots``: default
    slots_for the lanes)."""
    slots = slots_for(pl.p, pl.lanes, b0, nb) if slots is None else slots
    recs = []
    for df, hold in chunks:
        rec = np.full((K.N_REC, pl.lanes, hold.size), np.nan)
        run_product_block(pl.p, pl.lanes, b0, nb, df, pl.trace, hold, pl.max_step_s, pl.x,
                          pl.clock, pl.ring, pl.held, pl.coef, rec, slots)
        recs.append(rec)
    return recs, _state(pl)


def _check_lanes(ref, got, b0, nb):
    (recs, state), (got_recs, got_state) = ref, got
    lanes = state["held"].size
    for r, g in zip(recs, got_recs):
        _same(g[:, b0:b0 + nb], r[:, b0:b0 + nb])
        assert np.isnan(g[:, :b0]).all() and np.isnan(g[:, b0 + nb:]).all()
    for key in ("x", "coef"):
        _same(got_state[key].reshape(-1, lanes)[:, b0:b0 + nb],
              state[key].reshape(-1, lanes)[:, b0:b0 + nb])
    _same(got_state["ring"][b0:b0 + nb], state["ring"][b0:b0 + nb])
    _same(got_state["held"][b0:b0 + nb], state["held"][b0:b0 + nb])


@pytest.fixture(scope="module")
def chunks():
    return _chunks(3, 2400)


@pytest.fixture(scope="module")
def reference(chunks):
    return _by_lane(_fresh(), chunks)


def test_sites_fill_two_groups():
    pl = _fresh()
    assert pl.lanes == 2 * GROUP_LANES


def test_lanes_of_two_services_step_two_slots(reference, chunks):
    """Lanes that sell at most two services step their first two slots (a second compiled
    version), others all: both kinds are among the calls compared bit for bit below (lane 5
    sells three services); the lanes of two services give the same bits either way."""
    pl = _fresh()
    assert slots_used(pl.p, pl.lanes, 0, 8) == 3 and slots_for(pl.p, pl.lanes, 0, 8) == ALL_SLOTS
    assert slots_used(pl.p, pl.lanes, 6, 10) == 2
    assert slots_for(pl.p, pl.lanes, 6, 10) == TWO_SLOTS != ALL_SLOTS
    assert slots_used(pl.p, pl.lanes, 3, 1) == 1
    for slots in (TWO_SLOTS, ALL_SLOTS):
        _check_lanes(reference, _by_block(_fresh(), chunks, 6, 10, slots), 6, 10)


def test_inputs_need_substeps_in_some_lanes_only(chunks):
    """Within each group some samples need product sub-steps in some lanes and not in
    others (the per-lane fall-back); in the group of the contracted-MW levels (lanes 11..15,
    test_short_groups' b0 = 11, nb = 5) several in all its lanes (the group's sub-steps): each
    lane's decision by kernels.prescribed._needs_substeps (the general path's) on its states
    stepped by run_product_lane sample by sample."""
    df, hold = chunks[0]
    n = 1500
    flags = np.zeros((2 * GROUP_LANES, n), dtype=bool)
    for b, dc in enumerate(_sites()):
        pl = PrescribedLanes([dc], SAMPLE_S)
        dx, out = np.zeros_like(pl.x), np.zeros(N_OUT)
        row = np.ascontiguousarray(df[b % 2:b % 2 + 1])
        rec = np.empty((K.N_REC, 1, 1))
        for k in range(n):
            dc_eval(pl.x, 0, pl.p, 0, row[:, k], 0, pl.held, 0, dx, out, 0, 1)
            flags[b, k] = hold[k] > 0.0 and K._needs_substeps(pl.p, pl.x, dx, out, 1, 0,
                                                               hold[k])
            run_product_lane(pl.p, 1, 0, row[:, k:k + 1], pl.trace, hold[k:k + 1],
                             pl.max_step_s, pl.x, pl.clock, pl.ring, pl.held, pl.coef, rec)
    for g in range(0, 2 * GROUP_LANES, GROUP_LANES):
        f = flags[g:g + GROUP_LANES]
        assert (f.any(axis=0) & ~f.all(axis=0)).sum() > 10
    levels = flags[LEVELS]                    # the short group of the contracted-MW levels
    assert levels.all(axis=0).sum() >= 5
    assert (levels.any(axis=0) & ~levels.all(axis=0)).sum() > 0


def test_all_lanes_in_one_call_equal_lane_by_lane(reference, chunks):
    got = _by_block(_fresh(), chunks, 0, 2 * GROUP_LANES)
    _check_lanes(reference, got, 0, 2 * GROUP_LANES)
    _same(got[1]["clock"], reference[1]["clock"])


def test_one_pass_equals_three_chunks(reference, chunks):
    """One call over the three chunks joined: the chunked lane-by-lane result."""
    whole = [(np.concatenate([c[0] for c in chunks], axis=1),
              np.concatenate([c[1] for c in chunks]))]
    recs, state = reference
    got_recs, got = _by_block(_fresh(), whole, 0, 2 * GROUP_LANES)
    _same(got_recs[0], np.concatenate(recs, axis=2))
    for key in ("x", "coef", "ring", "held", "clock"):
        _same(got[key], state[key])


@pytest.mark.parametrize("b0, nb", [(b0, nb) for nb in range(1, 17)
                                     for b0 in sorted({0, 16 - nb, (5 * nb) % (17 - nb)})])
def test_short_groups_equal_lane_by_lane(reference, chunks, b0, nb):
    """nb = 1..16 lanes from various first lanes (short groups repeat their last lane), the
    other lanes untouched; the clock as the last lane's call leaves it."""
    got = _by_block(_fresh(), chunks, b0, nb)
    _check_lanes(reference, got, b0, nb)
    pl = _fresh()
    for df, hold in chunks:                   # the clock: lane b0 + nb - 1 alone
        rec = np.empty((K.N_REC, pl.lanes, hold.size))
        run_product_lane(pl.p, pl.lanes, b0 + nb - 1, df, pl.trace, hold, pl.max_step_s,
                         pl.x, pl.clock, pl.ring, pl.held, pl.coef, rec)
    _same(got[1]["clock"], pl.clock)


def test_sub_chunk_views_equal_whole_chunks(reference, chunks):
    """Sub-chunks ``a:e`` of each chunk (views of the input, hold and record, one clock
    carried through them, as a replay's task passes them)."""
    pl = _fresh()
    b0, nb = 3, 11
    got_recs = []
    for df, hold in chunks:
        rec = np.full((K.N_REC, pl.lanes, hold.size), np.nan)
        for a in range(0, hold.size, 700):
            e = min(a + 700, hold.size)
            run_product_block(pl.p, pl.lanes, b0, nb, df[:, a:e], pl.trace, hold[a:e],
                              pl.max_step_s, pl.x, pl.clock, pl.ring, pl.held, pl.coef,
                              rec[:, :, a:e], slots_for(pl.p, pl.lanes, b0, nb))
        got_recs.append(rec)
    _check_lanes(reference, (got_recs, _state(pl)), b0, nb)


@pytest.mark.parametrize("threads", [1, 2])
def test_prescribed_lanes_run_uses_the_block(reference, chunks, threads):
    """PrescribedLanes.run of the 16 product lanes (prescribed_run: blocks of product lanes
    through run_product_block, on numba's threads): the lane-by-lane result."""
    old = numba.get_num_threads()
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    try:
        pl = _fresh()
        assert pl.product_blocks.all() and (np.diff(pl.blocks) >= 2).all()
        got_recs = [pl.run(df, hold).copy() for df, hold in chunks]
    finally:
        numba.set_num_threads(old)
    _check_lanes(reference, (got_recs, _state(pl)), 0, pl.lanes)
