"""Sweep plan: validate every input once, map scenario index -> axis values, pack chunks fast.

Validation cost is the bottleneck of large sweeps (``scenario_from_dict`` takes ~1 ms), so a
grid sweep on the aggregated model validates *per component group* instead of per scenario:
axes are grouped by the part of the scenario they touch (``grid`` incl. governors and AGC,
``event``, ``datacenter``), every combination of the axes *within* a group is validated once
(the other groups at their base values) and packed with :func:`dcffr.aggregate.pack.pack`. A chunk is
then assembled by gathering rows of those small per-group tables (``pack`` builds the grid and
governor rows only from ``scenario.grid``, the event columns only from ``scenario.events`` and
the data-center rows only from ``scenario.datacenters`` + the shared step, so the gathered
arrays equal ``pack`` of the fully built scenarios; ``tests/test_sweep.py`` checks it bit for
bit). The validator's cross-field checks all live within one group (with the step fixed), so a
combination of valid group rows is a valid scenario.

Everything else (axes on ``simulation.*``/``output.*``/``grid.model``, the network model, and
random / Latin-hypercube samples where every scenario is distinct) takes the *full* path: each
scenario is built and validated in its chunk and run through :func:`dcffr.solver.simulate`.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .. import __version__
from ..aggregate.pack import PackedBatch, pack
from ..aggregate.simulate import simulate_packed
from ..kernels import aggregate as aggregate_kernel
from ..kernels.trip import trip_rows
from ..models.grid import AggregateGrid
from ..network.from_scenario import check_network_scenario
from ..params import ScenarioError
from ..results import BatchResult, fleet_slots, fold_fleets
from ..scenario import Scenario, scenario_from_dict
from ..solver import simulate
from .spec import SweepSpec, hash_json, sample_axis_values, scenario_data, split_path

FAST_GROUPS = ("grid", "event", "datacenter")


def path_group(path: str, aggregate: bool) -> str | None:
    """Component group of a dotted path for the fast path, or None (full path)."""
    head = split_path(path)[0]
    if not aggregate or path == "grid.model":
        return None
    return head if head in FAST_GROUPS else None


@dataclass
class SweepPlan:
    """Everything a worker needs to compute any chunk (picklable)."""

    spec: SweepSpec
    base: Scenario
    n: int
    fast: bool
    metric_columns: list[str]
    signal_names: list[str]
    input_hash: str
    dc_names: tuple[str, ...] = ()
    group_axes: dict[str, list[int]] = field(default_factory=dict)
    group_packed: dict[str, PackedBatch] = field(default_factory=dict)
    base_packed: PackedBatch | None = None
    axis_arrays: list[np.ndarray] = field(default_factory=list)   # grid values / samples

    # -- axis values ----------------------------------------------------------------------
    def _sub_indices(self, idx: np.ndarray) -> tuple[np.ndarray, ...]:
        if self.spec.method != "grid":
            return tuple(idx for _ in self.spec.axes)
        if not self.spec.axes:
            return ()
        return np.unravel_index(idx, self.spec.shape)

    def axis_columns(self, idx: np.ndarray) -> dict[str, np.ndarray]:
        """Column name -> axis value of each scenario in ``idx``."""
        sub = self._sub_indices(idx)
        return {a.name: self.axis_arrays[j][sub[j]] for j, a in enumerate(self.spec.axes)}

    def scenario_values(self, i: int) -> tuple:
        sub = self._sub_indices(np.asarray([i]))
        return tuple(_py(self.axis_arrays[j][sub[j][0]]) for j in range(len(self.spec.axes)))

    def build_scenario(self, i: int, check_case: bool = False) -> Scenario:
        """Fully built and validated scenario i (raises ScenarioError); ``check_case``: also
        check its buses, units and branches against its network case."""
        values = self.scenario_values(i)
        try:
            data = scenario_data(self.spec.base_data, self.spec.axes, values)
            s = scenario_from_dict(data, self.spec.base_dir, name=f"{self.spec.base_name}_{i}")
            if check_case and not isinstance(s.grid, AggregateGrid):
                check_network_scenario(s)
            return s
        except ScenarioError as exc:
            desc = ", ".join(f"{a.name} = {v!r}" for a, v in zip(self.spec.axes, values))
            raise ScenarioError(f"sweep scenario {i} ({desc}): {exc}") from None

    # -- fast packing ---------------------------------------------------------------------
    def pack_chunk(self, idx: np.ndarray) -> PackedBatch:
        """Kernel inputs of scenarios ``idx`` gathered from the per-group tables."""
        b = self.base_packed
        m = len(idx)
        sub = self._sub_indices(idx)
        rows = {}
        for g, axes in self.group_axes.items():
            shape = tuple(self.spec.shape[j] for j in axes)
            rows[g] = np.ravel_multi_index(tuple(sub[j] for j in axes), shape)

        def take(group: str, attr: str) -> np.ndarray:
            if group in rows:
                return np.ascontiguousarray(getattr(self.group_packed[group], attr)[rows[group]])
            return np.ascontiguousarray(np.repeat(getattr(b, attr), m, axis=0))

        grid = take("grid", "grid")
        dc = take("datacenter", "dc")
        grid[:, aggregate_kernel.GR_T_EVENT] = take("event", "grid")[:, aggregate_kernel.GR_T_EVENT]
        return PackedBatch(
            grid=grid, gov=take("grid", "gov"), dc=dc,
            n_dc=take("datacenter", "n_dc"), step_t=take("event", "step_t"),
            step_mw=take("event", "step_mw"), prof_t=take("event", "prof_t"),
            prof_mw=take("event", "prof_mw"), n_prof=take("event", "n_prof"),
            trip=np.repeat(trip_rows(dc.shape[1], {})[None], m, axis=0),   # no trips (fast)
            step_s=b.step_s, n_steps=b.n_steps, method=b.method, record_every=b.record_every)


def _py(v):
    """numpy scalar -> Python scalar (TOML-like values for the validator)."""
    return v.item() if isinstance(v, np.generic) else v


def _axis_array(values: tuple) -> np.ndarray:
    if all(isinstance(v, bool) for v in values):
        return np.asarray(values, dtype=bool)
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return np.asarray(values, dtype=np.int64)
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return np.asarray(values, dtype=np.float64)
    return np.asarray(values, dtype=object)


def _file_hashes(base: Scenario) -> dict:
    import hashlib

    out = {}
    for key in ("raw", "dyr"):
        p = getattr(base.grid, key, None)
        if p and Path(p).is_file():
            out[key] = hashlib.sha256(Path(p).read_bytes()).hexdigest()
    return out


def build_plan(spec: SweepSpec) -> SweepPlan:
    """Validate the base, every axis value (grid: every group combination) and the outputs.

    Raises :class:`ScenarioError` before anything is simulated.
    """
    try:
        base = scenario_from_dict(spec.base_data, spec.base_dir, name=spec.base_name)
    except ScenarioError as exc:
        raise ScenarioError(f"sweep base scenario {str(spec.base_path)!r}: {exc}") from None
    aggregate = isinstance(base.grid, AggregateGrid)
    if not aggregate:
        try:
            check_network_scenario(base)
        except ScenarioError as exc:
            raise ScenarioError(f"sweep base scenario {str(spec.base_path)!r}: {exc}") from None

    # one base run: metric columns and signal names, and warms the compiled-code cache
    res = simulate([base], record=True)
    if not res.ok(0):
        raise ScenarioError(f"sweep base scenario {str(spec.base_path)!r}: simulation {res.status[0]}")
    metric_columns = [c for c in res.metrics_table().columns if c != "status"]
    signal_names = list(res.signals)
    bad = [s for s in spec.signals if s not in signal_names]
    if bad:
        raise ScenarioError(f"output.signals: unknown signal {bad[0]!r} "
                            f"(valid: {', '.join(signal_names)})")

    if spec.method == "grid":
        axis_arrays = [_axis_array(a.values) for a in spec.axes]
    else:
        axis_arrays = sample_axis_values(spec)
    groups = [path_group(p, aggregate) for a in spec.axes for p in a.paths]
    axis_group: list[str | None] = []
    for a in spec.axes:
        gs = {path_group(p, aggregate) for p in a.paths}
        axis_group.append(gs.pop() if len(gs) == 1 else None)
    fast = spec.method == "grid" and all(g is not None for g in axis_group) and None not in groups
    # a datacenter_trip depends on the events and the data centers together: full path
    fast = fast and not any(e.kind == "datacenter_trip" for e in base.events)

    file_hashes = _file_hashes(base)
    input_hash = hash_json({"format": 1, "dcffr": __version__, "spec": spec.canonical(),
                            "base": base.resolved(), "files": file_hashes})
    plan = SweepPlan(spec=spec, base=base, n=spec.n_scenarios, fast=fast,
                     metric_columns=metric_columns, signal_names=signal_names,
                     input_hash=input_hash, dc_names=tuple(d.name for d in base.datacenters),
                     axis_arrays=axis_arrays)

    if fast:
        plan.base_packed = pack([base])
        for g in FAST_GROUPS:
            axes = [j for j, ag in enumerate(axis_group) if ag == g]
            if not axes:
                continue
            scenarios = []
            for combo in itertools.product(*(spec.axes[j].values for j in axes)):
                sub_axes = tuple(spec.axes[j] for j in axes)
                try:
                    data = scenario_data(spec.base_data, sub_axes, combo)
                    scenarios.append(scenario_from_dict(data, spec.base_dir, name=spec.base_name))
                except ScenarioError as exc:
                    desc = ", ".join(f"{a.name} = {v!r}" for a, v in zip(sub_axes, combo))
                    raise ScenarioError(f"sweep axis value ({desc}): {exc}") from None
            plan.group_axes[g] = axes
            plan.group_packed[g] = pack(scenarios)
            if g == "datacenter":
                plan.dc_names = tuple(d.name for d in scenarios[0].datacenters)
    elif spec.method == "grid":
        # full path: every scenario is validated now (not kept), and again in its chunk
        for i in range(plan.n):
            plan.build_scenario(i, check_case=True)
    else:
        # samples: each axis alone at its bounds (or each discrete value) now; every sample
        # is validated in its chunk (an invalid sample gets status "invalid: ...")
        for j, a in enumerate(spec.axes):
            probe = a.values if a.values is not None else a.range
            for v in probe:
                try:
                    data = scenario_data(spec.base_data, (a,), (v,))
                    s = scenario_from_dict(data, spec.base_dir, name=spec.base_name)
                    if not aggregate:
                        check_network_scenario(s)
                except ScenarioError as exc:
                    # reject what is wrong with the parameter itself (unknown key, out of
                    # range); a conflict with another base value may be resolved by the other
                    # axes and is decided per sample (status "invalid: ...")
                    leaves = {p.rsplit(".", 1)[-1] for p in a.paths}
                    text = str(exc)
                    if any(f".{leaf} = " in text or f".{leaf}: " in text for leaf in leaves):
                        raise ScenarioError(f"sweep axis {a.name!r} = {v!r}: {exc}") from None
    return plan


def chunk_bounds(n: int, chunk_size: int, cid: int) -> tuple[int, int]:
    return cid * chunk_size, min(n, (cid + 1) * chunk_size)


def n_chunks(n: int, chunk_size: int) -> int:
    return max(1, math.ceil(n / chunk_size))


def compute_chunk(plan: SweepPlan, lo: int, hi: int) -> tuple[pd.DataFrame, dict | None]:
    """Metrics table (axis columns, status, metrics) of scenarios lo..hi-1, and trajectories."""
    idx = np.arange(lo, hi, dtype=np.int64)
    record = bool(plan.spec.signals)
    traj = None
    if plan.fast:
        packed = plan.pack_chunk(idx)
        result = fold_fleets(simulate_packed(packed, (plan.dc_names,) * len(idx), record),
                             (fleet_slots(plan.base),) * len(idx))
        table = result.metrics_table()
        if record:
            traj = {"time_s": result.time_s, **{s: result.signals[s] for s in plan.spec.signals}}
    else:
        table, traj = _compute_full(plan, idx, record)
    axis_cols = pd.DataFrame(plan.axis_columns(idx))
    table = table.reindex(columns=["status", *plan.metric_columns])
    for c in plan.metric_columns:
        table[c] = pd.to_numeric(table[c], errors="coerce").astype(np.float64)
    out = pd.concat([axis_cols.reset_index(drop=True), table.reset_index(drop=True)], axis=1)
    if traj is not None:
        dtype = np.float32 if plan.spec.dtype == "float32" else np.float64
        traj = {"scenario": idx, "time_s": traj["time_s"],
                **{s: np.asarray(traj[s], dtype=dtype) for s in plan.spec.signals}}
    return out, traj


def _compute_full(plan: SweepPlan, idx: np.ndarray, record: bool):
    """Build, validate and simulate each scenario (grouped into compatible batches)."""
    m = len(idx)
    status: list[str] = ["" for _ in range(m)]
    rows: list[dict | None] = [None] * m
    scenarios: dict[int, Scenario] = {}
    for k, i in enumerate(idx):
        try:
            scenarios[k] = plan.build_scenario(int(i), check_case=plan.spec.method != "grid")
        except ScenarioError as exc:
            status[k] = f"invalid: {exc}"
    batches: dict[tuple, list[int]] = {}
    for k, s in scenarios.items():
        key = (s.grid.model, s.simulation.step_s, s.simulation.n_steps(), s.simulation.method,
               s.simulation.record_every, getattr(s.grid, "raw", None), getattr(s.grid, "dyr", None))
        batches.setdefault(key, []).append(k)
    n_rec = None
    sig_arrays = {s: None for s in plan.spec.signals}
    time_s = None

    def store(ks, result: BatchResult):
        nonlocal time_s
        tbl = result.metrics_table()
        for r, k in enumerate(ks):
            status[k] = result.status[r]
            rows[k] = tbl.iloc[r].to_dict()
        if record:
            if time_s is None or len(result.time_s) > len(time_s):
                time_s = result.time_s
            for s in plan.spec.signals:
                arr = result.signals.get(s)
                for r, k in enumerate(ks):
                    sig_arrays[s] = sig_arrays[s] if sig_arrays[s] is not None else {}
                    sig_arrays[s][k] = None if arr is None else arr[r]

    for ks in batches.values():
        batch = [scenarios[k] for k in ks]
        try:
            store(ks, simulate(batch, record=record))
        except ScenarioError:
            for k in ks:                     # incompatible batch: one by one
                try:
                    store([k], simulate([scenarios[k]], record=record))
                except ScenarioError as exc:
                    status[k] = f"invalid: {exc}"
    table = pd.DataFrame([r if r is not None else {} for r in rows],
                         columns=["status", *plan.metric_columns])
    table["status"] = status
    traj = None
    if record:
        n_rec = 0 if time_s is None else len(time_s)
        traj = {"time_s": np.zeros(0) if time_s is None else time_s}
        for s in plan.spec.signals:
            arr = np.full((m, n_rec), np.nan)
            for k, v in (sig_arrays[s] or {}).items():
                if v is not None:
                    arr[k, :len(v)] = v
            traj[s] = arr
    return table, traj
