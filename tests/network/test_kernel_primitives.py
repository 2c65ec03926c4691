"""Small compiled building blocks of the network kernel, each against numpy."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from dcffr.kernels import network as network_kernel


def test_lu_inverse_and_matvec_match_numpy():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(12, 12)) + 12 * np.eye(12)
    b = rng.normal(size=12)
    lu = a.copy()
    piv = np.zeros(12, dtype=np.int64)
    assert network_kernel.lu_factor(lu, piv)
    inv = np.zeros_like(a)
    network_kernel.lu_inverse(lu, piv, inv)
    assert np.allclose(inv, np.linalg.inv(a), atol=1e-12)
    out = np.zeros(12)
    network_kernel.matvec(inv, b, out)
    assert np.allclose(out, np.linalg.solve(a, b), atol=1e-12)


def test_lu_factor_detects_singular():
    a = np.ones((3, 3))
    assert not network_kernel.lu_factor(a, np.zeros(3, dtype=np.int64))


@settings(max_examples=200, deadline=None)
@given(a=st.floats(-50, 50), d=st.floats(-1.0, 1.0))
def test_rotation_matches_trig(a, d):
    c, s = network_kernel._rotate(math.cos(a), math.sin(a), d)
    assert abs(c - math.cos(a + d)) < 1e-14 and abs(s - math.sin(a + d)) < 1e-14


def test_real_and_complex_mismatch_and_machine_power_agree():
    rng = np.random.default_rng(5)
    nn, nm = 6, 3
    y_full = rng.normal(size=(nn + nm, nn + nm)) + 1j * rng.normal(size=(nn + nm, nn + nm))
    yv = np.concatenate([rng.uniform(-0.3, 0.3, nn), rng.uniform(0.9, 1.1, nn)])
    e = rng.uniform(0.9, 1.2, nm) * np.exp(1j * rng.uniform(-0.5, 0.5, nm))
    zip_ = rng.uniform(0, 1, (nn, 6))
    pgen = rng.uniform(0, 1, nn)
    qgen = rng.uniform(0, 1, nn)
    pv = np.array([0, 1, 0, 0, 1, 0], dtype=np.int64)
    vset = rng.uniform(0.95, 1.05, nn)
    pdc = rng.uniform(0, 0.1, nn)
    f1 = np.zeros(2 * nn)
    e1 = network_kernel.network_mismatch(y_full, yv, e, zip_, pgen, qgen, pv, vset, pdc,
                             np.zeros(nn, complex), np.zeros(nn, complex), f1)
    vr = np.zeros(nn + nm)
    vi = np.zeros(nn + nm)
    vr[nn:], vi[nn:] = e.real, e.imag
    network_kernel._bus_voltages(yv, nn, np.cos(yv[:nn]), np.sin(yv[:nn]), vr, vi)
    f2 = np.zeros(2 * nn)
    e2 = network_kernel.network_mismatch_re(np.ascontiguousarray(y_full.real),
                                np.ascontiguousarray(y_full.imag), yv, zip_, pgen, qgen, pv,
                                vset, pdc, vr, vi, f2)
    assert np.allclose(f1, f2, atol=1e-12) and abs(e1 - e2) < 1e-12
    v = vr[:nn] + 1j * vi[:nn]
    pe1 = (e * np.conj(y_full[nn:, :nn] @ v + y_full[nn:, nn:] @ e)).real
    pe2 = np.zeros(nm)
    network_kernel.machine_power_re(np.ascontiguousarray(y_full.real), np.ascontiguousarray(y_full.imag),
                        vr, vi, np.ones(nm, dtype=np.int64), nn, pe2)
    assert np.allclose(pe1, pe2, atol=1e-12)


def test_jacobian_matches_finite_differences():
    rng = np.random.default_rng(7)
    nn, nm = 5, 2
    y_full = rng.normal(size=(nn + nm, nn + nm)) + 1j * rng.normal(size=(nn + nm, nn + nm))
    yv = np.concatenate([rng.uniform(-0.3, 0.3, nn), rng.uniform(0.9, 1.1, nn)])
    e = np.exp(1j * rng.uniform(-0.5, 0.5, nm))
    zip_ = rng.uniform(0, 1, (nn, 6))
    pv = np.array([0, 1, 0, 0, 0], dtype=np.int64)
    args = (zip_, np.zeros(nn), np.zeros(nn), pv, np.ones(nn), np.zeros(nn))

    def f(yy):
        out = np.zeros(2 * nn)
        network_kernel.network_mismatch(y_full, yy, e, *args, np.zeros(nn, complex), np.zeros(nn, complex), out)
        return out
    v = np.zeros(nn, complex)
    cur = np.zeros(nn, complex)
    network_kernel.network_mismatch(y_full, yv, e, *args, v, cur, np.zeros(2 * nn))
    jac = np.zeros((2 * nn, 2 * nn))
    fu = np.zeros((2 * nn, nm + nn))
    network_kernel.network_jacobian(y_full, yv, e, zip_, pv, v, cur, jac, fu)
    num = np.zeros_like(jac)
    for k in range(2 * nn):
        dy = np.zeros(2 * nn)
        dy[k] = 1e-7
        num[:, k] = (f(yv + dy) - f(yv - dy)) / 2e-7
    assert np.allclose(jac, num, atol=1e-6)


def test_load_step_adds_its_size_at_the_pre_event_voltage_for_every_load_model():
    """After a load step the bus load polynomial evaluated at the pre-event |V| is larger by
    exactly the step (docs/network.md §4), whichever load model converts it."""
    v0 = np.array([0.97, 1.03])
    for model in (network_kernel.LM_POWER, network_kernel.LM_CURRENT,
                  network_kernel.LM_IMPEDANCE):
        zip_ = np.array([[0.5, 0.2, 0.1, 0.1, 0.0, 0.0], [0.3, 0.0, 0.0, 0.0, 0.0, 0.0]])
        before = zip_[1, 0] + zip_[1, 1] * v0[1] + zip_[1, 2] * v0[1] ** 2
        refresh = network_kernel._apply_event(
            network_kernel.EV_LOAD_STEP, 1, 0.25, 0.0, model, v0, np.ones(3, dtype=np.int64),
            np.zeros(2), np.zeros(2), np.zeros(2, dtype=np.int64), zip_, np.zeros(3))
        after = zip_[1, 0] + zip_[1, 1] * v0[1] + zip_[1, 2] * v0[1] ** 2
        assert after - before == pytest.approx(0.25, abs=1e-15)
        assert zip_[1, 3:].tolist() == [0.0, 0.0, 0.0]          # P only
        assert refresh == (model != network_kernel.LM_POWER)    # V-dependent: new Jacobian


def test_trips_and_mechanical_step_change_only_their_target():
    in_service = np.ones(3, dtype=np.int64)
    p_gen, q_gen = np.array([0.0, 2.5]), np.array([0.0, 0.4])
    pv_units = np.array([0, 1], dtype=np.int64)
    pm_step = np.zeros(3)
    args = (network_kernel.LM_POWER, np.ones(2), in_service, p_gen, q_gen, pv_units,
            np.zeros((2, 6)), pm_step)
    assert network_kernel._apply_event(network_kernel.EV_MACHINE_TRIP, 2, 0.0, 0.0, *args)
    assert in_service.tolist() == [1, 1, 0]
    assert network_kernel._apply_event(network_kernel.EV_STATIC_TRIP, 1, 2.5, 0.4, *args)
    assert p_gen.tolist() == [0.0, 0.0] and q_gen.tolist() == [0.0, 0.0]
    assert pv_units.tolist() == [0, 0]                       # the bus loses its voltage control
    assert not network_kernel._apply_event(network_kernel.EV_MECH_STEP, 0, 0.12, 0.0, *args)
    assert pm_step.tolist() == [0.12, 0.0, 0.0]
    assert network_kernel._apply_event(network_kernel.EV_LINE_TRIP, 4, 0.0, 0.0, *args)


def test_tgov1_settles_on_its_droop_line():
    """TGOV1 at a constant speed deviation dw: its states' steady state (derivatives 0) gives
    P_m = P_m0 - dw / R - Dt dw (PSS/E TGOV1, closed form)."""
    from dcffr.kernels.common import GOV_TGOV1, N_GOV_PAR, TG_DT, TG_R, TG_T1, TG_T2, TG_T3, \
        TG_VMAX, TG_VMIN
    par = np.zeros((1, N_GOV_PAR))
    par[0, [TG_R, TG_T1, TG_VMAX, TG_VMIN, TG_T2, TG_T3, TG_DT]] = [0.05, 0.5, 1.2, 0.0, 2.1,
                                                                      7.0, 0.1]
    kind = np.array([GOV_TGOV1])
    recip = network_kernel._governor_recip(kind, par)
    pm0, dw = 0.8, -0.002
    steady = pm0 - dw / 0.05
    x = np.array([steady, steady])
    dx = np.zeros(2)
    pm = network_kernel._governor(GOV_TGOV1, par, recip, 0, x, dx, 0, dw, pm0)
    assert np.abs(dx).max() < 1e-15
    assert pm == pytest.approx(steady - 0.1 * dw, abs=1e-15)
    dx[:] = 0.0                                              # at rest before the deviation
    network_kernel._governor(GOV_TGOV1, par, recip, 0, np.array([pm0, pm0]), dx, 0, dw, pm0)
    assert dx[0] == pytest.approx((steady - pm0) / 0.5) and dx[1] == 0.0


def test_linearisation_matches_re_solved_network():
    """``refresh_linearisation``'s sensitivities dy/du and dP_e/du against finite differences
    of the network re-solved by scipy (u = rotor angles, then an extra draw at each bus)."""
    from scipy.optimize import fsolve
    rng = np.random.default_rng(11)
    nn, nm = 5, 2
    n = nn + nm
    y_full = (rng.normal(size=(n, n)) + 1j * rng.normal(size=(n, n))) * 0.3
    y_full += np.diag(1.0 - 8j * np.ones(n))
    y0 = np.concatenate([rng.uniform(-0.2, 0.2, nn), rng.uniform(0.95, 1.05, nn)])
    delta = rng.uniform(-0.3, 0.3, nm)
    emf = rng.uniform(1.0, 1.1, nm)
    zip_ = rng.uniform(0, 0.5, (nn, 6))
    pv = np.array([0, 1, 0, 0, 0], dtype=np.int64)
    vset = y0[nn:].copy()

    def mismatch(yy, dd, draw, pgen, qgen):
        out = np.zeros(2 * nn)
        network_kernel.network_mismatch(y_full, yy, emf * np.exp(1j * dd), zip_, pgen, qgen, pv,
                                        vset, draw, np.zeros(nn, complex), np.zeros(nn, complex),
                                        out)
        return out

    f0 = mismatch(y0, delta, np.zeros(nn), np.zeros(nn), np.zeros(nn))
    pgen, qgen = f0[:nn], np.where(pv > 0, 0.0, f0[nn:])     # y0 solves the network exactly

    def machine_power(yy, dd):
        v = yy[nn:] * np.exp(1j * yy[:nn])
        e = emf * np.exp(1j * dd)
        return (e * np.conj(y_full[nn:, :nn] @ v + y_full[nn:, nn:] @ e)).real

    nx, nu = 2 * nn, nm + nn
    work = dict(v=np.zeros(nn, complex), cur=np.zeros(nn, complex), jac=np.zeros((nx, nx)),
                piv=np.zeros(nx, dtype=np.int64), jinv=np.zeros((nx, nx)),
                fu=np.zeros((nx, nu)), pey=np.zeros((nm, nx)), ped=np.zeros((nm, nm)))
    sens, kpe = np.zeros((nx, nu)), np.zeros((nm, nu))
    assert network_kernel.refresh_linearisation(
        y_full, y0.copy(), emf * np.exp(1j * delta), zip_, pv, np.ones(nm, dtype=np.int64),
        *work.values(), sens, kpe, np.arange(nu, dtype=np.int64))
    eps = 1e-5

    def solved(c, sign):
        dd, draw = delta.copy(), np.zeros(nn)
        if c < nm:
            dd[c] += sign * eps
        else:
            draw[c - nm] += sign * eps
        y1 = fsolve(mismatch, y0, args=(dd, draw, pgen, qgen), xtol=1e-13)
        assert np.abs(mismatch(y1, dd, draw, pgen, qgen)).max() < 1e-12
        return y1, machine_power(y1, dd)

    for c in range(nu):                       # central differences, error O(eps^2)
        (y_hi, pe_hi), (y_lo, pe_lo) = solved(c, 1.0), solved(c, -1.0)
        scale = np.abs(sens[:, c]).max()
        assert np.abs((y_hi - y_lo) / (2 * eps) - sens[:, c]).max() < 2e-4 * scale, c
        assert np.abs((pe_hi - pe_lo) / (2 * eps) - kpe[:, c]).max() < 2e-4 * scale, c
    assert np.abs(sens).max() > 0.1 and np.abs(kpe).max() > 0.1    # not a trivial network
