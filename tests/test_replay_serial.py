"""The serial parts of a replay (issue #13 §3): the reader's compiled checks against numpy,
the read-ahead thread, the chunk inputs computed one chunk ahead, the replay figures' fixed
margins (nothing drawn outside the saved PNG)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from dcffr.io import frequency as fr
from dcffr.io.frequency import read_ahead
from dcffr.kernels import frequency_scan as S
from dcffr.params import ScenarioError


def _intervals(rng, trial):
    n = int(rng.integers(2, 3000))
    steps = [np.full(n, 1.0), rng.choice([0.0, 0.5, 1.0, -0.5, 2.0], n),
             rng.normal(1.0, 0.7, n), rng.exponential(0.013, n)][trial % 4]
    return np.cumsum(steps) + (1e6 if trial % 4 == 3 else 0.0)


def test_interval_summary_and_histograms_equal_numpy():
    rng = np.random.default_rng(11)
    for trial in range(60):
        t = _intervals(rng, trial)
        d32 = np.diff(t).astype(np.float32)
        keys = d32.view(np.uint32)
        keys = np.where(keys >= np.uint32(0x80000000), ~keys, keys | np.uint32(0x80000000))
        backward, zeros, low, high = S.interval_summary(t)
        assert backward == np.count_nonzero(d32 < 0) and zeros == np.count_nonzero(d32 == 0)
        assert (low, high) == (keys.min(), keys.max())
        assert fr._key_value(int(low)) == d32.min()
        assert S.first_with_key(t, low) == np.argmin(d32)
        hist = np.zeros(S.KEY_BINS, dtype=np.int64)
        S.key_histogram(t, True, -1, hist)
        positive = keys[d32 > 0]
        np.testing.assert_array_equal(hist, np.bincount(positive >> 16, minlength=S.KEY_BINS))
        if positive.size:
            h = int(positive[0] >> 16)
            low_hist = np.zeros(S.KEY_BINS, dtype=np.int64)
            S.key_histogram(t, True, h, low_hist)
            np.testing.assert_array_equal(low_hist, np.bincount(
                positive[(positive >> 16) == h] & 0xFFFF, minlength=S.KEY_BINS))
        out = np.empty(zeros, dtype=np.int64)
        S.zero_intervals(t, out)
        np.testing.assert_array_equal(out, np.flatnonzero(d32 == 0) + 1)
        # a uniform recording's median is its interval, without the radix passes
        if low == high:
            assert fr._median_interval(t, uniform_key=low) == fr._median_interval(t)


def test_value_and_gap_passes_equal_numpy():
    rng = np.random.default_rng(2)
    v = 50.0 + rng.normal(0.0, 3.0, 5000)
    v[rng.integers(0, v.size, 50)] = np.nan
    v[rng.integers(0, v.size, 20)] = np.inf
    keep = np.empty(v.size, dtype=bool)
    nan, impossible = S.bad_values(v, 50.0, 5.0, keep)
    finite = np.isfinite(v)
    ok = finite & (np.abs(v - 50.0) <= 5.0)
    assert nan == np.count_nonzero(~finite) and impossible == np.count_nonzero(finite & ~ok)
    np.testing.assert_array_equal(keep, ok)
    t = np.cumsum(rng.choice([1.0, 1.0, 2.5, 7.0], 5000))
    threshold = 2.0 * 1.0 * (1 + 1e-6)
    out = np.empty(S.long_intervals(t, threshold, np.zeros(0, dtype=np.int64)), dtype=np.int64)
    S.long_intervals(t, threshold, out)
    np.testing.assert_array_equal(out, np.flatnonzero(np.diff(t) > threshold))


def test_appends_equal_numpy_conversion():
    """Seconds: t - origin; int64 ns: the exact int64 difference, then / 1e9 (as numpy's
    subtract into a float64 output), NaN where missing; bounds of the finite values."""
    rng = np.random.default_rng(4)
    ns = 1_700_000_000_000_000_000 + np.cumsum(rng.integers(1, 10**9, 1000))
    missing = rng.random(ns.size) < 0.05
    origin = int(ns[3])
    want = np.empty(ns.size)
    np.subtract(ns, origin, out=want, casting="unsafe")
    want /= 1_000_000_000
    want[missing] = np.nan
    got = np.full(ns.size + 5, -1.0)
    bad, lo, hi = S.append_ns(ns, missing, origin, got, 5)
    np.testing.assert_array_equal(got[5:], want)
    assert bad == missing.sum() and (lo, hi) == (np.nanmin(want), np.nanmax(want))
    sec = rng.normal(100.0, 10.0, 500)
    sec[::7] = np.nan
    got = np.empty(sec.size)
    bad, lo, hi = S.append_seconds(sec, 3.25, got, 0)
    np.testing.assert_array_equal(got, sec - 3.25)
    assert bad == np.isnan(sec).sum() and (lo, hi) == (np.nanmin(sec - 3.25),
                                                       np.nanmax(sec - 3.25))
    assert all(math.isnan(x) for x in S.append_seconds(np.full(3, np.nan), 0.0, got, 0)[1:])


def test_read_ahead_keeps_order_and_errors():
    assert list(read_ahead(iter(range(50)))) == list(range(50))

    def failing():
        yield 1
        raise ScenarioError("bad batch")
    seen = []
    with pytest.raises(ScenarioError, match="bad batch"):
        for x in read_ahead(failing()):
            seen.append(x)
    assert seen == [1]
    early = read_ahead(iter(range(10)))           # closed early: no thread left waiting
    assert next(early) == 0
    early.close()


@pytest.mark.parametrize("kind", ["plain", "product", "mixed"])
def test_chunk_inputs_ahead_equal_in_line(monkeypatch, kind):
    """The replay with its chunk inputs (the product sites' requirement too) computed one
    chunk ahead on a thread gives the bits of the same replay computed in line (several
    chunks, a gap, two variants: plain sites, product sites stepped in the replay's tasks, a
    plain and a product site through the kernel's record)."""
    from dcffr.models.datacenter import DataCenter
    from dcffr.replay import run
    from tests.test_product_lanes import _dc

    rng = np.random.default_rng(8)
    t = np.arange(30_000.0)
    t[12_000:] += 40.0                                     # a gap
    f = 50.0 + 0.03 * rng.standard_normal(t.size)
    path_rec = fr.FrequencyRecording(
        time_s=t, frequency_hz=f, nominal_hz=50.0, nominal_source="given", unit="hz",
        sampling_interval_s=1.0, gaps=(fr.FrequencyGap(11_999.0, 41.0),), gap_policy="skip",
        gap_index=np.array([11_999], dtype=np.int64))
    product = [_dc((("gb-dc-lf", mw), ("gb-dc-hf", 1.0))) for mw in (3.0, 8.0)]
    dcs = {"plain": [DataCenter(), DataCenter()], "product": product,
           "mixed": [DataCenter(), product[1]]}[kind]
    sites = [run.Site(name, (dc,)) for name, dc in zip("ab", dcs)]
    ahead = run.replay(path_rec, sites, chunk_samples=4_000, buckets=300)
    monkeypatch.setattr(run, "read_ahead", lambda items: items)
    in_line = run.replay(path_rec, sites, chunk_samples=4_000, buckets=300)
    np.testing.assert_array_equal(ahead.abs_df_time_s, in_line.abs_df_time_s)
    pd.testing.assert_frame_equal(ahead.timeseries, in_line.timeseries, check_exact=True)
    assert ahead.summaries == in_line.summaries
    if kind != "plain":
        assert ahead.summaries[1]["delivery_failures"] > 0      # the scoring is compared


@pytest.mark.parametrize("variants", [1, 16, 40])
def test_replay_figures_fit_their_fixed_margins(variants):
    """Every replay figure with fixed margins: what a tight bounding box would keep lies
    inside the figure (no label, tick label or legend cut), with long variant names."""
    from dcffr import plotting

    names = [f"site-with-a-long-name-{k}" for k in range(variants)]
    edges = np.round(np.arange(52) * 0.01, 6)
    figs = [
        plotting.replay_abs_df_histogram(pd.DataFrame({
            "bin_low_hz": edges[:-1], "bin_high_hz": np.append(edges[1:-1], np.inf),
            "time_s": np.geomspace(1e6, 1.0, 51)})),
        plotting.replay_soc(pd.DataFrame({"time_s": np.arange(100.0) * 600, **{
            f"{n}_soc_{w}": 0.8 - 0.01 * np.random.default_rng(k).random(100)
            for k, n in enumerate(names) for w in ("min", "max")}})),
        plotting.replay_rainflow(pd.DataFrame({
            "dod_low": [0, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5],
            "dod_high": [0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1],
            **{n: np.geomspace(1e5, 1, 10) for n in names}})),
        plotting.replay_fade(pd.DataFrame(
            [(n, y, c) for n in names for y, c in ((0.0, 1.0), (0.2, 0.999), (50.0, 0.8))],
            columns=["variant", "years", "capacity"])),
        plotting.replay_worst_event(pd.DataFrame(
            [(n, 100.0 * k + t, 2.0, 1.5 + 0.5 * (t % 3), 1.9) for k, n in enumerate(names)
             for t in range(30)],
            columns=["variant", "time_s", "required_mw", "delivered_mw", "envelope_low_mw"])),
    ]
    for fig in figs:
        fig.canvas.draw()
        width, height = fig.get_size_inches()
        box = fig.get_tightbbox(fig.canvas.get_renderer())
        assert box.x0 >= 0 and box.y0 >= 0, (fig.axes[0].get_title(), box)
        assert box.x1 <= width and box.y1 <= height, (fig.axes[0].get_title(), box)
        plotting.plt.close(fig)


def test_digests_complete_when_hashing_is_slower_than_reading(tmp_path, monkeypatch):
    """The files' SHA-256 run on their own thread: a read that ends first still waits for
    every digest (none cut short)."""
    import hashlib
    import time

    real = fr._sha256

    def slow(path, stop=None):
        time.sleep(1.0)
        return real(path, stop)
    paths = []
    for k in range(2):
        p = tmp_path / f"part{k}.csv"
        t = np.arange(k * 100.0, k * 100.0 + 100.0)
        pd.DataFrame({"time_s": t, "frequency_hz": 50.0 + 0.001 * t}).to_csv(p, index=False)
        paths.append(p)
    fr.read_frequency(paths)                   # the kernels loaded: the read takes ms
    monkeypatch.setattr(fr, "_sha256", slow)
    rec = fr.read_frequency(paths)
    assert [s.sha256 for s in rec.sources] == [
        hashlib.sha256(p.read_bytes()).hexdigest() for p in paths]
