"""Small compiled building blocks of the network kernel, each against numpy."""

import math

import numpy as np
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
