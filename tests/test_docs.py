"""Docs discipline: every public parameter has a unit and a description, and the tables are current."""

import ast
import dataclasses
from pathlib import Path

from dcffr.docs_tables import SECTIONS, parameter_tables_markdown

ROOT = Path(__file__).resolve().parents[1]


def test_every_public_parameter_has_unit_and_description():
    for _, cls in SECTIONS:
        for f in dataclasses.fields(cls):
            if not f.metadata:
                continue
            assert f.metadata["unit"], f"{cls.__name__}.{f.name} has no unit"
            assert len(f.metadata["description"]) > 5, f"{cls.__name__}.{f.name} has no description"


def test_parameter_tables_in_docs_are_current():
    text = (ROOT / "docs" / "model.md").read_text()
    block = text.split("<!-- params:begin -->\n", 1)[1].split("<!-- params:end -->", 1)[0]
    assert block == parameter_tables_markdown(), "run scripts/gen_param_tables.py"


LAYERS = ["params", "models", "kernels", "scenario", "system", "solver", "results", "metrics",
          "sweep", "plotting", "report", "cli"]


def test_one_way_imports_and_matplotlib_only_in_plotting():
    """models never import the solver layers; only plotting/report import matplotlib."""
    src = ROOT / "src" / "dcffr"
    for path in src.rglob("*.py"):
        tree = ast.parse(path.read_text())
        names = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module:
                names.add(node.module)
            elif isinstance(node, ast.Import):
                names.update(a.name for a in node.names)
        rel = path.relative_to(src).parts
        if rel[0] in ("models", "kernels"):
            for bad in ("solver", "sweep", "report", "cli", "plotting"):
                assert not any(n.endswith(bad) for n in names), f"{path} imports {bad}"
        if path.name not in ("plotting.py",):
            assert not any(n.startswith("matplotlib") for n in names), f"{path} imports matplotlib"
