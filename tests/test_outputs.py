"""The output schema covers every name the kernels produce, in order, and the docs are current."""

from pathlib import Path

from dcffr.outputs import SECTIONS, output_tables_markdown
from tests.conftest import make_scenario

ROOT = Path(__file__).resolve().parents[1]


def test_schema_covers_every_kernel_name_in_order():
    for title, rows, names in SECTIONS:
        schema = [r.name for r in rows if not r.name.startswith("bus_")]
        assert tuple(schema) == tuple(names), title
        assert all(r.unit and r.meaning for r in rows), title


def test_schema_names_are_what_a_run_writes():
    from dcffr import simulate

    res = simulate(make_scenario(simulation={"duration_s": 10.0, "step_s": 0.01},
                                 datacenter={"name": "dc"}))
    documented = {r.name for _, rows, _ in SECTIONS for r in rows}
    assert set(res.timeseries(0).columns) <= documented
    assert set(res.metrics(0)) <= documented


def test_output_docs_are_current():
    text = (ROOT / "docs" / "outputs.md").read_text()
    block = text.split("<!-- outputs:begin -->\n", 1)[1].split("<!-- outputs:end -->", 1)[0]
    assert block == output_tables_markdown(), "run scripts/render_docs.py"


def test_output_files_get_the_permissions_open_gives(tmp_path):
    """The one writer gives 0o666 & ~umask (as open() does), not mkstemp's 0600; folders too."""
    import os
    import stat

    from dcffr.cli import main
    from dcffr.io.files import atomic_write_text

    old = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "a.txt", "x")
        case = ROOT / "src" / "dcffr" / "cases" / "paper" / "scenario_a_case1_h2.toml"
        assert main(["run", str(case), "--out", str(tmp_path / "run")]) == 0
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a.txt").stat().st_mode) == 0o644
    for name in ("metrics.json", "timeseries.csv"):
        assert stat.S_IMODE((tmp_path / "run" / name).stat().st_mode) == 0o644, name
    assert stat.S_IMODE((tmp_path / "run").stat().st_mode) == 0o755
