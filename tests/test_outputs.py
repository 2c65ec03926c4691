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
