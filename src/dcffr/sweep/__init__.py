"""Parameter sweeps at scale: vectorised, resumable, in-process or on Dask (``dcffr sweep``).

See README "Parameter sweeps" for the file format and :mod:`dcffr.sweep.plan` for how
validation and packing are made fast.
"""

from .plan import SweepPlan, build_plan, compute_chunk
from .runner import run_sweep, run_sweep_file
from .spec import Axis, SweepSpec, apply_override, load_sweep, parse_sweep

__all__ = ["Axis", "SweepPlan", "SweepSpec", "apply_override", "build_plan", "compute_chunk",
           "load_sweep", "parse_sweep", "run_sweep", "run_sweep_file"]
