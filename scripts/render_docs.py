"""Regenerate every generated block of the docs from the package's data (one script for all).

Each block sits between markers ``<!-- NAME:begin -->`` and ``<!-- NAME:end -->``; the tests
(tests/test_docs.py, test_outputs.py, test_products.py) check that every block is current.
Run: .venv/bin/python scripts/render_docs.py
"""

from pathlib import Path

from dcffr.docs_tables import parameter_tables_markdown
from dcffr.outputs import output_tables_markdown
from dcffr.paper.data import errata_markdown
from dcffr.products.docs import products_markdown

DOCS = Path(__file__).resolve().parents[1] / "docs"

#: (file under docs/, marker name, renderer)
BLOCKS = (
    ("model.md", "params", parameter_tables_markdown),
    ("model.md", "errata", errata_markdown),
    ("products.md", "products", products_markdown),
    ("outputs.md", "outputs", output_tables_markdown),
)


def render_block(text: str, name: str, body: str) -> str:
    """``text`` with the block between the ``name`` markers replaced by ``body``."""
    begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    return head + begin + "\n" + body + end + tail


def main() -> None:
    for file, name, renderer in BLOCKS:
        path = DOCS / file
        path.write_text(render_block(path.read_text(), name, renderer()))


if __name__ == "__main__":
    main()
