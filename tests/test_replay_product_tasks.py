"""Product sites stepped, folded and scored in the replay's tasks
(kernels.replay_stats.step_fold_product_lanes, then kernels.delivery.score_lanes per lane range)
against the record path (the chunk's whole record by PrescribedLanes.run, fold_chunk per lane,
DeliveryTally.add in the main thread): the same bits for every summary figure, the downsampled
series, the worst events and every failure run, over chunks and sub-chunks whose edges cut
the series' buckets, activations and failure runs."""

from __future__ import annotations

import math

import numba
import numpy as np
import pandas as pd
import pytest

from dcffr.io.frequency import frequency_profile
from dcffr.kernels import replay_stats
from dcffr.prescribed.engine import PrescribedLanes
from dcffr.replay.money import scale_first_service
from dcffr.replay.run import Site, load_site, product_task_lanes, replay

from conftest import product_site_toml

BUCKETS = 317           #: 6 000 samples: buckets of 19, cut by the sub-chunks of 50
SUB_SAMPLES = 50


def _trace(n: int = 6_000) -> object:
    """Noise around 50 Hz with dips of 0.2–0.5 Hz lasting 3–25 min: the GB DC-LF product
    activates, small UPSs reach their floor (failure runs)."""
    rng = np.random.default_rng(21)
    f = 50.0 + 0.03 * rng.standard_normal(n)
    for t0 in range(200, n - 400, 900):
        f[t0:t0 + int(rng.integers(150, 700))] -= rng.uniform(0.2, 0.5)
    return frequency_profile(np.arange(n, dtype=float), f)


def _levels(tmp_path, levels) -> list[Site]:
    path = tmp_path / "site.toml"
    path.write_text(product_site_toml(energy_mwh=2.0))
    return scale_first_service(load_site(path), levels)


def _outputs(result) -> dict:
    rows = result.extras["failure_rows"]
    return dict(summaries=result.summaries, series=result.timeseries,
                worst=result.extras["worst_events"],
                runs=[np.concatenate(list(rows(b)) or [np.empty((0, 3))])
                      for b in result.extras["failure_lanes"]])


def _same(got: dict, want: dict) -> None:
    for a, b in zip(got["summaries"], want["summaries"], strict=True):
        assert a.keys() == b.keys()
        for key in b:
            same = a[key] == b[key] or (isinstance(b[key], float) and math.isnan(b[key])
                                        and math.isnan(a[key]))
            assert same, (a["site"], key, a[key], b[key])
    pd.testing.assert_frame_equal(got["series"], want["series"], check_exact=True)
    for a, b in zip(got["worst"], want["worst"], strict=True):
        assert (a is None) == (b is None)
        if b is not None:
            pd.testing.assert_frame_equal(a, b, check_exact=True)
    for a, b in zip(got["runs"], want["runs"], strict=True):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("levels", [[3.0], [1.0, 4.0, 9.0], list(np.linspace(1.0, 16.0, 16))])
def test_product_tasks_equal_the_record_path(tmp_path, monkeypatch, levels):
    """1, 3 and 16 contracted-MW levels (tasks of one lane in the main thread; 2 + 1 lanes;
    two tasks of 8), chunks of 1 007 samples and sub-chunks of 50 (neither a multiple of the
    19-sample buckets): the record path's bits, with activations and failure runs across the
    chunk and sub-chunk edges."""
    rec = _trace()
    sites = _levels(tmp_path, levels)
    lanes = PrescribedLanes([s.datacenters[0] for s in sites], 1.0)
    assert lanes.product_fast and not lanes.all_fast
    monkeypatch.setattr(replay_stats, "PRODUCT_SUB_CHUNK_SAMPLES", SUB_SAMPLES)
    tasks = _outputs(replay(rec, sites, buckets=BUCKETS, chunk_samples=1_007))
    monkeypatch.setattr(PrescribedLanes, "product_fast", property(lambda self: False))
    recorded = _outputs(replay(rec, sites, buckets=BUCKETS, chunk_samples=1_007))
    assert tasks["series"]["time_s"].iloc[1] == 19.0
    assert all(s["activations"] >= 5 for s in tasks["summaries"])
    assert sum(s["delivery_failures"] >= 2 for s in tasks["summaries"]) >= len(levels) // 2
    assert sum(len(r) for r in tasks["runs"]) == sum(s["delivery_failures"]
                                                     for s in tasks["summaries"])
    _same(tasks, recorded)


def test_product_task_widths_and_the_lanes_left_to_the_record_path(tmp_path):
    """Tasks of at most a SIMD group, one per thread at least where there are lanes enough;
    plain and product lanes mixed keep the record path."""
    threads = numba.get_num_threads()
    for lanes in (1, 2, 3, 8, 16, 17):
        width = product_task_lanes(lanes)
        assert 1 <= width <= replay_stats.TASK_LANES
        assert len(range(0, lanes, width)) >= min(lanes, threads)
    path = tmp_path / "plain.toml"
    path.write_text('name = "p"\n[datacenter]\nname = "dc"\n')
    plain = load_site(path)
    product = _levels(tmp_path, [3.0])[0]
    mixed = PrescribedLanes([plain.datacenters[0], product.datacenters[0]], 1.0)
    assert not mixed.product_fast and not mixed.all_fast
