"""A self-contained HTML report: sections with text, tables, embedded figures and TOML files.

The report is plain HTML with inline CSS; figures are embedded as base64 PNG (and written as
PNG and SVG next to it by :func:`save_figure`), so ``report.html`` can be mailed or archived
alone. Numbers are formatted by :func:`fmt`, the single formatting rule the tests re-apply to
check table cells against fresh simulations.
"""

from __future__ import annotations

import base64
import html
import io
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["Figure", "Report", "Section", "Table", "fmt", "save_figure"]


def fmt(v: Any, digits: int = 4) -> str:
    """Format one table value: ``None`` → "—", bools → "yes"/"no", ints as is, floats with
    ``digits`` significant digits, strings unchanged."""
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
        if v == 0:
            return "0"
        return f"{v:.{digits}g}"
    return str(v)


@dataclass
class Table:
    """A table: ``columns`` (header labels), ``rows`` (lists of raw values), a caption.

    ``key`` names the CSV file the raw values are written to (``<experiment>/tables``).
    """

    key: str
    caption: str
    columns: list[str]
    rows: list[list[Any]]

    def to_html(self) -> str:
        head = "".join(f"<th>{html.escape(c)}</th>" for c in self.columns)
        body = []
        for r in self.rows:
            cells = "".join(f"<td>{html.escape(fmt(v))}</td>" for v in r)
            body.append(f"<tr>{cells}</tr>")
        return (f'<table id="{html.escape(self.key)}"><caption>{html.escape(self.caption)}'
                f"</caption><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody>"
                "</table>")

    def to_csv(self) -> str:
        import csv

        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(self.columns)
        for r in self.rows:
            w.writerow(["" if v is None else v for v in r])
        return buf.getvalue()


@dataclass
class Figure:
    """A saved figure: its name, caption and the PNG bytes embedded in the report."""

    name: str
    caption: str
    png: bytes
    paths: list[Path] = field(default_factory=list)

    def to_html(self) -> str:
        b64 = base64.b64encode(self.png).decode("ascii")
        return (f'<figure id="fig-{html.escape(self.name)}"><img alt="{html.escape(self.name)}"'
                f' src="data:image/png;base64,{b64}"/><figcaption><b>{html.escape(self.name)}'
                f"</b>: {html.escape(self.caption)}</figcaption></figure>")


def save_figure(fig, name: str, caption: str, figdir: Path, dpi: int = 110) -> Figure:
    """Write ``fig`` as ``figdir/name.png`` and ``.svg``, close it, return a :class:`Figure`."""
    import matplotlib.pyplot as plt

    from smms.analysis.ticks import plain_log_ticks

    plain_log_ticks(fig)
    figdir.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    png = buf.getvalue()
    p_png = figdir / f"{name}.png"
    p_png.write_bytes(png)
    p_svg = figdir / f"{name}.svg"
    fig.savefig(p_svg, format="svg")
    plt.close(fig)
    return Figure(name=name, caption=caption, png=png, paths=[p_png, p_svg])


@dataclass
class Section:
    """One report section (an experiment or a front-matter block).

    ``blocks`` is an ordered list of HTML strings, :class:`Table` and :class:`Figure` objects;
    ``scenarios`` maps a run id to the exact TOML of the scenario it ran.
    """

    key: str
    title: str
    blocks: list[Any] = field(default_factory=list)
    scenarios: dict[str, str] = field(default_factory=dict)
    wall_time_s: float | None = None

    def text(self, s: str) -> None:
        """Append a paragraph of trusted HTML."""
        self.blocks.append(f"<p>{s}</p>")

    def html(self, s: str) -> None:
        """Append raw trusted HTML."""
        self.blocks.append(s)

    def tables(self) -> list[Table]:
        return [b for b in self.blocks if isinstance(b, Table)]

    def figures(self) -> list[Figure]:
        return [b for b in self.blocks if isinstance(b, Figure)]

    def to_html(self) -> str:
        parts = [f'<section id="{html.escape(self.key)}"><h2>{html.escape(self.title)}</h2>']
        if self.wall_time_s is not None:
            parts.append(f'<p class="meta">analysis wall time {self.wall_time_s:.1f} s</p>')
        for b in self.blocks:
            parts.append(b.to_html() if hasattr(b, "to_html") else str(b))
        if self.scenarios:
            parts.append(f"<details><summary>Scenario files of {html.escape(self.key)} "
                         f"({len(self.scenarios)} runs, exact <code>Scenario.to_toml()</code>)"
                         "</summary>")
            for rid, toml in self.scenarios.items():
                parts.append(f"<details><summary><code>{html.escape(rid)}</code></summary>"
                             f"<pre>{html.escape(toml)}</pre></details>")
            parts.append("</details>")
        parts.append("</section>")
        return "\n".join(parts)


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;max-width:1100px;
margin:2em auto;padding:0 1em;color:#222;line-height:1.45}
h1{font-size:1.7em}h2{border-bottom:2px solid #ccd;padding-bottom:.2em;margin-top:2em}
table{border-collapse:collapse;margin:1em 0;font-size:.86em}
caption{caption-side:top;text-align:left;font-weight:600;padding:.3em 0}
th,td{border:1px solid #bbc;padding:.25em .55em;text-align:right}
th{background:#eef}td:first-child,th:first-child{text-align:left}
figure{margin:1em 0}img{max-width:100%}figcaption{font-size:.88em;color:#444}
pre{background:#f6f6f8;padding:.6em;overflow-x:auto;font-size:.8em}
.meta{color:#666;font-size:.85em}.note{background:#fff7e0;border-left:4px solid #e0b000;
padding:.5em .8em}nav a{margin-right:.8em}
"""


@dataclass
class Report:
    """The whole report: a title, metadata lines and sections, rendered by :meth:`to_html`."""

    title: str
    meta: dict[str, Any]
    sections: list[Section] = field(default_factory=list)

    def to_html(self) -> str:
        meta = "".join(f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(fmt(v))}</td></tr>"
                       for k, v in self.meta.items())
        nav = "".join(f'<a href="#{html.escape(s.key)}">{html.escape(s.key)}</a>'
                      for s in self.sections)
        body = "\n".join(s.to_html() for s in self.sections)
        return (f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'/>"
                f"<title>{html.escape(self.title)}</title><style>{_CSS}</style></head><body>"
                f"<h1>{html.escape(self.title)}</h1><table class='meta'>{meta}</table>"
                f"<nav>{nav}</nav>{body}</body></html>")

    def write(self, path: Path) -> Path:
        """Write the HTML to ``path``."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(self.to_html(), encoding="utf-8")
        return path
