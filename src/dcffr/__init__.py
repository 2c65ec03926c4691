"""dcffr: fast frequency response from data centers (IT workload modulation + UPS)."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("dcffr")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

from .io.files import ensure_numba_cache_dir

ensure_numba_cache_dir()               # before numba is first imported (no writable HOME)

from .params import ScenarioError  # noqa: E402
from .results import BatchResult  # noqa: E402
from .scenario import Scenario, load_scenario, scenario_from_dict  # noqa: E402
from .solver import simulate  # noqa: E402

__all__ = ["BatchResult", "Scenario", "ScenarioError", "load_scenario", "scenario_from_dict",
           "simulate", "__version__"]
