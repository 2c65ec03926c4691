"""The aggregate kernel steps scenarios in SIMD blocks (``kernels.aggregate.LANES`` lanes).

A scenario's result must not depend on its neighbours in the block, on padding (unused
governor groups and data centers, spare lanes of a short last block) or on a neighbour that
diverges: every scenario of a batch is, bit for bit, the same in any block of any batch.

Against the same scenario run alone, a batch agrees to rounding, within named bounds. A
single run of the common shape takes the one-lane fused kernel, a batch of that shape the
fused batch block (``kernels/aggregate_fused.py``): two compilations of the model, whose
longer sums LLVM's fast-math reassociation orders differently (and the block has a stage 1
of its own, a second inlined copy). Decision of issue #10 §4 (docs/kernels.md, aggbatch4):
frequency -- every Hz signal and Hz metric -- within FREQUENCY_ATOL_HZ (1e-12 Hz) absolute;
every other recorded signal and metric within RELATIVE_TO_SCALE (1e-12) times its scale (the
largest magnitude over the run, or 1 if that is 0); status and failure step identical. A batch
of a mixed shape takes the general kernel, which agrees with the fused one to 1e-11.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from dcffr import scenario_from_dict, simulate
from dcffr.kernels.aggregate import LANES
from dcffr.kernels.metrics import DC_METRICS, GRID_METRICS
from dcffr.paper.studies import paper_scenarios

from tests.conftest import make_scenario

#: bounds of a batch of the common shape against the single run (see the module docstring)
FREQUENCY_ATOL_HZ = 1e-12
RELATIVE_TO_SCALE = 1e-12


def _scale(values):
    """Largest magnitude of a signal over the run (of a metric: its magnitude), 1 if 0."""
    values = np.abs(values)
    top = np.max(values[~np.isnan(values)], initial=0.0)
    return top if top > 0.0 else 1.0


def _assert_within_rounding(name, got, ref):
    """``got`` within the bounds of ``ref``: absolute in Hz for a name ending ``_hz``, else
    relative to the scale of ``ref``; NaN where ``ref`` is NaN."""
    got, ref = np.asarray(got, dtype=float), np.asarray(ref, dtype=float)
    atol = FREQUENCY_ATOL_HZ if name.endswith("_hz") else RELATIVE_TO_SCALE * _scale(ref)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(ref), err_msg=name)
    np.testing.assert_allclose(got, ref, rtol=0.0, atol=atol, err_msg=name)


def assert_batch_row_matches_single(batch, row, single, n_dc):
    """Row ``row`` of ``batch`` against the one-scenario result ``single`` (its data centers
    ``n_dc``): status (with the failure step) identical, every recorded signal and metric
    within the bounds."""
    assert batch.status[row] == single.status[0]
    for j, name in enumerate(GRID_METRICS):
        _assert_within_rounding(name, batch.metrics_grid[row, j], single.metrics_grid[0, j])
    for d in range(n_dc):
        for j, name in enumerate(DC_METRICS):
            _assert_within_rounding(name, batch.metrics_dc[row, d, j], single.metrics_dc[0, d, j])
    assert set(batch.signals) == set(single.signals)
    for name, ref in single.signals.items():
        _assert_within_rounding(name, batch.signals[name][row], ref[0])


def _mixed_scenarios(tmp_path, paper_dc):
    csv = tmp_path / "profile.csv"
    profile = {"time_s": [0.0, 4.0, 9.0], "power_mw": [0.0, 80.0, -20.0]}
    pd.DataFrame(profile).to_csv(csv, index=False)
    two_groups = {"inertia_h_s": 3.0, "governor": [
        {"share": 0.6, "t1_s": 0.3}, {"share": 0.4, "t1_s": 0.0, "droop_pu": 0.04}],
        "agc": {"ki_per_s": 0.1}}
    delayed = dict(paper_dc, name="late", measurement={"delay_s": 0.2, "filter_tau_s": 0.05})
    ups_only = dict(paper_dc, name="ups", power_mw=40.0, control={"strategy": "ups_only"})
    sim = {"duration_s": 12.0, "step_s": 0.01}
    return [
        make_scenario(datacenter=paper_dc, simulation=sim),
        make_scenario(grid=two_groups, datacenter=[delayed, ups_only], simulation=sim),
        make_scenario(simulation=sim),                                       # no data center
        make_scenario(grid={"base_mw": 100.0, "inertia_h_s": 0.5}, simulation=sim,
                      events=[{"kind": "generation_loss", "time_s": 1.0, "size_mw": 500.0}]),
        make_scenario(datacenter=paper_dc, simulation=sim,                   # over-frequency
                      events=[{"kind": "load_step", "time_s": 2.0, "size_mw": -150.0},
                              {"kind": "load_step", "time_s": 6.0, "size_mw": 60.0}]),
        scenario_from_dict({"simulation": sim, "datacenter": delayed, "event": [
            {"kind": "power_profile", "file": "profile.csv", "time_s": 0.0}]}, base_dir=tmp_path),
    ]


def test_each_scenario_of_a_mixed_batch_equals_its_single_run(tmp_path, paper_dc):
    kinds = _mixed_scenarios(tmp_path, paper_dc)
    order = [i % len(kinds) for i in range(2 * LANES + 5)]        # several blocks, a short last one
    np.random.default_rng(3).shuffle(order)
    batch = simulate([kinds[i] for i in order])
    alone = [simulate(s) for s in kinds]
    assert batch.status.count("ok") < len(order)                   # the diverging one is in there
    # a single run of the common shape takes the fused kernel (kernels/aggregate_fused.py),
    # the mixed batch the general one: the two agree to rounding (docs/kernels.md)
    same = dict(rtol=0.0, atol=1e-11)
    for row, i in enumerate(order):
        ref = alone[i]
        assert batch.status[row] == ref.status[0]
        np.testing.assert_allclose(batch.metrics_grid[row], ref.metrics_grid[0], **same)
        n_dc = len(kinds[i].datacenters)
        np.testing.assert_allclose(batch.metrics_dc[row, :n_dc], ref.metrics_dc[0, :n_dc], **same)
        for name in ("frequency_hz", "p_mech_mw", "p_disturbance_mw", "p_agc_mw"):
            if ref.ok(0):
                np.testing.assert_allclose(batch.signals[name][row], ref.signals[name][0], **same)


def _common_shape_scenarios(paper_dc):
    """The paper's scenarios (the common shape of the fused kernels), one over-frequency case
    and one that diverges (a 500 MW loss on a 100 MW, H = 0.5 s grid)."""
    paper = paper_scenarios()
    sim = {"duration_s": paper[0].simulation.duration_s, "step_s": paper[0].simulation.step_s}
    over = make_scenario(datacenter=paper_dc, simulation=sim, events=[
        {"kind": "load_step", "time_s": 2.0, "size_mw": -150.0},
        {"kind": "load_step", "time_s": 6.0, "size_mw": 60.0}])
    diverging = make_scenario(datacenter=paper_dc, simulation=sim,
                              grid={"base_mw": 100.0, "inertia_h_s": 0.5},
                              events=[{"kind": "generation_loss", "time_s": 1.0, "size_mw": 500.0}])
    return paper + [over, diverging]


@pytest.mark.parametrize("n", [LANES - 3, 2 * LANES + 3])   # one block alone; the threaded batch
def test_common_shape_batch_equals_single_runs_to_rounding(n, paper_dc):
    kinds = _common_shape_scenarios(paper_dc)
    order = [i % len(kinds) for i in range(n)]
    np.random.default_rng(n).shuffle(order)
    if n > len(kinds):
        assert len(set(order)) == len(kinds)
    batch = simulate([kinds[i] for i in order])
    alone = {i: simulate(kinds[i]) for i in set(order)}
    if len(kinds) - 1 in order:
        assert batch.status[order.index(len(kinds) - 1)].startswith("diverged")
    for row, i in enumerate(order):
        assert_batch_row_matches_single(batch, row, alone[i], len(kinds[i].datacenters))


@pytest.mark.parametrize("n", [1, LANES - 1, LANES, LANES + 1])
def test_block_boundaries(n, paper_dc):
    s = make_scenario(datacenter=paper_dc, simulation={"duration_s": 8.0, "step_s": 0.01})
    single = simulate(s, record=False)
    out = simulate([s] * n, record=False)
    assert out.metrics_grid.shape[0] == n
    if n == 1:                                    # the same one-lane path: bit for bit
        np.testing.assert_array_equal(out.metrics_grid, single.metrics_grid)
        np.testing.assert_array_equal(out.metrics_dc, single.metrics_dc)
        return
    # every lane of every block (one block, a full one, a second one with one lane) the same
    # bits; the block path against the single run within the bounds
    first = simulate([s] * (LANES - 1), record=False)
    np.testing.assert_array_equal(out.metrics_grid, np.broadcast_to(first.metrics_grid[0],
                                                                    out.metrics_grid.shape))
    np.testing.assert_array_equal(out.metrics_dc, np.broadcast_to(first.metrics_dc[0],
                                                                  out.metrics_dc.shape))
    for row in range(n):
        assert_batch_row_matches_single(out, row, single, 1)
