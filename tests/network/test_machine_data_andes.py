"""Detailed machine data (GENROU, IEEEX1, SEXS, IEEEST, governors) against ANDES's own reading
of the same RAW + DYR, on ANDES's system base (live: runs when ANDES is importable).

This checks the reader and the per-unit semantics of :mod:`dcffr.network.case` (pu on
MBASE, saturation constants) against an independent implementation of PSS/E's formats.
"""

import warnings

import numpy as np
import pytest

from dcffr.network import DyrDataWarning, ieee39_paths, load_case
from dcffr.network.case import Ieeex1, quadratic_saturation

andes = pytest.importorskip("andes")

RAW, _ = ieee39_paths()
CASES = RAW.parent


@pytest.fixture(scope="module", params=["ieee39_full.dyr", "ieee39_sexs_ieeeg1.dyr"])
def pair(request):
    dyr = CASES / request.param
    andes.config_logger(stream_level=40)
    ss = andes.load(str(RAW), addfile=str(dyr), no_output=True, default_config=True)
    ss.PFlow.run()
    ss.TDS.init()                      # computes the services (saturation A, B, ...)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DyrDataWarning)
        case = load_case(RAW, dyr, detailed_machines=True)
    return ss, case


def _by_bus(case, records):
    return {int(case.bus_numbers[case.gen_bus[r.gen]]): r for r in records}


def test_genrou_on_system_base(pair):
    ss, case = pair
    sb = case.base_mva
    gen = _by_bus(case, case.genrou)
    mach = _by_bus(case, case.machines)
    for k, bus in enumerate(ss.GENROU.bus.v):
        g, m = gen[int(bus)], mach[int(bus)]
        to_sys = sb / case.gen_mbase_mva[g.gen]               # impedance MBASE -> system base
        assert ss.GENROU.M.v[k] == pytest.approx(2 * m.inertia_h_s / to_sys, rel=1e-12)
        assert ss.GENROU.ra.v[k] == pytest.approx(m.ra_pu * to_sys, rel=1e-12)
        for ours, theirs in ((g.xd_pu, "xd"), (g.xq_pu, "xq"), (g.xdp_pu, "xd1"),
                             (g.xqp_pu, "xq1"), (g.xdpp_pu, "xd2"), (g.xdpp_pu, "xq2"),
                             (g.xl_pu, "xl")):
            assert getattr(ss.GENROU, theirs).v[k] == pytest.approx(ours * to_sys, rel=1e-12)
        assert (ss.GENROU.Td10.v[k], ss.GENROU.Td20.v[k], ss.GENROU.Tq10.v[k],
                ss.GENROU.Tq20.v[k]) == (g.td0p_s, g.td0pp_s, g.tq0p_s, g.tq0pp_s)


def test_exciters(pair):
    ss, case = pair
    exc = _by_bus(case, case.exciters)
    if all(isinstance(e, Ieeex1) for e in exc.values()):
        m = ss.IEEEX1
        for k, syn in enumerate(m.syn.v):
            e = exc[int(ss.GENROU.get("bus", syn))]
            assert (m.TR.v[k], m.KA.v[k], m.TA.v[k], m.TB.v[k], m.TC.v[k], m.VRMAX.v[k],
                    m.VRMIN.v[k], m.KE.v[k], m.TE.v[k], m.KF1.v[k], m.TF1.v[k]) == (
                e.tr_s, e.ka_pu, e.ta_s, e.tb_s, e.tc_s, e.vrmax_pu, e.vrmin_pu, e.ke_pu,
                e.te_s, e.kf_pu, e.tf1_s)
            a, b = quadratic_saturation(e.e1_pu, e.se1, e.e2_pu, e.se2)
            assert (m.SAT_A.v[k], m.SAT_B.v[k]) == pytest.approx((a, b), rel=1e-9, abs=1e-12)
    else:
        m = ss.SEXS
        for k, syn in enumerate(m.syn.v):
            e = exc[int(ss.GENROU.get("bus", syn))]
            assert (m.TATB.v[k], m.TB.v[k], m.K.v[k], m.TE.v[k], m.EMIN.v[k],
                    m.EMAX.v[k]) == (e.ta_over_tb, e.tb_s, e.k_pu, e.te_s, e.emin_pu, e.emax_pu)
            assert m.TA.v[k] == pytest.approx(e.ta_s)


def test_stabilisers(pair):
    ss, case = pair
    pss = _by_bus(case, case.stabilisers)
    assert ss.IEEEST.n == len(pss)
    for k, avr in enumerate(ss.IEEEST.avr.v):
        syn = ss.IEEEX1.get("syn", avr)
        s = pss[int(ss.GENROU.get("bus", syn))]
        assert ss.IEEEST.MODE.v[k] == s.input_code
        assert ss.IEEEST.KS.v[k] == s.ks_pu
        assert (ss.IEEEST.T4.v[k], ss.IEEEST.T5.v[k], ss.IEEEST.T6.v[k]) == (s.t4_s, s.t5_s,
                                                                            s.t6_s)
        assert (ss.IEEEST.LSMAX.v[k], ss.IEEEST.LSMIN.v[k]) == (s.lsmax_pu, s.lsmin_pu)
        # ANDES replaces VCU = 0 / VCL = 0 by +-999 ("no cutoff"), here +-inf
        assert np.sign(ss.IEEEST.VCUr.v[k]) == 1 and np.isinf(s.vcu_pu) == (ss.IEEEST.VCU.v[k] == 0)
        assert np.sign(ss.IEEEST.VCLr.v[k]) == -1 and np.isinf(s.vcl_pu) == (ss.IEEEST.VCL.v[k] == 0)


def test_governors_on_system_base(pair):
    ss, case = pair
    gov = _by_bus(case, case.governors)
    sb = case.base_mva
    for mdl in (ss.TGOV1, ss.IEEEG1):
        for k, syn in enumerate(mdl.syn.v):
            g = gov[int(ss.GENROU.get("bus", syn))]
            to_sys = case.gen_mbase_mva[g.gen] / sb                 # power MBASE -> system
            if g.model == "TGOV1":
                r, t1, vmax, vmin, t2, t3, dt = g.params
                assert mdl.R.v[k] == pytest.approx(r / to_sys, rel=1e-12)
                assert (mdl.VMAX.v[k], mdl.VMIN.v[k]) == pytest.approx((vmax * to_sys,
                                                                        vmin * to_sys))
                assert (mdl.T1.v[k], mdl.T2.v[k], mdl.T3.v[k]) == (t1, t2, t3)
            else:
                assert mdl.PMAX.v[k] == pytest.approx(g.params[6] * to_sys, rel=1e-12)
                assert mdl.K.v[k] == pytest.approx(g.params[0] * to_sys, rel=1e-12)   # 1/R
