"""Simulate scenarios: each batch goes to its grid path (aggregate, network or prescribed)
and comes back as one :class:`~dcffr.results.BatchResult`."""

from __future__ import annotations

from .aggregate.simulate import simulate_aggregate
from .models.grid import AggregateGrid, PrescribedGrid
from .params import ScenarioError
from .prescribed.simulate import simulate_prescribed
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
        return simulate_aggregate(scenarios, record)
    if isinstance(scenarios[0].grid, PrescribedGrid):
        return simulate_prescribed(scenarios, record)
    from .network.from_scenario import simulate_network_scenarios  # imported on first use

    return simulate_network_scenarios(scenarios, record)
