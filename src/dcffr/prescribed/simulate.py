"""Scenarios on the prescribed-frequency grid → :class:`~dcffr.results.BatchResult`.

Each scenario's frequency is sampled at its step times (``hold``: the last sample; ``linear``:
the mean of the straight line over each step, held over it) and drives its data centers open
loop; the ``frequency_hz`` signal is the prescribed frequency. Metrics are the simulator's,
with the event window from t = 0 (there is no event: the whole run is the window).
"""

from __future__ import annotations

import numpy as np

from ..io.frequency import FrequencyRecording, frequency_profile, read_frequency
from ..kernels.datacenter import N_OUT, OUTPUT_NAMES
from ..kernels.metrics import DC_METRICS, GRID_METRICS, rocof_lag_steps
from ..kernels.prescribed import prescribed_metrics
from ..models.grid import PrescribedGrid
from ..params import ScenarioError
from ..results import BatchResult, datacenter_prefix
from ..scenario import Scenario
from .engine import PrescribedLanes


def grid_recording(grid: PrescribedGrid) -> FrequencyRecording:
    """The grid's frequency: its file (gaps held across, as ``gaps = "hold"``) or profile."""
    if grid.frequency_file is not None:
        return read_frequency(grid.frequency_file, nominal_hz=grid.f_nominal_hz, gaps="hold")
    return frequency_profile(grid.time_s, grid.frequency_hz, nominal_hz=grid.f_nominal_hz)


def step_input_hz(recording: FrequencyRecording, time_s: np.ndarray, interpolation: str
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(frequency at the step times [Hz], deviation held over each step [Hz]): the sample
    (``hold``) or the mean of the two ends (``linear``; the last step holds its value)."""
    f = recording.frequency_at(time_s, interpolation)
    held = f.copy()
    if interpolation == "linear":
        held[:-1] = 0.5 * (f[:-1] + f[1:])
    return f, held - recording.nominal_hz


def simulate_prescribed(scenarios: list[Scenario], record: bool) -> BatchResult:
    """Simulate prescribed-grid scenarios (one lane per data center) in one compiled call."""
    sim = scenarios[0].simulation
    for s in scenarios:
        if not isinstance(s.grid, PrescribedGrid):
            raise ScenarioError(f"grid.model = {s.grid.model!r}: this solver needs 'prescribed'")
        if (s.simulation.step_s, s.simulation.n_steps()) != (sim.step_s, sim.n_steps()):
            raise ScenarioError("simulation: all scenarios in one batch must share step_s and "
                                "duration_s")
        if s.events:
            raise ScenarioError(f"event: {len(s.events)} given, but grid.model = 'prescribed' "
                                "takes the frequency as given: events do not apply (remove them)")
        if not s.datacenters:
            raise ScenarioError("datacenter: grid.model = 'prescribed' needs at least one")
    h, n = sim.step_s, sim.n_steps() + 1
    time_s = np.arange(n) * h
    recordings: dict = {}
    f_hz = np.empty((len(scenarios), n))
    df_hz = np.empty((len(scenarios), n))
    f0 = np.empty(len(scenarios))
    for i, s in enumerate(scenarios):
        key = (s.grid.frequency_file, s.grid.time_s, s.grid.frequency_hz, s.grid.f_nominal_hz)
        if key not in recordings:
            recordings[key] = grid_recording(s.grid)
        r = recordings[key]
        if time_s[-1] > r.duration_s * (1 + 1e-12):
            raise ScenarioError(f"simulation.duration_s = {sim.duration_s}: longer than the "
                                f"prescribed frequency ({r.duration_s:g} s)")
        f_hz[i], df_hz[i] = step_input_hz(r, time_s, s.grid.interpolation)
        f0[i] = r.nominal_hz
    nd = max(len(s.datacenters) for s in scenarios)
    lane = np.zeros((len(scenarios), nd), dtype=np.int64)
    dcs, trace, sites = [], [], []
    for i, s in enumerate(scenarios):
        for d, dc in enumerate(s.datacenters):
            lane[i, d] = len(dcs)
            dcs.append(dc)
            trace.append(i)
            sites.append(d)
    lanes = PrescribedLanes(dcs, h, trace, max_step_s=h, sites=sites)
    hold = np.full(n, h)
    hold[-1] = 0.0
    rec = lanes.run(df_hz, hold)
    n_dc = np.array([len(s.datacenters) for s in scenarios], dtype=np.int64)
    mg = np.full((len(scenarios), len(GRID_METRICS)), np.nan)
    md = np.full((len(scenarios), nd, len(DC_METRICS)), np.nan)
    prescribed_metrics(rec, lane, n_dc, lanes.rows, f_hz, f0, np.zeros(len(scenarios)), h,
                       rocof_lag_steps(h), mg, md)
    dc_names = tuple(tuple(d.name for d in s.datacenters) for s in scenarios)
    signals: dict[str, np.ndarray] = {}
    if record:
        single = all(len(names) <= 1 for names in dc_names)
        signals["frequency_hz"] = f_hz
        for d in range(nd):
            prefix = datacenter_prefix(dc_names[0], d, single)
            for j in range(N_OUT):
                sig = np.full((len(scenarios), n), np.nan)
                for i in range(len(scenarios)):
                    if d < n_dc[i]:
                        sig[i] = rec[j, lane[i, d]]
                signals[prefix + OUTPUT_NAMES[j]] = sig
    status = tuple("ok" if np.all(np.isfinite(rec[:, lane[i, :n_dc[i]]])) else
                   "diverged (non-finite data-center state)" for i in range(len(scenarios)))
    return BatchResult(time_s=time_s, signals=signals, metrics_grid=mg, metrics_dc=md,
                       dc_names=dc_names, status=status)
