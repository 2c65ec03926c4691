"""Sweeps over measured frequency: traces × site variants (``[replay]`` in a sweep file).

Format (docs/replay.md, "Sweeps over traces")::

    site = "site.toml"                      # instead of base; relative to the sweep file
    [replay]
    traces = ["a.csv", ["day1.csv", "day2.csv"], "b.parquet"]   # a list = one recording
    names = ["a", "two_days", "b"]          # optional (default: the file stem, "first..last")
    interpolation = "hold"                  # and gaps, unit, nominal_hz, time_column,
    temperature_c = 25.0                    # frequency_column, temperature_column (instead of
                                            # temperature_c), chemistry: as dcffr replay
    [[axis]]
    path = "datacenter.ups.energy_mwh"      # any site parameter by dotted path
    values = [2.0, 5.0]
    [[axis]]
    path = "replay.trace"                   # optional: which traces, by index or name
    values = [0, 2]

Rows are ordered trace-major (every variant of the first trace, then the next trace) and a
chunk never spans two traces: its variants are the lanes of one :func:`dcffr.replay.run.replay`
pass over the trace, so a trace is read and replayed once per chunk, not once per variant
(with the default chunk size, once per sweep unless its variants exceed the memory cap).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .. import __version__
from ..io.files import check_budget, check_output_dir
from ..io.frequency import (GAP_POLICIES, INTERPOLATIONS, UNITS, FrequencyRecording,
                            frequency_profile, read_frequency)
from ..io.toml import read_toml
from ..params import ScenarioError
from ..prescribed.engine import MAX_STEP_S, PrescribedLanes
from ..replay.battery import CELL_MODELS
from ..replay.money import add_net_value, add_wear_cost, read_prices
from ..replay.run import SITE_GRID, Site, check_site_step, load_site, replay
from ..scenario import scenario_from_dict
from .spec import Axis, _parse_axis, check_axes, hash_json, scenario_data

TRACE_PATH = "replay.trace"
TRACE_COLUMN = "trace"
#: [replay] keys besides traces and names, with their defaults (as ``dcffr replay``)
OPTIONS = {"interpolation": "hold", "gaps": "skip", "unit": "hz", "nominal_hz": None,
           "time_column": None, "frequency_column": None, "temperature_c": 25.0,
           "temperature_column": None,
           "chemistry": "lfp", "prices": None, "battery_cost": None, "currency": None}
#: memory of one chunk: the recording while it is read (the reader's peak, README "A year of
#: real frequency": 0.98 GB for 31.5 M samples) and per lane its chunk record (12 outputs ×
#: 21 600 samples × 8 B), tallies and series (≈ 0.2 GB for 16 lanes × a year: 0.4 B/sample)
RECORDING_BYTES_PER_SAMPLE = 32.0
LANE_BYTES = 2.5e6
LANE_BYTES_PER_SAMPLE = 0.4
LANE_CHUNK_BYTES = 256e6          #: lanes of one chunk: at most this much memory
ROW_BYTES_PER_COLUMN = 32.0       #: disk per table value (chunk + final parquet + csv)
COLUMNS_ESTIMATE = 80


@dataclass(frozen=True)
class Trace:
    """One recording of the sweep: a name and its file(s), read as one recording."""

    name: str
    paths: tuple[Path, ...]


@dataclass(frozen=True)
class ReplaySweepSpec:
    """A parsed, checked replay sweep file (the site is parsed but its variants not built)."""

    sweep_path: Path
    site_path: Path
    site_data: dict
    traces: tuple[Trace, ...]          #: the traces swept, in row order
    axes: tuple[Axis, ...]             #: the site axes (the trace axis is ``traces``)
    options: dict                      #: the [replay] options, defaults filled in

    @property
    def site_name(self) -> str:
        return str(self.site_data.get("name", self.site_path.stem))

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(a.values) for a in self.axes)

    @property
    def n_variants(self) -> int:
        return int(math.prod(self.shape))

    @property
    def n(self) -> int:
        return len(self.traces) * self.n_variants

    def canonical(self) -> dict:
        return {"kind": "replay", "site_data": self.site_data,
                "traces": [{"name": t.name, "paths": [str(p) for p in t.paths]}
                           for t in self.traces],
                "axes": [{"name": a.name, "paths": list(a.paths),
                          "weights": None if a.weights is None else list(a.weights),
                          "values": list(a.values)} for a in self.axes],
                "options": self.options}


def is_replay_sweep(data: dict) -> bool:
    """Whether a parsed sweep file is a replay sweep (it has ``site`` or ``[replay]``)."""
    return "site" in data or "replay" in data


def _trace_name(entry: list[Path]) -> str:
    return entry[0].stem if len(entry) == 1 else f"{entry[0].stem}..{entry[-1].stem}"


def _parse_traces(raw: dict, base_dir: Path) -> list[Trace]:
    traces = raw.get("traces")
    if not isinstance(traces, list) or not traces:
        raise ScenarioError(f"replay.traces = {traces!r}: required, a non-empty list of "
                            "frequency files (a nested list of files is one recording)")
    entries = []
    for i, t in enumerate(traces):
        files = t if isinstance(t, list) else [t]
        if not files or not all(isinstance(f, str) and f for f in files):
            raise ScenarioError(f"replay.traces[{i}] = {t!r}: must be a file name or a "
                                "non-empty list of file names (one recording)")
        paths = [(base_dir / f).resolve() for f in files]
        for f, p in zip(files, paths):
            if not p.is_file():
                raise ScenarioError(f"replay.traces[{i}] = {f!r}: no such file ({p})")
        entries.append(paths)
    names = raw.get("names")
    if names is None:
        names = [_trace_name(e) for e in entries]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ScenarioError(f"replay.traces: two traces are named {dup[0]!r} (from their "
                                "file names); give replay.names = [...], one unique name each")
    elif not (isinstance(names, list) and len(names) == len(entries)
              and all(isinstance(n, str) and n for n in names) and len(set(names)) == len(names)):
        raise ScenarioError(f"replay.names = {names!r}: must be {len(entries)} unique non-empty "
                            "strings, one per trace")
    return [Trace(name=n, paths=tuple(e)) for n, e in zip(names, entries)]


def _parse_options(raw: dict) -> dict:
    opts = {k: raw.get(k, v) for k, v in OPTIONS.items()}
    choices = {"interpolation": INTERPOLATIONS, "gaps": GAP_POLICIES, "unit": UNITS,
               "chemistry": tuple(CELL_MODELS)}
    for key, valid in choices.items():
        if opts[key] not in valid:
            raise ScenarioError(f"replay.{key} = {opts[key]!r}: must be one of "
                                + ", ".join(map(repr, valid)))
    for key in ("time_column", "frequency_column", "temperature_column"):
        if opts[key] is not None and not (isinstance(opts[key], str) and opts[key]):
            raise ScenarioError(f"replay.{key} = {opts[key]!r}: must be a column name")
    nom = opts["nominal_hz"]
    if nom is not None and not (isinstance(nom, (int, float)) and not isinstance(nom, bool)
                                and 5.0 < nom <= 1000.0):
        raise ScenarioError(f"replay.nominal_hz = {nom!r}: must be a number in (5, 1000] Hz "
                            "(default: detected, 50 or 60)")
    if opts["temperature_column"] is not None:     # per sample from the trace, not a constant
        if "temperature_c" in raw:
            raise ScenarioError(f"replay.temperature_c = {raw['temperature_c']!r} and "
                                f"replay.temperature_column = {opts['temperature_column']!r}: "
                                "give one (a constant or a column of the traces)")
        opts["temperature_c"] = None
    temp = opts["temperature_c"]
    if temp is not None and not (isinstance(temp, (int, float)) and not isinstance(temp, bool)
            and -40.0 <= temp <= 80.0):
        raise ScenarioError(f"replay.temperature_c = {temp!r}: must be a number within "
                            "[-40, 80] °C (the cell temperature, constant)")
    # money, as dcffr replay's --prices / --battery-cost / --currency
    cost, currency = opts["battery_cost"], opts["currency"]
    if cost is not None and not (isinstance(cost, (int, float)) and not isinstance(cost, bool)
                                 and math.isfinite(cost) and cost >= 0.0):
        raise ScenarioError(f"replay.battery_cost = {cost!r}: must be a number >= 0 (per kWh "
                            "of capacity lost, in replay.currency)")
    if cost is not None and not (isinstance(currency, str) and currency):
        raise ScenarioError(f"replay.currency = {currency!r}: replay.battery_cost needs the "
                            "currency named (e.g. \"EUR\")")
    if opts["prices"] is not None:
        if not (isinstance(opts["prices"], str) and opts["prices"]):
            raise ScenarioError(f"replay.prices = {opts['prices']!r}: must be the prices CSV "
                                "(relative to the sweep file)")
        if cost is None:
            raise ScenarioError("replay.prices: the net value needs the battery wear too: give "
                                "replay.battery_cost (per kWh of capacity lost) and "
                                "replay.currency")
    return opts


def _select_traces(axis_raw: dict, i: int, traces: list[Trace]) -> list[Trace]:
    """The traces a ``replay.trace`` axis names (indices or names), in its order."""
    where = f"axis[{i}] ({TRACE_PATH})"
    extra = sorted(set(axis_raw) - {"path", "values"})
    if extra:
        raise ScenarioError(f"{where}.{extra[0]}: not for the trace axis (give path and values)")
    values = axis_raw.get("values")
    if not isinstance(values, list) or not values:
        raise ScenarioError(f"{where}.values = {values!r}: must be a non-empty list of trace "
                            f"indices 0..{len(traces) - 1} or names")
    by_name = {t.name: t for t in traces}
    out = []
    for v in values:
        if isinstance(v, int) and not isinstance(v, bool) and 0 <= v < len(traces):
            out.append(traces[v])
        elif isinstance(v, str) and v in by_name:
            out.append(by_name[v])
        else:
            raise ScenarioError(f"{where}.values: {v!r} is not a trace (valid: indices 0.."
                                f"{len(traces) - 1} or names {', '.join(map(repr, by_name))})")
    if len({t.name for t in out}) != len(out):
        raise ScenarioError(f"{where}.values = {values!r}: a trace is given twice")
    return out


def parse_replay_sweep(data: dict, sweep_path: Path) -> ReplaySweepSpec:
    """Check a parsed replay sweep mapping and read its site file (variants not yet built)."""
    allowed = {"site", "replay", "axis", "name", "description"}
    unknown = sorted(set(data) - allowed)
    if unknown:
        hint = (" (a replay sweep has site instead of base)" if unknown[0] == "base" else
                " (not in a replay sweep: grid axes only, the table holds the summary numbers)"
                if unknown[0] in ("sample", "output") else "")
        raise ScenarioError(f"sweep {unknown[0]}: unknown key in a replay sweep{hint} "
                            f"(valid: {', '.join(sorted(allowed))})")
    if not isinstance(data.get("site"), str):
        raise ScenarioError(f"sweep site = {data.get('site')!r}: required, the SITE.toml file "
                            "(relative to the sweep file) whose variants are replayed")
    raw = data.get("replay")
    if not isinstance(raw, dict):
        raise ScenarioError("sweep replay: required, a [replay] table with traces = [...]")
    valid = {"traces", "names", *OPTIONS}
    unknown = sorted(set(raw) - valid)
    if unknown:
        raise ScenarioError(f"replay.{unknown[0]}: unknown key (valid: {', '.join(sorted(valid))})")
    base_dir = sweep_path.parent
    site_path = (base_dir / data["site"]).resolve()
    load_site(site_path)                      # its sections and its base values are valid
    site_data = read_toml(site_path, "site")
    traces = _parse_traces(raw, base_dir)
    options = _parse_options(raw)
    if options["prices"] is not None:
        prices = (base_dir / options["prices"]).resolve()
        if not prices.is_file():
            raise ScenarioError(f"replay.prices = {options['prices']!r}: no such file "
                                f"({prices})")
        options["prices"] = str(prices)

    raw_axes = data.get("axis", [])
    if isinstance(raw_axes, dict):
        raw_axes = [raw_axes]
    if not isinstance(raw_axes, list):
        raise ScenarioError("sweep axis: must be one or more [[axis]] tables")
    axes, chosen = [], None
    for i, a in enumerate(raw_axes):
        if isinstance(a, dict) and a.get("path") == TRACE_PATH:
            if chosen is not None:
                raise ScenarioError(f"axis[{i}]: a second {TRACE_PATH} axis")
            chosen = _select_traces(a, i, traces)
            continue
        axis = _parse_axis(i, a, "grid")
        for p in axis.paths:
            if not p.startswith("datacenter."):
                raise ScenarioError(f"axis[{i}].path = {p!r}: a replay sweep moves site "
                                    f"parameters (datacenter.*) and {TRACE_PATH}; the replay "
                                    "options are keys of [replay]")
        axes.append(axis)
    check_axes(axes, site_data, {TRACE_COLUMN, "status"}, "'trace' or 'status'")
    return ReplaySweepSpec(sweep_path=sweep_path.resolve(), site_path=site_path,
                           site_data=site_data, traces=tuple(chosen or traces),
                           axes=tuple(axes), options=options)


def site_from_data(data: dict, base_dir: Path, name: str) -> Site:
    """A site variant from a parsed SITE.toml mapping (as :func:`dcffr.replay.run.load_site`)."""
    # the site file's own validation (a product's nominal is checked against each trace)
    sc = scenario_from_dict({"grid": SITE_GRID, "datacenter": data["datacenter"]}, base_dir)
    return Site(name=name, datacenters=sc.datacenters)


def _read(spec: ReplaySweepSpec, trace: Trace) -> FrequencyRecording:
    o = spec.options
    try:
        return read_frequency(list(trace.paths), time_column=o["time_column"],
                              frequency_column=o["frequency_column"], unit=o["unit"],
                              nominal_hz=o["nominal_hz"], gaps=o["gaps"],
                              temperature_column=o["temperature_column"])
    except ScenarioError as exc:
        raise ScenarioError(f"replay trace {trace.name!r}: {exc}") from None


def variant_values(spec: ReplaySweepSpec, v: int) -> tuple:
    """The site axes' values of variant ``v`` (grid order: first axis slowest)."""
    sub = np.unravel_index(v, spec.shape) if spec.axes else ()
    return tuple(a.values[int(j)] for a, j in zip(spec.axes, sub))


@dataclass
class ReplayPlan:
    """Everything a worker needs to compute any chunk of a replay sweep (picklable).

    Chunk ``cid`` holds trace ``cid // k`` and its variants ``(cid % k) * size`` onwards,
    ``k = ceil(variants / size)`` chunks per trace."""

    spec: ReplaySweepSpec
    sites: list[Site]                  #: one per variant, built and checked
    trace_samples: list[int]           #: samples of each trace (for the memory caps)
    input_hash: str

    @property
    def n(self) -> int:
        return self.spec.n

    @property
    def n_variants(self) -> int:
        return self.spec.n_variants

    # -- the runner's chunking (dcffr.sweep.runner.run_chunks) -----------------------------
    def _per_trace(self, size: int) -> int:
        return max(1, math.ceil(self.n_variants / size))

    def n_chunks(self, size: int) -> int:
        return len(self.spec.traces) * self._per_trace(size)

    def _chunk(self, cid: int, size: int) -> tuple[int, int, int]:
        k = self._per_trace(size)
        t, part = divmod(cid, k)
        return t, part * size, min(self.n_variants, (part + 1) * size)

    def chunk_rows(self, cid: int, size: int) -> int:
        _, lo, hi = self._chunk(cid, size)
        return hi - lo

    def chunk_size_limit(self) -> int:
        per_lane = LANE_BYTES + LANE_BYTES_PER_SAMPLE * max(self.trace_samples)
        return max(1, int(LANE_CHUNK_BYTES // per_lane))

    def auto_chunk_size(self, workers: int | None) -> int:
        """All variants of a trace in one chunk (one pass) unless above the memory cap; then
        equal parts under it."""
        cap = self.chunk_size_limit()
        parts = math.ceil(self.n_variants / cap)
        return math.ceil(self.n_variants / parts)

    def check_chunk_size(self, size: int) -> None:
        cap = self.chunk_size_limit()
        if size > cap:
            raise ScenarioError(f"--chunk-size {size}: {size} site variants in one replay pass "
                                f"would need about {size * (LANE_BYTES + LANE_BYTES_PER_SAMPLE * max(self.trace_samples)) / 2 ** 20:,.0f} "
                                f"MiB, above the {LANE_CHUNK_BYTES / 2 ** 20:.0f} MiB cap; at "
                                f"most {cap} for this sweep")

    def new_manifest(self, size: int) -> dict:
        axes = [TRACE_COLUMN] + [a.name for a in self.spec.axes]
        return {"format": "dcffr-sweep/1", "kind": "replay", "dcffr_version": __version__,
                "input_hash": self.input_hash, "sweep_file": str(self.spec.sweep_path),
                "site": str(self.spec.site_path),
                "traces": [{"name": t.name, "paths": [str(p) for p in t.paths]}
                           for t in self.spec.traces],
                "method": "grid", "n_scenarios": self.n, "n_variants": self.n_variants,
                "chunk_size": size, "n_chunks": self.n_chunks(size), "axes": axes,
                "columns": axes + ["status", "..."], "complete": False}

    # -- one chunk ----------------------------------------------------------------------------
    def compute(self, cid: int, size: int) -> tuple[pd.DataFrame, None]:
        """Replay trace t once through variants lo..hi-1 (one lane each); their table rows."""
        t, lo, hi = self._chunk(cid, size)
        trace = self.spec.traces[t]
        o = self.spec.options
        recording = _read(self.spec, trace)
        prices = None if o["prices"] is None else read_prices(o["prices"], recording)
        result = replay(recording, self.sites[lo:hi],
                        interpolation=o["interpolation"], temperature_c=o["temperature_c"],
                        chemistry=o["chemistry"], prices=prices)
        if o["battery_cost"] is not None:
            add_wear_cost(result, float(o["battery_cost"]), o["currency"])
        if prices is not None:
            add_net_value(result.summaries, o["currency"])
        rows = flat_rows(result.summaries, [len(s.datacenters) for s in self.sites[lo:hi]])
        table = pd.DataFrame(rows)
        for c in table.columns:
            table[c] = pd.to_numeric(table[c], errors="coerce").astype(np.float64)
        cols = {TRACE_COLUMN: [trace.name] * (hi - lo)}
        values = [variant_values(self.spec, v) for v in range(lo, hi)]
        for j, a in enumerate(self.spec.axes):
            cols[a.name] = [vals[j] for vals in values]
        head = pd.DataFrame(cols)
        head["status"] = "ok"
        return pd.concat([head, table.reset_index(drop=True)], axis=1), None


#: summary keys that describe the trace and the run, the same for every lane of a pass
TRACE_KEYS = ("samples", "rows_read", "duration_s", "sampling_interval_s", "nominal_hz",
              "gap_time_s", "nan_samples", "out_of_order_samples", "duplicate_timestamps",
              "conflicting_duplicates", "impossible_samples", "analysed_time_s", "replay_step_s",
              "temperature_c", "temperature_min_c", "temperature_max_c")


#: summary keys that are text (or None), never a table column
TEXT_KEYS = frozenset({"site", "datacenter", "site_sha256", "start", "nominal_source", "unit",
                       "gap_policy", "interpolation", "currency", "temperature_column"})


def _number(v: Any) -> bool:
    """A flat number of the summary (a flag counts as 0/1; None: a number not defined here,
    e.g. years beyond the projection horizon, NaN in the table)."""
    return isinstance(v, (bool, int, float)) or v is None


def flat_rows(summaries: list[dict], dcs_per_variant: list[int]) -> list[dict]:
    """One row of flat numbers (``None`` -> NaN) per variant from the replay's per-lane
    summaries; with several data centers in a site, each one's figures prefixed
    ``<dc name>_`` (the trace's figures once, unprefixed)."""
    rows, k = [], 0
    for n_dc in dcs_per_variant:
        lanes = summaries[k:k + n_dc]
        k += n_dc
        row = {key: lanes[0][key] for key in TRACE_KEYS if key in lanes[0]}
        for s in lanes:
            prefix = "" if n_dc == 1 else f"{s['datacenter']}_"
            for key, v in s.items():
                if key in TRACE_KEYS or key in TEXT_KEYS or not _number(v):
                    continue
                row[prefix + key] = v
        rows.append(row)
    return rows


def build_replay_plan(spec: ReplaySweepSpec) -> ReplayPlan:
    """Build and check every site variant, read and check every trace (one at a time), and
    each variant against each trace's replay step (the SOC taper band, and what the replay
    engine accepts). Raises ScenarioError."""
    site_dir = spec.site_path.parent
    sites = []
    for v in range(spec.n_variants):
        values = variant_values(spec, v)
        try:
            data = scenario_data(spec.site_data, spec.axes, values)
            sites.append(site_from_data(data, site_dir, f"{spec.site_name}_{v}"))
        except ScenarioError as exc:
            desc = ", ".join(f"{a.name} = {x!r}" for a, x in zip(spec.axes, values))
            raise ScenarioError(f"sweep site variant {v} ({desc}): {exc}") from None
    samples, hashes = [], []
    for trace in spec.traces:
        rec = _read(spec, trace)
        step_s = min(rec.sampling_interval_s, MAX_STEP_S)
        for v, s in enumerate(sites):
            try:
                check_site_step(s, step_s)
                PrescribedLanes(list(s.datacenters), rec.sampling_interval_s)   # its own checks
            except ScenarioError as exc:
                raise ScenarioError(f"sweep site variant {v} on trace {trace.name!r}: {exc}") from None
        if spec.options["prices"] is not None:    # the prices against the trace and the sites
            try:
                read_prices(spec.options["prices"], rec).check(sites)
            except ScenarioError as exc:
                raise ScenarioError(f"replay.prices on trace {trace.name!r}: {exc}") from None
        samples.append(rec.samples)
        hashes.append([src.sha256 for src in rec.sources])
        rec_interval_s = rec.sampling_interval_s
        del rec
    _check_axis_names(spec, sites[0], rec_interval_s)
    input_hash = hash_json({"format": 1, "dcffr": __version__, "spec": spec.canonical(),
                            "trace_sha256": hashes})
    return ReplayPlan(spec=spec, sites=sites, trace_samples=samples, input_hash=input_hash)


#: length of the axis-name probe [s]: the fade projection repeats the replayed period for up
#: to 100 years, segment by segment, so a probe of a few seconds cost ~1e9 steps (≈ 100 s CPU)
PROBE_DURATION_S = 3600.0


def _check_axis_names(spec: ReplaySweepSpec, site: Site, interval_s: float) -> None:
    """An axis column must not take the name of a figure: replay an hour at nominal, sampled
    at the trace's interval, through one variant and compare the names of its figures."""
    n = max(3, math.ceil(PROBE_DURATION_S / interval_s) + 1)
    probe = frequency_profile(np.arange(n) * interval_s, np.full(n, 50.0))
    figures = flat_rows(replay(probe, [site]).summaries, [len(site.datacenters)])[0]
    for a in spec.axes:
        if a.name in figures:
            raise ScenarioError(f"axis name {a.name!r}: a figure of the replay summary has this "
                                "name; give the axis another name")


def estimate_replay_sweep(plan: ReplayPlan, out: Path, chunk_size: int | None,
                          workers: int | None, allow_large: bool) -> str:
    """Memory, disk and time of a replay sweep (:func:`dcffr.io.files.check_budget`)."""
    from .runner import BATCH_STEPS_PER_S

    size = min(chunk_size or plan.auto_chunk_size(workers), plan.n_variants)
    longest = max(plan.trace_samples)
    in_flight = min(2 * max(1, workers or 1), plan.n_chunks(size))
    per_sample = RECORDING_BYTES_PER_SAMPLE + (8.0 if plan.spec.options["temperature_column"]
                                               else 0.0)          # the temperature column
    memory = in_flight * (per_sample * longest
                          + size * (LANE_BYTES + LANE_BYTES_PER_SAMPLE * longest))
    disk = plan.n * COLUMNS_ESTIMATE * ROW_BYTES_PER_COLUMN
    lane_steps = sum(plan.trace_samples) * plan.n_variants
    time_s = lane_steps / BATCH_STEPS_PER_S["prescribed"]
    return check_budget(f"dcffr sweep ({len(plan.spec.traces)} traces × {plan.n_variants} site "
                        f"variants, {sum(plan.trace_samples):,} samples)", memory, disk, time_s,
                        out, allow_large)


def run_replay_sweep(spec: ReplaySweepSpec, out_dir: str | Path, scheduler: str | None = None,
                     workers: int | None = None, chunk_size: int | None = None,
                     progress: bool = True, verbose: bool = True,
                     _chunk_hook=None, force: bool = False, allow_large: bool = False) -> dict:
    """Run (or resume) a replay sweep into ``out_dir`` (as :func:`dcffr.sweep.run_sweep`)."""
    from .runner import check_run_options, is_sweep_output, run_chunks

    check_run_options(scheduler, workers, chunk_size)
    out = check_output_dir(out_dir, "sweep", is_sweep_output, force)
    plan = build_replay_plan(spec)            # every input is checked here
    estimate = estimate_replay_sweep(plan, out, chunk_size, workers, allow_large)
    if verbose:
        print(estimate, file=sys.stderr)
    summary = run_chunks(plan, out, scheduler=scheduler, workers=workers, chunk_size=chunk_size,
                         progress=progress, force=force, hook=_chunk_hook, unit="row")
    if verbose:
        print(f"dcffr sweep: {len(spec.traces)} traces × {plan.n_variants} site variants in "
              f"{summary['n_chunks']} chunks ({summary['chunks_done_before']} already done, "
              f"{summary['chunks_computed']} computed) -> {out / 'metrics.parquet'}",
              file=sys.stderr)
    return summary
