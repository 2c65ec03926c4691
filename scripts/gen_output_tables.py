"""Regenerate docs/outputs.md from dcffr.outputs (tests/test_outputs.py checks it is current).

Run: .venv/bin/python scripts/gen_output_tables.py
"""

from pathlib import Path

from dcffr.outputs import output_tables_markdown

DOC = Path(__file__).resolve().parents[1] / "docs" / "outputs.md"
HEAD = """# Outputs: signals and metrics

Every column `dcffr` writes, with its unit and meaning. Generated from `src/dcffr/outputs.py`
by `scripts/gen_output_tables.py`; do not edit by hand.
"""


def main() -> None:
    DOC.write_text(HEAD + output_tables_markdown())


if __name__ == "__main__":
    main()
