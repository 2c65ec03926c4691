"""Render the errata table of docs/model.md from the package data src/dcffr/paper/errata.csv.

The table sits between the markers <!-- errata:begin --> and <!-- errata:end -->.
Run: .venv/bin/python scripts/render_errata.py   (tests/test_docs.py checks it is current)
"""

from pathlib import Path

from dcffr.paper.data import errata_markdown

DOC = Path(__file__).resolve().parents[1] / "docs" / "model.md"
BEGIN, END = "<!-- errata:begin -->", "<!-- errata:end -->"


def main() -> None:
    text = DOC.read_text()
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    DOC.write_text(head + BEGIN + "\n" + errata_markdown() + END + tail)


if __name__ == "__main__":
    main()
