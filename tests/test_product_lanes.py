"""kernels.prescribed_product.run_product_lane (a product lane with its states in registers)
against kernels.prescribed.run_lanes (the general path, the reference), bit for bit: the
states, record, delay ring, held input, step coefficients and clock of each lane, on product
sites with curve and step products of the library, frequency swings that force product
sub-steps, step products whose hold ends within a sample and which re-arm, a delayed and
filtered controller input, zero holds (gaps), SOC at the floor and at soc_max, lanes of
different contracted MW in one call, chunked and in one pass."""

from __future__ import annotations

import numpy as np
import pytest

from dcffr.kernels import prescribed as K
from dcffr.kernels.datacenter import O_ACTIVE, P_SLOT0, SL_HOLD_S
from dcffr.prescribed.engine import PrescribedLanes
from dcffr.scenario import scenario_from_dict

SAMPLE_S = 0.5


def _dc(services, ups=None, control=None, measurement=None, **extra):
    """A 20 MW product site selling ``services`` ((product, contracted MW), ...)."""
    dc = {"power_mw": 20.0, "ups": {"energy_mwh": 20.0, "soc_initial": 0.5, "soc_max": 0.9,
                                    **(ups or {})},
          "control": {"strategy": "product",
                      "service": [{"product": p, "contracted_mw": mw} for p, mw in services],
                      **(control or {})}, **extra}
    if measurement:
        dc["measurement"] = measurement
    return scenario_from_dict({"grid": {"f_nominal_hz": 50.0}, "datacenter": dc}
                              ).datacenters[0]


def _variants():
    lf_hf = (("gb-dc-lf", 3.0), ("gb-dc-hf", 1.0))
    return [
        _dc(lf_hf),                                                   # the product site
        _dc((("gb-dc-lf", 7.0), ("gb-dc-hf", 5.0))),                  # another contracted MW
        _dc((("gb-dc-lf", 12.0), ("gb-dc-hf", 9.0)), control={"allocation": "it_first"}),
        _dc((("nordic-ffr-49.7", 4.0),)),                             # step product
        _dc((("ds3-ffr", 3.0), ("gb-dc-hf", 1.0)), control={"allocation": "proportional"}),
        _dc((("gb-dm-lf", 2.0), ("gb-dr-hf", 2.0), ("nordic-fcrn", 1.0))),
        _dc(lf_hf, measurement={"delay_s": 1.0, "filter_tau_s": 0.3}),   # delayed, filtered
        _dc(lf_hf, measurement={"filter_tau_s": 0.4}),
        _dc((("gb-dc-lf", 6.0),), ups={"energy_mwh": 0.2, "soc_initial": 0.25}),  # floor
        _dc((("gb-dc-hf", 6.0),), ups={"energy_mwh": 0.2, "soc_initial": 0.88}),  # soc_max
        _dc((("nordic-ffr-49.5", 5.0), ("gb-dc-hf", 2.0)), ups={"energy_mwh": 0.3}),
    ]


def _chunks(n_chunks, n, seed=0):
    """(df_hz (2, n), hold_s (n,)) per chunk: noise of ±0.1 Hz, steps to -0.6 and +0.6 Hz and
    back (the requests far from their targets: sub-steps), gaps (0 holds), runs of holds of
    0.25, 0.7 and 2.5 s (sub-steps of a 1 s step)."""
    rng = np.random.default_rng(seed)
    out = []
    for c in range(n_chunks):
        t = np.arange(n) * SAMPLE_S
        df = 0.1 * np.tanh(rng.standard_normal((2, n)).cumsum(axis=1) / 20.0)
        for t0, size in ((60.0 + 17 * c, -0.6), (400.0, 0.6), (900.0 - 50 * c, -0.35)):
            df += np.where((t >= t0) & (t < t0 + 40.0), size, 0.0)[None, :]
        df[1] *= -0.8
        hold = np.full(n, SAMPLE_S)
        hold[rng.random(n) < 0.03] = 0.0
        hold[n // 5:n // 5 + 40] = 0.25
        hold[n // 3:n // 3 + 30] = 0.7
        hold[n // 2:n // 2 + 20] = 2.5
        out.append((df, hold))
    return out


def _reference(dc, row, chunks):
    """One lane by run_lanes (the general path), chunk by chunk: its records and states."""
    pl = PrescribedLanes([dc], SAMPLE_S)
    recs = []
    for df, hold in chunks:
        rec = np.full((K.N_REC, 1, hold.size), np.nan)
        K.run_lanes(pl.p, 1, np.ascontiguousarray(df[row:row + 1]), pl.trace, hold,
                    pl.max_step_s, pl.x, pl.clock, pl.ring, pl.held, pl.coef, rec,
                    pl.meas_state, pl.meas_ring)
        recs.append(rec[:, 0])
    return recs, pl


def _same(a, b):
    np.testing.assert_array_equal(a, b, strict=True)


@pytest.fixture(scope="module")
def chunks():
    return _chunks(3, 2400)


@pytest.fixture(scope="module")
def references(chunks):
    return [_reference(dc, b % 2, chunks) for b, dc in enumerate(_variants())]


def test_inputs_exercise_the_product_branches(references):
    """The inputs reach what the comparison must cover: activations, a step product's hold
    and its re-arm."""
    recs, pl = references[3]
    active = np.concatenate([r[O_ACTIVE] for r in recs])
    assert 0 < active.sum() < active.size
    hold = pl.p[P_SLOT0 + SL_HOLD_S]
    assert hold % SAMPLE_S != 0.0                    # the hold ends within a sample


@pytest.mark.parametrize("split", [False, True])
def test_lanes_of_one_call_equal_run_lanes(chunks, references, split):
    """All variants in one PrescribedLanes (prescribed_run: a product lane per block), in
    three chunks or one pass: each lane as run_lanes alone, bit for bit."""
    dcs = _variants()
    trace = [b % 2 for b in range(len(dcs))]
    pl = PrescribedLanes(dcs, SAMPLE_S, trace=trace)
    assert pl.product_blocks.all()
    if split:
        parts = chunks
    else:
        parts = [(np.concatenate([c[0] for c in chunks], axis=1),
                  np.concatenate([c[1] for c in chunks]))]
    recs = [pl.run(df, hold).copy() for df, hold in parts]
    rec = np.concatenate(recs, axis=2)
    for b, (ref_recs, ref) in enumerate(references):
        _same(rec[:, b], np.concatenate(ref_recs, axis=1))
        n_states = ref.x.size
        _same(pl.x.reshape(n_states, -1)[:, b], ref.x)
        dd = ref.ring.shape[1]
        _same(pl.ring[b, :dd], ref.ring[0])
        _same(pl.held[b], ref.held[0])
        _same(pl.coef.reshape(-1, len(dcs))[:, b], ref.coef)
    assert pl.clock[K.C_SAMPLE] == references[0][1].clock[K.C_SAMPLE]


@pytest.mark.parametrize("b", range(len(_variants())))
def test_one_lane_equals_run_lanes(chunks, references, b):
    """A site of one product lane (PrescribedLanes.run: run_product_lane called directly),
    chunk by chunk: run_lanes' record and every carried state, the clock too."""
    dc = _variants()[b]
    pl = PrescribedLanes([dc], SAMPLE_S)
    ref_recs, ref = references[b]
    for (df, hold), ref_rec in zip(chunks, ref_recs):
        rec = pl.run(np.ascontiguousarray(df[b % 2:b % 2 + 1]), hold)
        _same(rec[:, 0], ref_rec)
    for name in ("x", "clock", "ring", "held", "coef"):
        _same(getattr(pl, name), getattr(ref, name))


def test_step_product_holds_and_rearms(references):
    """The step product's timer ran past its hold and was re-armed (reset) within the run."""
    recs, pl = references[3]
    active = np.concatenate([r[O_ACTIVE] for r in recs])
    # after its hold the target is 0 until the timer is reset at rearm_s: a second
    # activation needs the re-arm
    assert (np.diff(active) > 0).sum() >= 2
