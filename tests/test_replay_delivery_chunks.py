"""The compiled delivery tally (dcffr.replay.delivery) gives every figure of the numpy code it
replaced (tests/delivery_reference.py) bit for bit, for any chunking of the record: single
samples, odd sizes, monitoring instants and failure runs across chunk edges, a step product's
latch across chunks, monitoring slower than the sampling, gaps, prices."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from dcffr.products import required_power_mw
from dcffr.replay.delivery import DeliveryTally
from dcffr.scenario import scenario_from_dict
from tests.delivery_reference import DeliveryTally as ReferenceTally


def _dc(services, **ups):
    return scenario_from_dict({"grid": {"f_nominal_hz": 50.0}, "datacenter": {
        "power_mw": 20.0, "ups": {"energy_mwh": 4.0, "soc_initial": 0.5, "soc_max": 0.9, **ups},
        "control": {"strategy": "product", "service": [
            {"product": p, "contracted_mw": mw} for p, mw in services]}}}).datacenters[0]


def _lanes():
    plain = scenario_from_dict({"grid": {"f_nominal_hz": 50.0},
                                "datacenter": {"power_mw": 20.0}}).datacenters[0]
    return [_dc([("gb-dc-lf", 5.0), ("gb-dc-hf", 3.0)], allow_export=False), plain,
            _dc([("nordic-ffr-49.6", 2.0), ("gb-dc-lf", 1.0)]), _dc([("nordic-fcrn", 4.0)])]


def _record(dt_s, n, seed):
    """Excursions to random depths on both sides (some beyond 49.6 Hz, re-triggering within
    the step product's re-arm time); per lane the site's draw delivering its requirement
    with noise, windows at 90 % and 40 % of it (failures), an SOC and a backlog crossing the
    availability limits, a facility load around zero; two gaps (hold 0)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt_s
    f = np.full(n, 50.0)
    for start in range(10, n - 60, 90):
        f[start:start + rng.integers(3, 60)] = 50.0 + rng.choice([-1.0, 1.0]) * rng.uniform(
            0.01, 0.6)
    hold = np.append(np.diff(t), 0.0)
    hold[[n // 3, n // 3 + 1, 2 * n // 3]] = 0.0
    dcs = _lanes()
    p_dc = np.empty((len(dcs), n))
    for b, d in enumerate(dcs):
        req = sum(required_power_mw(s.spec, t, f, s.contracted_mw) for s in d.control.service) \
            if d.control.service else np.zeros(n)
        factor = 1.0 + rng.normal(0.0, 0.01, n)
        factor[n // 5:n // 5 + 400] *= 0.9
        factor[n // 2:n // 2 + 50] *= 0.4
        p_dc[b] = d.power_mw - req * factor
    soc = np.clip(0.5 + np.cumsum(rng.normal(0.0, 0.02, (len(dcs), n)), axis=1), 0.0, 1.0)
    load = rng.normal(0.5, 1.0, (len(dcs), n))
    backlog = np.where(rng.random((len(dcs), n)) < 0.5, 0.0, rng.uniform(0.0, 2e-4, (len(dcs), n)))
    return dcs, t, f, hold, p_dc, soc, load, backlog


def _prices(t, kind):
    if kind is None:
        return None
    rate = 5.0 + 3.0 * np.sin(t / 7.0)
    if kind == "all":
        return {None: rate}
    return {pid: rate * (1.0 + 0.1 * k) for k, pid in enumerate(
        ("gb-dc-lf", "gb-dc-hf", "nordic-ffr-49.6", "nordic-fcrn"))}


def _edges(n, kind, seed, forced=()):
    if kind == "whole":
        return [0, n]
    if kind == "ones":
        return list(range(n + 1))
    rng = np.random.default_rng(seed)
    cuts = set(np.cumsum(rng.choice([1, 2, 3, 5, 7, 13, 64, 301], n)).tolist()) | set(forced)
    return sorted({0, n} | {c for c in cuts if 0 < c < n})


def _run(cls, record, edges, prices, dt_s):
    dcs, t, f, hold, p_dc, soc, load, backlog = record
    tally = cls(dcs, dt_s)
    for a, b in zip(edges[:-1], edges[1:]):
        tally.add(t[a:b], f[a:b], hold[a:b], p_dc[:, a:b], soc[:, a:b], load[:, a:b],
                  backlog[:, a:b], _prices(t[a:b], prices))
    return tally


def _same(new, ref, analysed_s, lanes):
    for b in range(lanes):
        got, want = new.summary(b, analysed_s), ref.summary(b, analysed_s)
        assert got.keys() == want.keys()
        for key in want:
            assert got[key] == want[key], (b, key, got[key], want[key])
        w_new, w_ref = new.worst_event(b), ref.worst_event(b)
        assert (w_new is None) == (w_ref is None)
        if w_ref is not None:
            pd.testing.assert_frame_equal(w_new, w_ref, check_exact=True)


# 0.02 s: monitoring (0.05 s, 0.1 s) slower than the sampling; the forced edges put a chunk
# edge on a monitoring instant (0.1 s = 5 samples) and inside the failure windows
@pytest.mark.parametrize("dt_s,n", [(1.0, 1500), (0.02, 1500)])
@pytest.mark.parametrize("chunks,prices", [("whole", None), ("ones", "per-product"),
                                           ("random", "all"), ("random", "per-product")])
def test_compiled_tally_equals_the_numpy_one(dt_s, n, chunks, prices):
    record = _record(dt_s, n, seed=3)
    forced = (5, 10, 250, 300, 301, 302, 760, 770)
    edges = _edges(n, chunks, seed=11, forced=forced)
    new = _run(DeliveryTally, record, edges, prices, dt_s)
    ref = _run(ReferenceTally, record, edges, prices, dt_s)
    analysed = float(record[3].sum())
    s = ref.summary(0, analysed)
    assert s["delivery_failures"] >= 2 and s["delivery_required_time_s"] > 0
    assert 0 < s["availability_time_s"] < analysed
    assert ref.summary(2, analysed)["product_activations"] >= 2
    _same(new, ref, analysed, len(record[0]))


def test_failure_runs_do_not_depend_on_the_chunking():
    """The runs (count, starts; durations and worst ratios to rounding: the envelope's
    integral restarts at each chunk's tail) of a record scored at
    0.05 s on 0.02 s samples are those of the whole record for chunks of one sample (most
    without a monitoring instant) and for random chunks."""
    record = _record(0.02, 1500, seed=4)
    analysed = float(record[3].sum())
    whole = _run(DeliveryTally, record, [0, 1500], None, 0.02).summary(0, analysed)
    assert whole["delivery_failures"] >= 2
    for kind in ("ones", "random"):
        part = _run(DeliveryTally, record, _edges(1500, kind, seed=5), None, 0.02).summary(
            0, analysed)
        assert part["delivery_failures"] == whole["delivery_failures"]
        for got, want in zip(part["delivery_failure_list"], whole["delivery_failure_list"]):
            assert got["start_s"] == want["start_s"]
            assert got["worst_ratio"] == pytest.approx(want["worst_ratio"], rel=1e-12)
            assert got["duration_s"] == pytest.approx(want["duration_s"], rel=1e-12)


def _record_with_gap(gap_s, held=False):
    """``_record`` at 0.02 s with a gap of ``gap_s`` in the middle (skipped: the last sample
    before it held 0 s; ``held``: held over the gap, as ``--gaps hold``): 30 000 monitoring
    instants of 0.05 s for 1 500 samples."""
    dcs, t, f, hold, p_dc, soc, load, backlog = _record(0.02, 1500, seed=6)
    t = t.copy()
    t[750:] += gap_s
    hold = np.append(np.diff(t), 0.0)
    hold[[500, 1000] if held else [500, 749, 1000]] = 0.0
    return dcs, t, f, hold, p_dc, soc, load, backlog


@pytest.mark.parametrize("chunks,held", [("whole", False), ("at the gap", False),
                                         ("random", False), ("whole", True),
                                         ("random", True)])
def test_a_long_gap_scored_as_the_numpy_tally(chunks, held):
    """A gap far longer than the chunk (monitoring instants ≫ samples: the compiled tally wrote
    past its arrays) gives the numpy tally's figures bit for bit, whether the gap falls inside
    a chunk or at a chunk's edge (its instants are in the gap there too: weight 0), and held
    over (every instant scored on the held sample: the instants' arrays grow)."""
    record = _record_with_gap(600.0, held)
    edges = {"whole": [0, 1500], "at the gap": [0, 750, 1500],
             "random": _edges(1500, "random", seed=12, forced=(750,))}[chunks]
    analysed = float(record[3].sum())
    new = _run(DeliveryTally, record, edges, None, 0.02)
    ref = _run(ReferenceTally, record, edges, None, 0.02)
    assert ref.summary(0, analysed)["delivery_failures"] >= 2
    _same(new, ref, analysed, len(record[0]))


def test_a_gap_at_a_chunk_edge_is_not_scored():
    """The instants of a gap are not scored wherever the chunks are cut: the scored time and
    the failures equal the whole record's."""
    record = _record_with_gap(600.0)
    analysed = float(record[3].sum())
    whole = _run(DeliveryTally, record, [0, 1500], None, 0.02).summary(0, analysed)
    cut = _run(DeliveryTally, record, [0, 750, 1500], None, 0.02).summary(0, analysed)
    assert cut["delivery_required_time_s"] == pytest.approx(whole["delivery_required_time_s"],
                                                            rel=1e-12)
    assert cut["delivery_failures"] == whole["delivery_failures"] >= 2
    assert whole["delivery_required_time_s"] < analysed


def test_compiled_curve_equals_the_library_at_its_edges():
    """kernels.delivery.curve_fraction is fraction_from_curve bit for bit for every product of
    the library, on random deviations and around each breakpoint (to a few ulps and nHz)."""
    from dcffr.kernels import delivery as K
    from dcffr.products import curve_array, fraction_from_curve, list_products, load_product

    rng = np.random.default_rng(8)
    for pid in list_products():
        c = curve_array(load_product(pid))
        edges = np.array([c[2], c[3], c[5], c[6]])
        near = []
        for e in np.concatenate([edges, -edges]):
            for d in (np.inf, -np.inf):
                x = e
                for _ in range(3):
                    x = np.nextafter(x, d)
                    near.append(x)
            near.extend(e + k * 1e-9 for k in range(-3, 4))
        df = np.concatenate([rng.uniform(-1.0, 1.0, 400), near])
        want = fraction_from_curve(c, df)
        got = np.array([K.curve_fraction(x, *c, *K.curve_constants(c)) for x in df])
        assert np.array_equal(got, want), pid


def test_lanes_scored_on_the_thread_pool_give_the_same_figures(monkeypatch):
    """Lanes split over the replay's threads (every chunk here) change no figure."""
    import dcffr.replay.delivery as delivery

    record = _record(1.0, 1500, seed=6)
    edges = _edges(1500, "random", seed=7)
    ref = _run(ReferenceTally, record, edges, "all", 1.0)
    monkeypatch.setattr(delivery, "POOL_LANE_SAMPLES", 1)
    new = _run(DeliveryTally, record, edges, "all", 1.0)
    _same(new, ref, float(record[3].sum()), len(record[0]))
