"""Run scenarios through the compiled batch kernels and collect a :class:`BatchResult`."""

from __future__ import annotations

import numpy as np

from . import system
from .kernels import aggregate as K
from .kernels.datacenter import N_OUT, OUTPUT_NAMES
from .kernels.metrics import DC_METRICS, GRID_METRICS, rocof_lag_steps
from .models.grid import AggregateGrid
from .params import ScenarioError
from .results import BatchResult
from .scenario import Scenario


def simulate(scenarios: Scenario | list[Scenario], record: bool = True) -> BatchResult:
    """Simulate one scenario or a batch (same grid model, step and duration).

    ``record=False`` keeps metrics only (for sweeps): memory is O(n) instead of O(n * steps).
    """
    if isinstance(scenarios, Scenario):
        scenarios = [scenarios]
    scenarios = list(scenarios)
    if not scenarios:
        raise ScenarioError("no scenarios to simulate")
    models = {s.grid.model for s in scenarios}
    if len(models) > 1:
        raise ScenarioError(f"grid.model: one batch must use one grid model, got {sorted(models)}")
    if isinstance(scenarios[0].grid, AggregateGrid):
        return _simulate_aggregate(scenarios, record)
    from .network_solver import simulate_network_scenarios  # network layer, same contract

    return simulate_network_scenarios(scenarios, record)


def run_packed(pb: system.PackedBatch, record: bool):
    """Run packed aggregate-grid inputs through the batch kernel.

    Returns (recording (n, n_rec, n_signals) or a dummy, metrics_grid, metrics_dc,
    status codes, failure times [s]).
    """
    n = pb.grid.shape[0]
    nd = pb.dc.shape[1]
    n_rec = pb.n_steps // pb.record_every + 1
    n_sig = K.N_GRID_SIG + nd * N_OUT
    rec = np.full((n, n_rec, n_sig), np.nan) if record else np.zeros((1, 1, 1))
    mg = np.full((n, len(GRID_METRICS)), np.nan)
    md = np.full((n, nd, len(DC_METRICS)), np.nan)
    status = np.zeros(n, dtype=np.int64)
    fail_t = np.full(n, np.nan)
    inputs = K.Inputs(pb.grid, pb.gov, pb.dc, pb.n_dc, pb.step_t, pb.step_mw, pb.prof_t,
                      pb.prof_mw, pb.n_prof)
    run = K.Run(float(pb.step_s), int(pb.n_steps), int(pb.method), int(pb.record_every),
                bool(record), rocof_lag_steps(pb.step_s))
    outputs = K.Outputs(rec, mg, md, status, fail_t)
    if n <= K.LANES:       # one block: no thread pool (nor its compilation) needed
        K.simulate_block(0, *inputs, *run, *outputs)
    else:
        K.simulate_batch(inputs, run, outputs)
    return rec, mg, md, status, fail_t


def _simulate_aggregate(scenarios: list[Scenario], record: bool) -> BatchResult:
    pb = system.pack(scenarios)
    n = len(scenarios)
    nd = pb.dc.shape[1]
    n_rec = pb.n_steps // pb.record_every + 1
    rec, mg, md, status, fail_t = run_packed(pb, record)
    dc_names = tuple(tuple(d.name for d in s.datacenters) for s in scenarios)
    signals: dict[str, np.ndarray] = {}
    if record:
        for j, name in enumerate(K.GRID_SIGNALS):
            signals[name] = rec[:, :, j]
        single = all(len(names) <= 1 for names in dc_names)
        for d in range(nd):
            label = dc_names[0][d] if d < len(dc_names[0]) else f"dc{d + 1}"
            prefix = "" if single else f"{label}_"
            for j, name in enumerate(OUTPUT_NAMES):
                signals[prefix + name] = rec[:, :, K.N_GRID_SIG + d * N_OUT + j]
    time_s = np.arange(n_rec) * pb.step_s * pb.record_every
    status_text = tuple("ok" if status[i] == K.STATUS_OK else
                        f"diverged at t = {fail_t[i]:.3f} s" for i in range(n))
    return BatchResult(time_s=time_s, signals=signals, metrics_grid=mg, metrics_dc=md,
                       dc_names=dc_names, status=status_text)
