"""``report.html``: the summary table, the main tables and every plot on one offline page.

The page is plain HTML with inline CSS; plots are referenced by relative file name, so the
folder opens anywhere without a network (keep the PNG files next to it).
"""

from __future__ import annotations

from html import escape
from typing import Mapping, Sequence

from reports.files import fmt

__all__ = ["report_html"]

_CSS = """
body { font-family: sans-serif; margin: 1.5em; color: #222; max-width: 1100px; }
h1 { font-size: 1.4em; } h2 { font-size: 1.1em; margin-top: 1.6em; }
table { border-collapse: collapse; font-size: 0.8em; }
td, th { border: 1px solid #ccc; padding: 2px 6px; text-align: right; }
th { background: #f0f0f0; } td.k { text-align: left; font-family: monospace; }
.cols { columns: 2; column-gap: 2em; } .cols table { break-inside: avoid; }
.wide { overflow-x: auto; } figure { margin: 1em 0; } img { max-width: 100%; }
"""


def _table(rows: Sequence[Mapping[str, object]], columns: Sequence[str]) -> str:
    head = "".join(f"<th>{escape(c)}</th>" for c in columns)
    body = "".join("<tr>" + "".join(f"<td>{escape(fmt(r.get(c)))}</td>" for c in columns) + "</tr>"
                   for r in rows)
    return f'<div class="wide"><table><tr>{head}</tr>{body}</table></div>'


def _pairs(row: Mapping[str, object]) -> str:
    body = "".join(f'<tr><td class="k">{escape(k)}</td><td>{escape(fmt(v))}</td></tr>'
                   for k, v in row.items())
    return f'<div class="cols"><table>{body}</table></div>'


def report_html(summary: Mapping[str, object], *, vehicles: Sequence[Mapping[str, object]],
                vehicle_columns: Sequence[str], chargers: Sequence[Mapping[str, object]],
                charger_columns: Sequence[str], images: Sequence[tuple[str, str]],
                files: Sequence[str], note: str = "") -> str:
    """The page; ``images`` are ``(file name, caption)``, ``files`` the CSV names to link."""
    title = f"{summary.get('scenario', '')} seed {summary.get('seed', '')}"
    parts = [
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
        f"<title>agv-des report: {escape(title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>agv-des report: {escape(title)}</h1>",
        "<p>" + " · ".join(f'<a href="{escape(f)}">{escape(f)}</a>' for f in files) + "</p>",
    ]
    if note:
        parts.append(f"<p><em>{escape(note)}</em></p>")
    parts += ["<h2>Shift summary</h2>", _pairs(summary)]
    for name, caption in images:
        parts.append(f'<figure><img src="{escape(name)}" alt="{escape(caption)}">'
                     f"<figcaption>{escape(caption)}</figcaption></figure>")
    parts += ["<h2>Vehicles</h2>", _table(vehicles, vehicle_columns),
              "<h2>Chargers</h2>", _table(chargers, charger_columns),
              "</body></html>", ""]
    return "\n".join(parts)
