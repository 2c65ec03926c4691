"""Product library: shipped files, curves against the sources' tabulated values, the timing
envelope against a direct convolution, scoring of responses that pass or fail by construction,
and a refused product file for an error in each field."""

import copy
import dataclasses
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from dcffr.params import ScenarioError
from dcffr.products import (activation_onsets_s, list_products, load_product, prequalification_profile,
                            product_from_dict, profile_frequency_hz, required_energy_mwh, required_fraction,
                            required_power_mw, score_delivery)
from dcffr.products.docs import products_markdown
from dcffr.products.schema import PRODUCT_DIR, SECTIONS

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ["gb-dc-lf", "gb-dc-hf", "gb-dm-lf", "gb-dm-hf", "gb-dr-lf", "gb-dr-hf",
           "nordic-ffr-49.7", "nordic-ffr-49.6", "nordic-ffr-49.5", "nordic-fcrd-up",
           "nordic-fcrd-down", "nordic-fcrn", "ercot-ffr", "ds3-ffr", "aemo-r1", "aemo-l1"]


def raw(pid: str) -> dict:
    return tomllib.loads((PRODUCT_DIR / f"{pid}.toml").read_text())


# --- shipped files -------------------------------------------------------------------------------

def test_all_shipped_products_load_and_match_their_file_names():
    assert sorted(SHIPPED) == list_products()
    for pid in SHIPPED:
        p = load_product(pid)
        assert p.id == pid and Path(p.path).stem == pid
        assert p.tests, f"{pid} has no test profile"


@pytest.mark.parametrize("pid", SHIPPED)
def test_shipped_values_have_provenance_and_honest_verification(pid):
    p = load_product(pid)
    prov = dict(p.provenance)
    data = raw(pid)
    for sec in SECTIONS:
        for key in data.get(sec, {}):
            assert f"{sec}.{key}" in prov, f"{pid}: {sec}.{key} has no provenance entry"
    # no operator test sequence is in the reference notes: every shipped test is an equivalent
    for t in p.tests:
        assert f"test.{t.name}" in p.unverified and t.description
    # none of the shipped products has a published tolerance in the sources read
    assert "tolerance" not in data.get("scoring", {}) and p.is_unverified("scoring.tolerance")
    assert p.source.url.startswith("http") and p.source.date_read == "2026-12-16"


def test_products_doc_is_current():
    text = (ROOT / "docs" / "products.md").read_text()
    block = text.split("<!-- products:begin -->\n", 1)[1].split("<!-- products:end -->", 1)[0]
    assert block == products_markdown(), "run scripts/render_docs.py"


# --- static curves at the frequencies the sources tabulate -------------------------------------

CURVE_POINTS = {
    # NESO DC: 0 inside ±0.015 Hz, 5 % at 0.2 Hz, 100 % at 0.5 Hz (products-and-degradation §2.2)
    "gb-dc-lf": [(50.0, 0.0), (49.985, 0.0), (50.3, 0.0), (49.8, 0.05), (49.65, 0.525),
                 (49.9, 0.05 * 0.085 / 0.185), (49.5, 1.0), (49.0, 1.0)],
    "gb-dc-hf": [(50.015, 0.0), (49.5, 0.0), (50.2, -0.05), (50.35, -0.525), (50.5, -1.0), (51.0, -1.0)],
    # DM: knee 5 % at 0.1 Hz, 100 % at 0.2 Hz
    "gb-dm-lf": [(49.985, 0.0), (49.9, 0.05), (49.85, 0.525), (49.8, 1.0), (49.6, 1.0)],
    "gb-dm-hf": [(50.1, -0.05), (50.2, -1.0)],
    # DR: linear from 0.015 Hz to 100 % at 0.2 Hz
    "gb-dr-lf": [(49.985, 0.0), (49.9, 0.085 / 0.185), (49.8, 1.0), (49.5, 1.0)],
    "gb-dr-hf": [(50.1, -0.085 / 0.185), (50.2, -1.0)],
    # Nordic FFR: full once at or below the trigger
    "nordic-ffr-49.7": [(49.71, 0.0), (49.7, 1.0), (49.2, 1.0), (50.3, 0.0)],
    "nordic-ffr-49.6": [(49.65, 0.0), (49.6, 1.0)],
    "nordic-ffr-49.5": [(49.55, 0.0), (49.5, 1.0)],
    # FCR-D up 49.9 -> 49.5 Hz, down 50.1 -> 50.5 Hz; FCR-N ±0.1 Hz (products-and-degradation §1.3)
    "nordic-fcrd-up": [(49.9, 0.0), (49.7, 0.5), (49.5, 1.0), (49.0, 1.0), (50.3, 0.0)],
    "nordic-fcrd-down": [(50.1, 0.0), (50.3, -0.5), (50.5, -1.0), (49.7, 0.0)],
    "nordic-fcrn": [(50.0, 0.0), (49.95, 0.5), (50.05, -0.5), (49.9, 1.0), (50.1, -1.0), (49.5, 1.0)],
    # ERCOT FFR at 59.85 Hz; DS3 at its (placeholder) trigger; AEMO placeholder curve
    "ercot-ffr": [(59.86, 0.0), (59.85, 1.0), (59.5, 1.0), (60.2, 0.0)],
    "ds3-ffr": [(49.71, 0.0), (49.7, 1.0)],
    "aemo-r1": [(49.85, 0.0), (49.675, 0.5), (49.5, 1.0)],
    "aemo-l1": [(50.15, 0.0), (50.325, -0.5), (50.5, -1.0)],
}


@pytest.mark.parametrize("pid", SHIPPED)
def test_curve_at_tabulated_frequencies(pid):
    p = load_product(pid)
    f, expected = np.array(CURVE_POINTS[pid]).T
    got = required_fraction(p, f - p.f_nominal_hz)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
    # vectorised: any shape in, same shape out
    assert required_fraction(p, np.zeros((2, 3))).shape == (2, 3)


# --- timing envelope -----------------------------------------------------------------------------

def step_record(f_nom, f_step, t_step=10.0, duration=40.0, dt=0.01):
    t = np.arange(int(round(duration / dt)) + 1) * dt
    return t, np.where(t >= t_step - 1e-9, f_step, f_nom)


def test_dc_step_envelope_starts_by_initiation_and_is_full_by_full_activation():
    p = load_product("gb-dc-lf")
    t, f = step_record(50.0, 49.5)
    req = required_power_mw(p, t, f, 10.0)
    at = lambda s: req[int(round(s / 0.01))]
    assert at(9.99) == 0 and at(10.0) == 0 and at(10.5) == 0
    assert at(10.75) == pytest.approx(5.0) and at(11.0) == pytest.approx(10.0) and at(30) == pytest.approx(10.0)


def test_fcrd_envelope_has_the_partial_point():
    p = load_product("nordic-fcrd-up")
    t, f = step_record(49.9, 49.5, duration=60.0)
    req = required_power_mw(p, t, f, 4.0)
    at = lambda s: req[int(round(s / 0.01))]
    assert at(10.0) == 0 and at(15.0) == pytest.approx(2.0)          # 50 % within 5 s
    assert at(27.5) == pytest.approx(3.0) and at(40.0) == pytest.approx(4.0)


def test_timing_envelope_equals_a_direct_discrete_convolution():
    """DC: m(t) = (1/0.5 s) * integral of r over [t - 1 s, t - 0.5 s] (zero-order hold)."""
    p = load_product("gb-dc-lf")
    dt = 0.01
    t = np.arange(3001) * dt
    f = 50.0 - 0.4 * np.sin(2 * np.pi * t / 7.0) ** 2 - 0.1 * (t > 12.0)
    r = required_fraction(p, f - 50.0)
    kernel = np.zeros(101)
    kernel[51:101] = dt / 0.5  # samples k-100 .. k-51 cover [t_k - 1, t_k - 0.5)
    m = np.convolve(np.concatenate((np.full(100, r[0]), r)), kernel)[100:100 + t.size]
    expected = np.where(m * r > 0, np.minimum(m, r), 0.0)
    np.testing.assert_allclose(required_power_mw(p, t, f, 1.0), expected, atol=1e-12)


def test_required_power_batches_over_leading_axes():
    for pid in ("gb-dr-lf", "nordic-ffr-49.5"):
        p = load_product(pid)
        t, f1 = step_record(50.0, 49.4)
        f = np.stack([f1, f1 + 0.3, np.full_like(f1, 50.0)])
        batch = required_power_mw(p, t, f, 2.0)
        for row in range(3):
            np.testing.assert_array_equal(batch[row], required_power_mw(p, t, f[row], 2.0))


def test_nordic_ffr_latches_ramps_down_and_rearms_after_reactivation():
    p = load_product("nordic-ffr-49.5")
    dt = 0.1
    t = np.arange(int(3000 / dt) + 1) * dt
    # three dips below 49.5 Hz: at 10 s, 300 s (within 15 min of the end) and 1500 s
    f = np.full_like(t, 50.0)
    for start in (10.0, 300.0, 1500.0):
        f[(t >= start - 1e-9) & (t < start + 1.0)] = 49.4
    assert list(activation_onsets_s(p, t, f)) == pytest.approx([10.0, 1500.0])
    req = required_power_mw(p, t, f, 1.0)
    at = lambda s: req[int(round(s / dt))]
    assert at(10.6) == 0 and at(10.7) == 1 and at(15.7) == pytest.approx(1)   # held, f recovered
    assert at(18.2) == pytest.approx(0.5) and at(20.7) == 0            # 20 %/s after 5 s support
    assert at(300.5) == 0                                               # not armed: no requirement
    alt = required_power_mw(p, t, f, 1.0, without_ramp_limit=True)
    assert alt[int(40.6 / dt)] == 1 and alt[int(round(40.7 / dt))] == 0


@pytest.mark.parametrize("pid, seconds", [("gb-dc-lf", 900.0), ("gb-dm-hf", 1800.0), ("gb-dr-lf", 3600.0),
                                          ("nordic-fcrn", 3600.0)])
def test_required_energy_of_curve_products_is_the_duration_rule(pid, seconds):
    assert required_energy_mwh(load_product(pid), 3.0) == pytest.approx(3.0 * seconds / 3600.0)


@pytest.mark.parametrize("pid, seconds", [("nordic-ffr-49.7", 7.5), ("ds3-ffr", 8.0), ("ercot-ffr", 900.0)])
def test_required_energy_of_step_products_equals_the_integral_of_the_envelope(pid, seconds):
    """Hand values (Nordic: 5 s + 5 s ramp at 20 %/s = 7.5 s; DS3: 2-10 s; ERCOT 15 min) and the
    integral of required_power_mw over one activation agree."""
    p = load_product(pid)
    t, f = step_record(p.f_nominal_hz, p.response.trigger_hz - 0.05, t_step=1.0, duration=1000.0, dt=0.05)
    integral_mj = np.sum(required_power_mw(p, t, f, 2.0)[:-1] * np.diff(t))
    assert required_energy_mwh(p, 2.0) == pytest.approx(2.0 * seconds / 3600.0)
    # zero-order hold sums a ramp at its left edges: within one sample at full power of the exact
    assert integral_mj / 3600.0 == pytest.approx(required_energy_mwh(p, 2.0), abs=0.05 * 2.0 / 3600.0)


# --- test profiles -------------------------------------------------------------------------------

def test_piecewise_profile_steps_are_right_continuous_and_ramps_linear():
    p = load_product("gb-dc-lf")
    prof = p.test("ramp_-0.5Hz")
    f = profile_frequency_hz(prof, [0.0, 10.0, 12.5, 15.0, 30.0, 37.5, 40.0, 100.0], 50.0)
    np.testing.assert_allclose(f, [50.0, 50.0, 49.75, 49.5, 49.5, 49.75, 50.0, 50.0])
    step = profile_frequency_hz(p.test("step_-0.5Hz"), [9.999, 10.0, 39.999, 40.0], 50.0)
    np.testing.assert_allclose(step, [50.0, 49.5, 49.5, 50.0])
    t, f = prequalification_profile(p, "step_-0.5Hz", 0.01)
    assert t[0] == 0 and t[-1] == pytest.approx(60.0) and f[1000] == 49.5 and f[999] == 50.0


def test_sine_profile():
    data = raw("nordic-fcrn")
    data["test"] = [{"name": "sine", "kind": "sine", "duration_s": 100.0, "start_s": 10.0,
                     "amplitude_hz": 0.1, "period_s": 40.0, "cycles": 2}]
    data["unverified"] = [u for u in data["unverified"] if not u.startswith("test.")]
    p = product_from_dict(data)
    f = profile_frequency_hz(p.test("sine"), [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 90.0, 95.0], 50.0)
    np.testing.assert_allclose(f, [50.0, 50.0, 50.1, 50.0, 49.9, 50.0, 50.0, 50.0], atol=1e-12)
    with pytest.raises(ScenarioError, match="step_s"):
        prequalification_profile(p, "sine", 0.0)
    with pytest.raises(ScenarioError, match="no test 'nope'"):
        p.test("nope")


# --- scoring on responses that pass or fail by construction ------------------------------------

def by_name(records):
    return {r.name: r for r in records}


@pytest.mark.parametrize("pid", SHIPPED)
def test_exact_required_response_passes_every_shipped_test(pid):
    p = load_product(pid)
    for name in p.test_names():
        t, f = prequalification_profile(p, name, 0.01)
        req = required_power_mw(p, t, f, 5.0)
        records = score_delivery(p, t, f, req, 5.0)
        assert all(r.passed for r in records), (pid, name, [r for r in records if not r.passed])
        json.dumps([r.as_dict() for r in records], allow_nan=False)  # plain, finite JSON


@pytest.mark.parametrize("scale, ok", [(1.0, True), (0.96, True), (0.951, True), (0.949, False), (0.5, False)])
def test_scaled_delivery_passes_only_above_one_minus_tolerance(scale, ok):
    p = load_product("gb-dc-lf")
    t, f = prequalification_profile(p, "step_-0.35Hz", 0.01)
    req = required_power_mw(p, t, f, 10.0)
    rec = by_name(score_delivery(p, t, f, scale * req, 10.0))
    assert rec["delivery"].value == pytest.approx(scale)
    assert rec["delivery"].limit == pytest.approx(0.95)
    assert rec["delivery"].passed is ok and rec["activation"].passed is ok


@pytest.mark.parametrize("tau_s", [0.1, 0.26, 0.275, 0.5])
def test_dc_lagged_unit_passes_only_if_it_is_fast_enough_by_hand(tau_s):
    """A unit with 0.2 s delay and a first-order lag tau on a full DC-L step: the worst point is
    full activation (t = 1 s), where it delivers 1 - exp(-0.8/tau); it passes if that is >= 0.95,
    i.e. tau <= 0.8/ln(20) = 0.267 s (on the ramp before, the envelope is lower)."""
    p = load_product("gb-dc-lf")
    t, f = prequalification_profile(p, "step_-0.5Hz", 0.01)
    age = np.clip(t - 10.2, 0.0, None)
    delivered = 6.0 * (1.0 - np.exp(-age / tau_s))
    rec = by_name(score_delivery(p, t, f, delivered, 6.0))
    expected = 1.0 - np.exp(-0.8 / tau_s)
    assert rec["delivery"].value == pytest.approx(expected, rel=1e-9)
    assert rec["delivery"].passed is bool(tau_s <= 0.8 / np.log(20.0))
    assert rec["activation"].passed is (tau_s < 0.4)   # at 0.75 s: 1 - exp(-0.55/tau) vs 0.475


@pytest.mark.parametrize("delay_s, ok", [(0.0, True), (0.6, True), (0.7, True), (0.8, False)])
def test_nordic_ffr_delivery_delay_against_full_activation_time(delay_s, ok):
    """A unit that jumps to full power delay_s after the trigger and holds it 30 s; 49.5 Hz
    option: full by 0.7 s (nothing is required before, so it shows in ``delivery``)."""
    p = load_product("nordic-ffr-49.5")
    t, f = prequalification_profile(p, "step_49.4Hz", 0.01)
    delivered = np.where((t >= 10.0 + delay_s - 1e-9) & (t < 10.0 + delay_s + 30.0), 3.0, 0.0)
    rec = by_name(score_delivery(p, t, f, delivered, 3.0))
    assert rec["activation"].passed and rec["delivery"].passed is ok
    if not ok:
        assert "worst at t = 10.7 s: 0 MW delivered, 3 MW required" in rec["delivery"].note


@pytest.mark.parametrize("hold_s, ramp, ok", [(5.0, 0.2, True), (5.0, 0.25, False), (5.0, None, False),
                                               (30.0, None, True), (29.0, None, False)])
def test_nordic_ffr_support_time_and_deactivation_rate(hold_s, ramp, ok):
    """Full power from the trigger for 0.7 s + hold_s, then a ramp (fraction/s) or a stop."""
    p = load_product("nordic-ffr-49.5")
    t, f = prequalification_profile(p, "step_49.4Hz", 0.01)
    end = 10.0 + 0.7 + hold_s
    level = np.where(t < end, 1.0, 0.0) if ramp is None else np.clip(1.0 - ramp * (t - end), 0, 1)
    delivered = 2.0 * level * (t >= 10.0)
    records = score_delivery(p, t, f, delivered, 2.0)
    rec = by_name(records)
    assert all(r.passed for r in records) is ok
    if ok:
        assert ("30 s support" in rec["delivery"].note) is (hold_s == 30.0)
        assert ("ramp_down" in rec) is (hold_s == 5.0)
    if ramp is not None:
        assert rec["ramp_down"].value == pytest.approx(ramp) and rec["ramp_down"].limit == 0.2


@pytest.mark.parametrize("rebound_mw, ok", [(0.0, True), (0.5, True), (0.79, True), (0.81, False)])
def test_ds3_rebound_energy_rule(rebound_mw, ok):
    """Full 1 MW from the trigger to T+10 s (8 MJ over 2-10 s), then -rebound over 10-20 s."""
    p = load_product("ds3-ffr")
    t, f = prequalification_profile(p, "step_49.5Hz", 0.01)
    delivered = np.where((t >= 10.0) & (t < 20.0), 1.0, 0.0) - rebound_mw * ((t >= 20.0) & (t < 30.0))
    rec = by_name(score_delivery(p, t, f, delivered, 1.0))
    assert rec["rebound_energy"].limit == pytest.approx(8.0)
    assert rec["rebound_energy"].value == pytest.approx(10.0 * rebound_mw)
    assert rec["rebound_energy"].passed is ok and rec["delivery"].passed
    with pytest.raises(ScenarioError, match="rebound rule"):
        score_delivery(p, t[:2500], f[:2500], delivered[:2500], 1.0)


def test_high_frequency_product_needs_negative_delivery():
    p = load_product("gb-dc-hf")
    t, f = prequalification_profile(p, "step_+0.5Hz", 0.01)
    req = required_power_mw(p, t, f, 4.0)
    assert req.min() == pytest.approx(-4.0) and req.max() == 0
    assert all(r.passed for r in score_delivery(p, t, f, req, 4.0))
    assert not by_name(score_delivery(p, t, f, -req, 4.0))["delivery"].passed


def test_symmetric_product_scored_in_both_directions():
    p = load_product("nordic-fcrn")
    t, f = prequalification_profile(p, "steps_0.1Hz", 0.1)
    req = required_power_mw(p, t, f, 1.0)
    assert req.max() == pytest.approx(1.0) and req.min() == pytest.approx(-1.0)
    half_wrong = np.where(req < 0, 0.0, req)          # no response above nominal
    assert not by_name(score_delivery(p, t, f, half_wrong, 1.0))["delivery"].passed


def test_monitoring_interval_sees_only_its_instants():
    """Nordic FFR samples power every 100 ms: a 10-ms dropout between instants is not seen."""
    p = load_product("nordic-ffr-49.7")
    t, f = prequalification_profile(p, "step_49.6Hz", 0.01)
    req = required_power_mw(p, t, f, 1.0)
    unseen, seen = req.copy(), req.copy()
    unseen[1305] = 0.0   # t = 13.05 s
    seen[1400] = 0.0     # t = 14.00 s, a monitoring instant
    assert by_name(score_delivery(p, t, f, unseen, 1.0))["delivery"].passed
    assert not by_name(score_delivery(p, t, f, seen, 1.0))["delivery"].passed


def test_record_that_never_triggers_fails_the_activations_check():
    p = load_product("ercot-ffr")
    t = np.linspace(0, 10, 101)
    records = score_delivery(p, t, np.full_like(t, 60.0), np.zeros_like(t), 1.0)
    assert [(r.name, r.passed) for r in records] == [("activations", False)]
    assert set(records[0].as_dict()) >= {"name", "value", "limit", "margin", "pass"}


def test_scoring_input_errors():
    p = load_product("gb-dc-lf")
    t = np.linspace(0, 10, 11)
    with pytest.raises(ScenarioError, match="contracted_mw"):
        score_delivery(p, t, np.full(11, 49.5), np.zeros(11), 0.0)
    with pytest.raises(ScenarioError, match="delivered_mw"):
        score_delivery(p, t, np.full(11, 49.5), np.zeros(10), 1.0)
    with pytest.raises(ScenarioError, match="t_s"):
        score_delivery(p, t[::-1], np.full(11, 49.5), np.zeros(11), 1.0)


# --- a user's product file ----------------------------------------------------------------------

def test_user_product_file_by_path(tmp_path):
    text = (PRODUCT_DIR / "gb-dc-lf.toml").read_text().replace('id = "gb-dc-lf"', 'id = "my-dc"')
    text = text.replace("full_hz = 0.5", "full_hz = 0.4")
    path = tmp_path / "my_product.toml"
    path.write_text(text)
    for arg in (str(path), path):
        p = load_product(arg)
        assert p.id == "my-dc" and p.path == str(path)
        assert required_fraction(p, -0.4) == pytest.approx(1.0)
    with pytest.raises(ScenarioError, match="not found"):
        load_product(tmp_path / "missing.toml")
    with pytest.raises(ScenarioError, match="neither a shipped product id"):
        load_product("gb-dc-typo")
    bad = tmp_path / "bad.toml"
    bad.write_text("id = [")
    with pytest.raises(ScenarioError, match="invalid TOML"):
        load_product(bad)


# --- a product file with an error in each field is refused, naming the field --------------------

def mutate(data, path, value):
    keys = path.split(".")
    node = data
    for k in keys[:-1]:
        node = node[int(k)] if isinstance(node, list) else node[k]
    if value is DELETE:
        del node[keys[-1]]
    else:
        node[keys[-1]] = value
    return data


DELETE = object()
BAD_FIELDS = [
    # (base product, "path.in.toml", bad value, text the message must contain)
    ("gb-dc-lf", "id", "GB DC", "id = 'GB DC'"),
    ("gb-dc-lf", "id", DELETE, "id: missing"),
    ("gb-dc-lf", "name", 5, "name = 5"),
    ("gb-dc-lf", "operator", DELETE, "operator: missing"),
    ("gb-dc-lf", "direction", "sideways", "direction = 'sideways'"),
    ("gb-dc-lf", "f_nominal_hz", 55.0, "f_nominal_hz = 55.0"),
    ("gb-dc-lf", "notes", 3, "notes = 3"),
    ("gb-dc-lf", "unverified", ["response.nope"], "'response.nope' is not a field"),
    ("gb-dc-lf", "unverified", ["timing.reactivation_s"], "'timing.reactivation_s' is not set"),
    ("gb-dc-lf", "unverified", "scoring.tolerance", "unverified = 'scoring.tolerance'"),
    ("gb-dc-lf", "colour", "red", "colour: unknown key"),
    ("gb-dc-lf", "source", DELETE, "source: missing required section"),
    ("gb-dc-lf", "source", "NESO", "source = 'NESO': must be a table"),
    ("gb-dc-lf", "source.url", DELETE, "source.url: missing"),
    ("gb-dc-lf", "source.title", 1, "source.title = 1"),
    ("gb-dc-lf", "source.date_read", "16/12/2026", "source.date_read = '16/12/2026'"),
    ("gb-dc-lf", "source.publisher", "x", "source.publisher: unknown key"),
    ("gb-dc-lf", "source.read_via", 1, "source.read_via = 1: must be a string"),
    ("gb-dc-lf", "source.also_urls", "http://x", "source.also_urls = 'http://x': must be a list"),
    ("gb-dc-lf", "response", DELETE, "response: missing required section"),
    ("gb-dc-lf", "response.shape", "sigmoid", "response.shape = 'sigmoid'"),
    ("gb-dc-lf", "response.deadband_hz", -0.1, "response.deadband_hz = -0.1"),
    ("gb-dc-lf", "response.deadband_hz", "0.015", "response.deadband_hz = '0.015': must be a number"),
    ("gb-dc-lf", "response.knee_hz", 0.6, "response.knee_hz = 0.6"),
    ("gb-dc-lf", "response.knee_hz", DELETE, "response.knee_hz: missing required key for shape = 'two_slope'"),
    ("gb-dc-lf", "response.knee_fraction", 1.5, "response.knee_fraction = 1.5"),
    ("gb-dc-lf", "response.full_hz", 0.0, "response.full_hz = 0.0"),
    ("gb-dc-lf", "response.trigger_hz", 49.5, "response.trigger_hz = 49.5: not used for shape = 'two_slope'"),
    ("gb-dr-lf", "response.knee_hz", 0.1, "response.knee_hz = 0.1: not used for shape = 'droop'"),
    ("gb-dr-lf", "response.full_hz", 0.01, "response.full_hz = 0.01: must be > deadband_hz"),
    ("nordic-ffr-49.5", "response.trigger_hz", 50.2, "response.trigger_hz = 50.2: must be below"),
    ("nordic-ffr-49.5", "response.trigger_hz", DELETE, "response.trigger_hz: missing required key"),
    ("nordic-ffr-49.5", "response.deadband_hz", 0.1, "response.deadband_hz = 0.1: not used for shape = 'step'"),
    ("nordic-ffr-49.5", "direction", "both", "a step product responds to one side only"),
    ("gb-dc-lf", "timing", DELETE, "timing: missing required section"),
    ("gb-dc-lf", "timing.full_activation_s", -1.0, "timing.full_activation_s = -1.0"),
    ("gb-dc-lf", "timing.full_activation_s", DELETE, "timing.full_activation_s: missing"),
    ("gb-dc-lf", "timing.initiation_s", 2.0, "timing.initiation_s = 2.0: must be <= full_activation_s"),
    ("gb-dc-lf", "timing.partial_activation_s", 0.7, "timing.partial_activation_fraction: missing"),
    ("nordic-fcrd-up", "timing.partial_activation_s", 40.0, "timing.partial_activation_s = 40.0: must lie"),
    ("nordic-fcrd-up", "timing.partial_activation_fraction", 1.0, "timing.partial_activation_fraction = 1.0"),
    ("gb-dc-lf", "timing.ramp_down_max_fraction_per_s", 0.2, "timing.ramp_down_max_fraction_per_s = 0.2: not used"),
    ("gb-dc-lf", "timing.reactivation_s", 900.0, "timing.reactivation_s = 900.0: not used"),
    ("nordic-ffr-49.5", "timing.reactivation_s", -5.0, "timing.reactivation_s = -5.0"),
    ("nordic-ffr-49.5", "timing.ramp_down_max_fraction_per_s", 0.0, "timing.ramp_down_max_fraction_per_s = 0.0"),
    ("gb-dc-lf", "energy", DELETE, "energy: missing required section"),
    ("gb-dc-lf", "energy.sustain_s", 0.0, "energy.sustain_s = 0.0"),
    ("gb-dc-lf", "energy.sustain_without_ramp_limit_s", 30.0, "energy.sustain_without_ramp_limit_s = 30.0: only"),
    ("nordic-ffr-49.5", "energy.sustain_without_ramp_limit_s", 2.0, "energy.sustain_without_ramp_limit_s = 2.0: must be >="),
    ("ds3-ffr", "energy.rebound_gain_window_s", DELETE, "energy.rebound_gain_window_s: missing"),
    ("ds3-ffr", "energy.rebound_loss_window_s", [20.0, 10.0], "energy.rebound_loss_window_s = [20.0, 10.0]"),
    ("ds3-ffr", "energy.rebound_loss_window_s", [10.0, 20.0, 30.0], "energy.rebound_loss_window_s = [10.0, 20.0, 30.0]"),
    ("ds3-ffr", "energy.rebound_gain_window_s", [-2.0, 10.0], "energy.rebound_gain_window_s[0] = -2.0"),
    ("gb-dc-lf", "scoring.tolerance", 1.0, "scoring.tolerance = 1.0"),
    ("gb-dc-lf", "scoring.tolerance", "5%", "scoring.tolerance = '5%'"),
    ("gb-dc-lf", "scoring.monitoring_interval_s", 0.0, "scoring.monitoring_interval_s = 0.0"),
    ("gb-dc-lf", "scoring.window", 1.0, "scoring.window: unknown key"),
    ("gb-dc-lf", "provenance.response.nope", "x", "provenance.response.nope: not a field"),
    ("gb-dc-lf", "provenance.energy.sustain_s", 3, "provenance: must be a table"),
    ("gb-dc-lf", "test", "step", "test = 'step'"),
    ("gb-dc-lf", "test.0.kind", "square", "test[step_-0.5Hz].kind = 'square'"),
    ("gb-dc-lf", "test.0.name", DELETE, "test[0].name: missing"),
    ("gb-dc-lf", "test.1.name", "step_-0.5Hz", "names must be unique"),
    ("gb-dc-lf", "test.0.duration_s", 30.0, "test[step_-0.5Hz].time_s[4] = 40.0: must be <= duration_s"),
    ("gb-dc-lf", "test.0.time_s", [0.0, 10.0, 5.0, 40.0, 40.0], "test[step_-0.5Hz].time_s[2] = 5.0"),
    ("gb-dc-lf", "test.0.time_s", [0.0, -1.0], "test[step_-0.5Hz].time_s[1] = -1.0"),
    ("gb-dc-lf", "test.0.frequency_hz", [50.0, 49.5], "test[step_-0.5Hz].frequency_hz: needs >= 2 points, as many"),
    ("gb-dc-lf", "test.0.frequency_hz", [50.0, 50.0, 30.0, 30.0, 50.0], "test[step_-0.5Hz].frequency_hz[2] = 30: more than 5 Hz"),
    ("gb-dc-lf", "test.0.period_s", 10.0, "test[step_-0.5Hz].period_s = 10.0: not used for kind = 'piecewise'"),
    ("gb-dc-lf", "test.0.speed", 1.0, "test[step_-0.5Hz].speed: unknown key"),
    ("gb-dc-lf", "test.0.description", 2, "test[step_-0.5Hz].description = 2: must be a string"),
]


@pytest.mark.parametrize("pid, path, value, message", BAD_FIELDS, ids=[f"{b[0]}:{b[1]}" for b in BAD_FIELDS])
def test_product_file_with_an_error_is_refused_naming_the_field(pid, path, value, message):
    data = copy.deepcopy(raw(pid))
    if path.startswith("provenance."):
        data["provenance"][path.split(".", 1)[1]] = value
    else:
        mutate(data, path, value)
    with pytest.raises(ScenarioError) as err:
        product_from_dict(data)
    assert message in str(err.value)


SINE_ERROR_FIELDS = ("period_s", "cycles", "time_s", "amplitude_hz", "centre_hz", "start_s")


def test_every_schema_field_has_a_refused_file_case():
    from dcffr.products.docs import SCHEMA_SECTIONS

    covered = {path.rsplit(".", 1)[-1] for _, path, _, _ in BAD_FIELDS} | set(SINE_ERROR_FIELDS)
    for _, cls in SCHEMA_SECTIONS:
        for f in dataclasses.fields(cls):
            if f.metadata:
                assert f.name in covered, f"no refused-file case for {cls.__name__}.{f.name}"


def test_sine_profile_errors():
    data = raw("nordic-fcrn")
    data["unverified"] = [u for u in data["unverified"] if not u.startswith("test.")]
    base = {"name": "s", "kind": "sine", "duration_s": 100.0, "amplitude_hz": 0.1, "period_s": 40.0,
            "cycles": 2}
    for change, message in (({"period_s": DELETE}, "test[s].period_s: missing required key for kind = 'sine'"),
                            ({"cycles": 3}, "test[s].cycles = 3.0: the sine ends at 120 s"),
                            ({"time_s": [0.0, 1.0]}, "test[s].time_s = (0.0, 1.0): not used for kind = 'sine'"),
                            ({"amplitude_hz": 6.0}, "test[s].amplitude_hz = 6.0"),
                            ({"centre_hz": -50.0}, "test[s].centre_hz = -50.0"),
                            ({"centre_hz": 49.0, "amplitude_hz": 4.5}, "test[s].centre_hz, amplitude_hz: the sine spans 44.5-53.5 Hz"),
                            ({"start_s": -1.0}, "test[s].start_s = -1.0")):
        test = {k: v for k, v in {**base, **change}.items() if v is not DELETE}
        with pytest.raises(ScenarioError, match=None) as err:
            product_from_dict({**data, "test": [test]})
        assert message in str(err.value)


def test_unset_tolerance_is_marked_unverified_but_a_set_one_is_not():
    data = raw("nordic-ffr-49.5")
    data["unverified"] = [u for u in data["unverified"] if u != "scoring.tolerance"]
    assert load_product("nordic-ffr-49.5").is_unverified("scoring.tolerance")
    assert product_from_dict(copy.deepcopy(data)).is_unverified("scoring.tolerance")
    data["scoring"]["tolerance"] = 0.1
    p = product_from_dict(data)
    assert not p.is_unverified("scoring.tolerance") and p.scoring.tolerance == 0.1
    assert dataclasses.replace(p).scoring.tolerance == 0.1


def test_curve_array_form_compiles_with_numba_and_matches():
    """The flat-array form the kernels will take gives the same curve, compiled or not."""
    numba = pytest.importorskip("numba")
    from dcffr.products import curve_array, fraction_from_curve

    compiled = numba.njit(fraction_from_curve)
    df = np.linspace(-1.2, 1.2, 2401)
    for pid in SHIPPED:
        p = load_product(pid)
        np.testing.assert_array_equal(compiled(curve_array(p), df), required_fraction(p, df))
