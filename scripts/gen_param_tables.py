"""Regenerate the parameter tables in docs/model.md from the dataclass metadata.

The tables sit between the markers <!-- params:begin --> and <!-- params:end -->.
Run: .venv/bin/python scripts/gen_param_tables.py   (tests/test_docs.py checks they are current)
"""

from pathlib import Path

from dcffr.docs_tables import parameter_tables_markdown

DOC = Path(__file__).resolve().parents[1] / "docs" / "model.md"
BEGIN, END = "<!-- params:begin -->", "<!-- params:end -->"


def main() -> None:
    text = DOC.read_text()
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    DOC.write_text(head + BEGIN + "\n" + parameter_tables_markdown() + END + tail)


if __name__ == "__main__":
    main()
