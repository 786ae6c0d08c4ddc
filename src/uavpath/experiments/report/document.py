"""The report as blocks (headings, paragraphs, lists, code, tables, figures), rendered twice.

:meth:`Doc.markdown` writes ``report.md`` (figures linked), :meth:`Doc.html` a self-contained
``report.html`` (figures embedded as ``data:`` URIs, no external link or script).
"""

from __future__ import annotations

import base64
import html
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass
class Doc:
    """Blocks of a report, rendered to markdown (:meth:`markdown`) and HTML (:meth:`html`).

    Text may use ``**bold**`` and ```code```; a table cell may be a list of lines.
    """

    title: str
    blocks: list[tuple] = field(default_factory=list)

    def heading(self, text: str, level: int = 2) -> None:
        self.blocks.append(("heading", level, text))

    def para(self, text: str) -> None:
        self.blocks.append(("para", text))

    def bullets(self, items: Sequence[str]) -> None:
        if items:
            self.blocks.append(("bullets", list(items)))

    def code(self, text: str) -> None:
        self.blocks.append(("code", text))

    def table(self, header: Sequence[str], rows: Sequence[Sequence[Any]], caption: str = "",
              left: int = 1) -> None:
        """A table whose first ``left`` columns are left-aligned and the rest right-aligned."""
        self.blocks.append(("table", list(header), [list(r) for r in rows], caption, left))

    def figure(self, rel_path: str, caption: str) -> None:
        self.blocks.append(("figure", rel_path, caption))

    # ------------------------------------------------------------------ markdown
    def markdown(self) -> str:
        out = [f"# {self.title}", ""]
        for block in self.blocks:
            kind = block[0]
            if kind == "heading":
                out += ["#" * block[1] + " " + block[2], ""]
            elif kind == "para":
                out += [block[1], ""]
            elif kind == "bullets":
                out += [f"- {item}" for item in block[1]] + [""]
            elif kind == "code":
                out += ["```", block[1], "```", ""]
            elif kind == "table":
                _, header, rows, caption, left = block
                if caption:
                    out += [caption, ""]
                align = [":---" if i < left else "---:" for i in range(len(header))]
                out += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in [header, align]]
                out += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in rows] + [""]
            elif kind == "figure":
                out += [f"![{_alt(block[2])}]({block[1]})", "", f"*{block[2]}*", ""]
        return "\n".join(out).rstrip() + "\n"

    # ------------------------------------------------------------------ HTML
    def html(self, base: Path) -> str:
        """Self-contained HTML; figure paths are read relative to ``base`` and embedded."""
        out = [f"<h1>{_inline(self.title)}</h1>"]
        for block in self.blocks:
            kind = block[0]
            if kind == "heading":
                out.append(f"<h{block[1]}>{_inline(block[2])}</h{block[1]}>")
            elif kind == "para":
                out.append(f"<p>{_inline(block[1])}</p>")
            elif kind == "bullets":
                out.append("<ul>" + "".join(f"<li>{_inline(i)}</li>" for i in block[1]) + "</ul>")
            elif kind == "code":
                out.append(f"<pre><code>{html.escape(block[1])}</code></pre>")
            elif kind == "table":
                _, header, rows, caption, left = block
                cls = ["" if i < left else ' class="num"' for i in range(len(header))]
                head = "".join(f"<th{cls[i]}>{_html_cell(c)}</th>" for i, c in enumerate(header))
                body = "".join(
                    "<tr>" + "".join(f"<td{cls[i]}>{_html_cell(c)}</td>" for i, c in enumerate(r)) + "</tr>"
                    for r in rows
                )
                cap = f"<caption>{_inline(caption)}</caption>" if caption else ""
                out.append(f"<table>{cap}<thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")
            elif kind == "figure":
                data = base64.b64encode((base / block[1]).read_bytes()).decode("ascii")
                out.append(f'<figure><img alt="{html.escape(_alt(block[2]))}" '
                           f'src="data:image/png;base64,{data}"><figcaption>{_inline(block[2])}'
                           "</figcaption></figure>")
        body = "\n".join(out)
        return (
            "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(self.title)}</title><style>{_CSS}</style></head>\n"
            f"<body>\n{body}\n</body></html>\n"
        )


_CSS = (
    "body{font-family:system-ui,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;"
    "line-height:1.45;color:#222}table{border-collapse:collapse;margin:.5em 0 1.5em;font-size:.9em}"
    "th,td{border:1px solid #ccc;padding:.25em .5em;vertical-align:top}th{background:#f3f3f3}"
    "td.num,th.num{text-align:right;white-space:nowrap}caption{text-align:left;padding:.3em 0;"
    "font-style:italic}img{max-width:100%}figure{margin:1em 0 2em}figcaption{font-style:italic;"
    "font-size:.9em}pre{background:#f6f6f6;padding:.6em;overflow-x:auto}code{font-size:.92em}"
)


def _alt(caption: str) -> str:
    return re.sub(r"[*`\[\]]", "", caption.split(":")[0])


def _md_cell(cell: Any) -> str:
    lines = cell if isinstance(cell, list) else [cell]
    return "<br>".join(str(x).replace("|", "\\|").replace("\n", " ") for x in lines)


def _inline(text: str) -> str:
    """Escape ``text`` for HTML and turn ```code``` and ``**bold**`` into tags."""
    text = html.escape(str(text), quote=False)
    text = re.sub(r"`([^`]+)`", r"<code>\1</code>", text)
    return re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", text)


def _html_cell(cell: Any) -> str:
    lines = cell if isinstance(cell, list) else [cell]
    return "<br>".join(_inline(x) for x in lines)
