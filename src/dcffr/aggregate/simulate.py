"""Kernel entry of the aggregated grid path: packed scenarios → compiled batch kernel →
BatchResult."""

from __future__ import annotations

import numpy as np

from ..kernels import aggregate as aggregate_kernel
from ..kernels.aggregate_fused import fused_shape, simulate_block_batch, simulate_block_fused
from ..kernels.datacenter import N_OUT, OUTPUT_NAMES
from ..kernels.metrics import DC_METRICS, GRID_METRICS, rocof_lag_steps
from ..kernels.threads import run_blocks
from ..results import BatchResult, datacenter_prefix, status_text
from ..scenario import Scenario
from .pack import PackedBatch, pack


def run_packed(packed: PackedBatch, record: bool):
    """Run packed aggregate-grid inputs through the batch kernel.

    Returns (recording (n, n_rec, n_signals) or a dummy, metrics_grid, metrics_dc,
    status codes, failure times [s]).
    """
    n = packed.grid.shape[0]
    nd = packed.dc.shape[1]
    n_rec = packed.n_steps // packed.record_every + 1
    n_sig = aggregate_kernel.N_GRID_SIG + nd * N_OUT
    # the common shape
    fused = fused_shape(packed.gov, packed.dc, packed.n_prof, packed.trip, packed.method)
    one_lane = fused and n == 1
    if not record:
        rec = np.zeros((1, 1, 1))
    elif one_lane:                             # writes every entry of its recording
        rec = np.empty((n, n_rec, n_sig))
    else:
        rec = np.full((n, n_rec, n_sig), np.nan)
    mg = np.full((n, len(GRID_METRICS)), np.nan)
    md = np.full((n, nd, len(DC_METRICS)), np.nan)
    status = np.zeros(n, dtype=np.int64)
    fail_t = np.full(n, np.nan)
    inputs = aggregate_kernel.Inputs(packed.grid, packed.gov, packed.dc, packed.n_dc,
                                     packed.step_t, packed.step_mw, packed.prof_t, packed.prof_mw,
                                     packed.n_prof, packed.trip)
    run = aggregate_kernel.Run(float(packed.step_s), int(packed.n_steps), int(packed.method),
                               int(packed.record_every), bool(record),
                               rocof_lag_steps(packed.step_s))
    outputs = aggregate_kernel.Outputs(rec, mg, md, status, fail_t)
    # (the fused kernels take the inputs without their last field, the trip rows: fused_shape
    # admits no trip)
    if one_lane:                            # one run: one lane, its step in registers
        simulate_block_fused(0, aggregate_kernel.ONE_LANE, *inputs[:-1], *run, *outputs)
    elif fused:                             # blocks of LANES, on the cores' threads
        run_blocks(simulate_block_batch, n, aggregate_kernel.LANES,
                   aggregate_kernel.BLOCK_LANES, *inputs[:-1], *run, *outputs)
    else:
        products = aggregate_kernel.products_token(packed.dc)   # service code only if needed
        if n == 1:                          # one scenario: one lane
            aggregate_kernel.simulate_block(0, aggregate_kernel.ONE_LANE, products, *inputs,
                                            *run, *outputs)
        elif n <= aggregate_kernel.LANES:   # one block: no thread pool (nor its compilation)
            aggregate_kernel.simulate_block(0, aggregate_kernel.BLOCK_LANES, products, *inputs,
                                            *run, *outputs)
        else:                               # its parallel kernel: ~2x less CPU per step than
            # the block called per thread (docs/kernels.md "Session 14"); the general path's
            # batches are compared with single runs to 1e-11, not bit for bit
            aggregate_kernel.simulate_batch(products, inputs, run, outputs)
    return rec, mg, md, status, fail_t


def signal_names(dc_names: tuple[str, ...], n_slots: int, single: bool) -> list[str]:
    """Names of the recorded columns: the grid signals, then each data-center slot's outputs."""
    names = list(aggregate_kernel.GRID_SIGNALS)
    for d in range(n_slots):
        prefix = datacenter_prefix(dc_names, d, single)
        names += [prefix + s for s in OUTPUT_NAMES]
    return names


def simulate_packed(packed: PackedBatch, dc_names: tuple[tuple[str, ...], ...],
                    record: bool) -> BatchResult:
    """Run a packed batch and name its outputs (signals only when ``record``)."""
    n = packed.grid.shape[0]
    rec, mg, md, status, fail_t = run_packed(packed, record)
    signals: dict[str, np.ndarray] = {}
    # (arange * step_s) * record_every, the product skipped when it is the identity (x * 1 = x)
    time_s = np.arange(packed.n_steps // packed.record_every + 1, dtype=np.float64) * packed.step_s
    if packed.record_every != 1:
        time_s *= packed.record_every
    if record:
        single = all(len(names) <= 1 for names in dc_names)
        names = signal_names(dc_names[0], packed.dc.shape[1], single)
        signals = {name: rec[:, :, j] for j, name in enumerate(names)}
    return BatchResult(time_s=time_s, signals=signals, metrics_grid=mg, metrics_dc=md,
                       dc_names=dc_names,
                       status=tuple(status_text(status[i], fail_t[i]) for i in range(n)))


def simulate_aggregate(scenarios: list[Scenario], record: bool) -> BatchResult:
    """Simulate aggregate-grid scenarios in one batched compiled call."""
    dc_names = tuple(tuple(d.name for d in s.datacenters) for s in scenarios)
    return simulate_packed(pack(scenarios), dc_names, record)
