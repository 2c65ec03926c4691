"""Score delivered power against a product's envelope: one record per requirement.

The envelope is :func:`~dcffr.products.required_power_mw` (the least compliant delivery);
delivery passes where it is at least ``(1 - tolerance)`` times it. It is sampled at the
product's monitoring interval (zero-order hold: the latest sample at each monitoring instant).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..params import ScenarioError
from .response import check_series, activation_onsets_s, required_power_mw
from .schema import Product

# required power below this share of the contracted MW is not scored (the delivered/required
# ratio of a vanishing requirement says nothing); 0.1 % is finer than any tolerance used
SCORE_FLOOR_FRACTION = 1e-3


@dataclass(frozen=True)
class Requirement:
    """One scored requirement: ``margin >= 0`` and ``passed`` when it is met."""

    name: str
    value: float
    limit: float
    margin: float
    passed: bool
    unit: str = "1"
    note: str = ""

    def as_dict(self) -> dict:
        return {"name": self.name, "value": self.value, "limit": self.limit,
                "margin": self.margin, "pass": self.passed, "unit": self.unit, "note": self.note}


def _monitoring_index(t: np.ndarray, interval_s: float | None) -> np.ndarray:
    """Indices of the samples seen at the monitoring instants t0, t0 + dt, ... (zero-order hold)."""
    if interval_s is None:
        return np.arange(t.size)
    instants = t[0] + interval_s * np.arange(int(np.floor((t[-1] - t[0]) / interval_s + 1e-9)) + 1)
    return np.clip(np.searchsorted(t, instants + 1e-9, side="right") - 1, 0, t.size - 1)


def _worst_ratio(delivered: np.ndarray, required: np.ndarray, mask: np.ndarray,
                 floor_mw: float) -> tuple[float | None, float | None]:
    """Smallest delivered/required ratio (in the required direction) and the time index of it."""
    scored = mask & (np.abs(required) >= floor_mw)
    if not scored.any():
        return None, None
    ratio = np.where(scored, np.sign(required) * delivered / np.where(scored, np.abs(required), 1.0),
                     np.inf)
    k = int(np.argmin(ratio))
    return float(ratio[k]), k


def _envelope_records(product: Product, t: np.ndarray, delivered: np.ndarray, required: np.ndarray,
                      onsets: np.ndarray, contracted_mw: float, note: str) -> list[Requirement]:
    tol = product.scoring.tolerance
    limit = 1.0 - tol
    idx = _monitoring_index(t, product.scoring.monitoring_interval_s)
    ts, d, r = t[idx], delivered[idx], required[idx]
    t_full = product.timing.full_activation_s
    activating = np.zeros(ts.size, dtype=bool)
    for t_on in onsets:
        activating |= (ts >= t_on) & (ts < t_on + t_full)
    after = (ts >= onsets[0]) & ~activating
    records = []
    for name, mask, what in (("activation", activating, "within full_activation_s of each onset"),
                             ("delivery", after, "from full activation on")):
        value, k = _worst_ratio(d, r, mask, SCORE_FLOOR_FRACTION * contracted_mw)
        if value is None:
            records.append(Requirement(name, 1.0, limit, tol, True, note=f"nothing required {what}"))
            continue
        where = f"worst at t = {ts[k]:.6g} s: {d[k]:.6g} MW delivered, {r[k]:.6g} MW required"
        text = "; ".join(x for x in (f"delivered/required {what}", where, note) if x)
        records.append(Requirement(name, value, limit, value - limit, value >= limit, note=text))
    return records


def _ramp_down_record(product: Product, t: np.ndarray, delivered: np.ndarray, t_on: float,
                      contracted_mw: float) -> Requirement:
    """Fastest decrease of delivery between monitoring instants after the onset [fraction of C/s]."""
    idx = _monitoring_index(t, product.scoring.monitoring_interval_s)
    ts, d = t[idx], product.sign() * delivered[idx]
    fall = (d[:-1] - d[1:]) / np.diff(ts) / contracted_mw
    after = ts[1:] > t_on
    value = float(max(fall[after].max(initial=0.0), 0.0))
    limit = product.timing.ramp_down_max_fraction_per_s
    return Requirement("ramp_down", value, limit, limit - value, value <= limit * (1.0 + 1e-9), unit="1/s",
                       note="fastest decrease of delivery between monitoring instants after the onset, "
                            "fraction of the contracted MW per second")


def _rebound_record(product: Product, t: np.ndarray, delivered: np.ndarray, t_event: float) -> Requirement:
    """DS3-type rule: response energy over the gain window exceeds the energy lost over the loss one."""
    gain_w, loss_w = product.energy.rebound_gain_window_s, product.energy.rebound_loss_window_s
    end = t_event + max(gain_w[1], loss_w[1])
    if t[-1] < end - 1e-9:
        raise ScenarioError(f"t_s: the record ends at {t[-1]:g} s, the rebound rule of {product.id} "
                            f"needs it to {end:g} s (event at {t_event:g} s)")
    s = product.sign()
    response = s * delivered[:-1]  # zero-order hold: sample k holds over [t_k, t_k+1)

    def energy(window: tuple[float, float], values: np.ndarray) -> float:
        lo, hi = t_event + window[0], t_event + window[1]
        overlap = np.clip(np.minimum(t[1:], hi) - np.maximum(t[:-1], lo), 0.0, None)
        return float(np.sum(values * overlap))

    gained = energy(gain_w, response)
    lost = energy(loss_w, np.maximum(-response, 0.0))
    passed = lost <= 0.0 or gained > lost
    return Requirement("rebound_energy", lost, gained, gained - lost, passed, unit="MJ",
                       note=f"energy lost below the pre-event level over {loss_w[0]:g}-{loss_w[1]:g} s "
                            f"against response energy over {gain_w[0]:g}-{gain_w[1]:g} s after the event")


def score_delivery(product: Product, t_s, f_hz, delivered_mw, contracted_mw: float) -> list[Requirement]:
    """Score a delivered response against the product's envelope.

    ``t_s`` (n,) [s] strictly increasing; ``f_hz`` (n,) the frequency the unit saw [Hz];
    ``delivered_mw`` (n,) the response [MW]: change of the unit's net power towards the grid
    from its pre-event value (> 0 less draw or more injection); ``contracted_mw`` > 0 [MW].

    Records: ``activations`` (the record must trigger the product at least once),
    ``activation`` and ``delivery`` (smallest delivered/required ratio in the window against
    ``1 - tolerance``), ``ramp_down`` where the product limits the deactivation rate, and
    ``rebound_energy`` where the product has the rule (energies in MJ = MW s). A product with
    an alternative support time (Nordic FFR: 5 s and a ramp-down limit, or 30 s and none)
    passes with either variant: the first variant that passes is reported, else the primary.
    """
    t, f = check_series(t_s, f_hz, "f_hz")
    _, delivered = check_series(t, delivered_mw, "delivered_mw")
    onsets = activation_onsets_s(product, t, f)
    records = [Requirement("activations", float(onsets.size), 1.0, float(onsets.size) - 1.0,
                           onsets.size >= 1, unit="-", note="times the record triggers the product")]
    if onsets.size == 0:
        return records
    variants = [(False, "")]
    if product.energy.sustain_without_ramp_limit_s is not None:
        variants = [(False, f"variant: {product.energy.sustain_s:g} s support, ramp-down <= "
                            f"{product.timing.ramp_down_max_fraction_per_s:g} of contracted MW/s"),
                    (True, f"variant: {product.energy.sustain_without_ramp_limit_s:g} s support, "
                           "no ramp-down limit")]
    chosen = None
    for without_limit, note in variants:
        required = required_power_mw(product, t, f, contracted_mw, without_ramp_limit=without_limit)
        env = _envelope_records(product, t, delivered, required, onsets, contracted_mw, note)
        if not without_limit and product.timing.ramp_down_max_fraction_per_s is not None:
            env.append(_ramp_down_record(product, t, delivered, float(onsets[0]), contracted_mw))
        if chosen is None:
            chosen = env  # the primary variant is reported when no variant passes
        if all(r.passed for r in env):
            chosen = env
            break
    records += chosen
    if product.energy.rebound_gain_window_s is not None:
        records.append(_rebound_record(product, t, delivered, float(onsets[0])))
    return records
