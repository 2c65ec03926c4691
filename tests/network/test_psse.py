"""PSS/E v33 RAW/DYR reader: the bundled case, and clear file:line errors for bad input."""

from pathlib import Path

import pytest

from dcffr.io.psse import CaseFormatError, read_dyr, read_raw
from dcffr.network import CaseDataError, ieee39_paths, load_case

RAW, DYR = ieee39_paths()


def test_bundled_raw_counts():
    case = read_raw(RAW)
    assert case.base_mva == 100.0 and case.frequency_hz == 60.0
    assert len(case.buses) == 39
    assert len(case.loads) == 19
    assert len(case.generators) == 14          # 10 synchronous units + 4 wind units
    assert len(case.branches) == 34
    assert len(case.transformers) == 12
    assert [s.binit_mvar for s in case.switched_shunts] == [100.0, 200.0]
    wind = sorted(g.bus for g in case.generators if g.bus < 30)
    assert wind == [2, 10, 20, 25]
    assert sum(g.pg_mw for g in case.generators if g.bus < 30) == pytest.approx(700.0)
    g30 = [g for g in case.generators if g.bus == 30][0]
    assert (g30.zr_pu, g30.zx_pu, g30.mbase_mva) == (1.4e-3, 7.92e-3, 275.0)
    xf = [t for t in case.transformers if (t.from_bus, t.to_bus) == (31, 6)][0]
    assert xf.tap_ratio == pytest.approx(0.9) and xf.x_pu == pytest.approx(0.025)


def test_bundled_dyr():
    d = read_dyr(DYR)
    assert [r.model for r in d.records].count("GENCLS") == 10
    assert [r.model for r in d.records].count("TGOV1") == 10
    g39 = [r for r in d.records if r.model == "GENCLS" and r.bus == 39][0]
    assert g39.params == {"H": 50.0, "D": 0.0}
    t30 = [r for r in d.records if r.model == "TGOV1" and r.bus == 30][0]
    assert t30.params["VMAX"] == 1.01 and t30.params["T3"] == 2.1


def _edit(tmp_path, src, name, fn):
    lines = Path(src).read_text().splitlines()
    lines = fn(lines)
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n")
    return p


def _expect(path, line, fragment, reader=read_raw):
    with pytest.raises(CaseFormatError) as exc:
        reader(path)
    msg = str(exc.value)
    assert msg.startswith(f"{path}:{line}:" if line else f"{path}"), msg
    assert fragment in msg, msg
    return exc.value


def _find(lines, start):
    return next(i for i, ln in enumerate(lines) if ln.lstrip().startswith(start))


def test_non_numeric_field_names_file_and_line(tmp_path):
    def bad(lines):
        i = _find(lines, "18,'LOAD18")
        lines[i] = lines[i].replace("345.0000", "34x.0")
        return lines
    p = _edit(tmp_path, RAW, "bad.raw", bad)
    i = _find(Path(p).read_text().splitlines(), "18,'LOAD18")
    err = _expect(p, i + 1, "BASKV")
    assert err.line == i + 1 and err.path == str(p)


def test_too_many_fields(tmp_path):
    def bad(lines):
        i = _find(lines, "3,'1 ',1,")
        lines[i] = lines[i] + ",1,2,3,4"
        return lines
    p = _edit(tmp_path, RAW, "bad.raw", bad)
    i = _find(Path(p).read_text().splitlines(), "3,'1 ',1,")
    _expect(p, i + 1, "at most 14 are defined")


def test_missing_q_record(tmp_path):
    p = _edit(tmp_path, RAW, "noq.raw", lambda ls: [ln for ln in ls if ln.strip() != "Q"])
    _expect(p, None, "'Q' not found")


def test_wrong_version(tmp_path):
    p = _edit(tmp_path, RAW, "v34.raw", lambda ls: [ls[0].replace(" 33,", " 34,", 1)] + ls[1:])
    _expect(p, 1, "REV = 34")


def test_unknown_bus_reference(tmp_path):
    def bad(lines):
        i = _find(lines, "18,'1 ',1,")
        lines[i] = lines[i].replace("18,'1 '", "99,'1 '", 1)
        return lines
    p = _edit(tmp_path, RAW, "bad.raw", bad)
    i = _find(Path(p).read_text().splitlines(), "99,'1 ',1,")
    _expect(p, i + 1, "bus 99")


def test_three_winding_transformer_unsupported(tmp_path):
    def bad(lines):
        i = _find(lines, "2,    30,     0,")
        lines[i] = lines[i].replace("2,    30,     0,", "2,    30,     1,", 1)
        return lines
    p = _edit(tmp_path, RAW, "bad.raw", bad)
    i = _find(Path(p).read_text().splitlines(), "2,    30,     1,")
    _expect(p, i + 1, "three-winding")


def test_unsupported_section_data(tmp_path):
    def bad(lines):
        i = _find(lines, "0 / END OF FACTS DEVICE DATA")
        lines.insert(i, "  'F1', 1, 2, 1")
        return lines
    p = _edit(tmp_path, RAW, "bad.raw", bad)
    i = _find(Path(p).read_text().splitlines(), "'F1'")
    _expect(p, i + 1, "unsupported facts data")


def test_dyr_unknown_model(tmp_path):
    p = _edit(tmp_path, DYR, "bad.dyr", lambda ls: ls + ["30 'ESST1A' 1 1 2 3 /"])
    _expect(p, 21, "unsupported dynamic model 'ESST1A'", reader=read_dyr)


def test_dyr_wrong_parameter_count(tmp_path):
    def bad(lines):
        lines[10] = "30 'TGOV1' 1  0.05 0.5 1.01 0.0 1.0 2.1 /"
        return lines
    p = _edit(tmp_path, DYR, "bad.dyr", bad)
    _expect(p, 11, "expected 7 parameters", reader=read_dyr)


def test_dyr_multiline_record_and_unterminated(tmp_path):
    p = tmp_path / "multi.dyr"
    p.write_text("30 'GENCLS' 1\n   4.0\n   0.0 /\n")
    assert read_dyr(p).records[0].params == {"H": 4.0, "D": 0.0}
    q = tmp_path / "open.dyr"
    q.write_text("30 'GENCLS' 1 4.0 0.0 /\n31 'GENCLS' 1 4.0 0.0\n")
    _expect(q, 2, "not terminated", reader=read_dyr)


def test_dyr_record_for_unknown_generator(tmp_path):
    p = _edit(tmp_path, DYR, "bad.dyr", lambda ls: ls + ["18 'GENCLS' 1 4.0 0.0 /"])
    with pytest.raises(CaseFormatError, match=r"bad.dyr:21: GENCLS record for generator 18"):
        load_case(RAW, p)


def test_genrou_needs_opt_in(tmp_path):
    def genrou(lines):
        lines[0] = "30 'GENROU' 1 7.0 0.03 0.7 0.05 15.88 0 1.8 1.7 0.3 0.55 0.25 0.2 0.1 0.3 /"
        return lines
    p = _edit(tmp_path, DYR, "genrou.dyr", genrou)
    with pytest.raises(CaseDataError, match="GENROU at bus 30"):
        load_case(RAW, p)
    case = load_case(RAW, p, genrou_as_classical=True)
    assert case.machines[0].xdp_pu == 0.3 and case.machines[0].model == "GENROU"


def test_missing_file():
    with pytest.raises(CaseFormatError, match="cannot read file"):
        read_raw("/nonexistent/case.raw")


def _add_isolated_bus(lines, with_load_status):
    i = _find(lines, "0 / END OF BUS DATA")
    lines.insert(i, "    40,'ISLAND      ', 345.0000,4,   1,   1,   2,1.00000,   0.0000,1.05,0.95,1.10000,0.90000")
    j = _find(lines, "0 / END OF LOAD DATA")
    lines.insert(j, f"    40,'1 ',{with_load_status},   1,   1,   50.000,   10.000,     0.000,     0.000,     0.000,     0.000,   1,1,0")
    return lines


def test_isolated_bus_dropped(tmp_path):
    from dcffr.network.powerflow import solve_power_flow
    p = _edit(tmp_path, RAW, "iso.raw", lambda ls: _add_isolated_bus(ls, 0))
    case = load_case(p, DYR)
    assert case.n_bus == 39 and 40 not in case.bus_numbers
    assert solve_power_flow(case).max_mismatch_pu < 1e-10


def test_in_service_load_at_isolated_bus_rejected(tmp_path):
    p = _edit(tmp_path, RAW, "iso.raw", lambda ls: _add_isolated_bus(ls, 1))
    i = _find(Path(p).read_text().splitlines(), "40,'1 ',1,")
    _expect(p, i + 1, "in-service load at isolated bus 40")
