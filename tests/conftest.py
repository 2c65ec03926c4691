"""Shared helpers for the tests: small scenario builders on the public API."""

from __future__ import annotations

import copy

import pytest

from dcffr import scenario_from_dict

PAPER_DC = {"name": "dc", "power_mw": 20.0, "pue": 1.2,
            "it": {"k_mw_per_hz": 10.0, "tau_s": 0.05},
            "ups": {"k_mw_per_hz": 15.0, "tau_s": 0.1, "energy_mwh": 5.0},
            "control": {"strategy": "coordinated", "deadband_hz": 0.03}}


def product_site_toml(energy_mwh=20.0, lf_mw=3.0, hf_mw=1.0):
    """The site file of the replay money tests: a 20 MW data center whose UPS (``energy_mwh``
    [MWh], SOC 0.5) sells GB dynamic containment low frequency (``lf_mw`` [MW]) and, unless
    ``hf_mw`` is None, high frequency (``hf_mw`` [MW])."""
    text = ('name = "s"\n[datacenter]\nname = "dc"\npower_mw = 20.0\n[datacenter.ups]\n'
            f"energy_mwh = {energy_mwh}\nsoc_initial = 0.5\nsoc_max = 0.9\n"
            '[datacenter.control]\nstrategy = "product"\n[[datacenter.control.service]]\n'
            f'product = "gb-dc-lf"\ncontracted_mw = {lf_mw}\n')
    if hf_mw is not None:
        text += f'[[datacenter.control.service]]\nproduct = "gb-dc-hf"\ncontracted_mw = {hf_mw}\n'
    return text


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
