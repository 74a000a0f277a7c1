"""The summary of a catalogue run: one row per part (per body of a multi-body file).

``catalogue.csv`` is for people and spreadsheets; ``catalogue.json`` holds the same rows,
the run's settings and grippers, and is what a re-run reads to skip the parts whose
output is current (each row's ``digest``: :func:`o3dgrasp.batch.run.part_digest`).
Both are written in catalogue order, whatever order the parts finished in.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import os
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

__all__ = [
    "COLUMNS",
    "STATUSES",
    "SUMMARY_FORMAT",
    "SummaryRow",
    "read_summary",
    "summary_csv",
    "summary_json",
]

_log = logging.getLogger(__name__)

#: The ``format`` a catalogue.json says it has; another one is not read for resuming.
SUMMARY_FORMAT = "o3dgrasp-catalogue/1"

STATUSES = ("ok", "failed", "skipped")


@dataclass(frozen=True, slots=True)
class SummaryRow:
    """One part's line of the summary.

    Attributes
    ----------
    part : str
        Its outputs' name (``DIR/<part>.json``).
    file : str
        The part file, as the catalogue names it (its JSON's ``part.path``).
    body : str
        The body's label in a multi-body file, else "".
    status : {"ok", "failed", "skipped"}
        ``skipped``: its output was current, from an earlier run (whose results the row
        keeps).
    gripper : str
        The selected gripper ("" when failed).
    grasps : int
        The selected gripper's grasps.
    best_score : float or None
        The best grasp's score (None: no grasp).
    holds : bool or None
        Whether the best grasp holds the part (None: unknown, the mass is unknown; or no grasp).
    seconds : float
        Time spent on it in this run (0 when skipped).
    error : str
        Why it failed, in one line.
    digest : str
        Content hash of its inputs (file, grippers, settings): the output is current
        while it matches.
    """

    part: str
    file: str
    body: str
    status: str
    gripper: str = ""
    grasps: int = 0
    best_score: float | None = None
    holds: bool | None = None
    seconds: float = 0.0
    error: str = ""
    digest: str = ""

    def skipped(self) -> SummaryRow:
        """This row in a run that found its output current."""
        return replace(self, status="skipped", seconds=0.0)

    @property
    def ok(self) -> bool:
        return self.status in ("ok", "skipped")


COLUMNS = tuple(f.name for f in fields(SummaryRow))


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.6g}" if value else "0"
    return str(value)


def summary_csv(rows: Iterable[SummaryRow]) -> bytes:
    """The rows as CSV (a header row of :data:`COLUMNS`; empty cells for unknown values)."""
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(COLUMNS)
    for row in rows:
        values = asdict(row)
        values["seconds"] = round(row.seconds, 3)
        writer.writerow([_cell(values[c]) for c in COLUMNS])
    return text.getvalue().encode("utf-8")


def summary_json(
    rows: Iterable[SummaryRow],
    *,
    catalogue: str,
    settings: Mapping,
    counts: bool = True,
) -> bytes:
    """The rows, with the catalogue and the run's settings (``o3dgrasp.settings.describe``)."""
    rows = list(rows)
    doc = {
        "format": SUMMARY_FORMAT,
        "catalogue": catalogue,
        "settings": dict(settings),
    }
    if counts:
        doc["counts"] = {s: sum(r.status == s for r in rows) for s in STATUSES}
    doc["parts"] = [{**asdict(r), "seconds": round(r.seconds, 3)} for r in rows]
    return (json.dumps(doc, indent=1, ensure_ascii=False) + "\n").encode("utf-8")


def read_summary(path: str | os.PathLike[str]) -> list[SummaryRow]:
    """The rows of an earlier run's ``catalogue.json``; [] when there is none or it is
    unreadable (then nothing is skipped)."""
    p = Path(path)
    if not p.is_file():
        return []
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
        if doc.get("format") != SUMMARY_FORMAT:
            raise ValueError(f"format {doc.get('format')!r}")
        names = set(COLUMNS)
        return [SummaryRow(**{k: v for k, v in r.items() if k in names}) for r in doc["parts"]]
    except (OSError, ValueError, TypeError, KeyError, AttributeError) as exc:
        _log.warning("%s: not read (%s); every part is computed again", p, exc)
        return []


def summary_rows(done: Iterable, catalogue, *, broken: str = "") -> list[SummaryRow]:
    """The rows of a run's outcomes in catalogue order; with *broken* (why the run
    stopped), a failed row for each part never done."""
    done = list(done)
    ordered = sorted(done, key=lambda o: (o.index, o.body_index))
    rows = [o.row for o in ordered]
    if broken:
        seen = {o.index for o in done}
        rows += [
            SummaryRow(e.name, e.path, e.body or "", "failed", error=broken)
            for i, e in enumerate(catalogue.parts)
            if i not in seen
        ]
    return rows
