"""``sweep_report.html``: a fleet-size sweep on one offline page.

Order: the answer (the recommendation lines, a red banner when no fleet size is
recommended, an amber one for the "try larger fleets" warning), the conditions (measured
period, stability rule, recommendation rule, how spreads are shown), the picture, the table
per fleet size with its stability verdict (overloaded rows in red), then a link to each run's
``report.html``. One file: the picture is embedded (base64), the styles are the run page's
(:mod:`reports.html`), no script, no network. Links to the run pages are relative
(``runs/<run id>/report.html``): keep the folder together.

Takes plain data (the sweep prepares it), so this package imports nothing of the simulator.
"""

from __future__ import annotations

import base64
import os
from html import escape
from collections.abc import Mapping, Sequence

from reports.files import write_text_atomic
from reports.html import _CSS

__all__ = ["sweep_page_html", "write_sweep_page"]

_EXTRA_CSS = """
tr.over td { background: #fdecea; } tr.pick td { background: #e8f5e9; font-weight: 600; }
td.l, th.l { text-align: left; } .warn { background: #fff3cd; border: 1px solid #e0b84f;
  padding: 8px 12px; border-radius: 4px; margin: 0.6em 0; font-weight: 600; }
ul.cond { padding-left: 1.2em; } ul.cond li { margin: 0.2em 0; }
"""


def sweep_page_html(*, title: str, lines: Sequence[str], plot_png: bytes | None,
                    table: Sequence[Mapping[str, object]],
                    runs: Sequence[Mapping[str, object]]) -> str:
    """The page as text.

    ``lines``: the recommendation file's lines (conditions first, then ``"  <size>: ..."``
    per fleet size, then one recommendation line per parameter set); ``table``: rows of
    display strings, keys as column headers, ``_stable`` (True/False/None) and
    ``recommended`` ("yes" or "") styling the row; ``runs``: ``{"run", "complete", "reason",
    "href"}`` (``href`` None when the run has no page).
    """
    conditions = [ln for ln in lines if not ln.startswith("  ") and ":" in ln
                  and ln.split(":", 1)[0] in ("measured period", "stability", "rule", "spread",
                                              "initial SoC")]
    answers = [ln for ln in lines if ln not in conditions and not ln.startswith("  ")]
    out = ["<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">",
           "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">",
           f"<title>{escape(title)}</title><style>{_CSS}{_EXTRA_CSS}</style></head><body><main>",
           f"<h1>{escape(title)}</h1>"]
    for ln in answers:
        if "no recommendation" in ln:
            out.append(f"<div class=\"banner\">{escape(ln)}</div>")
        elif "warning:" in ln:
            head, warn = ln.split("; warning: ", 1)
            out.append(f"<p><strong>{escape(head)}</strong></p>"
                       f"<div class=\"warn\">Warning: {escape(warn)}</div>")
        else:
            out.append(f"<p><strong>{escape(ln)}</strong></p>")
    out.append("<h2>Conditions</h2><ul class=\"cond\">")
    out += [f"<li>{escape(ln)}</li>" for ln in conditions]
    out.append("</ul>")
    if plot_png:
        data = base64.b64encode(plot_png).decode("ascii")
        out.append(f"<figure><img src=\"data:image/png;base64,{data}\" alt=\"throughput and "
                   f"lead time p95 against fleet size\"><figcaption>Throughput and lead time "
                   f"p95 per fleet size; hollow markers: overloaded sizes.</figcaption></figure>")
    if table:
        cols = [c for c in table[0] if not c.startswith("_")]
        out.append("<h2>Per fleet size</h2><div class=\"box\"><table class=\"grid\"><tr>")
        out += [f"<th class=\"l\">{escape(c)}</th>" if c == "verdict" else
                f"<th>{escape(c)}</th>" for c in cols]
        out.append("</tr>")
        for r in table:
            cls = "pick" if r.get("recommended") == "yes" else \
                "over" if r.get("_stable") is False else ""
            out.append(f"<tr class=\"{cls}\">" if cls else "<tr>")
            out += [f"<td class=\"l\">{escape(str(r.get(c, '')))}</td>" if c == "verdict" else
                    f"<td>{escape(str(r.get(c, '')))}</td>" for c in cols]
            out.append("</tr>")
        out.append("</table></div>")
    if runs:
        out.append("<h2>Runs</h2><div class=\"box\"><table class=\"grid\"><tr><th>run</th>"
                   "<th>complete</th><th class=\"l\">reason</th></tr>")
        for r in runs:
            name = escape(str(r["run"]))
            link = f"<a href=\"{escape(str(r['href']))}\">{name}</a>" if r.get("href") else name
            ok = "yes" if r.get("complete") else "no"
            out.append(f"<tr><td>{link}</td><td>{ok}</td>"
                       f"<td class=\"l\">{escape(str(r.get('reason') or ''))}</td></tr>")
        out.append("</table></div>")
    out.append("</main></body></html>\n")
    return "\n".join(out)


def write_sweep_page(path: str | os.PathLike[str], *, title: str, lines: Sequence[str],
                     plot: str | os.PathLike[str] | None, table: Sequence[Mapping[str, object]],
                     runs: Sequence[Mapping[str, object]]) -> str:
    """Write :func:`sweep_page_html` to ``path`` atomically (``plot``: the PNG to embed)."""
    png = None
    if plot is not None and os.path.exists(plot):
        with open(plot, "rb") as fh:
            png = fh.read()
    return write_text_atomic(path, sweep_page_html(title=title, lines=lines, plot_png=png,
                                                   table=table, runs=runs))
