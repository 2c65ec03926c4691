"""Frequency-response product files (TOML): schema, strict loading and the shipped library.

A product file describes one system operator's frequency-response product as data: the static
response curve, its timing, the energy rules, how delivery is scored and the prequalification
test profiles. It is read by the same strict validator as scenarios
(:func:`dcffr.params.build`): unknown keys, wrong types and out-of-range values are a
:class:`~dcffr.params.ScenarioError` naming the field, the value and the valid range.
Layout (see ``docs/products.md`` for the full table)::

    id, name, operator, direction, f_nominal_hz, notes, unverified = ["response.knee_hz", ...]
    [source]     title, url, date_read, read_via, also_urls
    [response]   shape = "droop" | "two_slope" | "step" and its break points
    [timing]     initiation_s, partial_activation_*, full_activation_s, ramp_down_*, reactivation_s
    [energy]     sustain_s, sustain_without_ramp_limit_s, rebound_*_window_s
    [scoring]    tolerance, monitoring_interval_s
    [provenance] "<section>.<key>" = "where the value comes from"
    [[test]]     name, description, kind = "piecewise" | "sine", duration_s, ...

Sign convention of every curve and power: > 0 is support to the grid at low frequency (less
draw or more injection), < 0 at high frequency, as in ``docs/model.md``.
"""

from __future__ import annotations

import dataclasses
import datetime
import functools
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from ..params import ScenarioError, build, meta
from ..io.toml import read_toml

PRODUCT_DIR = Path(__file__).resolve().parent
DEFAULT_TOLERANCE = 0.05
SECTIONS = ("response", "timing", "energy", "scoring")
_ID = re.compile(r"^[a-z0-9][a-z0-9.\-]*$")
_DATE = re.compile(r"^\d{4}-\d{2}-\d{2}$")


@dataclass(frozen=True)
class Source:
    """Where the product's values come from."""

    title: str = field(metadata=meta("-", "title of the operator's document (or documents)"))
    url: str = field(metadata=meta("-", "URL of the operator's document"))
    date_read: str = field(metadata=meta("-", "date the values were read, YYYY-MM-DD"))
    read_via: str = field(default="", metadata=meta(
        "-", "the copy that was actually read, if not the operator's document itself"))
    also_urls: tuple[str, ...] = field(default=(), metadata=meta("-", "further sources"))


@dataclass(frozen=True)
class Response:
    """Static response curve: required fraction of the contracted MW against frequency.

    ``droop``: 0 inside ``deadband_hz``, linear to 1 at ``full_hz`` (deviation from nominal).
    ``two_slope``: 0 inside ``deadband_hz``, linear to ``knee_fraction`` at ``knee_hz``, then
    linear to 1 at ``full_hz``. ``step``: 1 once the frequency is at or beyond ``trigger_hz``.
    """

    shape: str = field(metadata=meta("-", "response shape", choices=("droop", "two_slope", "step")))
    deadband_hz: float | None = field(default=None, metadata=meta(
        "Hz", "droop/two_slope: half-width of the deadband (deviation from nominal)", 0.0, 5.0))
    knee_hz: float | None = field(default=None, metadata=meta(
        "Hz", "two_slope: deviation of the knee", 0.0, 5.0, low_open=True))
    knee_fraction: float | None = field(default=None, metadata=meta(
        "1", "two_slope: delivery at the knee, fraction of the contracted MW", 0.0, 1.0,
        low_open=True, high_open=True))
    full_hz: float | None = field(default=None, metadata=meta(
        "Hz", "droop/two_slope: deviation at which full delivery is required (saturation)",
        0.0, 5.0, low_open=True))
    trigger_hz: float | None = field(default=None, metadata=meta(
        "Hz", "step: absolute frequency at or beyond which full delivery is required",
        0.0, 100.0, low_open=True))


@dataclass(frozen=True)
class Timing:
    """How fast delivery must follow the curve, measured from the frequency deviation.

    For a step of the curve at t = 0 the least compliant response is 0 until ``initiation_s``,
    then linear through (``partial_activation_s``, ``partial_activation_fraction``) to the full
    value at ``full_activation_s`` (see :func:`dcffr.products.required_power_mw`).
    """

    full_activation_s: float = field(metadata=meta(
        "s", "latest time after the deviation by which the full curve value is delivered",
        0.0, 3600.0, low_open=True))
    initiation_s: float | None = field(default=None, metadata=meta(
        "s", "latest time after the deviation by which delivery must have started "
             "(unset: only the full-activation time is required)", 0.0, 3600.0))
    partial_activation_s: float | None = field(default=None, metadata=meta(
        "s", "time of an intermediate delivery requirement (e.g. FCR-D: 50 % within 5 s)",
        0.0, 3600.0, low_open=True))
    partial_activation_fraction: float | None = field(default=None, metadata=meta(
        "1", "share of the curve value required at partial_activation_s", 0.0, 1.0,
        low_open=True, high_open=True))
    ramp_down_max_fraction_per_s: float | None = field(default=None, metadata=meta(
        "1/s", "step: fastest allowed decrease of delivery after the support time, fraction of "
               "the contracted MW per second (unset: may stop at once)", 0.0, None, low_open=True))
    reactivation_s: float | None = field(default=None, metadata=meta(
        "s", "step: the unit must be ready for a new activation this long after the last one "
             "ended (unset: no rule)", 0.0, 1e6))


@dataclass(frozen=True)
class Energy:
    """How long full delivery must be sustained, and the energy rules that follow from it."""

    sustain_s: float = field(metadata=meta(
        "s", "full delivery must be sustainable this long: step products hold it this long "
             "after full activation; energy-limited units hold contracted MW x sustain_s of "
             "usable energy in the product's direction(s) while contracted", 0.0, 1e6,
        low_open=True))
    sustain_without_ramp_limit_s: float | None = field(default=None, metadata=meta(
        "s", "step: support time that applies instead when delivery ends faster than "
             "timing.ramp_down_max_fraction_per_s (Nordic FFR: 30 s)", 0.0, 1e6, low_open=True))
    rebound_gain_window_s: tuple[float, float] | None = field(default=None, metadata=meta(
        "s", "rebound rule: the response energy over this window after the event ...", 0.0, 1e4))
    rebound_loss_window_s: tuple[float, float] | None = field(default=None, metadata=meta(
        "s", "... must exceed the energy lost below the pre-event level over this one "
             "(DS3: 2-10 s against 10-20 s)", 0.0, 1e4))


@dataclass(frozen=True)
class Scoring:
    """The envelope delivered power is scored against."""

    tolerance: float = field(default=DEFAULT_TOLERANCE, metadata=meta(
        "1", "delivery passes when it is at least (1 - tolerance) x required; default 0.05 "
             "(marked unverified when the file does not set it)", 0.0, 1.0, high_open=True))
    monitoring_interval_s: float | None = field(default=None, metadata=meta(
        "s", "sampling interval of the operator's performance monitoring (unset: every sample "
             "of the record is scored)", 0.0, 60.0, low_open=True))


@dataclass(frozen=True)
class TestProfile:
    """A prequalification test: a frequency time series on [0, duration_s].

    ``piecewise``: linear between the points (``time_s``, ``frequency_hz``); two points at the
    same time make a step (the later value holds from that instant); the last value holds to
    the end. ``sine``: ``centre_hz + amplitude_hz sin(2 pi (t - start_s)/period_s)`` for
    ``cycles`` periods from ``start_s``, ``centre_hz`` elsewhere.
    """

    __test__ = False  # not a pytest test class

    name: str = field(metadata=meta("-", "test name, unique within the product"))
    kind: str = field(metadata=meta("-", "profile kind", choices=("piecewise", "sine")))
    duration_s: float = field(metadata=meta("s", "test length", 0.0, 1e5, low_open=True))
    description: str = field(default="", metadata=meta("-", "what the test checks and its basis"))
    time_s: tuple[float, ...] = field(default=(), metadata=meta(
        "s", "piecewise: break-point times (non-decreasing)", 0.0, 1e5))
    frequency_hz: tuple[float, ...] = field(default=(), metadata=meta(
        "Hz", "piecewise: frequency at the break points", 0.0, 100.0, low_open=True))
    centre_hz: float | None = field(default=None, metadata=meta(
        "Hz", "sine: centre frequency (default: nominal)", 0.0, 100.0, low_open=True))
    amplitude_hz: float | None = field(default=None, metadata=meta(
        "Hz", "sine: amplitude", 0.0, 5.0, low_open=True))
    period_s: float | None = field(default=None, metadata=meta(
        "s", "sine: period", 0.0, 1e5, low_open=True))
    cycles: float | None = field(default=None, metadata=meta(
        "1", "sine: number of periods", 0.0, 1e4, low_open=True))
    start_s: float = field(default=0.0, metadata=meta("s", "sine: start time", 0.0, 1e5))


@dataclass(frozen=True)
class Product:
    """One frequency-response product (see the module docstring for the file layout)."""

    id: str = field(metadata=meta("-", "product id (lower case, digits, '.', '-')"))
    name: str = field(metadata=meta("-", "product name"))
    operator: str = field(metadata=meta("-", "system operator"))
    direction: str = field(metadata=meta(
        "-", "low: responds to low frequency; high: to high frequency; both: symmetric",
        choices=("low", "high", "both")))
    f_nominal_hz: float = field(metadata=meta("Hz", "nominal frequency", choices=(50.0, 60.0)))
    notes: str = field(default="", metadata=meta("-", "what the file is based on, caveats"))
    unverified: tuple[str, ...] = field(default=(), metadata=meta(
        "-", "fields (\"section.key\", \"test.<name>\") not checked against the operator's own "
             "document"))
    source: Source | None = field(default=None, metadata={})
    response: Response | None = field(default=None, metadata={})
    timing: Timing | None = field(default=None, metadata={})
    energy: Energy | None = field(default=None, metadata={})
    scoring: Scoring = field(default=Scoring(), metadata={})
    tests: tuple[TestProfile, ...] = field(default=(), metadata={})
    provenance: tuple[tuple[str, str], ...] = field(default=(), metadata={})
    path: str = field(default="", metadata={})

    def sign(self) -> float:
        """+1 for a low-frequency product, -1 for a high-frequency one, 0 for a symmetric one."""
        return {"low": 1.0, "high": -1.0, "both": 0.0}[self.direction]

    def test(self, name: str) -> TestProfile:
        """The test profile called ``name``."""
        for t in self.tests:
            if t.name == name:
                return t
        raise ScenarioError(f"{self.id}: no test {name!r} (tests: {', '.join(self.test_names())})")

    def test_names(self) -> tuple[str, ...]:
        return tuple(t.name for t in self.tests)

    def is_unverified(self, key: str) -> bool:
        """True if ``key`` ("section.key" or "test.<name>") is marked unverified."""
        return key in self.unverified


# ---------------------------------------------------------------------------------------------
# cross-field rules


def _forbid(where: str, obj: Any, names: tuple[str, ...], why: str) -> None:
    for name in names:
        if getattr(obj, name) is not None:
            raise ScenarioError(f"{where}.{name} = {getattr(obj, name)!r}: not used {why}")


def _require(where: str, obj: Any, names: tuple[str, ...], why: str) -> None:
    for name in names:
        if getattr(obj, name) is None:
            raise ScenarioError(f"{where}.{name}: missing required key {why}")


def _check_response(r: Response, direction: str, f0: float) -> None:
    where = "response"
    shape_keys = {"droop": ("deadband_hz", "full_hz"),
                  "two_slope": ("deadband_hz", "knee_hz", "knee_fraction", "full_hz"),
                  "step": ("trigger_hz",)}
    why = f"for shape = {r.shape!r}"
    _require(where, r, shape_keys[r.shape], why)
    _forbid(where, r, tuple(k for k in ("deadband_hz", "knee_hz", "knee_fraction", "full_hz",
                                        "trigger_hz") if k not in shape_keys[r.shape]), why)
    if r.shape == "two_slope":
        if not r.deadband_hz < r.knee_hz < r.full_hz:
            raise ScenarioError(f"response.knee_hz = {r.knee_hz}: must lie between deadband_hz "
                                f"({r.deadband_hz}) and full_hz ({r.full_hz}), exclusive")
    elif r.shape == "droop":
        if not r.deadband_hz < r.full_hz:
            raise ScenarioError(f"response.full_hz = {r.full_hz}: must be > deadband_hz ({r.deadband_hz})")
    else:
        if direction == "both":
            raise ScenarioError("direction = 'both': a step product responds to one side only "
                                "(low or high)")
        side_ok = r.trigger_hz < f0 if direction == "low" else r.trigger_hz > f0
        if not side_ok or abs(r.trigger_hz - f0) > 5.0:
            side = "below" if direction == "low" else "above"
            raise ScenarioError(f"response.trigger_hz = {r.trigger_hz}: must be {side} the nominal "
                                f"{f0:g} Hz (direction = {direction!r}), within 5 Hz of it")


def _check_timing(t: Timing, shape: str) -> None:
    pair = (t.partial_activation_s is None, t.partial_activation_fraction is None)
    if pair[0] != pair[1]:
        missing = "partial_activation_s" if pair[0] else "partial_activation_fraction"
        raise ScenarioError(f"timing.{missing}: missing required key (partial_activation_s and "
                            "partial_activation_fraction go together)")
    start = 0.0 if t.initiation_s is None else t.initiation_s
    if start > t.full_activation_s:
        raise ScenarioError(f"timing.initiation_s = {t.initiation_s}: must be <= full_activation_s "
                            f"({t.full_activation_s})")
    if t.partial_activation_s is not None and not start < t.partial_activation_s < t.full_activation_s:
        raise ScenarioError(f"timing.partial_activation_s = {t.partial_activation_s}: must lie between "
                            f"initiation_s ({start:g}) and full_activation_s ({t.full_activation_s}), "
                            "exclusive")
    if shape != "step":
        _forbid("timing", t, ("ramp_down_max_fraction_per_s", "reactivation_s"),
                "for a curve-following product (response.shape = 'step' only)")


def _check_energy(e: Energy, t: Timing, shape: str) -> None:
    if e.sustain_without_ramp_limit_s is not None:
        if shape != "step" or t.ramp_down_max_fraction_per_s is None:
            raise ScenarioError(f"energy.sustain_without_ramp_limit_s = {e.sustain_without_ramp_limit_s}: "
                                "only for a step product with timing.ramp_down_max_fraction_per_s")
        if e.sustain_without_ramp_limit_s < e.sustain_s:
            raise ScenarioError(f"energy.sustain_without_ramp_limit_s = {e.sustain_without_ramp_limit_s}: "
                                f"must be >= sustain_s ({e.sustain_s})")
    windows = (e.rebound_gain_window_s, e.rebound_loss_window_s)
    if (windows[0] is None) != (windows[1] is None):
        missing = "rebound_gain_window_s" if windows[0] is None else "rebound_loss_window_s"
        raise ScenarioError(f"energy.{missing}: missing required key (the rebound windows go together)")
    for name, w in zip(("rebound_gain_window_s", "rebound_loss_window_s"), windows):
        if w is not None and not w[0] < w[1]:
            raise ScenarioError(f"energy.{name} = {list(w)}: must be [start, end] with start < end")


def _check_test(p: TestProfile, where: str, f0: float) -> None:
    keys = {"piecewise": ("time_s", "frequency_hz"),
            "sine": ("amplitude_hz", "period_s", "cycles", "centre_hz", "start_s")}
    other = keys["sine" if p.kind == "piecewise" else "piecewise"]
    defaults = {f.name: f.default for f in dataclasses.fields(TestProfile)}
    for name in other:
        if getattr(p, name) != defaults[name]:
            raise ScenarioError(f"{where}.{name} = {getattr(p, name)!r}: not used for kind = {p.kind!r}")
    if p.kind == "piecewise":
        n = len(p.time_s)
        if n < 2 or len(p.frequency_hz) != n:
            raise ScenarioError(f"{where}.frequency_hz: needs >= 2 points, as many as time_s "
                                f"({len(p.frequency_hz)} given for {n} times)")
        for i in range(1, n):
            if p.time_s[i] < p.time_s[i - 1]:
                raise ScenarioError(f"{where}.time_s[{i}] = {p.time_s[i]}: must be >= the previous "
                                    f"point ({p.time_s[i - 1]}); equal times make a step")
        if p.time_s[-1] > p.duration_s:
            raise ScenarioError(f"{where}.time_s[{n - 1}] = {p.time_s[-1]}: must be <= duration_s "
                                f"({p.duration_s})")
        for i, v in enumerate(p.frequency_hz):
            if abs(v - f0) > 5.0:
                raise ScenarioError(f"{where}.frequency_hz[{i}] = {v:g}: more than 5 Hz from the "
                                    f"nominal {f0:g} Hz")
    else:
        _require(where, p, ("amplitude_hz", "period_s", "cycles"), "for kind = 'sine'")
        end = p.start_s + p.cycles * p.period_s
        if end > p.duration_s:
            raise ScenarioError(f"{where}.cycles = {p.cycles}: the sine ends at {end:g} s, after "
                                f"duration_s ({p.duration_s})")
        centre = f0 if p.centre_hz is None else p.centre_hz
        lo, hi = centre - p.amplitude_hz, centre + p.amplitude_hz
        if max(abs(lo - f0), abs(hi - f0)) > 5.0:
            raise ScenarioError(f"{where}.centre_hz, amplitude_hz: the sine spans {lo:g}-{hi:g} Hz, "
                                f"more than 5 Hz from the nominal {f0:g} Hz")


def _field_paths(prod: Product) -> dict[str, Any]:
    """Every settable "section.key" of the product with its value (None: not set)."""
    paths = {}
    for sec in SECTIONS:
        obj = getattr(prod, sec)
        for f in dataclasses.fields(obj):
            paths[f"{sec}.{f.name}"] = getattr(obj, f.name)
    for name in ("direction", "f_nominal_hz"):
        paths[name] = getattr(prod, name)
    for t in prod.tests:
        paths[f"test.{t.name}"] = t
    return paths


# ---------------------------------------------------------------------------------------------
# loading


def product_from_dict(data: Mapping[str, Any], path: str = "") -> Product:
    """Validate a parsed product TOML mapping into a :class:`Product`."""
    if not isinstance(data, Mapping):
        raise ScenarioError(f"product = {data!r}: must be a table")
    data = dict(data)
    source = data.get("source")
    if isinstance(source, Mapping) and isinstance(source.get("date_read"), datetime.date):
        data["source"] = dict(source, date_read=source["date_read"].isoformat())  # TOML date
    scoring = data.get("scoring")
    tolerance_set = isinstance(scoring, Mapping) and "tolerance" in scoring
    sub = {"source": Source, "response": Response, "timing": Timing, "energy": Energy,
           "scoring": Scoring}
    nested: dict[str, Any] = {}
    for key, cls in sub.items():
        if key != "scoring" and key not in data:
            raise ScenarioError(f"{key}: missing required section [{key}]")
        nested[key] = build(cls, data.pop(key, None), key)
    tests = data.pop("test", [])
    if isinstance(tests, Mapping):
        tests = [tests]
    if not isinstance(tests, list):
        raise ScenarioError(f"test = {tests!r}: must be one or more [[test]] tables")
    prov = data.pop("provenance", {})
    if not isinstance(prov, Mapping) or not all(isinstance(v, str) for v in prov.values()):
        raise ScenarioError("provenance: must be a table of \"section.key\" = \"source text\"")
    nested["provenance"] = tuple(sorted(prov.items()))
    # the top-level keys first, so that the nominal frequency and direction are known
    top = build(Product, data, "", nested)
    f0 = top.f_nominal_hz
    built = []
    for i, t in enumerate(tests):
        where = f"test[{i}]"
        if isinstance(t, Mapping) and "name" in t:
            where = f"test[{t['name']}]"
        prof = build(TestProfile, t, where)
        _check_test(prof, where, f0)
        built.append(prof)
    names = [t.name for t in built]
    if len(set(names)) != len(names):
        raise ScenarioError(f"test.name: names must be unique, got {names}")
    prod = dataclasses.replace(top, tests=tuple(built), path=path)

    if not _ID.match(prod.id):
        raise ScenarioError(f"id = {prod.id!r}: must be lower case letters, digits, '.' and '-'")
    if not _DATE.match(prod.source.date_read):
        raise ScenarioError(f"source.date_read = {prod.source.date_read!r}: must be a date YYYY-MM-DD")
    _check_response(prod.response, prod.direction, f0)
    _check_timing(prod.timing, prod.response.shape)
    _check_energy(prod.energy, prod.timing, prod.response.shape)

    paths = _field_paths(prod)
    for key in prod.unverified:
        if key not in paths:
            raise ScenarioError(f"unverified: {key!r} is not a field of the product (valid: "
                                "\"section.key\" of response/timing/energy/scoring, direction, "
                                "f_nominal_hz, \"test.<name>\")")
        if paths[key] is None:
            raise ScenarioError(f"unverified: {key!r} is not set in the file")
    if len(set(prod.unverified)) != len(prod.unverified):
        raise ScenarioError(f"unverified: duplicate entries in {list(prod.unverified)}")
    for key, _ in prod.provenance:
        if key not in paths:
            raise ScenarioError(f"provenance.{key}: not a field of the product")
    unverified = prod.unverified
    if not tolerance_set and "scoring.tolerance" not in unverified:
        unverified += ("scoring.tolerance",)  # the default tolerance is not the operator's
    return dataclasses.replace(prod, unverified=unverified)


def load_product_file(path: str | Path) -> Product:
    """Read and validate one product TOML file."""
    path = Path(path)
    return product_from_dict(read_toml(path, "product"), str(path))


def list_products() -> list[str]:
    """Ids of the shipped products (the TOML files in ``dcffr/products/``), sorted."""
    return sorted(p.stem for p in PRODUCT_DIR.glob("*.toml"))


@functools.lru_cache(maxsize=None)
def _shipped(product_id: str) -> Product:
    return load_product_file(PRODUCT_DIR / f"{product_id}.toml")


def load_product(id_or_path: str | Path | Product) -> Product:
    """A shipped product by id (``"gb-dc-lf"``) or a user's product file by path."""
    if isinstance(id_or_path, Product):
        return id_or_path
    text = str(id_or_path)
    if text in list_products():
        return _shipped(text)
    path = Path(text)
    if path.suffix == ".toml" or path.exists():
        return load_product_file(path)
    raise ScenarioError(f"product = {text!r}: neither a shipped product id ({', '.join(list_products())}) "
                        "nor a product file")
