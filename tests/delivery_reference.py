"""The replay's delivery scoring as it was in plain numpy (src/dcffr/replay/delivery.py before
it was compiled, commit 18ece58), kept as the test reference of the compiled tally
(tests/test_replay_delivery_chunks.py). One change: a chunk without monitoring instants leaves
an open failure run open (it had closed it, so the runs depended on the chunking).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from dcffr.products import required_energy_mwh, required_fraction
from dcffr.products.response import step_response_points, timing_envelope
from dcffr.products.scoring import SCORE_FLOOR_FRACTION

#: failures listed in the summary (each with its time); all are counted
MAX_FAILURES_LISTED = 100
#: the worst event's window kept for its plot: samples before and after the worst instant
#: (within the chunk that holds it)
WORST_WINDOW_SAMPLES = (60, 240)


class RequirementStream:
    """Required fraction of one product (signed, of the contracted MW, timing included) for a
    recording fed chunk by chunk: ``add(t_s, f_hz)`` returns the chunk's values and counts the
    product's activations (``onsets``)."""

    def __init__(self, product):
        self.product = product
        self.points = step_response_points(product)
        self.memory_s = max(p[0] for p in self.points)
        self.t_prev = np.empty(0)
        self.r_prev = np.empty(0)
        self.step = product.response.shape == "step"
        tim, en = product.timing, product.energy
        self.hold_s = tim.full_activation_s + en.sustain_s
        self.rate = tim.ramp_down_max_fraction_per_s
        self.rearm_s = self.hold_s + (0.0 if self.rate is None else 1.0 / self.rate) + (
            tim.reactivation_s or 0.0)
        self.beyond_prev = False
        self.onset = -math.inf
        self.armed_from = -math.inf
        self.onsets = 0

    def _latched(self, t: np.ndarray, f: np.ndarray) -> np.ndarray:
        """The step product's activation level (signed) on the chunk, latch state carried."""
        beyond = required_fraction(self.product, f - self.product.f_nominal_hz) != 0.0
        prev = np.concatenate(([self.beyond_prev], beyond[:-1]))
        onsets = [self.onset]
        for k in np.flatnonzero(beyond & ~prev):
            if t[k] >= self.armed_from:
                onsets.append(float(t[k]))
                self.armed_from = t[k] + self.rearm_s
                self.onsets += 1
        self.onset = onsets[-1]
        self.beyond_prev = bool(beyond[-1]) if beyond.size else self.beyond_prev
        t_on = np.asarray(onsets)[np.searchsorted(onsets, t, side="right") - 1]
        hold_end = t_on + self.hold_s
        level = np.where(t < hold_end, 1.0, 0.0)
        if self.rate is not None:
            level = np.maximum(level, 1.0 - self.rate * (t - hold_end))
        return self.product.sign() * np.clip(level, 0.0, 1.0) * (t >= t_on)

    def add(self, t: np.ndarray, f: np.ndarray) -> np.ndarray:
        if self.step:
            r = self._latched(t, f)
        else:
            r = required_fraction(self.product, f - self.product.f_nominal_hz)
            on = r != 0.0
            prev = np.concatenate(([self.beyond_prev], on[:-1]))
            self.onsets += int(np.count_nonzero(on & ~prev))
            self.beyond_prev = bool(on[-1]) if on.size else self.beyond_prev
        tt = np.concatenate((self.t_prev, t))
        rr = np.concatenate((self.r_prev, r))
        m = timing_envelope(tt, rr, self.points)[self.t_prev.size:]
        keep = max(int(np.searchsorted(tt, tt[-1] - self.memory_s, side="right")) - 1, 0)
        self.t_prev, self.r_prev = tt[keep:].copy(), rr[keep:].copy()
        return np.where(m * r > 0.0, np.sign(r) * np.minimum(np.abs(m), np.abs(r)), 0.0)


class DeliveryTally:
    """Delivery statistics of the lanes with contracted services, chunk by chunk.

    ``lanes``: per lane its DataCenter; lanes without services are skipped. All lanes read the
    same recording, so each distinct product's requirement is computed once per chunk.
    """

    def __init__(self, datacenters, sampling_interval_s: float):
        self.dcs = list(datacenters)
        self.streams: dict[str, RequirementStream] = {}
        self.lanes = [b for b, d in enumerate(self.dcs) if d.control.service]
        self.state = {}
        for b in self.lanes:
            d = self.dcs[b]
            for s in d.control.service:
                self.streams.setdefault(s.spec.id, RequirementStream(s.spec))
            intervals = [s.spec.scoring.monitoring_interval_s for s in d.control.service
                         if s.spec.scoring.monitoring_interval_s is not None]
            interval = min(intervals) if intervals else None
            # every sample is a monitoring instant unless the monitoring is slower than it
            if interval is not None and interval <= sampling_interval_s * (1 + 1e-9):
                interval = None
            low = [s for s in d.control.service if s.spec.direction in ("low", "both")]
            high = [s for s in d.control.service if s.spec.direction in ("high", "both")]
            self.state[b] = dict(
                interval=interval, next_instant=None,
                tolerance=min(s.spec.scoring.tolerance for s in d.control.service),
                contracted=sum(s.contracted_mw for s in d.control.service),
                mw_low=sum(s.contracted_mw for s in low), mw_high=sum(s.contracted_mw for s in high),
                e_low=sum(required_energy_mwh(s.spec, s.contracted_mw) for s in low),
                e_high=sum(required_energy_mwh(s.spec, s.contracted_mw) for s in high),
                required_s=0.0, ok_s=0.0, required_mwh=0.0, delivered_mwh=0.0,
                worst=math.inf, worst_t=None, available_s=0.0, failures=0, listed=[],
                open_fail=None)

    def add(self, t: np.ndarray, f: np.ndarray, hold: np.ndarray, p_dc: np.ndarray,
            soc: np.ndarray, load: np.ndarray, backlog: np.ndarray,
            price_per_mw_h: dict | None = None) -> None:
        """One chunk: sample times [s], frequency [Hz], holds [s]; per lane (lanes, n) the site
        draw [MW], SOC, facility load P_it + P_cool [MW] and queued work [MWh]; optionally the
        availability price of each sample [currency per MW per hour] by product id (None: the
        price of every service; :meth:`dcffr.replay.money.Prices.at`)."""
        if not self.lanes:
            return
        frac = {pid: s.add(t, f) for pid, s in self.streams.items()}
        for b in self.lanes:
            self._add_lane(b, t, hold, frac, p_dc[b], soc[b], load[b], backlog[b],
                           price_per_mw_h)

    def _add_lane(self, b, t, hold, frac, p_dc, soc, load, backlog, price):
        d, st = self.dcs[b], self.state[b]
        req = sum(s.contracted_mw * frac[s.spec.id] for s in d.control.service)
        delivered = d.power_mw - p_dc
        # monitoring instants: every sample, or the first sample at/after each instant held
        if st["interval"] is None:
            idx, w = np.arange(t.size), hold
        else:
            start = t[0] if st["next_instant"] is None else st["next_instant"]
            inst = start + st["interval"] * np.arange(
                max(int(np.floor((t[-1] + hold[-1] - start) / st["interval"] - 1e-9)) + 1, 0))
            inst = inst[inst < t[-1] + hold[-1]] if hold[-1] > 0 else inst[inst <= t[-1]]
            idx = np.clip(np.searchsorted(t, inst + 1e-9, side="right") - 1, 0, t.size - 1)
            # an instant before the chunk's first sample lies in the gap the last chunk ended on
            w = np.where((hold[idx] > 0.0) & (inst + 1e-9 >= t[0]), st["interval"], 0.0)
            st["next_instant"] = (inst[-1] + st["interval"]) if inst.size else start
        r, dv = req[idx], delivered[idx]
        scored = (np.abs(r) >= SCORE_FLOOR_FRACTION * st["contracted"]) & (w > 0.0)
        ratio = np.where(scored, np.sign(r) * dv / np.where(scored, np.abs(r), 1.0), np.inf)
        ok = scored & (ratio >= 1.0 - st["tolerance"])
        st["required_s"] += float(w[scored].sum())
        st["ok_s"] += float(w[ok].sum())
        st["required_mwh"] += float((np.abs(r) * w)[scored].sum()) / 3600.0
        st["delivered_mwh"] += float((np.sign(r) * dv * w)[scored].sum()) / 3600.0
        if scored.any():
            k = int(np.argmin(ratio))
            if ratio[k] < st["worst"]:
                st["worst"], st["worst_t"] = float(ratio[k]), float(t[idx[k]])
                lo = max(int(idx[k]) - WORST_WINDOW_SAMPLES[0], 0)
                hi = min(int(idx[k]) + WORST_WINDOW_SAMPLES[1], t.size)
                st["worst_event"] = pd.DataFrame({
                    "time_s": t[lo:hi], "required_mw": req[lo:hi],
                    "delivered_mw": delivered[lo:hi],
                    "envelope_low_mw": (1.0 - st["tolerance"]) * req[lo:hi]})
        self._failures(st, t[idx], w, scored & ~ok, ratio)
        available = self._available(d, st, soc, load, backlog)
        st["available_s"] += float(hold[available].sum())
        if price is not None:           # paid for the contracted MW while available
            self._add_revenue(st, d, hold, available, price)

    @staticmethod
    def _add_revenue(st, d, hold, available, price):
        """Each service's revenue [currency]: its price (its product's column, else the one of
        all services) × its contracted MW, over the time the site is available."""
        revenue = st.setdefault("revenue", {})
        per_mw = {}                     # ∫ price dt while available [currency per MW]
        for s in d.control.service:
            key = s.spec.id if s.spec.id in price else None
            if key not in per_mw:
                per_mw[key] = float((price[key] * hold)[available].sum()) / 3600.0
            revenue[s.spec.id] = revenue.get(s.spec.id, 0.0) + per_mw[key] * s.contracted_mw

    @staticmethod
    def _failures(st, ts, w, bad, ratio):
        """Runs of consecutive scored instants below the tolerance (a run open at the chunk's
        end is carried into the next chunk); vectorised over the runs."""
        edges = np.diff(np.concatenate(([0], bad.astype(np.int8), [0])))
        starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
        open_fail, st["open_fail"] = st["open_fail"], None
        if not starts.size:
            if not bad.size:                   # no instant in the chunk: the run goes on
                st["open_fail"] = open_fail
            elif open_fail is not None:
                DeliveryTally._close(st, [open_fail])
            return
        bounds = np.empty(2 * starts.size, dtype=np.int64)
        bounds[0::2], bounds[1::2] = starts, ends
        dur = np.add.reduceat(np.append(w, 0.0), bounds)[0::2]
        worst = np.minimum.reduceat(np.append(ratio, np.inf), bounds)[0::2]
        t0 = ts[starts].astype(float)
        if open_fail is not None:
            if starts[0] == 0:                 # the run of the last chunk goes on
                t0[0] = open_fail["start_s"]
                dur[0] += open_fail["duration_s"]
                worst[0] = min(worst[0], open_fail["worst_ratio"])
            else:
                DeliveryTally._close(st, [open_fail])
        n_closed = starts.size - (1 if ends[-1] == bad.size else 0)
        room = max(MAX_FAILURES_LISTED - len(st["listed"]), 0)
        DeliveryTally._close(st, [dict(start_s=float(t0[i]), duration_s=float(dur[i]),
                                       worst_ratio=float(worst[i]))
                                  for i in range(min(n_closed, room))], n_closed)
        if n_closed < starts.size:
            st["open_fail"] = dict(start_s=float(t0[-1]), duration_s=float(dur[-1]),
                                   worst_ratio=float(worst[-1]))

    @staticmethod
    def _close(st, runs, count=None):
        """Count ``count`` (default: len(runs)) closed failures; list them up to the bound."""
        st["failures"] += len(runs) if count is None else count
        st["listed"].extend(runs[:max(MAX_FAILURES_LISTED - len(st["listed"]), 0)])

    @staticmethod
    def _available(d, st, soc, load, backlog):
        """Samples where the site could deliver its full contracted MW in every contracted
        direction: UPS limit (SOC taper, no-export) plus IT (curtailable share down, catch-up
        of queued work up) >= the direction's MW, and the battery holds one full activation of
        the direction's services (required_energy_mwh) above its floor / below soc_max."""
        u = d.ups
        floor = u.soc_floor()
        hi = d.ups_power_max_mw() * np.clip((soc - floor) / u.soc_taper, 0.0, 1.0)
        if not u.allow_export:
            hi = np.minimum(hi, np.maximum(load, 0.0))
        lo = -d.ups_charge_max_mw() * np.clip((u.soc_max - soc) / u.soc_taper, 0.0, 1.0)
        resume = min(d.it_peak_mw() - d.it_power_mw(), d.it.catchup_mw) * np.clip(
            backlog / d.it.backlog_taper_mwh, 0.0, 1.0)
        ok = np.ones(soc.shape, dtype=bool)
        eps = 1e-9
        if st["mw_low"] > 0.0:
            ok &= hi + d.it_curtailable_mw() >= st["mw_low"] - eps
            ok &= (soc - floor) * u.energy_mwh * u.eta_discharge >= st["e_low"] - eps
        if st["mw_high"] > 0.0:
            ok &= -lo + resume >= st["mw_high"] - eps
            ok &= (u.soc_max - soc) * u.energy_mwh / u.eta_charge >= st["e_high"] - eps
        return ok

    @staticmethod
    def _revenue_keys(st) -> dict:
        """``availability_revenue`` (all services) and ``availability_revenue_<product id>``
        [currency], when priced."""
        if "revenue" not in st:
            return {}
        return {"availability_revenue": float(sum(st["revenue"].values())),
                **{f"availability_revenue_{pid}": v for pid, v in st["revenue"].items()}}

    def worst_event(self, b: int) -> pd.DataFrame | None:
        """Required and delivered power [MW] around lane b's worst instant (every sample of its
        chunk within WORST_WINDOW_SAMPLES), with the tolerance line; None if nothing scored."""
        return self.state.get(b, {}).get("worst_event")

    def summary(self, b: int, analysed_s: float) -> dict:
        """Flat summary keys of lane b (empty without contracted services)."""
        if b not in self.state:
            return {}
        d, st = self.dcs[b], self.state[b]
        if st["open_fail"] is not None:
            self._close(st, [st["open_fail"]])
            st["open_fail"] = None
        req = st["required_s"]
        return {
            "services": [{"product": s.spec.id, "contracted_mw": s.contracted_mw}
                         for s in d.control.service],
            "contracted_mw": st["contracted"],
            "delivery_monitoring_interval_s": st["interval"],
            "delivery_tolerance": st["tolerance"],
            "product_activations": int(sum(self.streams[s.spec.id].onsets
                                           for s in d.control.service)),
            "delivery_required_time_s": req,
            "delivery_within_tolerance_time_s": st["ok_s"],
            "delivery_within_tolerance_share": st["ok_s"] / req if req > 0 else None,
            "delivery_required_energy_mwh": st["required_mwh"],
            "delivery_delivered_energy_mwh": st["delivered_mwh"],
            "delivery_worst_ratio": None if st["worst_t"] is None else st["worst"],
            "delivery_worst_time_s": st["worst_t"],
            "delivery_failures": st["failures"],
            "delivery_failure_list": st["listed"],
            "availability_time_s": st["available_s"],
            "availability_share": st["available_s"] / analysed_s if analysed_s > 0 else None,
            **self._revenue_keys(st),
        }
