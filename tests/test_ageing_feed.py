"""The replay's cycling feed: one compiled pass per chunk counts the rainflow cycles and cuts the
ageing segments (dcffr.replay.battery.CyclingStream, dcffr.kernels.battery.cycling_scan).

References: the ``rainflow`` package (ASTM E1049-85 counting, bit-exact counts), a plain Python
statement of the segment rule, a hand-computed triangle wave, and the stream's own one-pass
result for every chunking.
"""

from __future__ import annotations

import numpy as np
import pytest
import rainflow

from dcffr.kernels import battery as kb
from dcffr.models.datacenter import UpsParams
from dcffr.replay import battery as bat

LFP = bat.CELL_MODELS["lfp"]
EDGES = (0.0, 0.01, 0.1, 0.25, 0.5, 0.75)      # ranges above 0.75 are not counted


def _package_histogram(x, edges):
    cycles = list(rainflow.extract_cycles(x)) if x.size > 1 else []
    ranges = np.array([c[0] for c in cycles])
    counts = np.array([c[2] for c in cycles])
    return np.histogram(ranges, bins=np.asarray(edges), weights=counts)[0]


def _series(kind, n, rng):
    """Random and adversarial SOC series (exact binary steps where ties and edges matter)."""
    if kind == "walk":
        return np.clip(0.5 + np.cumsum(rng.normal(0, 0.01, n)), 0, 1)
    if kind == "plateaus":
        return np.clip(0.5 + np.round(np.cumsum(rng.normal(0, 0.02, n)), 2), 0, 1)
    if kind == "ties":            # equal ranges: the three-point rule's boundary (>=)
        return np.resize([0.25, 0.75, 0.25, 0.75, 0.5, 0.75, 0.5], n)
    if kind == "edges":           # ranges exactly on bin edges, 0.75 (the last) and 1 (beyond)
        return np.asarray(rng.choice([0.0, 0.25, 0.5, 0.75, 1.0], n), dtype=float)
    if kind == "decay":           # a growing rainflow residue (the stack grows)
        return 0.5 + 0.45 * np.cos(np.arange(n) * 1.3) * np.linspace(1, 1e-3, n)
    if kind == "grow":            # a shrinking residue
        return 0.5 + 0.45 * np.cos(np.arange(n) * 1.3) * np.linspace(1e-3, 1, n)
    if kind == "flat":
        return np.full(n, 0.5)
    return np.linspace(0.2, 0.8, n)                                          # monotonic


def _chunks(n, rng, parts):
    return np.split(np.arange(n), np.sort(rng.integers(0, n + 1, parts)))   # empty ones too


KINDS = ("walk", "plateaus", "ties", "edges", "decay", "grow", "flat", "ramp")


@pytest.mark.parametrize("kind", KINDS)
def test_streamed_rainflow_counts_equal_the_package(kind):
    rng = np.random.default_rng(len(kind))
    for n in (1, 2, 3, 17, 400, 5000):
        x = _series(kind, n, rng)
        ref = _package_histogram(x, EDGES)
        for parts in (0, 1, 7):
            stream = bat.CyclingStream(LFP, bin_edges=EDGES)
            for idx in _chunks(n, rng, parts):
                stream.add(np.ascontiguousarray(x[idx]), np.ones(idx.size), np.array([25.0]))
                stream.histogram()                   # a look in between changes nothing
            np.testing.assert_array_equal(stream.histogram(), ref, err_msg=f"{kind} {n} {parts}")


def test_histogram_bin_rule_is_numpys():
    edges = np.array(EDGES)
    counts = np.zeros(edges.size - 1)
    values = np.concatenate([edges, [-1e-300, 1e-12, 0.3, 0.7499999, 0.7500001, 1.0]])
    for v in values:
        kb._histogram_add.py_func(v, 1.0, edges, counts)
    np.testing.assert_array_equal(counts, np.histogram(values, bins=edges)[0])


def _reference_segments(x, dt, temp, max_s, max_efc, block_s):
    """The segment rule of cycling_scan in plain Python over the whole series (interval j:
    x[j] -> x[j+1] held dt[j]); returns (5, segments) and per segment the time-weighted block
    means of SOC and temperature [K] ((2, segments); 0 for a segment holding no time)."""
    segs, means = [], []
    seg = dict(dt=0.0, efc=0.0, lo=x[0], hi=x[0], crate=0.0, chg=0.0, chg_t=0.0, steps=0)
    blk = [0.0, 0.0, 0.0]
    blocks = []                    # (dt, soc mean, temp mean) of the open segment

    def close_block():
        if blk[0] > 0:
            blocks.append((blk[0], blk[1] / blk[0], blk[2] / blk[0]))
        blk[:] = [0.0, 0.0, 0.0]

    def close_segment(start):
        close_block()
        d = seg["dt"]
        segs.append([d, seg["efc"], seg["hi"] - seg["lo"], seg["crate"] / d if d > 0 else 0.0,
                     seg["chg"] / seg["chg_t"] if seg["chg_t"] > 0 else 0.0])
        w = sum(b[0] for b in blocks)
        means.append([sum(b[0] * b[1] for b in blocks) / w,
                      sum(b[0] * b[2] for b in blocks) / w + 273.15] if w > 0 else [0.0, 0.0])
        blocks.clear()
        seg.update(dt=0.0, efc=0.0, lo=start, hi=start, crate=0.0, chg=0.0, chg_t=0.0, steps=0)

    direction = 0.0
    for j in range(x.size - 1):
        d = x[j + 1] - x[j]
        if d != 0:
            s = np.sign(d)
            if direction != 0 and s != direction and seg["efc"] > max_efc and seg["steps"]:
                close_segment(x[j])
            direction = s
        seg["steps"] += 1
        seg["efc"] += abs(d) / 2
        seg["lo"], seg["hi"] = min(seg["lo"], x[j + 1]), max(seg["hi"], x[j + 1])
        seg["dt"] += dt[j]
        if dt[j] > 0:
            c = d / (dt[j] / 3600.0)
            if abs(c) >= kb.REST_C_RATE_PER_H:
                seg["crate"] += abs(c) * dt[j]
                if c > 0:
                    seg["chg"] += c * dt[j]
                    seg["chg_t"] += dt[j]
            blk[0] += dt[j]
            blk[1] += (x[j] + x[j + 1]) / 2 * dt[j]
            blk[2] += (temp[j] + temp[j + 1]) / 2 * dt[j]
            if blk[0] >= block_s:
                close_block()
        if seg["dt"] >= max_s:
            close_segment(x[j + 1])
    if seg["steps"]:
        close_segment(x[-1])
    return np.array(segs).T.reshape(5, -1), np.array(means).T.reshape(2, -1)


def _nmc_means(stream):
    segments, means = stream.finish()
    return segments, np.array([means["soc"], means["temp_k"]])


@pytest.mark.parametrize("seed", range(6))
def test_ageing_segments_equal_the_plain_rule_for_any_chunking(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 6000))
    x = _series(KINDS[seed % len(KINDS)], n, rng)
    dt = rng.choice([0.0, 1.0, 1.0, 7.5, 300.0], n)              # gaps (0 s) included
    temp = 25.0 + 10 * np.sin(np.arange(n) / 500) if seed % 2 else np.full(n, 31.0)
    limits = (float(rng.choice([86400.0, 900.0])), float(rng.choice([1.0, 0.05])),
              float(rng.choice([60.0, 13.0])))
    ref_seg, ref_means = _reference_segments(x, dt, temp, *limits)
    assert ref_seg.shape[1] >= 1
    one = None
    for parts in (0, 3, 12):
        stream = bat.CyclingStream(bat.CELL_MODELS["nmc"], *limits)
        for idx in _chunks(n, rng, parts):
            t = temp[idx] if seed % 2 else temp[:1]
            stream.add(np.ascontiguousarray(x[idx]), dt[idx], np.ascontiguousarray(t))
        seg, means = _nmc_means(stream)
        np.testing.assert_allclose(seg, ref_seg, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(means, ref_means, rtol=1e-12)
        if one is None:
            one = seg
        np.testing.assert_array_equal(seg, one)       # the scan's sums carry over exactly


def test_triangle_wave_by_hand():
    """SOC 0.5 -> 0.75 -> 0.5 ... in steps of 2^-7 per second: 0.125 EFC per ramp, so a
    segment ends at the first reversal past 1 EFC, after 9 ramps (288 s, 1.125 EFC); DOD 0.25,
    |C| = charge C = 2^-7 * 3600 = 28.125 per hour; ramps of equal range are full cycles."""
    up = 0.5 + np.arange(33) / 128.0
    x = np.concatenate([up] + [up[::-1][1:], up[1:]] * 9)       # 19 ramps
    stream = bat.CyclingStream(LFP, bin_edges=(0.0, 0.2, 0.3))
    stream.add(x, np.ones(x.size), np.array([25.0]))
    seg, _ = stream.finish()
    np.testing.assert_array_equal(seg[:, 0], [288.0, 1.125, 0.25, 28.125, 28.125])
    np.testing.assert_array_equal(seg[:, 1], [288.0, 1.125, 0.25, 28.125, 28.125])
    assert seg.shape[1] == 3 and seg[0, 2] == 19 * 32 - 2 * 288
    # 19 ramps: 9 full cycles of range 0.25 and a residue of one half cycle
    np.testing.assert_array_equal(stream.histogram(), [0.0, 9.5])


def test_small_buffers_grow_with_the_same_bits():
    """The scan stops when its output or the rainflow stack is full and is called again after
    the buffers grew: the same bits as with room to spare."""
    rng = np.random.default_rng(5)
    n = 30000
    x = _series("decay", n, rng)
    dt = np.full(n, 3600.0)                          # a block and a segment per sample
    temp = 20.0 + np.arange(n) % 7
    chunks = _chunks(n, rng, 3)
    results = []
    for size in (1, None):
        stream = bat.CyclingStream(LFP, 1800.0, 1e-4, 60.0, bin_edges=EDGES)
        if size:
            stream._stack, stream._seg_out, stream._blk_out = (
                np.empty(size), np.empty((5, size)), np.empty((4, size)))
        for idx in chunks:
            stream.add(np.ascontiguousarray(x[idx]), dt[idx], np.ascontiguousarray(temp[idx]))
        seg, means = stream.finish()
        results.append((seg, means["k_cal"], means["k_cyc_t"], stream.histogram()))
    for a, b in zip(*results):
        np.testing.assert_array_equal(a, b)
    assert results[0][0].shape[1] == n - 1 and stream._stack.size > 1000


def test_tally_feeds_each_variant_its_own_row():
    """BatteryTally.add_cycling on a lane range gives each variant the stream of its row."""
    rng = np.random.default_rng(9)
    soc = np.clip(0.5 + np.cumsum(rng.normal(0, 0.01, (3, 2000)), axis=1), 0, 1)
    dt, temp = np.ones(2000), np.array([25.0])
    tally = bat.BatteryTally(UpsParams(), 3)
    for idx in np.split(np.arange(2000), [700, 1500]):
        tally.add_cycling(np.ascontiguousarray(soc[:, idx]), dt[idx], temp, range(3))
    for v in range(3):
        alone = bat.CyclingStream(LFP)
        alone.add(soc[v].copy(), dt, temp)
        np.testing.assert_array_equal(tally._cycling[v].histogram(), alone.histogram())
        np.testing.assert_array_equal(tally._cycling[v].finish()[0], alone.finish()[0])
