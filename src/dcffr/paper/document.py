"""A small document model rendered to Markdown and to self-contained HTML.

The report is one list of blocks (heading, paragraph, note, bullet list, table, figure) built
once and written twice: ``report.md`` and ``report.html`` (figures embedded as PNG data URIs, no
external resource). A table carries an ``id`` (in Markdown a ``<!-- table:<id> -->`` comment)
and its rows a ``data-key``, so that tests read the numbers back. Inline markup: `code` and
**bold** only. Why this and not a template library: see :mod:`dcffr.paper`.
"""

from __future__ import annotations

import base64
import dataclasses
import html
import math
import re
from pathlib import Path
from typing import Any, Iterable


def format_value(value: Any, decimals: int, signed: bool = False) -> str:
    """A number for the report tables with ``decimals`` digits; "–" for missing (None, NaN)."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return f"{value:+.{decimals}f}" if signed else f"{value:.{decimals}f}"


def inline_html(text: str) -> str:
    """Escape ``text`` for HTML, then render `code` and **bold**."""
    escaped = html.escape(text)
    escaped = re.sub(r"`([^`]+)`", r"<code>\1</code>", escaped)
    return re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", escaped)


@dataclasses.dataclass
class Heading:
    level: int
    text: str
    anchor: str | None = None

    def markdown(self) -> str:
        return f"{'#' * self.level} {self.text}\n"

    def html(self) -> str:
        anchor = f' id="{html.escape(self.anchor)}"' if self.anchor else ""
        return f"<h{self.level}{anchor}>{html.escape(self.text)}</h{self.level}>"


@dataclasses.dataclass
class Paragraph:
    text: str

    def markdown(self) -> str:
        return f"{self.text}\n"

    def html(self) -> str:
        return f"<p>{inline_html(self.text)}</p>"


@dataclasses.dataclass
class Note:
    text: str

    def markdown(self) -> str:
        return f"> **Note.** {self.text}\n"

    def html(self) -> str:
        return f'<p class="note"><b>Note.</b> {inline_html(self.text)}</p>'


@dataclasses.dataclass
class Bullets:
    items: list[str]

    def markdown(self) -> str:
        return "\n".join(f"- {item}" for item in self.items) + "\n"

    def html(self) -> str:
        return "<ul>" + "".join(f"<li>{inline_html(i)}</li>" for i in self.items) + "</ul>"


@dataclasses.dataclass
class Table:
    header: list[str]
    rows: list[list[str]]
    table_id: str | None = None
    row_keys: list[str] | None = None      # one per row: the HTML ``data-key``
    caption: str | None = None

    def markdown(self) -> str:
        out = [f"*{self.caption}*\n"] if self.caption else []
        lines = [f"<!-- table:{self.table_id} -->"] if self.table_id else []
        lines.append("| " + " | ".join(self.header) + " |")
        lines.append("|" + "---|" * len(self.header))
        for row in self.rows:
            lines.append("| " + " | ".join(c.replace("|", "\\|") for c in row) + " |")
        return "\n".join(out + ["\n".join(lines) + "\n"])

    def html(self) -> str:
        e = html.escape
        id_attr = f' id="{e(self.table_id)}"' if self.table_id else ""
        caption = f"<caption>{inline_html(self.caption)}</caption>" if self.caption else ""
        head = "".join(f"<th>{inline_html(c)}</th>" for c in self.header)
        body = []
        for k, row in enumerate(self.rows):
            key = f' data-key="{e(self.row_keys[k])}"' if self.row_keys else ""
            body.append(f"<tr{key}>" + "".join(f"<td>{inline_html(c)}</td>" for c in row) + "</tr>")
        return (f"<table{id_attr}>{caption}<thead><tr>{head}</tr></thead><tbody>"
                + "".join(body) + "</tbody></table>")


@dataclasses.dataclass
class Figure:
    png: Path
    caption: str
    data_files: list[str]                  # the CSV (and other files) behind the figure

    def markdown(self) -> str:
        return (f"![{self.caption}]({self.png.name})\n\n*{self.caption}* Data: "
                + ", ".join(f"`{f}`" for f in self.data_files) + "\n")

    def html(self) -> str:
        data = base64.b64encode(Path(self.png).read_bytes()).decode("ascii")
        return (f'<figure><img alt="{html.escape(self.caption)}" src="data:image/png;base64,{data}">'
                f"<figcaption>{inline_html(self.caption)} Data: "
                + ", ".join(f"<code>{html.escape(f)}</code>" for f in self.data_files)
                + "</figcaption></figure>")


@dataclasses.dataclass
class Doc:
    """A document: blocks appended in reading order, rendered by :meth:`markdown` and :meth:`html`."""
    blocks: list = dataclasses.field(default_factory=list)

    def heading(self, level: int, text: str, anchor: str | None = None) -> None:
        self.blocks.append(Heading(level, text, anchor))

    def paragraph(self, text: str) -> None:
        self.blocks.append(Paragraph(text))

    def note(self, text: str) -> None:
        self.blocks.append(Note(text))

    def bullets(self, items: Iterable[str]) -> None:
        self.blocks.append(Bullets(list(items)))

    def table(self, header: list[str], rows: list[list[str]], table_id: str | None = None,
              row_keys: list[str] | None = None, caption: str | None = None) -> None:
        self.blocks.append(Table(header, rows, table_id, row_keys, caption))

    def figure(self, png: Path, caption: str, data_files: list[str]) -> None:
        self.blocks.append(Figure(png, caption, data_files))

    def markdown(self) -> str:
        return "\n".join(b.markdown() for b in self.blocks)

    def html(self, title: str) -> str:
        return (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
                f"<title>{html.escape(title)}</title><style>{CSS}</style></head><body>\n"
                + "\n".join(b.html() for b in self.blocks) + "\n</body></html>\n")


CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;max-width:1180px;margin:2em auto;
padding:0 1em;color:#222;line-height:1.45}
table{border-collapse:collapse;margin:0.8em 0 1.4em;font-size:0.86em}
th,td{border:1px solid #ccc;padding:3px 7px;text-align:left;vertical-align:top}
th{background:#f0f0f0} tbody tr:nth-child(even){background:#fafafa}
caption{caption-side:top;text-align:left;font-style:italic;padding-bottom:4px}
figure{margin:1em 0 2em} figure img{max-width:100%;border:1px solid #ddd}
figcaption{font-size:0.9em;color:#444} code{background:#f4f4f4;padding:0 3px}
.note{background:#fff6dd;border-left:4px solid #e0b000;padding:6px 10px}
"""
