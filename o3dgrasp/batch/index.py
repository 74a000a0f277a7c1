"""``index.html``: a page that lists every part of a catalogue run with its picture and row.

One self-contained HTML file (no script, no files from elsewhere) beside the outputs it
links to, with relative links, so the folder can be moved, zipped or served as it is.
The bytes depend on the rows only (no clock), so an unchanged run rewrites the same page.
"""

from __future__ import annotations

import html
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING
from urllib.parse import quote

from .summary import STATUSES, SummaryRow

if TYPE_CHECKING:
    from .write import CatalogueWriter

__all__ = ["index_html", "write_index"]

_STYLE = """
:root { --ink:#1d2733; --muted:#5b6b7d; --line:#dde3ea; --ok:#2f855a; --failed:#c53030;
        --skipped:#718096; --bg:#f6f8fa; }
* { box-sizing: border-box; }
body { margin: 0; font: 14px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, sans-serif;
       color: var(--ink); background: var(--bg); }
header { padding: 18px 28px 14px; background: #fff; border-bottom: 1px solid var(--line); }
h1 { margin: 0 0 4px; font-size: 20px; font-weight: 650; }
header p { margin: 2px 0; color: var(--muted); }
.counts span { display: inline-block; margin-right: 14px; font-weight: 600; }
.counts .ok { color: var(--ok); } .counts .failed { color: var(--failed); }
.counts .skipped { color: var(--skipped); }
table { border-collapse: collapse; width: 100%; background: #fff; }
th, td { padding: 8px 12px; border-bottom: 1px solid var(--line); text-align: left;
         vertical-align: middle; }
th { position: sticky; top: 0; background: #eef2f6; font-size: 12px; text-transform: uppercase;
     letter-spacing: .04em; color: var(--muted); z-index: 1; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
td.pic { width: 332px; }
td.pic img { width: 320px; height: 200px; object-fit: contain; display: block;
             border: 1px solid var(--line); border-radius: 4px; background: #fff; }
td.pic .none { width: 320px; height: 200px; display: flex; align-items: center;
               justify-content: center; color: var(--muted); border: 1px dashed var(--line);
               border-radius: 4px; font-size: 12px; }
.name { font-weight: 600; word-break: break-all; }
.file { color: var(--muted); font-size: 12px; word-break: break-all; }
.links a { margin-right: 10px; font-size: 12px; }
.pill { display: inline-block; padding: 1px 9px; border-radius: 10px; color: #fff;
        font-size: 12px; font-weight: 600; }
.pill.ok { background: var(--ok); } .pill.failed { background: var(--failed); }
.pill.skipped { background: var(--skipped); }
.error { color: var(--failed); max-width: 420px; word-break: break-word; }
.yes { color: var(--ok); font-weight: 600; } .no { color: var(--failed); font-weight: 600; }
.unknown { color: var(--muted); }
"""

_HEAD = ("picture", "part", "status", "gripper", "grasps", "best score", "holds", "seconds", "")


def _e(text) -> str:
    return html.escape(str(text), quote=True)


def _href(path: str) -> str:
    return _e(quote(path, safe="/"))


def _holds(value: bool | None, grasps: int) -> str:
    if grasps == 0:
        return '<span class="unknown">–</span>'
    if value is None:
        return '<span class="unknown" title="the part\'s mass is unknown">unknown</span>'
    return '<span class="yes">yes</span>' if value else '<span class="no">no</span>'


def index_html(
    rows: Sequence[SummaryRow],
    *,
    title: str,
    notes: Sequence[str] = (),
    picture: Callable[[SummaryRow], str | None] = lambda row: None,
    links: Callable[[SummaryRow], Mapping[str, str]] = lambda row: {},
) -> bytes:
    """The page: a header with the counts and *notes*, then one table row per part.

    *picture* gives a row's picture path relative to the page (None: no picture), *links*
    its outputs' {label: relative path}.
    """
    counts = {s: sum(r.status == s for r in rows) for s in STATUSES}
    parts = [
        "<!doctype html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{_e(title)}</title><style>{_STYLE}</style></head><body>",
        f"<header><h1>{_e(title)}</h1>",
        '<p class="counts">'
        + f"<span>{len(rows)} part{'s' if len(rows) != 1 else ''}</span>"
        + "".join(f'<span class="{s}">{counts[s]} {s}</span>' for s in STATUSES)
        + "</p>",
        *(f"<p>{_e(n)}</p>" for n in notes),
        "</header><main><table><thead><tr>",
        "".join(f"<th>{_e(h)}</th>" for h in _HEAD),
        "</tr></thead><tbody>",
    ]
    for row in rows:
        pic = picture(row)
        if pic:
            cell = f'<a href="{_href(pic)}"><img src="{_href(pic)}" alt="{_e(row.part)}" loading="lazy"></a>'
        else:
            cell = f'<div class="none">{"no picture" if row.ok else "no result"}</div>'
        body = f'<div class="file">body {_e(row.body)}</div>' if row.body else ""
        out = " ".join(
            f'<a href="{_href(path)}">{_e(label)}</a>' for label, path in links(row).items()
        )
        score = "–" if row.best_score is None else f"{row.best_score:.3f}"
        detail = (
            f'<td class="error" colspan="5">{_e(row.error)}</td>'
            if row.status == "failed"
            else (
                f'<td>{_e(row.gripper)}</td><td class="num">{row.grasps}</td>'
                f'<td class="num">{score}</td><td>{_holds(row.holds, row.grasps)}</td>'
                f'<td class="num">{"–" if row.status == "skipped" else f"{row.seconds:.2f}"}</td>'
            )
        )
        parts.append(
            f'<tr id="{_e(row.part)}"><td class="pic">{cell}</td>'
            f'<td><div class="name">{_e(row.part)}</div>{body}'
            f'<div class="file">{_e(row.file)}</div><div class="links">{out}</div></td>'
            f'<td><span class="pill {_e(row.status)}">{_e(row.status)}</span></td>'
            f"{detail}<td></td></tr>"
        )
    parts.append("</tbody></table></main></body></html>\n")
    return "\n".join(parts).encode("utf-8")


def write_index(
    writer: CatalogueWriter, rows: Sequence[SummaryRow], *, catalogue: str, settings: dict
) -> None:
    """Write the summary of a run (``catalogue.csv``, ``catalogue.json``) and its index
    page, whose rows show each part's picture and link its outputs that exist."""

    def picture(row):
        rel = writer.relative("picture", row.part)
        return rel if row.ok and (writer.root / rel).exists() else None

    def links(row):
        out = {}
        for output, label in (("json", "JSON"), ("report", "report"), ("rrd", "recording")):
            rel = writer.relative(output, row.part)
            if row.ok and (writer.root / rel).exists():
                out[label] = rel + ("/" if output == "report" else "")
        return out

    grid = settings["grid"]
    notes = [
        f"catalogue {catalogue}",
        (
            f"pixel {settings['pixel_size']:g} mm, grid {grid[0]:g} x {grid[1]:g} mm, "
            f"views {settings['views']}"
        ),
    ]
    page = index_html(rows, title="o3dgrasp catalogue", notes=notes, picture=picture, links=links)
    writer.write_summary(rows, catalogue=catalogue, settings=settings, index_html=page)
