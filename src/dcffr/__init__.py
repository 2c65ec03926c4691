"""dcffr: fast frequency response from data centers (IT workload modulation + UPS)."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("dcffr")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

from .params import ScenarioError
from .results import BatchResult
from .scenario import Scenario, load_scenario, scenario_from_dict
from .solver import simulate

__all__ = ["BatchResult", "Scenario", "ScenarioError", "load_scenario", "scenario_from_dict",
           "simulate", "__version__"]
