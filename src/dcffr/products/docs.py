"""Tables of the shipped products and of the product-file schema for ``docs/products.md``."""

from __future__ import annotations

from ..params import markdown_tables
from .schema import (Energy, Product, Response, Scoring, Source, TestProfile, Timing, list_products,
                     load_product)

SCHEMA_SECTIONS = (("top level", Product), ("[source]", Source), ("[response]", Response),
                   ("[timing]", Timing), ("[energy]", Energy), ("[scoring]", Scoring),
                   ("[[test]]", TestProfile))
MARK = "†"


def _v(p: Product, key: str, text: str) -> str:
    """``text`` with the unverified mark if ``key`` is unverified."""
    return text + (MARK if p.is_unverified(key) else "")


def _seconds(value: float) -> str:
    if value >= 60 and value % 60 == 0:
        return f"{value / 60:g} min"
    return f"{value:g} s"


def _curve(p: Product) -> str:
    r = p.response
    sign = {"low": "−", "high": "+", "both": "±"}[p.direction]
    if r.shape == "step":
        rel = "≤" if p.direction == "low" else "≥"
        return _v(p, "response.trigger_hz", f"100 % at f {rel} {r.trigger_hz:g} Hz")
    band = f"0 within ±{r.deadband_hz:g} Hz" if r.deadband_hz > 0 else "no deadband"
    parts = [_v(p, "response.deadband_hz", band)]
    if r.shape == "two_slope":
        parts.append(_v(p, "response.knee_fraction", f"{100 * r.knee_fraction:g} %") + " at "
                     + _v(p, "response.knee_hz", f"{sign}{r.knee_hz:g} Hz"))
    parts.append("100 % at " + _v(p, "response.full_hz", f"{sign}{r.full_hz:g} Hz"))
    return ", ".join(parts)


def _timing(p: Product) -> str:
    t = p.timing
    parts = []
    if t.initiation_s is not None:
        parts.append("start " + _v(p, "timing.initiation_s", f"{t.initiation_s:g} s"))
    if t.partial_activation_s is not None:
        parts.append(_v(p, "timing.partial_activation_fraction", f"{100 * t.partial_activation_fraction:g} %")
                     + " by " + _v(p, "timing.partial_activation_s", f"{t.partial_activation_s:g} s"))
    parts.append("full " + _v(p, "timing.full_activation_s", f"{t.full_activation_s:g} s"))
    return ", ".join(parts)


def _sustain(p: Product) -> str:
    e, t = p.energy, p.timing
    text = _v(p, "energy.sustain_s", _seconds(e.sustain_s))
    if t.ramp_down_max_fraction_per_s is not None:
        text += ", then ramp-down ≤ " + _v(p, "timing.ramp_down_max_fraction_per_s",
                                           f"{100 * t.ramp_down_max_fraction_per_s:g} %/s")
    if e.sustain_without_ramp_limit_s is not None:
        text += "; or " + _v(p, "energy.sustain_without_ramp_limit_s",
                             _seconds(e.sustain_without_ramp_limit_s))
    if e.rebound_gain_window_s is not None:
        g, lo = e.rebound_gain_window_s, e.rebound_loss_window_s
        text += "; " + _v(p, "energy.rebound_gain_window_s", f"E({g[0]:g}–{g[1]:g} s)") + " > " + \
            _v(p, "energy.rebound_loss_window_s", f"E lost({lo[0]:g}–{lo[1]:g} s)")
    return text


def _optional(p: Product, key: str, value: float | None, fmt) -> str:
    return "—" if value is None else _v(p, key, fmt(value))


def product_table_markdown() -> str:
    """One row per shipped product with its key values; † marks a value not checked against
    the operator's own document."""
    rows = ["| id | operator | direction | shape | curve | timing | sustain / energy rule | "
            "reactivation | monitoring | tolerance | tests |\n",
            "|---|---|---|---|---|---|---|---|---|---|---|\n"]
    for pid in list_products():
        p = load_product(pid)
        tests = ", ".join(_v(p, f"test.{t.name}", f"`{t.name}`") for t in p.tests)
        reactivation = _optional(p, "timing.reactivation_s", p.timing.reactivation_s, _seconds)
        monitoring = _optional(p, "scoring.monitoring_interval_s", p.scoring.monitoring_interval_s,
                               lambda v: f"{v:g} s")
        rows.append(
            f"| `{p.id}` | {p.operator} | {p.direction} | {_v(p, 'response.shape', p.response.shape)} | "
            f"{_curve(p)} | {_timing(p)} | {_sustain(p)} | {reactivation} | {monitoring} | "
            f"{_v(p, 'scoring.tolerance', f'{p.scoring.tolerance:g}')} | {tests} |\n")
    return "".join(rows)


def source_table_markdown() -> str:
    """One row per shipped product: its source, the copy read, and the unverified fields."""
    rows = ["| id | source | read via | based on | unverified |\n", "|---|---|---|---|---|\n"]
    for pid in list_products():
        p = load_product(pid)
        s = p.source
        notes = " ".join(p.notes.split()).replace("|", "\\|")
        unverified = ", ".join(f"`{k}`" for k in p.unverified)
        rows.append(f"| `{p.id}` | [{s.title}]({s.url}) (read {s.date_read}) | {s.read_via} | {notes} | "
                    f"{unverified} |\n")
    return "".join(rows)


def schema_tables_markdown() -> str:
    """The product-file schema: one table per section, from the field metadata."""
    return markdown_tables(SCHEMA_SECTIONS, source=False)


def products_markdown() -> str:
    """The generated block of ``docs/products.md``."""
    return ("\n### Shipped products\n\n† = not checked against the operator's own document "
            "(listed in the file's `unverified`).\n\n" + product_table_markdown()
            + "\n### What each file is based on\n\n" + source_table_markdown()
            + "\n### Product-file schema\n" + schema_tables_markdown() + "\n")
