"""Scenario files (TOML): strict loading and validation into frozen dataclasses.

A scenario is ``[simulation]``, ``[grid]`` (+ ``[[grid.governor]]``, ``[grid.agc]``),
``[[event]]``, optional ``[datacenter]`` (or several ``[[datacenter]]`` with names) and
``[output]``. Every problem raises :class:`~dcffr.params.ScenarioError` naming the field,
the value and the valid range. See README "Scenario format".
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .models.datacenter import (ControlParams, CoolingParams, DataCenter, ItParams,
                                MeasurementParams, UpsParams)
from .models.grid import Agc, AggregateGrid, GovernorGroup, NetworkGrid, PrescribedGrid
from .params import ScenarioError, build, meta

EVENT_KINDS = ("generation_loss", "load_step", "power_profile", "generator_trip",
               "mechanical_power_step", "line_trip")
NETWORK_ONLY_EVENTS = ("generator_trip", "mechanical_power_step", "line_trip")


@dataclass(frozen=True)
class Simulation:
    duration_s: float = field(default=60.0, metadata=meta(
        "s", "simulated time", 0.0, 1e7, low_open=True, source="paper §4.2"))
    step_s: float = field(default=0.01, metadata=meta(
        "s", "fixed integration step", 0.0, 10.0, low_open=True, source="paper §4.2"))
    method: str = field(default="rk4", metadata=meta(
        "-", "integration method", choices=("rk4", "trapezoidal")))
    record_every: int = field(default=1, metadata=meta(
        "-", "write every n-th step to timeseries.csv", 1, None))

    def n_steps(self) -> int:
        return int(round(self.duration_s / self.step_s))


@dataclass(frozen=True)
class Event:
    """A disturbance. ``size_mw`` > 0 is always worse for the grid."""

    kind: str = field(metadata=meta("-", "event kind", choices=EVENT_KINDS))
    time_s: float = field(default=5.0, metadata=meta("s", "event time", 0.0, None,
                                                     source="paper §4.2"))
    size_mw: float | None = field(default=None, metadata=meta(
        "MW", "lost generation or added load (> 0: worse for the grid)", None, None))
    file: str | None = field(default=None, metadata=meta(
        "-", "power_profile: CSV with columns time_s, power_mw (relative to the scenario)"))
    bus: int | None = field(default=None, metadata=meta("-", "network model: bus number", 1, None))
    id: str | None = field(default=None, metadata=meta(
        "-", "network model: unit id on the bus (line_trip: circuit id)"))
    to_bus: int | None = field(default=None, metadata=meta("-", "line_trip: other end bus", 1, None))
    profile_time_s: tuple[float, ...] = field(default=(), metadata={})
    profile_mw: tuple[float, ...] = field(default=(), metadata={})


@dataclass(frozen=True)
class Output:
    buses: tuple[int, ...] = field(default=(), metadata=meta(
        "-", "network model: extra buses whose frequency is written"))


@dataclass(frozen=True)
class Scenario:
    simulation: Simulation
    grid: AggregateGrid | NetworkGrid | PrescribedGrid
    events: tuple[Event, ...]
    datacenters: tuple[DataCenter, ...]
    output: Output = Output()
    name: str = "scenario"

    def first_event_time_s(self) -> float:
        return min((e.time_s for e in self.events), default=0.0)

    def resolved(self) -> dict:
        """Plain-data form of the fully resolved scenario (defaults filled in)."""
        return dataclasses.asdict(self)

    def hash(self) -> str:
        """SHA-256 of the resolved scenario (stable JSON)."""
        text = json.dumps(self.resolved(), sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()


def _read_profile(path: Path, where: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    import pandas as pd

    if not path.is_file():
        raise ScenarioError(f"{where}.file = {str(path)!r}: file not found")
    try:
        table = pd.read_csv(path)
    except Exception as exc:  # pandas raises many types for malformed CSV
        raise ScenarioError(f"{where}.file = {str(path)!r}: cannot read CSV ({exc})") from None
    missing = {"time_s", "power_mw"} - set(table.columns)
    if missing:
        raise ScenarioError(f"{where}.file = {str(path)!r}: missing column(s) {sorted(missing)} "
                            "(needs time_s, power_mw)")
    t = pd.to_numeric(table["time_s"], errors="coerce").to_numpy(float)
    p = pd.to_numeric(table["power_mw"], errors="coerce").to_numpy(float)
    if len(t) < 2 or not np.all(np.isfinite(t)) or not np.all(np.isfinite(p)):
        raise ScenarioError(f"{where}.file = {str(path)!r}: needs >= 2 rows of finite numbers")
    if np.any(np.diff(t) <= 0):
        raise ScenarioError(f"{where}.file = {str(path)!r}: time_s must be strictly increasing")
    return tuple(t.tolist()), tuple(p.tolist())


def _build_event(data: Mapping[str, Any], where: str, base_dir: Path, network: bool) -> Event:
    data = dict(data)
    if "kind" not in data:
        raise ScenarioError(f"{where}.kind: missing required key (one of {', '.join(EVENT_KINDS)})")
    ev = build(Event, data, where)
    kind = ev.kind
    if kind in NETWORK_ONLY_EVENTS and not network:
        raise ScenarioError(f"{where}.kind = {kind!r}: only for grid.model = 'network' "
                            "(aggregate grid: generation_loss, load_step, power_profile)")
    if kind == "power_profile":
        if ev.file is None:
            raise ScenarioError(f"{where}.file: required for kind = 'power_profile'")
        t, p = _read_profile((base_dir / ev.file), where)
        return dataclasses.replace(ev, file=str(base_dir / ev.file), profile_time_s=t, profile_mw=p)
    if kind == "generator_trip":
        if ev.bus is None:
            raise ScenarioError(f"{where}.bus: required for kind = 'generator_trip'")
        if ev.size_mw is not None:
            raise ScenarioError(f"{where}.size_mw: not allowed for a generator trip (the unit's own output is lost)")
        return ev
    if kind == "line_trip":
        if ev.bus is None or ev.to_bus is None:
            raise ScenarioError(f"{where}: line_trip needs bus and to_bus")
        return ev
    if ev.size_mw is None:
        raise ScenarioError(f"{where}.size_mw: required for kind = {kind!r} [MW]")
    if network and kind in ("load_step", "mechanical_power_step") and ev.bus is None:
        raise ScenarioError(f"{where}.bus: required for kind = {kind!r} on the network model")
    return ev


def _build_datacenter(data: Mapping[str, Any], where: str, default_name: str) -> DataCenter:
    data = dict(data)
    subs = {"it": ItParams, "cooling": CoolingParams, "ups": UpsParams,
            "measurement": MeasurementParams, "control": ControlParams}
    nested = {key: build(cls, data.pop(key, None), f"{where}.{key}") for key, cls in subs.items()}
    data.setdefault("name", default_name)
    try:
        return build(DataCenter, data, where, nested)
    except ScenarioError:
        raise
    except TypeError as exc:  # pragma: no cover - defensive
        raise ScenarioError(f"{where}: {exc}") from None


def _check_steps(sim: Simulation, grid, dcs: tuple[DataCenter, ...]) -> None:
    """The fixed step must resolve the fastest time constant (step <= tau/2)."""
    taus: list[tuple[str, float]] = []
    if isinstance(grid, AggregateGrid):
        for g, gov in enumerate(grid.governor):
            t2, t3 = gov.lead_lag_s()
            taus += [(f"grid.governor[{g}].t1_s", gov.t1_s), (f"grid.governor[{g}].t3_s", t3)]
    for d, dc in enumerate(dcs):
        pre = "datacenter" if len(dcs) == 1 else f"datacenter[{d}]"
        taus += [(f"{pre}.it.tau_s", dc.it.tau_s), (f"{pre}.it.restore_tau_s", dc.it.restore_tau_s),
                 (f"{pre}.it.scheduler_tau_s", dc.it.scheduler_tau_s),
                 (f"{pre}.ups.tau_s", dc.ups.tau_s), (f"{pre}.cooling.tau_s", dc.cooling.tau_s),
                 (f"{pre}.measurement.filter_tau_s", dc.measurement.filter_tau_s)]
        # the BMS taper band at the SOC limits must last >= 2 steps at full power
        band_s = dc.ups.energy_mwh * dc.ups.soc_taper * 3600.0 / max(dc.ups_power_max_mw(),
                                                                      dc.ups_charge_max_mw(), 1e-12)
        if band_s < 2.0 * sim.step_s:
            raise ScenarioError(f"{pre}.ups.soc_taper = {dc.ups.soc_taper}: the SOC taper band lasts "
                                f"{band_s:.3g} s at full power, must be >= 2 steps ({2 * sim.step_s:g} s): "
                                "raise soc_taper or energy_mwh, or lower step_s")
        if dc.it.catchup_mw > 0:
            queue_s = dc.it.backlog_taper_mwh * 3600.0 / dc.it.catchup_mw
            if queue_s < 2.0 * sim.step_s:
                raise ScenarioError(f"{pre}.it.catchup_mw = {dc.it.catchup_mw}: the queue taper "
                                    f"({dc.it.backlog_taper_mwh} MWh) lasts {queue_s:.3g} s at that rate, "
                                    f"must be >= 2 steps ({2 * sim.step_s:g} s): raise backlog_taper_mwh")
    for name, tau in taus:
        if tau > 0 and sim.step_s > 0.5 * tau:
            raise ScenarioError(f"simulation.step_s = {sim.step_s}: too large for {name} = {tau} s "
                                f"(must be <= {0.5 * tau:g} s, half the fastest time constant)")
    if sim.step_s > sim.duration_s:
        raise ScenarioError(f"simulation.step_s = {sim.step_s}: must be <= duration_s ({sim.duration_s})")


def scenario_from_dict(data: Mapping[str, Any], base_dir: str | Path = ".",
                       name: str = "scenario") -> Scenario:
    """Validate a parsed TOML mapping into a :class:`Scenario`."""
    base_dir = Path(base_dir)
    data = dict(data)
    allowed = {"simulation", "grid", "event", "datacenter", "output", "name", "description"}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ScenarioError(f"{unknown[0]}: unknown section (valid: {', '.join(sorted(allowed))})")
    sim = build(Simulation, data.get("simulation"), "simulation")

    grid_data = dict(data.get("grid") or {})
    model = grid_data.get("model", "aggregate")
    if model == "aggregate":
        govs = grid_data.pop("governor", [{}])
        if isinstance(govs, Mapping):
            govs = [govs]
        if not isinstance(govs, list) or not govs:
            raise ScenarioError("grid.governor: must be one or more [[grid.governor]] tables")
        governors = tuple(build(GovernorGroup, g, f"grid.governor[{i}]") for i, g in enumerate(govs))
        agc_data = grid_data.pop("agc", None)
        agc = build(Agc, agc_data, "grid.agc") if agc_data is not None else None
        grid = build(AggregateGrid, grid_data, "grid", {"governor": governors, "agc": agc})
    elif model == "network":
        grid = build(NetworkGrid, grid_data, "grid")
        paths = {}
        for key in ("raw", "dyr"):
            value = getattr(grid, key)
            if value is not None:
                path = (base_dir / value)
                if not path.is_file():
                    raise ScenarioError(f"grid.{key} = {value!r}: file not found ({path})")
                paths[key] = str(path)
        grid = dataclasses.replace(grid, **paths)
    elif model == "prescribed":
        grid = build(PrescribedGrid, grid_data, "grid")
        if grid.frequency_file is not None:
            path = base_dir / grid.frequency_file
            if not path.is_file():
                raise ScenarioError(f"grid.frequency_file = {grid.frequency_file!r}: file not "
                                    f"found ({path})")
            grid = dataclasses.replace(grid, frequency_file=str(path))
    else:
        raise ScenarioError(f"grid.model = {model!r}: must be one of 'aggregate', 'network', "
                            "'prescribed'")
    network = model == "network"

    events_data = data.get("event", [])
    if isinstance(events_data, Mapping):
        events_data = [events_data]
    events = tuple(_build_event(e, f"event[{i}]", base_dir, network) for i, e in enumerate(events_data))

    dc_data = data.get("datacenter")
    if dc_data is None:
        dcs: tuple[DataCenter, ...] = ()
    elif isinstance(dc_data, Mapping):
        dcs = (_build_datacenter(dc_data, "datacenter", "dc"),)
    else:
        dcs = tuple(_build_datacenter(d, f"datacenter[{i}]", f"dc{i + 1}") for i, d in enumerate(dc_data))
        names = [d.name for d in dcs]
        if len(set(names)) != len(names):
            raise ScenarioError(f"datacenter.name: names must be unique, got {names}")
    if len(dcs) > 16:
        raise ScenarioError(f"datacenter: {len(dcs)} given, at most 16 per scenario are supported")
    output = build(Output, data.get("output"), "output")
    _check_steps(sim, grid, dcs)
    return Scenario(simulation=sim, grid=grid, events=events, datacenters=dcs, output=output,
                    name=str(data.get("name", name)))


def read_toml(path: str | Path, what: str) -> dict:
    """Parse a TOML file; a missing file or bad TOML is a :class:`ScenarioError` naming ``what``."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"{what} file {str(path)!r}: not found")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{what} file {str(path)!r}: invalid TOML ({exc})") from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file."""
    path = Path(path)
    return scenario_from_dict(read_toml(path, "scenario"), path.parent, name=path.stem)
