"""A self-contained HTML report: sections of prose, tables (measured beside published) and figures.

Figures are embedded as base64 PNG so ``report.html`` can be mailed or archived as one file.
Everything is escaped: user text never becomes markup.
"""

from __future__ import annotations

import base64
import html
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from evslip.io.atomic import write_text_file

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1100px;margin:2em auto;
padding:0 1.2em;color:#1d2329;line-height:1.45}
h1{font-size:1.7em;margin-bottom:.2em} h2{border-bottom:2px solid #e3e7eb;padding-bottom:.2em;margin-top:1.8em}
.sub{color:#5b6670;margin-top:0} table{border-collapse:collapse;margin:.8em 0;font-size:.93em}
th,td{border:1px solid #d5dbe0;padding:.3em .7em;text-align:right} th{background:#f3f5f7}
td:first-child,th:first-child{text-align:left} .agree{color:#16794a;font-weight:600}
.differ{color:#b3261e;font-weight:600} .note{background:#f7f9fb;border-left:4px solid #8aa4bf;
padding:.5em .9em;margin:.8em 0} figure{margin:1em 0} figure img{max-width:100%;border:1px solid #e3e7eb}
figcaption{color:#5b6670;font-size:.9em} code{background:#f3f5f7;padding:0 .25em;border-radius:3px}
.meta{font-size:.85em;color:#5b6670}
"""


@dataclass
class Table:
    """A table with a caption; cells are rendered with ``str`` (floats with 3 significant digits)."""

    caption: str
    header: Sequence[str]
    rows: Sequence[Sequence[object]]
    #: Optional per-row verdicts (``"agree"`` / ``"differ"`` / text) appended as a last column.
    verdicts: Sequence[str] | None = None


@dataclass
class Section:
    title: str
    paragraphs: list[str] = field(default_factory=list)
    tables: list[Table] = field(default_factory=list)
    figures: list[tuple[Path, str]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def _cell(value: object) -> str:
    if value is None:
        return "&ndash;"
    if isinstance(value, float):
        if value != value:  # NaN
            return "&ndash;"
        return html.escape(f"{value:.3g}" if abs(value) < 1e4 else f"{value:.0f}")
    return html.escape(str(value))


def _table_html(table: Table) -> str:
    head = list(table.header) + (["verdict"] if table.verdicts is not None else [])
    out = [f"<table><caption>{html.escape(table.caption)}</caption><tr>"]
    out += [f"<th>{html.escape(str(h))}</th>" for h in head]
    out.append("</tr>")
    for i, row in enumerate(table.rows):
        cells = [f"<td>{_cell(v)}</td>" for v in row]
        if table.verdicts is not None:
            verdict = table.verdicts[i]
            cls = "agree" if verdict.startswith("agree") else "differ" if verdict.startswith("differ") else ""
            cells.append(f'<td class="{cls}">{html.escape(verdict)}</td>')
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</table>")
    return "".join(out)


def render_report(title: str, subtitle: str, sections: Sequence[Section], meta: str = "") -> str:
    """The report as one HTML string."""
    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{html.escape(title)}</h1><p class='sub'>{html.escape(subtitle)}</p>",
    ]
    for section in sections:
        parts.append(f"<h2>{html.escape(section.title)}</h2>")
        parts += [f"<p>{html.escape(p)}</p>" for p in section.paragraphs]
        parts += [_table_html(t) for t in section.tables]
        for path, caption in section.figures:
            data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
            parts.append(f"<figure><img alt='{html.escape(caption)}' src='data:image/png;base64,{data}'>"
                         f"<figcaption>{html.escape(caption)}</figcaption></figure>")
        parts += [f"<div class='note'>{html.escape(n)}</div>" for n in section.notes]
    if meta:
        parts.append(f"<p class='meta'>{html.escape(meta)}</p>")
    parts.append("</body></html>")
    return "\n".join(parts)


def write_report(path: str | Path, title: str, subtitle: str, sections: Sequence[Section],
                 meta: str = "") -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text_file(path, render_report(title, subtitle, sections, meta))
    return path
