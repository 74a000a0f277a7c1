"""The summary of a catalogue run: one row per part (per body of a multi-body file).

``catalogue.csv`` is for people and spreadsheets; ``catalogue.json`` holds the same rows,
the run's settings and grippers, and is what a re-run reads to skip the parts whose
output is current (each row's ``digest``: :func:`o3dgrasp.batch.run.part_digest`, and its
``outputs``: each file it wrote, relative to the folder, with its size and SHA-256, which
a re-run checks before it skips the row).  ``other_outputs`` records, the same way, the
files earlier runs wrote into the folder that no row of this run has (a part since taken
out of the catalogue): the folder is then still all the batch's own.  Both are written in
catalogue order, whatever order the parts finished in.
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
    "Earlier",
    "Record",
    "SummaryRow",
    "read_earlier",
    "read_summary",
    "summary_csv",
    "summary_json",
]

_log = logging.getLogger(__name__)

#: The ``format`` a catalogue.json says it has; another one is not read for resuming.
SUMMARY_FORMAT = "o3dgrasp-catalogue/1"

STATUSES = ("ok", "failed", "skipped")

#: An output file as ``catalogue.json`` records it: (path relative to the folder, with
#: ``/``; its size in bytes; its SHA-256, hex).
Record = tuple[str, int, str]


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
    outputs : tuple of Record
        The files it wrote (its JSON, picture, report, recording), each with its size and
        SHA-256; not a CSV column.  Empty when it failed, or read from a catalogue.json
        of a version that did not record them (the row cannot be verified, and is
        computed again).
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
    outputs: tuple[Record, ...] = ()

    def skipped(self) -> SummaryRow:
        """This row in a run that found its output current."""
        return replace(self, status="skipped", seconds=0.0)

    @property
    def ok(self) -> bool:
        return self.status in ("ok", "skipped")


COLUMNS = tuple(f.name for f in fields(SummaryRow) if f.name != "outputs")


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
    other_outputs: Iterable[Record] = (),
) -> bytes:
    """The rows, with the catalogue and the run's settings (``o3dgrasp.settings.describe``),
    and the records of *other_outputs* (files of earlier runs that no row has)."""
    rows = list(rows)
    doc = {
        "format": SUMMARY_FORMAT,
        "catalogue": catalogue,
        "settings": dict(settings),
    }
    if counts:
        doc["counts"] = {s: sum(r.status == s for r in rows) for s in STATUSES}
    doc["parts"] = [
        {**asdict(r), "seconds": round(r.seconds, 3), "outputs": _records(r.outputs)}
        for r in rows
    ]
    doc["other_outputs"] = _records(other_outputs)
    return (json.dumps(doc, indent=1, ensure_ascii=False) + "\n").encode("utf-8")


def _records(records: Iterable[Record]) -> dict:
    return {path: {"size": size, "sha256": sha} for path, size, sha in sorted(records)}


def _read_records(value) -> tuple[Record, ...]:
    if not isinstance(value, dict):
        raise TypeError("`outputs` is not a table")
    out = []
    for path, rec in value.items():
        size, sha = rec["size"], rec["sha256"]
        if not (isinstance(size, int) and isinstance(sha, str) and isinstance(path, str)):
            raise TypeError(f"a bad record of {path!r}")
        out.append((path, size, sha))
    return tuple(sorted(out))


@dataclass(frozen=True, slots=True)
class Earlier:
    """What an earlier run's ``catalogue.json`` says: *found* (the file is there), *ours*
    (it is an o3dgrasp catalogue, read), its *rows* and its *other_outputs*; *why* it
    was not read when it is there but is not ours."""

    found: bool = False
    ours: bool = False
    rows: tuple[SummaryRow, ...] = ()
    other_outputs: tuple[Record, ...] = ()
    why: str = ""


def read_earlier(path: str | os.PathLike[str]) -> Earlier:
    """An earlier run's ``catalogue.json`` (nothing found when there is none)."""
    p = Path(path)
    if not (p.exists() or p.is_symlink()):
        return Earlier()
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
        if not isinstance(doc, dict) or doc.get("format") != SUMMARY_FORMAT:
            what = doc.get("format") if isinstance(doc, dict) else None
            raise ValueError(f"format {what!r}, not {SUMMARY_FORMAT}")
        names = set(COLUMNS)
        rows = tuple(
            SummaryRow(
                **{k: v for k, v in r.items() if k in names},
                outputs=_read_records(r["outputs"]) if "outputs" in r else (),
            )
            for r in doc["parts"]
        )
        others = _read_records(doc.get("other_outputs", {}))
    except (OSError, ValueError, TypeError, KeyError, AttributeError) as exc:
        return Earlier(found=True, why=" ".join(str(exc).split()) or type(exc).__name__)
    return Earlier(found=True, ours=True, rows=rows, other_outputs=others)


def read_summary(path: str | os.PathLike[str]) -> list[SummaryRow]:
    """The rows of an earlier run's ``catalogue.json``; [] when there is none or it is
    unreadable (then nothing is skipped)."""
    earlier = read_earlier(path)
    if earlier.found and not earlier.ours:
        _log.warning("%s: not read (%s); every part is computed again", path, earlier.why)
    return list(earlier.rows)


def summary_rows(done: Iterable, catalogue, *, broken: str = "") -> list[SummaryRow]:
    """The rows of a run's outcomes in catalogue order; with *broken* (why the run
    stopped), a failed row for each file never done, its error starting with the file
    (one row: a multi-body file's bodies are not known until it is read)."""
    by_file: dict[int, list] = {}
    for o in sorted(done, key=lambda o: (o.index, o.body_index)):
        by_file.setdefault(o.index, []).append(o)
    if not broken:
        return [o.row for i in sorted(by_file) for o in by_file[i]]
    rows = []
    for i, e in enumerate(catalogue.parts):
        outcomes = by_file.get(i, [])
        if outcomes and outcomes[-1].last:
            rows += [o.row for o in outcomes]
        else:
            rows.append(
                SummaryRow(e.name, e.path, e.body or "", "failed", error=f"{e.path}: {broken}")
            )
    return rows
