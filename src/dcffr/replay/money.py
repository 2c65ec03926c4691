"""Money of a replayed product site (docs/replay.md, "Money"): availability prices, the
contracted-MW levels replayed in one batched pass, and the net value per year.

Availability revenue = Σ over the services of ∫ price_k(t) · contracted MW_k · 1[site
available] dt over the analysed time (price per MW per hour, zero-order hold from each row of
the prices file; one price for all services, ``price_per_mw_h``, or one per service,
``price_per_mw_h_<product id>``); the net value per year is that revenue scaled to a Julian
year less the battery wear per year (:func:`add_wear_cost`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from ..io.frequency import FrequencyRecording
from ..params import ScenarioError
from .battery import SECONDS_PER_YEAR
from .run import ReplayResult, Site

#: most contracted-MW levels of one replay (each is one lane per site)
MAX_LEVELS = 64
PRICE_COLUMNS = ("time", "price_per_mw_h")
#: prefix of a per-service price column: ``price_per_mw_h_<product id>``
SERVICE_PRICE_PREFIX = "price_per_mw_h_"


def parse_contracted_mw(spec: str) -> tuple[float, ...]:
    """``"1,2,5,10"`` or ``"start:stop:count"`` (count evenly spaced levels, both ends
    included) → levels [MW], each finite and > 0, at most MAX_LEVELS, no duplicates."""
    where = f"--contracted-mw = {spec!r}"
    text = str(spec).strip()
    parts = text.split(":") if ":" in text else None
    try:
        if parts is not None and len(parts) == 3:
            start, stop, count = float(parts[0]), float(parts[1]), parts[2].strip()
        elif parts is None:
            levels = tuple(float(x) for x in text.split(","))
        else:
            raise ValueError
    except ValueError:
        raise ScenarioError(f"{where}: must be MW levels 'a,b,c' or 'start:stop:count' "
                            "(e.g. 1,2,5,10 or 1:10:10)") from None
    if parts is not None:
        if not count.isdigit() or int(count) < 1:
            raise ScenarioError(f"{where}: count must be a whole number >= 1")
        if int(count) > 1 and not stop > start:
            raise ScenarioError(f"{where}: stop must be greater than start")
        levels = tuple(float(x) for x in np.linspace(start, stop, int(count)))
    bad = [x for x in levels if not (math.isfinite(x) and x > 0.0)]
    if bad:
        raise ScenarioError(f"{where}: level {bad[0]:g} MW: each level must be finite and "
                            "> 0 MW")
    if len(levels) > MAX_LEVELS:
        raise ScenarioError(f"{where}: {len(levels)} levels, at most {MAX_LEVELS}")
    if len(set(levels)) != len(levels):
        raise ScenarioError(f"{where}: levels must be distinct")
    return levels


def scale_first_service(site: Site, levels: Sequence[float]) -> list[Site]:
    """One variant of ``site`` per level: the first service of each data center with a
    product controller contracted at that level [MW] (the other services unchanged)."""
    if not any(dc.control.service for dc in site.datacenters):
        raise ScenarioError(f"--contracted-mw: site {site.name!r} has no contracted service "
                            "(needs [datacenter.control] strategy = 'product' and a "
                            "[[datacenter.control.service]])")
    variants = []
    for mw in levels:
        dcs = []
        for dc in site.datacenters:
            if dc.control.service:
                first = dataclasses.replace(dc.control.service[0], contracted_mw=float(mw))
                control = dataclasses.replace(dc.control,
                                              service=(first,) + dc.control.service[1:])
                dc = dataclasses.replace(dc, control=control)
            dcs.append(dc)
        variants.append(dataclasses.replace(site, name=f"{site.name}@{mw:g}MW",
                                            datacenters=tuple(dcs)))
    return variants


@dataclasses.dataclass(frozen=True)
class Prices:
    """Availability prices [currency per MW per hour], held from each ``time_s`` [s on the
    recording's clock] to the next: ``price_per_mw_h`` maps a product id to its price series,
    or None to the one price of all services."""

    time_s: np.ndarray
    price_per_mw_h: dict
    path: str
    sha256: str

    def at(self, t_s: np.ndarray) -> dict:
        """Price in force at each time [currency/MW/h], per key of ``price_per_mw_h``."""
        row = np.searchsorted(self.time_s, t_s, side="right") - 1
        return {key: price[row] for key, price in self.price_per_mw_h.items()}

    def check(self, sites, *, unused: bool = True) -> None:
        """Per-service prices must price every product the sites contract and, with
        ``unused``, no other (False where ``sites`` are a part of a sweep's variants)."""
        if None in self.price_per_mw_h:
            return
        contracted = sorted({svc.spec.id for site in sites for dc in site.datacenters
                             for svc in dc.control.service})
        listed = ", ".join(map(repr, contracted)) or "none"
        for pid in self.price_per_mw_h if unused else ():
            if pid not in contracted:
                raise ScenarioError(
                    f"--prices {self.path}: column {SERVICE_PRICE_PREFIX + pid!r}: no site "
                    f"contracts product {pid!r} (contracted products: {listed})")
        for pid in contracted:
            if pid not in self.price_per_mw_h:
                raise ScenarioError(
                    f"--prices {self.path}: column {SERVICE_PRICE_PREFIX + pid!r} missing: a "
                    f"site contracts product {pid!r} and the file prices services one by one "
                    f"(give {SERVICE_PRICE_PREFIX}<product id> for each of {listed}, or one "
                    "price_per_mw_h for all)")


def read_prices(path: str | Path, recording: FrequencyRecording) -> Prices:
    """Read the prices CSV: columns ``time`` (seconds from the trace start, or ISO-8601
    timestamps when the trace has an absolute start) and either ``price_per_mw_h`` (all
    services) or one ``price_per_mw_h_<product id>`` per contracted product
    (:meth:`Prices.check`); strictly increasing times, the first at or before the trace start,
    finite prices. Other columns are ignored."""
    where = f"--prices {path}"
    try:
        df = pd.read_csv(path)
    except (OSError, ValueError) as exc:
        raise ScenarioError(f"{where}: cannot be read as CSV ({exc})") from None
    columns = _price_columns(where, df)
    if df.empty:
        raise ScenarioError(f"{where}: no rows")
    price = {}
    for key, column in columns.items():
        price[key] = pd.to_numeric(df[column], errors="coerce").to_numpy(float)
        bad = np.flatnonzero(~np.isfinite(price[key]))
        if bad.size:
            raise ScenarioError(f"{where}: {column} row {bad[0] + 2} = "
                                f"{df[column].iloc[bad[0]]!r}: must be a finite number")
    raw = df["time"]
    numeric = pd.to_numeric(raw, errors="coerce")
    if numeric.notna().all():
        t = numeric.to_numpy(float)
    else:
        if recording.start is None:
            raise ScenarioError(f"{where}: time holds timestamps but the trace has no absolute "
                                "start (its time is in seconds): give time in seconds from the "
                                "trace start")
        stamps = pd.to_datetime(raw, utc=True, errors="coerce", format="ISO8601")
        if stamps.isna().any():
            k = int(np.flatnonzero(stamps.isna().to_numpy())[0])
            raise ScenarioError(f"{where}: time row {k + 2} = {raw.iloc[k]!r}: not seconds or "
                                "an ISO-8601 timestamp")
        start = recording.start if recording.start.tzinfo is not None else \
            recording.start.tz_localize("UTC")
        t = ((stamps - start).dt.total_seconds()).to_numpy(float)
    if t.size > 1 and not np.all(np.diff(t) > 0):
        k = int(np.flatnonzero(np.diff(t) <= 0)[0])
        raise ScenarioError(f"{where}: time row {k + 3} = {raw.iloc[k + 1]!r}: times must "
                            "increase strictly")
    if t[0] > 0.0:
        raise ScenarioError(f"{where}: time = {raw.iloc[0]!r}: the first price must be at or "
                            f"before the trace start (it starts {t[0]:g} s after it)")
    return Prices(time_s=t, price_per_mw_h=price, path=str(path),
                  sha256=hashlib.sha256(Path(path).read_bytes()).hexdigest())


def _price_columns(where: str, df: pd.DataFrame) -> dict:
    """The price columns by key: {None: "price_per_mw_h"} or {product id: its column}."""
    names = [str(c) for c in df.columns]
    per_service = {c[len(SERVICE_PRICE_PREFIX):]: c for c in names
                   if c.startswith(SERVICE_PRICE_PREFIX) and len(c) > len(SERVICE_PRICE_PREFIX)}
    has = ", ".join(names)
    if "time" not in names:
        raise ScenarioError(f"{where}: column 'time' missing (needs columns time and "
                            f"price_per_mw_h, or {SERVICE_PRICE_PREFIX}<product id> per service; "
                            f"has {has})")
    if PRICE_COLUMNS[1] in names and per_service:
        raise ScenarioError(f"{where}: column {PRICE_COLUMNS[1]!r} and per-service column "
                            f"{next(iter(per_service.values()))!r}: give one price for all "
                            "services or one per service, not both")
    if PRICE_COLUMNS[1] in names:
        return {None: PRICE_COLUMNS[1]}
    if not per_service:
        raise ScenarioError(f"{where}: column 'price_per_mw_h' missing (needs columns time and "
                            f"price_per_mw_h, or {SERVICE_PRICE_PREFIX}<product id> per service; "
                            f"has {has})")
    return per_service


def add_net_value(summaries: list[dict], currency: str) -> None:
    """Revenue and net value per year into each summary with contracted services (the
    availability revenue is already in it, from the delivery tally)."""
    for s in summaries:
        if "availability_revenue" not in s:
            continue
        years = s["analysed_time_s"] / SECONDS_PER_YEAR
        s["currency"] = currency
        s["availability_revenue_per_year"] = s["availability_revenue"] / years \
            if years > 0 else None
        for pid in dict.fromkeys(svc["product"] for svc in s["services"]):
            rev = s[f"availability_revenue_{pid}"]
            s[f"availability_revenue_per_year_{pid}"] = rev / years if years > 0 else None
        wear = s.get("battery_wear_cost_per_year")
        s["net_value_per_year"] = (None if s["availability_revenue_per_year"] is None
                                   else s["availability_revenue_per_year"] - (wear or 0.0))


def net_value_curve(labels: Sequence[tuple[str, str, float]], summaries: Sequence[dict]
                    ) -> list[dict]:
    """Rows of the curve net value vs contracted MW: per lane its (site, data center, level of
    the first service [MW]) label and figures."""
    keys = ("availability_share", "delivery_within_tolerance_share",
            "availability_revenue_per_year", "battery_wear_cost_per_year", "net_value_per_year")
    return [{"site": site, "datacenter": dc, "contracted_mw": float(mw),
             **{k: s.get(k) for k in keys}} for (site, dc, mw), s in zip(labels, summaries)]


def add_wear_cost(result: ReplayResult, battery_cost_per_kwh: float, currency: str) -> None:
    """Battery wear valued at ``battery_cost_per_kwh`` of capacity lost, per year of service:
    the capacity lost over the first year of the fade projection (the period repeated, see
    :func:`~dcffr.replay.battery.capacity_fade`; for a recording of a year or longer, its own
    first year). Calendar fade is a power law in time, so the period's loss scaled linearly
    to a year would depend on the recording's length."""
    for s, dc in zip(result.summaries, result.extras["datacenters"]):
        capacity_kwh = dc.ups.energy_mwh * 1000.0
        s["capacity_lost_kwh"] = s["capacity_fade_fraction"] * capacity_kwh
        s["capacity_lost_per_year_kwh"] = s["fade_fraction_per_year"] * capacity_kwh
        s["battery_cost_per_kwh"] = battery_cost_per_kwh
        s["currency"] = currency
        s["battery_wear_cost_per_year"] = s["capacity_lost_per_year_kwh"] * battery_cost_per_kwh
