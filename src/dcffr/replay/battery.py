"""UPS battery over a replayed period: energy throughput, cycling and capacity fade.

Pure functions on a sampled trajectory, SI units (MW, MWh, s, °C), batched over site
variants: ``soc`` and ``ups_power_mw`` are ``(n,)`` or ``(variants, n)``; per-variant
parameters are scalars or ``(variants,)``. Sign convention as the simulator: UPS power at
the grid terminals, positive = discharge.

Sampling convention (zero-order hold, as the replay steps the site model): sample ``i`` holds
for ``interval_s[i]`` seconds, see :func:`hold_intervals_s`; the replay sets the intervals
it leaves out (gaps) to 0.

Ageing: NREL BLAST-Lite's cell models (Gasper et al., https://github.com/NREL/BLAST-Lite),
re-implemented here — see :func:`capacity_fade` for the models and why they are not called
through the ``blast-lite`` package.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import rainflow

from ..kernels.battery import (advance_fade, half_variation, reversal_indices, segment_scan,
                               throughput_scan)
from ..models.datacenter import UpsParams
from ..params import ScenarioError

#: SOC within this of the floor counts as "at the floor" (the BMS clamps onto it exactly)
SOC_FLOOR_TOLERANCE = 1e-9

#: default depth-of-discharge bins of the rainflow histogram [1 = the full 0–100 % SOC range]
DOD_BIN_EDGES = (0.0, 1e-3, 2e-3, 5e-3, 1e-2, 2e-2, 5e-2, 0.1, 0.2, 0.5, 1.0)

SECONDS_PER_DAY = 86400.0
#: Julian year [s]: the unit of ``years_to_80_percent``
SECONDS_PER_YEAR = 365.25 * SECONDS_PER_DAY


# ---------------------------------------------------------------------------------------------
# input checks

def _series(name: str, values, ndim_max: int = 2) -> np.ndarray:
    a = np.asarray(values, dtype=float)
    if a.ndim == 0 or a.ndim > ndim_max:
        raise ScenarioError(f"{name}: expected a 1-D series or (variants, samples) array, "
                            f"got shape {a.shape}")
    for row in np.atleast_2d(a):       # row by row: no full-size boolean temporary
        if not np.isfinite(row).all():
            raise ScenarioError(f"{name}: {int(np.sum(~np.isfinite(row)))} non-finite values "
                                "in a row (valid: finite numbers)")
    return a


def _batch(name: str, values, n: int) -> np.ndarray:
    """``(n,)`` or ``(variants, n)`` → ``(variants, n)``."""
    a = _series(name, values)
    a = a[None, :] if a.ndim == 1 else a
    if a.shape[1] != n:
        raise ScenarioError(f"{name}: {a.shape[1]} samples, expected {n} (one per time sample)")
    return a


def _per_variant(name: str, value, variants: int, low: float, high: float,
                 low_open: bool = False) -> np.ndarray:
    a = np.broadcast_to(np.asarray(value, dtype=float), (variants,)) \
        if np.ndim(value) == 0 else np.asarray(value, dtype=float)
    if a.shape != (variants,):
        raise ScenarioError(f"{name}: expected a number or {variants} values, got shape {a.shape}")
    bad = ~np.isfinite(a) | (a < low) | (a > high) | ((a == low) if low_open else False)
    if np.any(bad):
        rng = f"{'(' if low_open else '['}{low}, {high}]"
        raise ScenarioError(f"{name} = {a[bad][0]!r} is outside the valid range {rng}")
    return a


def _soc(soc, n: int) -> np.ndarray:
    s = _batch("soc", soc, n)
    if s.min() < -1e-9 or s.max() > 1 + 1e-9:
        raise ScenarioError(f"soc: values from {s.min()!r} to {s.max()!r} outside the valid range "
                            f"[0, 1] (state of charge as a fraction of energy_mwh)")
    return s


def _time(time_s) -> np.ndarray:
    t = _series("time_s", time_s, ndim_max=1)
    if t.size < 2:
        raise ScenarioError(f"time_s: {t.size} samples, need at least 2")
    back = t[1:] < t[:-1]
    if back.any():
        raise ScenarioError(f"time_s: timestamps decrease at sample {int(np.argmax(back)) + 1} "
                            "(valid: non-decreasing)")
    if t[-1] <= t[0]:
        raise ScenarioError(f"time_s: the period {t[0]!r}..{t[-1]!r} s has no duration")
    return t


# ---------------------------------------------------------------------------------------------
# energy throughput

def hold_intervals_s(time_s, max_interval_s: float | None = None) -> np.ndarray:
    """Duration [s] each sample holds: ``time_s[i+1] − time_s[i]``, 0 for the last sample and
    for intervals longer than ``max_interval_s`` (gaps, left out of every statistic)."""
    t = _time(time_s)
    dt = np.append(np.diff(t), 0.0)
    if max_interval_s is not None:
        dt[dt > max_interval_s] = 0.0
    return dt


def energy_throughput(ups_power_mw, interval_s, soc, *, energy_mwh, soc_max, soc_floor,
                      eta_discharge, eta_charge, requested_ups_mw=None) -> dict[str, np.ndarray]:
    """Energy through the UPS over the period, one value per variant.

    ``ups_power_mw`` is the delivered UPS power at the grid terminals [MW, + = discharge],
    held over ``interval_s`` [s]; ``soc`` the state of charge at each sample [fraction of
    ``energy_mwh``]; ``soc_floor`` the lowest SOC FFR may use (max of ``soc_min`` and the
    backup reserve, :meth:`UpsParams.soc_floor`); ``requested_ups_mw`` what the controller
    asked for [MW] (default: what was delivered).

    Returns [MWh unless named otherwise]:

    - ``energy_discharged_mwh``, ``energy_charged_mwh``: terminal energy out of and into the
      UPS (magnitudes ≥ 0);
    - ``cell_energy_discharged_mwh`` = discharged / eta_discharge, ``cell_energy_charged_mwh``
      = charged × eta_charge: the energy leaving and entering the cells, so that
      ΔSOC × energy_mwh = cell charged − cell discharged (the simulator's battery model);
    - ``usable_capacity_mwh`` = energy_mwh × (soc_max − soc_floor): the SOC window FFR may use;
    - ``equivalent_full_cycles`` = cell discharged ÷ usable capacity;
      ``equivalent_full_cycles_nominal`` = cell discharged ÷ energy_mwh (the basis of the
      ageing models' EFC);
    - ``time_at_soc_floor_s``: time with SOC ≤ soc_floor (+ ``SOC_FLOOR_TOLERANCE``);
    - ``energy_not_delivered_at_floor_mwh``: discharge requested but not delivered while at
      the floor, ∫ max(requested − delivered, 0) dt over that time.
    """
    dt = _series("interval_s", interval_s, ndim_max=1)
    n = dt.size
    if np.any(dt < 0):
        raise ScenarioError("interval_s: negative hold intervals (valid: ≥ 0 s)")
    p = _batch("ups_power_mw", ups_power_mw, n)
    s = _soc(soc, n)
    variants = max(p.shape[0], s.shape[0])
    if p.shape[0] not in (1, variants) or s.shape[0] not in (1, variants):
        raise ScenarioError(f"ups_power_mw has {p.shape[0]} variants and soc {s.shape[0]}: "
                            "expected equal counts (or 1)")
    e = _per_variant("energy_mwh", energy_mwh, variants, 0.0, math.inf, low_open=True)
    floor = _per_variant("soc_floor", soc_floor, variants, 0.0, 1.0)
    top = _per_variant("soc_max", soc_max, variants, 0.0, 1.0)
    if np.any(top <= floor):
        raise ScenarioError(f"soc_max = {top[top <= floor][0]!r} must exceed soc_floor = "
                            f"{floor[top <= floor][0]!r} (the usable SOC window)")
    eta_dis = _per_variant("eta_discharge", eta_discharge, variants, 0.0, 1.0, low_open=True)
    eta_ch = _per_variant("eta_charge", eta_charge, variants, 0.0, 1.0, low_open=True)
    req = p if requested_ups_mw is None else _batch("requested_ups_mw", requested_ups_mw, n)
    if req.shape[0] not in (1, variants):
        raise ScenarioError(f"requested_ups_mw has {req.shape[0]} variants, expected {variants}")

    discharged, charged, at_floor_s, short_mwh = throughput_scan(
        p, req, s, dt, floor + SOC_FLOOR_TOLERANCE)
    cell_discharged = discharged / eta_dis
    usable = e * (top - floor)
    return {
        "energy_discharged_mwh": discharged,
        "energy_charged_mwh": charged,
        "cell_energy_discharged_mwh": cell_discharged,
        "cell_energy_charged_mwh": charged * eta_ch,
        "usable_capacity_mwh": usable,
        "equivalent_full_cycles": cell_discharged / usable,
        "equivalent_full_cycles_nominal": cell_discharged / e,
        "time_at_soc_floor_s": at_floor_s,
        "energy_not_delivered_at_floor_mwh": short_mwh,
    }


# ---------------------------------------------------------------------------------------------
# rainflow cycle counting

def turning_points(soc) -> np.ndarray:
    """Indices of the SOC reversals of a 1-D series, its first and last sample included.

    A plateau counts once, at its last sample (as ``rainflow.reversals``). Rainflow counting
    (ASTM E1049-85 §5.4.4) only ever looks at reversals, so counting these points gives the
    same cycles as counting the full series (tested). The ``rainflow`` package's own reversal
    search is a Python loop over every sample (≈ 1 µs each: 30 s for a year at 1 s); this
    compiled filter takes ≈ 0.1 s.
    """
    x = np.asarray(soc, dtype=float)
    if x.ndim != 1 or x.size == 0:
        raise ScenarioError(f"soc: expected a non-empty 1-D series, got shape {x.shape}")
    return reversal_indices(x)


def rainflow_cycles(soc) -> np.ndarray:
    """Rainflow cycles of a 1-D SOC series (the ``rainflow`` package, ASTM E1049-85 §5.4.4),
    counted on its :func:`turning_points`.

    Returns an ``(m, 5)`` array of (depth of discharge [SOC range], mean SOC, count (1 full,
    0.5 half cycle), start index, end index) with indices into ``soc``.
    """
    x = np.asarray(soc, dtype=float)
    idx = turning_points(x)
    cycles = np.fromiter(rainflow.extract_cycles(x[idx]), dtype=np.dtype((float, 5)))
    cycles[:, 3:] = idx[cycles[:, 3:].astype(np.int64)]
    return cycles


def dod_histogram(soc, bin_edges: Sequence[float] = DOD_BIN_EDGES) -> np.ndarray:
    """Rainflow cycle counts per depth-of-discharge bin, one row per variant.

    ``bin_edges`` [SOC fraction] are increasing; a cycle of depth d falls in
    ``edges[i] ≤ d < edges[i+1]`` (the last bin includes its right edge). Half cycles count
    0.5. Returns ``(variants, len(bin_edges) − 1)``.
    """
    s = _series("soc", soc)
    s = s[None, :] if s.ndim == 1 else s
    edges = np.asarray(bin_edges, dtype=float)
    if edges.ndim != 1 or edges.size < 2 or np.any(np.diff(edges) <= 0):
        raise ScenarioError(f"bin_edges = {list(edges)!r}: expected ≥ 2 increasing values")
    out = np.zeros((s.shape[0], edges.size - 1))
    for v, row in enumerate(s):
        c = rainflow_cycles(row)
        out[v] = np.histogram(c[:, 0], bins=edges, weights=c[:, 2])[0]
    return out


# ---------------------------------------------------------------------------------------------
# capacity fade (NREL BLAST-Lite cell models)

def _anode_potential_v(soc: np.ndarray) -> np.ndarray:
    """Graphite anode potential vs Li [V] from SOC (Safari & Delacourt, J. Electrochem. Soc.
    158 (2011) A562; lithiation 0.0085 + 0.7715·SOC as in BLAST-Lite)."""
    xa = 8.5e-3 + soc * (0.78 - 8.5e-3)
    return (0.6379 + 0.5416 * np.exp(-305.5309 * xa)
            + 0.044 * np.tanh(-(xa - 0.1958) / 0.1088)
            - 0.1978 * np.tanh((xa - 1.0571) / 0.0854)
            - 0.6875 * np.tanh((xa + 0.0117) / 0.0529)
            - 0.0175 * np.tanh((xa - 0.5692) / 0.0875))


def _time_mean(values: np.ndarray, weight: np.ndarray, segment: np.ndarray, n: int) -> np.ndarray:
    return np.bincount(segment, weight * values, n) / np.bincount(segment, weight, n)


@dataclass(frozen=True)
class CellAgeingModel:
    """One BLAST-Lite cell model: q = 1 − k_cal·x_cal^p_cal − k_cyc·x_cyc^p_cyc, x_cal = days,
    x_cyc = EFC of the nominal capacity. ``block_means`` reduces the per-block temperature [K]
    and SOC to per-segment quantities once; ``rates(means, dod, c_rate, c_charge)`` gives the
    segment rates (k_cal, k_cyc), recomputed as the capacity fades (the DOD grows)."""

    key: str
    blast_class: str
    label: str
    source: str
    calendar_exponent: float
    cycle_exponent: float
    fitted_cycling_temperature_c: tuple[float, float]
    fitted_dod: tuple[float, float]
    block_means: Callable
    rates: Callable


# Lfp_Gr_250AhPrismatic (blast/models/lfp_gr_250AhPrismatic_2019.py, BLAST-Lite 1.1.1)
_LFP = {"p1": 8.37e4, "p2": -5.21e3, "p3": -3.56e3, "p4": 4.38e-8, "p5": 1.55e-8,
        "p6": 1.68e-7, "p7": 2.19e3, "p8": 1.55e5}


def _lfp_block_means(temp_k, soc, weight, segment, n):
    p = _LFP
    ua = _anode_potential_v(soc)
    k_cal = abs(p["p1"]) * np.exp(p["p2"] / temp_k) * np.exp(p["p3"] * ua / temp_k)
    k_cyc_t = np.exp(p["p7"] / temp_k) + np.exp(-p["p8"] / temp_k)
    return {"k_cal": _time_mean(k_cal, weight, segment, n),
            "k_cyc_t": _time_mean(k_cyc_t, weight, segment, n)}


def _lfp_rates(m, dod, c_rate, c_charge):
    p = _LFP
    return m["k_cal"], (p["p4"] + p["p5"] * dod + p["p6"] * c_rate) * m["k_cyc_t"]


# Nmc622_Gr_DENSO50Ah_Battery (blast/models/nmc622_gr_DENSO50Ah_2021.py, BLAST-Lite 1.1.1)
_NMC = {"b1t_Ea": 37000.0, "b1t_0": -0.000197, "b1t_1": 0.0101, "b1t_2": -0.0157,
        "b1t_3": 0.00835, "b1t_4": -4.06e-6, "b1t_5": 3.32e-5, "b1N_Ea_1": -58000.0,
        "b1N_0": 3.24, "b1N_1": 2.1, "b1N_2": -0.099, "b1N_3": 1.44, "b1N_Ea_2": -13000.0,
        "b1N_4": 0.985}


def _arrhenius(temp_k, activation_j_per_mol):
    return np.exp(-(activation_j_per_mol / 8.3144) * (1.0 / temp_k - 1.0 / 298.15))


def _nmc_block_means(temp_k, soc, weight, segment, n):
    return {"temp_k": _time_mean(temp_k, weight, segment, n),
            "soc": _time_mean(soc, weight, segment, n)}


def _nmc_rates(m, dod, c_rate, c_charge):
    p = _NMC
    t, s = m["temp_k"], m["soc"]
    b1t = _arrhenius(t, p["b1t_Ea"]) * (p["b1t_0"] + p["b1t_1"] * s + p["b1t_2"] * s**2
                                        + p["b1t_3"] * s**3 + p["b1t_4"] * s * t
                                        + p["b1t_5"] * np.maximum(0.0, t - 328.15))
    stress = np.sqrt(dod * np.where(c_charge > 0.0, c_charge, c_rate))
    b1n = (np.maximum(0.0, p["b1N_0"] * _arrhenius(t, p["b1N_Ea_1"]) * stress
                      * (1.0 + p["b1N_1"] * s) + p["b1N_2"])
           + p["b1N_3"] * _arrhenius(t, p["b1N_Ea_2"]) * dod**6)
    # the polynomial turns negative below ~2 % SOC; no capacity is regained there
    b1t = np.maximum(b1t, 0.0)
    return b1t, b1t * b1n * p["b1N_4"]


CELL_MODELS = {
    "lfp": CellAgeingModel(
        "lfp", "Lfp_Gr_250AhPrismatic", "LFP-graphite, 250 Ah prismatic (stationary storage)",
        "Gasper et al., J. Energy Storage 73 (2023) 109042, doi:10.1016/j.est.2023.109042",
        0.526, 0.828, (10.0, 45.0), (0.8, 1.0), _lfp_block_means, _lfp_rates),
    "nmc": CellAgeingModel(
        "nmc", "Nmc622_Gr_DENSO50Ah_Battery", "NMC622-graphite, 50 Ah (DENSO)",
        "Smith et al., J. Electrochem. Soc. 168 (2021) 100530, doi:10.1149/1945-7111/ac2ebd",
        0.5, 0.5, (10.0, 60.0), (0.1, 1.0), _nmc_block_means, _nmc_rates),
}

#: relative capacity at which the projection stops (``years_to_80_percent``)
END_OF_LIFE_CAPACITY = 0.8

#: rates are recomputed whenever the capacity has fallen this much since (the DOD grows as 1/q)
RATE_REFRESH_FADE = 0.005


def _segments(time_s, soc, temperature_c, max_segment_s, max_segment_efc, block_s):
    duration = time_s[-1] - time_s[0]
    efc = half_variation(soc)
    max_segments = int(duration / max_segment_s + efc / max_segment_efc) + 3
    max_blocks = int(duration / block_s) + max_segments + 3
    names = ("start", "end", "dt_s", "efc", "dod", "c_rate", "c_charge",
             "blk_segment", "blk_dt_s", "blk_soc", "blk_temp_c")
    out = segment_scan(time_s, soc, temperature_c, max_segment_s, max_segment_efc, block_s,
                       max_segments, max_blocks)
    return dict(zip(names, out))


def capacity_fade(time_s, soc, temperature_c=25.0, *, chemistry: str = "lfp",
                  max_years: float = 100.0,
                  max_segment_s: float = SECONDS_PER_DAY, max_segment_efc: float = 1.0,
                  block_s: float = 60.0) -> dict[str, np.ndarray]:
    """Capacity fade over the period and projected years to 80 % of the initial capacity.

    Model: NREL BLAST-Lite's cell models, ``chemistry`` "lfp" (``Lfp_Gr_250AhPrismatic``) or
    "nmc" (``Nmc622_Gr_DENSO50Ah_Battery``), see :data:`CELL_MODELS`: relative capacity
    q = 1 − q_cal − q_cyc with q_cal = k_cal·t_days^p_cal and q_cyc = k_cyc·EFC^p_cyc, the
    rates depending on temperature, SOC (through the anode potential) and, per segment, depth
    of discharge and C-rate. As BLAST-Lite, the trajectory is cut into segments of at most
    ``max_segment_efc`` equivalent full cycles (ending at a SOC reversal) or ``max_segment_s``;
    EFC, DOD and C-rates are taken from every sample, the temperature/SOC rate laws from
    ``block_s`` time-weighted means (a 60 s block spans < 2 % of SOC even at 1C, and the laws
    are smooth: within 1e-5 of per-sample evaluation, tested); each segment advances both
    losses by the equivalent-time rule loss ← k (x_eq + Δx)^p, x_eq = (loss/k)^(1/p), exact
    for constant stressors.

    Projection: the period's segments are repeated, as BLAST-Lite repeats its input, with the
    same power flows: EFC and C-rates per repetition stay as measured (nominal capacity), the
    DOD grows as 1/q (the same MWh swing on a faded cell, BLAST-Lite's
    ``is_conserve_energy_throughput``); rates are refreshed every ``RATE_REFRESH_FADE`` of
    fade. ``years_to_80_percent`` (Julian years from the start of the period) is ``inf`` if
    the capacity stays above :data:`END_OF_LIFE_CAPACITY` for ``max_years``.

    ``soc`` [fraction of the beginning-of-life capacity] is ``(n,)`` or ``(variants, n)``;
    ``temperature_c`` a constant or one cell temperature per sample [°C]; ``time_s`` [s] is the
    ageing clock (:func:`battery_summary` passes the held time, so that gaps are left out).

    Returns per variant: ``capacity_fade_fraction`` (1 − q at the end of the period),
    ``calendar_fade_fraction``, ``cycle_fade_fraction``, ``years_to_80_percent``,
    ``segments``, ``mean_dod`` and ``mean_c_rate_per_h`` (time-weighted over segments).

    Why re-implemented: ``blast-lite`` 1.1.1 requires numpy < 2 (its models call ``np.trapz``,
    removed in numpy 2) and, through ``nrel-rex``, dask < 2025 and pandas < 3, which the rest
    of dcffr cannot run on; its Python loops take about a minute and 2 GB for one year at 1 s
    and one cell. tests/test_battery.py compares this implementation with the package.
    Limits: the models were fitted on full-depth cycling (LFP: DOD 0.8–1, 10–45 °C; NMC:
    DOD 0.1–1, 10–60 °C, 1C): FFR micro-cycles are an extrapolation; BLAST-Lite's authors
    expect packs to last 20–30 % less than their cells.
    """
    model = CELL_MODELS.get(chemistry)
    if model is None:
        raise ScenarioError(f"chemistry = {chemistry!r}: valid values are "
                            + ", ".join(repr(k) for k in CELL_MODELS))
    t = _time(time_s)
    s = _soc(soc, t.size)
    temp = _series("temperature_c", np.atleast_1d(temperature_c), ndim_max=1)
    if temp.size not in (1, t.size):
        raise ScenarioError(f"temperature_c: {temp.size} values, expected 1 or {t.size}")
    if temp.min() < -40.0 or temp.max() > 80.0:
        raise ScenarioError(f"temperature_c from {temp.min()!r} to {temp.max()!r} °C is outside "
                            "the valid range [-40, 80]")
    for name, value, low, high in (("max_years", max_years, 0.0, 1e4),
                                   ("max_segment_s", max_segment_s, 0.0, math.inf),
                                   ("max_segment_efc", max_segment_efc, 0.0, math.inf),
                                   ("block_s", block_s, 0.0, math.inf)):
        _per_variant(name, value, 1, low, high, low_open=True)

    names = ("capacity_fade_fraction", "calendar_fade_fraction", "cycle_fade_fraction",
             "years_to_80_percent", "segments", "mean_dod", "mean_c_rate_per_h")
    out = {k: np.zeros(s.shape[0]) for k in names}
    for v, row in enumerate(s):
        seg = _segments(t, np.ascontiguousarray(row), temp, float(max_segment_s),
                        float(max_segment_efc), float(block_s))
        nseg = seg["dt_s"].size
        means = model.block_means(seg["blk_temp_c"] + 273.15, seg["blk_soc"], seg["blk_dt_s"],
                                  seg["blk_segment"], nseg)
        cal_x = seg["dt_s"] / SECONDS_PER_DAY

        def rates(q):
            k_cal, k_cyc = model.rates(means, np.minimum(seg["dod"] / q, 1.0),
                                       seg["c_rate"], seg["c_charge"])
            return (np.broadcast_to(k_cal, (nseg,)).astype(float),
                    np.broadcast_to(k_cyc, (nseg,)).astype(float))

        def run(q_eol, steps):
            loss = [0.0, 0.0]
            elapsed, segment, t_eol = 0.0, 0, -1.0
            while steps > 0 and t_eol < 0:
                q = 1.0 - loss[0] - loss[1]
                k_cal, k_cyc = rates(q)
                loss[0], loss[1], elapsed, segment, steps, t_eol = advance_fade(
                    loss[0], loss[1], elapsed, segment, seg["dt_s"], cal_x, seg["efc"],
                    k_cal, k_cyc, model.calendar_exponent, model.cycle_exponent, q_eol,
                    q - RATE_REFRESH_FADE, steps)
            return loss, t_eol

        (loss_cal, loss_cyc), _ = run(-math.inf, nseg)
        period_s = t[-1] - t[0]
        repeats = int(math.ceil(max_years * SECONDS_PER_YEAR / period_s))
        _, t_eol = run(END_OF_LIFE_CAPACITY, repeats * nseg)
        out["capacity_fade_fraction"][v] = loss_cal + loss_cyc
        out["calendar_fade_fraction"][v] = loss_cal
        out["cycle_fade_fraction"][v] = loss_cyc
        out["years_to_80_percent"][v] = t_eol / SECONDS_PER_YEAR if t_eol >= 0 else math.inf
        out["segments"][v] = nseg
        out["mean_dod"][v] = np.average(seg["dod"], weights=seg["dt_s"])
        out["mean_c_rate_per_h"][v] = np.average(seg["c_rate"], weights=seg["dt_s"])
    return out


# ---------------------------------------------------------------------------------------------
# summary

def battery_summary(time_s, ups_power_mw, soc, ups: UpsParams | Sequence[UpsParams], *,
                    requested_ups_mw=None, interval_s=None, temperature_c=25.0,
                    chemistry: str = "lfp", dod_bin_edges: Sequence[float] = DOD_BIN_EDGES
                    ) -> list[dict]:
    """Every battery figure of a replayed period, one flat dict per variant.

    ``ups`` is one :class:`UpsParams` for all variants or one per variant; ``interval_s``
    defaults to :func:`hold_intervals_s` of ``time_s``; the ageing clock is the held time
    (gaps, held 0 s, are left out). Keys carry their unit: the entries of
    :func:`energy_throughput` and :func:`capacity_fade`, ``soc_min``/``soc_max`` (extremes of
    the trajectory), ``soc_floor``, ``rainflow_dod_bin_edges`` and ``rainflow_cycle_counts``
    (:func:`dod_histogram`), ``rainflow_cycles`` (their sum) and ``chemistry``.
    ``years_to_80_percent`` is None beyond the projection horizon.
    """
    t = _time(time_s)
    s = _soc(soc, t.size)
    p = _batch("ups_power_mw", ups_power_mw, t.size)
    variants = max(s.shape[0], p.shape[0])
    upss = [ups] * variants if isinstance(ups, UpsParams) else list(ups)
    if len(upss) != variants:
        raise ScenarioError(f"ups: {len(upss)} UpsParams for {variants} variants")
    dt = hold_intervals_s(t) if interval_s is None else _series("interval_s", interval_s, 1)
    if dt.shape != t.shape:
        raise ScenarioError(f"interval_s: {dt.size} values, expected {t.size} (one per sample)")
    floor = np.array([u.soc_floor() for u in upss])
    energy = energy_throughput(
        p, dt, s, energy_mwh=[u.energy_mwh for u in upss], soc_max=[u.soc_max for u in upss],
        soc_floor=floor, eta_discharge=[u.eta_discharge for u in upss],
        eta_charge=[u.eta_charge for u in upss], requested_ups_mw=requested_ups_mw)
    s = np.broadcast_to(s, (variants, t.size))
    clock_s = np.concatenate(([0.0], np.cumsum(dt[:-1])))     # held time: gaps left out
    fade = capacity_fade(clock_s, s, temperature_c, chemistry=chemistry)
    hist = dod_histogram(s, dod_bin_edges)
    rows = []
    for v in range(variants):
        row = {k: float(a[v]) for k, a in energy.items()}
        row.update(soc_min=float(s[v].min()), soc_max=float(s[v].max()), soc_floor=float(floor[v]))
        row.update({k: float(a[v]) for k, a in fade.items()})
        if math.isinf(row["years_to_80_percent"]):
            row["years_to_80_percent"] = None
        row["segments"] = int(row["segments"])
        row.update(rainflow_dod_bin_edges=[float(x) for x in dod_bin_edges],
                   rainflow_cycle_counts=[float(x) for x in hist[v]],
                   rainflow_cycles=float(hist[v].sum()), chemistry=chemistry)
        rows.append(row)
    return rows
