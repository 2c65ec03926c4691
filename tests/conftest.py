"""Shared helpers for the tests: small scenario builders on the public API."""

from __future__ import annotations

import copy

import pytest

from dcffr import scenario_from_dict

PAPER_DC = {"name": "dc", "power_mw": 20.0, "pue": 1.2,
            "it": {"k_mw_per_hz": 10.0, "tau_s": 0.05},
            "ups": {"k_mw_per_hz": 15.0, "tau_s": 0.1, "energy_mwh": 5.0},
            "control": {"strategy": "coordinated", "deadband_hz": 0.03}}


def make_scenario(grid=None, events=None, datacenter=None, simulation=None, **extra):
    """Scenario from plain dicts (deep-copied), validated by the real loader."""
    data = {"simulation": simulation or {"duration_s": 60.0, "step_s": 0.01},
            "grid": grid or {},
            "event": events if events is not None else
            [{"kind": "generation_loss", "time_s": 5.0, "size_mw": 200.0}]}
    if datacenter is not None:
        data["datacenter"] = datacenter
    data.update(extra)
    return scenario_from_dict(copy.deepcopy(data))


@pytest.fixture
def paper_dc():
    return copy.deepcopy(PAPER_DC)
