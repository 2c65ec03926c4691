"""Docs discipline: every public parameter has a unit and a description, and the tables are current."""

import ast
import dataclasses
import re
from pathlib import Path

from dcffr.docs_tables import SECTIONS, parameter_tables_markdown
from dcffr.paper.data import errata_markdown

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
    assert block == parameter_tables_markdown(), "run scripts/render_docs.py"


def test_errata_in_docs_are_current():
    text = (ROOT / "docs" / "model.md").read_text()
    block = text.split("<!-- errata:begin -->\n", 1)[1].split("<!-- errata:end -->", 1)[0]
    assert block == errata_markdown(), "run scripts/render_docs.py"
    assert block.count("\n| ") >= 9                      # the nine errata, not an empty table


def _from_file(node: ast.AST) -> bool:
    """Whether an expression is computed from ``__file__``."""
    return any(isinstance(n, ast.Name) and n.id == "__file__" for n in ast.walk(node))


def _reaches_for_docs(source: str) -> list[str]:
    """Code (not docstrings) that could read the docs/ folder: a path component "docs", a bare
    path "docs/…", or a walk out of the package from ``__file__`` (``parents[k]``,
    ``.parent.parent``)."""
    found = []
    tree = ast.parse(source)
    docstrings = {id(n.body[0].value) for n in ast.walk(tree)
                  if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
                  and n.body and isinstance(n.body[0], ast.Expr)
                  and isinstance(n.body[0].value, ast.Constant)}
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings:
            v = node.value
            if v == "docs" or re.fullmatch(r"(\.{1,2}/)*docs/\S*", v):
                found.append(f"line {node.lineno}: {v!r}")
        elif isinstance(node, ast.Attribute) and node.attr == "parents" and _from_file(node):
            found.append(f"line {node.lineno}: .parents")
        elif (isinstance(node, ast.Attribute) and node.attr == "parent"
              and isinstance(node.value, ast.Attribute) and node.value.attr == "parent"
              and _from_file(node)):
            found.append(f"line {node.lineno}: .parent.parent")
    return found


def test_no_module_reads_the_docs_folder():
    """The installed package must behave as a checkout: nothing under src/dcffr reaches for docs/."""
    bad = 'doc = Path(__file__).resolve().parents[2] / "docs" / "model.md"'
    assert len(_reaches_for_docs(bad)) == 2               # the check itself can fail
    assert _reaches_for_docs('p = Path("docs/model.md")') and not _reaches_for_docs('"""docs/x.md"""')
    assert not _reaches_for_docs("folders = set(Path.cwd().parents)")
    for path in (ROOT / "src" / "dcffr").rglob("*.py"):
        assert not _reaches_for_docs(path.read_text()), (path, _reaches_for_docs(path.read_text()))


#: the one-way data flow, lowest layer first: a module may import only from its own layer or
#: below (longest dotted prefix wins). A new module or package must be placed here.
LAYERS = [
    ("dcffr.params", "dcffr.io", "dcffr.kernels.common", "dcffr.kernels.frequency_scan",
     "dcffr.kernels.delivery"),
    ("dcffr.models", "dcffr.products", "dcffr.fleets"),
    ("dcffr.kernels",),
    ("dcffr.scenario",),
    ("dcffr.outputs", "dcffr.results"),
    ("dcffr.aggregate", "dcffr.network", "dcffr.prescribed"),
    ("dcffr.solver", "dcffr.replay", "dcffr.products.capability", "dcffr.products.qualify"),
    ("dcffr.sweep", "dcffr.stability"),
    ("dcffr.plotting", "dcffr.docs_tables"),
    ("dcffr.paper", "dcffr.replay.report", "dcffr.products.report"),
    ("dcffr.cli",),
]


def _layer(module: str) -> int:
    best, level = "", None
    for k, prefixes in enumerate(LAYERS):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and len(p) > len(best):
                best, level = p, k
    assert level is not None, f"{module} is in no layer of tests/test_docs.py LAYERS"
    return level


def _is_module(dotted: str) -> bool:
    """Whether ``dotted`` (``dcffr.x.y``) names a module or package under ``src/``."""
    base = ROOT / "src" / Path(*dotted.split("."))
    return base.with_suffix(".py").is_file() or (base / "__init__.py").is_file()


def _dcffr_imports(path: Path, module: str) -> set[str]:
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            # ``from pkg import submodule`` imports the submodule: its layer counts (pkg's
            # __init__ runs too; its own imports are checked as that module's)
            names = [target + "." + a.name for a in node.names
                     if not node.module or _is_module(target + "." + a.name)] or [target]
            out.update(n for n in names if n.startswith("dcffr"))
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("dcffr"))
    return out


def test_one_way_imports():
    """Every dcffr module imports only from its own layer or lower ones (the public API
    ``dcffr/__init__.py`` excepted); the check itself is checked on a known import."""
    src = ROOT / "src" / "dcffr"
    seen = 0
    for path in src.rglob("*.py"):
        rel = path.relative_to(src.parent).with_suffix("")
        module = ".".join(rel.parts[:-1] if rel.name == "__init__" else rel.parts)
        if module == "dcffr":
            continue
        for target in _dcffr_imports(path, module):
            if target in ("dcffr", "dcffr.__version__"):
                continue
            seen += 1
            assert _layer(target) <= _layer(module), f"{module} imports {target} (a higher layer)"
    assert seen > 50
    assert "dcffr.aggregate.pack" in _dcffr_imports(src / "sweep" / "plan.py", "dcffr.sweep.plan")
    assert _layer("dcffr.kernels.common") < _layer("dcffr.models") < _layer("dcffr.kernels.network")


def test_matplotlib_only_in_plotting_modules():
    src = ROOT / "src" / "dcffr"
    for path in src.rglob("*.py"):
        names = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                names.add(node.module)
            elif isinstance(node, ast.Import):
                names.update(a.name for a in node.names)
        if path.name != "plotting.py":
            assert not any(n.startswith("matplotlib") for n in names), f"{path} imports matplotlib"


def _architecture_modules(text: str) -> set[str]:
    """Module paths (``replay/run.py``) named in the tree of docs/architecture.md "Modules":
    a line indented 2 names a top-level file or folder, indented 4 a file of the last folder;
    the names lead the line (several may share one), the description follows."""
    tree = text.split("## Modules", 1)[1].split("```", 2)[1]
    listed, folder = set(), ""
    for line in tree.splitlines():
        indent = len(line) - len(line.lstrip(" "))
        names = []
        for token in line.split():
            if not re.fullmatch(r"\w+(\.py|/)", token):
                break
            names.append(token)
        for name in names:
            if indent == 2 and name.endswith("/"):
                folder = name
            elif indent == 2:
                listed.add(name)
            elif indent == 4:
                listed.add(folder + name)
    return listed


def test_architecture_lists_every_module():
    """docs/architecture.md has one line per module, and names no module that is gone."""
    src = ROOT / "src" / "dcffr"
    modules = {p.relative_to(src).as_posix() for p in src.rglob("*.py") if p.name != "__init__.py"}
    listed = _architecture_modules((ROOT / "docs" / "architecture.md").read_text()) - {"__init__.py"}
    assert _architecture_modules("## Modules\n```\n  a/  x\n    b.py  c.py  y\n  d.py\n```\n") \
        == {"a/b.py", "a/c.py", "d.py"}                  # the parser itself
    assert sorted(modules - listed) == [], "modules missing from docs/architecture.md"
    assert sorted(listed - modules) == [], "docs/architecture.md names modules that do not exist"


# --- readable names (issue #10 section 1): kernel locals and module aliases -----------------
#: the abbreviations the aggregate kernels used for their lane rows (now grid_params,
#: governor_params, dc_params, step_times_s, step_sizes_mw); ``pb`` also named the
#: aggregate path's PackedBatch (now ``packed``)
OLD_KERNEL_NAMES = ("gr", "gv", "pb", "stt", "stm")


def _old_names(text: str, names=OLD_KERNEL_NAMES) -> set[str]:
    """The old names that occur in ``text`` as whole words (code, comments or docstrings)."""
    return {n for n in names if re.search(rf"\b{n}\b", text)}


def _short_dcffr_aliases(text: str) -> list[str]:
    """``import ... as X`` of a dcffr module or name (relative or ``dcffr.``) with an alias of
    one or two characters, as 'line N: name as X'."""
    found = []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.ImportFrom):
            ours = node.level > 0 or (node.module or "").split(".")[0] == "dcffr"
        elif isinstance(node, ast.Import):
            ours = None                          # per alias below
        else:
            continue
        for a in node.names:
            own = ours if ours is not None else a.name.split(".")[0] == "dcffr"
            if own and a.asname is not None and len(a.asname) <= 2:
                found.append(f"line {node.lineno}: {a.name} as {a.asname}")
    return found


def test_kernel_locals_have_readable_names():
    """No ``gr, gv, pb, stt, stm`` in the kernels, no ``pb`` in the aggregate path (issue #10
    section 1: one of them meant two things); the check itself is checked."""
    assert _old_names("x = pb[(po + P_P0) * L + b]  # gr") == {"pb", "gr"}
    assert not _old_names("grid_row = grid[i0]; pb_row = GR_F0; stm_x = 1")
    src = ROOT / "src" / "dcffr"
    checked = [(p, OLD_KERNEL_NAMES) for p in sorted((src / "kernels").glob("*.py"))]
    checked += [(p, ("pb",)) for p in sorted((src / "aggregate").glob("*.py"))]
    assert len(checked) > 20
    for path, names in checked:
        rel = path.relative_to(src).as_posix()
        found = _old_names(path.read_text(), names)
        assert not found, f"{rel} uses {sorted(found)}: give it a readable name"


def test_no_short_aliases_of_dcffr_modules():
    """No ``from ..kernels import prescribed as K`` / ``... as kn``: a module keeps its name or
    a name that says what it is (e.g. ``aggregate_kernel``); the check itself is checked."""
    assert _short_dcffr_aliases("from ..kernels import prescribed as K") == \
        ["line 1: prescribed as K"]
    assert _short_dcffr_aliases("import dcffr.kernels.network as kn")
    assert not _short_dcffr_aliases("import numpy as np\nimport pyarrow.parquet as pq\n"
                                    "from ..kernels import network as network_kernel")
    src = ROOT / "src" / "dcffr"
    for path in sorted(src.rglob("*.py")):
        rel = path.relative_to(src).as_posix()
        found = _short_dcffr_aliases(path.read_text())
        assert not found, f"{rel}: {found}"
