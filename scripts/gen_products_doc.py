"""Regenerate the product tables in docs/products.md from the shipped product files.

The tables sit between the markers <!-- products:begin --> and <!-- products:end -->.
Run: .venv/bin/python scripts/gen_products_doc.py   (tests/test_products.py checks they are current)
"""

from pathlib import Path

from dcffr.products.docs import products_markdown

DOC = Path(__file__).resolve().parents[1] / "docs" / "products.md"
BEGIN, END = "<!-- products:begin -->", "<!-- products:end -->"


def main() -> None:
    text = DOC.read_text()
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    DOC.write_text(head + BEGIN + "\n" + products_markdown() + END + tail)


if __name__ == "__main__":
    main()
