"""The replay's fold fused into the SIMD block (kernels.replay_stats.step_fold_lanes: each
group's 256-sample buffer folded as it fills, no record) against the record path (the
record of the chunk by PrescribedLanes.run, then fold_chunk over it in one span): the same
bits for every accumulator, the SOC feed, the lanes' states, over chunks whose buckets and
activations run across the buffer's flushes; and a replay's outputs either way."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from dcffr.io.frequency import frequency_profile
from dcffr.kernels import replay_stats as K
from dcffr.kernels.datacenter import O_SOC
from dcffr.kernels.prescribed import N_REC
from dcffr.kernels.prescribed_block import REC_SAMPLES
from dcffr.models.datacenter import ControlParams, DataCenter, MeasurementParams, UpsParams
from dcffr.prescribed.engine import PrescribedLanes
from dcffr.params import ScenarioError
from dcffr.replay.run import Site, check_site_step, replay

from test_prescribed_block import SAMPLE_S, _chunks, _same_bits, _variants

BUCKET = 37            #: samples per series bucket: buckets straddle the flushes (256)


def _accumulators(dcs, n: int) -> dict:
    lanes = len(dcs)
    acc = np.zeros((K.N_ACC, lanes))
    acc[K.A_REBOUND] = acc[K.A_IT_REBOUND] = -np.inf
    acc[K.A_OPEN_START] = np.nan
    return dict(acc=acc, ups_hist=np.zeros((lanes, 40)), backlog_hist=np.zeros((lanes, 1202)),
                durations=np.full((lanes, (n + 1) // 2 + 1), np.nan),
                n_durations=np.zeros(lanes, np.int64), energy=np.zeros((K.N_ENERGY, lanes)),
                soc_range=np.vstack((np.full(lanes, np.inf), np.full(lanes, -np.inf))),
                series=np.full((lanes, len(K.SERIES_ROWS), 3, -(-n // BUCKET)), np.nan))


def _fold_args(dcs, clock_s: float, a: dict) -> tuple:
    return (clock_s, np.array([d.power_mw for d in dcs]),
            np.array([d.it_power_mw() for d in dcs]),
            np.array([-d.ups_charge_max_mw() for d in dcs]),
            np.array([d.ups_power_max_mw() for d in dcs]), 1e-9, np.zeros(len(dcs), bool),
            np.array([d.ups.soc_min + 1e-3 for d in dcs]), BUCKET, a["acc"], a["ups_hist"],
            a["backlog_hist"], a["durations"], a["n_durations"], a["energy"], a["soc_range"],
            a["series"])


def _by_record(dcs, trace, chunks) -> list[dict]:
    """Per chunk: the record of the whole chunk, folded by fold_chunk (one span per lane)."""
    pl = PrescribedLanes(dcs, SAMPLE_S, trace=trace)
    a = _accumulators(dcs, chunks[0][1].size)
    out, clock_s = [], 0.0
    for df, hold in chunks:
        rec = pl.run(df, hold).copy()
        K.fold_chunk(0, len(dcs), rec, hold, *_fold_args(dcs, clock_s, a))
        clock_s += hold.sum()
        out.append({**{k: v.copy() for k, v in a.items()}, "soc": rec[O_SOC].copy(),
                    "x": pl.x.copy(), "clock": pl.clock.copy()})
    return out


def _fused(dcs, trace, chunks, width: int) -> list[dict]:
    """Per chunk: step_fold_lanes over tasks of ``width`` lanes (as replay.run does)."""
    pl = PrescribedLanes(dcs, SAMPLE_S, trace=trace)
    lanes = len(dcs)
    a = _accumulators(dcs, chunks[0][1].size)
    out, clock_s = [], 0.0
    for df, hold in chunks:
        n = hold.size
        soc = np.full((lanes, n), np.nan)
        step = pl.lane_args(df, hold, np.empty((N_REC, lanes, min(K.SUB_CHUNK_SAMPLES, n))))
        fold = _fold_args(dcs, clock_s, a)
        for b0 in range(0, lanes, width):
            K.step_fold_lanes(b0, min(b0 + width, lanes), *step, soc, *fold)
        pl.lanes_stepped()
        clock_s += hold.sum()
        out.append({**{k: v.copy() for k, v in a.items()}, "soc": soc,
                    "x": pl.x.copy(), "clock": pl.clock.copy()})
    return out


@pytest.fixture(scope="module")
def reference():
    dcs = _variants()
    trace = np.arange(len(dcs)) % 2
    # 1 500 samples: 5 full flushes and a short one per chunk, three chunks carried over
    chunks = _chunks(3, 1500, seed=4)
    return dcs, trace, chunks, _by_record(dcs, trace, chunks)


def test_buckets_and_activations_cross_the_flushes(reference):
    """Otherwise the comparison below would not test the carry across flushes: buckets of
    37 samples straddle the flushes every 256, and lanes are active across a flush."""
    dcs, trace, chunks, ref = reference
    n = chunks[0][1].size
    assert n > 5 * REC_SAMPLES and REC_SAMPLES % BUCKET
    assert (ref[-1]["acc"][K.A_ACTIVATIONS] >= 3).sum() >= 8
    assert (ref[-1]["n_durations"] > 0).sum() >= 8


@pytest.mark.parametrize("width", [8, 3, 16])
def test_fused_fold_equals_the_record_folded_in_one_span(reference, width):
    """Tasks of 8 lanes (replay.run's), 3 (short groups) and 16 (two groups in one task),
    with one-lane tasks at the end for width 3 (16 = 5 × 3 + 1: run_one_lane's sub-chunks):
    every accumulator, the SOC feed, states and clock as the record path's, bit for bit,
    chunk after chunk."""
    dcs, trace, chunks, ref = reference
    got = _fused(dcs, trace, chunks, width)
    for c, (r, g) in enumerate(zip(ref, got)):
        for key in r:
            assert _same_bits(r[key], g[key]), (c, key)


def _replay_sites() -> list[Site]:
    """10 plain sites: the variants a 1 s replay accepts (check_site_step), one delayed and
    filtered, one ups_only."""
    dcs = [DataCenter(measurement=MeasurementParams(delay_s=2.0, filter_tau_s=0.5)),
           DataCenter(control=ControlParams(strategy="ups_only", deadband_hz=0.01),
                      ups=UpsParams(k_mw_per_hz=15.0, energy_mwh=2.0))]
    for dc in _variants():
        try:
            check_site_step(Site(name="v", datacenters=(dc,)), 1.0)
        except ScenarioError:
            continue
        dcs.append(dc)
    assert len(dcs) >= 10
    return [Site(name=f"s{k}", datacenters=(dc,)) for k, dc in enumerate(dcs[:10])]


def test_replay_fused_equals_the_record_path(monkeypatch):
    """replay() of 10 plain sites (tasks of 8 and 2 lanes) over chunks of 994 samples
    (flushes at 256, 512, 768, then the chunk's end), buckets of 7 samples: the summaries and
    the downsampled series of the record path (PrescribedLanes.run, fold_chunk), exactly."""
    rng = np.random.default_rng(9)
    n = 3_333
    t = np.arange(n, dtype=float)
    f = 50.0 + 0.15 * np.sin(2 * np.pi * t / 97.0) * (rng.random(n) < 0.8) \
        + 0.02 * rng.standard_normal(n)
    rec = frequency_profile(t, f)
    sites = _replay_sites()
    fused = replay(rec, sites, buckets=477, chunk_samples=1_000)
    monkeypatch.setattr(PrescribedLanes, "all_fast", property(lambda self: False))
    recorded = replay(rec, sites, buckets=477, chunk_samples=1_000)
    assert len(fused.timeseries) == 477 and fused.timeseries["time_s"].iloc[1] == 7.0
    assert sum(s["activations"] >= 10 for s in fused.summaries) >= 8
    assert fused.summaries == recorded.summaries
    pd.testing.assert_frame_equal(fused.timeseries, recorded.timeseries, check_exact=True)
