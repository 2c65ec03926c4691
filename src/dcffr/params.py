"""Parameter metadata and strict validation for frozen parameter dataclasses.

Every public parameter is declared with :func:`meta` (unit, description, valid range,
source), as ANDES ``NumParam`` and PyPSA's attribute tables do. The same metadata drives
input validation (:func:`build`) and the parameter tables in ``docs/model.md``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re
import types
import typing
from typing import Any, Mapping


class ScenarioError(ValueError):
    """Invalid scenario or sweep input: names the field, the value and the valid range."""


def meta(unit: str, description: str, low: float | None = None, high: float | None = None,
         *, low_open: bool = False, high_open: bool = False, choices: tuple | None = None,
         pattern: tuple[str, str] | None = None, source: str = "") -> dict:
    """Field metadata: ``unit`` ("1" for dimensionless), description, valid range, source.

    ``pattern`` = (regular expression, its description) for strings, e.g. names."""
    return {"unit": unit, "description": description, "low": low, "high": high,
            "low_open": low_open, "high_open": high_open, "choices": choices,
            "pattern": pattern, "source": source}


def range_text(m: Mapping[str, Any]) -> str:
    """Human-readable valid range of a numeric field, e.g. ``(0, 1]``, or its choices or pattern."""
    if m.get("choices"):
        return "one of " + ", ".join(repr(c) for c in m["choices"])
    if m.get("pattern"):
        return m["pattern"][1]
    lo, hi = m.get("low"), m.get("high")
    left = "(" if (lo is None or m.get("low_open")) else "["
    right = ")" if (hi is None or m.get("high_open")) else "]"
    return f"{left}{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}{right}"


def check_value(path: str, value: Any, m: Mapping[str, Any]) -> None:
    """Raise :class:`ScenarioError` if ``value`` (or an element of a list) is outside the range/choices."""
    if isinstance(value, tuple):
        for i, item in enumerate(value):
            check_value(f"{path}[{i}]", item, m)
        return
    if m.get("choices") is not None:
        if value not in m["choices"]:
            raise ScenarioError(f"{path} = {value!r}: must be {range_text(m)}")
        return
    if m.get("pattern") is not None and isinstance(value, str):
        if not re.fullmatch(m["pattern"][0], value):
            raise ScenarioError(f"{path} = {value!r}: must be {range_text(m)}")
        return
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if not math.isfinite(value):
            raise ScenarioError(f"{path} = {value!r}: must be a finite number in {range_text(m)}")
        lo, hi = m.get("low"), m.get("high")
        bad = (lo is not None and (value < lo or (m.get("low_open") and value == lo))) or \
              (hi is not None and (value > hi or (m.get("high_open") and value == hi)))
        if bad:
            raise ScenarioError(f"{path} = {value!r}: must be in {range_text(m)} [{m.get('unit')}]")


def _coerce(path: str, value: Any, annotation: Any) -> Any:
    """Check ``value`` against a simple type annotation; ints are accepted for floats."""
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(annotation)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(path, value, arg)
            except ScenarioError as exc:
                errors.append(str(exc))
        raise ScenarioError(errors[0] if errors else f"{path}: invalid value {value!r}")
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ScenarioError(f"{path} = {value!r}: must be a list")
        args = typing.get_args(annotation)
        if Ellipsis not in args and len(value) != len(args):
            raise ScenarioError(f"{path} = {value!r}: must be a list of {len(args)} values")
        return tuple(_coerce(f"{path}[{i}]", v, args[0]) for i, v in enumerate(value))
    if annotation is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"{path} = {value!r}: must be a number")
        return float(value)
    if annotation is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{path} = {value!r}: must be an integer")
        return value
    if annotation is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"{path} = {value!r}: must be true or false")
        return value
    if annotation is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{path} = {value!r}: must be a string")
        return value
    return value


@functools.lru_cache(maxsize=None)
def _type_hints(cls: type) -> dict:
    """Resolved annotations of a dataclass (cached: resolving them dominates validation time)."""
    return typing.get_type_hints(cls)


def build(cls: type, data: Mapping[str, Any] | None, path: str,
          nested: Mapping[str, Any] | None = None) -> Any:
    """Build frozen dataclass ``cls`` from a TOML table, strictly.

    Unknown keys, wrong types and out-of-range values raise :class:`ScenarioError` naming
    ``path.key`` (``key`` alone if ``path`` is empty: a file's top level). ``nested`` maps field
    names to already-built sub-objects (sub-tables).
    """
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ScenarioError(f"{path} = {data!r}: must be a table ([{path}]), not a "
                            f"{type(data).__name__}")
    data = dict(data)
    nested = dict(nested or {})
    prefix = f"{path}." if path else ""
    # fields without metadata are internal (filled by the loader), not user-settable
    fields = {f.name: f for f in dataclasses.fields(cls) if f.metadata or f.name in nested}
    hints = _type_hints(cls)
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ScenarioError(f"{prefix}{unknown[0]}: unknown key (valid keys: {', '.join(sorted(fields))})")
    kwargs = {}
    for name, f in fields.items():
        if name in nested:
            kwargs[name] = nested[name]
            continue
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ScenarioError(f"{prefix}{name}: missing required key "
                                    f"({f.metadata.get('description', '')}, valid range {range_text(f.metadata)})")
            continue
        value = _coerce(f"{prefix}{name}", data[name], hints[name])
        if value is not None and f.metadata:
            check_value(f"{prefix}{name}", value, f.metadata)
        kwargs[name] = value
    return cls(**kwargs)


def _value_kind(annotation: Any) -> Any:
    """The non-None type of a field annotation (``float | None`` -> float)."""
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        return args[0] if len(args) == 1 else annotation
    return annotation


def valid_values_text(cls: type, f: dataclasses.Field) -> str:
    """What a field accepts, for the docs: a numeric range, choices, a pattern, or its type."""
    m = f.metadata
    if m.get("choices") or m.get("pattern"):
        return range_text(m)
    kind = _value_kind(_type_hints(cls)[f.name])
    if kind is bool:
        return "true or false"
    if kind is str:
        return "a string"
    if typing.get_origin(kind) is tuple:
        item = _value_kind(typing.get_args(kind)[0])
        return "a list of integers" if item is int else "a list"
    if m.get("low") is None and m.get("high") is None:
        return "any finite number"
    return range_text(m)


def parameter_table(cls: type) -> list[dict]:
    """Rows (name, unit, default, range, description, source) for the docs."""
    rows = []
    for f in dataclasses.fields(cls):
        if not f.metadata:
            continue
        default = "required" if f.default is dataclasses.MISSING else f.default
        rows.append({"name": f.name, "unit": f.metadata["unit"], "default": default,
                     "range": valid_values_text(cls, f), "description": f.metadata["description"],
                     "source": f.metadata.get("source", "")})
    return rows
