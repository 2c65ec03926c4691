"""UPS battery over a replayed period: energy throughput, cycling and capacity fade.

Functions on a sampled trajectory and :class:`BatteryTally`, which streams one chunk by chunk
(what the replay uses); SI units (MW, MWh, s, °C), batched over site variants: ``soc`` and
``ups_power_mw`` are ``(n,)`` or ``(variants, n)``; per-variant parameters are scalars or
``(variants,)``. Sign convention as the simulator: UPS power at the grid terminals,
positive = discharge.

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

from ..kernels.battery import (BLK_DT, BLK_PER_SAMPLE, BLK_SEG, BLK_SOC, BLK_TEMP, N_STATE,
                               SEG_CCHG, SEG_CRATE, SEG_DOD, SEG_DT, SEG_EFC, SEG_PER_SAMPLE,
                               ST_RF_TOP, ST_SAMPLES, ST_SEG_STEPS, STACK_PER_SAMPLE,
                               advance_fade, close_block, close_segment, cycling_scan,
                               rainflow_finish, rainflow_turning_cycles, reversal_indices,
                               throughput_scan)
from ..kernels.threads import pool
from ..models.datacenter import UpsParams
from ..params import ScenarioError

#: SOC within this of the floor counts as "at the floor" (the BMS clamps onto it exactly)
SOC_FLOOR_TOLERANCE = 1e-9

#: energy requested at the floor and not delivered above this [MWh] (1 Wh: far below any real
#: shortfall, above the rounding of the sums) is a reported failure (``soc_floor_failure``)
SOC_FLOOR_FAILURE_MWH = 1e-6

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
      the floor, ∫ max(max(requested, 0) − max(delivered, 0), 0) dt over that time.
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

    return _energy_figures(*throughput_scan(p, req, s, dt, floor + SOC_FLOOR_TOLERANCE),
                           energy_mwh=e, soc_max=top, soc_floor=floor, eta_discharge=eta_dis,
                           eta_charge=eta_ch)


def _energy_figures(discharged, charged, at_floor_s, short_mwh, *, energy_mwh, soc_max,
                    soc_floor, eta_discharge, eta_charge) -> dict[str, np.ndarray]:
    """The figures of :func:`energy_throughput` from the terminal sums of ``throughput_scan``."""
    cell_discharged = discharged / eta_discharge
    usable = energy_mwh * (soc_max - soc_floor)
    return {
        "energy_discharged_mwh": discharged,
        "energy_charged_mwh": charged,
        "cell_energy_discharged_mwh": cell_discharged,
        "cell_energy_charged_mwh": charged * eta_charge,
        "usable_capacity_mwh": usable,
        "equivalent_full_cycles": cell_discharged / usable,
        "equivalent_full_cycles_nominal": cell_discharged / energy_mwh,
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
    search is a Python loop over every sample (measured ≈ 1.2 µs each: ≈ 40 s for a year at
    1 s); this compiled filter takes well under a second.
    """
    x = np.asarray(soc, dtype=float)
    if x.ndim != 1 or x.size == 0:
        raise ScenarioError(f"soc: expected a non-empty 1-D series, got shape {x.shape}")
    return reversal_indices(x)


def rainflow_cycles(soc) -> np.ndarray:
    """Rainflow cycles of a 1-D SOC series (ASTM E1049-85 §5.4.4), counted on its
    :func:`turning_points` by a compiled port of the ``rainflow`` package's three-point rule
    (:func:`~dcffr.kernels.battery.rainflow_turning_cycles`; the package is the reference in
    the tests: its Python loop took ≈ 4 s per variant-year).

    Returns an ``(m, 5)`` array of (depth of discharge [SOC range], mean SOC, count (1 full,
    0.5 half cycle), start index, end index) with indices into ``soc``.
    """
    x = np.asarray(soc, dtype=float)
    idx = turning_points(x)
    points = np.ascontiguousarray(x[idx])
    if points.size < 2:                          # the package yields nothing for one point
        return np.zeros((0, 5))
    cycles = np.empty((points.size, 5))
    cycles = cycles[:rainflow_turning_cycles(points, cycles)]
    cycles[:, 3:] = idx[cycles[:, 3:].astype(np.int64)]
    return cycles


def _dod_edges(bin_edges) -> np.ndarray:
    edges = np.asarray(bin_edges, dtype=float)
    if edges.ndim != 1 or edges.size < 2 or np.any(np.diff(edges) <= 0):
        raise ScenarioError(f"bin_edges = {list(edges)!r}: expected ≥ 2 increasing values")
    return edges


def dod_histogram(soc, bin_edges: Sequence[float] = DOD_BIN_EDGES) -> np.ndarray:
    """Rainflow cycle counts per depth-of-discharge bin, one row per variant.

    ``bin_edges`` [SOC fraction] are increasing; a cycle of depth d falls in
    ``edges[i] ≤ d < edges[i+1]`` (the last bin includes its right edge; deeper cycles are
    not counted). Half cycles count 0.5. Returns ``(variants, len(bin_edges) − 1)``.
    """
    s = _series("soc", soc)
    s = s[None, :] if s.ndim == 1 else s
    edges = _dod_edges(bin_edges)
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


@dataclass(frozen=True)
class CellAgeingModel:
    """One BLAST-Lite cell model: q = 1 − k_cal·x_cal^p_cal − k_cyc·x_cyc^p_cyc, x_cal = days,
    x_cyc = EFC of the nominal capacity. ``block_terms(temp_k, soc)`` gives the per-block
    ``terms`` whose time averages over a segment the model needs; ``rates(means, dod, c_rate,
    c_charge)`` the segment rates (k_cal, k_cyc) from those averages, recomputed as the
    capacity fades (the DOD grows)."""

    key: str
    blast_class: str
    label: str
    source: str
    calendar_exponent: float
    cycle_exponent: float
    fitted_cycling_temperature_c: tuple[float, float]
    fitted_dod: tuple[float, float]
    terms: tuple[str, ...]
    block_terms: Callable
    rates: Callable


# Lfp_Gr_250AhPrismatic (blast/models/lfp_gr_250AhPrismatic_2019.py, BLAST-Lite 1.1.1)
_LFP = {"p1": 8.37e4, "p2": -5.21e3, "p3": -3.56e3, "p4": 4.38e-8, "p5": 1.55e-8,
        "p6": 1.68e-7, "p7": 2.19e3, "p8": 1.55e5}


def _lfp_block_terms(temp_k, soc):
    p = _LFP
    ua = _anode_potential_v(soc)
    return {"k_cal": abs(p["p1"]) * np.exp(p["p2"] / temp_k) * np.exp(p["p3"] * ua / temp_k),
            "k_cyc_t": np.exp(p["p7"] / temp_k) + np.exp(-p["p8"] / temp_k)}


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


def _nmc_block_terms(temp_k, soc):
    return {"temp_k": temp_k, "soc": soc}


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
        "Gasper et al., J. Energy Storage (2023) 109042, doi:10.1016/j.est.2023.109042",
        0.526, 0.828, (10.0, 45.0), (0.8, 1.0), ("k_cal", "k_cyc_t"), _lfp_block_terms,
        _lfp_rates),
    "nmc": CellAgeingModel(
        "nmc", "Nmc622_Gr_DENSO50Ah_Battery", "NMC622-graphite, 50 Ah (DENSO)",
        "Smith et al., J. Electrochem. Soc. 168 (2021) 100530, doi:10.1149/1945-7111/ac2ebd",
        0.5, 0.5, (10.0, 60.0), (0.1, 1.0), ("temp_k", "soc"), _nmc_block_terms, _nmc_rates),
}

#: relative capacity at which the projection stops (``years_to_80_percent``)
END_OF_LIFE_CAPACITY = 0.8

#: rates are recomputed whenever the capacity has fallen this much since (the DOD grows as 1/q)
RATE_REFRESH_FADE = 0.005


class CyclingStream:
    """Rainflow count and ageing stressors of one SOC trajectory, fed chunk by chunk in one
    compiled pass per chunk (:func:`~dcffr.kernels.battery.cycling_scan`; memory: the
    rainflow residue, the closed segments and one chunk's blocks, not the series' length).

    :meth:`add` takes consecutive chunks of SOC, the held duration of each sample [s] (the
    last one: until the next chunk's first sample, 0 at the end) and the cell temperature
    [°C] (one value, or one per sample); :meth:`histogram` gives :func:`dod_histogram`'s
    counts so far (the same cycles as one pass, tested), :meth:`finish` the per-segment
    stressors and rate-law averages :func:`fade_from_segments` needs. Either may be called
    between chunks.
    """

    def __init__(self, model: CellAgeingModel, max_segment_s: float = SECONDS_PER_DAY,
                 max_segment_efc: float = 1.0, block_s: float = 60.0,
                 bin_edges: Sequence[float] = DOD_BIN_EDGES):
        self.model = model
        self.limits = (float(max_segment_s), float(max_segment_efc), float(block_s))
        self.edges = _dod_edges(bin_edges)
        self.counts = np.zeros(self.edges.size - 1)
        self._state = np.zeros(N_STATE)
        # work buffers, grown when a chunk needs more (the scan says so)
        self._stack = np.empty(256)
        self._seg_out = np.empty((5, 16))
        self._blk_out = np.empty((4, 4096))
        self._segments: list[np.ndarray] = []
        self._means: list[dict] = []
        self._open_sums: dict[str, float] = {}
        self._open_weight = 0.0

    def _reduce_blocks(self, b: int, k: int) -> None:
        """Time-average the model's terms over the first ``b`` blocks of the chunk; close
        segments 0..k-1."""
        blocks = self._blk_out[:, :b]
        seg = blocks[BLK_SEG].astype(np.int64)
        w = blocks[BLK_DT]
        terms = self.model.block_terms(blocks[BLK_TEMP] + 273.15, blocks[BLK_SOC])
        # float64: np.bincount of an empty chunk (no block closed) returns int64 even with
        # weights, and += would then truncate the carried sums
        weight = np.bincount(seg, w, k + 1).astype(np.float64)
        weight[0] += self._open_weight
        sums = {}
        for name, values in terms.items():
            sums[name] = np.bincount(seg, w * values, k + 1).astype(np.float64)
            sums[name][0] += self._open_sums.get(name, 0.0)
        if k:
            held = np.where(weight[:k] > 0, weight[:k], 1.0)
            self._means.append({name: x[:k] / held for name, x in sums.items()})
        self._open_weight = float(weight[k])
        self._open_sums = {name: float(x[k]) for name, x in sums.items()}

    def add(self, soc: np.ndarray, interval_s: np.ndarray, temperature_c: np.ndarray) -> None:
        """One chunk: ``soc`` and ``interval_s`` (n,), ``temperature_c`` (1,) or (n,), checked."""
        max_s, max_efc, block_s = self.limits
        i = k = b = 0
        while True:
            i, k, b = cycling_scan(soc, i, interval_s, temperature_c, self._state, self._stack,
                                   self.edges, self.counts, max_s, max_efc, block_s,
                                   self._seg_out, k, self._blk_out, b)
            if i == soc.size:
                break
            self._grow(k, b)
        self._segments.append(self._seg_out[:, :k].copy())
        self._reduce_blocks(b, k)

    def _grow(self, k: int, b: int) -> None:
        """Double the buffers short of room for one more sample (the first k segment and b
        block columns are kept; the scan compacts the stack to its residue)."""
        if self._seg_out.shape[1] - k < SEG_PER_SAMPLE:
            self._seg_out = np.concatenate((self._seg_out, np.empty_like(self._seg_out)), axis=1)
        if self._blk_out.shape[1] - b < BLK_PER_SAMPLE:
            self._blk_out = np.concatenate((self._blk_out, np.empty_like(self._blk_out)), axis=1)
        if self._stack.size - self._state[ST_RF_TOP] < STACK_PER_SAMPLE:
            self._stack = np.concatenate((self._stack, np.empty_like(self._stack)))

    def histogram(self) -> np.ndarray:
        """Rainflow cycle counts per bin so far, the residue closed as half cycles."""
        counts = self.counts.copy()
        rainflow_finish(self._state, self._stack, self.edges, counts)
        return counts

    def finish(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Stressors so far with the open segment closed (the stream may go on):
        ``(5, segments)`` with rows SEG_DT/EFC/DOD/CRATE/CCHG, and the rate-law averages."""
        if self._state[ST_SAMPLES] == 0:
            raise ScenarioError("capacity fade: no samples were added")
        segments, means = list(self._segments), list(self._means)
        if self._state[ST_SEG_STEPS] > 0:
            state = self._state.copy()
            blk_out = np.zeros((4, 1))
            seg_out = np.zeros((5, 1))
            b = close_block(state, blk_out, 0, 0)
            close_segment(state, seg_out, 0)
            segments.append(seg_out)
            w = self._open_weight + blk_out[BLK_DT, :b].sum()
            terms = self.model.block_terms(blk_out[BLK_TEMP, :b] + 273.15, blk_out[BLK_SOC, :b])
            means.append({name: np.array([(self._open_sums.get(name, 0.0)
                                           + (blk_out[BLK_DT, :b] * terms[name]).sum())
                                          / (w if w > 0 else 1.0)])
                          for name in self.model.terms})
        return (np.concatenate(segments, axis=1),
                {name: np.concatenate([m[name] for m in means] or [np.zeros(0)])
                 for name in self.model.terms})


def fade_from_segments(model: CellAgeingModel, segments: np.ndarray, means: dict,
                       max_years: float = 100.0) -> dict[str, float]:
    """Fade over the segments once, and the projection to 80 % (see :func:`capacity_fade`)."""
    dt_s = segments[SEG_DT]
    nseg = dt_s.size
    period_s = float(dt_s.sum())
    if period_s <= 0:
        raise ScenarioError("capacity fade: the period holds no time (all intervals 0 s)")
    cal_x = dt_s / SECONDS_PER_DAY

    def rates(q):
        k_cal, k_cyc = model.rates(means, np.minimum(segments[SEG_DOD] / q, 1.0),
                                   segments[SEG_CRATE], segments[SEG_CCHG])
        return (np.broadcast_to(k_cal, (nseg,)).astype(float),
                np.broadcast_to(k_cyc, (nseg,)).astype(float))

    def run(q_eol, steps, stop_s=math.inf):
        loss_cal, loss_cyc, elapsed, segment, t_eol = 0.0, 0.0, 0.0, 0, -1.0
        while steps > 0 and t_eol < 0 and elapsed < stop_s:
            q = 1.0 - loss_cal - loss_cyc
            k_cal, k_cyc = rates(q)
            loss_cal, loss_cyc, elapsed, segment, steps, t_eol = advance_fade(
                loss_cal, loss_cyc, elapsed, segment, dt_s, cal_x, segments[SEG_EFC],
                k_cal, k_cyc, model.calendar_exponent, model.cycle_exponent, q_eol,
                q - RATE_REFRESH_FADE, steps, stop_s)
        return loss_cal, loss_cyc, t_eol

    loss_cal, loss_cyc, _ = run(-math.inf, nseg)
    year_cal, year_cyc, t_eol = run(END_OF_LIFE_CAPACITY,
                                    (int(SECONDS_PER_YEAR // period_s) + 2) * nseg,
                                    SECONDS_PER_YEAR)
    if t_eol >= 0:
        # end of life within the first year: the cell's life (to 80 %) is used up
        # SECONDS_PER_YEAR / t_eol times a year
        per_year = (1.0 - END_OF_LIFE_CAPACITY) * SECONDS_PER_YEAR / t_eol
    else:
        per_year = year_cal + year_cyc
        repeats = int(math.ceil(max_years * SECONDS_PER_YEAR / period_s))
        _, _, t_eol = run(END_OF_LIFE_CAPACITY, repeats * nseg)
    return {"capacity_fade_fraction": loss_cal + loss_cyc,
            "calendar_fade_fraction": loss_cal,
            "cycle_fade_fraction": loss_cyc,
            "fade_fraction_per_year": per_year,
            "years_to_80_percent": t_eol / SECONDS_PER_YEAR if t_eol >= 0 else math.inf,
            "segments": nseg,
            "mean_dod": float(np.average(segments[SEG_DOD], weights=dt_s)),
            "mean_c_rate_per_h": float(np.average(segments[SEG_CRATE], weights=dt_s))}


def _cell_model(chemistry: str) -> CellAgeingModel:
    model = CELL_MODELS.get(chemistry)
    if model is None:
        raise ScenarioError(f"chemistry = {chemistry!r}: valid values are "
                            + ", ".join(repr(k) for k in CELL_MODELS))
    return model


def _temperature(temperature_c, n: int) -> np.ndarray:
    temp = _series("temperature_c", np.atleast_1d(temperature_c), ndim_max=1)
    if temp.size not in (1, n):
        raise ScenarioError(f"temperature_c: {temp.size} values, expected 1 or {n}")
    if temp.min() < -40.0 or temp.max() > 80.0:
        raise ScenarioError(f"temperature_c from {temp.min()!r} to {temp.max()!r} °C is outside "
                            "the valid range [-40, 80]")
    return temp


def capacity_fade(time_s, soc, temperature_c=25.0, *, chemistry: str = "lfp",
                  max_years: float = 100.0, max_segment_s: float = SECONDS_PER_DAY,
                  max_segment_efc: float = 1.0, block_s: float = 60.0) -> dict[str, np.ndarray]:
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
    ageing clock. For a trace streamed in chunks use :class:`CyclingStream` (as
    :class:`BatteryTally` does, on the held time: gaps are left out).

    Returns per variant: ``capacity_fade_fraction`` (1 − q at the end of the period),
    ``calendar_fade_fraction``, ``cycle_fade_fraction``, ``fade_fraction_per_year`` (1 − q
    after the first year of the projection, the period repeated, or within its first year for
    a period of a year or longer; if q reaches 80 % within that year, 0.2 × year ÷ time to
    80 %: the cell's life used up per year), ``years_to_80_percent``,
    ``segments``, ``mean_dod`` and ``mean_c_rate_per_h`` (time-weighted over segments).

    Why re-implemented: ``blast-lite`` 1.1.1 requires numpy < 2 (its models call ``np.trapz``,
    removed in numpy 2) and, through ``nrel-rex``, dask < 2025 and pandas < 3, which the rest
    of dcffr cannot run on; its Python loops take about a minute and 2 GB for one year at 1 s
    and one cell. tests/test_battery.py compares this implementation with the package.
    Limits: the models were fitted on full-depth cycling (LFP: DOD 0.8–1, 10–45 °C; NMC:
    DOD 0.1–1, 10–60 °C, 1C): FFR micro-cycles are an extrapolation; BLAST-Lite's authors
    expect packs to last 20–30 % less than their cells.
    """
    model = _cell_model(chemistry)
    dt = hold_intervals_s(time_s)
    s = _soc(soc, dt.size)
    temp = _temperature(temperature_c, dt.size)
    for name, value, high in (("max_years", max_years, 1e4),
                              ("max_segment_s", max_segment_s, math.inf),
                              ("max_segment_efc", max_segment_efc, math.inf),
                              ("block_s", block_s, math.inf)):
        _per_variant(name, value, 1, 0.0, high, low_open=True)
    rows = []
    for row in s:
        stream = CyclingStream(model, max_segment_s, max_segment_efc, block_s)
        stream.add(np.ascontiguousarray(row), dt, temp)
        rows.append(fade_from_segments(model, *stream.finish(), max_years=max_years))
    return {k: np.array([r[k] for r in rows], dtype=float) for k in rows[0]}


# ---------------------------------------------------------------------------------------------
# summary


class BatteryTally:
    """Every battery figure of a replay, fed chunk by chunk; memory is bounded by the chunk
    (per variant a few hundred segments and the rainflow residue are kept).

    ``ups`` is one :class:`UpsParams` per variant (or one for ``variants`` copies);
    :meth:`add` takes consecutive chunks, :meth:`summary` returns one flat dict per variant.
    """

    def __init__(self, ups: UpsParams | Sequence[UpsParams], variants: int = 1, *,
                 chemistry: str = "lfp", dod_bin_edges: Sequence[float] = DOD_BIN_EDGES):
        self.ups = [ups] * variants if isinstance(ups, UpsParams) else list(ups)
        self.variants = len(self.ups)
        self.chemistry = chemistry
        self.model = _cell_model(chemistry)
        self.dod_bin_edges = [float(x) for x in dod_bin_edges]
        self.floor = np.array([u.soc_floor() for u in self.ups])
        #: terminal energy sums (throughput_scan's rows) and SOC min / max, per variant
        self.energy = np.zeros((4, self.variants))
        self.soc_range = np.array([[np.inf] * self.variants, [-np.inf] * self.variants])
        self._cycling = [CyclingStream(self.model, bin_edges=self.dod_bin_edges)
                         for _ in range(self.variants)]

    def add(self, ups_power_mw, soc, interval_s, *, requested_ups_mw=None,
            temperature_c=25.0) -> None:
        """One chunk: delivered UPS power [MW, + = discharge], SOC, held duration of each
        sample [s] (the last: until the next chunk; gaps 0), optionally the requested power
        [MW] and the cell temperature [°C] (a constant or one per sample)."""
        dt = _series("interval_s", interval_s, ndim_max=1)
        if np.any(dt < 0):
            raise ScenarioError("interval_s: negative hold intervals (valid: ≥ 0 s)")
        n = dt.size
        p = _batch("ups_power_mw", ups_power_mw, n)
        s = _soc(soc, n)
        req = p if requested_ups_mw is None else _batch("requested_ups_mw", requested_ups_mw, n)
        for name, a in (("ups_power_mw", p), ("soc", s), ("requested_ups_mw", req)):
            if a.shape[0] not in (1, self.variants):
                raise ScenarioError(f"{name} has {a.shape[0]} variants, expected "
                                    f"{self.variants} (or 1)")
        temp = _temperature(temperature_c, n)
        self.energy += throughput_scan(p, req, s, dt, self.floor + SOC_FLOOR_TOLERANCE)
        s = np.broadcast_to(s, (self.variants, n))
        self.soc_range[0] = np.minimum(self.soc_range[0], s.min(axis=1))
        self.soc_range[1] = np.maximum(self.soc_range[1], s.max(axis=1))
        self.add_cycling(s, dt, temp)

    def add_cycling(self, soc: np.ndarray, interval_s: np.ndarray,
                    temperature_c: np.ndarray, variants: range | None = None) -> None:
        """The cycling and ageing part of :meth:`add` alone, on checked input: ``soc``
        (variants, n), ``interval_s`` (n,), ``temperature_c`` (1,) or (n,). ``variants``: only
        these, one after the other on the calling thread (default: all, side by side on the
        cores). The replay folds the energy sums and the SOC range into :attr:`energy` and
        :attr:`soc_range` in its own single pass over the record
        (:func:`dcffr.kernels.replay_stats.fold_chunk`)."""
        def one(v):
            self._cycling[v].add(np.ascontiguousarray(soc[v]), interval_s, temperature_c)
        if variants is not None:
            for v in variants:
                one(v)
        # several variants side by side on the cores (their compiled scans release the GIL)
        elif self.variants == 1:
            one(0)
        else:
            list(pool().map(one, range(self.variants)))

    def summary(self) -> list[dict]:
        """One flat dict per variant, keys with their unit: the entries of
        :func:`energy_throughput` and :func:`capacity_fade`, ``soc_min``/``soc_max`` (extremes
        of the trajectory), ``soc_floor``, ``rainflow_dod_bin_edges``,
        ``rainflow_cycle_counts`` (:func:`dod_histogram`), ``rainflow_cycles`` (their sum)
        ``chemistry`` and ``soc_floor_failure``: the energy management ran the battery onto
        its floor while energy was requested (``energy_not_delivered_at_floor_mwh`` >
        :data:`SOC_FLOOR_FAILURE_MWH`; time at the floor with nothing requested is none).
        ``years_to_80_percent`` is None beyond the projection horizon."""
        u = self.ups
        energy = _energy_figures(*self.energy, energy_mwh=np.array([x.energy_mwh for x in u]),
                                 soc_max=np.array([x.soc_max for x in u]), soc_floor=self.floor,
                                 eta_discharge=np.array([x.eta_discharge for x in u]),
                                 eta_charge=np.array([x.eta_charge for x in u]))
        rows = []
        for v in range(self.variants):
            row = {k: float(a[v]) for k, a in energy.items()}
            row.update(soc_min=float(self.soc_range[0, v]), soc_max=float(self.soc_range[1, v]),
                       soc_floor=float(self.floor[v]),
                       soc_floor_failure=bool(row["energy_not_delivered_at_floor_mwh"]
                                              > SOC_FLOOR_FAILURE_MWH))
            row.update(fade_from_segments(self.model, *self._cycling[v].finish()))
            if math.isinf(row["years_to_80_percent"]):
                row["years_to_80_percent"] = None
            counts = self._cycling[v].histogram()
            row.update(rainflow_dod_bin_edges=self.dod_bin_edges,
                       rainflow_cycle_counts=[float(x) for x in counts],
                       rainflow_cycles=float(counts.sum()), chemistry=self.chemistry)
            rows.append(row)
        return rows


def battery_summary(time_s, ups_power_mw, soc, ups: UpsParams | Sequence[UpsParams], *,
                    requested_ups_mw=None, interval_s=None, temperature_c=25.0,
                    chemistry: str = "lfp", dod_bin_edges: Sequence[float] = DOD_BIN_EDGES
                    ) -> list[dict]:
    """:class:`BatteryTally` of a whole trajectory in one chunk, one flat dict per variant.

    ``interval_s`` defaults to :func:`hold_intervals_s` of ``time_s``; the ageing clock is the
    held time (gaps, held 0 s, are left out).
    """
    t = _time(time_s)
    dt = hold_intervals_s(t) if interval_s is None else _series("interval_s", interval_s, 1)
    if dt.shape != t.shape:
        raise ScenarioError(f"interval_s: {dt.size} values, expected {t.size} (one per sample)")
    variants = max(np.shape(soc)[0] if np.ndim(soc) == 2 else 1,
                   np.shape(ups_power_mw)[0] if np.ndim(ups_power_mw) == 2 else 1)
    tally = BatteryTally(ups, variants, chemistry=chemistry, dod_bin_edges=dod_bin_edges)
    tally.add(ups_power_mw, soc, dt, requested_ups_mw=requested_ups_mw,
              temperature_c=temperature_c)
    return tally.summary()
