"""The replay's fold (dcffr.kernels.replay_stats) against a plain Python fold of a random
record: histograms, activations, maxima, extrema and sums bit for bit (the same operations in
the same order), the series' means and the energy sums (fused multiply-adds in the kernel)
to rounding. The backlog bins by table against the log10 formula, at and around every bin
edge; the frequency fold against numpy."""

import math
from fractions import Fraction

import numpy as np
import pytest
from numba import njit

from dcffr.kernels import replay_stats as K
from dcffr.kernels.common import FASTMATH
from dcffr.kernels.datacenter import (O_ACTIVE, O_BACKLOG, O_CMD, O_DEFER, O_P_DC, O_P_IT,
                                      O_P_UPS, O_SOC)
from dcffr.kernels.prescribed import N_REC, O_DEFER_MWH, O_UPS_MEAN

LOG_EDGE = 10.0 ** K.BACKLOG_DECADES[0]
N_BACKLOG = 2 + int(np.diff(K.BACKLOG_DECADES)[0]) * K.BACKLOG_BINS_PER_DECADE
N_UPS = 40


@njit(fastmath=FASTMATH)       # compiled as the fold is (uncached: the tables are frozen in)
def _bins_by_fold(q):
    """The fold's backlog bins of ``q`` (its tables, the formula in their guard bands)."""
    bits = q.view(np.int64)
    out = np.empty(q.size, np.int64)
    for i in range(q.size):
        out[i] = K._backlog_bin(q[i], LOG_EDGE, N_BACKLOG, K.BIN_BASE.size, bits[i])
    return out


@njit(fastmath=FASTMATH)
def _bins_by_formula(q):
    out = np.empty(q.size, np.int64)
    for i in range(q.size):
        out[i] = 0 if q[i] < LOG_EDGE else K._backlog_bin_formula(q[i], N_BACKLOG)
    return out


def _edges():
    m = np.arange(int(np.diff(K.BACKLOG_DECADES)[0]) * K.BACKLOG_BINS_PER_DECADE + 1)
    return 10.0 ** (K.BACKLOG_DECADES[0] + m / K.BACKLOG_BINS_PER_DECADE)


def _around(x, ulps):
    """Each of ``x`` and its ``ulps`` neighbours on either side."""
    out = [x]
    up = down = x
    for _ in range(ulps):
        up, down = np.nextafter(up, np.inf), np.nextafter(down, 0.0)
        out += [up, down]
    return np.concatenate(out)


def test_backlog_bins_by_table_are_the_formulas():
    """At and within 40 ulps of every edge 10^(-9 + m/100), and at random over 1e-12 ..
    1e5 MWh, the fold's bin is the formula's; the formula is 1 + floor(100 (log10 q + 9))
    with log10 rounded, the rest as written, reassociated and fused, or rounded twice (the
    compiler's choice), clipped."""
    rng = np.random.default_rng(7)
    q = np.concatenate([_around(_edges(), 40), 10.0 ** rng.uniform(-12, 5, 200_000),
                        [0.0, -1.0, 2048.0, 1e300]])
    by_fold, by_formula = _bins_by_fold(q), _bins_by_formula(q)
    np.testing.assert_array_equal(by_fold, by_formula)
    for x, k in zip(q[:5000], by_formula[:5000]):    # edges: the formula as written
        if x < LOG_EDGE:
            assert k == 0
            continue
        log = Fraction(math.log10(x))
        written = math.floor((math.log10(x) + 9.0) * 100.0)
        fused = math.floor(float(log * 100 + 900))
        twice = math.floor(float(Fraction(float(log * 100)) + 900))
        assert k in [min(1 + j, N_BACKLOG - 1) for j in (written, fused, twice)]


def test_backlog_tables_decide_off_the_edges():
    """Away from the edges (random backlogs) the tables alone give the bin — the guard
    bands are empty there — and it is the count of edges at or below q (numpy)."""
    rng = np.random.default_rng(8)
    q = 10.0 ** rng.uniform(-9, np.log10(K.BIN_KEY_TOP), 200_000)
    key = (q.view(np.int64) >> K.KEY_SHIFT) - K.BIN_KEY0
    in_band = (q >= K.BIN_GUARD_LO[key]) & (q < K.BIN_GUARD_HI[key])
    assert not in_band.any()
    by_table = K.BIN_BASE[key] + (q >= K.BIN_GUARD_HI[key])
    np.testing.assert_array_equal(by_table, np.searchsorted(_edges(), q, side="right"))
    np.testing.assert_array_equal(by_table, _bins_by_fold(q))


def test_ups_bins_are_the_fast_math_expression():
    """Around every bin edge lo + k span / 40: the bin of ((u − lo) · 40) · (1 / span)
    (what fast-math compiled (u − lo) / span · 40 to), clipped to 0 .. 39."""
    lo, hi = -1.3, 2.9                 # span 4.2: 1 / span is inexact
    u = _around(lo + np.arange(-2, N_UPS + 3) * (hi - lo) / N_UPS, 8)
    out = np.empty(u.size, np.int64)
    K._ups_bins(u, lo, hi - lo, N_UPS, out)
    inv = 1.0 / (hi - lo)
    ref = [min(max(int(((x - lo) * float(N_UPS)) * inv), 0), N_UPS - 1) for x in u]
    np.testing.assert_array_equal(out, ref)


def _record(rng, lanes, n, lo, hi):
    """A record with every case of the fold: backlogs of 0, below 1e-9, on bin edges and
    over 1e-9 .. 1e4 MWh; UPS powers beyond the histogram and on and around its bin edges;
    runs of activity; SOC under the floor; IT reductions of ±0; zeros of both signs in the
    UPS power."""
    rec = rng.normal(0.0, 1.0, (N_REC, lanes, n))
    kind = rng.integers(0, 4, (lanes, n))
    q = np.where(kind == 0, 0.0, 10.0 ** rng.uniform(-9, 4, (lanes, n)))
    q = np.where(kind == 1, 10.0 ** rng.uniform(-12, -9, (lanes, n)), q)
    edges = _edges()
    q = np.where(kind == 2, edges[rng.integers(0, edges.size, (lanes, n))], q)
    rec[O_BACKLOG] = q
    rec[O_UPS_MEAN] = rng.uniform(-3.0, 4.0, (lanes, n))
    for b in range(lanes):
        edges = _around(lo[b] + np.arange(N_UPS + 1) * (hi[b] - lo[b]) / N_UPS, 3)
        on_edge = rng.random(n) < 0.3
        rec[O_UPS_MEAN, b, on_edge] = rng.choice(edges, on_edge.sum())
    rec[O_P_UPS] = np.where(rng.random((lanes, n)) < 0.2,
                            np.where(rng.random((lanes, n)) < 0.5, -0.0, 0.0), rec[O_P_UPS])
    rec[O_DEFER] = np.where(rng.random((lanes, n)) < 0.6, -0.0, np.abs(rec[O_DEFER]))
    rec[O_SOC] = rng.uniform(0.1, 0.9, (lanes, n))
    active = np.zeros((lanes, n))
    for b in range(lanes):
        on = rng.random() < 0.5
        for k in range(n):
            on = on != (rng.random() < 0.15)
            active[b, k] = 1.0 if on else 0.0
    rec[O_ACTIVE] = active
    rec[O_P_DC] += 20.0
    rec[O_P_IT] += 14.0
    return rec


def _reference(rec, hold, clock_s, p0, it0, lo, hi, deferred_mwh, product, floor, size):
    """The fold in plain Python, one lane after the other, sample by sample."""
    lanes, n = rec.shape[1], hold.size
    nb = -(-n // size)
    out = dict(acc=np.zeros((K.N_ACC, lanes)), ups=np.zeros((lanes, N_UPS)),
               backlog=np.zeros((lanes, N_BACKLOG)), energy=np.zeros((4, lanes)),
               soc_range=np.zeros((2, lanes)), series=np.zeros((lanes, 5, 3, nb)),
               durations=[], soc=np.zeros((lanes, n)))
    bins = _bins_by_formula(np.ascontiguousarray(rec[O_BACKLOG].ravel())).reshape(lanes, n)
    for b in range(lanes):
        r = [[float(x) for x in rec[j, b]] for j in range(N_REC)]
        t = clock_s
        backlog_max = deferred_time = deferred = caught_up = active_time = 0.0
        activations = 0.0
        rebound = it_rebound = -math.inf
        was, open_start = False, math.nan
        dis = chg = at_floor = short = 0.0
        soc_lo, soc_hi = math.inf, -math.inf
        durations = []
        span = hi[b] - lo[b]
        for k in range(n):
            h, q, u, s = float(hold[k]), r[O_BACKLOG][k], r[O_UPS_MEAN][k], r[O_SOC][k]
            backlog_max = max(backlog_max, q)
            if q > deferred_mwh:
                deferred_time += h
            out["backlog"][b, bins[b, k]] += h
            deferred += max(r[O_DEFER_MWH][k], 0.0)
            caught_up += max(-r[O_DEFER_MWH][k], 0.0)
            rebound = max(rebound, r[O_P_DC][k] - p0[b])
            it_rebound = max(it_rebound, r[O_P_IT][k] - it0[b])
            ku = int(((u - lo[b]) * float(N_UPS)) * (1.0 / span)) if span > 0 else 0
            out["ups"][b, min(max(ku, 0), N_UPS - 1)] += h
            active = r[O_ACTIVE][k] > 0.5
            if active and not was:
                activations += 1.0
                open_start = t
            elif was and not active:
                durations.append(t - open_start)
            if active:
                active_time += h
            was = active
            t += h
            out["soc"][b, k] = s
            asked = r[O_CMD][k] - r[O_DEFER][k] if product[b] else u
            dis += max(u, 0.0) * h
            chg += max(-u, 0.0) * h
            if s <= floor[b]:
                at_floor += h
                missing = max(asked, 0.0) - max(u, 0.0)
                if missing > 0.0:
                    short += missing * h
            soc_lo, soc_hi = min(soc_lo, s), max(soc_hi, s)
        for c in range(nb):
            for i, row in enumerate(K.SERIES_ROWS):
                x = r[row][c * size:(c + 1) * size]
                a = b_ = x[0]
                total = 0.0
                for v in x:
                    a, b_ = min(a, v), max(b_, v)
                    total += v
                out["series"][b, i, :, c] = a, b_, total / len(x)
        out["acc"][:, b] = [backlog_max, deferred_time, deferred, caught_up, rebound,
                            it_rebound, active_time, activations, 1.0 if was else 0.0,
                            open_start]
        out["energy"][:, b] = dis / 3600.0, chg / 3600.0, at_floor, short / 3600.0
        out["soc_range"][:, b] = soc_lo, soc_hi
        out["durations"].append(durations)
    return out


def _fold(rec, hold, fixed, lanes, spans, rng):
    """The fold of the kernel: one span per lane (fold_chunk), or ``spans`` random
    sub-spans per lane (as step_fold_lanes folds its sub-chunks)."""
    n = hold.size
    size = fixed[-1]
    acc = np.zeros((K.N_ACC, lanes))
    acc[K.A_REBOUND] = acc[K.A_IT_REBOUND] = -np.inf
    acc[K.A_OPEN_START] = np.nan
    ups, backlog = np.zeros((lanes, N_UPS)), np.zeros((lanes, N_BACKLOG))
    durations = np.full((lanes, (n + 1) // 2 + 1), np.nan)
    count = np.zeros(lanes, np.int64)
    energy = np.zeros((4, lanes))
    soc_range = np.array([[np.inf] * lanes, [-np.inf] * lanes])
    series = np.full((lanes, 5, 3, -(-n // size)), np.nan)
    soc = np.full((lanes, n), np.nan)
    clock_s, p0, it0, lo, hi, deferred_mwh, product, floor, _ = fixed
    if spans == 1:
        rec_soc = rec.copy()
        K.fold_chunk(0, lanes, rec_soc, hold, *fixed, acc, ups, backlog, durations, count,
                     energy, soc_range, series)
        soc = rec_soc[O_SOC]
    else:
        for b in range(lanes):
            cuts = np.unique(np.concatenate(([0, n], rng.integers(1, n, spans - 1))))
            carry = K._fold_start(clock_s)
            for s0, s1 in zip(cuts[:-1], cuts[1:]):
                part = np.ascontiguousarray(rec[:, :, s0:s1])
                K._fold_span(b, part, s0, s1, hold, p0[b], it0[b], lo[b], hi[b],
                             deferred_mwh, product[b], floor[b], size, acc, ups, backlog,
                             durations, soc_range, series, soc, carry)
            K._fold_end(b, carry, count, energy)
    return dict(acc=acc, ups=ups, backlog=backlog, energy=energy, soc_range=soc_range,
                series=series, soc=soc,
                durations=[list(durations[b, :count[b]]) for b in range(lanes)])


def _same_bits(a, b):
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    assert a.shape == b.shape
    np.testing.assert_array_equal(a.view(np.int64), b.view(np.int64))


@pytest.mark.parametrize("spans", [1, 7])
def test_fold_equals_a_plain_python_fold(spans):
    rng = np.random.default_rng(11 + spans)
    lanes, n, size = 3, 401, 13
    lo, hi = np.array([-2.0, -1.0, 1.0]), np.array([3.0, 2.0, 1.0])   # spans 5, 3, 0
    rec = _record(rng, lanes, n, lo, hi)
    hold = rng.uniform(0.5, 2.0, n)
    fixed = (100.0, np.full(lanes, 20.0), np.full(lanes, 14.0), lo, hi, 1e-9,
             np.array([False, True, False]), np.full(lanes, 0.3), size)
    got = _fold(rec, hold, fixed, lanes, spans, rng)
    ref = _reference(rec, hold, *fixed)
    for name in ("acc", "ups", "backlog", "soc_range", "soc"):
        _same_bits(got[name], ref[name])
    assert got["durations"] == ref["durations"]
    _same_bits(got["series"][:, :, :2], ref["series"][:, :, :2])       # min, max
    np.testing.assert_allclose(got["series"][:, :, 2], ref["series"][:, :, 2], rtol=4e-16,
                               atol=1e-300)
    np.testing.assert_allclose(got["energy"], ref["energy"], rtol=1e-13)
    assert ref["backlog"][:, 0].min() > 0 and ref["backlog"][:, -1].min() > 0   # clipped
    assert ref["ups"][:2, 0].min() > 0 and ref["ups"][:2, -1].min() > 0  # lane 2: span 0
    assert ref["ups"][2, 1:].max() == 0.0
    assert ref["energy"][3, 1] > 0             # a shortfall (the product lane: asked != u)
    assert np.signbit(got["series"][:, 4, :2]).any()                     # -0 kept


def test_fold_frequency_equals_numpy():
    """|Δf| histogram (sample times added in order: numpy's bincount) and bucket extrema."""
    rng = np.random.default_rng(5)
    n, size, bin_hz = 20_000, 701, 0.01
    f = 50.0 + np.cumsum(rng.normal(0.0, 0.003, n))
    hold = rng.uniform(0.5, 1.5, n)
    abs_time = np.zeros(51)
    f_min, f_max = np.empty(-(-n // size)), np.empty(-(-n // size))
    K.fold_frequency(f, hold, 50.0, bin_hz, abs_time, size, f_min, f_max)
    kb = np.minimum((np.abs(f - 50.0) / bin_hz).astype(np.int64), 50)
    _same_bits(abs_time, 0.0 + np.bincount(kb, weights=hold, minlength=51))
    _same_bits(f_min, [f[a:a + size].min() for a in range(0, n, size)])
    _same_bits(f_max, [f[a:a + size].max() for a in range(0, n, size)])
