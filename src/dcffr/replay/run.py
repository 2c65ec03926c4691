"""Replay a measured frequency recording through one or several sites, open loop, in chunks.

:func:`replay` streams the recording chunk by chunk through the prescribed-frequency kernel
(:class:`~dcffr.prescribed.engine.PrescribedLanes`, one lane per data center of each site
variant) and every chunk's outputs into the battery tally, the compute-service and activity
statistics and the downsampled time series; memory is bounded by the chunk (plain lanes:
their SOC, ``chunk`` × lanes float64; product lanes: the four rows of the delivery scoring,
``chunk`` × lanes × 4 float64; other lanes: the record, ``chunk`` × lanes × 12 float64).
Definitions of every figure: ``docs/replay.md``.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numba
import numpy as np
import pandas as pd

from ..io.frequency import INTERPOLATIONS, FrequencyRecording, read_ahead
from ..kernels.datacenter import (O_BACKLOG, O_P_COOL, O_P_DC, O_P_IT, O_SOC,
                                  P_DELAY_STEPS, P_STRATEGY, STRATEGIES)
from ..kernels import replay_stats
from ..models.datacenter import DataCenter
from ..params import ScenarioError
from ..kernels.prescribed import N_REC
from ..prescribed.engine import MAX_STEP_S, PrescribedLanes
from ..io.toml import read_toml
from ..scenario import scenario_from_dict
from ..kernels.threads import run_blocks
from .battery import SOC_FLOOR_TOLERANCE, BatteryTally
from .delivery import DeliveryTally
from ..kernels.delivery import score_lanes
from ..kernels.prescribed_product_block import slots_for
from .temperature import TemperatureTally, replay_temperature

#: |f - f0| histogram bin edges [Hz] (the last bin is open)
ABS_DF_BIN_HZ = 0.01
ABS_DF_EDGES_HZ = tuple(np.round(np.arange(51) * ABS_DF_BIN_HZ, 6)) + (math.inf,)
#: backlog percentiles from a time-weighted histogram: 0, then log bins 1e-9..1e3 MWh
_BACKLOG_EDGES = np.concatenate(([0.0], 10.0 ** (replay_stats.BACKLOG_DECADES[0] + np.arange(
    int(np.diff(replay_stats.BACKLOG_DECADES)[0]) * replay_stats.BACKLOG_BINS_PER_DECADE + 1)
    / replay_stats.BACKLOG_BINS_PER_DECADE)))
BACKLOG_PERCENTILES = (50.0, 95.0, 99.0)
DEFERRED_WORK_MWH = 1e-9        #: backlog above this counts as deferred work [MWh]
UPS_POWER_BINS = 40
MIN_CHUNK = 21_600              #: samples per chunk at least (6 h at 1 s)
#: lane-samples per chunk when the kernel records the whole chunk (product lanes, meter
#: models): the record of a chunk is N_REC × 8 B × this (≈ 25 MB)
CHUNK_LANE_SAMPLES = 1 << 18
#: samples per chunk of plain lanes (stepped and folded in one pass,
#: ``replay_stats.step_fold_lanes``): the Python per chunk (input, cycling and ageing feeds) is
#: paid 120 times a year at 1 s
STEP_CHUNK = 1 << 18
#: lane-samples of the plain lanes' SOC kept per chunk (8 B each: 16 MB; 16 lanes step
#: 2^17 samples per chunk)
SOC_LANE_SAMPLES = 1 << 21
#: lane-samples per chunk of product lanes stepped, folded and scored in their tasks
#: (``replay_stats.step_fold_product_lanes``; the rows kept for the delivery scoring: N_KEEP ×
#: 8 B × this, 8 MB): the record path's chunks, so that the figures are its bits (the
#: delivery and energy sums are grouped per chunk); 8× as many measured no faster
#: (docs/kernels.md "Product sites stepped and folded per task")
PRODUCT_LANE_SAMPLES = CHUNK_LANE_SAMPLES
DEFAULT_BUCKETS = 5_000         #: buckets of the downsampled time series


@dataclass(frozen=True)
class Site:
    """One site variant: its data centers (the scenario schema's [datacenter] sections)."""

    name: str
    datacenters: tuple[DataCenter, ...]
    path: str | None = None
    sha256: str | None = None


#: the grid a site file is validated with (:func:`load_site`; the trace gives the nominal)
SITE_GRID = {"model": "prescribed", "time_s": [0.0, 1.0], "frequency_hz": [50.0, 50.0]}


def load_site(path: str | Path) -> Site:
    """Read SITE.toml: only ``[datacenter]`` / ``[[datacenter]]`` sections (and ``name``)."""
    path = Path(path)
    data = read_toml(path, "site")
    extra = sorted(set(data) - {"datacenter", "name", "description"})
    if extra:
        raise ScenarioError(f"{path}: {extra[0]}: not a site section (a site file holds only "
                            "[datacenter] sections, name and description)")
    if "datacenter" not in data:
        raise ScenarioError(f"{path}: datacenter: missing (a site needs at least one "
                            "[datacenter] section)")
    # validated as the data centers of a prescribed-frequency scenario: its nominal frequency
    # comes from the trace, so a product's is checked against the trace in replay()
    sc = scenario_from_dict({"grid": SITE_GRID, "datacenter": data["datacenter"]}, path.parent)
    return Site(name=str(data.get("name", path.stem)), datacenters=sc.datacenters,
                path=str(path), sha256=hashlib.sha256(path.read_bytes()).hexdigest())


def check_site_step(site: Site, step_s: float) -> None:
    """The SOC limits switch at step boundaries: the BMS taper band must last at least two
    steps at full power (the simulator's rule, ``dcffr.scenario``)."""
    for d, dc in enumerate(site.datacenters):
        pre = f"{site.name}: datacenter" + ("" if len(site.datacenters) == 1 else f"[{d}]")
        band_s = dc.ups.energy_mwh * dc.ups.soc_taper * 3600.0 / max(
            dc.ups_power_max_mw(), dc.ups_charge_max_mw(), 1e-12)
        if band_s < 2.0 * step_s:
            raise ScenarioError(f"{pre}.ups.soc_taper = {dc.ups.soc_taper}: the SOC taper band "
                                f"lasts {band_s:.3g} s at full power, must be >= 2 replay steps "
                                f"({2 * step_s:g} s): raise soc_taper or energy_mwh")


@dataclass
class ReplayResult:
    """Per lane (site variant × data center) summary dicts, the downsampled time series and
    what the plots need."""

    summaries: list[dict]
    timeseries: pd.DataFrame
    lane_names: list[str]
    abs_df_edges_hz: tuple
    abs_df_time_s: np.ndarray
    extras: dict = field(default_factory=dict)


def hold_and_input(rec: FrequencyRecording, a: int, b: int, interpolation: str
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Samples a..b-1: how long each is held [s] (0 for the last sample and, with gaps
    skipped, the last sample before each gap) and the deviation held over it [Hz]
    (one compiled pass, :func:`dcffr.kernels.replay_input.hold_and_deviation`)."""
    from ..kernels.replay_input import hold_and_deviation

    return hold_and_deviation(rec.time_s, rec.frequency_hz, rec.nominal_hz, rec.gap_index, a, b,
                              interpolation == "linear", rec.gap_policy == "skip")


def task_lanes(lanes: int) -> int:
    """Lanes per task of a chunk of plain lanes: one lane alone, else a SIMD group
    (:data:`~dcffr.kernels.replay_stats.TASK_LANES`; a short last group is fine)."""
    return 1 if lanes == 1 else min(replay_stats.TASK_LANES, lanes)


def product_task_lanes(lanes: int) -> int:
    """Lanes per task of a chunk of product lanes: at most a SIMD group
    (:data:`~dcffr.kernels.replay_stats.TASK_LANES`, stepped together by
    ``run_product_block``), fewer so that every thread has a task (3 lanes on 2 threads are
    tasks of 2 and 1)."""
    return min(replay_stats.TASK_LANES, -(-lanes // numba.get_num_threads()))


def lone_lane_task(lanes: int, width: int) -> bool:
    """Whether a chunk's tasks of ``width`` lanes each (the last one shorter) include a task
    of one lane: the one that steps into a sub-chunk record."""
    return width == 1 or lanes % width == 1


class ValueCounts:
    """A multiset of floats kept as its distinct values and their counts, fed chunk by chunk:
    exact mean, max and percentiles (numpy's default linear rule) in memory bounded by the
    number of distinct values (activation durations at a regular sampling interval: a few
    hundred), not by their count. All figures are 0.0 while empty."""

    def __init__(self):
        self.values = np.zeros(0)
        self.counts = np.zeros(0, dtype=np.int64)

    def copy(self) -> "ValueCounts":
        out = ValueCounts()
        out.values, out.counts = self.values.copy(), self.counts.copy()
        return out

    def add(self, x: np.ndarray) -> None:
        if not x.size:
            return
        values, inverse = np.unique(np.concatenate((self.values, x)), return_inverse=True)
        weights = np.concatenate((self.counts, np.ones(x.size, dtype=np.int64)))
        self.values = values
        self.counts = np.bincount(inverse.ravel(), weights, values.size).astype(np.int64)

    @property
    def size(self) -> int:
        return int(self.counts.sum())

    def mean(self) -> float:
        return float(np.dot(self.values, self.counts) / self.size) if self.size else 0.0

    def max(self) -> float:
        return float(self.values[-1]) if self.size else 0.0

    def percentile(self, q: float) -> float:
        """As ``np.percentile(all values, q)``: linear between the order statistics around
        rank (n − 1) q / 100."""
        n = self.size
        if not n:
            return 0.0
        rank = (n - 1) * (q / 100.0)
        lo = int(math.floor(rank))
        ends = np.cumsum(self.counts)              # order statistic i is values[k], ends[k] > i
        a, b = self.values[np.searchsorted(ends, [lo, min(lo + 1, n - 1)], side="right")]
        t = rank - lo
        return float(a + (b - a) * t if t < 0.5 else b - (b - a) * (1.0 - t))


class _Stats:
    """Compute-service and activity statistics per lane, fed chunk by chunk
    (:func:`~dcffr.kernels.replay_stats.fold_chunk`, which also folds the battery tally's
    energy sums and SOC range and the downsampled series in the same pass)."""

    def __init__(self, lanes: PrescribedLanes):
        dcs = lanes.datacenters
        n = lanes.lanes
        self.p0 = np.array([d.power_mw for d in dcs])
        self.it0 = np.array([d.it_power_mw() for d in dcs])
        self.ups_lo = np.array([-d.ups_charge_max_mw() for d in dcs])
        self.ups_hi = np.array([d.ups_power_max_mw() for d in dcs])
        # product lanes: the UPS was asked for the services' request less what IT delivered
        # (O_CMD - O_DEFER), the shortfall at the floor is counted against it (docs/replay.md)
        self.product = lanes.rows[:, P_STRATEGY] == STRATEGIES["product"]
        self.ups_time = np.zeros((n, UPS_POWER_BINS))
        self.backlog_time = np.zeros((n, _BACKLOG_EDGES.size))     # last: above the top edge
        self.acc = np.zeros((replay_stats.N_ACC, n))
        self.acc[replay_stats.A_REBOUND] = self.acc[replay_stats.A_IT_REBOUND] = -np.inf
        self.acc[replay_stats.A_OPEN_START] = np.nan
        self.durations = [ValueCounts() for _ in range(n)]
        self.clock_s = 0.0

    def add(self, hold: np.ndarray, held_s: float, tally: BatteryTally, series: "_Buckets",
            temperature_c: np.ndarray, record: np.ndarray | None = None,
            step: tuple | None = None, soc: np.ndarray | None = None,
            kept: np.ndarray | None = None, score: tuple | None = None) -> np.ndarray:
        """Fold one chunk (``held_s``: the sum of ``hold``) and feed the tally's cycling and
        ageing, tasks on the pool's threads (a thread takes the next task when done: no task
        waits for a slow thread's block). Either ``record`` (N_REC, lanes, >= n), the kernel's
        record of the chunk (one task per lane), or ``step`` (:meth:`PrescribedLanes.lane_args`
        and the sub-chunk record of a one-lane task, every lane fast): each task steps its
        lanes (:func:`task_lanes`: a SIMD group) and folds them as it goes
        (:func:`~dcffr.kernels.replay_stats.step_fold_lanes`), the SOC into ``soc`` (lanes,
        >= n). With ``kept`` (N_KEEP, lanes, >= n; every lane a product lane with an ideal
        meter) the tasks step their lanes by
        :func:`~dcffr.kernels.replay_stats.step_fold_product_lanes` (:func:`product_task_lanes`
        each, ``step``'s record: a lone lane's sub-chunk), keep the rows the delivery scoring reads,
        then score them (:func:`~dcffr.kernels.delivery.score_lanes` with ``score``, its
        arguments after the lane range). Returns the chunk's (lanes, rows, 3, buckets) min /
        max / mean of the series' rows."""
        lanes, n = self.acc.shape[1], hold.size
        # an activation ends at an inactive sample after an active one: at most every other
        dur = np.empty((lanes, (n + 1) // 2 + 1))
        count = np.zeros(lanes, dtype=np.int64)
        out = np.empty((lanes, len(replay_stats.SERIES_ROWS), 3, -(-n // series.size)))
        fold = (self.clock_s, self.p0, self.it0, self.ups_lo, self.ups_hi, DEFERRED_WORK_MWH,
                self.product, tally.floor + SOC_FLOOR_TOLERANCE, series.size, self.acc,
                self.ups_time, self.backlog_time, dur, count, tally.energy, tally.soc_range,
                out)
        if kept is not None:
            soc = kept[replay_stats.K_SOC, :, :n]
        else:
            soc = record[O_SOC, :, :n] if step is None else soc[:, :n]

        def task(b0):
            b1 = min(b0 + width, lanes)
            if step is None:
                replay_stats.fold_chunk(b0, b1, record, hold, *fold)
            elif kept is not None:
                replay_stats.step_fold_product_lanes(
                    b0, b1, slots_for(step[0], step[1], b0, b1 - b0), *step, kept, *fold)
                score_lanes(b0, b1, *score)
            else:
                replay_stats.step_fold_lanes(b0, b1, *step, soc, *fold)
            tally.add_cycling(soc, hold, temperature_c, range(b0, b1))
            for b in range(b0, b1):
                self.durations[b].add(dur[b, :count[b]])
        width = 1 if step is None else (task_lanes(lanes) if kept is None
                                        else product_task_lanes(lanes))
        run_blocks(task, lanes, width)
        self.clock_s += held_s
        return out

    def summary(self, b: int, analysed_s: float) -> dict:
        acc = self.acc[:, b]
        dur = self.durations[b].copy()
        if acc[replay_stats.A_PREV_ACTIVE] > 0.5:             # the run still open at the end
            dur.add(np.array([self.clock_s - acc[replay_stats.A_OPEN_START]]))
        backlog_max = acc[replay_stats.A_BACKLOG_MAX]
        cum = np.cumsum(self.backlog_time[b])
        total = cum[-1] if cum.size else 0.0
        upper = np.append(_BACKLOG_EDGES[1:], backlog_max)

        def backlog_pct(q):
            if total <= 0:
                return 0.0
            k = int(np.searchsorted(cum, q / 100.0 * total, side="left"))
            return 0.0 if k == 0 else float(min(upper[k], backlog_max))

        out = {
            "activations": int(acc[replay_stats.A_ACTIVATIONS]),
            "activation_time_s": float(acc[replay_stats.A_ACTIVE_TIME]),
            "activation_duration_mean_s": dur.mean(),
            "activation_duration_p50_s": dur.percentile(50),
            "activation_duration_p95_s": dur.percentile(95),
            "activation_duration_max_s": dur.max(),
            "it_energy_deferred_mwh": float(acc[replay_stats.A_DEFERRED]),
            "it_energy_caught_up_mwh": float(acc[replay_stats.A_CAUGHT_UP]),
            "backlog_max_mwh": float(backlog_max),
            "time_with_deferred_work_s": float(acc[replay_stats.A_DEFERRED_TIME]),
            "task_delay_ratio": float(acc[replay_stats.A_DEFERRED] * 3600.0
                                      / (self.it0[b] * analysed_s))
            if analysed_s > 0 else 0.0,
            "rebound_max_draw_above_nominal_mw": float(max(acc[replay_stats.A_REBOUND], 0.0)),
            "it_max_above_nominal_mw": float(max(acc[replay_stats.A_IT_REBOUND], 0.0)),
            "ups_power_bin_edges_mw": np.linspace(self.ups_lo[b], self.ups_hi[b],
                                                  UPS_POWER_BINS + 1).tolist(),
            "ups_power_time_s": [float(x) for x in self.ups_time[b]],
        }
        for q in BACKLOG_PERCENTILES:
            out[f"backlog_p{q:g}_mwh"] = backlog_pct(q)
        return out


class _Buckets:
    """Downsampled time series: per bucket of ``size`` samples the min / max / mean of the
    frequency and of each lane's SOC, UPS power, site power and backlog."""

    SIGNALS = ("soc", "p_ups_mw", "p_dc_mw", "backlog_mwh", "it_reduction_mw")   # SERIES_ROWS

    def __init__(self, size: int, prefixes: list[str]):
        self.size = size
        self.prefixes = prefixes
        self.parts: list[dict] = []

    def add(self, t: np.ndarray, f_min: np.ndarray, f_max: np.ndarray,
            stats: np.ndarray) -> None:
        """One chunk: sample times [s], the frequency's bucket min / max [Hz] and the lanes'
        (lanes, rows, 3, buckets) statistics of :meth:`_Stats.add`."""
        cols = {"time_s": t[::self.size], "frequency_hz_min": f_min, "frequency_hz_max": f_max}
        for b, prefix in enumerate(self.prefixes):
            for i, name in enumerate(self.SIGNALS):
                for k, what in enumerate(("min", "max", "mean")):
                    cols[f"{prefix}{name}_{what}"] = stats[b, i, k]
        self.parts.append(cols)

    def frame(self) -> pd.DataFrame:
        keys = self.parts[0].keys()
        return pd.DataFrame({k: np.concatenate([p[k] for p in self.parts]) for k in keys})


def _chunk_inputs(recording: FrequencyRecording, chunk: int, size: int, interpolation: str,
                  abs_time: np.ndarray, delivery: DeliveryTally):
    """Per chunk of the recording: (a, b, hold [s], deviation [Hz], the hold's sum [s], the
    frequency's bucket min and max [Hz], the delivery's requirement or None without product
    lanes), the |Δf| histogram ``abs_time`` folded in chunk order (:func:`replay` computes
    them one chunk ahead on a worker thread: compiled, GIL released)."""
    for a in range(0, recording.samples, chunk):
        b = min(a + chunk, recording.samples)
        hold, df = hold_and_input(recording, a, b, interpolation)
        buckets = -(-(b - a) // size)
        f_min, f_max = np.empty(buckets), np.empty(buckets)
        replay_stats.fold_frequency(recording.frequency_hz[a:b], hold, recording.nominal_hz,
                                    ABS_DF_BIN_HZ, abs_time, size, f_min, f_max)
        requirement = (delivery.requirement(recording.time_s[a:b], recording.frequency_hz[a:b])
                       if delivery.lanes else None)
        yield a, b, hold, df, float(hold.sum()), f_min, f_max, requirement


def replay(recording: FrequencyRecording, sites: Sequence[Site], *,
           interpolation: str = "hold", temperature_c: float | None = None,
           chemistry: str = "lfp", chunk_samples: int | None = None,
           buckets: int = DEFAULT_BUCKETS,
           prices=None) -> ReplayResult:
    """Replay ``recording`` through every data center of every site (one lane each).

    The site model steps at each sample's interval (cut into sub-steps of at most 1 s), the
    frequency held (or, ``interpolation="linear"``, the mean of the straight line to the next
    sample held) over it. Gaps: with ``gap_policy = "skip"`` the state is carried across
    unchanged and the gap's time is in no statistic. ``temperature_c``: the constant cell
    temperature [°C] (default 25), or None to use the recording's temperature column
    (:mod:`dcffr.replay.temperature`). ``prices``
    (:class:`~dcffr.replay.money.Prices`): availability revenue of the product sites.
    ``chunk_samples``: samples per chunk (default: CHUNK_LANE_SAMPLES / lanes, at least
    MIN_CHUNK); any chunking gives the same figures (to rounding). Returns a :class:`ReplayResult`.
    """
    if interpolation not in INTERPOLATIONS:
        raise ScenarioError(f"interpolation = {interpolation!r}: must be one of "
                            + ", ".join(map(repr, INTERPOLATIONS)))
    temps = TemperatureTally(recording, replay_temperature(recording, temperature_c))
    if not sites:
        raise ScenarioError("site: none given")
    if prices is not None:
        prices.check(sites, unused=False)
    step_s = min(recording.sampling_interval_s, MAX_STEP_S)
    for s in sites:
        check_site_step(s, step_s)
        for d, dc in enumerate(s.datacenters):
            for k, svc in enumerate(dc.control.service):
                if svc.spec.f_nominal_hz != recording.nominal_hz:
                    pre = "datacenter" if len(s.datacenters) == 1 else f"datacenter[{d}]"
                    raise ScenarioError(
                        f"{s.name}: {pre}.control.service[{k}].product = {svc.product!r}: a "
                        f"{svc.spec.f_nominal_hz:g} Hz product on a {recording.nominal_hz:g} Hz "
                        "trace")
    dcs, names, owners = [], [], []
    for v, s in enumerate(sites):
        for dc in s.datacenters:
            dcs.append(dc)
            owners.append((v, s, dc))
            names.append(s.name if len(s.datacenters) == 1 else f"{s.name}/{dc.name}")
    lanes = PrescribedLanes(dcs, recording.sampling_interval_s)
    tally = BatteryTally([dc.ups for dc in dcs], chemistry=chemistry)
    stats = _Stats(lanes)
    delivery = DeliveryTally(dcs, recording.sampling_interval_s)
    # plain lanes: stepped and folded in one compiled call per task (only their SOC is kept
    # per chunk); product lanes with an ideal meter: stepped, folded and scored in their tasks
    # (the rows of the delivery scoring kept per chunk); else (meter models, plain and product
    # lanes mixed) the kernel's record of the whole chunk
    stepped = lanes.all_fast and not delivery.lanes
    product_tasks = lanes.product_fast and delivery.lanes == list(range(len(dcs)))
    single = len(dcs) == 1
    size = max(1, int(math.ceil(recording.samples / buckets)))
    if chunk_samples is None:
        per_chunk = (SOC_LANE_SAMPLES if stepped else PRODUCT_LANE_SAMPLES if product_tasks
                     else None)
        chunk_samples = max(MIN_CHUNK, min(STEP_CHUNK, per_chunk // len(dcs))) \
            if per_chunk else max(MIN_CHUNK, CHUNK_LANE_SAMPLES // len(dcs))
    chunk = max(size, (int(chunk_samples) // size) * size)
    series = _Buckets(size, [""] if single else [f"v{k}_" for k in range(len(dcs))])
    abs_time = np.zeros(len(ABS_DF_EDGES_HZ) - 1)
    if stepped:
        # only a task of one lane steps into a sub-chunk record (its row); SIMD groups fold
        # their buffers (replay_stats.step_fold_lanes)
        record = np.empty((N_REC, lanes.lanes, min(replay_stats.SUB_CHUNK_SAMPLES, chunk)
                           if lone_lane_task(lanes.lanes, task_lanes(lanes.lanes)) else 0))
        soc = np.empty((lanes.lanes, chunk))
    elif product_tasks:
        # the sub-chunk record of a task of one lane (as above) and the kept rows
        record = np.empty((N_REC, lanes.lanes, min(replay_stats.PRODUCT_SUB_CHUNK_SAMPLES, chunk)
                           if lone_lane_task(lanes.lanes, product_task_lanes(lanes.lanes))
                           else 0))
        kept = np.empty((replay_stats.N_KEEP, lanes.lanes, chunk))
    else:
        record = soc = None
    analysed = 0.0
    for a, b, hold, df, held, f_min, f_max, requirement in read_ahead(
            _chunk_inputs(recording, chunk, size, interpolation, abs_time, delivery)):
        recording.release_before(a)      # a recording in temporary files: bounded memory
        f = recording.frequency_hz[a:b]
        t = recording.time_s[a:b]
        if product_tasks:
            step = lanes.lane_args(df, hold, record)
            k = kept[:, :, :b - a]
            out = []

            def tasks(score):        # called by delivery.add once the requirement is known
                out.append(stats.add(hold, held, tally, series, temps.chunk(a, b, hold),
                                     step=step, kept=kept, score=score))
            delivery.add(t, f, hold, k[replay_stats.K_P_DC], k[replay_stats.K_SOC],
                         k[replay_stats.K_LOAD], k[replay_stats.K_BACKLOG],
                         None if prices is None else prices.at(t), score_with=tasks,
                         requirement=requirement)
            series.add(t, f_min, f_max, out[0])
            lanes.lanes_stepped()
            analysed += held
            continue
        step = lanes.lane_args(df, hold, record) if stepped else None
        if not stepped:
            record = lanes.run(df, hold, record)
        series.add(t, f_min, f_max, stats.add(hold, held, tally, series,
                                              temps.chunk(a, b, hold),
                                              None if stepped else record, step, soc))
        if stepped:
            lanes.lanes_stepped()
        elif delivery.lanes:
            r = record[:, :, :b - a]
            delivery.add(t, f, hold, r[O_P_DC], r[O_SOC], r[O_P_IT] + r[O_P_COOL],
                         r[O_BACKLOG], None if prices is None else prices.at(t),
                         requirement=requirement)
        analysed += held
    battery = tally.summary()
    trace = recording.summary()
    summaries = []
    for k, (v, s, dc) in enumerate(owners):
        row = {"site": s.name, "datacenter": dc.name, "site_sha256": s.sha256}
        row.update(trace)
        row["analysed_time_s"] = analysed
        row["interpolation"] = interpolation
        row["replay_step_s"] = step_s
        row["delay_samples"] = int(lanes.rows[k, P_DELAY_STEPS])
        row.update(temps.summary())
        row.update(battery[k])
        row.update(stats.summary(k, analysed))
        row.update(delivery.summary(k, analysed))
        summaries.append(row)
    return ReplayResult(summaries=summaries, timeseries=series.frame(), lane_names=names,
                        abs_df_edges_hz=ABS_DF_EDGES_HZ, abs_df_time_s=abs_time,
                        extras={"datacenters": tuple(dcs),
                                "worst_events": [delivery.worst_event(k) for k in range(len(dcs))],
                                "failure_lanes": list(delivery.lanes),
                                "failure_rows": delivery.failure_rows})
