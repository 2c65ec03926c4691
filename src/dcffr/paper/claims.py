"""Every quantitative claim of the paper's text, with the computed counterpart and a verdict.

One function per claim (``C1`` … ``C22``), each judged on :class:`Evidence` (Scenario A,
H = 2 s, no AGC unless stated). Verdicts: within ±:data:`TOL_HZ` for frequencies, ±10 %
otherwise (times: ±max(:data:`TOL_S`, 10 %)), or the stated inequality holds.

Most figures are the kernel's event metrics. A few claims are about the first 0.2 s or 10 s
after the event, or about the cooling load, which the metrics (whole event window, no cooling)
do not give: those are read from the recorded trajectories (:func:`energy_mwh`,
:func:`early_ups_response`, :func:`soc_drop_pct`, C8's cooling change).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pandas as pd

from ..scenario import Scenario
from .data import (CASES, DEVIATION_REDUCTION_PCT, EVENT_MW, F0_HZ, IT_REDUCTION_MW,
                   KNEE_K_DC_MW_PER_HZ, NADIR_TIME_MAX_S, RECOVERY_GAIN_S, RECOVERY_REDUCTION_PCT,
                   RESPONSE_LATENCY_S, SOC_DROP_PCT, TABLE3_PAPER, TASK_DELAY_MAX_PCT, TOL_HZ,
                   TOL_REL, TOL_S, UPS_EARLY_ENERGY_MWH, UPS_EARLY_ENERGY_WINDOW_S,
                   UPS_EARLY_POWER_MW, UPS_EARLY_WINDOW_S, paper_name)
from .studies import Run, as_float

VERDICTS = ("reproduced", "not reproduced", "not checkable")
PAPER_NADIR_HZ = TABLE3_PAPER["nadir_hz"]
PAPER_RECOVERY_S = TABLE3_PAPER["recovery_time_s"]


@dataclasses.dataclass(frozen=True)
class Claim:
    """One row of claims.csv."""
    id: str
    where: str             # section of the paper
    claim: str             # the paper's statement
    paper_value: str
    project_value: str
    verdict: str           # one of VERDICTS
    reason: str            # computed explanation

    def __post_init__(self):
        if self.verdict not in VERDICTS:
            raise ValueError(f"claim {self.id}: verdict {self.verdict!r} is not one of {VERDICTS}")


def within_tolerance(paper: float, project: float, kind: str) -> bool:
    """``project`` agrees with ``paper``: kind "hz" (±TOL_HZ), "s" (±max(TOL_S, TOL_REL)) or
    "rel" (±TOL_REL); a non-finite project value never agrees."""
    if not math.isfinite(project):
        return False
    if kind == "hz":
        return abs(project - paper) <= TOL_HZ + 1e-12
    if kind == "s":
        return abs(project - paper) <= max(TOL_S, TOL_REL * abs(paper)) + 1e-12
    return abs(project - paper) <= TOL_REL * abs(paper) + 1e-12


def _verdict(holds: bool) -> str:
    return "reproduced" if holds else "not reproduced"


# -- figures read from trajectories (the metrics cover the whole event window) ---------------

def energy_mwh(t_s: np.ndarray, p_mw: np.ndarray, t0_s: float, t1_s: float) -> float:
    """∫ p dt [MWh] over [t0_s, t1_s] (trapezoidal, on the recorded samples)."""
    sel = (t_s >= t0_s - 1e-9) & (t_s <= t1_s + 1e-9)
    return float(np.trapezoid(p_mw[sel], t_s[sel]) / 3600.0)


def early_ups_response(t_s: np.ndarray, traj: dict, t_event_s: float) -> tuple[float, float]:
    """(peak UPS discharge [MW], |Δf| at the end [Hz]) in the first UPS_EARLY_WINDOW_S after the event."""
    sel = (t_s >= t_event_s - 1e-9) & (t_s <= t_event_s + UPS_EARLY_WINDOW_S + 1e-9)
    return float(np.max(traj["p_ups_mw"][sel])), float(abs(traj["frequency_hz"][sel][-1] - F0_HZ))


def soc_drop_pct(t_s: np.ndarray, traj: dict, t_s_at: float) -> float:
    """Fall of the UPS state of charge [% of capacity] from the start to the sample at ``t_s_at``."""
    k = int(np.searchsorted(t_s, t_s_at - 1e-9))
    return 100 * (float(traj["soc"][0]) - float(traj["soc"][k]))


# -- what the claims are judged on -------------------------------------------------------------

@dataclasses.dataclass
class Evidence:
    """Scenario A, H = 2 s: metrics by case (no AGC, and AGC variant), recorded trajectories of
    cases 2 and 3 (no AGC) and case 3 (AGC), the Case 3 parameters, and Fig. 10."""
    metrics: dict[int, dict]
    metrics_agc: dict[int, dict]
    traj: dict[int, dict[str, np.ndarray]]
    traj_agc: dict[int, dict[str, np.ndarray]]
    time_s: np.ndarray
    scenario: Scenario              # Case 3, no AGC
    fig10: pd.DataFrame

    @property
    def dc(self):
        return self.scenario.datacenters[0]

    @property
    def grid(self):
        return self.scenario.grid

    @property
    def governor(self):
        return self.scenario.grid.governor[0]

    @property
    def t_event_s(self) -> float:
        return self.scenario.first_event_time_s()

    @property
    def k_ups(self) -> float:
        """UPS droop gain [MW/Hz]."""
        return self.dc.ups.k_mw_per_hz

    @property
    def k_it(self) -> float:
        """IT droop gain [MW/Hz]."""
        return self.dc.it.k_mw_per_hz

    @property
    def nadir_hz(self) -> dict[int, float]:
        return {c: as_float(self.metrics[c]["nadir_hz"]) for c in CASES}

    @property
    def deviation_hz(self) -> dict[int, float]:
        """f0 − nadir [Hz] by case."""
        return {c: F0_HZ - nadir for c, nadir in self.nadir_hz.items()}

    @property
    def offset_hz(self) -> float:
        """Steady-state frequency offset without AGC [Hz]: −ΔP / (Σ share/R + D), pu → Hz."""
        g = self.grid
        return (-EVENT_MW / g.base_mw
                / (sum(gv.share / gv.droop_pu for gv in g.governor) + g.damping_pu) * F0_HZ)

    @property
    def recovery_agc1_s(self) -> float:
        """Recovery time [s] of Case 1, AGC variant."""
        return as_float(self.metrics_agc[1]["recovery_time_s"])

    @property
    def recovery_agc3_s(self) -> float:
        """Recovery time [s] of Case 3, AGC variant."""
        return as_float(self.metrics_agc[3]["recovery_time_s"])


def evidence(metrics: dict[str, dict], run: Run, fig10: pd.DataFrame,
             scenarios: dict[str, Scenario]) -> Evidence:
    """Collect the :class:`Evidence` from the paper scenarios' run (by scenario name)."""
    plain = {c: paper_name("a", c, 2, False) for c in CASES}
    agc = {c: paper_name("a", c, 2, True) for c in CASES}
    return Evidence(metrics={c: metrics[plain[c]] for c in CASES},
                    metrics_agc={c: metrics[agc[c]] for c in CASES},
                    traj={c: run.traj[plain[c]] for c in (2, 3)}, traj_agc={3: run.traj[agc[3]]},
                    time_s=run.time_s, scenario=scenarios[plain[3]], fig10=fig10)


# -- §5.1 -------------------------------------------------------------------------------------

def c1_case1_nadir(e: Evidence) -> Claim:
    g, gov = e.grid, e.governor
    return Claim("C1", "§5.1, §6", "Case 1: frequency declines to 59.66 Hz", "59.66 Hz",
                 f"{e.nadir_hz[1]:.3f} Hz", _verdict(within_tolerance(PAPER_NADIR_HZ[1], e.nadir_hz[1], "hz")),
                 f"200 MW = {EVENT_MW / g.base_mw:.4f} pu on {g.base_mw:g} MW, H = {g.inertia_h_s:g} s, "
                 f"TGOV1 R = {gov.droop_pu}, T1 = {gov.t1_s} s, T3 = {gov.t3_s} s give a "
                 f"{e.deviation_hz[1]:.3f} Hz dip; 59.66 Hz needs a harder grid (see 'What it would take')")


def c2_case1_nadir_time(e: Evidence) -> Claim:
    tn = as_float(e.metrics[1]["nadir_time_s"])
    return Claim("C2", "§5.1", "Case 1 nadir reached within 1.2 s", "≤ 1.2 s",
                 f"{tn:.2f} s after the trip", _verdict(tn <= NADIR_TIME_MAX_S),
                 f"initial RoCoF {as_float(e.metrics[1]['rocof_max_hz_per_s']):.3f} Hz/s is arrested "
                 f"by the governor (T1 = {e.governor.t1_s} s) after {tn:.2f} s")


def c3_case2_nadir(e: Evidence) -> Claim:
    nad, dev, k_ups = e.nadir_hz, e.deviation_hz, e.k_ups
    return Claim("C3", "§5.1", "Case 2 (UPS only): nadir improves to 59.78 Hz", "59.78 Hz",
                 f"{nad[2]:.3f} Hz (+{nad[2] - nad[1]:.4f} Hz)",
                 _verdict(within_tolerance(PAPER_NADIR_HZ[2], nad[2], "hz")),
                 f"UPS support is K_UPS·|Δf| ≤ {k_ups:g} × {dev[2]:.3f} = {k_ups * dev[2]:.2f} MW at the "
                 f"nadir, {100 * k_ups * dev[2] / EVENT_MW:.1f} % of the 200 MW loss")


def c4_case3_nadir(e: Evidence) -> Claim:
    nad, g, gov = e.nadir_hz, e.grid, e.governor
    k_dc = e.k_ups + e.k_it
    return Claim("C4", "§5.1, §6", "Case 3 (coordinated): nadir 59.85 Hz", "59.85 Hz",
                 f"{nad[3]:.3f} Hz (+{nad[3] - nad[1]:.4f} Hz)",
                 _verdict(within_tolerance(PAPER_NADIR_HZ[3], nad[3], "hz")),
                 f"K_dc = {k_dc:g} MW/Hz is {k_dc * F0_HZ / g.base_mw:.3f} pu/pu, "
                 f"{100 * k_dc * F0_HZ / g.base_mw / (gov.share / gov.droop_pu):.1f} % of the "
                 f"governors' 1/R = {gov.share / gov.droop_pu:g} pu/pu")


def c5_faster_recovery(e: Evidence) -> Claim:
    r1, r3 = e.recovery_agc1_s, e.recovery_agc3_s
    return Claim("C5", "§5.1", "Case 3 recovers ≈ 1.6 s faster than the baseline",
                 "1.6 s faster (Table 3: 10.5 − 6.9 = 3.6 s)",
                 f"no AGC: never recovers; AGC variant: {r1 - r3:+.2f} s ({r3:.2f} vs {r1:.2f} s)",
                 _verdict(within_tolerance(RECOVERY_GAIN_S, r1 - r3, "rel")),
                 f"without AGC the offset is {e.offset_hz:.3f} Hz, outside the ±0.02 Hz band; with AGC "
                 "the recovery is set by the AGC integral, and the data center's recharge/catch-up "
                 "rebound delays it")


# -- §5.2 -------------------------------------------------------------------------------------

def c6_ups_power_in_0_2_s(e: Evidence) -> Claim:
    p_early, df_early = early_ups_response(e.time_s, e.traj[3], e.t_event_s)
    k_ups = e.k_ups
    worst_dip_hz = F0_HZ - PAPER_NADIR_HZ[1]
    return Claim("C6", "§5.2", "UPS discharges up to +8 MW within 0.2 s", "8 MW in 0.2 s",
                 f"{p_early:.2f} MW at 0.2 s; peak {as_float(e.metrics[3]['ups_power_peak_mw']):.2f} MW",
                 _verdict(p_early >= UPS_EARLY_POWER_MW * (1 - TOL_REL)),
                 f"at 0.2 s |Δf| = {df_early:.3f} Hz so the droop asks K_UPS·|Δf| = {k_ups * df_early:.2f} "
                 f"MW; 8 MW needs |Δf| = {UPS_EARLY_POWER_MW / k_ups:.2f} Hz, more than the paper's own "
                 f"worst dip ({worst_dip_hz:.2f} Hz)")


def c7_it_reduction(e: Evidence) -> Claim:
    itr = as_float(e.metrics[3]["it_reduction_peak_mw"])
    return Claim("C7", "§5.2", "the IT controller reduces server power by 4 MW", "4 MW",
                 f"{itr:.2f} MW", _verdict(within_tolerance(IT_REDUCTION_MW, itr, "rel")),
                 f"fast IT droop K_srv·|Δf| ≤ {e.k_it:g} × {e.deviation_hz[3]:.3f} = "
                 f"{e.k_it * e.deviation_hz[3]:.2f} MW plus the scheduler's take-over; at most "
                 f"{e.dc.it_curtailable_mw():.2f} MW is curtailable")


#: C8: "nearly constant" = a change below this share of the IT + UPS peak support [-]
COOLING_CHANGE_MAX_SHARE = 0.1


def c8_cooling_constant(e: Evidence) -> Claim:
    p_cool = e.traj[3]["p_cool_mw"]
    p_cool0 = float(p_cool[0])
    change = float(np.max(np.abs(p_cool - p_cool0)))
    support = as_float(e.metrics[3]["it_reduction_peak_mw"]) + as_float(e.metrics[3]["ups_power_peak_mw"])
    return Claim("C8", "§5.2", "the cooling load remains nearly constant", "≈ constant",
                 f"max change {change:.3f} MW ({100 * change / p_cool0:.1f} % of {p_cool0:.2f} MW)",
                 _verdict(change <= COOLING_CHANGE_MAX_SHARE * support),
                 f"cooling follows IT heat through τ_cool = {e.dc.cooling.tau_s:g} s ≫ the event; its "
                 f"change is {100 * change / support:.0f} % of the IT + UPS peak support "
                 "(criterion: < 10 %)")


def c9_latency(e: Evidence) -> Claim:
    latency = as_float(e.metrics[3]["response_latency_s"])
    tau90 = -math.log(0.1) * e.dc.ups.tau_s
    return Claim("C9", "§5.2, §6", "total response latency 0.15 s (power modulated within 150 ms)",
                 "0.15 s", f"{latency:.2f} s",
                 _verdict(within_tolerance(RESPONSE_LATENCY_S, latency, "s")),
                 f"deadband crossing → 90 % of the command: the UPS lag τ = {e.dc.ups.tau_s:g} s alone "
                 f"needs {tau90:.2f} s for a step, and the droop command keeps growing with |Δf|")


# -- §5.3 -------------------------------------------------------------------------------------

def _early_ups_energy_mwh(e: Evidence, case: int) -> float:
    """UPS discharge energy [MWh] in the first UPS_EARLY_ENERGY_WINDOW_S after the event."""
    return energy_mwh(e.time_s, np.maximum(e.traj[case]["p_ups_mw"], 0.0), e.t_event_s,
                      e.t_event_s + UPS_EARLY_ENERGY_WINDOW_S)


def c10_ups_energy_in_10_s(e: Evidence) -> Claim:
    e3, e2 = _early_ups_energy_mwh(e, 3), _early_ups_energy_mwh(e, 2)
    p_max = e.dc.ups_power_max_mw()
    window_s = UPS_EARLY_ENERGY_WINDOW_S
    return Claim("C10", "§5.3", "the battery discharges ≈ 1.65 MWh in the first 10 s", "1.65 MWh",
                 f"{e3:.4f} MWh (case 3), {e2:.4f} MWh (case 2)",
                 _verdict(within_tolerance(UPS_EARLY_ENERGY_MWH, e3, "rel")),
                 f"1.65 MWh in 10 s needs {UPS_EARLY_ENERGY_MWH * 3600 / window_s:.0f} MW on average; "
                 f"the UPS inverter is {p_max:.1f} MW (at most {p_max * window_s / 3600:.3f} MWh in "
                 "10 s) and the facility draws 20 MW")


def c11_soc_drop(e: Evidence) -> Claim:
    t_at = e.t_event_s + UPS_EARLY_ENERGY_WINDOW_S
    d3, d2 = soc_drop_pct(e.time_s, e.traj[3], t_at), soc_drop_pct(e.time_s, e.traj[2], t_at)
    ups, p_max = e.dc.ups, e.dc.ups_power_max_mw()
    return Claim("C11", "§5.3", "… corresponding to 33.3 % of its capacity (5 MWh)", "33.3 %",
                 f"{d3:.3f} % (case 3), {d2:.3f} % (case 2)",
                 _verdict(within_tolerance(SOC_DROP_PCT, d3, "rel")),
                 "the paper's arithmetic 1.65/5 = 33 % holds, but the energy itself is not physical "
                 f"(C10); the SOC falls by P/η_dis/E per hour ({p_max:.1f} MW → "
                 f"{100 * p_max / ups.eta_discharge / ups.energy_mwh / 360:.2f} % per 10 s at full rating)")


def c12_activations_per_hour(e: Evidence) -> Claim:
    ups = e.dc.ups
    cells_mwh = (ups.soc_initial - as_float(e.metrics[2]["soc_min"])) * ups.energy_mwh
    window_mwh = (ups.soc_max - ups.soc_min) * ups.energy_mwh
    recharge_h = cells_mwh / (ups.eta_charge * ups.recharge_power_mw) if cells_mwh > 0 else 0.0
    per_hour = 1.0 / (60.0 / 3600 + recharge_h) if cells_mwh > 0 else float("inf")
    paper_recharge_h = UPS_EARLY_ENERGY_MWH / (ups.eta_charge * ups.recharge_power_mw)
    return Claim("C12", "§5.3", "UPS can sustain multiple FFR activations per hour within 20–80 % SOC",
                 "multiple per hour",
                 f"{cells_mwh * 1000:.1f} kWh of cells per event (case 2, no AGC): "
                 f"{window_mwh / cells_mwh:.0f} events fit the window; recharge {recharge_h * 60:.1f} "
                 f"min at {ups.recharge_power_mw:g} MW",
                 _verdict(window_mwh / cells_mwh >= 2 and per_hour >= 2),
                 f"with the project's energies ≈ {min(per_hour, window_mwh / cells_mwh):.0f} "
                 f"activations/h; with the paper's own 1.65 MWh only "
                 f"{window_mwh / UPS_EARLY_ENERGY_MWH:.1f} fit the {window_mwh:.1f} MWh window and each "
                 f"needs {paper_recharge_h:.1f} h to recharge at {ups.recharge_power_mw:g} MW")


#: C13: "returned to zero" = |P_ups| [MW] and the IT reduction (share of the IT power) below these
RELEASED_UPS_MW = 0.6
RELEASED_IT_SHARE = 0.05


def c13_release_and_recharge(e: Evidence) -> Claim:
    plain, agc = e.traj[3], e.traj_agc[3]
    p_end, it_end = float(plain["p_ups_mw"][-1]), float(plain["it_reduction_mw"][-1])
    p_end_agc, it_end_agc = float(agc["p_ups_mw"][-1]), float(agc["it_reduction_mw"][-1])
    restored = abs(p_end_agc) < RELEASED_UPS_MW and abs(it_end_agc) < RELEASED_IT_SHARE * e.dc.it_power_mw()
    return Claim("C13", "§5.2–5.3", "UPS output returns to zero, IT restored, then the UPS recharges",
                 "qualitative", f"at 60 s, no AGC: P_ups = {p_end:.2f} MW, IT reduced {it_end:.2f} MW; "
                 f"AGC: P_ups = {p_end_agc:.2f} MW, IT reduced {it_end_agc:.2f} MW",
                 _verdict(restored),
                 "the claim is conditional on the frequency recovering: judged on the AGC variant. "
                 f"Without AGC Δf stays at {e.offset_hz:.3f} Hz, outside the "
                 f"±{e.dc.control.deadband_hz} Hz deadband, so the controller never releases; only the "
                 "AGC variant returns to the band, releases and recharges")


# -- §5.4 (Fig. 10) ---------------------------------------------------------------------------

def _fig10_at(e: Evidence, h_s: float, k_dc: float) -> pd.Series:
    f = e.fig10
    return f[(f.inertia_h_s == h_s) & (f.k_dc_mw_per_hz == k_dc)].iloc[0]


def c14_diminishing_returns(e: Evidence) -> Claim:
    f2 = e.fig10[e.fig10.inertia_h_s == 2.0].set_index("k_dc_mw_per_hz")["nadir_improvement_hz"]
    ks = f2.index.to_numpy()
    slope_low = (f2.iloc[2] - f2.iloc[0]) / (ks[2] - ks[0])            # over 10–14 MW/Hz
    k_knee = int(np.searchsorted(ks, KNEE_K_DC_MW_PER_HZ))
    slope_high = (f2.iloc[-1] - f2.iloc[k_knee]) / (ks[-1] - ks[k_knee])
    ratio = slope_high / slope_low if slope_low != 0 else float("nan")
    at30 = _fig10_at(e, 2.0, 30.0)
    return Claim("C14", "§5.4", "diminishing returns beyond K_dc = 25 MW/Hz", "slope falls beyond 25",
                 f"slope {1000 * slope_high:.3f} mHz per MW/Hz over 25–30 vs {1000 * slope_low:.3f} over "
                 f"10–14 (ratio {ratio:.2f})", _verdict(ratio < 0.5),
                 f"at K_dc = 30 MW/Hz the UPS peaks at {at30.ups_power_peak_mw:.1f} MW < "
                 f"{e.dc.ups_power_max_mw():.1f} MW rating and IT at {at30.it_reduction_peak_mw:.1f} MW < "
                 f"{e.dc.it_curtailable_mw():.1f} MW: no limit binds, the response stays linear in K_dc")


def c15_inertia_reduces_need(e: Evidence) -> Claim:
    at2, at5 = _fig10_at(e, 2.0, 26.0), _fig10_at(e, 5.0, 26.0)
    imp2, imp5 = float(at2.nadir_improvement_hz), float(at5.nadir_improvement_hz)
    b2, b5 = float(at2.baseline_nadir_hz), float(at5.baseline_nadir_hz)
    return Claim("C15", "§5.4", "raising H from 2 s to 5 s reduces the need for strong FFR",
                 "qualitative", f"baseline nadir {b2:.3f} → {b5:.3f} Hz; FFR gain at 26 MW/Hz "
                 f"{1000 * imp2:.1f} → {1000 * imp5:.1f} mHz",
                 _verdict(b5 > b2 and imp5 < imp2),
                 "higher H gives a shallower dip, so the same gain has a smaller Δf to act on")


# -- §5.5 -------------------------------------------------------------------------------------

def c16_deviation_reduction(e: Evidence) -> Claim:
    dev = e.deviation_hz
    reduction = 100 * (dev[1] - dev[3]) / dev[1]
    paper_dev1, paper_dev3 = F0_HZ - PAPER_NADIR_HZ[1], F0_HZ - PAPER_NADIR_HZ[3]
    paper_reduction = 100 * (paper_dev1 - paper_dev3) / paper_dev1
    support_mw = e.k_ups * dev[3] + as_float(e.metrics[3]["it_reduction_peak_mw"])
    return Claim("C16", "§5.5", "coordinated FFR reduces the nadir deviation by 57 %",
                 f"57 % (Table 3 itself: {paper_reduction:.1f} %)", f"{reduction:.2f} %",
                 _verdict(within_tolerance(DEVIATION_REDUCTION_PCT, reduction, "rel")),
                 f"the data center's {support_mw:.1f} MW at most of support against a 200 MW loss "
                 f"cannot remove more than a few % of the {dev[1]:.3f} Hz dip")


def c17_recovery_reduction(e: Evidence) -> Claim:
    r1, r3 = e.recovery_agc1_s, e.recovery_agc3_s
    shorter = 100 * (1 - r3 / r1) if math.isfinite(r1) and math.isfinite(r3) else float("nan")
    paper_shorter = 100 * (1 - PAPER_RECOVERY_S[3] / PAPER_RECOVERY_S[1])
    return Claim("C17", "§5.5, §6", "recovery time shortened by 34 %",
                 f"34 % (Table 3: {paper_shorter:.1f} %)",
                 f"no AGC: never (both); AGC variant: {shorter:+.2f} %",
                 _verdict(within_tolerance(RECOVERY_REDUCTION_PCT, shorter, "rel")),
                 f"recovery into ±0.02 Hz needs secondary control (offset {e.offset_hz:.3f} Hz without "
                 "AGC); the data center cannot remove a 200 MW steady deficit")


def c18_task_delay(e: Evidence) -> Claim:
    delay, delay_agc = (100 * as_float(m[3]["task_delay_ratio"]) for m in (e.metrics, e.metrics_agc))
    return Claim("C18", "§5.5, §5.6, §6", "task delay ratio below 2 % (Table 3: 1.8 %)", "< 2 %",
                 f"{delay:.2f} % (no AGC), {delay_agc:.2f} % (AGC)",
                 _verdict(delay < TASK_DELAY_MAX_PCT),
                 "without AGC the frequency never re-enters the deadband, so the non-critical IT work "
                 f"({e.dc.it_curtailable_mw():.1f} MW) stays deferred for the whole 55 s window")


def c19_energy_and_mean_power(e: Evidence) -> Claim:
    energy = as_float(e.metrics[3]["dc_energy_mwh"])
    mean_mw = as_float(e.metrics[3]["ups_power_mean_mw"])
    paper_energy = TABLE3_PAPER["energy_delivered_mwh"][3]
    paper_mean_mw = TABLE3_PAPER["ups_power_mean_mw"][3]
    return Claim("C19", "Table 3", "Case 3: 0.55 MWh delivered at 7.5 MW average UPS power",
                 "0.55 MWh, 7.5 MW", f"{energy:.4f} MWh, {mean_mw:.2f} MW",
                 _verdict(within_tolerance(paper_energy, energy, "rel")),
                 f"0.55 MWh at 7.5 MW is {paper_energy / paper_mean_mw * 3600:.0f} s of full output, in "
                 f"a 55 s event window; and 7.5 MW needs |Δf| = {paper_mean_mw / e.k_ups:.2f} Hz at "
                 f"K_UPS = {e.k_ups:g} MW/Hz vs the paper's 0.15 Hz")


# -- not checkable ------------------------------------------------------------------------------

def c20_server_delay(e: Evidence) -> Claim:
    return Claim("C20", "§3.2", "server-side control delay < 0.1 s", "< 0.1 s",
                 f"input: τ_it = {e.dc.it.tau_s:g} s", "not checkable",
                 "a model input (taken from the paper), not an outcome")


def c21_ups_response_time(e: Evidence) -> Claim:
    return Claim("C21", "§3.3, Table 1", "UPS response time below 100 ms / τ_dc = 0.1 s", "≤ 0.1 s",
                 f"input: τ_UPS = {e.dc.ups.tau_s:g} s", "not checkable",
                 "a model input (taken from the paper), not an outcome")


def c22_regional_fleet(e: Evidence) -> Claim:
    per_facility_mw = (e.k_ups + e.k_it) * e.deviation_hz[3]
    fleet_mw = 100                                      # the smallest of "hundreds of MW"
    return Claim("C22", "§5.6, §6", "a regional fleet could provide hundreds of MW of FFR",
                 "hundreds of MW", f"{per_facility_mw:.1f} MW per facility at this event's nadir",
                 "not checkable",
                 f"an extrapolation beyond the case study; at K_dc·|Δf| ≈ {per_facility_mw:.1f} MW per "
                 f"20 MW facility, 100 MW needs ≈ {fleet_mw / per_facility_mw:.0f} facilities at this dip")


CLAIMS = (c1_case1_nadir, c2_case1_nadir_time, c3_case2_nadir, c4_case3_nadir, c5_faster_recovery,
          c6_ups_power_in_0_2_s, c7_it_reduction, c8_cooling_constant, c9_latency,
          c10_ups_energy_in_10_s, c11_soc_drop, c12_activations_per_hour, c13_release_and_recharge,
          c14_diminishing_returns, c15_inertia_reduces_need, c16_deviation_reduction,
          c17_recovery_reduction, c18_task_delay, c19_energy_and_mean_power, c20_server_delay,
          c21_ups_response_time, c22_regional_fleet)


def claims_table(metrics: dict[str, dict], run: Run, fig10: pd.DataFrame,
                 scenarios: dict[str, Scenario]) -> pd.DataFrame:
    """claims.csv: one row per claim (columns of :class:`Claim`)."""
    e = evidence(metrics, run, fig10, scenarios)
    return pd.DataFrame([dataclasses.asdict(claim(e)) for claim in CLAIMS])


# -- errata ------------------------------------------------------------------------------------

def errata_checks(metrics: dict[str, dict], scenarios: dict[str, Scenario]) -> dict[str, str]:
    """A number computed from Scenario A (H = 2 s) that shows each erratum, keyed by the ``eq``
    of errata.csv."""
    s3 = scenarios[paper_name("a", 3, 2, False)]
    g, dc = s3.grid, s3.datacenters[0]
    dp = EVENT_MW / g.base_mw
    df3 = as_float(metrics[paper_name("a", 3, 2, False)]["nadir_hz"]) - F0_HZ
    k_dc = dc.it.k_mw_per_hz + dc.ups.k_mw_per_hz
    k_pu = k_dc * F0_HZ / g.base_mw
    rocof_sim = as_float(metrics[paper_name("a", 1, 2, False)]["rocof_max_hz_per_s"])
    return {
        "1, 3": (f"initial RoCoF of the 200 MW trip: as written {dp / (2 * g.inertia_h_s):.4f} Hz/s; "
                 f"pu form {dp * F0_HZ / (2 * g.inertia_h_s):.3f} Hz/s; simulated (0.1 s window) "
                 f"{rocof_sim:.3f} Hz/s"),
        "4": (f"at the case-3 nadir (Δf = {df3:.3f} Hz) eq. 4 as written raises the draw by "
              f"{-k_dc * df3:.2f} MW"),
        "8": f"at Δf = {df3:.3f} Hz eq. 8 as written raises server power by {-dc.it.k_mw_per_hz * df3:.2f} MW",
        "9": (f"at Δf = {df3:.3f} Hz eq. 9 as written gives ΔP_UPS = {dc.ups.k_mw_per_hz * df3:.2f} MW "
              "(charging)"),
        "10": (f"delivering 1 MWh: as written the cells lose {dc.ups.eta_discharge:.3f} MWh (energy "
               f"created); corrected {1 / dc.ups.eta_discharge:.3f} MWh"),
        "11": f"as written ΔP_dc = {-k_dc * df3:+.2f} MW at the nadir (more load)",
        "12": (f"K_dc = {k_dc:g} MW/Hz = {k_pu:.3f} pu/pu: as written D_eff = {g.damping_pu} − "
               f"{k_pu:.3f} = {g.damping_pu - k_pu:.3f}; corrected {g.damping_pu + k_pu:.3f} pu/pu"),
        "5": f"K_dc in pu: {k_pu:.3f}, vs governors 1/R = {1 / g.governor[0].droop_pu:g} pu/pu",
        "Table 2": (f"on 100 MVA, 200 MW = 2 pu and the initial RoCoF is 2·60/(2·{g.inertia_h_s:g}) = "
                    f"{2 * F0_HZ / (2 * g.inertia_h_s):.0f} Hz/s"),
    }
