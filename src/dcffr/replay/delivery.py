"""Service delivery of a replayed product site, streamed chunk by chunk (docs/replay.md,
"Service delivery"); the passes are compiled (:mod:`dcffr.kernels.delivery`).

The required power is the product library's (:func:`dcffr.products.required_power_mw`): the
static curve (a step product: its latched activation) passed through the least compliant
timing envelope, kept where it agrees in sign with the curve. Streamed, it needs two carried
states: the envelope is a convolution whose support is the full-activation time, so each
chunk is prefixed with that much of the previous one (exact); and a step product's latch
(the open activation, the time it is armed again, whether the frequency was beyond the
trigger at the last sample) is carried across chunks, restating the library's rule
(``products.response._latched_step``) one chunk at a time. Tested equal to the library on
whole records (``tests/test_replay_delivery.py``) and, figure by figure, to the numpy code it
replaced for any chunking (``tests/test_replay_delivery_chunks.py``).

Delivered power is the site's support, nominal draw minus present draw (``power_mw − P_dc``,
+ = less draw), read at the product's monitoring instants (zero-order hold).
"""

from __future__ import annotations

import math
import tempfile

import numpy as np
import pandas as pd

from ..kernels.delivery import (LATCH_ONSETS, N_PAR, N_STATE, N_STEP, PAR_BACKLOG_TAPER,
                                PAR_CURTAILABLE, PAR_ENERGY, PAR_ETA_CH, PAR_ETA_DIS, PAR_EXPORT,
                                PAR_E_HIGH, PAR_E_LOW, PAR_FAST_HI, PAR_FAST_LO, PAR_FLOOR_MW,
                                PAR_INTERVAL, PAR_MW_HIGH, PAR_MW_LOW, PAR_OK_HI, PAR_OK_LO,
                                PAR_POWER, PAR_RESUME_MW, PAR_SOC_FLOOR, PAR_SOC_MAX,
                                PAR_SOC_TAPER, PAR_TOLERANCE, PAR_UPS_CH_MAX, PAR_UPS_MAX,
                                RUN_DURATION, RUN_START, RUN_WORST, STEP_HOLD_S, STEP_IS,
                                STEP_RATE, STEP_REARM_S, STEP_SIGN, ST_AVAILABLE_S,
                                ST_DELIVERED_MWH, ST_FAILURES, ST_NEXT, ST_OK_S, ST_OPEN,
                                ST_OPEN_DURATION, ST_OPEN_START, ST_OPEN_WORST, ST_REQUIRED_MWH,
                                ST_REQUIRED_S, ST_WORST, ST_WORST_T, active_samples,
                                requirement_chunk, score_lanes)
from ..products import curve_array, required_energy_mwh
from ..products.response import step_response_points
from ..products.scoring import SCORE_FLOOR_FRACTION
from ..kernels.threads import pool

#: failures listed in the summary (each with its time); all are counted, and all are kept in
#: a temporary file for ``delivery_failures.csv`` (:meth:`DeliveryTally.failure_rows`)
MAX_FAILURES_LISTED = 100
#: a kept failure: lane index of the tally, then RUN_START, RUN_DURATION, RUN_WORST (float64)
_KEPT_COLUMNS = 4
#: kept failures read back at once (:meth:`DeliveryTally.failure_rows`)
_KEPT_BLOCK = 1 << 16
#: the worst event's window kept for its plot: samples before and after the worst instant
#: (within the chunk that holds it)
WORST_WINDOW_SAMPLES = (60, 240)
#: lane-samples of a chunk from which its lanes are scored on the thread pool, split in two
POOL_LANE_SAMPLES = 1 << 16


def _first_true(test) -> float:
    """The smallest float64 x with ``test(x)`` for a test that is monotone (False below some x,
    True from it on; inf if never), by bisection over the ordered float64 values."""
    def key(x):                         # float64 -> int, in the order of the floats
        i = int(np.float64(x).view(np.int64))
        return i if i >= 0 else -(i & 0x7FFFFFFFFFFFFFFF)

    def value(k):
        return float(np.int64(k if k >= 0 else (-k) | -0x8000000000000000).view(np.float64))

    lo, hi = key(-math.inf), key(math.inf)
    if test(value(lo)):
        return -math.inf
    if not test(value(hi)):
        return math.inf
    while hi - lo > 1:                  # test(lo) False, test(hi) True
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if test(value(mid)) else (mid, hi)
    return value(hi)


def availability_bands(p: np.ndarray) -> tuple[float, float, float, float]:
    """SOC bands of a lane's availability test (kernels.delivery._available; ``p``: its PAR_*
    row): (fast_lo, fast_hi, ok_lo, ok_hi). For an SOC in [fast_lo, fast_hi] both SOC tapers
    are 1 and the test depends on the SOC alone (with export allowed or no low-frequency
    service; a charge limit alone covering the high-frequency MW): available iff the SOC is in
    [ok_lo, ok_hi]. Each end is the exact float64 where the kernel's own comparison (monotone
    in the SOC) changes; (inf, -inf, ...) where no band applies."""
    eps = 1e-9
    none = (math.inf, -math.inf, math.inf, -math.inf)
    floor, taper, soc_max = p[PAR_SOC_FLOOR], p[PAR_SOC_TAPER], p[PAR_SOC_MAX]
    fast_lo, fast_hi, ok_lo, ok_hi = -math.inf, math.inf, -math.inf, math.inf
    if p[PAR_MW_LOW] > 0.0:
        if p[PAR_EXPORT] == 0.0:      # the UPS limit depends on the load
            return none
        fast_lo = _first_true(lambda x: x - floor >= taper)
        if not p[PAR_UPS_MAX] * 1.0 + p[PAR_CURTAILABLE] >= p[PAR_MW_LOW] - eps:
            ok_lo = math.inf
        else:
            ok_lo = _first_true(lambda x: (x - floor) * p[PAR_ENERGY] * p[PAR_ETA_DIS]
                                >= p[PAR_E_LOW] - eps)
    if p[PAR_MW_HIGH] > 0.0:
        if not -(-p[PAR_UPS_CH_MAX] * 1.0) >= p[PAR_MW_HIGH] - eps:
            return none                 # needs the catch-up: depends on the backlog
        fast_hi = float(np.nextafter(_first_true(lambda x: not soc_max - x >= taper), -math.inf))
        ok_hi = float(np.nextafter(_first_true(
            lambda x: not (soc_max - x) * p[PAR_ENERGY] / p[PAR_ETA_CH]
            >= p[PAR_E_HIGH] - eps), -math.inf))
    return fast_lo, fast_hi, ok_lo, ok_hi


class RequirementStream:
    """Required fraction of one product (signed, of the contracted MW, timing included) for a
    recording fed chunk by chunk: ``add(t_s, f_hz)`` returns the chunk's values and counts the
    product's activations (``onsets``)."""

    def __init__(self, product):
        self.product = product
        points = step_response_points(product)
        self.points_s = np.array([p[0] for p in points], dtype=float)
        self.points_fraction = np.array([p[1] for p in points], dtype=float)
        self.memory_s = float(self.points_s.max())
        self.curve = curve_array(product)
        tim, en = product.timing, product.energy
        hold_s = tim.full_activation_s + en.sustain_s
        rate = tim.ramp_down_max_fraction_per_s
        rearm_s = hold_s + (0.0 if rate is None else 1.0 / rate) + (tim.reactivation_s or 0.0)
        self.step = np.zeros(N_STEP)
        self.step[[STEP_IS, STEP_HOLD_S, STEP_RATE, STEP_REARM_S, STEP_SIGN]] = (
            1.0 if product.response.shape == "step" else 0.0, hold_s,
            math.nan if rate is None else rate, rearm_s, product.sign())
        self.latch = np.array([0.0, -math.inf, -math.inf, 0.0])
        self.t_prev = np.empty(0)
        self.r_prev = np.empty(0)

    @property
    def onsets(self) -> int:
        return int(self.latch[LATCH_ONSETS])

    def add(self, t: np.ndarray, f: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """The chunk's required fraction (into ``out`` if given)."""
        t = np.ascontiguousarray(t, dtype=float)
        out = np.empty(t.size) if out is None else out
        if t.size:
            self.t_prev, self.r_prev = requirement_chunk(
                t, np.ascontiguousarray(f, dtype=float), float(self.product.f_nominal_hz),
                self.curve, self.step, self.points_s, self.points_fraction, self.memory_s,
                self.t_prev, self.r_prev, self.latch, out)
        return out


class DeliveryTally:
    """Delivery statistics of the lanes with contracted services, chunk by chunk.

    ``lanes``: per lane its DataCenter; lanes without services are skipped. All lanes read the
    same recording, so each distinct product's requirement is computed once per chunk.
    """

    def __init__(self, datacenters, sampling_interval_s: float):
        self.dcs = list(datacenters)
        self.streams: dict[str, RequirementStream] = {}
        self.lanes = [b for b, d in enumerate(self.dcs) if d.control.service]
        for b in self.lanes:
            for s in self.dcs[b].control.service:
                self.streams.setdefault(s.spec.id, RequirementStream(s.spec))
        product_row = {pid: k for k, pid in enumerate(self.streams)}
        n = len(self.lanes)
        width = max((len(self.dcs[b].control.service) for b in self.lanes), default=1)
        self.rows = np.array(self.lanes, dtype=np.int64)
        self.par = np.zeros((n, N_PAR))
        self.svc_row = np.full((n, width), -1, dtype=np.int64)
        self.svc_mw = np.zeros((n, width))
        self.state = np.zeros((n, N_STATE))
        self.state[:, [ST_NEXT, ST_WORST, ST_WORST_T]] = math.nan, math.inf, math.nan
        self.listed: list[list[dict]] = [[] for _ in self.lanes]
        self._kept = None              # every failure run: a temporary file (_KEPT_COLUMNS)
        self.revenue: list[dict | None] = [None] * n
        self.windows: list[tuple | None] = [None] * n
        for j, b in enumerate(self.lanes):
            d = self.dcs[b]
            services = d.control.service
            intervals = [s.spec.scoring.monitoring_interval_s for s in services
                         if s.spec.scoring.monitoring_interval_s is not None]
            interval = min(intervals) if intervals else None
            # every sample is a monitoring instant unless the monitoring is slower than it
            if interval is not None and interval <= sampling_interval_s * (1 + 1e-9):
                interval = None
            low = [s for s in services if s.spec.direction in ("low", "both")]
            high = [s for s in services if s.spec.direction in ("high", "both")]
            contracted = sum(s.contracted_mw for s in services)
            u = d.ups
            p = self.par[j]
            p[PAR_POWER] = d.power_mw
            p[PAR_INTERVAL] = 0.0 if interval is None else interval
            p[PAR_TOLERANCE] = min(s.spec.scoring.tolerance for s in services)
            p[PAR_FLOOR_MW] = SCORE_FLOOR_FRACTION * contracted
            p[PAR_MW_LOW] = sum(s.contracted_mw for s in low)
            p[PAR_MW_HIGH] = sum(s.contracted_mw for s in high)
            p[PAR_E_LOW] = sum(required_energy_mwh(s.spec, s.contracted_mw) for s in low)
            p[PAR_E_HIGH] = sum(required_energy_mwh(s.spec, s.contracted_mw) for s in high)
            p[PAR_SOC_FLOOR], p[PAR_SOC_TAPER], p[PAR_SOC_MAX] = (
                u.soc_floor(), u.soc_taper, u.soc_max)
            p[PAR_UPS_MAX], p[PAR_EXPORT] = d.ups_power_max_mw(), float(u.allow_export)
            p[PAR_UPS_CH_MAX] = d.ups_charge_max_mw()
            p[PAR_RESUME_MW] = min(d.it_peak_mw() - d.it_power_mw(), d.it.catchup_mw)
            p[PAR_BACKLOG_TAPER] = d.it.backlog_taper_mwh
            p[PAR_CURTAILABLE] = d.it_curtailable_mw()
            p[PAR_ENERGY], p[PAR_ETA_DIS], p[PAR_ETA_CH] = (
                u.energy_mwh, u.eta_discharge, u.eta_charge)
            p[[PAR_FAST_LO, PAR_FAST_HI, PAR_OK_LO, PAR_OK_HI]] = availability_bands(p)
            for k, s in enumerate(services):
                self.svc_row[j, k] = product_row[s.spec.id]
                self.svc_mw[j, k] = s.contracted_mw
        self._index = {b: j for j, b in enumerate(self.lanes)}

    def requirement(self, t: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
        """The next chunk's requirement, from the recording alone: sample times [s] and
        frequency [Hz] -> (the required fraction of each product, (products, n), in the order
        of :attr:`streams`; the samples where any is non-zero and their count). Advances the
        products' carried states: call it once per chunk, in order (the replay calls it one
        chunk ahead on its reading thread)."""
        t = np.ascontiguousarray(t, dtype=float)
        frac = np.empty((len(self.streams), t.size))
        for k, s in enumerate(self.streams.values()):
            s.add(t, f, frac[k])
        active = np.empty(t.size, dtype=np.int64)
        return frac, active, active_samples(frac, active)

    def add(self, t: np.ndarray, f: np.ndarray, hold: np.ndarray, p_dc: np.ndarray,
            soc: np.ndarray, load: np.ndarray, backlog: np.ndarray,
            price_per_mw_h: dict | None = None, score_with=None, requirement=None) -> None:
        """One chunk: sample times [s], frequency [Hz], holds [s]; per lane (lanes, n) the site
        draw [MW], SOC, facility load P_it + P_cool [MW] and queued work [MWh]; optionally the
        availability price of each sample [currency per MW per hour] by product id (None: the
        price of every service; :meth:`dcffr.replay.money.Prices.at`). ``score_with``: None,
        or a function called with :func:`~dcffr.kernels.delivery.score_lanes`' arguments after
        the lane range that scores every lane (the replay's tasks, which fill the lanes' rows
        of ``p_dc`` … ``backlog`` first: :func:`dcffr.replay.run.replay`). ``requirement``:
        the chunk's :meth:`requirement` if computed already (else computed here)."""
        n = len(t)
        if not self.lanes or n == 0:
            return
        t = np.ascontiguousarray(t, dtype=float)
        hold = np.ascontiguousarray(hold, dtype=float)
        frac, active, n_active = self.requirement(t, f) if requirement is None else requirement
        keys = [] if price_per_mw_h is None else list(price_per_mw_h)
        price = (np.stack([np.asarray(price_per_mw_h[k], dtype=float) for k in keys])
                 if keys else np.empty((0, n)))
        lanes = len(self.lanes)
        # every run closed in the chunk has a bad instant and, but for the last, an instant
        # after it that is not bad; plus the run carried from the last chunk
        room = np.full(lanes, (n + 1) // 2 + 2, dtype=np.int64)
        runs = np.empty((lanes, room[0], 3))
        n_runs = np.zeros(lanes, dtype=np.int64)
        worst_at = np.full(lanes, -1, dtype=np.int64)
        per_mw = np.zeros((lanes, len(keys)))
        args = (t, hold, frac, active, n_active, self.rows, self.par, self.svc_row, self.svc_mw,
                p_dc, soc, load, backlog, price, self.state, room, runs, n_runs, worst_at, per_mw)
        if score_with is not None:
            score_with(args)
        elif lanes > 1 and lanes * n >= POOL_LANE_SAMPLES:
            half = lanes // 2
            for job in [pool().submit(score_lanes, lo, hi, *args)
                        for lo, hi in ((0, half), (half, lanes))]:
                job.result()
        else:
            score_lanes(0, lanes, *args)
        for j, b in enumerate(self.lanes):
            if n_runs[j]:
                self._keep_runs(j, runs[j, :n_runs[j]])
            if worst_at[j] >= 0:
                self._keep_window(j, b, int(worst_at[j]), t, frac, p_dc)
            if keys:                    # paid for the contracted MW while available
                self._add_revenue(j, b, keys, per_mw[j])

    def _keep_runs(self, j: int, runs: np.ndarray) -> None:
        """Lane j's failure runs (k, 3) closed in time order: the first MAX_FAILURES_LISTED
        listed for the summary, all appended to the temporary file."""
        room = MAX_FAILURES_LISTED - len(self.listed[j])
        self.listed[j].extend(
            dict(start_s=float(r[RUN_START]), duration_s=float(r[RUN_DURATION]),
                 worst_ratio=float(r[RUN_WORST])) for r in runs[:max(room, 0)])
        if self._kept is None:
            self._kept = tempfile.TemporaryFile(prefix="dcffr-failures-")
        rows = np.empty((len(runs), _KEPT_COLUMNS))
        rows[:, 0] = j
        rows[:, 1:] = runs
        rows.tofile(self._kept)

    def failure_rows(self, b: int):
        """Every failure run of lane b in time order, in blocks: arrays (k, 3) of start [s],
        duration [s] and worst ratio (RUN_*), read back from the temporary file (memory: one
        block). Call after :meth:`summary` (which closes the run open at the end)."""
        j = self._index.get(b)
        if j is None or self._kept is None:
            return
        self._kept.flush()
        total = self._kept.seek(0, 2) // (8 * _KEPT_COLUMNS)
        for lo in range(0, total, _KEPT_BLOCK):
            self._kept.seek(8 * _KEPT_COLUMNS * lo)
            block = np.fromfile(self._kept, count=_KEPT_COLUMNS * min(_KEPT_BLOCK, total - lo)
                                ).reshape(-1, _KEPT_COLUMNS)
            mine = block[block[:, 0] == j, 1:]
            if len(mine):
                yield mine

    def _keep_window(self, j, b, k, t, frac, p_dc):
        """The worst event's samples (the frame is built when asked for)."""
        lo = max(k - WORST_WINDOW_SAMPLES[0], 0)
        hi = min(k + WORST_WINDOW_SAMPLES[1], t.size)
        req = 0.0
        for s in range(self.svc_row.shape[1]):
            if self.svc_row[j, s] < 0:
                break
            req = req + self.svc_mw[j, s] * frac[self.svc_row[j, s], lo:hi]
        self.windows[j] = (t[lo:hi].copy(), req, self.par[j, PAR_POWER] - p_dc[b, lo:hi],
                           (1.0 - self.par[j, PAR_TOLERANCE]) * req)

    def _add_revenue(self, j, b, keys, per_mw):
        """Each service's revenue [currency]: its price (its product's column, else the one of
        all services) × its contracted MW, over the time the site is available."""
        revenue = self.revenue[j] = self.revenue[j] or {}
        for s in self.dcs[b].control.service:
            key = keys.index(s.spec.id if s.spec.id in keys else None)
            revenue[s.spec.id] = revenue.get(s.spec.id, 0.0) + float(per_mw[key]) * s.contracted_mw

    def worst_event(self, b: int) -> pd.DataFrame | None:
        """Required and delivered power [MW] around lane b's worst instant (every sample of its
        chunk within WORST_WINDOW_SAMPLES), with the tolerance line; None if nothing scored."""
        j = self._index.get(b)
        if j is None or self.windows[j] is None:
            return None
        t, req, delivered, low = self.windows[j]
        return pd.DataFrame({"time_s": t, "required_mw": req, "delivered_mw": delivered,
                             "envelope_low_mw": low})

    def summary(self, b: int, analysed_s: float) -> dict:
        """Flat summary keys of lane b (empty without contracted services)."""
        j = self._index.get(b)
        if j is None:
            return {}
        d, st, listed = self.dcs[b], self.state[j], self.listed[j]
        if st[ST_OPEN] == 1.0:       # the run open at the end of the record
            st[ST_OPEN] = 0.0
            st[ST_FAILURES] += 1.0
            self._keep_runs(j, st[None, [ST_OPEN_START, ST_OPEN_DURATION, ST_OPEN_WORST]])
        req = float(st[ST_REQUIRED_S])
        ok = float(st[ST_OK_S])
        available = float(st[ST_AVAILABLE_S])
        scored = not math.isnan(st[ST_WORST_T])
        interval = float(self.par[j, PAR_INTERVAL])
        revenue = self.revenue[j]
        return {
            "services": [{"product": s.spec.id, "contracted_mw": s.contracted_mw}
                         for s in d.control.service],
            "contracted_mw": sum(s.contracted_mw for s in d.control.service),
            "delivery_monitoring_interval_s": None if interval == 0.0 else interval,
            "delivery_tolerance": float(self.par[j, PAR_TOLERANCE]),
            "product_activations": int(sum(self.streams[s.spec.id].onsets
                                           for s in d.control.service)),
            "delivery_required_time_s": req,
            "delivery_within_tolerance_time_s": ok,
            "delivery_within_tolerance_share": ok / req if req > 0 else None,
            "delivery_required_energy_mwh": float(st[ST_REQUIRED_MWH]),
            "delivery_delivered_energy_mwh": float(st[ST_DELIVERED_MWH]),
            "delivery_worst_ratio": float(st[ST_WORST]) if scored else None,
            "delivery_worst_time_s": float(st[ST_WORST_T]) if scored else None,
            "delivery_failures": int(st[ST_FAILURES]),
            "delivery_failure_list": listed,
            "availability_time_s": available,
            "availability_share": available / analysed_s if analysed_s > 0 else None,
            **({} if revenue is None else {
                "availability_revenue": float(sum(revenue.values())),
                **{f"availability_revenue_{pid}": v for pid, v in revenue.items()}}),
        }
