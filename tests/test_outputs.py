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


def test_figures_go_through_the_one_writer(tmp_path, monkeypatch):
    """The report's and the sweep's PNGs are written by io.files: a failed rename leaves the
    previous file intact and no temporary file (save_png wrote in place before, the sweep's
    figure had a rename of its own)."""
    from types import SimpleNamespace

    import matplotlib.pyplot as plt
    import pandas as pd
    import pytest

    import dcffr.io.files
    from dcffr import plotting
    from dcffr.sweep.plotting import plot_summary

    def no_rename(*args):
        raise OSError("rename refused")

    report_png, sweep_png = tmp_path / "fig.png", tmp_path / "summary.png"
    for p in (report_png, sweep_png):
        p.write_bytes(b"previous")
    monkeypatch.setattr(dcffr.io.files.os, "replace", no_rename)
    fig, ax = plt.subplots()
    ax.plot([0.0, 1.0])
    with pytest.raises(OSError, match="rename refused"):
        plotting.save_png(fig, report_png)
    table = pd.DataFrame({"h": [2.0, 4.0], "nadir_hz": [59.7, 59.8], "status": ["ok", "ok"]})
    spec = SimpleNamespace(axes=[SimpleNamespace(name="h")], method="grid")
    with pytest.raises(OSError, match="rename refused"):
        plot_summary(table, spec, sweep_png)
    monkeypatch.undo()
    assert report_png.read_bytes() == sweep_png.read_bytes() == b"previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig.png", "summary.png"]
    plotting.save_png(*plt.subplots()[:1], report_png)
    assert report_png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
